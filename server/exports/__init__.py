"""Pre-annotation exports: frames as JPEG, masks as PNG, and masks for labelling tools (PNG zip,
COCO, Label Studio, CVAT), with the per-frame encodings computed once per segmentation."""
