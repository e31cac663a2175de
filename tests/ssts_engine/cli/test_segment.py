"""`ssts train` and `ssts segment` as a user runs them: real processes, real video, real checkpoint."""

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from ssts_engine import io
from ssts_engine.segmentation._device import inference_precision

from .conftest import one_line_error, run

pytestmark = pytest.mark.slow  # trains a network and runs `ssts` processes


@pytest.fixture(scope="module")
def labels(surgery_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A labels folder and its calibration.json as `ssts calibrate` writes them (here: ground
    truth of six frames, T* = the true T)."""
    folder = tmp_path_factory.mktemp("calib") / "labels"
    folder.mkdir()
    for i in (0, 6, 12, 18, 24, 30):
        shutil.copy(surgery_dir / "ground_truth" / io.mask_filename(i), folder / io.mask_filename(i))
    truth = json.loads((surgery_dir / "truth.json").read_text())
    (folder.parent / "calibration.json").write_text(json.dumps({"T_cam_robot": truth["T_cam_robot"]}))
    return folder


@pytest.fixture(scope="module")
def checkpoint(surgery_dir: Path, labels: Path) -> Path:
    out = labels.parent / "model.ckpt"
    done = run("train", "--video", str(surgery_dir / "video.mp4"), "--labels", str(labels), "--out", str(out),
               "--epochs", "2", "--quiet")
    assert done.returncode == 0, done.stderr
    assert "random weights" in done.stderr, "training without --pretrained says so"
    return out


@pytest.fixture(scope="module")
def plain_checkpoint(surgery_dir: Path, labels: Path) -> Path:
    """Trained on the labels as they are, from a folder without its calibration.json."""
    bare = labels.parent.parent / "bare" / "labels"
    shutil.copytree(labels, bare)
    out = bare.parent / "plain.ckpt"
    done = run("train", "--video", str(surgery_dir / "video.mp4"), "--labels", str(bare), "--out", str(out),
               "--epochs", "1", "--no-grabcut-labels", "--quiet")
    assert done.returncode == 0, done.stderr
    return out


def test_train_writes_a_checkpoint_that_records_its_training(checkpoint: Path, labels: Path) -> None:
    ckpt = io.read_checkpoint(checkpoint)
    assert ckpt.input_size == 240 and ckpt.training_config.epochs == 2
    assert ckpt.training_config.grabcut_labels, "the fast profile refines the labels by default"
    # Without corrected frames the fast profile holds none out: all six labels train.
    assert ckpt.metadata["train_frames"] == [0, 1, 2, 3, 4, 5] and ckpt.metadata["heldout_frames"] == []
    assert ckpt.calibration["labels"].endswith("labels")
    truth = json.loads((labels.parent / "calibration.json").read_text())["T_cam_robot"]
    assert ckpt.calibration["T_cam_robot"] == truth  # from the calibration.json beside the labels


def test_train_can_keep_the_projections_as_labels(plain_checkpoint: Path) -> None:
    ckpt = io.read_checkpoint(plain_checkpoint)
    assert not ckpt.training_config.grabcut_labels
    assert "T_cam_robot" not in ckpt.calibration  # no calibration.json beside its labels


def test_segment_writes_raw_grid_masks_for_the_selected_frames(
    surgery_dir: Path, checkpoint: Path, tmp_path: Path
) -> None:
    out = tmp_path / "masks"
    done = run("segment", "--video", str(surgery_dir / "video.mp4"), "--model", str(checkpoint),
               "--frames", "3-7,20", "--out", str(out), "--quiet")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.glob("*.png")) == [io.mask_filename(i) for i in (3, 4, 5, 6, 7, 20)]
    raw = cv2.imread(str(out / io.mask_filename(20)), cv2.IMREAD_UNCHANGED)
    assert raw.shape == (570, 760) and set(np.unique(raw)) <= {0, 255}
    assert "frames/s" in done.stderr


def test_segment_with_crf_writes_binary_masks(surgery_dir: Path, checkpoint: Path, tmp_path: Path) -> None:
    out = tmp_path / "crf"
    done = run("segment", "--video", str(surgery_dir / "video.mp4"), "--model", str(checkpoint),
               "--frames", "10", "--crf", "--out", str(out), "--quiet")
    assert done.returncode == 0, done.stderr
    mask = io.read_mask_png(out / io.mask_filename(10))
    assert mask.shape == (570, 760) and set(np.unique(mask)) <= {0, 1}


def test_a_higher_threshold_keeps_a_subset_of_the_tool(surgery_dir: Path, checkpoint: Path, tmp_path: Path) -> None:
    video = str(surgery_dir / "video.mp4")
    masks = {}
    for threshold in ("0.2", "0.8"):
        out = tmp_path / threshold
        done = run("segment", "--video", video, "--model", str(checkpoint), "--frames", "10",
                   "--threshold", threshold, "--out", str(out), "--quiet")
        assert done.returncode == 0, done.stderr
        masks[threshold] = io.read_mask_png(out / io.mask_filename(10)).astype(bool)
    assert not (masks["0.8"] & ~masks["0.2"]).any()
    assert masks["0.2"].sum() > masks["0.8"].sum()
    done = run("segment", "--video", video, "--model", str(checkpoint), "--threshold", "1.5",
               "--out", str(tmp_path / "bad"), "--quiet")
    assert "threshold" in one_line_error(done)


def test_mixed_precision_gives_nearly_the_same_masks(surgery_dir: Path, checkpoint: Path, tmp_path: Path) -> None:
    video = str(surgery_dir / "video.mp4")
    masks, said = {}, {}
    for flag in ("--mixed-precision", "--no-mixed-precision"):
        out = tmp_path / flag
        done = run("segment", "--video", video, "--model", str(checkpoint), "--frames", "10,20", flag,
                   "--device", "cpu", "--out", str(out))
        assert done.returncode == 0, done.stderr
        masks[flag] = np.stack([io.read_mask_png(out / io.mask_filename(i)) for i in (10, 20)])
        said[flag] = done.stderr  # the summary line goes with the progress bar, to stderr
    bfloat16 = inference_precision(torch.device("cpu"), True) == torch.bfloat16  # where this CPU has AMX
    assert ("in bfloat16" in said["--mixed-precision"]) == bfloat16 and "bfloat16" not in said["--no-mixed-precision"]
    assert np.mean(masks["--mixed-precision"] != masks["--no-mixed-precision"]) < 0.005


def test_bad_inputs_are_one_line(surgery_dir: Path, labels: Path, checkpoint: Path, tmp_path: Path) -> None:
    video = str(surgery_dir / "video.mp4")
    done = run("train", "--video", video, "--labels", str(tmp_path / "nope"), "--out", str(tmp_path / "m.ckpt"))
    assert "nope" in one_line_error(done)
    done = run("train", "--video", video, "--labels", str(labels), "--profile", "slow", "--out", str(tmp_path / "m"))
    assert "--profile" in one_line_error(done)
    not_a_model = tmp_path / "model.ckpt"
    not_a_model.write_bytes(b"definitely not safetensors")
    done = run("segment", "--video", video, "--model", str(not_a_model), "--out", str(tmp_path / "o"))
    assert "model.ckpt" in one_line_error(done)
    done = run("segment", "--video", video, "--model", str(checkpoint), "--frames", "35-99",
               "--out", str(tmp_path / "o"))
    assert "outside the video" in one_line_error(done)
    assert not (tmp_path / "o").exists() and not (tmp_path / "m.ckpt").exists(), "failed runs leave nothing behind"


def test_labels_off_the_video_grid_are_refused(surgery_dir: Path, tmp_path: Path) -> None:
    folder = tmp_path / "labels"
    io.write_mask_png(folder / io.mask_filename(0), np.zeros((100, 100), np.uint8))
    io.write_mask_png(folder / io.mask_filename(5), np.zeros((100, 100), np.uint8))
    done = run("train", "--video", str(surgery_dir / "video.mp4"), "--labels", str(folder),
               "--out", str(tmp_path / "m.ckpt"))
    assert "raw pixel grid" in one_line_error(done)


def test_segment_drops_regions_no_arm_reaches_with_joints_and_surgery(
    surgery_dir: Path, checkpoint: Path, tmp_path: Path
) -> None:
    model = checkpoint  # it records its labels' T* (the true T here)
    video = str(surgery_dir / "video.mp4")
    masks = {}
    for name, extra in (("all", []), ("arm", ["--joints", str(surgery_dir / "joints.csv"),
                                               "--surgery", str(surgery_dir / "surgery.json")])):
        done = run("segment", "--video", video, "--model", str(model), "--frames", "10,30", "--threshold", "0.2",
                   "--out", str(tmp_path / name), "--quiet", *extra)
        assert done.returncode == 0, done.stderr
        masks[name] = [io.read_mask_png(tmp_path / name / io.mask_filename(i)).astype(bool) for i in (10, 30)]
    for every, kept in zip(masks["all"], masks["arm"], strict=True):
        assert not (kept & ~every).any()  # only whole regions are dropped
        n, regions = cv2.connectedComponents(every.astype(np.uint8), connectivity=8)
        for r in range(1, n):
            region = regions == r
            assert region[kept].all() or not region[kept].any()


def test_arm_regions_need_both_files_and_a_calibrated_model(
    surgery_dir: Path, checkpoint: Path, plain_checkpoint: Path, tmp_path: Path
) -> None:
    video = str(surgery_dir / "video.mp4")
    done = run("segment", "--video", video, "--model", str(checkpoint), "--joints", str(surgery_dir / "joints.csv"),
               "--out", str(tmp_path / "o"))
    assert "--joints and --surgery go together" in one_line_error(done)
    done = run("segment", "--video", video, "--model", str(plain_checkpoint),
               "--joints", str(surgery_dir / "joints.csv"), "--surgery", str(surgery_dir / "surgery.json"),
               "--out", str(tmp_path / "o"))
    assert "records no T_cam_robot" in one_line_error(done)
    assert not (tmp_path / "o").exists()
