"""`ssts synth` and `ssts calibrate` as a user runs them."""


import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ssts_engine import io

from .conftest import one_line_error, run

pytestmark = pytest.mark.slow  # runs `ssts` processes that calibrate


def test_synth_writes_what_a_user_uploads(surgery_dir: Path) -> None:
    for name in ("video.mp4", "joints.csv", "surgery.json", "truth.json"):
        assert (surgery_dir / name).is_file()
    info = io.probe_video(surgery_dir / "video.mp4")
    assert info.frame_count == 40
    assert len(list((surgery_dir / "ground_truth").glob("*.png"))) == 40


def test_calibrate_writes_calibration_and_labels(
    calibrated: tuple[Path, subprocess.CompletedProcess[str]],
) -> None:
    out, done = calibrated
    assert done.returncode == 0, done.stderr
    doc = json.loads((out / "calibration.json").read_text())
    T = np.array(doc["T_cam_robot"])
    assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    assert doc["frames"] == [0, 4, 8, 12, 16]
    assert isinstance(doc["score"], float) and doc["trace"]
    assert doc["field_of_view"] is None  # the phantom's frames show the scene everywhere
    names = sorted(p.name for p in (out / "labels").glob("*.png"))
    assert names == ["00000.png", "00004.png", "00008.png", "00012.png", "00016.png"]
    import cv2

    raw = cv2.imread(str(out / "labels" / "00004.png"), cv2.IMREAD_UNCHANGED)
    assert raw.shape == (570, 760) and set(np.unique(raw)) <= {0, 255} and raw.any()


def test_missing_video_is_one_line_and_non_zero(surgery_dir: Path, tmp_path: Path) -> None:
    done = run(
        "calibrate", "--video", str(tmp_path / "nope.mp4"), "--joints", str(surgery_dir / "joints.csv"),
        "--surgery", str(surgery_dir / "surgery.json"), "--out", str(tmp_path / "o"),
    )
    assert "nope.mp4" in one_line_error(done)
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
    assert "camera.fx" in one_line_error(done)


def test_joint_log_that_misses_frames_is_reported(surgery_dir: Path, tmp_path: Path) -> None:
    lines = (surgery_dir / "joints.csv").read_text().splitlines()
    header, rows = lines[0], lines[1:]
    short = tmp_path / "joints.csv"
    short.write_text("\n".join([header, *rows[: len(rows) // 3]]) + "\n")
    done = run(
        "calibrate", "--video", str(surgery_dir / "video.mp4"), "--joints", str(short),
        "--surgery", str(surgery_dir / "surgery.json"), "--frames", "0-39", "--out", str(tmp_path / "o"),
    )
    assert "does not cover" in one_line_error(done)


def test_bad_option_values_are_one_line(surgery_dir: Path, tmp_path: Path) -> None:
    done = run(
        "calibrate", "--video", str(surgery_dir / "video.mp4"), "--joints", str(surgery_dir / "joints.csv"),
        "--surgery", str(surgery_dir / "surgery.json"), "--frames", "0-999", "--out", str(tmp_path / "o"),
    )
    assert "outside the video" in one_line_error(done)
    done = run("synth", "--preset", "mars", "--out", str(tmp_path / "s"))
    assert "--preset" in one_line_error(done)


def test_a_missing_option_is_one_line(tmp_path: Path) -> None:
    assert "--video" in one_line_error(run("calibrate", "--out", str(tmp_path / "o")))


def test_the_commands_load_without_torch_or_scipy() -> None:
    """The engine's CLI with all its commands loaded imports neither torch nor scipy.optimize
    nor scipy.interpolate (together two and a half seconds): `ssts calibrate`, a `--help` or a
    refused option start without them; the commands that run the network import torch when
    they do."""
    probe = (
        "import sys\n"
        "import ssts_engine.cli\n"
        "print(sorted(m for m in ('torch', 'scipy.optimize', 'scipy.interpolate') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
