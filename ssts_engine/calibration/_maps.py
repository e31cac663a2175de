"""Label-free per-frame tool-likelihood maps, and the cheap pose score built on them.

A pose then costs a few vectorised array operations for all frames together instead of a
render and a GrabCut per frame: orders of magnitude more poses can be tried.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from ..render.raster import Tube
from ..surgery import Camera

Array = NDArray[np.float64]
Map = NDArray[np.float32]
Image = NDArray[np.uint8]

_BINS = 16  # colour histogram bins per RGB channel


def greyness_map(image_rgb: Image, view: NDArray[np.bool_] | None = None) -> Map:
    """Prior tool likelihood in [0, 1]: instruments are grey metal, tissue is saturated.

    Chroma is measured in CIELAB relative to the frame's median chroma (the tissue's), so
    the map adapts to the scene's white balance; dark pixels carry no colour information
    and get a neutral 0.5. The median is taken over `view` (None: the whole frame): a black
    border would make any tissue look saturated.
    """
    lab = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    a = lab[..., 1] - 128.0
    b = lab[..., 2] - 128.0
    chroma = np.sqrt(a * a + b * b)
    reference = max(float(np.median(chroma if view is None or not view.any() else chroma[view])), 4.0)
    grey = np.clip(1.0 - chroma / reference, 0.0, 1.0)
    lightness = lab[..., 0] / 255.0
    weight = np.clip((lightness - 0.08) / 0.17, 0.0, 1.0)
    return (weight * grey + (1.0 - weight) * 0.5).astype(np.float32)


def motion_maps(images_rgb: Sequence[Image]) -> list[Map]:
    """Per-frame change against the frames' per-pixel median, in [0, 1].

    The arms move between calibration frames while tissue, a phantom's rim or its grey
    patches stay nearly put, so the median over frames is the scene without the arms and
    the change is where they were. It is normalised over all frames together, so that
    frames without motion stay dark instead of amplifying noise. With fewer than three
    frames there is no median to speak of and the maps are zero.
    """
    if len(images_rgb) < 3:
        return [np.zeros(im.shape[:2], np.float32) for im in images_rgb]
    stack = np.stack([cv2.GaussianBlur(im.astype(np.float32), (0, 0), 1.0) for im in images_rgb])
    change = np.abs(stack - np.median(stack, axis=0)).mean(axis=3)
    scale = max(float(np.percentile(change, 99)), 1.0)
    return list(np.clip(change / scale, 0.0, 1.0).astype(np.float32))


def colour_bins(image_rgb: Image) -> NDArray[np.int32]:
    """Index of each pixel's cell in a _BINS^3 RGB histogram."""
    q = (image_rgb.astype(np.int32) * _BINS) // 256
    return np.asarray((q[..., 0] * _BINS + q[..., 1]) * _BINS + q[..., 2], np.int32)


def colour_model(
    bins: Sequence[NDArray[np.int32]],
    foreground: Sequence[NDArray[np.bool_]],
    background: Sequence[NDArray[np.bool_]],
) -> NDArray[np.float32]:
    """Log-likelihood ratio per colour cell, pooled over frames, clipped to [-4, 4]."""
    n = _BINS**3
    fg = np.ones(n) * 0.5
    bg = np.ones(n) * 0.5
    for b, f, g in zip(bins, foreground, background, strict=True):
        fg += np.bincount(b[f], minlength=n)
        bg += np.bincount(b[g], minlength=n)
    llr = np.log(fg / fg.sum()) - np.log(bg / bg.sum())
    return np.clip(llr, -4.0, 4.0).astype(np.float32)


def likelihood_from_model(bins: NDArray[np.int32], llr: NDArray[np.float32]) -> Map:
    """Tool probability map in [0, 1] (logistic of the log-likelihood ratio)."""
    return (1.0 / (1.0 + np.exp(-llr[bins]))).astype(np.float32)


def _resample(tube: Tube, spacing_mm: float) -> tuple[Array, Array]:
    """Centreline points and unit tangents every `spacing_mm` of arc length."""
    seg = np.linalg.norm(np.diff(tube.points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(np.ceil(s[-1] / spacing_mm)) + 1)
    at = np.linspace(0.0, s[-1], n)
    points = np.stack([np.interp(at, s, tube.points[:, k]) for k in range(3)], axis=1)
    tangents = np.stack([np.interp(at, s, tube.tangents[:, k]) for k in range(3)], axis=1)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    return points, tangents


def shows_any(T_cam_robot: Array, points_robot: Array, camera: Camera, near_mm: float = 1.0) -> bool:
    """Whether any of the points (n, 3), robot frame, projects into the image in front of the lens."""
    p = points_robot @ T_cam_robot[:3, :3].T + T_cam_robot[:3, 3]
    front = p[:, 2] > near_mm
    if not front.any():
        return False
    z = p[front, 2]
    u = camera.fx * p[front, 0] / z + camera.cx
    v = camera.fy * p[front, 1] / z + camera.cy
    return bool(np.any((u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)))


class SampledMapScore:
    """The map score computed on probe points instead of rasterised silhouettes.

    Along each arm's centreline (every `spacing_mm`), probes sit across the projected tube
    (inside) and just beyond its projected edges (the ring). All frames share T, so one
    pose costs a handful of vectorised array operations for all frames together: about a
    hundred times cheaper than rendering, which is what lets the coarse search try
    thousands of poses. A frame's contrast is weighted by the share of its inside probes
    that fall in the image, so poses that push the arms out of view gain nothing. `view`
    (the maps' grid; None: all of it) is where the image shows the scene: a probe beyond it
    counts as out of the image, so a pose gains nothing by covering an image circle's black
    border or a blacked-out corner.
    """

    _INSIDE = np.array([-0.7, -0.35, 0.0, 0.35, 0.7])

    def __init__(self, maps: Sequence[Map], camera: Camera, tubes: Sequence[Sequence[Tube]],
                 ring_px: float, spacing_mm: float = 1.5, edge_px: float | None = None,
                 hidden_points_robot: Array | None = None, view: NDArray[np.bool_] | None = None):
        # Points that cannot be in view (the instrument channel exits): a pose that shows one
        # scores the minimum, -1.
        self.hidden = hidden_points_robot
        self.maps = np.stack(maps).astype(np.float32)
        self.camera = camera
        self.frame_count = len(maps)
        self.ring = np.array([0.5, 1.0]) * ring_px
        # Edge mode: probes just inside and just outside the projected edges, so a
        # projection thinner or wider than the tool gains nothing.
        self.edge = None if edge_px is None else np.array([0.5, 1.0]) * edge_px
        pts, tans, radius, frame = [], [], [], []
        for f, frame_tubes in enumerate(tubes):
            for tube in frame_tubes:
                p, t = _resample(tube, spacing_mm)
                pts.append(p)
                tans.append(t)
                radius.append(np.full(len(p), tube.radius_mm))
                frame.append(np.full(len(p), f))
        self.points = np.concatenate(pts)
        self.tangents = np.concatenate(tans)
        self.radius = np.concatenate(radius)
        self.frame = np.concatenate(frame).astype(np.int64)
        self.flat_maps = self.maps.reshape(-1)
        self.in_view = None if view is None else np.tile(view.reshape(-1), self.frame_count)
        self.frame_base = self.frame * (camera.width * camera.height)
        self._frame_of_probe: dict[int, NDArray[np.int64]] = {}
        per_point = len(self._INSIDE) if self.edge is None else 2 * len(self.edge)
        self.probes_per_frame = np.bincount(self.frame, minlength=self.frame_count) * per_point

    def __call__(self, T_cam_robot: Array) -> float:
        if self.hidden is not None and shows_any(T_cam_robot, self.hidden, self.camera):
            return -1.0
        return float(np.mean(self.frame_scores(T_cam_robot)))

    def frame_scores(self, T_cam_robot: Array) -> NDArray[np.float64]:
        cam = self.camera
        R, t = T_cam_robot[:3, :3], T_cam_robot[:3, 3]
        p = self.points @ R.T + t
        d = self.tangents @ R.T
        z = p[:, 2]
        front = z > 1.0 + self.radius
        z = np.where(front, z, 1e6)
        u = cam.fx * p[:, 0] / z + cam.cx
        v = cam.fy * p[:, 1] / z + cam.cy
        # Image-plane direction of the centreline: derivative of the projection along d.
        du = cam.fx * (d[:, 0] * z - p[:, 0] * d[:, 2])
        dv = cam.fy * (d[:, 1] * z - p[:, 1] * d[:, 2])
        norm = np.hypot(du, dv) + 1e-12
        nx, ny = -dv / norm, du / norm
        rho = 0.5 * (cam.fx + cam.fy) * self.radius / z
        if self.edge is None:
            inside_off = self._INSIDE[None, :] * rho[:, None]
            ring_off = np.concatenate([rho[:, None] + self.ring[None, :], -(rho[:, None] + self.ring[None, :])], axis=1)
        else:
            inner = np.maximum(rho[:, None] - self.edge[None, :], 0.0)
            inside_off = np.concatenate([inner, -inner], axis=1)
            outer = rho[:, None] + self.edge[None, :]
            ring_off = np.concatenate([outer, -outer], axis=1)
        inside = self._gather(u, v, nx, ny, inside_off, front)
        ring = self._gather(u, v, nx, ny, ring_off, front)
        sum_in, count_in = inside
        sum_ring, count_ring = ring
        with np.errstate(invalid="ignore", divide="ignore"):
            contrast = sum_in / count_in - sum_ring / count_ring
            visible = count_in / np.maximum(self.probes_per_frame, 1)
        ok = (count_in > 0) & (count_ring > 0)
        return np.where(ok, contrast * visible, 0.0)

    def _gather(self, u: Array, v: Array, nx: Array, ny: Array, offsets: Array,
                front: NDArray[np.bool_]) -> tuple[Array, Array]:
        w, h = self.camera.width, self.camera.height
        # +0.5 then truncation rounds to the nearest pixel for everything that can be in view.
        x = (u[:, None] + offsets * nx[:, None] + 0.5).astype(np.int32)
        y = (v[:, None] + offsets * ny[:, None] + 0.5).astype(np.int32)
        ok = (x >= 0) & (x < w) & (y >= 0) & (y < h) & front[:, None]
        flat = (self.frame_base[:, None] + y * w + x)[ok]
        frame = self.frame_of_probe(offsets.shape[1])[ok]
        if self.in_view is not None:
            seen = self.in_view[flat]
            flat, frame = flat[seen], frame[seen]
        values = self.flat_maps[flat]
        sums = np.bincount(frame, weights=values, minlength=self.frame_count)
        counts = np.bincount(frame, minlength=self.frame_count).astype(np.float64)
        return sums.astype(np.float64), counts

    def frame_of_probe(self, per_point: int) -> NDArray[np.int64]:
        cached = self._frame_of_probe.get(per_point)
        if cached is None:
            cached = np.repeat(self.frame[:, None], per_point, axis=1)
            self._frame_of_probe[per_point] = cached
        return cached
