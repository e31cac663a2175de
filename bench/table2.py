"""The paper's Table II on generated surgeries.

For each surgery (phantom-like, colon-like, in-vivo-like) it writes the video and joint log,
reads them back as a user's would be, calibrates on 19 frames of the first 20% (robust
method, from the surgery's own guess), and tests on 30 frames of the last 70% (contact
included). It prints Accuracy, IoU, Recall, Precision and ROC AUC, pooled over the test
frames' pixels, for:

- the projection at the guess and at T* (the kinematic labels themselves);
- GrabCut on each frame seeded by the projection at T* (the paper's "Grabcut");
- SSTS: the network trained (fast profile) on the labels at T*, with and without the CRF;
  the fast profile refines those labels with GrabCut first, and "SSTS, projections as labels"
  is the same training on the projections themselves (the paper's way);
- FSL: the same network trained on the ground-truth masks of the same 19 frames (as they
  are: no GrabCut refinement of hand-made masks);
- each of SSTS, SSTS + CRF and FSL with the product's default step after the network: the
  regions of a frame's mask that no arm's projection at T* (from that frame's joints)
  overlaps are dropped ("arm regions");

plus training and segmentation times and frames per second (the whole video, streamed).
Where the surgery shows an instrument that its description leaves out (the in-vivo-like
one), every row is also scored as the paper scored its Table II: that instrument's pixels
left out of the metrics (its section V: "such parts of the GT images were not considered").
`--paper-epochs N` adds SSTS trained with the paper's profile for N epochs (its 1000 take
hours on a CPU). ROC curves and a grid of overlays are saved as PNG under `--out`.

    .venv/bin/python bench/table2.py                       # all three (~30 min on 2 cores)
    .venv/bin/python bench/table2.py --surgeries invivo --paper-epochs 40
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
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ssts_engine import io
from ssts_engine.arms import ArmLabeller
from ssts_engine.calibration import CalibrationConfig, Problem, calibrate
from ssts_engine.cli import load_calibration_frames
from ssts_engine.overlay import draw_overlay
from ssts_engine.report import picture_grid
from ssts_engine.segmentation import (
    CrfConfig,
    MetricsAccumulator,
    SegmentationMetrics,
    Segmenter,
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    dense_crf,
    grabcut_baseline,
    profile,
    train,
)
from ssts_engine.synth import generate, preset, write_synthetic_surgery

PRESETS = ("phantom", "colon", "invivo")
CRF_HALF = CrfConfig(scale=0.5)  # what `ssts segment --crf` uses
CRF_FULL = CrfConfig()
PLAIN = "SSTS, projections as labels"


def test_frames(frame_count: int, count: int = 30) -> list[int]:
    """`count` frames spread over the last 70% of the video."""
    return np.linspace(round(0.3 * frame_count), frame_count - 1, count).round().astype(int).tolist()


def trained_segmenter(images: list[np.ndarray], masks: list[np.ndarray], config: Any) -> tuple[Segmenter, float]:
    started = time.perf_counter()
    trained = train(images, masks, config)
    elapsed = time.perf_counter() - started
    # Through the checkpoint bytes, as `ssts segment` would load it.
    return Segmenter(checkpoint_from_bytes(checkpoint_to_bytes(trained)), batch_size=8), elapsed


def whole_video_fps(segmenter: Segmenter, video: Path) -> float:
    """Frames per second over the whole streamed video: decoding, network and resizing back."""
    started = time.perf_counter()
    count = sum(1 for _ in segmenter.segment(io.iter_frames(video)))
    return count / (time.perf_counter() - started)


def row(metrics: SegmentationMetrics) -> dict[str, float | None]:
    return {"accuracy": metrics.accuracy, "iou": metrics.iou, "mean_iou": metrics.mean_iou,
            "recall": metrics.recall, "precision": metrics.precision, "roc_auc": metrics.roc_auc}


def save_roc(path: Path, title: str, curves: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    for name, roc in curves.items():
        if roc is not None:
            ax.plot(roc.fpr, roc.tpr, label=f"{name} (AUC {roc.auc:.3f})")
    ax.plot([0, 1], [0, 1], color="grey", linewidth=0.5)
    ax.set(xlabel="false positive rate", ylabel="true positive rate", title=title, xlim=(0, 1), ylim=(0, 1))
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_surgery(name: str, args: argparse.Namespace) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        synth = generate(preset(name, seed=args.seed, frame_count=args.frame_count))  # type: ignore[arg-type]
        files = write_synthetic_surgery(synth, folder)
        surgery = io.load_surgery(folder / "surgery.json")
        video = folder / "video.mp4"
        calib_frames = load_calibration_frames(video, folder / "joints.csv", surgery, None)
        tests = load_calibration_frames(video, folder / "joints.csv", surgery,
                                        ",".join(map(str, test_frames(args.frame_count))))

        def truth(i: int) -> np.ndarray:
            return io.read_mask_png(folder / "ground_truth" / io.mask_filename(i))

        def left_out(i: int) -> np.ndarray | None:
            """The undescribed instrument's pixels, which the paper's protocol does not score."""
            if files.distractor_dir is None:
                return None
            return io.read_mask_png(files.distractor_dir / io.mask_filename(i)).astype(bool)

        calibration = calibrate(surgery, calib_frames, CalibrationConfig(seed=args.seed))
        test_problem = Problem(surgery, tests)
        at_guess = test_problem.labels(surgery.T_cam_robot_guess)
        at_tstar = test_problem.labels(calibration.T_cam_robot)

        calib_images = [f.image for f in calib_frames]
        fast = dataclasses.replace(profile("fast"), seed=args.seed)
        if args.epochs is not None:
            fast = dataclasses.replace(fast, epochs=args.epochs)
        if args.holdout_projected:
            fast = dataclasses.replace(fast, holdout_projected=True)
        as_they_are = dataclasses.replace(fast, grabcut_labels=False)
        projections = [calibration.labels[f.index] for f in calib_frames]
        ssts, ssts_train_s = trained_segmenter(calib_images, projections, fast)
        fsl, fsl_train_s = trained_segmenter(calib_images, [truth(f.index) for f in calib_frames], as_they_are)
        plain, plain_train_s = trained_segmenter(calib_images, projections, as_they_are)
        variants = {"SSTS": ssts, "FSL": fsl, PLAIN: plain}
        train_s = {"SSTS": ssts_train_s, "FSL": fsl_train_s, PLAIN: plain_train_s}
        if args.paper_epochs:
            paper = dataclasses.replace(profile("paper"), seed=args.seed, epochs=args.paper_epochs)
            variants[f"SSTS, paper profile ({args.paper_epochs} epochs)"], train_s["SSTS, paper profile"] = (
                trained_segmenter(calib_images, [calibration.labels[f.index] for f in calib_frames], paper))
        fps = whole_video_fps(ssts, video)

        # The loss weighs tool pixels delta times: its network's 0.5 is a posterior of about
        # 1 / (delta + 1). These rows threshold at delta / (delta + 1), the unweighted 0.5.
        unweighted = fast.pos_weight / (fast.pos_weight + 1.0)
        reweighted = {f"SSTS, threshold {unweighted:.2f}": "SSTS", f"FSL, threshold {unweighted:.2f}": "FSL"}
        # The product's default: regions that no arm's projection (at T*) overlaps are dropped.
        labeller = ArmLabeller(surgery, calibration.T_cam_robot)
        regions = {"SSTS, arm regions": "SSTS", "SSTS + CRF, arm regions": "SSTS + CRF", "FSL, arm regions": "FSL",
                   f"{PLAIN}, arm regions": PLAIN}
        reweighted_regions = {f"{label}, arm regions": source for label, source in reweighted.items()}
        methods = ["projection at guess", "projection at T*", "GrabCut", "SSTS", "SSTS + CRF",
                   "SSTS + CRF (full res.)", "FSL", PLAIN, *reweighted, *regions, *reweighted_regions,
                   *[k for k in variants if k.startswith("SSTS, paper")]]
        threshold = {m: unweighted if m in reweighted or m in reweighted_regions else 0.5 for m in methods}
        acc = {m: MetricsAccumulator(threshold[m]) for m in methods}
        paper_protocol = {m: MetricsAccumulator(threshold[m]) for m in methods}
        seconds = {"GrabCut": 0.0, "SSTS + CRF": 0.0, "SSTS + CRF (full res.)": 0.0}
        pictures = []
        outputs = {k: {r.index: r for r in seg.segment((f.index, f.image) for f in tests)}
                   for k, seg in variants.items()}
        for k, f in enumerate(tests):
            gt, ignore = truth(f.index), left_out(f.index)

            def score(label: str, output: np.ndarray, gt: np.ndarray = gt, ignore: np.ndarray | None = ignore) -> None:
                acc[label].add(gt, output)
                paper_protocol[label].add(gt, output, ignore)

            score("projection at guess", at_guess[f.index])
            score("projection at T*", at_tstar[f.index])
            started = time.perf_counter()
            grabcut = grabcut_baseline(f.image, at_tstar[f.index])
            seconds["GrabCut"] += time.perf_counter() - started
            score("GrabCut", grabcut)
            prob = outputs["SSTS"][f.index].probability
            score("SSTS", prob)
            for label, crf in (("SSTS + CRF", CRF_HALF), ("SSTS + CRF (full res.)", CRF_FULL)):
                started = time.perf_counter()
                refined = dense_crf(f.image, prob, crf)
                seconds[label] += time.perf_counter() - started
                score(label, refined)
                if crf is CRF_HALF:
                    crf_mask = refined
            for label, out in outputs.items():
                if label != "SSTS":
                    score(label, out[f.index].probability)
            for label, source in reweighted.items():
                score(label, outputs[source][f.index].probability)
            for label, source in (regions | reweighted_regions).items():
                # The output as its row scored it, zero on the dropped regions (ROC included).
                scored = crf_mask.astype(np.float32) if source == "SSTS + CRF" else outputs[source][f.index].probability
                kept = labeller.label(scored > threshold[label], f.joints, drop_unreached=True) != 0
                score(label, np.where(kept, scored, 0.0))
            if k % 6 == 0:
                pictures.append(draw_overlay(f.image, [
                    (gt, (255, 255, 255), f"frame {f.index}: ground truth"),
                    (grabcut, (255, 80, 80), "GrabCut"),
                    (crf_mask, (80, 160, 255), "SSTS + CRF"),
                ]))
    results = {m: acc[m].result() for m in methods}
    args.out.mkdir(parents=True, exist_ok=True)
    save_roc(args.out / f"roc_{name}.png", f"{name}-like surgery, {len(tests)} test frames",
             {m: r.roc for m, r in results.items() if m in ("GrabCut", "SSTS", "SSTS + CRF", "FSL")})
    io.write_image(args.out / f"overlays_{name}.png", picture_grid(pictures, columns=5, width=380))
    return {
        "calibration": {"elapsed_s": calibration.elapsed_s, "frames": list(calibration.frames)},
        "test_frames": [f.index for f in tests],
        "methods": {m: row(r) for m, r in results.items()},
        # Only where the surgery has an undescribed instrument; otherwise the same as "methods".
        "methods_paper_protocol": (
            {m: row(paper_protocol[m].result()) for m in methods} if files.distractor_dir is not None else None),
        "train_s": train_s,
        "segment_fps_whole_video": fps,
        "network_fps": ssts.stats.frames_per_second,
        "input_size": fast.input_size,
        "per_frame_s": {k: v / len(tests) for k, v in seconds.items()},
        "fast_profile": {"epochs": fast.epochs, "input_size": fast.input_size},
    }


def print_table(methods: dict[str, dict[str, Any]]) -> None:
    print("| method | Accuracy | IoU | mean frame IoU | Recall | Precision | ROC AUC |")
    print("|---|---|---|---|---|---|---|")
    for m, r in methods.items():
        auc = f"{r['roc_auc']:.3f}" if r["roc_auc"] is not None else "-"
        print(f"| {m} | {r['accuracy']:.3f} | {r['iou']:.3f} | {r['mean_iou']:.3f} | {r['recall']:.3f} "
              f"| {r['precision']:.3f} | {auc} |", flush=True)
    iou = {m: r["iou"] for m, r in methods.items()}
    print(f"SSTS IoU / FSL IoU = {iou['SSTS'] / iou['FSL']:.3f} (target >= 0.95); "
          f"SSTS + CRF / FSL = {iou['SSTS + CRF'] / iou['FSL']:.3f}; "
          f"SSTS - GrabCut = {iou['SSTS'] - iou['GrabCut']:+.3f} IoU (target >= 0.15 in vivo)", flush=True)
    arm, fsl_arm = iou["SSTS, arm regions"], iou["FSL, arm regions"]
    print(f"with arm regions (the product's default): SSTS / FSL = {arm / fsl_arm:.3f}; "
          f"SSTS - GrabCut = {arm - iou['GrabCut']:+.3f} IoU; SSTS + CRF / FSL = "
          f"{iou['SSTS + CRF, arm regions'] / fsl_arm:.3f}, - GrabCut "
          f"{iou['SSTS + CRF, arm regions'] - iou['GrabCut']:+.3f}", flush=True)
    ssts_075, fsl_075 = (next(iou[m] for m in iou if m.startswith(f"{k}, threshold") and m.endswith("arm regions"))
                         for k in ("SSTS", "FSL"))
    print(f"with arm regions, both thresholded at delta / (delta + 1): SSTS / FSL = {ssts_075 / fsl_075:.3f}; "
          f"SSTS - GrabCut = {ssts_075 - iou['GrabCut']:+.3f} IoU", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--surgeries", nargs="+", default=list(PRESETS), choices=PRESETS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frame-count", type=int, default=300)
    p.add_argument("--epochs", type=int, help="override the fast profile's epochs (for a quick look only)")
    p.add_argument("--holdout-projected", action="store_true",
                   help="hold out 3 projected frames for early stopping (`holdout_projected`; the fast "
                   "profile holds out corrected frames only, so without them every frame trains)")
    p.add_argument("--threads", type=int, help="torch's CPU threads (default: torch's own)")
    p.add_argument("--paper-epochs", type=int, default=0, help="also train the paper profile for this many epochs")
    p.add_argument("--out", type=Path, default=Path("out/bench/table2"), help="folder for the PNGs and JSON")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    report: dict[str, Any] = {"machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} cores",
                              "surgeries": {}}
    for name in args.surgeries:
        entry = run_surgery(name, args)
        report["surgeries"][name] = entry
        print(f"\n{name}-like surgery: calibration {entry['calibration']['elapsed_s']:.1f} s; training "
              + ", ".join(f"{k} {v:.0f} s" for k, v in entry["train_s"].items())
              + f"; segmentation {entry['segment_fps_whole_video']:.1f} frames/s over the whole video "
              f"({entry['network_fps']:.1f} network only, {entry['input_size']} px input); per frame "
              + ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in entry["per_frame_s"].items()), flush=True)
        print_table(entry["methods"])
        if entry["methods_paper_protocol"] is not None:
            print("\nscored as the paper scored its Table II (the undescribed instrument's pixels left out):")
            print_table(entry["methods_paper_protocol"])
    (args.out / "table2.json").write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
