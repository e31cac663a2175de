"""Does each GrabCut shortcut change the answer?

On each generated surgery, a fixed set of poses (half drawn over the search box, half near
the true pose, where the search ends) is scored with the paper's cost (full resolution,
whole frame, 5 GrabCut iterations) and with each shortcut (crop to the probable region plus
a margin, reduced resolution, fewer iterations). For each variant it prints the time per
pose (19 frames, all cores), the correlation of its scores with the full cost's, and the
label IoU against ground truth of the pose it ranks best, next to the full cost's choice.
A shortcut is kept only if that IoU drops by at most 0.01.

    .venv/bin/python bench/grabcut_shortcuts.py [--poses 24] [--surgeries phantom colon invivo]

With `--judge` it measures the shortcuts where they are used, on the benchmark itself: the
robust calibration of each surgery with its F'1 judge at the paper's full cost, and with
each shortcut judge, from the same seed; the label IoU at T* of each is compared with the
full cost's. A shortcut is kept only if it drops by at most 0.01; with `--seeds 0 1 ... 9`
on the mean over the seeds (one seed's comparison is a near-tie's coin flip, see
docs/benchmarks.md).

    .venv/bin/python bench/grabcut_shortcuts.py --judge --seeds 0 1 2 3 4 --judges "crop + half, 3 it (default)"

`--results FILE` keeps each calibration's IoU and wall there and reads back the runs it holds
(by surgery, judge and seed) instead of running them again, so another shortcut is compared
with the same full-cost runs. Calibration is deterministic on the CPU; the file is only valid
for the code that wrote it.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.calibration import PRESETS, mean_iou
from ssts_engine import io
from ssts_engine.calibration import CalibrationConfig, JudgeConfig, PaperCost, PaperCostConfig, Problem, calibrate
from ssts_engine.cli import load_calibration_frames
from ssts_engine.geometry import correction_between
from ssts_engine.synth import generate, preset, write_synthetic_surgery

VARIANTS = {
    "paper (full, 5 it)": PaperCostConfig(),
    "crop": PaperCostConfig(crop_margin_px=24),
    "half": PaperCostConfig(scale=0.5),
    "crop + half": PaperCostConfig(scale=0.5, crop_margin_px=24),
    "crop + half, 3 it": PaperCostConfig(scale=0.5, crop_margin_px=24, grabcut_iterations=3),
    "crop + half, 1 it": PaperCostConfig(scale=0.5, crop_margin_px=24, grabcut_iterations=1),
    "crop + quarter, 3 it": PaperCostConfig(scale=0.25, crop_margin_px=24, grabcut_iterations=3),
}


JUDGES = {
    "paper (full, 5 it)": PaperCostConfig(),
    "crop + half, 3 it (default)": PaperCostConfig(scale=0.5, crop_margin_px=24, grabcut_iterations=3),
    "crop + half, 1 it": PaperCostConfig(scale=0.5, crop_margin_px=24, grabcut_iterations=1),
    "crop + quarter, 3 it": PaperCostConfig(scale=0.25, crop_margin_px=24, grabcut_iterations=3),
    "half, 5 it": PaperCostConfig(scale=0.5),
    "crop, 5 it": PaperCostConfig(crop_margin_px=24),
}


def load(name: str, seed: int) -> tuple:
    with tempfile.TemporaryDirectory() as tmp:
        synth = generate(preset(name, seed=seed, frame_count=300))
        write_synthetic_surgery(synth, Path(tmp))
        surgery = io.load_surgery(Path(tmp) / "surgery.json")
        frames = load_calibration_frames(Path(tmp) / "video.mp4", Path(tmp) / "joints.csv", surgery, None)
        truth = {f.index: io.read_mask_png(Path(tmp) / "ground_truth" / io.mask_filename(f.index)) for f in frames}
    return synth, surgery, frames, truth


def judge_comparison(args: argparse.Namespace) -> None:
    """Per surgery and seed, the label IoU at T* with each judge; with several seeds, their means.
    The search is stochastic: one seed's near-tie between two candidates can flip with the
    judge's GrabCut noise, so the 0.01 criterion is read on the mean over seeds."""
    print("| surgery | judge | seed | IoU at T* | IoU at T* with the full-cost judge | wall (s) | kept |")
    print("|---|---|---|---|---|---|---|")
    kept_runs = json.loads(args.results.read_text()) if args.results is not None and args.results.exists() else {}
    reference = next(iter(JUDGES))
    judges = {k: v for k, v in JUDGES.items()
              if (k == reference and args.reference) or (k != reference and (not args.judges or k in args.judges))}
    for name in args.surgeries:
        _, surgery, frames, truth = load(name, 0)
        ious: dict[str, list[float]] = {label: [] for label in judges}
        for seed in args.seeds:
            for label, judge in judges.items():
                key = f"{name}/{label}/{seed}"
                if key in kept_runs:
                    kept_wall = kept_runs[key].get("wall_s")
                    iou = kept_runs[key]["iou"]
                    wall = (f"{kept_wall:.1f}" if kept_wall is not None else "-") + " (kept)"
                else:
                    result = calibrate(surgery, frames, CalibrationConfig(seed=seed, judge=JudgeConfig(cost=judge)))
                    iou, wall = mean_iou(result.labels, truth), f"{result.elapsed_s:.1f}"
                    if args.results is not None:
                        kept_runs[key] = {"iou": iou, "wall_s": result.elapsed_s}
                        args.results.write_text(json.dumps(kept_runs, indent=1, sort_keys=True))
                ious[label].append(iou)
                full = ious[reference][-1] if args.reference else None
                print(f"| {name} | {label} | {seed} | {iou:.3f} | {_value(full)} | {wall} | "
                      f"{_kept(label, iou, full)} |", flush=True)
        if len(args.seeds) > 1:
            full_mean = float(np.mean(ious[reference])) if args.reference else None
            for label, values in ious.items():
                mean = float(np.mean(values))
                print(f"| {name} | {label} | mean of {len(values)} | {mean:.4f} | {_value(full_mean, 4)} | - | "
                      f"{_kept(label, mean, full_mean)} |", flush=True)


def _kept(label: str, iou: float, full: float | None) -> str:
    if label.startswith("paper"):
        return "reference"
    return "-" if full is None else ("yes" if iou >= full - 0.01 else "no")


def _value(iou: float | None, digits: int = 3) -> str:
    return "-" if iou is None else f"{iou:.{digits}f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--surgeries", nargs="+", default=list(PRESETS), choices=PRESETS)
    p.add_argument("--poses", type=int, default=24)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--judge", action="store_true", help="compare the judges of the robust calibration instead")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="--judge: the calibration seeds")
    p.add_argument("--judges", nargs="+", choices=list(JUDGES)[1:], help="--judge: only these shortcuts")
    p.add_argument("--reference", action=argparse.BooleanOptionalAction, default=True,
                   help="--judge: also run the full-cost judge (--no-reference: the shortcuts alone)")
    p.add_argument("--results", type=Path, help="--judge: JSON of the runs, read back instead of run again")
    args = p.parse_args()
    if args.judge:
        judge_comparison(args)
        return
    rng = np.random.default_rng(args.seed)
    print("| surgery | variant | ms per pose | corr. with full | IoU of its best pose | IoU of full's best | kept |")
    print("|---|---|---|---|---|---|---|")
    for name in args.surgeries:
        with tempfile.TemporaryDirectory() as tmp:
            synth = generate(preset(name, seed=args.seed, frame_count=300))
            write_synthetic_surgery(synth, Path(tmp))
            surgery = io.load_surgery(Path(tmp) / "surgery.json")
            frames = load_calibration_frames(Path(tmp) / "video.mp4", Path(tmp) / "joints.csv", surgery, None)
            truth = {f.index: io.read_mask_png(Path(tmp) / "ground_truth" / io.mask_filename(f.index))
                     for f in frames}
        problem = Problem(surgery, frames)
        x_true = np.concatenate(correction_between(surgery.T_cam_robot_guess, synth.T_cam_robot_true, problem.pivot))
        half = args.poses // 2
        poses = [rng.uniform(problem.lower, problem.upper) for _ in range(args.poses - half)]
        spread = 0.04 * (problem.upper - problem.lower)
        poses += [np.clip(x_true + rng.normal(0, 1, 6) * spread, problem.lower, problem.upper) for _ in range(half)]
        ious = np.array([mean_iou(problem.labels(problem.transform(x)), truth) for x in poses])
        full_scores = None
        for label, config in VARIANTS.items():
            cost = PaperCost(problem, config, workers=2)
            started = time.perf_counter()
            scores = np.array([cost(x) for x in poses])
            ms = (time.perf_counter() - started) / len(poses) * 1e3
            cost.close()
            if full_scores is None:
                full_scores = scores
            corr = float(np.corrcoef(scores, full_scores)[0, 1])
            best_iou = float(ious[int(np.argmax(scores))])
            full_best = float(ious[int(np.argmax(full_scores))])
            kept = "yes" if best_iou >= full_best - 0.01 else "no"
            print(f"| {name} | {label} | {ms:.0f} | {corr:.3f} | {best_iou:.3f} | {full_best:.3f} | {kept} |",
                  flush=True)


if __name__ == "__main__":
    main()
