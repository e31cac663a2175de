"""Mesh silhouettes with pyrender: arbitrary tool meshes, and a cross-check of the rasteriser.

Rendering is headless (EGL, or OSMesa when `PYOPENGL_PLATFORM=osmesa` is set). pyrender and
trimesh are imported inside the functions that need them, so importing the engine never needs
OpenGL, nor pays trimesh's ~0.5 s import.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import RenderBackendUnavailable
from ..surgery import Camera
from .raster import Tube

if TYPE_CHECKING:
    import trimesh

Array = NDArray[np.float64]

# Near plane in mm: parts closer to the lens than this (or behind it) are not drawn.
ZNEAR_MM = 0.5
ZFAR_MM = 1e5
# OpenGL looks down -z with y up; OpenCV looks down +z with y down.
_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])
_INSTALL_HINT = (
    "install a headless OpenGL library: `apt-get install libegl1 libegl-mesa0 "
    "libgl1-mesa-dri libgbm1` (or run scripts/setup.sh)"
)


def tube_mesh(tube: Tube, segments: int = 32) -> trimesh.Trimesh:
    """A closed mesh of the tube: rings of `segments` vertices at each centreline sample,
    joined along the backbone and capped at both ends.

    The rings are oriented by parallel transport along the centreline (each ring's frame is
    the previous one turned by the rotation between the two tangents), so the surface does
    not twist where independent per-sample frames would flip.
    """
    points = np.asarray(tube.points, dtype=np.float64)
    tangents = np.asarray(tube.tangents, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
        raise ValueError(f"tube.points must be (n >= 2, 3), got shape {points.shape}")
    if tangents.shape != points.shape:
        raise ValueError(f"tube.tangents must match tube.points {points.shape}, got shape {tangents.shape}")
    if segments < 3:
        raise ValueError(f"segments must be at least 3, got {segments}")
    if not tube.radius_mm > 0:
        raise ValueError(f"tube.radius_mm must be positive, got {tube.radius_mm}")
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(tangents))):
        raise ValueError("tube.points and tube.tangents must be finite")
    norms = np.linalg.norm(tangents, axis=1, keepdims=True)
    if np.any(norms < 1e-12):
        raise ValueError("tube.tangents must be non-zero")
    import trimesh

    t = tangents / norms
    u = _parallel_transport_normals(t)
    v = np.cross(t, u)

    n = len(points)
    angles = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    offsets = np.cos(angles)[None, :, None] * u[:, None, :] + np.sin(angles)[None, :, None] * v[:, None, :]
    rings = points[:, None, :] + tube.radius_mm * offsets  # (n, segments, 3)
    vertices = np.concatenate([rings.reshape(-1, 3), points[[0, -1]]], axis=0)

    # Ring k, angle j is vertex k * segments + j; angles run counter-clockwise about t, so
    # (a, b, c) below winds outwards.
    j = np.arange(segments)
    j1 = (j + 1) % segments
    k = np.arange(n - 1)[:, None] * segments
    a, b = k + j, k + j1
    c, d = a + segments, b + segments
    side = np.concatenate([np.stack([a, b, d], axis=-1).reshape(-1, 3), np.stack([a, d, c], axis=-1).reshape(-1, 3)])
    start, end = n * segments, n * segments + 1
    last = (n - 1) * segments
    cap0 = np.stack([np.full(segments, start), j1, j], axis=1)
    cap1 = np.stack([np.full(segments, end), last + j, last + j1], axis=1)
    faces = np.concatenate([side, cap0, cap1]).astype(np.int64)
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def _parallel_transport_normals(t: Array) -> Array:
    """Unit normals (n, 3) to the unit tangents `t`, each carried to the next sample by the
    minimal rotation between the two tangents."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(t[0, 0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    first = np.cross(t[0], helper)
    # For w normal to a, the rotation taking a to b maps w to w - (b.w) / (1 + a.b) (a + b).
    denominators = (1.0 + np.einsum("ij,ij->i", t[:-1], t[1:])).tolist()
    sums = (t[:-1] + t[1:]).tolist()
    rows = t.tolist()
    w = (first / np.linalg.norm(first)).tolist()
    out = [w]
    for i in range(1, len(rows)):
        b = rows[i]
        bw = b[0] * w[0] + b[1] * w[1] + b[2] * w[2]
        if denominators[i - 1] > 1e-12:  # else the tangent reverses: keep w, project below
            f = bw / denominators[i - 1]
            a_b = sums[i - 1]
            w = [w[0] - f * a_b[0], w[1] - f * a_b[1], w[2] - f * a_b[2]]
            bw = b[0] * w[0] + b[1] * w[1] + b[2] * w[2]
        # Keep w on b's normal plane and of unit length despite rounding.
        w = [w[0] - bw * b[0], w[1] - bw * b[1], w[2] - bw * b[2]]
        norm = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) ** 0.5
        w = [w[0] / norm, w[1] / norm, w[2] / norm]
        out.append(w)
    return np.array(out)


def _import_pyrender() -> Any:
    # PyOpenGL picks its platform once, when first imported; without a display only EGL
    # (or OSMesa, if the user chose it) can make a context. A user's choice is kept.
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    try:
        import pyrender
    except Exception as exc:  # ImportError, OSError, ...: whatever the GL loader raises
        raise RenderBackendUnavailable(
            f"pyrender cannot load OpenGL ({type(exc).__name__}: {exc}); {_INSTALL_HINT}"
        ) from exc
    return pyrender


class MeshRenderer:
    """An offscreen pyrender context for silhouettes, re-used across frames.

    Creating the context costs ~0.4 s; a 760x570 frame ~10-20 ms on Mesa's llvmpipe (CPU).
    Use it as a context manager, or call `close()`. A camera of another size resizes the
    framebuffer. Use each renderer from one thread at a time.

    Raises:
        RenderBackendUnavailable: no OpenGL library, or no context could be created.
    """

    def __init__(self, width: int, height: int) -> None:
        self._renderer: Any = None
        if width < 1 or height < 1:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        self._pyrender = _import_pyrender()
        platform = os.environ.get("PYOPENGL_PLATFORM")
        try:
            self._renderer = self._pyrender.OffscreenRenderer(width, height)
        except Exception as exc:  # the platforms raise ValueError, RuntimeError, GLError, ...
            raise RenderBackendUnavailable(
                f"pyrender cannot create an offscreen OpenGL context with "
                f"PYOPENGL_PLATFORM={platform} ({type(exc).__name__}: {exc}); {_INSTALL_HINT}"
            ) from exc

    def __enter__(self) -> MeshRenderer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        # Before pyrender's own __del__, whose delete() would end the other contexts too.
        with contextlib.suppress(Exception):
            self.close()

    def close(self) -> None:
        """Free the OpenGL context (safe to call twice)."""
        renderer, self._renderer = self._renderer, None
        if renderer is None:
            return
        platform = renderer._platform
        display = getattr(platform, "_egl_display", None)
        if display is None:
            renderer.delete()
            return
        # pyrender's delete() ends in eglTerminate, and the EGL display is one per process:
        # that would kill every other MeshRenderer's context. Free only our own.
        from OpenGL import EGL

        platform.make_current()
        renderer._renderer.delete()
        EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)
        EGL.eglDestroyContext(display, platform._egl_context)
        renderer._renderer = renderer._platform = None  # its __del__ now has nothing to free

    def render(
        self,
        meshes_in_robot_frame: Sequence[trimesh.Trimesh],
        camera: Camera,
        T_cam_robot: Array,
    ) -> NDArray[np.uint8]:
        """Silhouette (camera.height, camera.width) uint8: 1 where any mesh is seen, else 0.

        Pixels are lit when their centre is covered (no antialiasing), as in OpenCV's
        convention for `camera`. Parts nearer than `ZNEAR_MM` are clipped.
        """
        if self._renderer is None:
            raise RuntimeError("MeshRenderer is closed")
        T = np.asarray(T_cam_robot, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_cam_robot must be a 4x4 transform, got shape {T.shape}")
        pr = self._pyrender
        scene = pr.Scene(bg_color=np.zeros(4), ambient_light=np.zeros(3))
        # pyrender puts the window's pixel centres at +0.5; OpenCV at 0.
        gl_camera = pr.IntrinsicsCamera(
            fx=camera.fx,
            fy=camera.fy,
            cx=camera.cx + 0.5,
            cy=camera.cy + 0.5,
            znear=ZNEAR_MM,
            zfar=ZFAR_MM,
        )
        # Vertices go to the camera frame here, in float64: GL would compose in float32.
        scene.add(gl_camera, pose=_GL_FROM_CV)
        R, t = T[:3, :3], T[:3, 3]
        seg: dict[Any, tuple[int, int, int]] = {}
        for m in meshes_in_robot_frame:
            if len(m.faces) == 0:
                continue
            faces = np.asarray(m.faces, dtype=np.uint32)
            # SEG always culls back faces (it ignores doubleSided): draw both windings, so
            # that the inner wall fills in where the near plane cuts a mesh open.
            # A bare primitive, as SEG needs positions only; from_trimesh would compute
            # normals and read bounds (np.infty, gone in numpy 2).
            primitive = pr.Primitive(
                positions=(np.asarray(m.vertices, dtype=np.float64) @ R.T + t).astype(np.float32),
                indices=np.concatenate([faces, faces[:, ::-1]]),
            )
            node = scene.add(pr.Mesh([primitive]))
            seg[node] = (255, 255, 255)
        if camera.width != self._renderer.viewport_width:
            self._renderer.viewport_width = camera.width
        if camera.height != self._renderer.viewport_height:
            self._renderer.viewport_height = camera.height
        color, _ = self._renderer.render(scene, flags=pr.RenderFlags.SEG, seg_node_map=seg)
        return (np.asarray(color)[..., 0] > 127).astype(np.uint8)

    def render_tubes(
        self, tubes: Sequence[Tube], camera: Camera, T_cam_robot: Array, segments: int = 32
    ) -> NDArray[np.uint8]:
        """`render` of the tubes' meshes: the same silhouette `rasterize_tubes` draws."""
        return self.render([tube_mesh(t, segments) for t in tubes], camera, T_cam_robot)
