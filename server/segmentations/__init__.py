"""Segmentations: the masks a trained model gave for a surgery's frames (made by segment jobs).

The pre-annotation exports (COCO, Label Studio, CVAT) come with the next slice.
"""
