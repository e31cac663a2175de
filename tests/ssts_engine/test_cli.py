"""The `ssts` command as a user runs it: real processes, real files."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ssts_engine import io

SSTS = [sys.executable, "-m", "ssts_engine"]


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run([*SSTS, *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


@pytest.fixture(scope="module")
def surgery_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("surgery")
    done = run("synth", "--preset", "phantom", "--seed", "3", "--frames", "40", "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out


def test_synth_writes_what_a_user_uploads(surgery_dir: Path) -> None:
    for name in ("video.mp4", "joints.csv", "surgery.json", "truth.json"):
        assert (surgery_dir / name).is_file()
    info = io.probe_video(surgery_dir / "video.mp4")
    assert info.frame_count == 40
    assert len(list((surgery_dir / "ground_truth").glob("*.png"))) == 40


def test_calibrate_writes_calibration_and_labels(surgery_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "calib"
    done = run(
        "calibrate", "--video", str(surgery_dir / "video.mp4"), "--joints", str(surgery_dir / "joints.csv"),
        "--surgery", str(surgery_dir / "surgery.json"), "--frames", "0,4,8,12,16", "--iterations", "200",
        "--out", str(out), "--quiet",
    )
    assert done.returncode == 0, done.stderr
    doc = json.loads((out / "calibration.json").read_text())
    T = np.array(doc["T_cam_robot"])
    assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    assert doc["frames"] == [0, 4, 8, 12, 16]
    assert isinstance(doc["score"], float) and doc["trace"]
    names = sorted(p.name for p in (out / "labels").glob("*.png"))
    assert names == ["00000.png", "00004.png", "00008.png", "00012.png", "00016.png"]
    import cv2

    raw = cv2.imread(str(out / "labels" / "00004.png"), cv2.IMREAD_UNCHANGED)
    assert raw.shape == (570, 760) and set(np.unique(raw)) <= {0, 255} and raw.any()


def _one_line_error(done: subprocess.CompletedProcess[str]) -> str:
    assert done.returncode != 0
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("error:")
    return lines[0]


def test_missing_video_is_one_line_and_non_zero(surgery_dir: Path, tmp_path: Path) -> None:
    done = run(
        "calibrate", "--video", str(tmp_path / "nope.mp4"), "--joints", str(surgery_dir / "joints.csv"),
        "--surgery", str(surgery_dir / "surgery.json"), "--out", str(tmp_path / "o"),
    )
    assert "nope.mp4" in _one_line_error(done)
    assert not (tmp_path / "o").exists(), "a failed run leaves nothing behind"


def test_bad_surgery_names_the_field(surgery_dir: Path, tmp_path: Path) -> None:
    doc = json.loads((surgery_dir / "surgery.json").read_text())
    del doc["camera"]["fx"]
    bad = tmp_path / "surgery.json"
    bad.write_text(json.dumps(doc))
    done = run(
        "calibrate", "--video", str(surgery_dir / "video.mp4"), "--joints", str(surgery_dir / "joints.csv"),
        "--surgery", str(bad), "--out", str(tmp_path / "o"),
    )
    assert "camera.fx" in _one_line_error(done)


def test_joint_log_that_misses_frames_is_reported(surgery_dir: Path, tmp_path: Path) -> None:
    lines = (surgery_dir / "joints.csv").read_text().splitlines()
    header, rows = lines[0], lines[1:]
    short = tmp_path / "joints.csv"
    short.write_text("\n".join([header, *rows[: len(rows) // 3]]) + "\n")
    done = run(
        "calibrate", "--video", str(surgery_dir / "video.mp4"), "--joints", str(short),
        "--surgery", str(surgery_dir / "surgery.json"), "--frames", "0-39", "--out", str(tmp_path / "o"),
    )
    assert "does not cover" in _one_line_error(done)


def test_bad_option_values_are_one_line(surgery_dir: Path, tmp_path: Path) -> None:
    done = run(
        "calibrate", "--video", str(surgery_dir / "video.mp4"), "--joints", str(surgery_dir / "joints.csv"),
        "--surgery", str(surgery_dir / "surgery.json"), "--frames", "0-999", "--out", str(tmp_path / "o"),
    )
    assert "outside the video" in _one_line_error(done)
    done = run("synth", "--preset", "mars", "--out", str(tmp_path / "s"))
    assert "--preset" in _one_line_error(done)


@pytest.mark.slow
def test_demo_runs_end_to_end(tmp_path: Path) -> None:
    done = run("demo", "--out", str(tmp_path / "demo"))
    assert done.returncode == 0, done.stderr
    overlays = sorted((tmp_path / "demo" / "overlays").glob("*.png"))
    assert len(overlays) == 19
    assert (tmp_path / "demo" / "calibration" / "calibration.json").is_file()
    assert "label IoU against ground truth" in done.stderr
