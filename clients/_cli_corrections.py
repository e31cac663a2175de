"""`ssts-client`'s commands that bring labellers' corrections back: `corrections put | list |
mask | delete | suggest`, `labelstudio pull`, `cvat pull`, and `surgeries set` (when the server
retrains on them). `clients.cli` puts the last three in their groups (`labelstudio`, `cvat`,
`surgeries`)."""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from . import cvat, labelstudio
from ._cli_common import (
    AsJson,
    CvatPasswordOpt,
    CvatTaskOpt,
    CvatTokenOpt,
    CvatUrlOpt,
    CvatUserOpt,
    LsTokenOpt,
    LsUrlOpt,
    OutPath,
    SurgeryId,
    UsageError,
    err,
    render,
    report_file,
    root_settings,
    table,
    when,
)
from ._http import atomic_file
from .corrections import parse_labels
from .exports import frame_set
from .models import Correction, CorrectionsStored

corrections_app = typer.Typer(
    no_args_is_help=True,
    help="Masks labellers fixed, sent back (from a file; `labelstudio pull`, `cvat pull`); the frames worth "
    "correcting next.",
)


class CorrectionsFormat(StrEnum):
    COCO = "coco"
    LABELSTUDIO = "labelstudio"
    CVAT = "cvat"
    CVAT_MASK = "cvat-mask"
    PNG_ZIP = "png-zip"


LabelsOpt = Annotated[
    str | None,
    typer.Option(
        "--labels",
        help="The tool's label of each arm where they are not the arms' names: 'LABEL:ARM,...', "
        "e.g. 'Needle driver:left,Grasper:right'.",
        show_default=False,
    ),
]
FrameArg = Annotated[int, typer.Argument(help="The 0-based frame index.", min=0, show_default=False)]


def _labels(text: str | None) -> dict[str, str] | None:
    if text is None:
        return None
    try:
        return parse_labels(text)
    except ValueError as exc:
        raise UsageError(f"--labels: {exc}") from exc


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def _frames(items: Iterable[Correction]) -> str:
    frames = sorted(c.frame for c in items)
    return ("frame " if len(frames) == 1 else "frames ") + ", ".join(map(str, frames))


def stored_line(answer: CorrectionsStored | None) -> str:
    """`stored 3 corrections (frames 1, 2, 4); 1 flagged, check it: frame 2 (left: ...)`."""
    if answer is None or not answer.stored:
        return "no corrections stored"
    line = f"stored {_plural(len(answer.stored), 'correction')} ({_frames(answer.stored)})"
    if answer.flagged:
        flags = "; ".join(
            f"frame {c.frame}" + (f" ({', '.join(c.flags)})" if c.flags else "")
            for c in sorted(answer.flagged, key=lambda c: c.frame)
        )
        line += f"; {len(answer.flagged)} flagged, check {'it' if len(answer.flagged) == 1 else 'them'}: {flags}"
    if answer.retrain_job_id:
        line += f"; queued retrain job {answer.retrain_job_id}"
    return line


def _arms(c: Correction) -> str:
    return ", ".join(f"{arm.name} {arm.pixels}" for arm in c.arms)


# ---- corrections


@corrections_app.command("put")
def corrections_put(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    path: Annotated[Path, typer.Argument(help="The file the labelling tool exported.", show_default=False)],
    format: Annotated[CorrectionsFormat, typer.Option("--format", "-f", help="What the file is.", show_default=False)],
    labels: LabelsOpt = None,
    source: Annotated[
        str | None, typer.Option("--source", help="Where the corrections come from, kept with them.")
    ] = None,
    as_json: AsJson = False,
) -> None:
    """Send a labelling tool's export of corrected masks; the server stores each frame it matches."""
    if not path.is_file():
        raise UsageError(f"no file {path}")
    mapping = _labels(labels)
    with root_settings(ctx).client() as client:
        answer = client.corrections.put(surgery_id, path, format.value, labels=mapping, source=source)
    render(as_json, answer.raw, lambda: err.print(stored_line(answer)))


@corrections_app.command("list")
def corrections_list(ctx: typer.Context, surgery_id: SurgeryId, as_json: AsJson = False) -> None:
    """List the corrected frames (the newest version of each) with each arm's pixels."""
    with root_settings(ctx).client() as client:
        items = client.corrections.list(surgery_id)
    render(
        as_json,
        [c.raw for c in items],
        lambda: table(
            ("frame", "version", "arms (pixels)", "flags", "source", "created (UTC)"),
            ((c.frame, c.version, _arms(c), "; ".join(c.flags) or None, c.source, when(c.created_at)) for c in items),
        ),
    )


@corrections_app.command("mask")
def corrections_mask(
    ctx: typer.Context, surgery_id: SurgeryId, frame: FrameArg, path: OutPath, as_json: AsJson = False
) -> None:
    """Download frame FRAME's corrected label map, a PNG: 0 background, i + 1 where arm i is."""
    with root_settings(ctx).client() as client:
        data = client.corrections.mask(surgery_id, frame)
    with atomic_file(path) as f:
        f.write(data)
    report_file(as_json, path, frame=frame)


@corrections_app.command("delete")
def corrections_delete(ctx: typer.Context, surgery_id: SurgeryId, frame: FrameArg, as_json: AsJson = False) -> None:
    """Forget frame FRAME's correction."""
    with root_settings(ctx).client() as client:
        client.corrections.delete(surgery_id, frame)
    render(
        as_json,
        {"deleted": {"surgery": surgery_id, "frame": frame}},
        lambda: err.print(f"deleted the correction of frame {frame}"),
    )


@corrections_app.command("suggest")
def corrections_suggest(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    count: Annotated[int, typer.Option("--count", "-n", help="How many frames.", min=1)] = 10,
    as_json: AsJson = False,
) -> None:
    """The frames whose correction would help the model most, most useful first."""
    with root_settings(ctx).client() as client:
        items = client.corrections.suggested(surgery_id, count)
    segmentation = items[0].segmentation_id if items else None

    def human() -> None:
        if segmentation:
            err.print(f"judged on segmentation {segmentation}:")
        table(("frame", "usefulness", "reason"), ((f.frame, f"{f.usefulness:.3f}", f.reason) for f in items))

    render(as_json, {"segmentation_id": segmentation, "items": [f.raw for f in items]}, human)


# ---- from the labelling tools


def labelstudio_pull(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    ls_url: LsUrlOpt,
    ls_token: LsTokenOpt,
    project: Annotated[int, typer.Option("--project", help="The Label Studio project's id.", show_default=False)],
    labels: LabelsOpt = None,
    as_json: AsJson = False,
) -> None:
    """Send a Label Studio project's annotations (its JSON export) to the surgery as corrections."""
    mapping = _labels(labels)
    with root_settings(ctx).client() as client:
        result = labelstudio.pull(client, surgery_id, ls_url=ls_url, ls_token=ls_token, project=project, labels=mapping)

    def human() -> None:
        if result.tasks == 0:
            err.print(f"Label Studio project {project} has no annotated task yet: nothing sent")
            return
        skipped = f" ({result.skipped} of other surgeries left out)" if result.skipped else ""
        err.print(
            f"Label Studio project {project}: sent {_plural(result.sent, 'annotated task')}{skipped}; "
            f"{stored_line(result.corrections)}"
        )

    render(as_json, result.to_json(), human)


def cvat_pull(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    cvat_url: CvatUrlOpt,
    task: CvatTaskOpt,
    cvat_token: CvatTokenOpt = None,
    cvat_user: CvatUserOpt = None,
    cvat_password: CvatPasswordOpt = None,
    frames: Annotated[
        str | None,
        typer.Option(
            "--frames",
            help="Send these 0-based frames ('a-b', '1,5,9') as CVAT has them; default the frames with a shape "
            "a labeller drew or reshaped.",
            show_default=False,
        ),
    ] = None,
    labels: LabelsOpt = None,
    as_json: AsJson = False,
) -> None:
    """Send a CVAT task's annotations (exported as CVAT for images 1.1) to the surgery as corrections."""
    mapping = _labels(labels)
    try:
        frame_set(frames)
    except ValueError as exc:
        raise UsageError(f"--frames: {exc}") from exc
    with root_settings(ctx).client() as client:
        result = cvat.pull(
            client, surgery_id, cvat_url=cvat_url, task_id=task, access_token=cvat_token, user=cvat_user,
            password=cvat_password, frames=frames, labels=mapping,
        )

    def human() -> None:
        if not result.frames_sent:
            which = "of the frames asked for" if frames is not None else "with a shape a labeller drew or reshaped"
            err.print(
                f"CVAT task {task}: no frame {which} (of {result.frames_exported}): nothing sent"
                + ("; --frames sends frames as they are" if frames is None else "")
            )
            return
        err.print(
            f"CVAT task {task}: sent {_plural(len(result.frames_sent), 'frame')} of {result.frames_exported}; "
            f"{stored_line(result.corrections)}"
        )

    render(as_json, result.to_json(), human)


# ---- when the server retrains on them


def surgeries_set(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    auto_retrain_after: Annotated[
        str,
        typer.Option(
            "--auto-retrain-after", help="Retrain by itself after N new corrections; 'off': never.",
            metavar="N|off", show_default=False,
        ),
    ],
    as_json: AsJson = False,
) -> None:
    """Change a surgery's settings: after how many new corrections the server retrains by itself."""
    after = _retrain_after(auto_retrain_after)
    with root_settings(ctx).client() as client:
        surgery = client.surgeries.update(surgery_id, auto_retrain_after=after)
    render(as_json, surgery.raw, lambda: err.print(f"surgery {surgery.id}: {retrain_line(surgery.auto_retrain_after)}"))


def _retrain_after(text: str) -> int | None:
    if text.strip().lower() == "off":
        return None
    try:
        count = int(text)
    except ValueError:
        count = 0
    if count < 1:
        raise UsageError(f"--auto-retrain-after takes a number of corrections (1 or more) or 'off', not {text!r}")
    return count


def retrain_line(after: int | None) -> str:
    if after is None:
        return "no retrain on new corrections (auto_retrain_after off)"
    return f"retrains by itself after {_plural(after, 'new correction')}"
