"""Calibration benchmark on generated surgeries.

For each surgery (phantom-like, colon-like, in-vivo-like, and three with other endoscopes'
optics: colon_stained, wide_angle, dark_tools) it writes the video and joint log,
reads them back as a user's would be, calibrates from the surgery's own guess, and prints:
label IoU against ground truth at the guess, at T* and at the true T; the pose error of T*;
the Pearson correlation between the search's score and the label IoU along its trace; the
wall time; the same for the paper's unaccelerated recipe (full-resolution 5-iteration
GrabCut F'1, plain branch-and-bound), the success rate from random guesses and the verdict's
shares. Where the optics light only part of the frame, the calibration keeps its labels to
the field of view it finds from the frames; the JSON also gives each IoU with the labels
clipped to the true field of view (`*_in_fov`), which differs from the plain IoU by what the
found field of view gets wrong.

With `--corrections K`, every calibration is also given K labellers' corrected frames: the
ground truth of K of the calibration frames (chosen evenly among them, the first one first:
with K = 1 the first calibration frame), each tool pixel labelled with the arm whose true
silhouette lies nearest; `--corrections-from others` takes them evenly among the frames
outside the calibration frames instead (later in the video, where tissue may push the arms
and the kinematic model is off). `--guess-deg D --guess-mm M` draw the random guesses up to D
degrees and M mm off instead of up to the search bounds.

    .venv/bin/python bench/calibration.py                  # everything (long: ~1.5 h)
    .venv/bin/python bench/calibration.py --runs 0 --paper-iterations 0 --paper-full-iterations 0
    .venv/bin/python bench/calibration.py --corrections 1 --guess-deg 30 --guess-mm 30 --paper-iterations 0 \
        --paper-full-iterations 0
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ssts_engine import io
from ssts_engine.calibration import CalibrationConfig, CalibrationFrame, PaperCostConfig, Problem, calibrate
from ssts_engine.camera import mask_to_raw
from ssts_engine.cli import load_calibration_frames
from ssts_engine.corrections import CorrectedFrame
from ssts_engine.geometry import camera_correction, pose_error
from ssts_engine.render.raster import Tube
from ssts_engine.surgery import Surgery
from ssts_engine.synth import SyntheticSurgery, generate, preset, write_synthetic_surgery

# New presets go at the end: a surgery's random guesses are drawn from its index here.
PRESETS = ("phantom", "colon", "invivo", "colon_stained", "wide_angle", "dark_tools")


def mean_iou(labels: dict[int, np.ndarray], truth: dict[int, np.ndarray], fov: np.ndarray | None = None) -> float:
    """Mean label IoU over the frames; with `fov`, the labels clipped to the field of view first."""
    ious = []
    for i, gt in truth.items():
        m = labels[i].astype(bool) if fov is None else labels[i].astype(bool) & fov
        g = gt.astype(bool)
        union = np.count_nonzero(m | g)
        ious.append(np.count_nonzero(m & g) / union if union else 1.0)
    return float(np.mean(ious))


def trace_correlation(problem: Problem, trace, truth, samples: int, rng: np.random.Generator) -> float:
    """Pearson correlation between score and label IoU over a random sample of the trace.

    The robust trace mixes stages with scores on different scales: only its first global
    search on the edge contrast is taken, one score along one branch-and-bound, as for the paper.
    """
    # Poses rejected by a constraint (a channel exit in view) score exactly -1: a wall, not a cost.
    entries = [t for t in trace if np.isfinite(t.score) and t.score != -1.0]
    if any(t.stage == "round0-global-1" for t in entries):
        entries = [t for t in entries if t.stage == "round0-global-1"]
    if len(entries) > samples:
        entries = [entries[i] for i in rng.choice(len(entries), samples, replace=False)]
    scores = np.array([t.score for t in entries])
    ious = np.array([mean_iou(problem.labels(problem.transform(np.array(t.x))), truth) for t in entries])
    if scores.std() == 0 or ious.std() == 0:
        return float("nan")
    return float(np.corrcoef(scores, ious)[0, 1])


def share_beyond(labels: dict[int, np.ndarray], fov: np.ndarray) -> float:
    """The share of label pixels that lie beyond the field of view, over all frames."""
    total = sum(int(np.count_nonzero(m)) for m in labels.values())
    beyond = sum(int(np.count_nonzero(m.astype(bool) & ~fov)) for m in labels.values())
    return beyond / total if total else 0.0


def random_guess(surgery: Surgery, T_true: np.ndarray, pivot: np.ndarray, rng: np.random.Generator,
                 degrees: float | None = None, mm: float | None = None) -> Surgery:
    """A guess whose error is uniform up to `degrees` about a random axis and `mm` in a
    random direction (None: the search bounds)."""
    b = surgery.search_bounds
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    rot = np.radians(rng.uniform(0.0, b.rotation_deg if degrees is None else degrees)) * axis
    trans = rng.uniform(0.0, b.translation_mm if mm is None else mm) * direction
    guess = camera_correction(rot, trans, pivot) @ T_true
    return replace(surgery, T_cam_robot_guess=guess)


def arm_labels(synth: SyntheticSurgery, problem: Problem, index: int, tool: np.ndarray) -> np.ndarray:
    """A frame's 0/1 ground truth as a labeller sends it back: each tool pixel labelled with
    the arm (1, 2, ...) whose true silhouette (true shape at the true pose) lies nearest."""
    distances = []
    for backbone in synth.true_backbones(index):
        drawn = problem.render(0, synth.T_cam_robot_true, tubes=[Tube.from_backbone(backbone)])
        distances.append(cv2.distanceTransform((mask_to_raw(drawn, problem.lens) == 0).astype(np.uint8),
                                               cv2.DIST_L2, 5))
    return np.where(tool > 0, np.argmin(np.stack(distances), axis=0) + 1, 0).astype(np.uint8)


def correction_picks(calibration: list[int], frame_count: int, count: int, source: str) -> list[int]:
    """Which `count` frames are corrected: chosen evenly among the calibration frames, the
    first one first (`source` "calibration"), or evenly among the frames outside them, each
    in the middle of its share ("others")."""
    if count <= 0:
        return []
    if source == "calibration":
        return sorted({calibration[round(k * len(calibration) / count)] for k in range(count)})
    others = [i for i in range(frame_count) if i not in set(calibration)]
    return sorted({others[int((k + 0.5) * len(others) / count)] for k in range(count)})


def corrected_frames(synth: SyntheticSurgery, problem: Problem, sources: list[CalibrationFrame],
                     truth: dict[int, np.ndarray]) -> list[CorrectedFrame]:
    """The frames `sources` as labellers' corrections: their ground truth split by arm."""
    return [CorrectedFrame(f.index, f.image, f.joints, arm_labels(synth, problem, f.index, truth[f.index]))
            for f in sources]


def run(args: argparse.Namespace) -> dict:
    rng = np.random.default_rng(args.seed)
    report = {"machine": f"{platform.node()} {platform.processor() or platform.machine()}, "
                         f"{__import__('os').cpu_count()} cores", "surgeries": {}}
    rows = []
    for name in args.surgeries:
        with tempfile.TemporaryDirectory() as tmp:
            synth = generate(preset(name, seed=args.seed, frame_count=args.frame_count))
            started = time.perf_counter()
            write_synthetic_surgery(synth, Path(tmp))
            gen_s = time.perf_counter() - started
            surgery = io.load_surgery(Path(tmp) / "surgery.json")
            frames = load_calibration_frames(Path(tmp) / "video.mp4", Path(tmp) / "joints.csv", surgery, None)
            truth = {f.index: io.read_mask_png(Path(tmp) / "ground_truth" / io.mask_filename(f.index))
                     for f in frames}
            fov = io.read_mask_png(Path(tmp) / "field_of_view.png").astype(bool)
            picks = correction_picks([f.index for f in frames], synth.frame_count, args.corrections,
                                     args.corrections_from)
            sources = [f for f in frames if f.index in picks]
            if picks and not sources:
                sources = load_calibration_frames(Path(tmp) / "video.mp4", Path(tmp) / "joints.csv", surgery,
                                                  ",".join(map(str, picks)))
            correction_truth = {i: io.read_mask_png(Path(tmp) / "ground_truth" / io.mask_filename(i)) for i in picks}
        T_true = synth.T_cam_robot_true
        problem = Problem(surgery, frames)
        corrections = corrected_frames(synth, problem, sources, correction_truth)
        iou_guess = mean_iou(problem.labels(surgery.T_cam_robot_guess), truth)
        labels_true = problem.labels(T_true)
        iou_true = mean_iou(labels_true, truth)
        spec = synth.spec
        entry: dict[str, Any] = {
            "generation_s": gen_s, "iou_guess": iou_guess, "iou_true": iou_true,
            "iou_true_in_fov": mean_iou(labels_true, truth, fov),
            "label_share_beyond_fov_true": share_beyond(labels_true, fov),
            "optics": {"distortion": list(spec.distortion), "fx": spec.fx, "fov": synth.fov.to_dict(),
                       "vignetting": spec.vignetting, "auto_gain": spec.auto_gain,
                       "tool_sheath_albedo": spec.tool_sheath_albedo, "stain": spec.stain,
                       "log_clock": spec.log_clock},
            "methods": {},
            "corrections": [c.index for c in corrections],
            "corrections_in_contact": [bool(synth.in_contact[c.index]) for c in corrections],
            "guess_deg": args.guess_deg if args.guess_deg is not None else surgery.search_bounds.rotation_deg,
            "guess_mm": args.guess_mm if args.guess_mm is not None else surgery.search_bounds.translation_mm,
        }
        methods = [("robust", CalibrationConfig(seed=args.seed))]
        if args.paper_iterations > 0:
            # The paper's search with the measured GrabCut shortcuts (bench/grabcut_shortcuts.py).
            methods.append(("paper, shortcuts", CalibrationConfig(
                method="paper", iterations=args.paper_iterations, refine=False, seed=args.seed,
                paper_cost=PaperCostConfig(scale=0.5, crop_margin_px=24))))
        if args.paper_full_iterations > 0:
            # The paper's cost unaccelerated: full resolution, whole frame, 5 GrabCut iterations.
            methods.append(("paper, unaccelerated", CalibrationConfig(
                method="paper", iterations=args.paper_full_iterations, refine=False, seed=args.seed)))
        for label, config in methods:
            result = calibrate(surgery, frames, config, corrections=corrections)
            rot, trans = pose_error(result.T_cam_robot, T_true, result.pivot_cam)
            m = {
                "iou_tstar": mean_iou(result.labels, truth),
                "iou_tstar_in_fov": mean_iou(result.labels, truth, fov),
                "label_share_beyond_fov": share_beyond(result.labels, fov),
                "rotation_error_deg": rot,
                "translation_error_mm": trans,
                "correlation": trace_correlation(problem, result.trace, truth, args.trace_samples, rng),
                "wall_s": result.elapsed_s,
                "evaluations": result.evaluations,
                "iterations": config.iterations
                or (300 if config.method == "paper" else config.search.coarse_iterations),
                # Seconds 300 iterations would take at this run's cost per evaluation.
                "wall_s_at_300": result.elapsed_s / result.evaluations * 601 if config.method == "paper" else None,
                "correction_agreement": result.correction_agreement,
                "verdict": verdict_of(result),
            }
            entry["methods"][label] = m
            rows.append((name, label, iou_guess, m, iou_true))
            print(f"{name:8s} {label:7s} IoU guess {iou_guess:.3f}  T* {m['iou_tstar']:.3f}  true {iou_true:.3f}  "
                  f"(in the field of view: T* {m['iou_tstar_in_fov']:.3f}, true {entry['iou_true_in_fov']:.3f})  "
                  f"err {rot:5.2f} deg {trans:5.2f} mm  corr {m['correlation']:.2f}  "
                  f"{m['wall_s']:6.1f} s ({m['evaluations']} evaluations"
                  + (f", {m['wall_s_at_300']:.0f} s at 300 iterations)" if m["wall_s_at_300"] else ")"), flush=True)
        successes, successes_fov, run_rows = [], [], []
        # Its own generator, so the guesses do not depend on which other rows were run.
        guess_rng = np.random.default_rng([args.seed, PRESETS.index(name)])
        for r in range(args.runs):
            guessed = random_guess(surgery, T_true, synth.pivot_cam, guess_rng, args.guess_deg, args.guess_mm)
            g_problem = Problem(guessed, frames)
            result = calibrate(guessed, frames, CalibrationConfig(seed=args.seed + r + 1), corrections=corrections)
            iou = mean_iou(result.labels, truth)
            ok = iou >= iou_true - 0.05
            successes.append(ok)
            # The same test with the labels clipped to the field of view (where the optics light
            # only part of the frame, the unclipped labels at the true T already miss the truth).
            iou_fov = mean_iou(result.labels, truth, fov)
            ok_fov = iou_fov >= entry["iou_true_in_fov"] - 0.05
            successes_fov.append(ok_fov)
            g_iou = mean_iou(g_problem.labels(guessed.T_cam_robot_guess), truth)
            g_rot, g_trans = pose_error(guessed.T_cam_robot_guess, T_true, synth.pivot_cam)
            rot, trans = pose_error(result.T_cam_robot, T_true, result.pivot_cam)
            run_rows.append({"guess": r, "guess_error_deg": g_rot, "guess_error_mm": g_trans, "iou_guess": g_iou,
                             "iou_tstar": iou, "iou_tstar_in_fov": iou_fov, "ok_in_fov": bool(ok_fov),
                             "rotation_error_deg": rot, "translation_error_mm": trans, "ok": bool(ok),
                             "wall_s": result.elapsed_s, "verdict": verdict_of(result),
                             "correction_agreement": result.correction_agreement,
                             "checks": dict(result.quality.checks) if result.quality is not None else None,
                             "reasons": list(result.quality.reasons) if result.quality is not None else None})
            print(f"  {name} random guess {r:2d}: IoU guess {g_iou:.3f} -> T* {iou:.3f} "
                  f"(true {iou_true:.3f}) {'ok' if ok else 'MISS'}; in the field of view {iou_fov:.3f} "
                  f"(true {entry['iou_true_in_fov']:.3f}) {'ok' if ok_fov else 'MISS'}  verdict {verdict_of(result)}  "
                  + (f"agreement {result.correction_agreement:.3f}  " if result.correction_agreement is not None
                     else "")
                  + f"{result.elapsed_s:.1f} s", flush=True)
        if args.runs:
            print(f"  {name}: success {np.mean(successes) * 100:.0f}% ({sum(successes)} of {args.runs})", flush=True)
            entry["success_rate"] = float(np.mean(successes))
            entry["success_rate_in_fov"] = float(np.mean(successes_fov))
            entry["runs"] = args.runs
            entry["random_guesses"] = run_rows
        report["surgeries"][name] = entry
        if args.json:
            write_json(args.json, report)

    print()
    print("| surgery | method | iterations | IoU at guess | IoU at T* | IoU at true T | rot err (deg) "
          "| trans err (mm) | corr(score, IoU) | wall (s) | wall at 300 it. (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, label, g, m, t in rows:
        at300 = f"{m['wall_s_at_300']:.0f}" if m["wall_s_at_300"] else "-"
        print(f"| {name} | {label} | {m['iterations']} | {g:.3f} | {m['iou_tstar']:.3f} | {t:.3f} "
              f"| {m['rotation_error_deg']:.2f} | {m['translation_error_mm']:.2f} | {m['correlation']:.2f} "
              f"| {m['wall_s']:.1f} | {at300} |")
    if args.runs:
        print()
        print("| surgery | success rate (IoU at T* within 0.05 of IoU at true T) |")
        print("|---|---|")
        for name, e in report["surgeries"].items():
            print(f"| {name} | {e['success_rate'] * 100:.0f}% of {e['runs']} |")
        print()
        print("| surgery | success rate | runs missed (IoU at T*, verdict) | IoU at T* over the runs "
              "| wall per run |")
        print("|---|---|---|---|---|")
        for name, e in report["surgeries"].items():
            print(success_row(name, e))
        print()
        print(verdict_shares([g for e in report["surgeries"].values() for g in e.get("random_guesses", [])]))
    return report


def success_row(name: str, entry: dict[str, Any]) -> str:
    """One surgery's random guesses as a row of docs/benchmarks.md's success tables."""
    runs = entry["random_guesses"]
    missed = [g for g in runs if not g["ok"]]
    ious = [g["iou_tstar"] for g in runs]
    walls = [g["wall_s"] for g in runs]
    misses = ", ".join(f"guess {g['guess']} ({g['iou_tstar']:.3f}, `{g['verdict']}`)" for g in missed) or "none"
    return (f"| {name} | **{entry['success_rate'] * 100:.0f}%** ({len(runs) - len(missed)} of {len(runs)}) "
            f"| {misses} | {min(ious):.3f}-{max(ious):.3f} | {min(walls):.0f}-{max(walls):.0f} s |")


def verdict_of(result) -> str:
    return result.quality.verdict if result.quality is not None else "not judged"


def verdict_shares(runs: list[dict]) -> str:
    """How far the calibration's verdict can be trusted over these runs (`ok` and `verdict` each):
    the share of runs judged ok that succeeded (target >= 98%) and the share of failed runs
    judged doubtful or failed (target >= 90%)."""
    judged_ok = [g for g in runs if g.get("verdict") == "ok"]
    missed = [g for g in runs if not g["ok"]]
    caught = [g for g in missed if g.get("verdict") in ("doubtful", "failed")]
    right = [g for g in judged_ok if g["ok"]]

    def share(part: list, whole: list) -> str:
        return f"{len(part) / len(whole):.0%} ({len(part)} of {len(whole)})" if whole else "- (none)"

    return (f"verdict: runs judged ok that succeeded {share(right, judged_ok)} (target >= 98%); "
            f"failed runs judged doubtful or failed {share(caught, missed)} (target >= 90%)")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--surgeries", nargs="+", default=list(PRESETS), choices=PRESETS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frame-count", type=int, default=300)
    p.add_argument("--runs", type=int, default=20, help="random guesses per surgery")
    p.add_argument("--paper-iterations", type=int, default=300,
                   help="branch-and-bound iterations of the paper's search with GrabCut shortcuts (0 skips it)")
    p.add_argument("--paper-full-iterations", type=int, default=20,
                   help="iterations of the paper's unaccelerated cost; its time at 300 is extrapolated (0 skips)")
    p.add_argument("--trace-samples", type=int, default=300)
    p.add_argument("--corrections", type=int, default=0,
                   help="corrected frames given to every calibration (the first of the calibration frames, ...)")
    p.add_argument("--corrections-from", choices=("calibration", "others"), default="calibration",
                   help="the corrected frames: among the calibration frames, or among the frames outside them")
    p.add_argument("--guess-deg", type=float, help="random guesses up to this many degrees off (default: the bounds)")
    p.add_argument("--guess-mm", type=float, help="random guesses up to this many mm off (default: the bounds)")
    p.add_argument("--json", type=Path, help="also write the figures as JSON here (after each surgery)")
    args = p.parse_args()
    report = run(args)
    if args.json:
        write_json(args.json, report)


def write_json(path: Path, report: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
