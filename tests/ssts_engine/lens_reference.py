"""An independent model of the lens for tests: OpenCV's forward distortion formula written
out, and masks on the raw grid by sending a fine pinhole silhouette forward through it."""

from __future__ import annotations

import math

import numpy as np

from ssts_engine.render import Tube, rasterize_tubes
from ssts_engine.surgery import Camera


def forward_px(camera: Camera, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's distortion (Brown-Conrady, docs of cv::projectPoints), pinhole pixel -> raw pixel."""
    k1, k2, p1, p2, k3 = camera.distortion
    x = (u - camera.cx) / camera.fx
    y = (v - camera.cy) / camera.fy
    r2 = x**2 + y**2
    gain = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * gain + 2 * p1 * x * y + p2 * (r2 + 2 * x**2)
    yd = y * gain + p1 * (r2 + 2 * y**2) + 2 * p2 * x * y
    return camera.fx * xd + camera.cx, camera.fy * yd + camera.cy


def forward_det(camera: Camera, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The forward model's Jacobian determinant (raw px per pinhole px), by central differences."""
    h = 1e-3
    du_x, dv_x = (a - b for a, b in zip(forward_px(camera, u + h, v), forward_px(camera, u - h, v), strict=True))
    du_y, dv_y = (a - b for a, b in zip(forward_px(camera, u, v + h), forward_px(camera, u, v - h), strict=True))
    det: np.ndarray = (du_x * dv_y - du_y * dv_x) / (2 * h) ** 2
    return det


def turn(distortion: tuple[float, ...]) -> tuple[float, float]:
    """Where the radial polynomial r (1 + k1 r^2 + k2 r^4 + k3 r^6) stops growing, by dense
    sampling: (undistorted radius, distorted radius there); (inf, inf) if it never does."""
    k1, k2, _, _, k3 = distortion
    r = np.linspace(0.0, 3.0, 300_001)
    g = r * (1 + k1 * r**2 + k2 * r**4 + k3 * r**6)
    falling = np.flatnonzero(np.diff(g) <= 0)
    if falling.size == 0:
        return math.inf, math.inf
    return float(r[falling[0]]), float(g[falling[0]])


SPLAT = 3  # samples per undistorted pixel and axis in the reference


def reference_masks(
    cam: Camera, tubes: list[Tube], T_cam_robot: np.ndarray | None = None
) -> tuple[list[np.ndarray], np.ndarray]:
    """Each tube's mask on the raw grid by projecting through the lens: a pinhole silhouette
    SPLAT times finer than the raw grid, every sample where the lens is one-to-one sent
    forward by the formula above to the raw pixel it lands in; a raw pixel is tool when most
    of the samples landing in it are. Also returns the raw pixels that some sample reaches."""
    r_turn, _ = turn(cam.distortion)
    # How far out (undistorted) the raw frame reaches, from the radial part alone, with a margin.
    k1, k2, _, _, k3 = cam.distortion
    r = np.linspace(0.0, min(r_turn, 3.0), 30_001)
    radial = 1 + k1 * r**2 + k2 * r**4 + k3 * r**6
    corner = math.hypot(max(cam.cx, cam.width - 1 - cam.cx) / cam.fx, max(cam.cy, cam.height - 1 - cam.cy) / cam.fy)
    beyond = np.flatnonzero(r * radial >= 1.05 * corner)
    reach = float(r[beyond[0]]) if beyond.size else float(r[-1])
    top = max(cam.cy, cam.height - 1 - cam.cy) / cam.fy
    reach_y = min(reach, 1.05 * top / float(radial[r <= reach].min()))
    f = SPLAT * cam.fx
    half_w = math.ceil(reach * f)
    half_h = math.ceil(reach_y * SPLAT * cam.fy)
    fine = Camera(
        width=2 * half_w + 1, height=2 * half_h + 1, fx=f, fy=SPLAT * cam.fy, cx=float(half_w), cy=float(half_h)
    )
    T = np.eye(4) if T_cam_robot is None else T_cam_robot
    silhouettes = [rasterize_tubes([t], fine, T) for t in tubes]
    total = np.zeros(cam.width * cam.height)
    hits = [np.zeros(cam.width * cam.height) for _ in tubes]
    for row0 in range(0, fine.height, 256):
        rows = np.arange(row0, min(row0 + 256, fine.height), dtype=np.float64)
        gu, gv = np.meshgrid(np.arange(fine.width, dtype=np.float64), rows)
        x, y = (gu - fine.cx) / fine.fx, (gv - fine.cy) / fine.fy
        u, v = cam.fx * x + cam.cx, cam.fy * y + cam.cy
        fu, fv = forward_px(cam, u, v)
        lens = (np.hypot(x, y) < r_turn) & (forward_det(cam, u, v) > 0)
        iu, iv = np.rint(fu).astype(np.int64), np.rint(fv).astype(np.int64)
        keep = lens & (iu >= 0) & (iu < cam.width) & (iv >= 0) & (iv < cam.height)
        where = (iv * cam.width + iu)[keep]
        total += np.bincount(where, minlength=total.size)
        for sil, hit in zip(silhouettes, hits, strict=True):
            hit += np.bincount(where, weights=sil[row0 : row0 + len(rows)][keep].astype(np.float64), minlength=hit.size)
    seen = (total > 0).reshape(cam.height, cam.width)
    return [((hit > 0.5 * total) & (total > 0)).reshape(cam.height, cam.width) for hit in hits], seen
