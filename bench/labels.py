"""How good the training labels are: the projection at T* against GrabCut's refinement of it.

For each generated surgery (the calibration benchmark's three), it calibrates on the default
19 frames (robust method, from the surgery's guess), then scores on those same frames, against
the ground truth, the labels the network would train on: the projections at T* themselves
(the paper's labels, `--no-grabcut-labels`) and GrabCut's segmentation seeded from each
(`grabcut_labels`, the fast profile's default). It prints the mean and the worst frame IoU.

    .venv/bin/python bench/labels.py [--surgeries phantom colon invivo]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ssts_engine import io
from ssts_engine.calibration import CalibrationConfig, calibrate
from ssts_engine.cli import load_calibration_frames
from ssts_engine.segmentation import grabcut_labels
from ssts_engine.synth import generate, preset, write_synthetic_surgery

PRESETS = ("phantom", "colon", "invivo")


def iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(bool), b.astype(bool)
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 1.0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--surgeries", nargs="+", default=list(PRESETS), choices=PRESETS)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print("| surgery | labels | mean IoU | worst frame |")
    print("|---|---|---|---|")
    for name in args.surgeries:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            write_synthetic_surgery(generate(preset(name, seed=args.seed, frame_count=300)), folder)
            surgery = io.load_surgery(folder / "surgery.json")
            frames = load_calibration_frames(folder / "video.mp4", folder / "joints.csv", surgery, None)
            calibration = calibrate(surgery, frames, CalibrationConfig(seed=args.seed))
            truths = [io.read_mask_png(folder / "ground_truth" / io.mask_filename(f.index)) for f in frames]
            projections = [calibration.labels[f.index] for f in frames]
            refined = grabcut_labels([f.image for f in frames], projections, args.seed)
            for label, masks in (("projections at T*", projections), ("refined by GrabCut", refined)):
                scores = [iou(m, t) for m, t in zip(masks, truths, strict=True)]
                print(f"| {name} | {label} | {np.mean(scores):.3f} | {min(scores):.3f} |", flush=True)


if __name__ == "__main__":
    main()
