"""Speed of the whole pipeline on one generated surgery, run alone (targets: docs/benchmarks.md).

Calibrates from the surgery's guess, trains the network on the labels at T* with the fast
profile, then segments the whole video streamed from disk, and runs the CRF on 30 frames.
It prints each wall time and the segmentation throughput: network only, and end to end
(decoding, network, resizing back and writing the mask PNGs, as `ssts segment` does).

    .venv/bin/python bench/speed.py [--surgery invivo] [--no-grabcut-labels]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ssts_engine import io
from ssts_engine.calibration import CalibrationConfig, calibrate
from ssts_engine.cli import load_calibration_frames
from ssts_engine.segmentation import (
    CrfConfig,
    Segmenter,
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    dense_crf,
    profile,
    train,
)
from ssts_engine.synth import generate, preset, write_synthetic_surgery


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--surgery", default="invivo", choices=("phantom", "colon", "invivo"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-grabcut-labels", action="store_true",
                   help="train on the projections as they are (the fast profile's former default)")
    args = p.parse_args()
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_synthetic_surgery(generate(preset(args.surgery, seed=args.seed, frame_count=300)), folder)  # type: ignore[arg-type]
        surgery = io.load_surgery(folder / "surgery.json")
        video = folder / "video.mp4"
        frames = load_calibration_frames(video, folder / "joints.csv", surgery, None)

        result = calibrate(surgery, frames, CalibrationConfig(seed=args.seed))
        print(f"calibration (19 frames, robust): {result.elapsed_s:.1f} s")

        config = dataclasses.replace(profile("fast"), seed=args.seed)
        if args.no_grabcut_labels:
            config = dataclasses.replace(config, grabcut_labels=False)
        started = time.perf_counter()
        trained = train([f.image for f in frames], [result.labels[f.index] for f in frames], config)
        h = trained.history
        labels = "GrabCut-refined labels" if config.grabcut_labels else "the projections as labels"
        print(f"training (fast profile, {config.input_size} px, {len(trained.train_frames)} frames, {labels}): "
              f"{time.perf_counter() - started:.1f} s, {len(h.train_loss)} epochs (kept {h.best_epoch}), "
              f"{h.elapsed_s / len(h.train_loss):.2f} s per epoch")

        checkpoint = checkpoint_from_bytes(checkpoint_to_bytes(trained))
        for mixed_precision in (None, True):  # the default, then `--mixed-precision`
            segmenter = Segmenter(checkpoint, batch_size=8, mixed_precision=mixed_precision)
            started = time.perf_counter()
            count = 0
            for r in segmenter.segment(io.iter_frames(video)):
                io.write_mask_png(folder / "masks" / io.mask_filename(r.index), r.mask)
                count += 1
            wall = time.perf_counter() - started
            precision = str(segmenter.precision or torch.float32).removeprefix("torch.")
            print(f"segmentation of {count} frames (760x570, {config.input_size} px input, "
                  f"mixed_precision={mixed_precision}: {precision}): {count / wall:.1f} frames/s end to end, "
                  f"{segmenter.stats.frames_per_second:.1f} frames/s network only")

        segmenter = Segmenter(checkpoint, batch_size=8)
        tests = list(io.read_frames(video, range(90, 300, 7)).items())
        probabilities = {r.index: r.probability for r in segmenter.segment(tests)}
        for label, crf in (("half resolution", CrfConfig(scale=0.5)), ("full resolution", CrfConfig())):
            started = time.perf_counter()
            for index, image in tests:
                dense_crf(image, probabilities[index], crf)
            print(f"CRF at {label}: {(time.perf_counter() - started) / len(tests) * 1000:.0f} ms per frame")


if __name__ == "__main__":
    main()
