"""`ssts synth` and `ssts demo`: generated surgeries, and the whole pipeline run on one."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, get_args

import numpy as np
import typer
from numpy.typing import NDArray

from .. import io
from ..calibration import CalibrationConfig, Problem
from ..errors import SstsError
from ..field_of_view import recorded_view
from ..geometry import pose_error
from ..overlay import draw_overlay
from ..report import html_report, picture_grid
from ..synth import PresetName
from ._app import app, console
from ._calibrate import check_iterations, run_calibration, write_calibration
from ._inputs import load_calibration_frames
from ._segment import (
    arm_regions,
    calibration_facts,
    cli_training_config,
    load_training_data,
    run_training,
)

PRESET_NAMES: tuple[str, ...] = get_args(PresetName)
_PRESET_LIST = ", ".join(PRESET_NAMES)


@app.command("synth")
def synth_command(
    out: Annotated[Path, typer.Option(help="Output folder")],
    preset: Annotated[str, typer.Option(help=f"One of {_PRESET_LIST}")] = "invivo",
    seed: Annotated[int, typer.Option()] = 0,
    frame_count: Annotated[int, typer.Option("--frames", help="Number of frames")] = 300,
) -> None:
    """Generate a synthetic surgery: video.mp4, joints.csv, surgery.json and ground truth."""
    from ..synth import generate, write_synthetic_surgery
    from ..synth import preset as make_preset

    if preset not in PRESET_NAMES:
        raise SstsError(f"--preset must be one of {_PRESET_LIST}, got '{preset}'")
    started = time.perf_counter()
    spec = make_preset(preset, seed=seed, frame_count=frame_count)  # type: ignore[arg-type]
    write_synthetic_surgery(generate(spec), out)
    console.print(
        f"wrote a {frame_count}-frame {preset} surgery to {out} in {time.perf_counter() - started:.1f} s: "
        "video.mp4, joints.csv, surgery.json, ground_truth/, truth.json"
    )


# Calibration takes its frames from the first fifth; the contact episodes start after a quarter
# to a third: the frames judged as "later" come after 30% of the video.
_LATER_FRACTION = 0.3
_DEMO_MIN_FRAMES = 50


def _iou(mask: NDArray[np.uint8], truth: NDArray[np.uint8]) -> float:
    union = np.count_nonzero(mask | truth)
    return np.count_nonzero(mask & truth) / union if union else 1.0


@app.command("demo")
def demo_command(
    out: Annotated[Path, typer.Option(help="Output folder")] = Path("out/demo"),
    preset: Annotated[str, typer.Option(help=f"One of {_PRESET_LIST}")] = "invivo",
    seed: Annotated[int, typer.Option()] = 0,
    epochs: Annotated[int | None, typer.Option(help="Override the fast profile's epoch count")] = None,
    frame_count: Annotated[
        int, typer.Option("--frames", help=f"Frames of the generated surgery (at least {_DEMO_MIN_FRAMES})")
    ] = 300,
    iterations: Annotated[
        int | None, typer.Option(help="Override the calibration's branch-and-bound iterations (a quicker look)")
    ] = None,
) -> None:
    """Generate a surgery, then calibrate, train and segment it; write overlays and a report."""
    from ..segmentation import Segmenter, checkpoint_to_bytes  # torch: see _segment.py

    if frame_count < _DEMO_MIN_FRAMES:
        raise SstsError(f"--frames must be at least {_DEMO_MIN_FRAMES}, got {frame_count}")
    check_iterations(iterations)
    surgery_dir = out / "surgery"
    synth_command(surgery_dir, preset, seed, frame_count)
    video = surgery_dir / "video.mp4"
    desc = io.load_surgery(surgery_dir / "surgery.json")
    truth_doc = json.loads(io.read_text(surgery_dir / "truth.json"))

    def truth(i: int) -> NDArray[np.uint8]:
        return io.read_mask_png(surgery_dir / "ground_truth" / io.mask_filename(i))

    chosen = load_calibration_frames(video, surgery_dir / "joints.csv", desc, None)
    result = run_calibration(desc, chosen, CalibrationConfig(seed=seed, iterations=iterations))
    calib_dir = out / "calibration"
    write_calibration(calib_dir, result)
    label_iou = float(np.mean([_iou(result.labels[f.index], truth(f.index)) for f in chosen]))
    rot, trans = pose_error(result.T_cam_robot, np.array(truth_doc["T_cam_robot"]), result.pivot_cam)

    images, masks = load_training_data(video, calib_dir / "labels")
    calibration = calibration_facts(calib_dir / "labels")
    trained = run_training(
        images, masks, cli_training_config("fast", epochs, seed, "auto"), view=recorded_view(calibration, images[0])
    )
    model_path = out / "model.ckpt"
    io.write_checkpoint(model_path, checkpoint_to_bytes(trained, calibration))

    checkpoint = io.read_checkpoint(model_path)
    keep = arm_regions(checkpoint.calibration, video, surgery_dir / "joints.csv", surgery_dir / "surgery.json", None)
    segmenter = Segmenter(checkpoint, batch_size=8)
    seg_dir = out / "segmentation"
    calibration_frames = set(result.frames)
    count = io.probe_video(video).frame_count
    later_from = int(_LATER_FRACTION * count)
    later: list[float] = []
    for r in segmenter.segment(io.iter_frames(video)):
        mask = keep(r.index, r.mask)
        io.write_mask_png(seg_dir / io.mask_filename(r.index), mask)
        if r.index not in calibration_frames and r.index >= later_from:
            later.append(_iou(mask, truth(r.index)))

    # Overlays: two calibration frames and four later ones (contact happens there).
    shown = [result.frames[0], result.frames[len(result.frames) // 2],
             *np.linspace(0.35 * count, count - 1, 4).astype(int).tolist()]
    frames = load_calibration_frames(video, surgery_dir / "joints.csv", desc, ",".join(map(str, shown)))
    problem = Problem(desc, frames)
    at_guess, at_tstar = problem.labels(desc.T_cam_robot_guess), problem.labels(result.T_cam_robot)
    pictures, entries = [], []
    for f in frames:
        segmented = io.read_mask_png(seg_dir / io.mask_filename(f.index))
        gt = truth(f.index)
        picture = draw_overlay(f.image, [
            (at_guess[f.index], (255, 60, 60), f"frame {f.index}: projection at the guess"),
            (at_tstar[f.index], (60, 255, 60), f"projection at T* (IoU {_iou(at_tstar[f.index], gt):.2f})"),
            (segmented, (80, 160, 255), f"SSTS segmentation (IoU {_iou(segmented, gt):.2f})"),
        ])
        name = f"overlays/{f.index:05d}.png"
        io.write_image(out / name, picture)
        pictures.append(picture)
        entries.append((name, f"frame {f.index}" + (" (calibration)" if f.index in calibration_frames else "")))
    io.write_image(out / "report.png", picture_grid(pictures))
    h = trained.history
    facts = [
        ("surgery", f"generated {preset} surgery, seed {seed}, {count} frames"),
        ("calibration", f"{result.elapsed_s:.1f} s; T* is {rot:.1f} deg / {trans:.1f} mm from the true transform"),
        ("label IoU vs truth (calibration frames)", f"{label_iou:.3f}"),
        ("training", f"fast profile, {h.elapsed_s:.0f} s on {trained.device}, kept epoch {h.best_epoch}"),
        ("segmentation", f"{segmenter.stats.frames_per_second:.1f} frames/s (network only)"),
        (f"SSTS IoU vs truth (frames {later_from}+, not used for calibration)",
         f"{np.mean(later):.3f} over {len(later)} frames"),
    ]
    io.write_text(out / "report.html", html_report(f"SSTS demo: {preset} surgery", facts, entries))
    console.print(
        f"demo: calibrated in {result.elapsed_s:.1f} s (label IoU {label_iou:.3f}), trained in {h.elapsed_s:.0f} s, "
        f"segmented {count} frames (IoU {np.mean(later):.3f} on frames {later_from}+).\n"
        f"  report: {out / 'report.html'} and {out / 'report.png'}\n  overlays: {out / 'overlays'}\n"
        f"  calibration: {calib_dir / 'calibration.json'}\n  model: {model_path}\n  masks: {seg_dir}"
    )
