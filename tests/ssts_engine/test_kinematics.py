"""Constant-curvature kinematics against Webster & Jones' closed form and an ODE integration."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from ssts_engine.kinematics import (
    ArmJoints,
    backbone,
    backbone_in_arm_frame,
    constant_curvature_transform,
    joints_from_raw,
)
from ssts_engine.surgery import Arm, JointNames, surgery_from_dict

NAMES = JointNames("rot", "ins", "bend")


def make_arm(
    T_robot_arm: np.ndarray | None = None,
    bending_length: float = 20.0,
    tip_length: float = 6.0,
    **kw: float,
) -> Arm:
    return Arm(
        name="left",
        T_robot_arm=np.eye(4) if T_robot_arm is None else T_robot_arm,
        diameter_mm=3.2,
        bending_length_mm=bending_length,
        tip_length_mm=tip_length,
        joints=NAMES,
        **kw,
    )


def webster_jones(kappa: float, phi: float, s: float) -> np.ndarray:
    """Webster & Jones (2010), eq. (9): the arc's frame at arc length s, written out.

    Near kappa = 0 the two 1/kappa terms are replaced by their Taylor series, where the
    closed form cancels catastrophically.
    """
    c, k = math.cos(kappa * s), math.sin(kappa * s)
    cp, sp = math.cos(phi), math.sin(phi)
    if abs(kappa * s) < 1e-3:
        x = kappa * s
        one_minus_cos_over_k = s * (x / 2 - x**3 / 24 + x**5 / 720)
        sin_over_k = s * (1 - x**2 / 6 + x**4 / 120)
    else:
        one_minus_cos_over_k = (1 - c) / kappa
        sin_over_k = k / kappa
    return np.array(
        [
            [cp**2 * (c - 1) + 1, sp * cp * (c - 1), cp * k, cp * one_minus_cos_over_k],
            [sp * cp * (c - 1), cp**2 * (1 - c) + c, sp * k, sp * one_minus_cos_over_k],
            [-cp * k, -sp * k, c, sin_over_k],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def integrate_centreline(joints: ArmJoints, arm: Arm, s_eval: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points and tangents at arc lengths `s_eval`, by integrating the curve numerically.

    dp/ds = t everywhere; in the bending section dt/ds = kappa n, dn/ds = -kappa t, with n
    starting along the bending direction (cos phi, sin phi, 0); elsewhere the curve is straight.
    """
    insertion = max(0.0, joints.insertion)
    L = arm.bending_length_mm
    kappa = joints.bending / L
    n0 = np.array([math.cos(joints.rotation), math.sin(joints.rotation), 0.0])

    def rhs(s: float, y: np.ndarray) -> np.ndarray:
        t, n = y[3:6], y[6:9]
        k = kappa if insertion <= s <= insertion + L else 0.0
        return np.concatenate([t, k * n, -k * t])

    y0 = np.concatenate([np.zeros(3), [0.0, 0.0, 1.0], n0])
    end = insertion + L + arm.tip_length_mm
    # Integrate piecewise so that the curvature's jumps fall on the interval ends.
    breaks = [0.0, insertion, insertion + L, end]
    points, tangents = np.zeros((len(s_eval), 3)), np.zeros((len(s_eval), 3))
    y = y0
    for a, b in itertools.pairwise(breaks):
        if b <= a:
            continue
        sel = (s_eval >= a) & (s_eval <= b)
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
        if sel.any():
            out = sol.sol(s_eval[sel])
            points[sel], tangents[sel] = out[0:3].T, out[3:6].T
        y = sol.y[:, -1]
    return points, tangents


def random_joints(rng: np.random.Generator) -> ArmJoints:
    return ArmJoints(
        rotation=float(rng.uniform(-math.pi, math.pi)),
        insertion=float(rng.uniform(0.0, 40.0)),
        bending=float(rng.uniform(-2.5, 2.5)),
    )


def random_rigid(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.uniform(-50.0, 50.0, 3)
    return T


# -- constant_curvature_transform -------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_transform_matches_webster_jones(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(20):
        kappa = float(rng.uniform(-0.2, 0.2))
        phi = float(rng.uniform(-math.pi, math.pi))
        s = float(rng.uniform(0.0, 30.0))
        assert_allclose(constant_curvature_transform(kappa, phi, s), webster_jones(kappa, phi, s), atol=1e-12)


def test_transform_is_rigid() -> None:
    T = constant_curvature_transform(0.1, 0.7, 15.0)
    R = T[:3, :3]
    assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert math.isclose(np.linalg.det(R), 1.0, abs_tol=1e-14)
    assert_allclose(T[3], [0.0, 0.0, 0.0, 1.0])


@pytest.mark.parametrize("phi", [0.0, 1.0, -2.5])
def test_transform_straight_limit_is_exact(phi: float) -> None:
    straight = np.eye(4)
    straight[2, 3] = 12.5
    assert_allclose(constant_curvature_transform(0.0, phi, 12.5), straight, atol=1e-15)


@pytest.mark.parametrize("kappa", [1e-12, 1e-9, -1e-9, 1e-7, 1e-5, 1e-3])
def test_transform_is_continuous_near_zero_curvature(kappa: float) -> None:
    phi, s = 0.9, 20.0
    T = constant_curvature_transform(kappa, phi, s)
    assert np.all(np.isfinite(T))
    # Against the series expansion of the closed form, and close to the straight limit.
    assert_allclose(T, webster_jones(kappa, phi, s), rtol=0, atol=1e-13)
    lateral = math.hypot(T[0, 3], T[1, 3])
    assert math.isclose(lateral, abs(kappa) * s * s / 2, rel_tol=1e-3, abs_tol=1e-18)


# -- backbone ---------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_backbone_matches_closed_form(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    arm = make_arm()
    q = random_joints(rng)
    b = backbone_in_arm_frame(arm, q, bending_samples=12)
    L, kappa = arm.bending_length_mm, q.bending / arm.bending_length_mm
    z = np.array([0.0, 0.0, 1.0])
    s_bend = np.linspace(0.0, L, 13)
    expected_pts = [np.zeros(3)]
    expected_tan = [z]
    for s in s_bend:
        T = webster_jones(kappa, q.rotation, float(s))
        expected_pts.append(q.insertion * z + T[:3, 3])
        expected_tan.append(T[:3, 2])
    T_end = webster_jones(kappa, q.rotation, L)
    expected_pts.append(q.insertion * z + T_end[:3, 3] + arm.tip_length_mm * T_end[:3, 2])
    expected_tan.append(T_end[:3, 2])
    assert_allclose(b.points, np.array(expected_pts), atol=1e-10)
    assert_allclose(b.tangents, np.array(expected_tan), atol=1e-12)
    assert_allclose(b.s, [0.0, *(q.insertion + s_bend), q.insertion + L + arm.tip_length_mm])


@pytest.mark.parametrize("seed", range(8))
def test_backbone_matches_numerical_integration(seed: int) -> None:
    rng = np.random.default_rng(seed)
    arm = make_arm(bending_length=float(rng.uniform(10.0, 30.0)), tip_length=float(rng.uniform(0, 10)))
    q = random_joints(rng)
    b = backbone_in_arm_frame(arm, q)
    points, tangents = integrate_centreline(q, arm, b.s)
    assert_allclose(b.points, points, atol=1e-7)
    assert_allclose(b.tangents, tangents, atol=1e-8)


def test_negative_bending_bends_the_other_way() -> None:
    arm = make_arm()
    a = backbone_in_arm_frame(arm, ArmJoints(rotation=0.4, insertion=5.0, bending=-1.2))
    b = backbone_in_arm_frame(arm, ArmJoints(rotation=0.4 + math.pi, insertion=5.0, bending=1.2))
    assert_allclose(a.points, b.points, atol=1e-12)


def test_arc_length_is_insertion_plus_bending_plus_tip() -> None:
    rng = np.random.default_rng(7)
    arm = make_arm(bending_length=18.0, tip_length=7.5)
    for _ in range(10):
        q = random_joints(rng)
        b = backbone_in_arm_frame(arm, q, bending_samples=16)
        assert math.isclose(b.s[-1], q.insertion + 18.0 + 7.5)
        assert np.all(np.diff(b.s) > 0)
        # Each chord has the length of the arc it spans: ds on straight parts, and
        # 2 sin(kappa ds / 2) / kappa in the bend.
        kappa = q.bending / 18.0
        ds = np.diff(b.s)
        chords = np.linalg.norm(np.diff(b.points, axis=0), axis=1)
        bend = np.zeros(len(ds), bool)
        bend[1:-1] = True  # exit -> bend start ... bend end -> tip
        expected = ds.copy()
        expected[bend] = 2.0 * np.sin(kappa * ds[bend] / 2.0) / kappa
        assert_allclose(chords, expected, rtol=1e-12, atol=1e-12)
        # Finely sampled, the polyline's length converges to the arc length.
        fine = backbone_in_arm_frame(arm, q, bending_samples=2000)
        polyline = np.linalg.norm(np.diff(fine.points, axis=0), axis=1).sum()
        assert math.isclose(polyline, fine.s[-1], rel_tol=1e-6)


def test_tangents_are_unit_and_continuous() -> None:
    rng = np.random.default_rng(11)
    arm = make_arm()
    for _ in range(10):
        q = random_joints(rng)
        b = backbone_in_arm_frame(arm, q, bending_samples=400)
        assert_allclose(np.linalg.norm(b.tangents, axis=1), 1.0, atol=1e-12)
        # The turn between consecutive samples is kappa * ds: no jumps anywhere.
        kappa = abs(q.bending) / arm.bending_length_mm
        turn = np.arccos(np.clip(np.sum(b.tangents[1:] * b.tangents[:-1], axis=1), -1.0, 1.0))
        expected = kappa * np.diff(b.s)
        expected[[0, -1]] = 0.0  # the straight section and the tip
        assert_allclose(turn, expected, atol=1e-7)
        # And they are the derivative of the points (central differences in the bend).
        mid = slice(2, -2)
        deriv = (b.points[3:-1] - b.points[1:-3]) / (b.s[3:-1] - b.s[1:-3])[:, None]
        assert_allclose(deriv, b.tangents[mid], atol=1e-4)


def test_negative_insertion_counts_as_zero() -> None:
    arm = make_arm()
    neg = backbone_in_arm_frame(arm, ArmJoints(rotation=0.3, insertion=-8.0, bending=0.9))
    zero = backbone_in_arm_frame(arm, ArmJoints(rotation=0.3, insertion=0.0, bending=0.9))
    assert_allclose(neg.points, zero.points)
    assert_allclose(neg.s, zero.s)
    # The bend starts at the channel exit, and the exit is not sampled twice.
    assert_allclose(zero.points[0], np.zeros(3))
    assert zero.s[0] == 0.0
    assert np.all(np.diff(zero.s) > 0)


def test_shapes_and_sample_count() -> None:
    b = backbone_in_arm_frame(make_arm(), ArmJoints(0.0, 10.0, 1.0), bending_samples=8)
    # Exit, 9 bend samples, tip end.
    assert b.points.shape == (11, 3)
    assert b.tangents.shape == (11, 3)
    assert b.s.shape == (11,)
    assert b.radius_mm == 1.6
    no_tip = backbone_in_arm_frame(make_arm(tip_length=0.0), ArmJoints(0.0, 10.0, 1.0), 8)
    assert no_tip.points.shape == (10, 3)


def test_base_pose_is_applied() -> None:
    rng = np.random.default_rng(3)
    T_robot_arm = random_rigid(rng)
    arm = make_arm(T_robot_arm=T_robot_arm)
    q = random_joints(rng)
    local = backbone_in_arm_frame(arm, q)
    in_robot = backbone(arm, q)
    homogeneous = np.c_[local.points, np.ones(len(local.points))]
    assert_allclose(in_robot.points, (T_robot_arm @ homogeneous.T).T[:, :3], atol=1e-12)
    assert_allclose(in_robot.tangents, (T_robot_arm[:3, :3] @ local.tangents.T).T, atol=1e-12)
    assert_allclose(in_robot.s, local.s)
    # The channel exit sits at the base pose's origin, pointing along its z axis.
    assert_allclose(in_robot.points[0], T_robot_arm[:3, 3], atol=1e-12)
    assert_allclose(in_robot.tangents[0], T_robot_arm[:3, 2], atol=1e-12)


def _surgery_doc(units: dict[str, str] | None) -> dict[str, object]:
    arm: dict[str, object] = {
        "name": "left",
        "base_pose": np.eye(4).tolist(),
        "diameter_mm": 3.2,
        "bending_length_mm": 20.0,
        "tip_length_mm": 6.0,
        "joints": {"rotation": "rot", "insertion": "ins", "bending": "bend"},
    }
    if units is not None:
        arm["units"] = units
    return {
        "name": "s",
        "camera": {"width": 760, "height": 570, "fx": 550, "fy": 550, "cx": 380, "cy": 285},
        "robot": {"arms": [arm]},
        "hand_eye_guess": np.eye(4).tolist(),
    }


@pytest.mark.parametrize(
    ("units", "raw", "expected"),
    [
        (None, (90.0, 12.0, -45.0), (math.pi / 2, 12.0, -math.pi / 4)),
        ({"angle": "deg", "length": "m"}, (180.0, 0.015, 30.0), (math.pi, 15.0, math.pi / 6)),
        ({"angle": "rad", "length": "mm"}, (0.5, 7.0, -1.5), (0.5, 7.0, -1.5)),
    ],
)
def test_joints_from_raw_converts_units(
    units: dict[str, str] | None,
    raw: tuple[float, float, float],
    expected: tuple[float, float, float],
) -> None:
    arm = surgery_from_dict(_surgery_doc(units)).arms[0]
    q = joints_from_raw(arm, *raw)
    assert_allclose([q.rotation, q.insertion, q.bending], expected, rtol=1e-12)


def test_backbone_is_deterministic() -> None:
    arm = make_arm(T_robot_arm=random_rigid(np.random.default_rng(0)))
    q = ArmJoints(1.1, 14.0, -0.7)
    a, b = backbone(arm, q), backbone(arm, q)
    assert np.array_equal(a.points, b.points)
    assert np.array_equal(a.tangents, b.tangents)
    assert np.array_equal(a.s, b.s)
