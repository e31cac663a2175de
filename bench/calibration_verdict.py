"""How well the calibration verdict tells successes from failures, measured in pieces.

Each run calibrates one generated surgery (preset, seed) from one random guess (drawn as in
bench/calibration.py: uniform up to the search bounds, from the surgery's own generator) and
keeps what the verdict needs to be judged again without calibrating again: T*'s correction,
the judged candidates, the label IoU against the truth (success: within 0.05 of the IoU at
the true T, as in bench/calibration.py), and the verdict with its checks. One JSON file per
run under --results; a run already there is skipped, so the measuring can stop and resume.

    # calibrate: 4 runs (guesses 0-3) of two presets, seed 0
    .venv/bin/python bench/calibration_verdict.py run --surgeries phantom dark_tools --runs 4
    # the next piece: guesses 4-7
    .venv/bin/python bench/calibration_verdict.py run --surgeries phantom dark_tools --first 4 --runs 4
    # the figures over every kept run (--recompute judges them again with the current code)
    .venv/bin/python bench/calibration_verdict.py report [--recompute] [--json bench/results/calibration_verdict.json]

Surgeries are written once (video, joint log, truth) under --cache and read back as a
user's upload would be.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.calibration import PRESETS, mean_iou, random_guess, verdict_shares
from ssts_engine import io
from ssts_engine.calibration import (
    CalibrationConfig,
    CalibrationFrame,
    Problem,
    SearchConfig,
    TraceEntry,
    calibrate,
)
from ssts_engine.calibration._quality import assess_problem
from ssts_engine.calibration._robust import Judge
from ssts_engine.cli import load_calibration_frames
from ssts_engine.geometry import camera_correction, correction_between
from ssts_engine.surgery import Surgery
from ssts_engine.synth import generate, preset, write_synthetic_surgery

RESULTS = Path(__file__).resolve().parent / "results" / "calibration_verdict"
CACHE = Path("/tmp/ssts-bench-surgeries")


@dataclass
class Loaded:
    surgery: Surgery
    frames: list[CalibrationFrame]
    truth: dict[int, np.ndarray]
    T_true: np.ndarray
    pivot: np.ndarray
    iou_true: float


def load(name: str, seed: int, frame_count: int, cache: Path) -> Loaded:
    root = cache / f"{name}-seed{seed}-{frame_count}"
    if not (root / "truth.json").exists():
        write_synthetic_surgery(generate(preset(name, seed=seed, frame_count=frame_count)), root)  # type: ignore[arg-type]
    surgery = io.load_surgery(root / "surgery.json")
    frames = load_calibration_frames(root / "video.mp4", root / "joints.csv", surgery, None)
    truth = {f.index: io.read_mask_png(root / "ground_truth" / io.mask_filename(f.index)) for f in frames}
    doc = json.loads((root / "truth.json").read_text())
    T_true = np.array(doc["T_cam_robot"])
    problem = Problem(surgery, frames)
    return Loaded(surgery, frames, truth, T_true, np.array(doc["pivot_mm"]), mean_iou(problem.labels(T_true), truth))


def guess_of(loaded: Loaded, name: str, seed: int, run: int, reach: float = 1.0) -> Surgery:
    """Guess `run` of the surgery: the `run`-th draw of bench/calibration.py's generator, with
    its error scaled by `reach` (beyond 1 the truth can lie outside the search box, as it does
    after a bad guess)."""
    rng = np.random.default_rng([seed, PRESETS.index(name)])
    guessed = loaded.surgery
    for _ in range(run + 1):
        guessed = random_guess(loaded.surgery, loaded.T_true, loaded.pivot, rng)
    if reach == 1.0:
        return guessed
    rotvec, translation = correction_between(loaded.T_true, guessed.T_cam_robot_guess, loaded.pivot)
    far = camera_correction(rotvec * reach, translation * reach, loaded.pivot) @ loaded.T_true
    return replace(loaded.surgery, T_cam_robot_guess=far)


def per_frame_iou(labels: dict[int, np.ndarray], truth: dict[int, np.ndarray]) -> dict[str, float]:
    return {str(i): mean_iou({i: labels[i]}, {i: truth[i]}) for i in truth}


# A search a quarter as long: more of its runs end beside the tool, which the verdict must catch.
SEARCHES = {
    "default": CalibrationConfig(),
    "short": CalibrationConfig(
        search=SearchConfig(coarse_iterations=750, restarts=2, local_starts=4, candidates=4, rounds=1)
    ),
}


def judged_score(guessed: Surgery, loaded: Loaded, config: CalibrationConfig) -> float:
    """The robust judge's value at the true pose, in the problem of this guess (its correction
    from the guess, about the problem's pivot)."""
    problem = Problem(guessed, loaded.frames)
    rotvec, translation = correction_between(guessed.T_cam_robot_guess, loaded.T_true, problem.pivot)
    judge = Judge(problem, config)
    try:
        return judge(np.concatenate([rotvec, translation]))[0]
    finally:
        judge.close()


def run_name(name: str, seed: int, run: int, search: str, reach: float) -> str:
    variant = "" if (search, reach) == ("default", 1.0) else f"-{search}-reach{reach:g}"
    return f"{name}-seed{seed}{variant}-run{run}"


def run_one(
    loaded: Loaded, name: str, seed: int, run: int, search: str = "default", reach: float = 1.0
) -> dict[str, Any]:
    guessed = guess_of(loaded, name, seed, run, reach)
    config = replace(SEARCHES[search], seed=seed + run + 1)
    result = calibrate(guessed, loaded.frames, config)
    iou = mean_iou(result.labels, loaded.truth)
    judged_at_truth = judged_score(guessed, loaded, config)
    judged = [t for t in result.trace if t.stage.endswith("-judge")]
    return {
        "preset": name, "seed": seed, "run": run, "search": search, "reach": reach,
        "T_guess": guessed.T_cam_robot_guess.tolist(),
        "x": result.x.tolist(), "score": result.score, "f1_prime": result.f1_prime,
        # Beside T*'s judged score: above it, a miss is the search's; below it, the judge's.
        "score_at_truth": judged_at_truth,
        "judged": [{"stage": t.stage, "iteration": t.iteration, "x": list(t.x), "score": t.score} for t in judged],
        "iou_tstar": iou, "iou_true": loaded.iou_true, "success": bool(iou >= loaded.iou_true - 0.05),
        "frame_iou": per_frame_iou(result.labels, loaded.truth),
        "quality": result.quality.to_dict() if result.quality is not None else None,
        "wall_s": result.elapsed_s,
    }


def command_run(args: argparse.Namespace) -> None:
    args.results.mkdir(parents=True, exist_ok=True)
    for name in args.surgeries:
        for seed in args.seeds:
            loaded: Loaded | None = None
            for run in range(args.first, args.first + args.runs):
                path = args.results / (run_name(name, seed, run, args.search, args.reach) + ".json")
                if path.exists():
                    continue
                loaded = loaded or load(name, seed, args.frame_count, args.cache)
                started = time.perf_counter()
                doc = run_one(loaded, name, seed, run, args.search, args.reach)
                path.write_text(json.dumps(doc, indent=1))
                q = doc["quality"] or {}
                print(f"{name} seed {seed} guess {run:2d}: IoU {doc['iou_tstar']:.3f} (true {doc['iou_true']:.3f}) "
                      f"{'ok  ' if doc['success'] else 'MISS'} verdict {q.get('verdict')}  "
              f"judged {doc['score']:.3f} (at the truth {doc['score_at_truth']:.3f})  "
                      f"{time.perf_counter() - started:.0f} s", flush=True)


def recompute(doc: dict[str, Any], loaded: Loaded) -> dict[str, Any]:
    """The verdict on a kept run's T*, judged again with the current code."""
    guessed = replace(loaded.surgery, T_cam_robot_guess=np.array(doc["T_guess"]))
    problem = Problem(guessed, loaded.frames)
    x = np.array(doc["x"])
    trace = [TraceEntry(j["stage"], j["iteration"], tuple(j["x"]), j["score"], j["score"]) for j in doc["judged"]]
    return assess_problem(problem, problem.labels(problem.transform(x)), x, trace, CalibrationConfig()).to_dict()


def describe(rows: list[dict[str, Any]]) -> None:
    """Each check's spread over successes and failures, then the verdict's shares."""
    failures = sum(not d["success"] for d in rows)
    print(f"{len(rows)} runs: {len(rows) - failures} successes, {failures} failures")
    names = sorted({k for d in rows for k in d["quality"]["checks"]})
    print("| check | successes (min / median / max) | failures (min / median / max) |")
    print("|---|---|---|")
    for k in names:
        def spread(group: list[dict[str, Any]], key: str = k) -> str:
            v = np.array([d["quality"]["checks"][key] for d in group if key in d["quality"]["checks"]])
            return f"{v.min():.3f} / {np.median(v):.3f} / {v.max():.3f}" if len(v) else "-"

        good, bad = spread([d for d in rows if d["success"]]), spread([d for d in rows if not d["success"]])
        print(f"| {k} | {good} | {bad} |")
    verdicts = [{"ok": d["success"], "verdict": d["quality"]["verdict"]} for d in rows]
    for verdict in ("ok", "doubtful", "failed"):
        judged = [v for v in verdicts if v["verdict"] == verdict]
        print(f"judged {verdict}: {len(judged)} ({sum(v['ok'] for v in judged)} successes)")
    print(verdict_shares(verdicts))


def per_surgery(rows: list[dict[str, Any]]) -> None:
    """Per surgery and search: the success rate (target >= 95%), the runs missed with their
    verdicts, the spread of IoU at T* and of the wall time, and the verdicts given."""
    print("| surgery | search | success rate | runs missed (IoU at T*, verdict) | IoU at T* over the runs "
          "(at true T) | wall per run | judged ok (successes) | doubtful (successes) | failed (successes) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for key in sorted({(d["preset"], d["seed"], d.get("search", "default")) for d in rows}):
        group = sorted((d for d in rows if (d["preset"], d["seed"], d.get("search", "default")) == key),
                       key=lambda d: d["run"])
        successes = sum(d["success"] for d in group)
        missed = ", ".join(f"guess {d['run']} ({d['iou_tstar']:.3f}, `{d['quality']['verdict']}`)"
                           for d in group if not d["success"]) or "none"
        iou = [d["iou_tstar"] for d in group]
        wall = [d["wall_s"] for d in group]
        verdicts = []
        for verdict in ("ok", "doubtful", "failed"):
            judged = [d for d in group if d["quality"]["verdict"] == verdict]
            verdicts.append(f"{len(judged)} ({sum(d['success'] for d in judged)})")
        name = key[0] if key[1] == 0 else f"{key[0]} (seed {key[1]})"
        print(f"| {name} | {key[2]} | {successes / len(group):.0%} ({successes} of {len(group)}) | {missed} "
              f"| {min(iou):.3f}-{max(iou):.3f} ({group[0]['iou_true']:.3f}) | {min(wall):.0f}-{max(wall):.0f} s "
              f"| {' | '.join(verdicts)} |")


def command_report(args: argparse.Namespace) -> None:
    docs = [json.loads(p.read_text()) for p in sorted(args.results.glob("*.json"))]
    if args.recompute:
        cache: dict[tuple[str, int], Loaded] = {}
        for doc in docs:
            key = (doc["preset"], doc["seed"])
            if key not in cache:
                cache[key] = load(key[0], key[1], args.frame_count, args.cache)
            doc["quality"] = recompute(doc, cache[key])
    rows = [d for d in docs if d.get("quality")]
    for d in rows:
        c = d["quality"]["checks"]
        print(f"{d['preset']:13s} s{d['seed']} {d.get('search', 'default'):7s} r{d['run']:2d} "
              f"{'ok  ' if d['success'] else 'MISS'} IoU {d['iou_tstar']:.3f}/{d['iou_true']:.3f} "
              f"{d['quality']['verdict']:8s} colour {c['colour_both_sides']:.3f} edges {c['edges_both_sides']:.3f} "
              f"unseen {c['unseen_share']:.2f} rival {c.get('rival_gap', float('nan')):.3f}")
    per_surgery(rows)
    for search in sorted({d.get("search", "default") for d in rows}):
        print(f"\n{search} search:")
        describe([d for d in rows if d.get("search", "default") == search])
    print("\nevery run:")
    describe(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="calibrate from random guesses and keep each run")
    r.add_argument("--surgeries", nargs="+", default=list(PRESETS), choices=PRESETS)
    r.add_argument("--seeds", nargs="+", type=int, default=[0], help="the generated surgeries' seeds")
    r.add_argument("--first", type=int, default=0, help="the first guess of this piece")
    r.add_argument("--runs", type=int, default=4, help="guesses in this piece")
    r.add_argument("--search", choices=sorted(SEARCHES), default="default", help="the calibration's search")
    r.add_argument("--reach", type=float, default=1.0, help="the guesses' error, in search bounds (default 1)")
    s = sub.add_parser("report", help="the figures over the kept runs")
    s.add_argument("--recompute", action="store_true", help="judge the kept runs again with the current code")
    s.add_argument("--json", type=Path, help="also write every run with its checks here")
    for q in (r, s):
        q.add_argument("--results", type=Path, default=RESULTS)
        q.add_argument("--cache", type=Path, default=CACHE, help="where generated surgeries are written once")
        q.add_argument("--frame-count", type=int, default=300)
    args = p.parse_args()
    command_run(args) if args.command == "run" else command_report(args)


if __name__ == "__main__":
    main()
