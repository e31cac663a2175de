"""A synthetic surgery: geometry, trajectories and textures built once, frames drawn on demand.

`generate` is cheap (it plans motion and precomputes textures); `SyntheticSurgery.render(i)`
draws frame i from those alone, with a random stream of its own, so frames come out the
same whatever order they are asked for in.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..camera import lens_maps
from ..errors import SstsError
from ..geometry import camera_correction, invert_transform, make_transform, rotation_matrix
from ..kinematics import ArmJoints, Backbone
from ..render.raster import Tube, rasterize_tubes
from ..surgery import Arm, Camera, JointNames, SearchBounds, Surgery
from ._events import SMOKE_SCALE, Blur, Occluder, Smoke, draw_occluder, draw_smoke, plan_occluders, plan_windows
from ._fov import FieldStop, metering_weights
from ._motion import ArmMotion, plan_motion
from ._optics import Canvas, NoiseBank, lifted_tone, make_canvas, motion_blur, tonemap, vignetting
from ._pixels import blend, rgb, scale, shifted
from ._spec import SynthSpec
from ._texture import TissueMotion, TissueTexture, build_texture, fbm
from ._tool import ShapeError, ToolLayer, ToolLook, arm_sections, draw_look, shade_tool, true_backbone

Array = NDArray[np.float64]
F32 = NDArray[np.float32]
U8 = NDArray[np.uint8]

# Specular exponent of each tissue: plastic is broad, mucus is sharp.
_SHININESS = {"phantom": 70.0, "colon": 110.0, "invivo": 260.0}
_SPECULAR_GAIN = {"phantom": 0.9, "colon": 1.1, "invivo": 1.5}
_BLOOD_RGB = np.array([0.45, 0.02, 0.025], np.float32)
_ENV_SCALE = 8
_METERING_SCALE = 8  # auto-exposure meters a frame reduced this much
_LUMA = (0.2126, 0.7152, 0.0722)
_FLARE_REACH_PX = 10.0


@dataclass(frozen=True)
class SyntheticFrame:
    """One rendered frame on the raw grid.

    `ground_truth` (h, w) 0/1: visible pixels of the modelled arms. `distractor` (h, w) 0/1:
    visible pixels of arms that are not in the surgery description. Both are 0 beyond the
    field of view. `occlusion_fraction`: the share of the modelled arms' in-view silhouette
    hidden by something in front. `exposure_gain`: the gain the camera applied (exposure,
    light-source drift and auto-exposure).
    """

    rgb: U8
    ground_truth: U8
    distractor: U8
    occlusion_fraction: float
    exposure_gain: float = 1.0


@dataclass(frozen=True)
class _ArmState:
    """An arm as generated: the engine's description and the true arm's motion."""

    arm: Arm
    motion: ArmMotion
    look: ToolLook
    modelled: bool


class SyntheticSurgery:
    """A generated surgery. Frames are drawn lazily; everything else is computed up front.

    Attributes: `spec`, `surgery` (with the perturbed hand-eye guess), `T_cam_robot_true`,
    `pivot_cam` (3,), `frame_times` (n,), `log_times` (m,), `commanded_joints` and
    `true_joints` (per frame, per modelled arm), `contact` (n,) 0..1 and `in_contact` (n,),
    `fov` (the field of view) and `field_of_view` (h, w) 0/1 (the raw pixels that show the
    scene), `log_frames` (the frames a `frame` joint log has rows for).
    """

    def __init__(
        self,
        spec: SynthSpec,
        surgery: Surgery,
        T_cam_robot_true: Array,
        pivot_cam: Array,
        arms: tuple[_ArmState, ...],
        log_times: Array,
        canvas: Canvas,
        texture: TissueTexture,
        tissue_motion: TissueMotion,
        occluders: tuple[Occluder, ...],
        smoke: tuple[Smoke, ...],
        smoke_field: F32,
        blurs: tuple[Blur, ...],
        noise: NoiseBank,
        gain_wave: tuple[float, float, float],
        fov: FieldStop,
        exposure_drift: tuple[tuple[float, float, float], ...] = (),
        log_frames: NDArray[np.int64] | None = None,
    ) -> None:
        self.spec = spec
        self.surgery = surgery
        self.T_cam_robot_true = T_cam_robot_true
        self.pivot_cam = pivot_cam
        self.frame_times = np.arange(spec.frame_count, dtype=np.float64) / spec.fps
        self.log_times = log_times
        self._arms = arms
        modelled = [a for a in arms if a.modelled]
        cmd = [a.motion.commanded(self.frame_times) for a in modelled]
        true = [a.motion.true(self.frame_times) for a in modelled]
        self._shaft = [a.motion.shaft_bend(self.frame_times) for a in arms]
        self._true_all = [a.motion.true(self.frame_times) for a in arms]
        self.commanded_joints: tuple[tuple[ArmJoints, ...], ...] = _per_frame(cmd)
        self.true_joints: tuple[tuple[ArmJoints, ...], ...] = _per_frame(true)
        # How firmly tissue pushes on a modelled arm, 0..1 per frame.
        self.contact: Array = np.max([a.motion.contact_weight(self.frame_times) for a in modelled], axis=0)
        self.in_contact: NDArray[np.bool_] = self.contact > 0.0
        self._grip = [a.motion.grip(self.frame_times) for a in arms]
        self._canvas = canvas
        self._texture = texture
        self._tissue_motion = tissue_motion
        self._occluders = occluders
        self._smoke = smoke
        self._smoke_field = smoke_field
        self._blurs = blurs
        self._noise = noise
        self._gain_wave = gain_wave
        self._vignette = vignetting(
            canvas.raw, spec.vignetting, spec.vignetting_width, spec.vignetting_centre_px, spec.vignetting_power
        )
        self.fov = fov
        self.field_of_view: U8 = fov.mask()
        self._fov_light = None if fov.shape == "frame" else cv2.merge([fov.transmission()] * 3)
        self._halo = fov.halo(_FLARE_REACH_PX) if spec.flare > 0.0 and fov.shape != "frame" else None
        self._metering = metering_weights(fov, _METERING_SCALE) if spec.auto_gain > 0.0 else None
        self._tone = lifted_tone(spec.black_level) if spec.black_level > 0.0 else None
        self._exposure_drift = exposure_drift
        self.log_frames: NDArray[np.int64] = np.arange(spec.frame_count) if log_frames is None else log_frames
        self._view = _view_directions(canvas.camera)
        self._view_half = _view_directions(canvas.camera.scaled(0.5))
        self._smoke_light = (self._view[2] ** 8).astype(np.float32)

    @property
    def frame_count(self) -> int:
        return self.spec.frame_count

    def true_backbones(self, i: int) -> list[Backbone]:
        """Centrelines (robot frame) of the true modelled arms in frame i, contact included."""
        return [self._true_backbone(j, i) for j, a in enumerate(self._arms) if a.modelled]

    def joint_log_csv(self) -> str:
        """The commanded joints, in degrees and mm: at the robot's own rate on the video's clock
        (`time_s`), or a row per frame shown (`frame`, the spec's `log_clock`)."""
        by_frame = self.spec.log_clock == "frame"
        modelled = [a for a in self._arms if a.modelled]
        clock = "frame" if by_frame else "time_s"
        columns = [clock, *self.surgery.joint_columns(), f"{modelled[0].arm.name}.grip"]
        times = self.frame_times[self.log_frames] if by_frame else self.log_times
        blocks = [(self.log_frames if by_frame else self.log_times)[:, None].astype(np.float64)]
        for a in modelled:
            q = a.motion.commanded(times)
            blocks.append(np.stack([np.degrees(q[:, 0]), q[:, 1], np.degrees(q[:, 2])], axis=1))
        blocks.append(modelled[0].motion.grip(times)[:, None])
        table = np.concatenate(blocks, axis=1)
        out = io.StringIO()
        out.write(",".join(columns) + "\n")
        np.savetxt(out, table, fmt=["%d" if by_frame else "%.6f"] + ["%.5f"] * (table.shape[1] - 1), delimiter=",")
        return out.getvalue()

    def frame(self, i: int) -> tuple[U8, U8]:
        """Frame i on the raw grid: RGB (h, w, 3) uint8 and ground truth (h, w) uint8 0/1."""
        f = self.render(i)
        return f.rgb, f.ground_truth

    def frames(self) -> Iterator[tuple[U8, U8]]:
        for i in range(self.frame_count):
            yield self.frame(i)

    def render(self, i: int) -> SyntheticFrame:
        """Draw frame i (raw grid)."""
        if not 0 <= i < self.frame_count:
            raise IndexError(f"frame index {i} outside [0, {self.frame_count})")
        t = float(self.frame_times[i])
        rng = np.random.default_rng([self.spec.seed, 7919, i])
        cam = self._canvas.camera
        image = self._tissue(t)
        env = _environment(image)

        sils, layers = [], []
        for j, a in enumerate(self._arms):
            bb = self._true_backbone(j, i)
            sil = rasterize_tubes([Tube.from_backbone(bb)], cam, self.T_cam_robot_true)
            bend_start, tip_start = arm_sections(a.arm, self._true_joint(j, i), self._shape(j, i))
            layer = shade_tool(
                cam,
                self.T_cam_robot_true,
                bb,
                sil,
                a.look,
                bend_start,
                tip_start,
                float(self._grip[j][i]),
                env,
                _ENV_SCALE,
            )
            sils.append(sil)
            layers.append(layer)
        for layer in layers:
            if layer is not None:
                _cast_shadow(image, layer)
        owner = _composite_tools(image, sils, layers)

        occluded = np.zeros(owner.shape, np.uint8)
        for occ in self._occluders:
            w = occ.window.weight(t)
            if w > 0.0:
                draw_occluder(image, occluded, occ, w, t, self._texture)
        draw_smoke(image, self._smoke, self._smoke_field, self._smoke_light, t)

        modelled_ids = [j for j, a in enumerate(self._arms) if a.modelled]
        gt = (np.isin(owner, modelled_ids) & (occluded == 0)).astype(np.uint8)
        distractor = (
            np.isin(owner, [j for j in range(len(self._arms)) if j not in modelled_ids]) & (occluded == 0)
        ).astype(np.uint8)
        silhouette = np.zeros_like(gt)
        for j in modelled_ids:
            silhouette |= sils[j]

        raw = self._canvas.image_to_raw(image)
        cv2.multiply(raw, self._vignette, dst=raw)
        gain = self._gain(t, raw)
        rgb = tonemap(raw, gain, self._tone)
        for blur in self._blurs:
            if blur.window.weight(t) > 0.3:
                rgb = motion_blur(rgb, blur.length * blur.window.weight(t), blur.angle)
        if self._fov_light is not None:
            rgb = self._field_stop(rgb)
        # The camera's gain amplifies the sensor's noise with the signal.
        noise_scale = 1.0 if self.spec.auto_gain == 0.0 else min(max(gain / self.spec.exposure, 0.5), 3.0) ** 0.5
        rgb = self._noise.apply(rgb, rng, noise_scale)
        gt_raw = self._canvas.mask_to_raw(gt)
        sil_raw_mask = self._canvas.mask_to_raw(silhouette)
        distractor_raw = self._canvas.mask_to_raw(distractor)
        if self._fov_light is not None:
            gt_raw &= self.field_of_view
            sil_raw_mask &= self.field_of_view
            distractor_raw &= self.field_of_view
        sil_raw = int(np.count_nonzero(sil_raw_mask))
        fraction = 0.0 if sil_raw == 0 else max(0.0, 1.0 - np.count_nonzero(gt_raw) / sil_raw)
        return SyntheticFrame(
            rgb=rgb,
            ground_truth=gt_raw,
            distractor=distractor_raw,
            occlusion_fraction=float(fraction),
            exposure_gain=float(gain),
        )

    def _gain(self, t: float, raw: F32) -> float:
        """The camera's gain at time t for the linear raw image `raw`: a slow wave, the light
        source's drift and, with auto-exposure, the share of the metered error it corrects."""
        amp, hz, phase = self._gain_wave
        gain = self.spec.exposure * (1.0 + amp * math.sin(2 * math.pi * hz * t + phase))
        if self.spec.breathing_px > 0:
            gain *= 1.0 + 0.03 * self._tissue_motion.breathing_phase(t)  # the tissue comes closer
        if self._exposure_drift:
            gain *= math.exp(sum(a * math.sin(2 * math.pi * f * t + p) for a, f, p in self._exposure_drift))
        if self._metering is not None:
            h, w = self._metering.shape
            small = cv2.resize(raw, (w, h), interpolation=cv2.INTER_AREA)
            luma = small[..., 0] * _LUMA[0] + small[..., 1] * _LUMA[1] + small[..., 2] * _LUMA[2]
            level = max(float(np.sum(luma * self._metering)) * gain, 1e-4)
            gain *= min(max((self.spec.auto_gain_target / level) ** self.spec.auto_gain, 0.25), 4.0)
        return gain

    def _field_stop(self, rgb: U8) -> U8:
        """Black beyond the field of view, and the stray light just beyond its edge."""
        assert self._fov_light is not None
        out = rgb.astype(np.float32)
        cv2.multiply(out, self._fov_light, dst=out)
        if self._halo is not None:
            inside = float(np.mean(out[self.field_of_view > 0]))
            halo = self._halo * np.float32(self.spec.flare * inside)
            cv2.add(out, cv2.merge([halo, halo, halo]), dst=out)
        if self._tone is not None:
            # The unlit sensor sits at its black level, not at zero.
            np.maximum(out, np.float32(self.spec.black_level), out=out)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)

    def _true_joint(self, j: int, i: int) -> ArmJoints:
        q = self._true_all[j][i]
        return ArmJoints(float(q[0]), float(q[1]), float(q[2]))

    def _shape(self, j: int, i: int) -> ShapeError:
        e = self._arms[j].motion.error
        bend, plane = self._shaft[j][i]
        return ShapeError(
            shaft_bend=float(bend),
            shaft_plane=float(plane),
            curvature_skew=e.curvature_skew,
            length_scale=e.length_scale,
        )

    def _true_backbone(self, j: int, i: int) -> Backbone:
        return true_backbone(self._arms[j].arm, self._true_joint(j, i), self._shape(j, i))

    def _tissue(self, t: float) -> F32:
        """The lit tissue on the canvas at time t: diffuse, blood, wet highlights.

        Highlights and blood are computed at half resolution: neither has pixel-sharp edges.
        """
        tex = self._texture
        (mx, my), (hx_map, hy_map) = self._tissue_motion.maps(t)
        m1, m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
        image = cv2.remap(tex.diffuse, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        h1, h2 = cv2.convertMaps(hx_map, hy_map, cv2.CV_16SC2)
        surf = cv2.remap(tex.surface, h1, h2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        wet = surf[..., 3]
        size = (image.shape[1], image.shape[0])
        if tex.blood is not None:
            blood = cv2.remap(tex.blood, h1, h2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            cover = np.clip((np.float32(t) - blood[..., 0]) / np.float32(0.8), 0.0, 1.0) * blood[..., 1]
            if float(cover.max()) > 0.0:
                # Thin blood at the rim is a translucent bright red, pooled blood nearly black-red.
                full_cover = cv2.resize(cover, size, interpolation=cv2.INTER_LINEAR)
                shade = cv2.resize(blood[..., 2], size, interpolation=cv2.INTER_LINEAR)
                dark = shade * (1.0 - 0.6 * full_cover)
                blend(
                    image,
                    rgb(dark * _BLOOD_RGB[0], dark * _BLOOD_RGB[1], dark * _BLOOD_RGB[2]),
                    np.minimum(1.3 * full_cover, 0.95),
                )
                wet = wet + (1.0 - wet) * cover
        hx, hy, hz = self._view_half
        facing = surf[..., 0] * hx + surf[..., 1] * hy + surf[..., 2] * hz
        tissue = self.spec.tissue
        shininess = _SHININESS[tissue]
        # Keep pow's results above 1e-30: denormal floats make every later operation crawl.
        np.clip(facing, np.float32(1e-30 ** (1.0 / shininess)), 1.0, out=facing)
        spec = cv2.pow(facing, shininess) * wet
        spec *= np.float32(2.2 * self.spec.tissue_specular * _SPECULAR_GAIN[tissue])
        spec = cv2.resize(spec, size, interpolation=cv2.INTER_LINEAR)
        cv2.add(image, rgb(spec, spec * np.float32(0.97), spec * np.float32(0.92)), dst=image)
        return image


def _per_frame(per_arm: list[Array]) -> tuple[tuple[ArmJoints, ...], ...]:
    n = per_arm[0].shape[0]
    return tuple(tuple(ArmJoints(float(q[i, 0]), float(q[i, 1]), float(q[i, 2])) for q in per_arm) for i in range(n))


def _view_directions(cam: Camera) -> tuple[F32, F32, F32]:
    """Per pixel, the unit vector from the scene toward the lens (x, y, z)."""
    ys, xs = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float32)
    x = (xs - np.float32(cam.cx)) / np.float32(cam.fx)
    y = (ys - np.float32(cam.cy)) / np.float32(cam.fy)
    inv = 1.0 / np.sqrt(1.0 + x * x + y * y)
    return (-x * inv).astype(np.float32), (-y * inv).astype(np.float32), inv.astype(np.float32)


def _environment(image: F32) -> F32:
    """The tissue colour around each pixel, which the metal mirrors, at 1/_ENV_SCALE size."""
    h, w = image.shape[:2]
    small = cv2.resize(image, (w // _ENV_SCALE, h // _ENV_SCALE), interpolation=cv2.INTER_AREA)
    return cv2.GaussianBlur(small, (0, 0), 2.5)


def _cast_shadow(image: F32, layer: ToolLayer) -> None:
    """A soft shadow below and right of the tool (the lights sit above-left of the lens)."""
    h, w = layer.alpha.shape
    region = image[layer.y0 : layer.y0 + h, layer.x0 : layer.x0 + w]
    small = cv2.resize(layer.alpha, ((w + 3) // 4, (h + 3) // 4), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(shifted(small, 2, 1), (0, 0), 1.5)
    shadow = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    scale(region, 1.0 - 0.35 * shadow)


def _composite_tools(image: F32, sils: list[U8], layers: list[ToolLayer | None]) -> NDArray[np.int16]:
    """Draw the tools far to near with a depth test; returns which arm owns each pixel (-1)."""
    h, w = image.shape[:2]
    owner = np.full((h, w), -1, np.int16)
    zbuf = np.full((h, w), np.inf, np.float32)
    drawn = [(j, layer) for j, layer in enumerate(layers) if layer is not None]
    drawn.sort(key=lambda jl: -float(np.median(jl[1].depth[np.isfinite(jl[1].depth)])))
    for j, layer in drawn:
        lh, lw = layer.alpha.shape
        ys, xs = slice(layer.y0, layer.y0 + lh), slice(layer.x0, layer.x0 + lw)
        front = layer.depth < zbuf[ys, xs]
        a = layer.alpha * front
        region = image[ys, xs]
        blend(region, layer.rgb, a.astype(np.float32))
        mine = (sils[j][ys, xs] > 0) & front
        zbuf[ys, xs][mine] = layer.depth[mine]
        owner[ys, xs][mine] = j
    return owner


# ----------------------------------------------------------------------------- generation


def generate(spec: SynthSpec) -> SyntheticSurgery:
    """Build a synthetic surgery: poses, trajectories, textures, events (frames come later)."""
    # Streams added later come after the first eight: spawning more children leaves those as they were.
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence([spec.seed, 2019]).spawn(10)]
    rng_pose, rng_motion, rng_tex, rng_tissue, rng_events, rng_look, rng_noise, rng_guess = streams[:8]
    rng_clock, rng_exposure = streams[8:]
    raw = Camera(
        width=spec.width, height=spec.height, fx=spec.fx, fy=spec.fy, cx=spec.cx, cy=spec.cy, distortion=spec.distortion
    )
    canvas = make_canvas(raw)
    fov = _field_of_view(spec, canvas)
    T_true = _robot_frame(rng_pose, spec.robot_origin_distance_mm)
    pivot = np.array(spec.pivot_mm, dtype=np.float64)

    duration = spec.frame_count / spec.fps
    t_first, t_last = -spec.log_lead_s, (spec.frame_count - 1) / spec.fps + spec.log_lead_s
    step = 1.0 / spec.log_rate_hz
    log_times = t_first + np.arange(math.floor((t_last - t_first) / step) + 1) * step
    # A real controller's clock wobbles by a fraction of its period.
    log_times = log_times + rng_pose.uniform(-0.08, 0.08, log_times.size) * step

    arms = []
    for a in spec.arms:
        T_cam_arm = _channel_pose(a.exit_mm, a.tilt_inward_deg, a.tilt_down_deg, a.roll_deg)
        joints = JointNames(f"{a.name}.rotation", f"{a.name}.insertion", f"{a.name}.bending")
        arm = Arm(
            name=a.name,
            T_robot_arm=invert_transform(T_true) @ T_cam_arm,
            diameter_mm=a.diameter_mm,
            bending_length_mm=a.bending_length_mm,
            tip_length_mm=a.tip_length_mm,
            joints=joints,
        )
        arm_cam = Arm(
            name=a.name,
            T_robot_arm=T_cam_arm,
            diameter_mm=a.diameter_mm,
            bending_length_mm=a.bending_length_mm,
            tip_length_mm=a.tip_length_mm,
            joints=joints,
        )
        motion = plan_motion(
            rng_motion,
            spec,
            arm_cam,
            raw,
            (float(log_times[0]), float(log_times[-1])),
            fov if spec.view_check == "lens" else None,
        )
        look = draw_look(
            rng_look,
            spec.tool_albedo,
            spec.tool_reflection,
            spec.tool_specular,
            spec.tool_sheath_albedo,
            spec.tool_tip_albedo,
        )
        arms.append(_ArmState(arm=arm, motion=motion, look=look, modelled=a.modelled))

    axis = rng_guess.standard_normal(3)
    axis /= np.linalg.norm(axis)
    direction = rng_guess.standard_normal(3)
    direction /= np.linalg.norm(direction)
    correction = camera_correction(
        axis * math.radians(spec.guess_rotation_deg), direction * spec.guess_translation_mm, pivot
    )
    surgery = Surgery(
        name=f"synthetic-{spec.preset}-{spec.seed}",
        camera=raw,
        arms=tuple(s.arm for s in arms if s.modelled),
        T_cam_robot_guess=correction @ T_true,
        search_bounds=SearchBounds(),
    )

    cam = canvas.camera
    margin = TissueMotion.bound(spec)
    texture = build_texture(rng_tex, spec, (cam.height, cam.width), (cam.cx, cam.cy), margin)
    tissue_motion = TissueMotion(rng_tissue, spec, (cam.height, cam.width), margin)
    arm_states = tuple(arms)
    target = next(a for a in arm_states if a.modelled)
    occluders = plan_occluders(rng_events, spec, cam, T_true, target.arm, target.motion, duration)
    smoke = plan_windows(rng_events, spec.smoke_phases, duration, (0.35, 0.85), (1.5, 3.0))
    smoke_field = fbm(rng_events, (cam.height // SMOKE_SCALE + 80, cam.width // SMOKE_SCALE + 80), 4.0, 3)
    blurs = tuple(
        Blur(window=w, length=float(rng_events.uniform(6.0, 16.0)), angle=float(rng_events.uniform(0, np.pi)))
        for w in plan_windows(rng_events, spec.blur_events, duration, (0.05, 0.95), (0.12, 0.35))
    )
    return SyntheticSurgery(
        spec=spec,
        surgery=surgery,
        T_cam_robot_true=T_true,
        pivot_cam=pivot,
        arms=arm_states,
        log_times=log_times,
        canvas=canvas,
        texture=texture,
        tissue_motion=tissue_motion,
        occluders=occluders,
        smoke=tuple(Smoke(window=w, density=float(rng_events.uniform(0.45, 0.8))) for w in smoke),
        smoke_field=smoke_field,
        blurs=blurs,
        noise=NoiseBank(rng_noise, raw, spec.noise_sigma),
        gain_wave=(
            float(rng_events.uniform(0.02, 0.06)),
            float(rng_events.uniform(0.05, 0.15)),
            float(rng_events.uniform(0, 2 * np.pi)),
        ),
        fov=fov,
        exposure_drift=_exposure_drift(rng_exposure, spec.exposure_drift),
        log_frames=_log_frames(rng_clock, spec),
    )


def _field_of_view(spec: SynthSpec, canvas: Canvas) -> FieldStop:
    """The spec's field of view, which the lens model must image (a ray for every pixel in it)."""
    fov = FieldStop(
        shape=spec.fov_shape,
        width=spec.width,
        height=spec.height,
        centre_offset_px=spec.fov_centre_offset_px,
        radius_px=spec.fov_radius_px,
        half_size_px=spec.fov_half_size_px,
        edge_px=spec.fov_edge_px,
    )
    maps = lens_maps(canvas.raw)
    if maps is not None:
        # Pixels that the soft edge still lights must have a ray too.
        lit = fov.transmission() > 0.0
        unseen = int(np.count_nonzero(lit & ~maps.raw_valid))
        if unseen:
            raise SstsError(
                f"the field of view ({spec.fov_shape}) reaches {unseen} raw pixels beyond where the lens model "
                f"{spec.distortion} turns back: shrink the field of view or raise k2"
            )
    return fov


def _exposure_drift(rng: np.random.Generator, amplitude: float) -> tuple[tuple[float, float, float], ...]:
    """Slow changes of the light source (log-gain sinusoids), `amplitude` in all."""
    if amplitude <= 0.0:
        return ()
    weights = rng.dirichlet(np.ones(3))
    return tuple(
        (float(amplitude * w), float(rng.uniform(0.02, 0.12)), float(rng.uniform(0, 2 * np.pi))) for w in weights
    )


def _log_frames(rng: np.random.Generator, spec: SynthSpec) -> NDArray[np.int64]:
    """The frames a per-frame joint log has rows for: all but a few missed, never the first or last."""
    keep = rng.random(spec.frame_count) >= spec.log_skip_probability
    keep[0] = keep[-1] = True
    return np.flatnonzero(keep).astype(np.int64)


def _robot_frame(rng: np.random.Generator, distance_mm: float) -> Array:
    """T_cam_robot: the robot frame's origin `distance_mm` behind the lens, turned at random."""
    if distance_mm <= 0.0:
        return np.eye(4)
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    angle = 2.0 * math.acos(min(1.0, abs(q[0])))
    axis = q[1:] / max(float(np.linalg.norm(q[1:])), 1e-12)
    R = rotation_matrix(axis * angle)
    where = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), -1.0])
    origin_cam = where / np.linalg.norm(where) * distance_mm
    return make_transform(R, origin_cam)


def _channel_pose(exit_mm: tuple[float, float, float], inward_deg: float, down_deg: float, roll_deg: float) -> Array:
    """T_cam_arm of a channel exit: z along the instrument, tilted toward the centre and down."""
    x, y, z = exit_mm
    toward = -math.copysign(1.0, x) if x != 0 else 0.0
    axis = np.array([toward * math.tan(math.radians(inward_deg)), math.tan(math.radians(down_deg)), 1.0])
    axis /= np.linalg.norm(axis)
    roll = math.radians(roll_deg)
    ref = np.array([math.cos(roll), math.sin(roll), 0.0])
    ex = ref - axis * float(ref @ axis)
    ex /= np.linalg.norm(ex)
    ey = np.cross(axis, ex)
    return make_transform(np.stack([ex, ey, axis], axis=1), np.array([x, y, z]))
