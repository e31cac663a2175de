"""The `ssts` command as a user runs it: real processes, real files."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

SSTS = [sys.executable, "-m", "ssts_engine"]


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run([*SSTS, *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


@pytest.fixture(scope="session")
def surgery_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("surgery")
    done = run("synth", "--preset", "phantom", "--seed", "3", "--frames", "40", "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="session")
def calibrated(
    surgery_dir: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """`ssts calibrate` run once on five frames of the surgery: its output folder and the process."""
    out = tmp_path_factory.mktemp("calibration") / "calib"
    done = run(
        "calibrate", "--video", str(surgery_dir / "video.mp4"), "--joints", str(surgery_dir / "joints.csv"),
        "--surgery", str(surgery_dir / "surgery.json"), "--frames", "0,4,8,12,16", "--iterations", "200",
        "--out", str(out), "--quiet",
    )
    return out, done


def one_line_error(done: subprocess.CompletedProcess[str]) -> str:
    assert done.returncode != 0
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("error:")
    return lines[0]
