"""What the arms do: commanded joint trajectories, and how the true arm departs from them.

The command is a smooth curve through key poses (PCHIP, so it never overshoots the joint
ranges) plus a little hand tremor. The true arm follows it late (servo and cable
response), through cable backlash (a play operator, so the error depends on the direction
of motion), with a bending gain and offset and zero errors; its shape is not quite the
model's (see _tool.true_backbone); after the free-space start, tissue bends it further.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..camera import project_points, project_points_distorted
from ..kinematics import ArmJoints, backbone
from ..surgery import Arm, Camera
from ._fov import FieldStop
from ._spec import SynthSpec

Array = NDArray[np.float64]

_KEY_SPACING_CAL_S = 0.55
_KEY_SPACING_S = (0.7, 1.6)
_TRUE_RATE_HZ = 400.0
_RAMP_S = (0.25, 0.5)
# Tremor amplitudes of the master handle: rotation (rad), insertion (mm), bending (rad).
_TREMOR = np.array([math.radians(0.8), 0.2, math.radians(1.2)])


@dataclass(frozen=True)
class ModelError:
    """How one true arm departs from its kinematic model (radians and mm)."""

    bending_gain: float
    bending_offset: float
    bending_backlash: float
    insertion_backlash: float
    insertion_offset: float
    rotation_offset: float
    rotation_backlash: float
    lag_s: float  # servo and cable response: the arm follows the command late
    curvature_skew: float  # friction: the section bends more near its base than its tip
    length_scale: float  # effective over nominal bending length
    set_bend: float  # the straight section's permanent slight bend (rad) ...
    set_plane: float  # ... in this plane (rad)


@dataclass(frozen=True)
class ContactEpisode:
    """A time window in which tissue pushes the arm: extra bending and a bent shaft."""

    start: float
    end: float
    ramp: float
    bending: float
    shaft_bend: float
    shaft_plane: float

    def weight(self, t: Array) -> Array:
        """0 outside, 1 in the middle, raised-cosine ramps (exactly 0 outside the window)."""
        up = np.clip((t - self.start) / self.ramp, 0.0, 1.0)
        down = np.clip((self.end - t) / self.ramp, 0.0, 1.0)
        w = np.minimum(up, down)
        return 0.5 - 0.5 * np.cos(np.pi * w)


class ArmMotion:
    """One arm's commanded and true joints as functions of time (seconds, video clock)."""

    def __init__(
        self,
        key_times: Array,
        key_values: Array,
        grip_times: Array,
        grip_values: Array,
        tremor: tuple[Array, Array, Array],
        error: ModelError,
        episodes: tuple[ContactEpisode, ...],
        t_range: tuple[float, float],
        limits: tuple[Array, Array],
    ) -> None:
        # Imported on first use: scipy.interpolate takes half a second to import, and the
        # commands that only name the presets (the CLI's options, the server) need none of it.
        from scipy.interpolate import PchipInterpolator

        self._low, self._high = limits
        self._command = PchipInterpolator(key_times, key_values, axis=0, extrapolate=True)
        self._grip = PchipInterpolator(grip_times, grip_values, extrapolate=True)
        self._tremor_amp, self._tremor_freq, self._tremor_phase = tremor
        self.error = error
        self.episodes = episodes
        n = max(2, math.ceil((t_range[1] - t_range[0]) * _TRUE_RATE_HZ) + 1)
        self._grid = np.linspace(t_range[0], t_range[1], n)
        self._true_grid = self._actuate(self.commanded(self._grid))

    def commanded(self, t: Array) -> Array:
        """(n, 3): rotation (rad), insertion (mm), bending (rad) sent to the motors."""
        t = np.asarray(t, dtype=np.float64)
        q = np.asarray(self._command(t), dtype=np.float64).reshape(-1, 3)
        phase = 2.0 * np.pi * self._tremor_freq[None] * t.reshape(-1, 1, 1) + self._tremor_phase[None]
        q = q + np.sum(self._tremor_amp[None] * np.sin(phase), axis=1)
        # The controller holds the joint limits.
        return np.clip(q, self._low, self._high)

    def grip(self, t: Array) -> Array:
        """(n,): gripper opening (degrees), logged but not part of the shape model."""
        return np.clip(np.asarray(self._grip(np.asarray(t, dtype=np.float64))), 0.0, 70.0)

    def contact_weight(self, t: Array) -> Array:
        t = np.asarray(t, dtype=np.float64)
        w = np.zeros_like(t)
        for ep in self.episodes:
            w = np.maximum(w, ep.weight(t))
        return w

    def true(self, t: Array) -> Array:
        """(n, 3): the effective constant-curvature joints of the real arm."""
        t = np.asarray(t, dtype=np.float64)
        q = np.stack([np.interp(t, self._grid, self._true_grid[:, j]) for j in range(3)], axis=1)
        for ep in self.episodes:
            q[:, 2] += ep.weight(t) * ep.bending
        return q

    def shaft_bend(self, t: Array) -> Array:
        """(n, 2): total bend (rad) of the straight section and its plane (rad): its permanent
        set plus, under contact, what the tissue adds (bends add as vectors)."""
        t = np.asarray(t, dtype=np.float64)
        e = self.error
        bx = np.full(t.size, e.set_bend * math.cos(e.set_plane))
        by = np.full(t.size, e.set_bend * math.sin(e.set_plane))
        for ep in self.episodes:
            w = ep.weight(t)
            bx += w * ep.shaft_bend * math.cos(ep.shaft_plane)
            by += w * ep.shaft_bend * math.sin(ep.shaft_plane)
        return np.stack([np.hypot(bx, by), np.arctan2(by, bx)], axis=1)

    def _actuate(self, cmd: Array) -> Array:
        e = self.error
        cmd = _lag(cmd, e.lag_s, 1.0 / _TRUE_RATE_HZ)
        rot = _play(cmd[:, 0], e.rotation_backlash) + e.rotation_offset
        ins = _play(cmd[:, 1], e.insertion_backlash) + e.insertion_offset
        bend = e.bending_gain * _play(cmd[:, 2], e.bending_backlash) + e.bending_offset
        return np.stack([rot, ins, bend], axis=1)


def _lag(x: Array, tau: float, dt: float) -> Array:
    """First-order response with time constant `tau`, starting at rest on the first value."""
    if tau <= 0.0:
        return x
    alpha = dt / (tau + dt)
    out = np.empty_like(x)
    y = x[0].copy()
    for k in range(len(x)):
        y += alpha * (x[k] - y)
        out[k] = y
    return out


def _play(x: Array, width: float) -> Array:
    """Backlash (play operator): the output moves only once the input has taken up the slack."""
    half = 0.5 * width
    y = np.empty_like(x)
    prev = float(x[0])
    for k, v in enumerate(x.tolist()):
        prev = min(max(prev, v - half), v + half)
        y[k] = prev
    return y


def draw_model_error(rng: np.random.Generator, spec: SynthSpec) -> ModelError:
    sign = 1.0 if rng.random() < 0.5 else -1.0

    def signed(low: float, high: float) -> float:
        return float(rng.choice([-1.0, 1.0])) * float(rng.uniform(low, high))

    return ModelError(
        bending_gain=float(rng.uniform(*spec.bending_gain)),
        bending_offset=sign * math.radians(rng.uniform(*spec.bending_offset_deg)),
        bending_backlash=math.radians(rng.uniform(*spec.bending_backlash_deg)),
        insertion_backlash=float(rng.uniform(*spec.insertion_backlash_mm)),
        insertion_offset=signed(*spec.insertion_offset_mm),
        rotation_offset=math.radians(signed(*spec.rotation_offset_deg)),
        rotation_backlash=math.radians(rng.uniform(*spec.rotation_backlash_deg)),
        lag_s=float(rng.uniform(*spec.actuation_lag_s)),
        curvature_skew=float(rng.uniform(*spec.curvature_skew)),
        length_scale=1.0 + float(rng.uniform(-1.0, 1.0)) * spec.bending_length_error,
        set_bend=math.radians(rng.uniform(*spec.shaft_set_deg)),
        set_plane=float(rng.uniform(-np.pi, np.pi)),
    )


def draw_contacts(rng: np.random.Generator, spec: SynthSpec, duration: float) -> tuple[ContactEpisode, ...]:
    """Episodes after the free-space start (the paper's calibration frames have no contact)."""
    episodes = []
    t = float(rng.uniform(*spec.contact_start_fraction)) * duration
    for _ in range(spec.contact_episodes):
        length = float(rng.uniform(*spec.contact_duration_s))
        if t + 0.5 * length > duration:
            break
        ramp = min(float(rng.uniform(*_RAMP_S)), 0.3 * length)
        episodes.append(
            ContactEpisode(
                start=t,
                end=t + length,
                ramp=ramp,
                bending=float(rng.choice([-1.0, 1.0])) * math.radians(rng.uniform(*spec.contact_bending_deg)),
                shaft_bend=math.radians(rng.uniform(*spec.contact_shaft_bend_deg)),
                shaft_plane=float(rng.uniform(-np.pi, np.pi)),
            )
        )
        t += length + float(rng.uniform(0.4, 2.0))
    return tuple(episodes)


def plan_motion(
    rng: np.random.Generator,
    spec: SynthSpec,
    arm_cam: Arm,
    camera: Camera,
    t_range: tuple[float, float],
    fov: FieldStop | None = None,
) -> ArmMotion:
    """Key poses that vary widely early on and stay mostly, not always, in view.

    `arm_cam` is the arm with its channel pose in the camera frame, used only to check
    where the model's tip lands in the image: on the pinhole projection and the frame, or,
    given `fov`, through the lens and within the field of view.
    """
    duration = spec.frame_count / spec.fps
    cal_end = spec.calibration_fraction * duration
    lo_ins, hi_ins = spec.insertion_mm
    b_max = math.radians(spec.bending_max_deg)
    r_max = math.radians(spec.rotation_max_deg)

    # Key poses no closer than the arm can physically move between (a short video gets fewer).
    n_cal = int(np.clip(math.floor((cal_end - t_range[0]) / _KEY_SPACING_CAL_S), 1, 14))
    times = list(
        t_range[0]
        + _KEY_SPACING_CAL_S * np.arange(1, n_cal + 1) * max(1.0, (cal_end - t_range[0]) / (_KEY_SPACING_CAL_S * n_cal))
    )
    # Latin hypercube over the joint ranges so that the calibration frames see varied shapes.
    strata = [rng.permutation(n_cal) for _ in range(3)]
    values: list[Array] = []
    for k in range(n_cal):

        def stratified(k: int = k) -> Array:
            u = (np.array([s[k] for s in strata]) + rng.random(3)) / n_cal
            return np.array([r_max * (2 * u[0] - 1), lo_ins + (hi_ins - lo_ins) * u[1], b_max * (2 * u[2] - 1)])

        values.append(_pose_in_view(rng, spec, arm_cam, camera, stratified, fov))
    t = times[-1]
    while t < t_range[1]:
        t += float(rng.uniform(*_KEY_SPACING_S))
        if rng.random() < 0.2:
            times.append(t)  # the surgeon pauses
            values.append(values[-1].copy())
            continue

        def working() -> Array:
            return np.array(
                [
                    np.clip(rng.normal(0.0, 0.45 * r_max), -r_max, r_max),
                    rng.uniform(lo_ins, hi_ins),
                    rng.uniform(-b_max, b_max),
                ]
            )

        times.append(t)
        values.append(_pose_in_view(rng, spec, arm_cam, camera, working, fov))
    # A first key before the log starts keeps the curve flat at the very beginning.
    key_times = np.array([t_range[0] - 1.0, *times])
    key_values = np.array([values[0], *values])

    grip_times = np.arange(t_range[0] - 1.0, t_range[1] + 1.5, 1.0) + rng.uniform(-0.3, 0.3)
    grip_times.sort()
    grip_values = np.where(
        rng.random(grip_times.size) < 0.5, rng.uniform(0, 5, grip_times.size), rng.uniform(25, 60, grip_times.size)
    )
    m = 3
    tremor = (
        _TREMOR[None, :] * rng.uniform(0.3, 1.0, (m, 3)),
        rng.uniform(0.8, 3.0, (m, 3)),
        rng.uniform(0, 2 * np.pi, (m, 3)),
    )
    return ArmMotion(
        key_times,
        key_values,
        grip_times,
        grip_values,
        tremor,
        draw_model_error(rng, spec),
        draw_contacts(rng, spec, duration),
        t_range,
        (np.array([-r_max, 0.0, -b_max]), np.array([r_max, hi_ins + 1.0, b_max])),
    )


def _pose_in_view(
    rng: np.random.Generator,
    spec: SynthSpec,
    arm_cam: Arm,
    camera: Camera,
    draw: Callable[[], Array],
    fov: FieldStop | None,
) -> Array:
    allow_out = rng.random() < spec.out_of_view_probability
    if fov is not None:
        return _pose_for_fov(rng, spec, arm_cam, camera, draw, fov, allow_out)
    best: Array = draw()
    best_score = -np.inf
    for _ in range(60):
        q: Array = draw()
        score = _view_score(arm_cam, camera, q, allow_out)
        if score >= 1.0:
            return q
        if score > best_score:
            best, best_score = q, score
    return best


def _pose_for_fov(
    rng: np.random.Generator,
    spec: SynthSpec,
    arm_cam: Arm,
    camera: Camera,
    draw: Callable[[], Array],
    fov: FieldStop,
    leave: bool,
) -> Array:
    """A key pose with the model's tip in the field of view or, when `leave`, beyond it: half
    the time the arm is pulled back toward its channel (out of view beside the lens), else it
    reaches out past the edge."""
    retract = leave and rng.random() < 0.5

    def candidate() -> Array:
        q = draw()
        if retract:
            q[1] = rng.uniform(0.0, spec.insertion_mm[0])
        return q

    best: Array = candidate()
    best_score = -np.inf
    for _ in range(60):
        q = candidate()
        score = _lens_view_score(arm_cam, camera, fov, q, leave)
        if score >= 1.0:
            return q
        if score > best_score:
            best, best_score = q, score
    return best


def _view_score(arm_cam: Arm, camera: Camera, q: Array, allow_out: bool) -> float:
    """1 when the model's bending section and tip are in the image (or only its base, when
    the pose may leave the image), less the farther they are outside."""
    b = backbone(arm_cam, ArmJoints(float(q[0]), float(q[1]), float(q[2])), bending_samples=4)
    pts = b.points[-3:] if not allow_out else b.points[1:2]
    if np.any(pts[:, 2] < 6.0):
        return 0.0
    px = project_points(camera, pts)
    margin = 25.0
    over_x = np.maximum(margin - px[:, 0], px[:, 0] - (camera.width - 1 - margin))
    over_y = np.maximum(margin - px[:, 1], px[:, 1] - (camera.height - 1 - margin))
    over = float(np.max(np.maximum(np.maximum(over_x, over_y), 0.0)))
    return 1.0 / (1.0 + over / 50.0)


def _lens_view_score(arm_cam: Arm, camera: Camera, fov: FieldStop, q: Array, leave: bool) -> float:
    """As `_view_score`, through the lens model and against the field of view: 1 when the
    model's bending section and tip are in view or, when the pose is to `leave` it, when its
    tip is beyond the edge (behind the lens or beyond the lens model's turn counts as beyond)."""
    b = backbone(arm_cam, ArmJoints(float(q[0]), float(q[1]), float(q[2])), bending_samples=4)
    margin = 25.0
    if not leave:
        return _fov_score(camera, fov, b.points[-3:], margin)
    tip, seen = project_points_distorted(camera, b.points[-1:])
    if not seen[0] or b.points[-1, 2] < 6.0:
        return 1.0
    inside = max(0.0, margin - float(fov.signed_distance(tip[:, 0], tip[:, 1])[0]))
    return 1.0 / (1.0 + inside / 50.0)


def _fov_score(camera: Camera, fov: FieldStop, pts: Array, margin: float) -> float:
    """1 when the points are in the field of view by `margin` px, less the farther they are outside."""
    if np.any(pts[:, 2] < 6.0):
        return 0.0
    px, seen = project_points_distorted(camera, pts)
    if not seen.all():
        return 0.0
    over = float(np.max(np.maximum(fov.signed_distance(px[:, 0], px[:, 1]) + margin, 0.0)))
    return 1.0 / (1.0 + over / 50.0)
