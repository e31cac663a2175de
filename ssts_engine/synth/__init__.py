"""Synthetic surgeries: seeded, realistic endoscopic videos with joint logs and ground truth.

`preset` gives a spec modelled on one of the paper's datasets or on other endoscopes'
optics (wide-angle lenses, image circles, vignetting, auto-exposure, dark instruments),
`generate` builds the surgery (frames are drawn on demand) and `write_synthetic_surgery`
writes it as a user would upload it, plus the ground truth.
"""

from ._files import SyntheticSurgeryFiles, write_synthetic_surgery
from ._fov import FieldStop
from ._scene import SyntheticFrame, SyntheticSurgery, generate
from ._spec import ArmSpec, PresetName, SynthSpec, preset

__all__ = [
    "ArmSpec",
    "FieldStop",
    "PresetName",
    "SynthSpec",
    "SyntheticFrame",
    "SyntheticSurgery",
    "SyntheticSurgeryFiles",
    "generate",
    "preset",
    "write_synthetic_surgery",
]
