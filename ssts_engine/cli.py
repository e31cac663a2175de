"""`ssts`: calibrate a surgery from its video and joint log, or run the demo."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated, Any

import cv2
import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from . import io
from .calibration import CalibrationConfig, CalibrationFrame, CalibrationProgress, CalibrationResult, calibrate
from .errors import SstsError
from .frames import default_calibration_frames, parse_frame_selection
from .joints import joints_at_frames, require_coverage
from .overlay import draw_overlay
from .surgery import Surgery

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)
console = Console(stderr=True)


def main() -> None:
    try:
        app(standalone_mode=False)
    except SstsError as exc:
        console.print(f"[red]error:[/red] {exc}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except (typer.Exit, typer.Abort) as exc:
        sys.exit(getattr(exc, "exit_code", 1))
    except Exception as exc:  # click's usage errors arrive here with standalone_mode=False
        import click

        if isinstance(exc, click.ClickException):
            console.print(f"[red]error:[/red] {exc.format_message()}", highlight=False, soft_wrap=True)
            sys.exit(exc.exit_code)
        raise


def load_calibration_frames(
    video: Path, joints: Path, surgery: Surgery, frames: str | None
) -> list[CalibrationFrame]:
    """Read the chosen frames and their joints; errors say what to fix."""
    info = io.probe_video(video)
    cam = surgery.camera
    if (info.width, info.height) != (cam.width, cam.height):
        raise SstsError(
            f"{video}: frames are {info.width}x{info.height} but the surgery's camera is "
            f"{cam.width}x{cam.height}; fix camera.width/height or upload the matching video"
        )
    log = io.load_joint_log(joints, surgery)
    indices = (
        parse_frame_selection(frames, info.frame_count)
        if frames
        else default_calibration_frames(info.frame_count)
    )
    fj = joints_at_frames(log, surgery, info.timestamps[indices], indices)
    require_coverage(fj)
    images = io.read_frames(video, indices)
    return [CalibrationFrame(index=i, image=images[i], joints=fj.for_frame(i)) for i in indices]


def run_calibration(
    surgery: Surgery, frames: list[CalibrationFrame], config: CalibrationConfig, quiet: bool = False
) -> CalibrationResult:
    with Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[best]}"),
        TimeElapsedColumn(), console=console, disable=quiet,
    ) as bar:
        task = bar.add_task("calibrating", total=1.0, best="")

        def report(p: CalibrationProgress) -> None:
            bar.update(task, description=p.stage, completed=p.iteration / max(1, p.total),
                       best=f"best {p.best_score:.3f}")

        return calibrate(surgery, frames, config, report)


def write_calibration(out: Path, result: CalibrationResult) -> None:
    out.mkdir(parents=True, exist_ok=True)
    io.write_json(out / "calibration.json", calibration_document(result))
    for index, mask in result.labels.items():
        io.write_mask_png(out / "labels" / io.mask_filename(index), mask)


def calibration_document(result: CalibrationResult) -> dict[str, Any]:
    return {
        "T_cam_robot": result.T_cam_robot.tolist(),
        "score": result.score,
        "f1_prime": result.f1_prime,
        "method": result.method,
        "frames": list(result.frames),
        "pivot_mm": result.pivot_cam.tolist(),
        "correction": {"rotation_vector_rad": result.x[:3].tolist(), "translation_mm": result.x[3:].tolist()},
        "elapsed_s": round(result.elapsed_s, 3),
        "evaluations": result.evaluations,
        "trace": [
            {"stage": t.stage, "iteration": t.iteration, "score": t.score, "best": t.best, "x": list(t.x)}
            for t in result.trace
        ],
    }


@app.command("calibrate")
def calibrate_command(
    video: Annotated[Path, typer.Option(help="Endoscope video (any format FFmpeg reads)")],
    joints: Annotated[Path, typer.Option(help="Joint log CSV (time_s or frame column)")],
    surgery: Annotated[Path, typer.Option(help="Surgery description JSON")],
    out: Annotated[Path, typer.Option(help="Output folder")],
    frames: Annotated[str | None, typer.Option(help="0-based frames, e.g. 0,7,14 or 0-59")] = None,
    iterations: Annotated[int | None, typer.Option(help="Branch-and-bound iterations")] = None,
    seed: Annotated[int, typer.Option()] = 0,
    method: Annotated[str, typer.Option(help="robust (default) or paper")] = "robust",
    refine: Annotated[bool, typer.Option(help="Local refinement after the global search")] = True,
    quiet: Annotated[bool, typer.Option(help="No progress bar")] = False,
) -> None:
    """Find T* (robot -> camera) without labels; write calibration.json and labels/NNNNN.png."""
    if method not in ("robust", "paper"):
        raise SstsError(f"--method must be 'robust' or 'paper', got '{method}'")
    if iterations is not None and iterations < 1:
        raise SstsError(f"--iterations must be at least 1, got {iterations}")
    desc = io.load_surgery(surgery)
    chosen = load_calibration_frames(video, joints, desc, frames)
    config = CalibrationConfig(method=method, iterations=iterations, seed=seed, refine=refine)  # type: ignore[arg-type]
    result = run_calibration(desc, chosen, config, quiet)
    write_calibration(out, result)
    console.print(
        f"T* found in {result.elapsed_s:.1f} s (score {result.score:.3f}, {len(result.frames)} frames); "
        f"wrote {out / 'calibration.json'} and {len(result.labels)} labels in {out / 'labels'}"
    )


@app.command("synth")
def synth_command(
    out: Annotated[Path, typer.Option(help="Output folder")],
    preset: Annotated[str, typer.Option(help="phantom, colon or invivo")] = "invivo",
    seed: Annotated[int, typer.Option()] = 0,
    frame_count: Annotated[int, typer.Option("--frames", help="Number of frames")] = 300,
) -> None:
    """Generate a synthetic surgery: video.mp4, joints.csv, surgery.json and ground truth."""
    from .synth import generate, write_synthetic_surgery
    from .synth import preset as make_preset

    if preset not in ("phantom", "colon", "invivo"):
        raise SstsError(f"--preset must be phantom, colon or invivo, got '{preset}'")
    started = time.perf_counter()
    spec = make_preset(preset, seed=seed, frame_count=frame_count)  # type: ignore[arg-type]
    write_synthetic_surgery(generate(spec), out)
    console.print(
        f"wrote a {frame_count}-frame {preset} surgery to {out} in {time.perf_counter() - started:.1f} s: "
        "video.mp4, joints.csv, surgery.json, ground_truth/, truth.json"
    )


@app.command("demo")
def demo_command(
    out: Annotated[Path, typer.Option(help="Output folder")] = Path("out/demo"),
    preset: Annotated[str, typer.Option(help="phantom, colon or invivo")] = "invivo",
    seed: Annotated[int, typer.Option()] = 0,
) -> None:
    """Generate a surgery, calibrate it, and write overlays of the guess and of T*."""
    synth_command(out / "surgery", preset, seed, 300)
    surgery_dir = out / "surgery"
    desc = io.load_surgery(surgery_dir / "surgery.json")
    chosen = load_calibration_frames(surgery_dir / "video.mp4", surgery_dir / "joints.csv", desc, None)
    result = run_calibration(desc, chosen, CalibrationConfig(seed=seed))
    calib_dir = out / "calibration"
    write_calibration(calib_dir, result)

    from .calibration import Problem

    problem = Problem(desc, chosen)
    at_guess = problem.labels(desc.T_cam_robot_guess)
    truth = json.loads(io.read_text(surgery_dir / "truth.json"))
    T_true = np.array(truth["T_cam_robot"])
    overlay_dir = out / "overlays"
    overlay_dir.mkdir(parents=True, exist_ok=True)
    ious = []
    for f in chosen:
        gt = io.read_mask_png(surgery_dir / "ground_truth" / io.mask_filename(f.index))
        label = result.labels[f.index]
        inter = np.count_nonzero(label & gt)
        union = np.count_nonzero(label | gt)
        ious.append(inter / union if union else 1.0)
        picture = draw_overlay(f.image, [
            (at_guess[f.index], (255, 60, 60), "projection at the guess"),
            (label, (60, 255, 60), f"projection at T* (IoU vs truth {ious[-1]:.2f})"),
        ])
        cv2.imwrite(str(overlay_dir / f"{f.index:05d}.png"), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    from .geometry import pose_error

    rot, trans = pose_error(result.T_cam_robot, T_true, result.pivot_cam)
    console.print(
        f"demo: calibrated in {result.elapsed_s:.1f} s; label IoU against ground truth {np.mean(ious):.3f}; "
        f"T* is {rot:.1f} deg / {trans:.1f} mm from the truth.\n"
        f"  overlays: {overlay_dir}\n  calibration: {calib_dir / 'calibration.json'}"
    )
