"""Synthetic surgeries: determinism, ground truth against an independent rasterisation,
the joint log, the model and guess errors, and the written files."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import av
import cv2
import numpy as np
import pytest

from ssts_engine.camera import lens_maps, mask_to_raw, project_points_distorted
from ssts_engine.errors import SstsError
from ssts_engine.geometry import pose_error, transform_points
from ssts_engine.joints import joints_at_frames, parse_joint_log
from ssts_engine.kinematics import ArmJoints
from ssts_engine.render import Tube, rasterize_tubes, tubes_for_frame
from ssts_engine.surgery import parse_surgery
from ssts_engine.synth import SyntheticSurgery, generate, preset, write_synthetic_surgery
from ssts_engine.synth._events import draw_occluder

from .lens_reference import reference_masks

FRAMES = 16


@pytest.fixture(scope="module")
def phantom() -> SyntheticSurgery:
    return generate(preset("phantom", seed=3, frame_count=FRAMES))


@pytest.fixture(scope="module")
def colon() -> SyntheticSurgery:
    return generate(preset("colon", seed=5, frame_count=FRAMES))


@pytest.fixture(scope="module")
def invivo() -> SyntheticSurgery:
    return generate(preset("invivo", seed=1, frame_count=24))


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


def _csv(surgery: SyntheticSurgery) -> tuple[list[str], np.ndarray]:
    text = surgery.joint_log_csv()
    header = text.splitlines()[0].split(",")
    return header, np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1)


# ----------------------------------------------------------------------------- spec


def test_preset_rejects_unknown_names_and_bad_values() -> None:
    with pytest.raises(SstsError, match="unknown preset"):
        preset("laparoscopy", seed=0)  # type: ignore[arg-type]
    with pytest.raises(SstsError, match="unknown SynthSpec field"):
        preset("phantom", seed=0, frame_rate=30)
    with pytest.raises(SstsError, match="frame_count"):
        preset("phantom", seed=0, frame_count=0)
    with pytest.raises(SstsError, match="even"):
        preset("phantom", seed=0, width=761)


def test_overrides_replace_fields() -> None:
    spec = preset("invivo", seed=2, frame_count=40, smoke_phases=0, log_rate_hz=80.0)
    assert (spec.frame_count, spec.smoke_phases, spec.log_rate_hz, spec.seed) == (40, 0, 80.0, 2)


def test_frame_shapes_and_index_check(phantom: SyntheticSurgery) -> None:
    rgb, gt = phantom.frame(0)
    assert rgb.shape == (570, 760, 3) and rgb.dtype == np.uint8
    assert gt.shape == (570, 760) and gt.dtype == np.uint8
    assert set(np.unique(gt)) <= {0, 1}
    assert phantom.frame_times.shape == (FRAMES,)
    assert len(phantom.commanded_joints) == FRAMES and len(phantom.commanded_joints[0]) == 1
    with pytest.raises(IndexError):
        phantom.frame(FRAMES)


# ----------------------------------------------------------------------------- determinism


def test_same_seed_same_bytes_in_any_order(phantom: SyntheticSurgery) -> None:
    again = generate(preset("phantom", seed=3, frame_count=FRAMES))
    # Draw in another order: frames must not depend on what was drawn before.
    late = again.frame(11)
    early = again.frame(2)
    assert np.array_equal(late[0], phantom.frame(11)[0])
    assert np.array_equal(early[0], phantom.frame(2)[0])
    assert np.array_equal(early[1], phantom.frame(2)[1])
    assert again.joint_log_csv() == phantom.joint_log_csv()


def test_other_seed_differs(phantom: SyntheticSurgery) -> None:
    other = generate(preset("phantom", seed=4, frame_count=FRAMES))
    assert not np.array_equal(other.frame(2)[0], phantom.frame(2)[0])
    assert other.joint_log_csv() != phantom.joint_log_csv()
    assert not np.allclose(other.T_cam_robot_true, phantom.T_cam_robot_true)


# ----------------------------------------------------------------------------- geometry


def test_ground_truth_is_the_rasterised_true_arm(phantom: SyntheticSurgery) -> None:
    cam = phantom.surgery.camera
    checked = 0
    for i in range(FRAMES):
        f = phantom.render(i)
        tubes = [Tube.from_backbone(b) for b in phantom.true_backbones(i)]
        expected = rasterize_tubes(tubes, cam, phantom.T_cam_robot_true)
        assert f.occlusion_fraction == 0.0
        assert np.array_equal(f.ground_truth, expected), f"frame {i}"
        checked += int(expected.any())
    assert checked >= FRAMES // 2


_NO_MODEL_ERROR = dict(
    bending_gain=(1.0, 1.0),
    bending_offset_deg=(0.0, 0.0),
    bending_backlash_deg=(0.0, 0.0),
    insertion_backlash_mm=(0.0, 0.0),
    insertion_offset_mm=(0.0, 0.0),
    rotation_offset_deg=(0.0, 0.0),
    rotation_backlash_deg=(0.0, 0.0),
    actuation_lag_s=(0.0, 0.0),
    curvature_skew=(0.0, 0.0),
    bending_length_error=0.0,
    shaft_set_deg=(0.0, 0.0),
    contact_episodes=0,
)


def test_without_model_error_the_ground_truth_is_the_model_at_the_true_pose() -> None:
    # The engine's own kinematics and rasteriser, fed the logged joints, must then give the GT.
    s = generate(preset("phantom", seed=8, frame_count=12, **_NO_MODEL_ERROR))
    header, table = _csv(s)
    for i in range(0, 12, 3):
        joints = []
        for arm in s.surgery.arms:
            rot, ins, bend = (
                np.interp(s.frame_times[i], table[:, 0], table[:, header.index(c)])
                for c in (arm.joints.rotation, arm.joints.insertion, arm.joints.bending)
            )
            joints.append(ArmJoints(math.radians(rot), ins, math.radians(bend)))
        expected = rasterize_tubes(tubes_for_frame(s.surgery.arms, joints), s.surgery.camera, s.T_cam_robot_true)
        gt = s.frame(i)[1]
        assert expected.any()
        assert np.count_nonzero(gt != expected) <= 0.002 * np.count_nonzero(expected), f"frame {i}"


def test_ground_truth_follows_the_lens_distortion(colon: SyntheticSurgery) -> None:
    cam = colon.surgery.camera
    assert cam.has_distortion
    maps = lens_maps(cam)
    assert maps is not None
    # The engine's padded undistorted grid covers every raw pixel; its mask_to_raw must give
    # the generator's ground truth.
    grid = maps.undistorted
    assert grid.width > cam.width + 60 and grid.height > cam.height + 40  # strong barrel distortion
    covered = np.ones((cam.height, cam.width), bool)
    for i in (0, 5, 10, 15):
        f = colon.render(i)
        if f.occlusion_fraction > 0.0:
            continue
        tubes = [Tube.from_backbone(b) for b in colon.true_backbones(i)]
        pinhole = rasterize_tubes(tubes, grid, colon.T_cam_robot_true)
        expected = mask_to_raw(pinhole, maps)
        gt = f.ground_truth
        differ = np.count_nonzero((gt != expected) & covered)
        assert differ <= 0.004 * max(np.count_nonzero(gt & covered), 1) + 20, f"frame {i}: {differ} px"
        # Without the lens model the silhouette would be noticeably off.
        same_size = rasterize_tubes(tubes, cam, colon.T_cam_robot_true)
        assert _iou(gt, same_size) < 0.97 or not same_size.any()


def test_robot_frame_is_far_and_turned_and_arms_exit_beside_the_lens(colon: SyntheticSurgery) -> None:
    T = colon.T_cam_robot_true
    assert 900.0 < np.linalg.norm(T[:3, 3]) < 1100.0
    assert np.degrees(np.arccos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1, 1))) > 5.0
    for arm in colon.surgery.arms:
        T_cam_arm = T @ arm.T_robot_arm
        x, y, z = T_cam_arm[:3, 3]
        assert 6.0 < abs(x) < 8.0 and 4.0 <= y <= 6.0 and 1.0 <= z <= 3.0
        tilt = np.degrees(np.arccos(T_cam_arm[2, 2]))
        assert 3.0 <= tilt <= 12.0


def test_model_error_exists_but_is_moderate(phantom: SyntheticSurgery) -> None:
    ious = []
    for i in range(0, FRAMES, 2):
        model = rasterize_tubes(
            tubes_for_frame(phantom.surgery.arms, phantom.commanded_joints[i]),
            phantom.surgery.camera,
            phantom.T_cam_robot_true,
        )
        gt = phantom.frame(i)[1]
        if gt.any():
            ious.append(_iou(model > 0, gt > 0))
    assert len(ious) >= 4
    assert 0.5 < float(np.mean(ious)) < 0.97


def test_contact_comes_later_and_bends_the_arm() -> None:
    s = generate(preset("phantom", seed=0, frame_count=300))
    n = s.frame_count
    assert not s.in_contact[: int(0.25 * n)].any()
    later = np.flatnonzero(s.in_contact)
    assert later.size > 0.1 * n

    # In contact the real shaft is bent well beyond its slight permanent set.
    def shaft_bend_deg(i: int) -> float:
        b = s.true_backbones(i)[0]
        start = int(np.argmin(np.abs(b.s - s.true_joints[i][0].insertion)))
        return float(np.degrees(np.arccos(np.clip(b.tangents[0] @ b.tangents[start], -1, 1))))

    assert shaft_bend_deg(int(np.argmax(s.contact))) > 4.0
    assert shaft_bend_deg(0) < 3.5


def test_guess_error_matches_the_spec() -> None:
    for name in ("phantom", "colon", "invivo"):
        spec = preset(name, seed=7, frame_count=4)
        s = generate(spec)
        rot, trans = pose_error(s.surgery.T_cam_robot_guess, s.T_cam_robot_true, s.pivot_cam)
        assert rot == pytest.approx(spec.guess_rotation_deg, abs=1e-6)
        assert trans == pytest.approx(spec.guess_translation_mm, abs=1e-6)
        # The pivot is in the arms' workspace, in front of the lens.
        assert 20.0 < s.pivot_cam[2] < 45.0


def test_poses_vary_early_and_stay_mostly_in_view() -> None:
    s = generate(preset("colon", seed=11, frame_count=300))
    cal = slice(0, int(0.2 * s.frame_count))
    q = np.array([[(j.rotation, j.insertion, j.bending) for j in frame] for frame in s.commanded_joints])
    early = q[cal]
    assert np.ptp(np.degrees(early[..., 2]), axis=0).min() > 60.0  # bending sweeps
    assert np.ptp(early[..., 1], axis=0).min() > 8.0  # insertion moves
    assert np.ptp(np.degrees(early[..., 0]), axis=0).min() > 40.0  # rotation turns
    assert q[..., 1].min() >= 7.5 and q[..., 1].max() <= 35.5
    assert np.abs(np.degrees(q[..., 2])).max() <= 81.0
    in_view = []
    cam = s.surgery.camera
    for i in range(0, s.frame_count, 10):
        for arm, joints in zip(s.surgery.arms, s.true_joints[i], strict=True):
            tip = transform_points(s.T_cam_robot_true, tubes_for_frame([arm], [joints])[0].points[-1:])[0]
            u, v = cam.fx * tip[0] / tip[2] + cam.cx, cam.fy * tip[1] / tip[2] + cam.cy
            in_view.append(0 <= u < cam.width and 0 <= v < cam.height)
    assert 0.7 < float(np.mean(in_view)) <= 1.0


# ----------------------------------------------------------------------------- joint log


def test_joint_log_interpolates_to_the_commanded_joints(colon: SyntheticSurgery) -> None:
    header, table = _csv(colon)
    assert header == ["time_s", *colon.surgery.joint_columns(), "left.grip"]
    t = table[:, 0]
    assert np.all(np.diff(t) > 0)
    assert t[0] < 0.0 and t[-1] > colon.frame_times[-1]
    period = float(np.median(np.diff(t)))
    assert period == pytest.approx(1.0 / colon.spec.log_rate_hz, rel=0.05)
    assert abs(period - 1.0 / colon.spec.fps) > 0.005  # the robot's clock, not the camera's
    for a, arm in enumerate(colon.surgery.arms):
        for c, column in enumerate((arm.joints.rotation, arm.joints.insertion, arm.joints.bending)):
            logged = np.interp(colon.frame_times, t, table[:, header.index(column)])
            values = np.array([getattr(q[a], ("rotation", "insertion", "bending")[c]) for q in colon.commanded_joints])
            expected = values if c == 1 else np.degrees(values)  # the log is in degrees and mm
            tolerance = 0.05 if c == 1 else 0.5
            assert np.abs(logged - expected).max() < tolerance, column


# ----------------------------------------------------------------------------- appearance


def test_invivo_second_arm_is_visible_but_not_ground_truth(invivo: SyntheticSurgery) -> None:
    assert [a.name for a in invivo.surgery.arms] == ["left"]
    assert not any(c.startswith("right.") for c in invivo.surgery.joint_columns())
    seen = 0
    for i in range(0, invivo.frame_count, 3):
        f = invivo.render(i)
        assert not np.any(f.ground_truth & f.distractor)
        if np.count_nonzero(f.distractor) > 2000 and np.count_nonzero(f.ground_truth) > 2000:
            hsv = cv2.cvtColor(f.rgb, cv2.COLOR_RGB2HSV)
            sat_d = hsv[..., 1][f.distractor > 0].mean()
            sat_t = hsv[..., 1][f.ground_truth > 0].mean()
            sat_b = hsv[..., 1][(f.distractor | f.ground_truth) == 0].mean()
            # It looks like the tool (grey metal), not like the red tissue around it.
            assert abs(sat_d - sat_t) < 0.5 * (sat_b - sat_t)
            seen += 1
    assert seen >= 2


def test_invivo_occlusions_hide_the_tool_from_the_ground_truth() -> None:
    s = generate(
        preset(
            "invivo", seed=4, frame_count=20, occlusions_partial=0, occlusions_complete=1, smoke_phases=0, blur_events=0
        )
    )
    fractions = [s.render(i).occlusion_fraction for i in range(0, 20, 2)]
    assert max(fractions) > 0.9
    assert min(fractions) < 0.05


def _longest_straight_edge(mask: np.ndarray) -> int:
    """The longest run of a mask's edge pixels along one row or column, the frame's border aside."""
    m = mask.astype(bool)
    best = 0
    for a in (m, m.T):  # left and right edges along columns, then top and bottom ones along rows
        for shift in (1, -1):
            edge = a & ~np.roll(a, shift, axis=1)
            edge[:, [0, -1]] = False
            for line in edge.T:
                changes = np.flatnonzero(np.diff(np.concatenate([[0], line.astype(np.int8), [0]])))
                best = max(best, int(np.diff(changes)[::2].max(initial=0)))
    return best


def test_a_flap_the_frame_cuts_grows_without_the_cut_showing() -> None:
    # In vivo, seed 0: two of its three flaps reach past the frame's left edge.
    s = generate(preset("invivo", seed=0, frame_count=300))
    frame = s.render(0).rgb
    h, w = frame.shape[:2]
    cut = [o for o in s._occluders
           if o.x0 < 0 or o.y0 < 0 or o.x0 + o.alpha.shape[1] > w or o.y0 + o.alpha.shape[0] > h]
    assert len(cut) == 2
    for occ in s._occluders:
        for grown in (0.2, 0.5, 1.0):
            image = np.full((h, w, 3), 0.5, np.float32)
            hidden = np.zeros((h, w), np.uint8)
            draw_occluder(image, hidden, occ, grown, occ.window.start, s._texture)
            assert hidden.any()
            # A flap's outline wobbles; the frame's edge carried inside as it grows would be a
            # straight cut a hundred pixels and more long.
            assert _longest_straight_edge(hidden) < 40, (occ.x0, occ.y0, grown)


# ----------------------------------------------------------------------------- files


def test_written_surgery_round_trips(tmp_path: Path) -> None:
    s = generate(preset("colon", seed=2, frame_count=12))
    files = write_synthetic_surgery(s, tmp_path / "colon")
    with av.open(str(files.video)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        decoded = [(f.time, f.to_ndarray(format="rgb24")) for f in container.decode(stream)]
    assert len(decoded) == 12
    for i, (time_s, rgb) in enumerate(decoded):
        assert rgb.shape == (570, 760, 3)
        assert time_s == pytest.approx(i / s.spec.fps, abs=1e-3)
        if i % 4 == 0:
            frame, gt = s.frame(i)
            mse = np.mean((rgb.astype(np.float64) - frame) ** 2)
            assert 10 * math.log10(255.0**2 / mse) > 30.0
            png = cv2.imread(str(files.ground_truth_dir / f"{i:05d}.png"), cv2.IMREAD_GRAYSCALE)
            assert np.array_equal(png, gt * 255)
    assert files.distractor_dir is None and not (tmp_path / "colon" / "distractors").exists()
    assert files.joints.read_text() == s.joint_log_csv()
    surgery = parse_surgery(files.surgery.read_text())
    assert np.allclose(surgery.T_cam_robot_guess, s.surgery.T_cam_robot_guess, atol=1e-9)
    assert [a.name for a in surgery.arms] == ["left", "right"]
    assert surgery.camera.distortion == s.surgery.camera.distortion
    truth = json.loads(files.truth.read_text())
    assert truth["preset"] == "colon" and truth["seed"] == 2 and truth["frame_count"] == 12
    assert np.allclose(truth["T_cam_robot"], s.T_cam_robot_true)
    assert truth["guess_error"] == {"rotation_deg": 9.0, "translation_mm": 7.0}
    rot, trans = pose_error(surgery.T_cam_robot_guess, np.array(truth["T_cam_robot"]), np.array(truth["pivot_mm"]))
    assert (rot, trans) == (pytest.approx(9.0), pytest.approx(7.0))
    first = truth["frames"][0]
    assert set(first) == {"index", "time_s", "joints", "in_contact", "occlusion_fraction", "exposure_gain"}
    assert truth["field_of_view"] == {"shape": "frame", "mask": "field_of_view.png"}
    assert (cv2.imread(str(files.field_of_view), cv2.IMREAD_GRAYSCALE) == 255).all()
    q = first["joints"]["left"]
    true = s.true_joints[0][0]
    assert (math.radians(q["rotation_deg"]), q["insertion_mm"], math.radians(q["bending_deg"])) == (
        pytest.approx((true.rotation, true.insertion, true.bending))
    )


def test_written_invivo_surgery_has_the_second_arm_s_masks(tmp_path: Path) -> None:
    s = generate(preset("invivo", seed=0, frame_count=6))
    files = write_synthetic_surgery(s, tmp_path / "invivo")
    assert files.distractor_dir == tmp_path / "invivo" / "distractors"
    seen = 0
    for i in range(6):
        png = cv2.imread(str(files.distractor_dir / f"{i:05d}.png"), cv2.IMREAD_GRAYSCALE)
        frame = s.render(i)
        assert np.array_equal(png, frame.distractor * 255)
        seen += int(np.count_nonzero(png))
    assert seen > 0


# ----------------------------------------------------------------------------- other endoscopes' optics

OPTICS_PRESETS = ("colon_stained", "wide_angle", "dark_tools")
# A strong barrel lens whose polynomial turns back inside the frame, as a wide-angle one does.
STRONG_BARREL = (-0.33, 0.02, 0.0011, -0.0009, -0.004)


@pytest.fixture(scope="module")
def wide() -> SyntheticSurgery:
    # The image circle kept inside the lens' turn; no flaps, so the truth is every visible arm pixel.
    return generate(
        preset(
            "wide_angle",
            seed=1,
            frame_count=FRAMES,
            distortion=STRONG_BARREL,
            fov_radius_px=300.0,
            occlusions_partial=0,
        )
    )


def test_optics_presets_draw_their_optics_from_the_seed() -> None:
    for name in OPTICS_PRESETS:
        specs = [preset(name, seed=s, frame_count=8) for s in range(4)]  # type: ignore[arg-type]
        assert preset(name, seed=2, frame_count=8) == specs[2]  # type: ignore[arg-type]
        assert len({s.distortion for s in specs}) == 4
        assert len({s.vignetting for s in specs}) == 4 and len({s.auto_gain for s in specs}) == 4
        assert all(s.view_check == "lens" and s.auto_gain > 0 for s in specs)
    wide_specs = [preset("wide_angle", seed=s, frame_count=8) for s in range(12)]
    assert all(-0.35 <= s.distortion[0] <= -0.1 and s.fov_shape == "circle" for s in wide_specs)
    assert all(s.log_clock == "frame" for s in wide_specs)
    stained = [preset("colon_stained", seed=s, frame_count=8) for s in range(12)]
    assert {s.fov_shape for s in stained} == {"circle", "octagon"}
    assert all(s.fov_edge_px >= 60 for s in stained if s.fov_shape == "circle")
    assert all(s.stain > 0 for s in stained)
    assert all(0 < s.tool_sheath_albedo < 0.1 for s in (preset("dark_tools", seed=k) for k in range(4)))


def test_the_first_presets_keep_their_optics() -> None:
    for name in ("phantom", "colon", "invivo"):
        s = preset(name, seed=0)  # type: ignore[arg-type]
        assert (s.fov_shape, s.auto_gain, s.black_level, s.tool_sheath_albedo, s.stain) == ("frame", 0.0, 0.0, 0.0, 0.0)
        assert (s.log_clock, s.view_check, s.vignetting_width) == ("time_s", "pinhole", 0.55)


@pytest.mark.slow
def test_every_lit_pixel_has_a_ray_through_the_lens() -> None:
    for name in OPTICS_PRESETS:
        for seed in range(6):
            s = generate(preset(name, seed=seed, frame_count=2))  # type: ignore[arg-type]
            maps = lens_maps(s.surgery.camera)
            assert maps is not None
            assert not np.any(s.field_of_view.astype(bool) & ~maps.raw_valid), (name, seed)
    # A lens that turns back inside the frame cannot light the whole frame.
    with pytest.raises(SstsError, match="beyond where the lens model"):
        generate(preset("colon_stained", seed=0, frame_count=2, distortion=STRONG_BARREL, fov_shape="frame"))


@pytest.mark.slow
def test_ground_truth_is_the_projection_through_a_strong_lens_within_the_field_of_view(
    wide: SyntheticSurgery,
) -> None:
    cam = wide.surgery.camera
    fov = wide.field_of_view.astype(bool)
    assert 0.5 < fov.mean() < 0.85 and not fov[0, 0] and not fov[-1, -1]
    checked = 0
    for i in range(0, FRAMES, 3):
        f = wide.render(i)
        tubes = [Tube.from_backbone(b) for b in wide.true_backbones(i)]
        per_arm, _ = reference_masks(cam, tubes, wide.T_cam_robot_true)
        arms = per_arm[0] | per_arm[1]
        gt = f.ground_truth.astype(bool)
        assert not gt[~fov].any()
        if (arms & fov).sum() < 2000:
            continue
        # Arms drawn over one another hide each other in the frame, not in the reference's union.
        assert _iou(gt, arms & fov) >= 0.98, f"frame {i}: IoU {_iou(gt, arms & fov):.4f}"
        checked += 1
    assert checked >= 3


def test_beyond_the_field_of_view_is_black_noisy_and_soft_edged(wide: SyntheticSurgery) -> None:
    f = wide.render(4)
    fov = wide.field_of_view.astype(bool)
    edge = cv2.dilate(fov.astype(np.uint8), np.ones((25, 25), np.uint8)).astype(bool)
    far = ~edge
    black = f.rgb[far].astype(np.float64)
    assert abs(black.mean() - wide.spec.black_level) < 2.0
    assert black.std() > 0.8  # the sensor's noise rides on the black level
    inside = f.rgb[cv2.erode(fov.astype(np.uint8), np.ones((25, 25), np.uint8)).astype(bool)]
    assert inside.mean() > black.mean() + 40
    # The field stop's image is blurred: levels between black and the scene across the edge.
    ring = edge & ~fov
    assert np.count_nonzero(f.rgb[ring].max(axis=1) > wide.spec.black_level + 15) > 100


@pytest.mark.slow
def test_auto_exposure_undoes_a_change_of_light_and_changes_over_the_video() -> None:
    def mean_level(exposure: float, auto_gain: float) -> float:
        s = generate(
            preset("dark_tools", seed=3, frame_count=20, exposure=exposure, auto_gain=auto_gain, exposure_drift=0.0)
        )
        return float(s.render(10).rgb[s.field_of_view.astype(bool)].mean())

    # A full auto-exposure brings a dim and a bright light to the same level; none leaves them apart.
    assert mean_level(0.4, 1.0) == pytest.approx(mean_level(1.0, 1.0), rel=0.05)
    assert mean_level(0.4, 0.0) < 0.8 * mean_level(1.0, 0.0)
    s = generate(preset("wide_angle", seed=0, frame_count=300))
    gains = [s.render(i).exposure_gain for i in (0, 100, 200, 299)]
    assert max(gains) / min(gains) > 1.05


@pytest.mark.slow
def test_dark_instruments_are_darker_than_grey_ones_and_than_the_tissue() -> None:
    kw = dict(frame_count=12, smoke_phases=0, blur_events=0, occlusions_partial=0)
    dark = generate(preset("dark_tools", seed=0, **kw))
    grey = generate(preset("dark_tools", seed=0, tool_sheath_albedo=0.0, **kw))
    f_dark, f_grey = dark.render(6), grey.render(6)
    assert np.array_equal(f_dark.ground_truth, f_grey.ground_truth)
    tool = f_dark.ground_truth.astype(bool)
    tissue = dark.field_of_view.astype(bool) & ~cv2.dilate(f_dark.ground_truth, np.ones((15, 15), np.uint8)).astype(
        bool
    )
    luma_dark = cv2.cvtColor(f_dark.rgb, cv2.COLOR_RGB2GRAY).astype(np.float64)
    luma_grey = cv2.cvtColor(f_grey.rgb, cv2.COLOR_RGB2GRAY).astype(np.float64)
    assert tool.sum() > 2000
    assert np.median(luma_dark[tool]) < 0.7 * np.median(luma_grey[tool])
    assert np.median(luma_dark[tool]) < np.median(luma_dark[tissue])


def test_stain_turns_the_colon_wall_blue() -> None:
    kw = dict(frame_count=4, auto_gain=0.0)
    stained = generate(preset("colon_stained", seed=0, **kw)).render(0)
    plain = generate(preset("colon_stained", seed=0, stain=0.0, **kw)).render(0)
    wall = ~(stained.ground_truth.astype(bool))
    ratio = [f.rgb[..., 2][wall].mean() / f.rgb[..., 0][wall].mean() for f in (stained, plain)]
    assert ratio[0] > ratio[1] + 0.05


def test_arms_leave_the_field_of_view_in_some_frames() -> None:
    s = generate(preset("wide_angle", seed=0, frame_count=300))
    cam = s.surgery.camera
    out = []
    for i in range(0, 300, 6):
        for b in s.true_backbones(i):
            tip = transform_points(s.T_cam_robot_true, b.points[-1:])
            px, seen = project_points_distorted(cam, tip)
            inside = seen[0] and s.fov.signed_distance(px[:, 0], px[:, 1])[0] < 0
            out.append(not inside)
    assert 0.03 < float(np.mean(out)) < 0.5


def test_frame_clock_joint_log_has_a_row_per_frame_shown() -> None:
    s = generate(preset("wide_angle", seed=0, frame_count=200))
    text = s.joint_log_csv()
    header = text.splitlines()[0].split(",")
    assert header[0] == "frame"
    table = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1)
    frames = table[:, 0]
    assert frames[0] == 0 and frames[-1] == 199 and np.all(np.diff(frames) >= 1)
    assert np.all(frames == np.rint(frames)) and 150 < len(frames) < 200  # a few missed
    log = parse_joint_log(text, s.surgery)
    indices = np.arange(200)
    fj = joints_at_frames(log, s.surgery, s.frame_times, indices)
    for i in (0, 57, 133, 199):
        for got, expected in zip(fj.for_frame(i), s.commanded_joints[i], strict=True):
            assert got.bending == pytest.approx(expected.bending, abs=math.radians(0.5))
            assert got.insertion == pytest.approx(expected.insertion, abs=0.05)


def test_written_optics_surgery_has_its_field_of_view_and_lens(tmp_path: Path) -> None:
    s = generate(preset("wide_angle", seed=2, frame_count=6))
    files = write_synthetic_surgery(s, tmp_path / "wide")
    png = cv2.imread(str(files.field_of_view), cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(png, s.field_of_view * 255)
    truth = json.loads(files.truth.read_text())
    fov = truth["field_of_view"]
    assert fov["shape"] == "circle" and fov["mask"] == "field_of_view.png"
    assert fov["radius_px"] == s.spec.fov_radius_px
    assert truth["joint_log_clock"] == "frame"
    assert all(f["exposure_gain"] > 0 for f in truth["frames"])
    surgery = parse_surgery(files.surgery.read_text())
    assert surgery.camera.distortion == s.spec.distortion and surgery.camera.has_distortion
    for i in range(6):
        gt = cv2.imread(str(files.ground_truth_dir / f"{i:05d}.png"), cv2.IMREAD_GRAYSCALE)
        assert not np.any(gt[png == 0])
