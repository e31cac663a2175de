"""`ssts demo`, the README's main job: generate, calibrate, train, segment, report."""

from pathlib import Path

import pytest

from .conftest import run


@pytest.mark.slow
def test_demo_runs_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    # The shortest surgery the demo takes (the default is 300 frames) and a shorter search: the same
    # steps, less work.
    done = run("demo", "--out", str(out), "--epochs", "1", "--frames", "50", "--iterations", "300")
    assert done.returncode == 0, done.stderr
    assert (out / "calibration" / "calibration.json").is_file()
    # A label per calibration frame: the default 19, but the first 20% of 50 frames holds only 10.
    assert len(list((out / "calibration" / "labels").glob("*.png"))) == 10
    assert (out / "model.ckpt").is_file()
    assert len(list((out / "segmentation").glob("*.png"))) == 50
    assert len(list((out / "overlays").glob("*.png"))) == 6
    report = (out / "report.html").read_text()
    assert "SSTS IoU vs truth" in report and 'src="overlays/' in report
    assert (out / "report.png").is_file()
    assert "label IoU" in done.stderr and "frames 15+" in done.stderr


def test_demo_refuses_a_surgery_too_short_to_judge_and_a_search_of_nothing(tmp_path: Path) -> None:
    done = run("demo", "--out", str(tmp_path / "demo"), "--frames", "10")
    assert done.returncode == 2 and "--frames must be at least 50, got 10" in done.stderr
    done = run("demo", "--out", str(tmp_path / "demo"), "--iterations", "0")
    assert done.returncode == 2 and "--iterations must be at least 1, got 0" in done.stderr
    assert not (tmp_path / "demo").exists()
