"""Table II's target ratio over several training seeds.

`bench/table2.py` trains each network once, from one seed. Training from 19 frames is a
stochastic process (initial weights, augmentations, batch order), so one run's SSTS / FSL
ratio carries that run's luck. Here each surgery is generated, read back and calibrated once
(seed 0, as in Table II); then SSTS (its labels at T*) and FSL (the ground truth of the same
frames) are trained with the fast profile from each of `--train-seeds` and scored on Table
II's 30 test frames at the product's defaults (the profile's threshold, arm regions, no CRF).
It prints each seed's IoU and ratio, then the means: SSTS IoU >= 0.95 x FSL IoU is read on the
means over the seeds. Seed 0 is Table II's own run.

    .venv/bin/python bench/training_seeds.py --surgeries invivo --train-seeds 0 1 2 3 4
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.table2 import PRESETS, test_frames, trained_segmenter
from ssts_engine import io
from ssts_engine.arms import ArmLabeller
from ssts_engine.calibration import CalibrationConfig, calibrate
from ssts_engine.cli import load_calibration_frames
from ssts_engine.segmentation import MetricsAccumulator, profile
from ssts_engine.synth import generate, preset, write_synthetic_surgery


def run_surgery(
    name: str, seeds: list[int], frame_count: int, holdout_projected: bool
) -> list[tuple[int, float, float]]:
    """(seed, SSTS IoU, FSL IoU) per training seed, full frame, at the product's defaults."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_synthetic_surgery(generate(preset(name, seed=0, frame_count=frame_count)), folder)  # type: ignore[arg-type]
        surgery = io.load_surgery(folder / "surgery.json")
        video, joints = folder / "video.mp4", folder / "joints.csv"
        calib_frames = load_calibration_frames(video, joints, surgery, None)
        tests = load_calibration_frames(video, joints, surgery, ",".join(map(str, test_frames(frame_count))))
        truth = {i: io.read_mask_png(folder / "ground_truth" / io.mask_filename(i))
                 for i in [f.index for f in calib_frames] + [f.index for f in tests]}
    calibration = calibrate(surgery, calib_frames, CalibrationConfig(seed=0))
    labeller = ArmLabeller(surgery, calibration.T_cam_robot)
    images = [f.image for f in calib_frames]
    labels = {"SSTS": [calibration.labels[f.index] for f in calib_frames],
              "FSL": [truth[f.index] for f in calib_frames]}
    rows = []
    for seed in seeds:
        fast = dataclasses.replace(profile("fast"), seed=seed, holdout_projected=holdout_projected)
        # FSL's hand-made masks are used as they are (no GrabCut refinement), as in Table II.
        configs = {"SSTS": fast, "FSL": dataclasses.replace(fast, grabcut_labels=False)}
        iou = {}
        for method, config in configs.items():
            segmenter, _ = trained_segmenter(images, labels[method], config)
            accumulator = MetricsAccumulator(config.threshold)
            for result, frame in zip(segmenter.segment((f.index, f.image) for f in tests), tests, strict=True):
                kept = labeller.label(result.probability > config.threshold, frame.joints, drop_unreached=True) != 0
                accumulator.add(truth[frame.index], np.where(kept, result.probability, 0.0))
            iou[method] = accumulator.result().iou
        rows.append((seed, iou["SSTS"], iou["FSL"]))
        print(f"| {name} | {seed} | {iou['SSTS']:.4f} | {iou['FSL']:.4f} | {iou['SSTS'] / iou['FSL']:.3f} |",
              flush=True)
    return rows


def _spread(values: list[float]) -> float:
    return statistics.stdev(values) if len(values) > 1 else 0.0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--surgeries", nargs="+", default=list(PRESETS), choices=PRESETS)
    p.add_argument("--train-seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--frame-count", type=int, default=300)
    p.add_argument("--holdout-projected", action="store_true",
                   help="hold out 3 projected frames for early stopping (`holdout_projected`; the fast "
                   "profile holds out corrected frames only, so without them every frame trains)")
    p.add_argument("--threads", type=int, help="torch's CPU threads (default: torch's own)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print("| surgery | training seed | SSTS IoU | FSL IoU | SSTS / FSL |")
    print("|---|---|---|---|---|")
    summary = []
    for name in args.surgeries:
        rows = run_surgery(name, args.train_seeds, args.frame_count, args.holdout_projected)
        ssts, fsl = [r[1] for r in rows], [r[2] for r in rows]
        summary.append(f"{name}: SSTS {statistics.mean(ssts):.4f} (sd {_spread(ssts):.4f}), FSL "
                       f"{statistics.mean(fsl):.4f} (sd {_spread(fsl):.4f}), ratio of the means "
                       f"{statistics.mean(ssts) / statistics.mean(fsl):.3f} (target >= 0.95), per seed "
                       f"{min(s / f for s, f in zip(ssts, fsl, strict=True)):.3f}-"
                       f"{max(s / f for s, f in zip(ssts, fsl, strict=True)):.3f}")
    print("\n" + "\n".join(summary))


if __name__ == "__main__":
    main()
