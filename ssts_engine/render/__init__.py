"""Silhouettes of the arms in the image: a fast analytic rasteriser and a pyrender mesh backend."""

from .raster import Tube, rasterize_tubes, tubes_for_frame

__all__ = ["Tube", "rasterize_tubes", "tubes_for_frame"]
