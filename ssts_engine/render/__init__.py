"""Silhouettes of the arms in the image: a fast analytic rasteriser and a pyrender mesh backend."""

from .mesh import MeshRenderer, tube_mesh
from .raster import Tube, rasterize_tubes, tubes_for_frame

__all__ = ["MeshRenderer", "Tube", "rasterize_tubes", "tube_mesh", "tubes_for_frame"]
