"""What `--mixed-precision` changes on a CPU: the fast profile's network segmenting in float32 and
in its mixed precision (bfloat16 where the CPU has AMX; float32 again where it has not).

Per generated surgery: calibrates, trains once (fast profile, float32 as always), then segments
Table II's 30 test frames both ways (IoU at the checkpoint's threshold, full frame and with arm
regions, as `bench/table2.py` scores them) and the whole 300-frame video both ways (frames per
second: decoding and network, and the network alone). Also how far the two probability maps
lie apart and on how many pixels the masks differ.

    .venv/bin/python bench/precision.py [--surgeries phantom colon invivo]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ssts_engine import io
from ssts_engine.arms import ArmLabeller
from ssts_engine.calibration import CalibrationConfig, calibrate
from ssts_engine.cli import load_calibration_frames
from ssts_engine.segmentation import (
    MetricsAccumulator,
    Segmenter,
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    profile,
    train,
)
from ssts_engine.synth import generate, preset, write_synthetic_surgery

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table2 import PRESETS, test_frames  # Table II's surgeries and test frames


def run_surgery(name: str, seed: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_synthetic_surgery(generate(preset(name, seed=seed, frame_count=300)), folder)  # type: ignore[arg-type]
        surgery = io.load_surgery(folder / "surgery.json")
        video, joints = folder / "video.mp4", folder / "joints.csv"
        calib = load_calibration_frames(video, joints, surgery, None)
        tests = load_calibration_frames(video, joints, surgery, ",".join(map(str, test_frames(300))))
        calibration = calibrate(surgery, calib, CalibrationConfig(seed=seed))
        config = profile("fast")
        trained = train([f.image for f in calib], [calibration.labels[f.index] for f in calib], config)
        checkpoint = checkpoint_from_bytes(checkpoint_to_bytes(trained))
        labeller = ArmLabeller(surgery, calibration.T_cam_robot)
        threshold = checkpoint.threshold
        maps = {}
        for mixed_precision in (None, True):
            segmenter = Segmenter(checkpoint, batch_size=8, mixed_precision=mixed_precision)
            full, regions = MetricsAccumulator(threshold), MetricsAccumulator(threshold)
            outputs = segmenter.segment((f.index, f.image) for f in tests)
            maps[mixed_precision] = {r.index: r.probability for r in outputs}
            for f in tests:
                truth = io.read_mask_png(folder / "ground_truth" / io.mask_filename(f.index))
                probability = maps[mixed_precision][f.index]
                full.add(truth, probability)
                kept = labeller.label(probability >= threshold, f.joints, drop_unreached=True) != 0
                regions.add(truth, np.where(kept, probability, 0.0))
            whole = Segmenter(checkpoint, batch_size=8, mixed_precision=mixed_precision)
            started = time.perf_counter()
            count = sum(1 for _ in whole.segment(io.iter_frames(video)))
            fps = count / (time.perf_counter() - started)
            precision = str(segmenter.precision or torch.float32).removeprefix("torch.")
            print(f"| {name} | {precision} | {full.result().iou:.4f} | {regions.result().iou:.4f} | "
                  f"{fps:.1f} | {whole.stats.frames_per_second:.1f} |", flush=True)
        apart = max(float(np.abs(maps[True][i] - maps[None][i]).max()) for i in maps[None])
        differ = sum(int(((maps[True][i] >= threshold) != (maps[None][i] >= threshold)).sum()) for i in maps[None])
        pixels = sum(m.size for m in maps[None].values())
        print(f"{name}: probabilities at most {apart:.4f} apart; masks differ on {differ} of {pixels} pixels "
              f"({differ / pixels:.1e})", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--surgeries", nargs="+", default=list(PRESETS), choices=PRESETS)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}")
    print("| surgery | precision | IoU | IoU, arm regions | frames/s, decoding and network | network only |")
    print("|---|---|---|---|---|---|")
    for name in args.surgeries:
        run_surgery(name, args.seed)


if __name__ == "__main__":
    main()
