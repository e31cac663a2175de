"""Segmentations: the masks a trained model gave for a surgery's frames, exported as pre-annotations.

Routes and exports come with the jobs slice; this slice fixes the schema.
"""
