"""Segmentations: the masks a trained model gave for a surgery's frames (made by segment jobs).

Their pre-annotation exports (PNG zip, COCO, Label Studio, CVAT) are in `server/exports/`.
"""
