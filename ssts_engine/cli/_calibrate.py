"""`ssts calibrate`: find T* without labels and write the calibration and its label masks."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from .. import io
from ..calibration import (
    CalibrationConfig,
    CalibrationFrame,
    CalibrationProgress,
    CalibrationResult,
    calibrate,
    calibration_overview,
)
from ..errors import SstsError
from ..surgery import Surgery
from ._app import app, console
from ._inputs import load_calibration_frames

OVERVIEW = "overview.png"


def check_iterations(iterations: int | None) -> None:
    """`--iterations` as the calibration takes it: unset (the method's default) or at least 1."""
    if iterations is not None and iterations < 1:
        raise SstsError(f"--iterations must be at least 1, got {iterations}")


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


def write_calibration(
    out: Path, result: CalibrationResult, surgery: Surgery | None = None, frames: list[CalibrationFrame] | None = None
) -> None:
    """calibration.json and labels/NNNNN.png; with the surgery and frames, overview.png (the contact sheet) too."""
    out.mkdir(parents=True, exist_ok=True)
    io.write_json(out / "calibration.json", result.to_document())
    for index, mask in result.labels.items():
        io.write_mask_png(out / "labels" / io.mask_filename(index), mask)
    if surgery is not None and frames:
        io.write_image(out / OVERVIEW, calibration_overview(surgery, frames, result))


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
    """Find T* (robot -> camera) without labels; write calibration.json, labels/NNNNN.png and overview.png."""
    if method not in ("robust", "paper"):
        raise SstsError(f"--method must be 'robust' or 'paper', got '{method}'")
    check_iterations(iterations)
    desc = io.load_surgery(surgery)
    chosen = load_calibration_frames(video, joints, desc, frames)
    config = CalibrationConfig(method=method, iterations=iterations, seed=seed, refine=refine)  # type: ignore[arg-type]
    result = run_calibration(desc, chosen, config, quiet)
    write_calibration(out, result, desc, chosen)
    console.print(
        f"T* found in {result.elapsed_s:.1f} s (score {result.score:.3f}, {len(result.frames)} frames); "
        f"wrote {out / 'calibration.json'}, {len(result.labels)} labels in {out / 'labels'} "
        f"and the contact sheet {out / OVERVIEW}",
        markup=False, highlight=False, soft_wrap=True,
    )
    print_verdict(result, out)


def print_verdict(result: CalibrationResult, out: Path) -> None:
    """The verdict on T* and its reasons; when it is not ok, what to do before training on the labels."""
    if result.quality is None:
        return
    q = result.quality
    console.print(f"verdict: {q.verdict}", markup=False, highlight=False, soft_wrap=True)
    for reason in q.reasons:
        console.print(f"  - {reason}", markup=False, highlight=False, soft_wrap=True)
    if q.verdict != "ok":
        console.print(
            f"look at {out / OVERVIEW} before training on these labels"
            + ("; then give a better hand_eye_guess or search_bounds and calibrate again" if q.verdict == "failed"
               else ""),
            markup=False, highlight=False, soft_wrap=True,
        )


