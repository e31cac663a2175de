"""Training with a labeller's corrected frames, and which frames to correct.

For each generated surgery (ssts_engine.synth presets) it writes the video and joint log,
reads them back, calibrates on the default 19 frames of the first 20% (robust method, from
the surgery's own guess) as bench/table2.py does, then trains the fast profile on the
labels at T* with 0, 1, 3 and 10 corrected frames (`--counts`). A correction is the ground
truth of a frame: it replaces the projected label on a calibration frame and is added on
another. By default the corrected frames are spread evenly over the calibration span (the
centres of `count` equal parts of it); with `--spread video`, over the whole video as a
labeller working through it would pick them. A corrected frame spread over the video or
suggested lies at least `--test-gap` frames from every test frame (default 3: 0.12 s at
25 fps); it still teaches its neighbours, as it does in the product. FSL is the same network
trained on the ground truth of the 19 calibration frames (as Table II's FSL). Every network
is scored on Table II's 30 test frames of the last 70% at the product's defaults (the
profile's threshold 0.75, arm regions, no CRF), IoU pooled over the frames' pixels. With
`--anchored`, each count but 0 is also trained as a `calibrate` or `pipeline` job on the
corrected surgery would have it: the calibration anchored by the corrected frames, then its
labels at the new T* (and its field of view and arm regions) with the corrections; it prints
the labels' mean IoU against the ground truth beside the label-free T*'s.

At 3 corrections it also corrects the frames `suggest_frames` picks from the 0-correction
network's segmentation of the whole video (each frame's `frame_doubt` against the
projection at T*), twice: from every frame at least `--test-gap` from the test frames
("suggested", what the product would offer), and from the frames before the test span only
("suggested before the test span": no test frame's neighbour is trained on). It prints how
well `usefulness` ranks the frames: Spearman's correlation with the 0-correction network's
error (1 - IoU against the ground truth) over the video's frames.

    .venv/bin/python bench/corrections.py --surgeries invivo          # ~25 min a surgery on 2 cores
    .venv/bin/python bench/corrections.py --surgeries invivo --epochs 10 --counts 0 3   # a quick look

JSON (written after each surgery, so partial runs keep what they measured): bench/results/corrections.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.calibration import corrected_frames
from bench.table2 import test_frames
from ssts_engine import io
from ssts_engine.arms import ArmLabeller
from ssts_engine.calibration import CalibrationConfig, CalibrationResult, Problem, calibrate
from ssts_engine.cli import load_calibration_frames
from ssts_engine.corrections import merge_training_labels
from ssts_engine.segmentation import (
    FrameDoubt,
    MetricsAccumulator,
    Segmenter,
    TrainingConfig,
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    frame_doubt,
    profile,
    suggest_frames,
    train,
    usefulness,
)
from ssts_engine.synth import generate, preset, write_synthetic_surgery

PRESETS = ("phantom", "colon", "invivo", "colon_stained", "wide_angle", "dark_tools")
SUGGESTED = "3 suggested"
SUGGESTED_BEFORE = "3 suggested before the test span"
CHUNK = 50  # frames read, segmented and projected at a time


def evenly_spaced(first: int, last: int, count: int) -> list[int]:
    """The centres of `count` equal parts of [first, last]."""
    return sorted({round(first + (last - first) * (j + 0.5) / count) for j in range(count)})


def near(tests: Sequence[int], gap: int) -> set[int]:
    """The frames less than `gap` frames from a test frame (gap 1: the test frames)."""
    return {t + d for t in tests for d in range(1 - gap, gap)}


def spread_over_video(frame_count: int, count: int, tests: Sequence[int], gap: int) -> list[int]:
    """`count` frames spread evenly over the whole video, each at least `gap` frames from every
    test frame: the centres of `count` equal parts of it, each moved to the nearest frame so."""
    taken = near(tests, gap)
    chosen = []
    for centre in evenly_spaced(0, frame_count - 1, count):
        frame = min((f for f in range(frame_count) if f not in taken), key=lambda f: (abs(f - centre), f))
        taken.add(frame)
        chosen.append(frame)
    return sorted(chosen)


def spearman(a: Sequence[float], b: Sequence[float]) -> float:
    """Spearman's rank correlation (average ranks for ties)."""
    def ranks(values: Sequence[float]) -> np.ndarray:
        v = np.asarray(values, np.float64)
        order = np.argsort(v, kind="stable")
        r = np.empty(len(v))
        r[order] = np.arange(len(v))
        for value in np.unique(v):  # ties share their mean rank
            same = v == value
            r[same] = r[same].mean()
        return r
    ra, rb = ranks(a), ranks(b)
    return float(np.corrcoef(ra, rb)[0, 1]) if ra.std() > 0 and rb.std() > 0 else 0.0


def frame_iou(truth: np.ndarray, mask: np.ndarray) -> float:
    union = np.count_nonzero(truth | mask)
    return 1.0 if union == 0 else np.count_nonzero(truth & mask) / union


def run_surgery(name: str, args: argparse.Namespace, entry: dict[str, Any], save: Callable[[], None]) -> None:
    """Fill `entry` with the surgery's figures, calling `save` after each training."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        synth = generate(preset(name, seed=args.seed, frame_count=args.frame_count))  # type: ignore[arg-type]
        write_synthetic_surgery(synth, folder)
        surgery = io.load_surgery(folder / "surgery.json")
        video, joints = folder / "video.mp4", folder / "joints.csv"
        calib_frames = load_calibration_frames(video, joints, surgery, None)
        tests = load_calibration_frames(video, joints, surgery, ",".join(map(str, test_frames(args.frame_count))))
        test_indices = [f.index for f in tests]

        def truth(i: int) -> np.ndarray:
            return io.read_mask_png(folder / "ground_truth" / io.mask_filename(i))

        started = time.perf_counter()
        calibration = calibrate(surgery, calib_frames, CalibrationConfig(seed=args.seed))
        calibration_s = time.perf_counter() - started
        T_star = calibration.T_cam_robot
        fov = calibration.field_of_view
        height, width = calib_frames[0].image.shape[:2]
        labeller = ArmLabeller(surgery, T_star)
        # The projection at T* of any frame, with the calibration's field of view (not found again).
        described = dataclasses.replace(surgery, camera=dataclasses.replace(surgery.camera, field_of_view=fov))

        fast = profile("fast")
        if args.epochs is not None:
            fast = dataclasses.replace(fast, epochs=args.epochs)
        if args.corrected_weight is not None:
            fast = dataclasses.replace(fast, corrected_weight=args.corrected_weight)
        if args.validation_min is not None:
            fast = dataclasses.replace(fast, corrected_validation_min=args.validation_min)
        if args.holdout_frames is not None:
            fast = dataclasses.replace(fast, holdout_frames=args.holdout_frames)
        if args.holdout_projected:
            fast = dataclasses.replace(fast, holdout_projected=True)

        images = {f.index: f.image for f in calib_frames}
        projected = {f.index: calibration.labels[f.index] for f in calib_frames}
        span = (min(projected), max(projected))
        results: dict[str, dict[str, Any]] = {}
        entry.update({
            "calibration": {"elapsed_s": calibration_s, "frames": list(calibration.frames)},
            "test_frames": test_indices,
            "config": {"epochs": fast.epochs, "corrected_weight": fast.corrected_weight,
                       "corrected_validation_min": fast.corrected_validation_min,
                       "holdout_frames": fast.holdout_frames, "holdout_projected": fast.holdout_projected,
                       "train_seeds": args.train_seeds,
                       "spread": args.spread, "test_gap": args.test_gap},
            "methods": results,
            "ranking": None,
        })

        def score(segmenter: Segmenter, config: TrainingConfig, labeller: ArmLabeller) -> tuple[float, list[float]]:
            """Pooled IoU over the test frames, and each frame's (arm regions of `labeller`'s T*)."""
            accumulator = MetricsAccumulator(config.threshold)
            per_frame = []
            for result, frame in zip(segmenter.segment((f.index, f.image) for f in tests), tests, strict=True):
                kept = labeller.label(result.probability > config.threshold, frame.joints, drop_unreached=True) != 0
                accumulator.add(truth(frame.index), np.where(kept, result.probability, 0.0))
                per_frame.append(frame_iou(truth(frame.index) != 0, kept & (result.probability >= config.threshold)))
            return accumulator.result().iou, per_frame

        first_bytes = [b""]  # the checkpoint of the latest run's first seed

        def run(label: str, frames: Sequence[int], masks: Sequence[np.ndarray], corrected: Sequence[bool] | None,
                config: TrainingConfig, at: CalibrationResult = calibration) -> Segmenter:
            """Train from each training seed and score, with the field of view and the arm regions
            of the calibration `at`; the first seed's segmenter."""
            missing = [i for i in frames if i not in images]
            if missing:
                images.update(io.read_frames(video, missing))
            results[label] = {"frames": list(frames), "seeds": [],
                              "corrected_frames": [i for i, c in zip(frames, corrected, strict=True) if c]
                              if corrected else []}
            first: Segmenter | None = None
            for seed in args.train_seeds:
                t0 = time.perf_counter()
                # As the product trains and segments: within the calibration's field of view.
                at_view = at.field_of_view.mask(width, height) if at.field_of_view is not None else None
                trained = train([images[i] for i in frames], list(masks), dataclasses.replace(config, seed=seed),
                                view=at_view, corrected=corrected)
                train_s = time.perf_counter() - t0
                data = checkpoint_to_bytes(
                    trained, {"field_of_view": at.field_of_view.to_dict()} if at.field_of_view is not None else {})
                segmenter = Segmenter(checkpoint_from_bytes(data), batch_size=8)
                if first is None:
                    first, first_bytes[0] = segmenter, data
                iou, per_frame = score(segmenter, config, ArmLabeller(surgery, at.T_cam_robot))
                h = trained.history
                results[label]["seeds"].append({
                    "seed": seed, "iou": iou, "frame_iou": per_frame, "corrected_trained": h.corrected_trained,
                    "corrected_heldout": h.corrected_heldout, "epochs_run": len(h.train_loss),
                    "best_epoch": h.best_epoch, "train_s": train_s})
                results[label]["iou"] = float(np.mean([r["iou"] for r in results[label]["seeds"]]))
                print(f"  {name}: {label}, training seed {seed}: IoU {iou:.4f} ({len(frames)} frames, "
                      f"{h.corrected_trained} corrected trained, {h.corrected_heldout} held out; "
                      f"{len(h.train_loss)} epochs, kept {h.best_epoch}; {train_s:.0f} s)", flush=True)
                save()
            assert first is not None
            return first

        def with_corrections(label: str, chosen: Sequence[int]) -> Segmenter:
            merged = merge_training_labels(projected, {i: truth(i) for i in chosen})
            return run(label, merged.frames, merged.masks, merged.corrected, fast)

        def with_anchored_calibration(label: str, chosen: Sequence[int]) -> None:
            """As a pipeline job on corrected frames: calibrate anchored by them, then train on the
            new T*'s labels with the corrections."""
            sources = load_calibration_frames(video, joints, surgery, ",".join(map(str, chosen)))
            corrections = corrected_frames(synth, Problem(surgery, calib_frames), sources,
                                           {i: truth(i) for i in chosen})
            t0 = time.perf_counter()
            anchored = calibrate(surgery, calib_frames, CalibrationConfig(seed=args.seed), corrections=corrections)
            label_iou = [frame_iou(truth(i) != 0, anchored.labels[i] != 0) for i in projected]
            label_free_iou = [frame_iou(truth(i) != 0, projected[i] != 0) for i in projected]
            verdict = anchored.quality.verdict if anchored.quality is not None else None
            print(f"  {name}: {label}: calibrated in {time.perf_counter() - t0:.0f} s, verdict {verdict}, labels' "
                  f"mean IoU {np.mean(label_iou):.3f} (label-free {np.mean(label_free_iou):.3f})", flush=True)
            merged = merge_training_labels({i: anchored.labels[i] for i in projected}, {i: truth(i) for i in chosen})
            run(label, merged.frames, merged.masks, merged.corrected, fast, at=anchored)
            results[label]["labels_mean_iou"] = float(np.mean(label_iou))
            save()

        def spread(count: int) -> list[int]:
            if args.spread == "video":
                return spread_over_video(args.frame_count, count, test_indices, args.test_gap)
            return evenly_spaced(*span, count)

        base: Segmenter | None = None
        base_bytes = [b""]
        for count in args.counts:
            segmenter = with_corrections(str(count), spread(count) if count else [])
            if count == 0:
                base, base_bytes[0] = segmenter, first_bytes[0]
            elif args.anchored:
                with_anchored_calibration(f"{count}, anchored calibration", spread(count))
        if not args.no_fsl:
            order = sorted(projected)
            run("FSL (19 GT)", order, [truth(i) for i in order], None, dataclasses.replace(fast, grabcut_labels=False))

        if not args.no_suggested:
            if base is None:
                base, base_bytes[0] = with_corrections("0", []), first_bytes[0]
            if args.save_base is not None:  # for a look at the doubts' maps without training again
                args.save_base.mkdir(parents=True, exist_ok=True)
                (args.save_base / f"{name}_seed{args.seed}_0.ckpt").write_bytes(base_bytes[0])
            doubts, errors = video_doubts(base, fast.threshold, video, joints, surgery, described, labeller, T_star,
                                          args.frame_count, truth)
            frames_sorted = sorted(doubts)
            err = [errors[i] for i in frames_sorted]
            ranking = {
                "spearman_usefulness_error": spearman([usefulness(doubts[i]) for i in frames_sorted], err),
                "spearman_uncertainty_error": spearman([doubts[i].uncertainty for i in frames_sorted], err),
                "spearman_disagreement_error": spearman([doubts[i].disagreement for i in frames_sorted], err),
                "per_frame": {i: {**doubts[i].to_dict(), "error": errors[i]} for i in frames_sorted},
            }
            entry["ranking"] = ranking
            save()
            print(f"  {name}: Spearman with the 0-correction network's frame error over {len(err)} frames: "
                  f"usefulness {ranking['spearman_usefulness_error']:.3f}, uncertainty "
                  f"{ranking['spearman_uncertainty_error']:.3f}, disagreement "
                  f"{ranking['spearman_disagreement_error']:.3f}", flush=True)
            too_near = near(test_indices, args.test_gap)
            candidates = {i: d for i, d in doubts.items() if i not in too_near}
            before = {i: d for i, d in candidates.items() if i < min(test_indices)}
            for label, pool in ((SUGGESTED, candidates), (SUGGESTED_BEFORE, before)):
                picks = suggest_frames(pool, 3)
                print(f"  {name}: {label}: " + "; ".join(f"frame {s.frame} ({s.usefulness:.2f}: {s.reason})"
                                                         for s in picks), flush=True)
                if not args.no_suggested_training:
                    with_corrections(label, [s.frame for s in picks])
                results.setdefault(label, {})["suggestions"] = [dataclasses.asdict(s) for s in picks]
                save()


def video_doubts(
    segmenter: Segmenter, threshold: float, video: Path, joints: Path, surgery: Any, described: Any,
    labeller: ArmLabeller, T_star: np.ndarray, frame_count: int, truth: Callable[[int], np.ndarray],
) -> tuple[dict[int, FrameDoubt], dict[int, float]]:
    """Each frame's doubt (the product's mask: threshold and arm regions, against the projection
    at T*) and the network's true error there (1 - IoU against the ground truth)."""
    doubts: dict[int, FrameDoubt] = {}
    errors: dict[int, float] = {}
    for first in range(0, frame_count, CHUNK):
        last = min(frame_count, first + CHUNK) - 1
        frames = load_calibration_frames(video, joints, surgery, f"{first}-{last}")
        projections = Problem(described, frames).labels(T_star)
        for result, frame in zip(segmenter.segment((f.index, f.image) for f in frames), frames, strict=True):
            tool = labeller.label(result.mask, frame.joints, drop_unreached=True) != 0
            doubts[frame.index] = frame_doubt(result.probability, tool, projections[frame.index] != 0, threshold)
            errors[frame.index] = 1.0 - frame_iou(truth(frame.index) != 0, tool)
    return doubts, errors


def print_table(report: dict[str, Any], counts: Sequence[int]) -> None:
    anchored = [f"{c}, anchored calibration" for c in counts if c]
    run = {label for entry in report["surgeries"].values() for label in entry.get("methods", {})}
    columns = ([str(c) for c in counts] + [label for label in anchored if label in run]
               + ["FSL (19 GT)", SUGGESTED, SUGGESTED_BEFORE])
    print("\n| surgery | " + " | ".join(columns) + " | gain at 3 |")
    print("|---" * (len(columns) + 2) + "|")
    for name, entry in report["surgeries"].items():
        iou = {k: v["iou"] for k, v in entry["methods"].items() if "iou" in v}
        cells = [f"{iou[c]:.3f}" if c in iou else "-" for c in columns]
        gain = f"{iou['3'] - iou['0']:+.3f}" if "3" in iou and "0" in iou else "-"
        print(f"| {name} | " + " | ".join(cells) + f" | {gain} |", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--surgeries", nargs="+", default=list(PRESETS), choices=PRESETS)
    p.add_argument("--seed", type=int, default=0, help="the surgery's and the calibration's seed")
    p.add_argument("--train-seeds", type=int, nargs="+", default=[0], help="IoU is the mean over these")
    p.add_argument("--frame-count", type=int, default=300)
    p.add_argument("--counts", type=int, nargs="+", default=[0, 1, 3, 10], help="numbers of corrected frames")
    p.add_argument("--spread", choices=("calibration", "video"), default="calibration",
                   help="where the evenly spaced corrected frames lie: over the calibration span (replacing "
                   "projected labels there), or over the whole video but the test frames (added to the "
                   "calibration frames where they lie outside them)")
    p.add_argument("--test-gap", type=int, default=3,
                   help="frames at least between a corrected frame outside the calibration frames and any test "
                   "frame (1: anything but a test frame)")
    p.add_argument("--epochs", type=int, help="override the fast profile's epochs (for a quick look only)")
    p.add_argument("--corrected-weight", type=float, help="override the profile's corrected_weight")
    p.add_argument("--validation-min", type=int, help="override the profile's corrected_validation_min")
    p.add_argument("--holdout-frames", type=int,
                   help="override the profile's holdout_frames (0: no early stopping, the last epoch kept)")
    p.add_argument("--holdout-projected", action="store_true",
                   help="with too few corrected frames to validate on, hold out projected ones for early "
                   "stopping (the profile holds out none then)")
    p.add_argument("--anchored", action="store_true",
                   help="also, for each count but 0, calibrate anchored by the corrections (as a pipeline job "
                   "does) and train on that calibration's labels")
    p.add_argument("--no-fsl", action="store_true")
    p.add_argument("--no-suggested", action="store_true", help="neither suggestions nor their doubts")
    p.add_argument("--no-suggested-training", action="store_true", help="the suggestions and doubts, no training")
    p.add_argument("--threads", type=int, help="torch's CPU threads (1 is twice as fast on cores other work shares)")
    p.add_argument("--save-base", type=Path, help="folder to keep the 0-correction network's checkpoint in")
    p.add_argument("--json", type=Path, default=Path("bench/results/corrections.json"))
    args = p.parse_args()
    if args.test_gap < 1:
        p.error(f"--test-gap must be at least 1 (1 keeps only the test frames themselves out), got {args.test_gap}")
    if args.threads:
        torch.set_num_threads(args.threads)
    report: dict[str, Any] = {"machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} cores",
                              "argv": sys.argv[1:], "surgeries": {}}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    for name in args.surgeries:
        print(f"{name}:", flush=True)
        report["surgeries"][name] = {}
        run_surgery(name, args, report["surgeries"][name], lambda: args.json.write_text(json.dumps(report, indent=2)))
        print_table(report, args.counts)


if __name__ == "__main__":
    main()
