"""Projection and lens distortion.

The engine works on undistorted frames (the pinhole model of the paper) and maps every mask
it returns back onto the raw pixel grid of the uploaded frames, which is what a labelling
tool shows. Barrel distortion squeezes a wider field of view into the raw frame, so the
undistorted grid is padded until every raw pixel lands inside it: nothing at the raw
frame's border is lost.

The lens is OpenCV's model (k1, k2, p1, p2, k3). Its forward direction (a ray to a raw
pixel) is a closed form; the inverse (a raw pixel to its ray) is solved by Newton's method
against that closed form, to a small fraction of a pixel everywhere. A strong barrel
polynomial turns back beyond some radius (its "monotonic radius"): raw pixels no ray within
that radius reaches, e.g. the corners of a wide-angle frame beyond its image circle, have no
ray and are marked invalid; they are never folded onto rays on the other side of the turn.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from .surgery import Camera

Array = NDArray[np.float64]
RemapTable = tuple[NDArray[np.float32], NDArray[np.float32]]

# Where a remap table sends a pixel that has no counterpart: far outside any grid, so that
# cv2.remap's constant border (0) answers it.
OUTSIDE = -10000.0
_NEWTON_STEPS = 60
_RESIDUAL_TOLERANCE = 1e-9  # normalised image units: about 1e-6 px at f = 1000 px


def project_points(camera: Camera, p_cam: Array) -> Array:
    """Pinhole projection (no distortion) of camera-frame points (n, 3) -> pixels (n, 2)."""
    z = p_cam[:, 2]
    return np.stack([camera.fx * p_cam[:, 0] / z + camera.cx, camera.fy * p_cam[:, 1] / z + camera.cy], axis=1)


def distort_normalised(xy: Array, distortion: Sequence[float]) -> Array:
    """OpenCV's lens model, forward: undistorted normalised coordinates (n, 2) -> distorted (n, 2)."""
    k1, k2, p1, p2, k3 = (float(d) for d in distortion)
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=1)


def _distortion_jacobian(xy: Array, distortion: Sequence[float]) -> tuple[Array, Array, Array, Array]:
    """d(distorted)/d(undistorted) of `distort_normalised`, per point: (j11, j12, j21, j22)."""
    k1, k2, p1, p2, k3 = (float(d) for d in distortion)
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = 2.0 * (k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2))  # d(radial)/dx = dradial * x
    j11 = radial + dradial * x * x + 2.0 * p1 * y + 6.0 * p2 * x
    j12 = dradial * x * y + 2.0 * p1 * x + 2.0 * p2 * y
    j21 = dradial * x * y + 2.0 * p1 * x + 2.0 * p2 * y
    j22 = radial + dradial * y * y + 6.0 * p1 * y + 2.0 * p2 * x
    return j11, j12, j21, j22


def monotonic_radius(distortion: Sequence[float]) -> float:
    """The undistorted radius (normalised) up to which the radial part of the lens model,
    r (1 + k1 r^2 + k2 r^4 + k3 r^6), keeps growing; inf when it always grows."""
    k1, k2, _, _, k3 = (float(d) for d in distortion)
    # d/dr of the radial model, as a polynomial in u = r^2: 1 + 3 k1 u + 5 k2 u^2 + 7 k3 u^3.
    coefficients = [7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0]
    while coefficients and coefficients[0] == 0.0:
        coefficients.pop(0)
    roots = np.roots(coefficients) if len(coefficients) > 1 else np.array([])
    real = [float(r.real) for r in roots if abs(r.imag) <= 1e-12 * max(1.0, abs(r)) and r.real > 0.0]
    return math.sqrt(min(real)) if real else math.inf


def _invertible(xy: Array, distortion: Sequence[float], r_max: float) -> NDArray[np.bool_]:
    """Undistorted points where the model is one-to-one: inside the monotonic radius, with a
    Jacobian that keeps orientation."""
    j11, j12, j21, j22 = _distortion_jacobian(xy, distortion)
    r = np.hypot(xy[:, 0], xy[:, 1])
    ok: NDArray[np.bool_] = (r < r_max) & (j11 * j22 - j12 * j21 > 0.0)
    return ok


def _newton_step(x: Array, y: Array, xd: Array, yd: Array, distortion: Sequence[float]) -> tuple[Array, Array, Array]:
    """One Newton step of the inverse lens model: new x, new y and the residual before it."""
    k1, k2, p1, p2, k3 = (float(d) for d in distortion)
    xx, yy, xy = x * x, y * y, x * y
    r2 = xx + yy
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = 2.0 * (k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2))
    ex = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * xx) - xd
    ey = y * radial + p1 * (r2 + 2.0 * yy) + 2.0 * p2 * xy - yd
    j11 = radial + dradial * xx + 2.0 * p1 * y + 6.0 * p2 * x
    j12 = dradial * xy + 2.0 * p1 * x + 2.0 * p2 * y
    j22 = radial + dradial * yy + 6.0 * p1 * y + 2.0 * p2 * x
    det = j11 * j22 - j12 * j12  # the Jacobian is symmetric
    det = np.where(np.abs(det) < 1e-12, np.copysign(1e-12, det), det)
    return x - (j22 * ex - j12 * ey) / det, y - (j11 * ey - j12 * ex) / det, np.maximum(np.abs(ex), np.abs(ey))


def undistort_normalised(xy_d: Array, distortion: Sequence[float]) -> tuple[Array, NDArray[np.bool_]]:
    """OpenCV's lens model, inverted: distorted normalised coordinates (n, 2) -> undistorted
    (n, 2) and whether each has one (n,).

    Newton's method on the forward model, from the distorted point itself (for a barrel or
    pincushion lens the iterates then approach the root from the monotonic side). A point is
    valid when the forward model maps its answer back to it within 1e-9 and the answer lies
    where the model is one-to-one; invalid points come back as NaN.
    """
    r_max = monotonic_radius(distortion)
    target = np.asarray(xy_d, dtype=np.float64)
    x, y = target[:, 0].copy(), target[:, 1].copy()
    active = np.flatnonzero(np.isfinite(target).all(axis=1))
    xa, ya = x[active], y[active]
    for _ in range(_NEWTON_STEPS):
        if active.size == 0:
            break
        xn, yn, error = _newton_step(xa, ya, target[active, 0], target[active, 1], distortion)
        if math.isfinite(r_max):
            # A step past the turn would land on the fold's far side: stop halfway to it. A
            # point already pinned against the turn has no ray (it lies beyond the image circle).
            r_old = np.hypot(xa, ya)
            r_new = np.hypot(xn, yn)
            over = r_new >= r_max
            shrink = np.where(over, 0.5 * (r_old + r_max) / np.maximum(r_new, 1e-300), 1.0)
            xn, yn = xn * shrink, yn * shrink
            pinned = over & (r_old > (1.0 - 1e-9) * r_max)
            x[active[pinned]] = np.nan
            error[pinned] = 0.0
        x[active], y[active] = xn, yn
        # Points whose residual was already at rounding level are done (their step was ~0).
        moving = error >= 1e-14
        active, xa, ya = active[moving], xn[moving], yn[moving]
    xy = np.stack([x, y], axis=1)
    residual = np.abs(distort_normalised(xy, distortion) - target).max(axis=1)
    valid = np.isfinite(residual) & (residual < _RESIDUAL_TOLERANCE)
    valid[valid] = _invertible(xy[valid], distortion, r_max)
    xy[~valid] = np.nan
    return xy, valid


def project_points_distorted(camera: Camera, p_cam: Array) -> tuple[Array, NDArray[np.bool_]]:
    """Camera-frame points (n, 3) through the lens onto the raw grid: pixels (n, 2) and
    whether each is seen (n,): in front of the lens and where the lens model is one-to-one."""
    z = p_cam[:, 2]
    front = z > 1e-9
    xy = np.where(front[:, None], p_cam[:, :2] / np.where(front, z, 1.0)[:, None], 0.0)
    seen = front
    if camera.has_distortion:
        seen = front & _invertible(xy, camera.distortion, monotonic_radius(camera.distortion))
        xy = distort_normalised(xy, camera.distortion)
    pix = np.stack([camera.fx * xy[:, 0] + camera.cx, camera.fy * xy[:, 1] + camera.cy], axis=1)
    return pix, seen


@dataclass(frozen=True)
class LensMaps:
    """The undistorted (pinhole, padded) grid of a distorted camera and the remap tables
    between it and the raw grid.

    `undistorted` is the pinhole camera of the undistorted grid: same focal lengths, the
    principal point shifted by the padding. `raw_to_undistorted` (undistorted-grid sized)
    tells each undistorted pixel where to sample the raw frame; `undistorted_to_raw`
    (raw-grid sized) tells each raw pixel where it lies on the undistorted grid. Pixels with
    no counterpart (beyond the lens model's monotonic radius) hold `OUTSIDE` in both;
    `raw_valid` (raw-grid sized) is False at the raw ones.
    """

    undistorted: Camera
    raw_to_undistorted: RemapTable
    undistorted_to_raw: RemapTable
    raw_valid: NDArray[np.bool_]


def lens_maps(camera: Camera) -> LensMaps | None:
    """None when the camera has no distortion (both grids are the same).

    The maps of the last few cameras are kept (read-only): every calibration, labelling and
    export of a surgery asks for the same ones.
    """
    if not camera.has_distortion:
        return None
    return _lens_maps(replace(camera, field_of_view=None))  # the field of view changes no ray


@lru_cache(maxsize=8)
def _lens_maps(camera: Camera) -> LensMaps:
    K = camera.K
    D = np.array(camera.distortion, dtype=np.float64)
    xs, ys = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    xy_d = np.stack([(xs.ravel() - camera.cx) / camera.fx, (ys.ravel() - camera.cy) / camera.fy], axis=1)
    xy_u, valid_flat = undistort_normalised(xy_d, camera.distortion)
    u = (xy_u[:, 0] * camera.fx + camera.cx).reshape(camera.height, camera.width)
    v = (xy_u[:, 1] * camera.fy + camera.cy).reshape(camera.height, camera.width)
    valid = valid_flat.reshape(camera.height, camera.width)
    if not valid.any():
        u = v = np.zeros((1, 1))
    # Pad (symmetrically about the raw frame) until every valid raw pixel lands on the grid.
    pad_x = max(0, math.ceil(max(-np.nanmin(u), np.nanmax(u) - (camera.width - 1)))) + 2
    pad_y = max(0, math.ceil(max(-np.nanmin(v), np.nanmax(v) - (camera.height - 1)))) + 2
    grid = Camera(
        width=camera.width + 2 * pad_x,
        height=camera.height + 2 * pad_y,
        fx=camera.fx,
        fy=camera.fy,
        cx=camera.cx + pad_x,
        cy=camera.cy + pad_y,
    )
    map1, map2 = cv2.initUndistortRectifyMap(K, D, None, grid.K, (grid.width, grid.height), cv2.CV_32FC1)
    gx, gy = np.meshgrid(
        (np.arange(grid.width, dtype=np.float64) - grid.cx) / grid.fx,
        (np.arange(grid.height, dtype=np.float64) - grid.cy) / grid.fy,
    )
    folded = ~_invertible(
        np.stack([gx.ravel(), gy.ravel()], axis=1), camera.distortion, monotonic_radius(camera.distortion)
    ).reshape(grid.height, grid.width)
    map1[folded] = OUTSIDE
    map2[folded] = OUTSIDE
    to_raw_x = np.where(valid, u + pad_x, OUTSIDE).astype(np.float32)
    to_raw_y = np.where(valid, v + pad_y, OUTSIDE).astype(np.float32)
    for table in (map1, map2, to_raw_x, to_raw_y, valid):
        table.flags.writeable = False
    return LensMaps(
        undistorted=grid, raw_to_undistorted=(map1, map2), undistorted_to_raw=(to_raw_x, to_raw_y), raw_valid=valid
    )


def working_camera(camera: Camera, maps: LensMaps | None) -> Camera:
    """The pinhole camera of the grid the engine works on."""
    return camera if maps is None else maps.undistorted


def undistort_frame(frame: NDArray[np.uint8], maps: LensMaps | None) -> NDArray[np.uint8]:
    """Raw frame -> undistorted frame on the padded pinhole grid (border pixels replicated
    where the padding sees beyond the raw frame)."""
    if maps is None:
        return frame
    m1, m2 = maps.raw_to_undistorted
    return cv2.remap(frame, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def mask_to_raw(mask: NDArray[np.uint8], maps: LensMaps | None) -> NDArray[np.uint8]:
    """A mask on the undistorted grid -> the same mask on the raw grid (0 where the raw
    pixel has no ray)."""
    if maps is None:
        return mask
    m1, m2 = maps.undistorted_to_raw
    return cv2.remap(mask, m1, m2, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def mask_to_undistorted(mask: NDArray[np.uint8], maps: LensMaps | None) -> NDArray[np.uint8]:
    """A mask on the raw grid -> the undistorted grid (e.g. ground truth for evaluation)."""
    if maps is None:
        return mask
    m1, m2 = maps.raw_to_undistorted
    return cv2.remap(mask, m1, m2, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def visible_pixels(camera: Camera) -> NDArray[np.bool_] | None:
    """(H, W) True at the raw pixels that show the scene: inside the camera's field of view
    and with a ray through its lens model; None when every pixel does (kept read-only, like
    the lens maps)."""
    if camera.field_of_view is None and not camera.has_distortion:
        return None
    return _visible_pixels(camera)


@lru_cache(maxsize=8)
def _visible_pixels(camera: Camera) -> NDArray[np.bool_]:
    maps = lens_maps(camera)
    visible = np.ones((camera.height, camera.width), bool) if maps is None else maps.raw_valid.copy()
    if camera.field_of_view is not None:
        visible &= camera.field_of_view.mask(camera.width, camera.height)
    visible.flags.writeable = False
    return visible


def working_view(camera: Camera, maps: LensMaps | None) -> NDArray[np.bool_] | None:
    """(h, w) of the working grid (`working_camera`): True where it shows a visible raw
    pixel, False beyond the field of view and on the padding past the raw frame's edge;
    None when every pixel of the grid does."""
    visible = visible_pixels(camera)
    if visible is None:
        return None
    on_grid = mask_to_undistorted(visible.astype(np.uint8), maps)
    view: NDArray[np.bool_] = on_grid.astype(bool)
    return view


def keep_in_view(mask: NDArray[np.uint8], camera: Camera) -> NDArray[np.uint8]:
    """A raw-grid mask with every pixel outside the camera's view cleared: no label, mask or
    export covers pixels that show nothing."""
    visible = visible_pixels(camera)
    if visible is None:
        return mask
    return np.where(visible, mask, np.zeros((), mask.dtype)).astype(mask.dtype)


def resized_view(view: NDArray[np.bool_] | None, camera: Camera) -> NDArray[np.bool_] | None:
    """A working-grid view resized to a scaled camera's grid (a pixel is in view when most of
    what it covers is)."""
    if view is None:
        return None
    small = cv2.resize(view.astype(np.float32), (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    resized: NDArray[np.bool_] = small >= 0.5
    return resized
