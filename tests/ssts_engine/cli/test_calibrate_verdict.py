"""`ssts calibrate` says how far T* can be trusted: the verdict printed, in calibration.json, and
the contact sheet overview.png beside it."""

import json
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

pytestmark = pytest.mark.slow  # runs `ssts calibrate`


def test_calibrate_prints_its_verdict_and_writes_the_contact_sheet(
    calibrated: tuple[Path, subprocess.CompletedProcess[str]],
) -> None:
    out, done = calibrated
    assert done.returncode == 0, done.stderr
    quality = json.loads((out / "calibration.json").read_text())["quality"]
    assert quality["verdict"] in ("ok", "doubtful", "failed")
    assert set(quality["frames"]) == {"0", "4", "8", "12", "16"}
    assert {"colour_both_sides", "edges_both_sides", "unseen_share", "f1_mean"} <= set(quality["checks"])
    lines = done.stderr.splitlines()  # what the command says goes to stderr, as its progress
    assert f"verdict: {quality['verdict']}" in lines
    for reason in quality["reasons"]:
        assert f"  - {reason}" in lines
    assert any(str(out / "overview.png") in line for line in lines)

    sheet = cv2.imread(str(out / "overview.png"), cv2.IMREAD_COLOR)
    assert sheet is not None and sheet.shape[1] == 3 * (320 + 8) + 8  # 5 frames: 3 columns of 320 px
    assert np.all(sheet == (0, 255, 0), axis=2).sum() > 100  # T*'s outlines (green)
    assert np.all(sheet == (255, 0, 255), axis=2).sum() > 100  # the guess's (magenta)
