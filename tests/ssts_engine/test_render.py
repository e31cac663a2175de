"""Silhouettes: the analytic rasteriser against closed forms and against the pyrender backend."""

from __future__ import annotations

import gc
import math
import os
import subprocess
import sys
import textwrap
from collections.abc import Iterator

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from ssts_engine.errors import RenderBackendUnavailable
from ssts_engine.geometry import make_transform, transform_points
from ssts_engine.kinematics import ArmJoints, backbone, backbone_in_arm_frame
from ssts_engine.render.mesh import MeshRenderer, tube_mesh
from ssts_engine.render.raster import Tube, rasterize_tubes
from ssts_engine.surgery import Arm, Camera, JointNames

# The paper's 760x570 frames; f chosen so that a 3.2 mm arm at 20-80 mm is 88-22 px wide.
# An off-centre principal point exercises the pixel-centre conventions.
CAMERA = Camera(width=760, height=570, fx=550.0, fy=550.0, cx=381.2, cy=283.7)
ARM = Arm(
    name="left",
    # A channel exit beside the robot's origin, slightly turned: frames compose as in use.
    T_robot_arm=make_transform(Rotation.from_euler("y", 10, degrees=True).as_matrix(), np.array([4.0, -3.0, 0.0])),
    diameter_mm=3.2,
    bending_length_mm=20.0,
    tip_length_mm=6.0,
    joints=JointNames("rot", "ins", "bend"),
)
RADIUS = ARM.radius_mm


def _gl_required() -> bool:
    ci = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")
    return ci or os.environ.get("SSTS_REQUIRE_GL") == "1"


@pytest.fixture(scope="module")
def renderer() -> Iterator[MeshRenderer]:
    try:
        r = MeshRenderer(CAMERA.width, CAMERA.height)
    except RenderBackendUnavailable as exc:
        if _gl_required():
            pytest.fail(f"pyrender must run here (CI or SSTS_REQUIRE_GL=1 is set): {exc}")
        pytest.skip(f"no headless OpenGL on this machine: {exc}")
    with r:
        yield r


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = int(np.count_nonzero(a | b))
    return 1.0 if union == 0 else int(np.count_nonzero(a & b)) / union


def straight_tube(centre: np.ndarray, direction: np.ndarray, half_length: float) -> Tube:
    d = direction / np.linalg.norm(direction)
    return Tube(
        points=np.array([centre - half_length * d, centre + half_length * d]),
        tangents=np.array([d, d]),
        radius_mm=RADIUS,
    )


# -- random poses of one arm -------------------------------------------------------------------


def _in_image(p_cam: np.ndarray, margin: float) -> np.ndarray:
    z = p_cam[:, 2]
    safe = np.where(z > 1e-3, z, 1.0)
    u = CAMERA.fx * p_cam[:, 0] / safe + CAMERA.cx
    v = CAMERA.fy * p_cam[:, 1] / safe + CAMERA.cy
    inside = (u > margin) & (u < CAMERA.width - 1 - margin) & (v > margin) & (v < CAMERA.height - 1 - margin)
    return np.asarray((z > 1e-3) & inside)


def _clear_of_lens(p_cam: np.ndarray) -> bool:
    """The arm keeps 3 mm off the lens wherever it is within 4 mm of the lens plane: the
    endoscope's body is there. (How each renderer clips geometry that grazes the lens is
    test_near_plane_grazing_the_lens.)"""
    steps = np.linspace(0.0, 1.0, 20)[None, :, None]
    dense = (p_cam[:-1, None, :] + steps * (p_cam[1:, None, :] - p_cam[:-1, None, :])).reshape(-1, 3)
    near = dense[:, 2] < 4.0
    return bool(np.all(np.hypot(dense[near, 0], dense[near, 1]) > RADIUS + 3.0))


def random_pose(rng: np.random.Generator, kind: str) -> tuple[np.ndarray, ArmJoints, Tube]:
    """T_cam_robot, joints and tube of one arm, seen 'inside' the image, across its 'border',
    or coming from 'behind' the lens plane, beside the endoscope body."""
    while True:
        q = ArmJoints(
            rotation=float(rng.uniform(-math.pi, math.pi)),
            insertion=float(rng.uniform(0.0, 25.0)),
            bending=math.radians(float(rng.uniform(-120.0, 120.0))),
        )
        b = backbone(ARM, q)
        # The arm points away from the lens, up to 70 degrees off the optical axis.
        tilt = rng.normal(size=3)
        tilt[2] = 0.0
        tilt *= math.radians(float(rng.uniform(0.0, 70.0))) / np.linalg.norm(tilt)
        R = (
            Rotation.from_rotvec(tilt).as_matrix()
            @ Rotation.from_euler("z", rng.uniform(-math.pi, math.pi)).as_matrix()
        )
        if kind == "behind":
            angle, lateral = rng.uniform(0.0, 2 * math.pi), rng.uniform(6.0, 12.0)
            t = np.array([lateral * math.cos(angle), lateral * math.sin(angle), -rng.uniform(2.0, 20.0)])
        else:
            # Put a random backbone sample at a random depth, on a random pixel.
            z = rng.uniform(20.0, 80.0)
            if kind == "inside":
                u, v = rng.uniform(0.2, 0.8) * CAMERA.width, rng.uniform(0.2, 0.8) * CAMERA.height
            else:
                u = (rng.uniform(-0.1, 0.1) + rng.integers(2)) * CAMERA.width
                v = rng.uniform(0.0, 1.0) * CAMERA.height
                if rng.random() < 0.5:  # the top or bottom border instead
                    u, v = v / CAMERA.height * CAMERA.width, u / CAMERA.width * CAMERA.height
            target = np.array([(u - CAMERA.cx) / CAMERA.fx * z, (v - CAMERA.cy) / CAMERA.fy * z, z])
            t = target - R @ b.points[rng.integers(len(b.points))]
        T = make_transform(R, t)
        p = transform_points(T, b.points)
        if np.count_nonzero(_in_image(p, 10.0) & (p[:, 2] > 15.0)) < 3:
            continue  # too little of it in view
        if kind == "border" and _in_image(p, -5.0).all():
            continue
        if kind == "behind" and not (p[:, 2] < 0.0).any():
            continue
        if not _clear_of_lens(p):
            continue
        return T, q, Tube.from_backbone(b)


# -- tube_mesh -----------------------------------------------------------------------------


def test_tube_mesh_of_a_straight_tube_is_a_closed_prism() -> None:
    segments, length = 32, 30.0
    mesh = tube_mesh(straight_tube(np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.0, 0.5]), length / 2), segments)
    assert mesh.vertices.shape == (2 * segments + 2, 3)
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    # A regular n-gon of circumradius r has area n/2 r^2 sin(2 pi / n); positive: outward.
    expected = segments / 2 * RADIUS**2 * math.sin(2 * math.pi / segments) * length
    assert mesh.volume == pytest.approx(expected, rel=1e-9)


def test_tube_mesh_rings_lie_on_the_tube() -> None:
    b = backbone(ARM, ArmJoints(rotation=0.7, insertion=10.0, bending=1.3))
    segments = 24
    mesh = tube_mesh(Tube.from_backbone(b), segments)
    rings = mesh.vertices[: len(b.points) * segments].reshape(len(b.points), segments, 3)
    offsets = rings - b.points[:, None, :]
    assert_allclose(np.linalg.norm(offsets, axis=2), RADIUS, rtol=1e-12)
    assert_allclose(np.einsum("nkc,nc->nk", offsets, b.tangents), 0.0, atol=1e-12)
    assert mesh.is_watertight
    assert mesh.volume > 0


def _ring_frames(mesh_vertices: np.ndarray, tube: Tube, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Each ring's first direction u and v = t x u, from the mesh's vertices."""
    n = len(tube.points)
    u = (mesh_vertices[: n * segments : segments] - tube.points) / tube.radius_mm
    return u, np.cross(tube.tangents, u)


def test_tube_mesh_does_not_twist_along_a_bend() -> None:
    # An arm's backbone is planar: a frame carried without twist keeps its angle to the
    # bending plane's normal.
    rotation = 0.4
    b = backbone_in_arm_frame(ARM, ArmJoints(rotation=rotation, insertion=5.0, bending=2.8), bending_samples=64)
    tube = Tube.from_backbone(b)
    u, _ = _ring_frames(tube_mesh(tube, 16).vertices, tube, 16)
    binormal = np.array([-math.sin(rotation), math.cos(rotation), 0.0])
    assert_allclose(u @ binormal, u[0] @ binormal, atol=1e-12)


def test_tube_mesh_frames_are_rotation_minimising_on_a_space_curve() -> None:
    # A helix turns its Frenet frame about the tangent; the transported frame must not:
    # between samples, u may pick up no component along v beyond second order.
    s = np.linspace(0.0, 4 * math.pi, 200)
    points = np.stack([10 * np.cos(s), 10 * np.sin(s), 3 * s], axis=1)
    tangents = np.stack([-10 * np.sin(s), 10 * np.cos(s), np.full_like(s, 3.0)], axis=1)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    tube = Tube(points=points, tangents=tangents, radius_mm=RADIUS)
    u, v = _ring_frames(tube_mesh(tube, 8).vertices, tube, 8)
    turn = np.arccos(np.clip(np.sum(tangents[1:] * tangents[:-1], axis=1), -1.0, 1.0))
    twist = np.abs(np.sum(u[1:] * v[:-1], axis=1))
    assert np.all(twist <= turn**2)


@pytest.mark.parametrize(
    ("points", "tangents", "radius", "segments", "message"),
    [
        (np.zeros((1, 3)), np.ones((1, 3)), 1.0, 8, "n >= 2"),
        (np.zeros((3, 2)), np.ones((3, 2)), 1.0, 8, "n >= 2"),
        (np.zeros((3, 3)), np.ones((2, 3)), 1.0, 8, "must match"),
        (np.zeros((3, 3)), np.ones((3, 3)), 1.0, 2, "at least 3"),
        (np.zeros((3, 3)), np.ones((3, 3)), 0.0, 8, "positive"),
        (np.zeros((3, 3)), np.zeros((3, 3)), 1.0, 8, "non-zero"),
        (np.full((3, 3), np.nan), np.ones((3, 3)), 1.0, 8, "finite"),
    ],
)
def test_tube_mesh_rejects_bad_input(
    points: np.ndarray, tangents: np.ndarray, radius: float, segments: int, message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        tube_mesh(Tube(points=points, tangents=tangents, radius_mm=radius), segments)


# -- a straight tube against its closed-form projection ------------------------------------------


def _band(mask: np.ndarray, angle: float) -> tuple[float, float]:
    """Width and centre offset (px) of a band through (cx, cy) at `angle` in the image,
    over the 300 px of it around the principal point."""
    ys, xs = np.mgrid[0 : mask.shape[0], 0 : mask.shape[1]]
    dx, dy = xs - CAMERA.cx, ys - CAMERA.cy
    along = dx * math.cos(angle) + dy * math.sin(angle)
    across = -dx * math.sin(angle) + dy * math.cos(angle)
    sel = (np.abs(along) < 150.0) & (mask > 0)
    return float(np.count_nonzero(sel)) / 300.0, float(across[sel].mean())


def _band_width(depth: float) -> float:
    # The tangent planes from the lens to a cylinder of radius r whose axis passes at depth z,
    # parallel to the image: the silhouette edges are f r / sqrt(z^2 - r^2) off the axis.
    return 2.0 * CAMERA.fx * RADIUS / math.sqrt(depth**2 - RADIUS**2)


BANDS = [(z, a) for z in (20.0, 40.0, 80.0) for a in (3.0, 35.0, 80.0)]


@pytest.mark.parametrize(("depth", "angle_deg"), BANDS)
def test_rasteriser_straight_tube_matches_closed_form(depth: float, angle_deg: float) -> None:
    angle = math.radians(angle_deg)
    tube = straight_tube(np.array([0.0, 0.0, depth]), np.array([math.cos(angle), math.sin(angle), 0.0]), 300.0)
    width, offset = _band(rasterize_tubes([tube], CAMERA, np.eye(4)), angle)
    assert width == pytest.approx(_band_width(depth), abs=1.0)
    assert abs(offset) < 0.25


@pytest.mark.gl
@pytest.mark.parametrize(("depth", "angle_deg"), BANDS)
def test_mesh_straight_tube_matches_closed_form(renderer: MeshRenderer, depth: float, angle_deg: float) -> None:
    angle = math.radians(angle_deg)
    tube = straight_tube(np.array([0.0, 0.0, depth]), np.array([math.cos(angle), math.sin(angle), 0.0]), 300.0)
    # Enough segments that the polygon's shortfall (r (1 - cos(pi / n)) at most) is < 0.02 px.
    width, offset = _band(renderer.render_tubes([tube], CAMERA, np.eye(4), segments=128), angle)
    assert width == pytest.approx(_band_width(depth), abs=0.25)
    assert abs(offset) < 0.1


# -- the two backends agree --------------------------------------------------------------------

POSES_PER_KIND = 12


@pytest.mark.gl
@pytest.mark.parametrize("kind", ["inside", "border", "behind"])
def test_rasteriser_agrees_with_mesh_renderer(renderer: MeshRenderer, kind: str) -> None:
    rng = np.random.default_rng({"inside": 0, "border": 1, "behind": 2}[kind])
    ious, empty = [], 0
    for _ in range(POSES_PER_KIND):
        T_cam_robot, _, tube = random_pose(rng, kind)
        reference = renderer.render_tubes([tube], CAMERA, T_cam_robot)
        drawn = rasterize_tubes([tube], CAMERA, T_cam_robot)
        ious.append(iou(drawn > 0, reference > 0))
        empty += not reference.any() and not drawn.any()
        if kind == "border":
            edges = np.concatenate([reference[0], reference[-1], reference[:, 0], reference[:, -1]])
            assert edges.any() or not reference.any(), "a border pose must cross the border"
        if kind == "behind":
            assert (transform_points(T_cam_robot, tube.points)[:, 2] < 0).any()
    assert empty <= 1, f"{empty} of {POSES_PER_KIND} poses show nothing"
    assert min(ious) >= 0.97, f"IoU min {min(ious):.4f}, mean {np.mean(ious):.4f}: {np.round(ious, 4)}"


@pytest.mark.gl
def test_near_plane_grazing_the_lens(renderer: MeshRenderer) -> None:
    """A tube passing 0.6 mm off the lens, crossing its plane: the mesh renderer draws all of
    it from 0.5 mm in front of the lens on; the rasteriser drops what lies within
    1 mm + r = 2.6 mm of the lens plane along the centreline."""
    tube = straight_tube(np.array([0.0, -2.2, 1.0]), np.array([0.0, 0.6, 0.8]), 30.0)
    reference = renderer.render_tubes([tube], CAMERA, np.eye(4))
    assert iou(rasterize_tubes([tube], CAMERA, np.eye(4)) > 0, reference > 0) >= 0.97


# -- reduced resolution ---------------------------------------------------------------------


def _check_downscaled(full: np.ndarray, small: np.ndarray) -> None:
    """`small` (half size) against 2x2 blocks of `full`: same area, and exact on the blocks
    that the silhouette fully covers or misses."""
    h, w = small.shape
    coverage = full[: 2 * h, : 2 * w].reshape(h, 2, w, 2).mean(axis=(1, 3))
    area = max(int(np.count_nonzero(small)), 1)
    assert 4 * np.count_nonzero(small) == pytest.approx(np.count_nonzero(full), rel=0.02)
    wrong = np.count_nonzero((coverage == 1) & (small == 0)) + np.count_nonzero((coverage == 0) & (small > 0))
    assert wrong <= 2 + 0.002 * area
    assert iou(small > 0, coverage >= 0.5) >= 0.95


def test_rasteriser_at_half_resolution_matches_downscaled_full_resolution() -> None:
    rng = np.random.default_rng(3)
    half = CAMERA.scaled(0.5)
    assert (half.width, half.height) == (380, 285)
    for _ in range(6):
        T, _, tube = random_pose(rng, "inside")
        _check_downscaled(rasterize_tubes([tube], CAMERA, T), rasterize_tubes([tube], half, T))


@pytest.mark.gl
def test_mesh_renderer_at_half_resolution_matches_downscaled_full_resolution(renderer: MeshRenderer) -> None:
    rng = np.random.default_rng(4)
    half = CAMERA.scaled(0.5)
    for _ in range(6):
        T, _, tube = random_pose(rng, "inside")
        # One renderer for both sizes: it resizes its framebuffer.
        small = renderer.render_tubes([tube], half, T)
        assert small.shape == (half.height, half.width)
        _check_downscaled(renderer.render_tubes([tube], CAMERA, T), small)


# -- MeshRenderer's contract --------------------------------------------------------------------


@pytest.mark.gl
def test_mesh_renderer_output_and_determinism(renderer: MeshRenderer) -> None:
    T, _, tube = random_pose(np.random.default_rng(5), "inside")
    mask = renderer.render_tubes([tube], CAMERA, T)
    assert mask.shape == (CAMERA.height, CAMERA.width)
    assert mask.dtype == np.uint8
    assert set(np.unique(mask)) == {0, 1}
    assert np.array_equal(mask, renderer.render([tube_mesh(tube)], CAMERA, T))
    assert not renderer.render([], CAMERA, T).any()


@pytest.mark.gl
def test_mesh_renderer_rejects_bad_transform(renderer: MeshRenderer) -> None:
    with pytest.raises(ValueError, match="4x4"):
        renderer.render([], CAMERA, np.eye(4)[:3])


@pytest.mark.gl
def test_mesh_renderer_close_leaves_other_renderers_working(renderer: MeshRenderer) -> None:
    T, _, tube = random_pose(np.random.default_rng(6), "inside")
    before = renderer.render_tubes([tube], CAMERA, T)
    small = MeshRenderer(64, 48)
    with small:
        assert small.render_tubes([tube], CAMERA.scaled(0.1), T).shape == (57, 76)
    small.close()  # twice is fine
    with pytest.raises(RuntimeError, match="closed"):
        small.render([], CAMERA.scaled(0.1), np.eye(4))
    forgotten = MeshRenderer(64, 48)
    del forgotten  # never closed: collected
    gc.collect()
    # Closing one context must not end the others (EGL has one display per process).
    assert np.array_equal(renderer.render_tubes([tube], CAMERA, T), before)


def _run_python(code: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_importing_the_engine_needs_no_opengl() -> None:
    result = _run_python(
        """
        import os, sys
        os.environ.pop("PYOPENGL_PLATFORM", None)
        import ssts_engine.render.mesh
        assert "pyrender" not in sys.modules and "OpenGL" not in sys.modules, "imported GL"
        assert "trimesh" not in sys.modules, "imported trimesh (~0.5 s)"
        assert "PYOPENGL_PLATFORM" not in os.environ, "set the platform at import"
        """
    )
    assert result.returncode == 0, result.stderr


INSTALL = "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1"


def test_unknown_platform_error_names_the_packages(monkeypatch: pytest.MonkeyPatch) -> None:
    # pyrender reads the platform when it creates a context: what a machine without EGL gets.
    monkeypatch.setenv("PYOPENGL_PLATFORM", "no-such-platform")
    with pytest.raises(RenderBackendUnavailable) as info:
        MeshRenderer(64, 48)
    assert INSTALL in str(info.value)
    assert "scripts/setup.sh" in str(info.value)
    assert "no-such-platform" in str(info.value)


def test_unloadable_gl_library_error_names_the_packages(monkeypatch: pytest.MonkeyPatch) -> None:
    # What the import raises when PyOpenGL cannot dlopen libEGL: an ImportError.
    monkeypatch.setitem(sys.modules, "pyrender", None)
    with pytest.raises(RenderBackendUnavailable, match=INSTALL):
        MeshRenderer(64, 48)
