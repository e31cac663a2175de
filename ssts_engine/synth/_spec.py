"""What defines a synthetic surgery: the three presets modelled on the paper's datasets, and
three with the optics of other endoscopes (wide-angle lenses, image circles, vignetting,
auto-exposure, dark instruments)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..camera import monotonic_radius
from ..errors import SstsError
from ._fov import FovShape

Tissue = Literal["phantom", "colon", "invivo"]
PresetName = Literal["phantom", "colon", "invivo", "colon_stained", "wide_angle", "dark_tools"]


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
    # Optics beyond the lens model. The lit part of the sensor: the whole frame, an image
    # circle or an octagon (see _fov.FieldStop), black beyond it.
    fov_shape: FovShape = "frame"
    fov_centre_offset_px: tuple[float, float] = (0.0, 0.0)
    fov_radius_px: float = 0.0
    fov_half_size_px: tuple[float, float] = (0.0, 0.0)
    fov_edge_px: float = 1.5
    black_level: float = 0.0  # 8-bit level of the unlit sensor; the noise rides on it
    flare: float = 0.0  # stray light just beyond the field's edge, a share of the mean level inside
    vignetting_width: float = 0.55  # the light cone's extent (squared normalised radius)
    vignetting_centre_px: tuple[float, float] = (0.0, 0.0)  # the cone's axis off the principal point
    vignetting_power: float = 1.0  # > 1: the fall-off raised to this power (a lens that vignettes hard)
    auto_gain: float = 0.0  # share of a brightness change the camera's auto-exposure undoes
    auto_gain_target: float = 0.2  # the mean linear level it aims at
    exposure_drift: float = 0.0  # relative amplitude of slow light-source changes
    # Instruments: > 0 puts a black plastic sheath of this albedo on the shaft and bending
    # section, leaving the rigid tip bare metal of `tool_tip_albedo`.
    tool_sheath_albedo: float = 0.0
    tool_tip_albedo: float = 0.5
    stain: float = 0.0  # chromoendoscopy dye on the colon wall (0..1), pooled in the folds
    # The joint log: `time_s` at the robot's rate, or `frame`, a row per frame shown (some
    # missed, `log_skip_probability`), as acquisition software writes it.
    log_clock: Literal["time_s", "frame"] = "time_s"
    log_skip_probability: float = 0.0
    # Key poses are kept in view on the pinhole projection and the frame rectangle (the first
    # three presets), or through the lens model and the field of view.
    view_check: Literal["pinhole", "lens"] = "pinhole"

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
        if self.fov_shape not in ("frame", "circle", "octagon"):
            raise SstsError(f"fov_shape must be 'frame', 'circle' or 'octagon', got {self.fov_shape!r}")
        if self.fov_shape != "frame" and not self.fov_radius_px > 0:
            raise SstsError(f"fov_radius_px must be positive for a {self.fov_shape} field of view")
        if self.fov_shape == "octagon" and not min(self.fov_half_size_px) > 0:
            raise SstsError(f"fov_half_size_px must be positive for an octagon, got {self.fov_half_size_px}")
        if not 0.0 <= self.auto_gain <= 1.0:
            raise SstsError(f"auto_gain must lie in [0, 1], got {self.auto_gain}")
        if self.log_clock not in ("time_s", "frame"):
            raise SstsError(f"log_clock must be 'time_s' or 'frame', got {self.log_clock!r}")
        if not 0.0 <= self.log_skip_probability < 0.5:
            raise SstsError(f"log_skip_probability must lie in [0, 0.5), got {self.log_skip_probability}")


def preset(name: PresetName, seed: int = 0, frame_count: int = 300, **overrides: Any) -> SynthSpec:
    """The spec of a preset surgery; `overrides` replace any SynthSpec field.

    phantom: plastic digestive model, white rim and grey patches as grey as the tool.
    colon: silicone colon with folds, a dark lumen, strong lens distortion, two arms.
    invivo: porcine tissue, vessels, blood, smoke, occlusions and an unmodelled second arm.
    colon_stained: a dye-stained colon, heavy off-centre vignetting, corners black (a video
    processor's octagonal mask, or a lens barrel's soft cut-off), auto-exposure, two arms,
    grey or black-sheathed.
    wide_angle: a wide-angle lens (k1 -0.1 to -0.35) inside a black-bordered image circle, arms
    that leave it, auto-exposure, a joint log indexed by frame, porcine tissue, two arms, grey
    or black-sheathed.
    dark_tools: black-sheathed instruments with bare metal tips under a fibre-like image
    circle, vignetting and auto-exposure, porcine tissue with blood, two arms.
    The optics of the last three are drawn from the seed.
    """
    builders = {
        "phantom": _phantom,
        "colon": _colon,
        "invivo": _invivo,
        "colon_stained": _colon_stained,
        "wide_angle": _wide_angle,
        "dark_tools": _dark_tools,
    }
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


# ----------------------------------------------------------------------------- other endoscopes

_OPTICS_STREAM = {"colon_stained": 1, "wide_angle": 2, "dark_tools": 3}


def _optics_rng(name: str, seed: int) -> np.random.Generator:
    """The stream the preset's optics are drawn from: its own, so that they vary with the seed
    without touching any stream of the surgery itself."""
    return np.random.default_rng([seed, 4271, _OPTICS_STREAM[name]])


def _draw_lens(
    rng: np.random.Generator,
    k1: tuple[float, float],
    k2: tuple[float, float],
    k3: tuple[float, float],
    tangential: float,
) -> tuple[float, float, float, float, float]:
    """OpenCV's (k1, k2, p1, p2, k3), rounded as a calibration report prints them."""
    values = (
        rng.uniform(*k1),
        rng.uniform(*k2),
        rng.uniform(-tangential, tangential),
        rng.uniform(-tangential, tangential),
        rng.uniform(*k3),
    )
    k1_, k2_, p1, p2, k3_ = (round(float(v), 5) for v in values)
    return (k1_, k2_, p1, p2, k3_)


def lens_rim_px(distortion: tuple[float, float, float, float, float], focal_px: float) -> float:
    """Raw-grid radius (px, about the principal point) where the lens model's radial part turns
    back; inf when it never does. Nothing beyond it can be imaged."""
    r = monotonic_radius(distortion)
    if not np.isfinite(r):
        return float("inf")
    k1, k2, _, _, k3 = distortion
    return float(focal_px * r * (1.0 + k1 * r**2 + k2 * r**4 + k3 * r**6))


def _intrinsics(rng: np.random.Generator, f: tuple[float, float]) -> dict[str, Any]:
    fx = float(rng.uniform(*f))
    return {
        "fx": round(fx, 1),
        "fy": round(fx * float(rng.uniform(0.998, 1.002)), 1),
        "cx": round(379.5 + float(rng.uniform(-8.0, 8.0)), 1),
        "cy": round(284.5 + float(rng.uniform(-6.0, 6.0)), 1),
    }


def _circle(
    rng: np.random.Generator,
    radius_px: tuple[float, float],
    distortion: tuple[float, float, float, float, float],
    intrinsics: dict[str, Any],
) -> dict[str, Any]:
    """An image circle, kept inside the lens model's turn (the optics image nothing beyond)."""
    offset = (round(float(rng.uniform(-10.0, 10.0)), 1), round(float(rng.uniform(-8.0, 8.0)), 1))
    edge = round(float(rng.uniform(1.5, 4.0)), 1)
    # The circle's centre is off the principal point by the offset and the principal point's own offset.
    off_pp = math.hypot(offset[0] + 379.5 - intrinsics["cx"], offset[1] + 284.5 - intrinsics["cy"])
    rim = lens_rim_px(distortion, min(intrinsics["fx"], intrinsics["fy"]))
    radius = min(float(rng.uniform(*radius_px)), 0.95 * rim - off_pp - 2.0 * edge)
    return {
        "fov_shape": "circle",
        "fov_centre_offset_px": offset,
        "fov_radius_px": round(radius, 1),
        "fov_edge_px": edge,
    }


def _octagon(rng: np.random.Generator, width: int, height: int) -> dict[str, Any]:
    """A video processor's octagonal mask: the frame, inset a little, with cut corners."""
    a = width / 2.0 - float(rng.uniform(0.0, 24.0))
    b = height / 2.0 - float(rng.uniform(0.0, 12.0))
    cut = float(rng.uniform(0.22, 0.38)) * min(a, b)
    return {
        "fov_shape": "octagon",
        "fov_centre_offset_px": (round(float(rng.uniform(-4.0, 4.0)), 1), round(float(rng.uniform(-3.0, 3.0)), 1)),
        "fov_half_size_px": (round(a, 1), round(b, 1)),
        "fov_radius_px": round(a + b - cut, 1),
        "fov_edge_px": round(float(rng.uniform(0.8, 2.0)), 1),
    }


def _lens_barrel(rng: np.random.Generator, width: int, height: int) -> dict[str, Any]:
    """Mechanical vignetting: the lens barrel cuts the light cone, so the corners fade to black
    over a wide soft edge (an image circle a little smaller than the frame's diagonal)."""
    half_diagonal = math.hypot(width, height) / 2.0
    return {
        "fov_shape": "circle",
        "fov_centre_offset_px": (round(float(rng.uniform(-15.0, 15.0)), 1), round(float(rng.uniform(-12.0, 12.0)), 1)),
        "fov_radius_px": round(float(rng.uniform(0.82, 0.98)) * half_diagonal, 1),
        "fov_edge_px": round(float(rng.uniform(60.0, 140.0)), 1),
    }


def _exposure(rng: np.random.Generator, auto_gain: tuple[float, float], drift: tuple[float, float]) -> dict[str, Any]:
    return {
        "auto_gain": round(float(rng.uniform(*auto_gain)), 3),
        "auto_gain_target": round(float(rng.uniform(0.14, 0.26)), 3),
        "exposure_drift": round(float(rng.uniform(*drift)), 3),
        "black_level": round(float(rng.uniform(2.0, 12.0)), 1),
        "flare": round(float(rng.uniform(0.01, 0.05)), 3),
    }


def _vignetting(
    rng: np.random.Generator, strength: tuple[float, float], width: tuple[float, float], power: tuple[float, float]
) -> dict[str, Any]:
    return {
        "vignetting": round(float(rng.uniform(*strength)), 3),
        "vignetting_width": round(float(rng.uniform(*width)), 3),
        "vignetting_power": round(float(rng.uniform(*power)), 3),
        "vignetting_centre_px": (round(float(rng.uniform(-45.0, 45.0)), 1), round(float(rng.uniform(-35.0, 35.0)), 1)),
    }


def _instruments(rng: np.random.Generator) -> dict[str, Any]:
    """Grey metal instruments or, as often, ones in a black plastic sheath with bare metal tips."""
    sheathed, sheath, tip = rng.random() < 0.5, rng.uniform(0.025, 0.06), rng.uniform(0.4, 0.6)
    return {"tool_sheath_albedo": round(float(sheath), 3) if sheathed else 0.0, "tool_tip_albedo": round(float(tip), 3)}


def _colon_stained(seed: int, frame_count: int) -> SynthSpec:
    rng = _optics_rng("colon_stained", seed)
    intrinsics = _intrinsics(rng, (530.0, 590.0))
    distortion = _draw_lens(rng, (-0.25, -0.12), (0.02, 0.08), (-0.01, 0.01), 0.002)
    fov = _octagon(rng, 760, 570) if rng.random() < 0.5 else _lens_barrel(rng, 760, 570)
    return SynthSpec(
        preset="colon_stained",
        seed=seed,
        frame_count=frame_count,
        **intrinsics,
        distortion=distortion,
        arms=(
            ArmSpec("left", (-6.8, 5.2, 2.4), tilt_inward_deg=5.0, tilt_down_deg=5.5, roll_deg=-6.0, diameter_mm=3.0),
            ArmSpec("right", (7.2, 5.0, 2.1), tilt_inward_deg=7.5, tilt_down_deg=4.5, roll_deg=5.0, diameter_mm=3.0),
        ),
        robot_origin_distance_mm=1000.0,
        log_rate_hz=50.0,
        guess_rotation_deg=9.0,
        guess_translation_mm=7.0,
        pivot_mm=(0.0, 3.5, 32.0),
        tissue="colon",
        stain=round(float(rng.uniform(0.5, 0.9)), 3),
        tool_albedo=0.24,
        tool_reflection=0.26,
        tool_specular=1.0,
        tissue_specular=1.1,
        noise_sigma=2.4,
        blur_events=3,
        drift_px=18.0,
        breathing_px=3.0,
        pushes=2,
        occlusions_partial=1,
        contact_episodes=2,
        out_of_view_probability=0.2,
        view_check="lens",
        **fov,
        **_vignetting(rng, (0.88, 0.97), (0.15, 0.3), (1.8, 2.6)),
        **_exposure(rng, (0.5, 0.85), (0.1, 0.25)),
        **_instruments(rng),
    )


def _wide_angle(seed: int, frame_count: int) -> SynthSpec:
    rng = _optics_rng("wide_angle", seed)
    intrinsics = _intrinsics(rng, (430.0, 520.0))
    distortion = _draw_lens(rng, (-0.35, -0.1), (0.0, 0.06), (-0.01, 0.005), 0.0015)
    return SynthSpec(
        preset="wide_angle",
        seed=seed,
        frame_count=frame_count,
        **intrinsics,
        distortion=distortion,
        arms=(
            ArmSpec("left", (-7.0, 5.5, 2.8), tilt_inward_deg=4.0, tilt_down_deg=6.0, roll_deg=12.0, diameter_mm=3.4),
            ArmSpec("right", (6.9, 5.7, 2.6), tilt_inward_deg=5.0, tilt_down_deg=6.5, roll_deg=-10.0, diameter_mm=3.4),
        ),
        robot_origin_distance_mm=950.0,
        log_clock="frame",
        log_skip_probability=0.03,
        guess_rotation_deg=8.5,
        guess_translation_mm=6.5,
        pivot_mm=(0.0, 3.0, 28.0),
        tissue="invivo",
        tool_albedo=0.22,
        tool_reflection=0.32,
        tool_specular=1.2,
        tissue_specular=1.6,
        noise_sigma=2.6,
        blur_events=2,
        drift_px=22.0,
        breathing_px=7.0,
        breathing_hz=0.23,
        pushes=0,
        blood=True,
        occlusions_partial=1,
        contact_episodes=2,
        out_of_view_probability=0.3,
        view_check="lens",
        **_circle(rng, (270.0, 340.0), distortion, intrinsics),
        **_vignetting(rng, (0.6, 0.8), (0.3, 0.5), (1.0, 1.6)),
        **_exposure(rng, (0.3, 0.7), (0.05, 0.2)),
        **_instruments(rng),
    )


def _dark_tools(seed: int, frame_count: int) -> SynthSpec:
    rng = _optics_rng("dark_tools", seed)
    intrinsics = _intrinsics(rng, (480.0, 560.0))
    distortion = _draw_lens(rng, (-0.3, -0.15), (0.01, 0.06), (-0.01, 0.005), 0.0015)
    return SynthSpec(
        preset="dark_tools",
        seed=seed,
        frame_count=frame_count,
        **intrinsics,
        distortion=distortion,
        arms=(
            ArmSpec("left", (-7.0, 5.5, 2.8), tilt_inward_deg=4.5, tilt_down_deg=6.0, roll_deg=10.0, diameter_mm=3.2),
            ArmSpec("right", (6.9, 5.4, 2.6), tilt_inward_deg=5.5, tilt_down_deg=5.5, roll_deg=-8.0, diameter_mm=3.2),
        ),
        robot_origin_distance_mm=900.0,
        log_rate_hz=80.0,
        guess_rotation_deg=8.0,
        guess_translation_mm=6.0,
        pivot_mm=(0.0, 3.0, 30.0),
        tissue="invivo",
        tool_albedo=0.22,
        tool_reflection=0.3,
        tool_specular=1.2,
        tool_sheath_albedo=round(float(rng.uniform(0.025, 0.06)), 3),
        tool_tip_albedo=round(float(rng.uniform(0.4, 0.6)), 3),
        tissue_specular=1.5,
        noise_sigma=2.8,
        blur_events=2,
        drift_px=20.0,
        breathing_px=6.0,
        pushes=0,
        smoke_phases=1,
        blood=True,
        occlusions_partial=1,
        contact_episodes=2,
        out_of_view_probability=0.25,
        view_check="lens",
        **_circle(rng, (240.0, 300.0), distortion, intrinsics),
        **_vignetting(rng, (0.7, 0.85), (0.22, 0.4), (1.3, 2.0)),
        **_exposure(rng, (0.4, 0.8), (0.05, 0.2)),
    )
