"""Surgeries (a description of the camera and robot) and their uploads: the video and the joint log."""
