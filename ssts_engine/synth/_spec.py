"""What defines a synthetic surgery, and the three presets modelled on the paper's datasets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from ..errors import SstsError

Tissue = Literal["phantom", "colon", "invivo"]
PresetName = Literal["phantom", "colon", "invivo"]


@dataclass(frozen=True)
class ArmSpec:
    """One STRAS-like arm as it leaves its instrument channel beside the lens.

    `exit_mm` is the channel exit in the camera frame; the instrument axis is the camera's z
    tilted by `tilt_inward_deg` toward the image centre and `tilt_down_deg` toward +y.
    `roll_deg` turns the plane that zero rotation bends in. A `modelled=False` arm is a
    distractor: it is in the images but neither in the surgery description nor the GT.
    """

    name: str
    exit_mm: tuple[float, float, float]
    tilt_inward_deg: float = 6.0
    tilt_down_deg: float = 4.0
    roll_deg: float = 0.0
    diameter_mm: float = 3.2
    bending_length_mm: float = 16.0
    tip_length_mm: float = 6.0
    modelled: bool = True


@dataclass(frozen=True)
class SynthSpec:
    """Everything that defines a synthetic surgery; `preset` fills it, overrides adjust it.

    Ranges are (low, high) that each arm's value is drawn from. Angles in degrees, lengths
    in mm, times in seconds, fractions of the video's duration where named `*_fraction`.
    """

    preset: str
    seed: int
    frame_count: int = 300
    fps: float = 25.0
    # Camera (the raw grid; `distortion` is OpenCV's k1, k2, p1, p2, k3).
    width: int = 760
    height: int = 570
    fx: float = 560.0
    fy: float = 560.0
    cx: float = 383.0
    cy: float = 281.0
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    # Robot.
    arms: tuple[ArmSpec, ...] = (ArmSpec("left", (-7.0, 5.0, 2.0)),)
    robot_origin_distance_mm: float = 0.0  # robot frame origin this far from the lens, rotated
    log_rate_hz: float = 100.0
    log_lead_s: float = 0.4  # the joint log starts this long before frame 0 and ends as long after
    # Commanded motion.
    insertion_mm: tuple[float, float] = (8.0, 35.0)
    bending_max_deg: float = 80.0
    rotation_max_deg: float = 90.0
    calibration_fraction: float = 0.2  # the early part where the poses must vary widely
    out_of_view_probability: float = 0.12  # chance that a key pose leaves the image in part
    # The true arm versus the model.
    bending_gain: tuple[float, float] = (0.8, 0.95)
    bending_offset_deg: tuple[float, float] = (2.0, 4.0)  # magnitude; the sign is drawn
    bending_backlash_deg: tuple[float, float] = (2.0, 5.0)
    insertion_backlash_mm: tuple[float, float] = (1.0, 2.0)
    rotation_offset_deg: tuple[float, float] = (0.5, 2.5)  # magnitude; the sign is drawn
    rotation_backlash_deg: tuple[float, float] = (0.5, 1.5)
    insertion_offset_mm: tuple[float, float] = (0.3, 1.2)  # zero error; the sign is drawn
    actuation_lag_s: tuple[float, float] = (0.03, 0.08)
    curvature_skew: tuple[float, float] = (0.2, 0.5)  # bends more near the base: not constant
    bending_length_error: float = 0.06  # the effective bending length is off by up to this
    shaft_set_deg: tuple[float, float] = (1.0, 3.0)  # the straight section is never quite straight
    contact_start_fraction: tuple[float, float] = (0.25, 0.35)
    contact_episodes: int = 2
    contact_duration_s: tuple[float, float] = (1.2, 2.5)
    contact_bending_deg: tuple[float, float] = (10.0, 25.0)
    contact_shaft_bend_deg: tuple[float, float] = (4.0, 12.0)
    # Hand-eye guess error, about `pivot_mm` (camera frame).
    guess_rotation_deg: float = 8.0
    guess_translation_mm: float = 6.0
    pivot_mm: tuple[float, float, float] = (0.0, 3.0, 30.0)
    # Appearance.
    tissue: Tissue = "phantom"
    tool_albedo: float = 0.24
    tool_reflection: float = 0.22  # how much tissue colour the metal mirrors at grazing angles
    tool_specular: float = 1.0
    tissue_specular: float = 1.0
    exposure: float = 1.0
    vignetting: float = 0.55
    noise_sigma: float = 2.0  # sensor noise, in 8-bit levels
    blur_events: int = 2
    drift_px: float = 20.0
    breathing_px: float = 5.0
    breathing_hz: float = 0.25
    pushes: int = 2  # manual pushes of the environment (phantoms)
    smoke_phases: int = 0
    blood: bool = False
    occlusions_partial: int = 0
    occlusions_complete: int = 0
    video_bit_rate: int = 5_000_000

    def __post_init__(self) -> None:
        if self.frame_count < 1:
            raise SstsError(f"frame_count must be at least 1, got {self.frame_count}")
        if not self.fps > 0:
            raise SstsError(f"fps must be positive, got {self.fps}")
        if self.width < 16 or self.height < 16 or self.width % 2 or self.height % 2:
            raise SstsError(
                f"width and height must be even and at least 16 (H.264 yuv420p), got {self.width}x{self.height}"
            )
        if not self.log_rate_hz > 0:
            raise SstsError(f"log_rate_hz must be positive, got {self.log_rate_hz}")
        if not any(a.modelled for a in self.arms):
            raise SstsError("at least one arm must be modelled (arms[i].modelled=True)")
        names = [a.name for a in self.arms]
        if len(set(names)) != len(names):
            raise SstsError(f"arm names must be unique, got {names}")
        low, high = self.insertion_mm
        if not 0 <= low <= high:
            raise SstsError(f"insertion_mm must be (low, high) with 0 <= low <= high, got {self.insertion_mm}")
        if self.pivot_mm[2] <= 0:
            raise SstsError(f"pivot_mm must lie in front of the lens (z > 0), got {self.pivot_mm}")


def preset(name: PresetName, seed: int = 0, frame_count: int = 300, **overrides: Any) -> SynthSpec:
    """The spec of a preset surgery; `overrides` replace any SynthSpec field.

    phantom: plastic digestive model, white rim and grey patches as grey as the tool.
    colon: silicone colon with folds, a dark lumen, strong lens distortion, two arms.
    invivo: porcine tissue, vessels, blood, smoke, occlusions and an unmodelled second arm.
    """
    builders = {"phantom": _phantom, "colon": _colon, "invivo": _invivo}
    if name not in builders:
        raise SstsError(f"unknown preset {name!r}; expected one of {sorted(builders)}")
    fields = {f.name for f in dataclasses.fields(SynthSpec)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise SstsError(f"unknown SynthSpec field(s) {unknown}; expected some of {sorted(fields)}")
    spec = builders[name](seed, frame_count)
    return dataclasses.replace(spec, **overrides)


def _phantom(seed: int, frame_count: int) -> SynthSpec:
    return SynthSpec(
        preset="phantom",
        seed=seed,
        frame_count=frame_count,
        fx=558.6,
        fy=558.9,
        cx=382.4,
        cy=280.7,
        arms=(
            ArmSpec("left", (-7.1, 4.8, 1.6), tilt_inward_deg=6.5, tilt_down_deg=3.5, roll_deg=8.0, diameter_mm=3.2),
        ),
        robot_origin_distance_mm=140.0,
        log_rate_hz=100.0,
        guess_rotation_deg=8.0,
        guess_translation_mm=6.0,
        pivot_mm=(0.0, 3.0, 30.0),
        tissue="phantom",
        tool_albedo=0.26,
        tool_reflection=0.18,
        tool_specular=0.9,
        tissue_specular=0.9,
        exposure=1.0,
        noise_sigma=1.8,
        blur_events=1,
        drift_px=14.0,
        breathing_px=0.0,
        pushes=3,
        contact_episodes=2,
    )


def _colon(seed: int, frame_count: int) -> SynthSpec:
    return SynthSpec(
        preset="colon",
        seed=seed,
        frame_count=frame_count,
        fx=561.3,
        fy=560.8,
        cx=384.1,
        cy=282.2,
        distortion=(-0.28, 0.09, 0.0012, -0.0008, 0.0),
        arms=(
            ArmSpec("left", (-6.8, 5.2, 2.4), tilt_inward_deg=5.0, tilt_down_deg=5.5, roll_deg=-6.0, diameter_mm=3.0),
            ArmSpec("right", (7.2, 5.0, 2.1), tilt_inward_deg=7.5, tilt_down_deg=4.5, roll_deg=5.0, diameter_mm=3.0),
        ),
        robot_origin_distance_mm=1000.0,
        log_rate_hz=37.0,
        guess_rotation_deg=9.0,
        guess_translation_mm=7.0,
        pivot_mm=(0.0, 3.5, 32.0),
        tissue="colon",
        tool_albedo=0.24,
        tool_reflection=0.26,
        tool_specular=1.0,
        tissue_specular=1.1,
        exposure=1.05,
        noise_sigma=2.2,
        blur_events=3,
        drift_px=18.0,
        breathing_px=3.0,
        pushes=2,
        occlusions_partial=1,
        contact_episodes=2,
    )


def _invivo(seed: int, frame_count: int) -> SynthSpec:
    return SynthSpec(
        preset="invivo",
        seed=seed,
        frame_count=frame_count,
        fx=559.4,
        fy=559.1,
        cx=383.6,
        cy=280.1,
        arms=(
            ArmSpec("left", (-7.0, 5.5, 2.8), tilt_inward_deg=4.0, tilt_down_deg=6.0, roll_deg=12.0, diameter_mm=3.4),
            ArmSpec(
                "right",
                (6.9, 5.7, 2.6),
                tilt_inward_deg=5.0,
                tilt_down_deg=6.5,
                roll_deg=-10.0,
                diameter_mm=3.4,
                modelled=False,
            ),
        ),
        robot_origin_distance_mm=950.0,
        log_rate_hz=60.0,
        guess_rotation_deg=8.5,
        guess_translation_mm=6.5,
        pivot_mm=(0.0, 3.0, 30.0),
        tissue="invivo",
        tool_albedo=0.22,
        tool_reflection=0.32,
        tool_specular=1.2,
        tissue_specular=1.6,
        exposure=1.0,
        noise_sigma=2.6,
        blur_events=3,
        drift_px=22.0,
        breathing_px=7.0,
        breathing_hz=0.23,
        pushes=0,
        smoke_phases=2,
        blood=True,
        occlusions_partial=2,
        occlusions_complete=1,
        contact_episodes=3,
        contact_duration_s=(1.5, 3.0),
        contact_bending_deg=(12.0, 28.0),
        contact_shaft_bend_deg=(5.0, 14.0),
    )
