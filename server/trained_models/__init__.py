"""Trained segmentation networks (the `models` resource): versioned checkpoints with their figures.

Named `trained_models` so as not to read as "the ORM models"; made by train jobs.
"""
