"""A Label Studio ML backend (`/labelstudio`): predictions for tasks of the labelstudio export,
answered from the stored masks of the surgery's newest segmentation."""
