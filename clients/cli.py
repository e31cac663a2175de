"""`ssts-client`: the SSTS service from the shell. Each command parses, calls the client and renders.

`--url` / `SSTS_URL` and `--token` / `SSTS_TOKEN` come before the command; `--json` on every
command prints the server's JSON on stdout instead of text. An error prints one line,
`error: ...`, on stderr, and the exit status says whose it was (docs/client.md):
2 for the command line or a local file, 1 for the server, Label Studio or a failed job.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable, Sequence
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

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
    Settings,
    SurgeryId,
    UsageError,
    err,
    out,
    print_json,
    render,
    report_file,
    root_settings,
    table,
    when,
)
from ._cli_corrections import corrections_app, cvat_pull, labelstudio_pull, surgeries_set
from .client import DEFAULT_URL, Client
from .errors import ClientError
from .models import Calibration, Job, Segmentation, Surgery, TrainedModel, Upload

EXIT_SERVER = 1  # the server (or Label Studio) refused, could not be reached, or the job failed
EXIT_USAGE = 2  # the command line, or a local file, is wrong

app = typer.Typer(
    name="ssts-client",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    help="The SSTS service's client: surgeries, uploads, jobs, results and pre-annotations (docs/client.md).",
)
surgeries_app = typer.Typer(no_args_is_help=True, help="Create, list, read and delete surgeries; upload their files.")
jobs_app = typer.Typer(no_args_is_help=True, help="Queue calibrate, train, segment and pipeline jobs; follow them.")
calibrations_app = typer.Typer(no_args_is_help=True, help="A surgery's calibrations (T*).")
models_app = typer.Typer(no_args_is_help=True, help="A surgery's trained models and their checkpoints.")
segmentations_app = typer.Typer(no_args_is_help=True, help="A surgery's segmentations.")
masks_app = typer.Typer(no_args_is_help=True, help="A segmentation's masks as pre-annotations.")
frames_app = typer.Typer(no_args_is_help=True, help="Frame images of a surgery's video.")
labelstudio_app = typer.Typer(
    no_args_is_help=True,
    help="Make a Label Studio project for a surgery; push masks into it as predictions; pull the annotations back.",
)
cvat_app = typer.Typer(
    no_args_is_help=True,
    help="Write masks as a file CVAT imports, or push them into a CVAT task; pull the task's annotations back.",
)
for sub, name in (
    (surgeries_app, "surgeries"),
    (jobs_app, "jobs"),
    (calibrations_app, "calibrations"),
    (models_app, "models"),
    (segmentations_app, "segmentations"),
    (masks_app, "masks"),
    (frames_app, "frames"),
    (labelstudio_app, "labelstudio"),
    (cvat_app, "cvat"),
):
    app.add_typer(sub, name=name)

class Format(StrEnum):
    PNG_ZIP = "png-zip"
    COCO = "coco"
    LABELSTUDIO = "labelstudio"
    CVAT = "cvat"
    CVAT_MASK = "cvat-mask"
    CVAT_VIDEO = "cvat-video"
    DATASET = "dataset"


class Links(StrEnum):
    SIGNED = "signed"
    PLAIN = "plain"


class Kind(StrEnum):
    CALIBRATE = "calibrate"
    TRAIN = "train"
    SEGMENT = "segment"
    PIPELINE = "pipeline"
    RETRAIN = "retrain"


JobId = Annotated[str, typer.Argument(help="The job's id.", show_default=False)]
FramesOpt = Annotated[
    str | None, typer.Option("--frames", help="0-based frames: 'a-b', '1,5,9'; default every segmented frame.")
]
SegmentationOpt = Annotated[
    str | None, typer.Option("--segmentation", help="A segmentation's id; default the newest.", show_default=False)
]
LinksOpt = Annotated[
    Links | None,
    typer.Option("--links", help="Label Studio image URLs: signed (the server's default) or plain (need the token)."),
]


@app.callback()
def _root(
    ctx: typer.Context,
    url: Annotated[str, typer.Option("--url", envvar="SSTS_URL", help="The SSTS server.")] = DEFAULT_URL,
    token: Annotated[
        str | None, typer.Option("--token", envvar="SSTS_TOKEN", help="API token (`ssts token create`).")
    ] = None,
) -> None:
    ctx.obj = Settings(url, token)


# ---- rendering


def _kv(pairs: Iterable[tuple[str, Any]]) -> None:
    for key, value in pairs:
        out.print(f"{key}: {value}")


def _show_upload(upload: Upload | None, what: str) -> str:
    if upload is None:
        return "-"
    info = upload.info
    if what == "video":
        return f"{info.get('frame_count')} frames {info.get('width')}x{info.get('height')}, {upload.size_bytes} bytes"
    return f"{info.get('rows')} rows ({info.get('clock')}), {upload.size_bytes} bytes"


def _show_surgery(s: Surgery) -> None:
    _kv([
        ("id", s.id),
        ("name", s.name),
        ("created", s.created_at),
        ("video", _show_upload(s.video, "video")),
        ("joints", _show_upload(s.joints, "joints")),
    ])


def _show_job(job: Job) -> None:
    pairs: list[tuple[str, Any]] = [
        ("id", job.id),
        ("surgery", job.surgery_id),
        ("kind", job.kind),
        ("status", job.status),
        ("progress", f"{job.progress:.0%}" + (f" ({job.phase})" if job.phase else "")),
        ("message", job.message or "-"),
    ]
    if job.error is not None:
        pairs.append(("error", job.error.message))
    if job.result:
        pairs.extend((k, v) for k, v in job.result.items() if k != "calibration_quality")
        quality = job.result.get("calibration_quality")
        if isinstance(quality, dict):
            pairs.append(("calibration verdict", _verdict(quality, job)))
    _kv(pairs)


def _verdict(quality: dict[str, Any], job: Job) -> str:
    """The calibration's verdict, its reasons, and where to look when it is not ok."""
    verdict = str(quality.get("verdict"))
    reasons = "; ".join(str(r) for r in quality.get("reasons") or [])
    line = f"{verdict}: {reasons}" if reasons else verdict
    calibration = (job.result or {}).get("calibration_id")
    if verdict != "ok" and calibration:
        line += f" (look at GET /v1/surgeries/{job.surgery_id}/calibrations/{calibration}/overview.png)"
    return line


def _load_params(text: str | None) -> dict[str, Any]:
    """--params: a JSON object, or @FILE holding one."""
    if text is None:
        return {}
    source = "--params"
    if text.startswith("@"):
        path = Path(text[1:])
        try:
            text = path.read_text()
        except OSError as exc:
            raise UsageError(f"cannot read --params file {path}: {exc.strerror or exc}") from exc
        source = str(path)
    try:
        params = json.loads(text)
    except ValueError as exc:
        raise UsageError(f"{source} is not JSON ({exc}); e.g. --params '{{\"iterations\": 10}}'") from exc
    if not isinstance(params, dict):
        raise UsageError(f"{source} must be a JSON object, e.g. '{{\"frames\": \"0-4\"}}'")
    return params


# ---- surgeries


@surgeries_app.command("create")
def surgeries_create(
    ctx: typer.Context,
    description: Annotated[Path, typer.Argument(help="The surgery description JSON (docs/surgery-format.md).")],
    as_json: AsJson = False,
) -> None:
    """Create a surgery; prints its id alone on stdout (ID=$(ssts-client surgeries create s.json))."""
    with root_settings(ctx).client() as client:
        surgery = client.surgeries.create(description)
    if as_json:
        print_json(surgery.raw)
    else:
        err.print(f"created surgery {surgery.name!r}:")
        out.print(surgery.id)


@surgeries_app.command("list")
def surgeries_list(ctx: typer.Context, as_json: AsJson = False) -> None:
    """List the organisation's surgeries, newest first."""
    with root_settings(ctx).client() as client:
        surgeries = list(client.surgeries.list())
    render(
        as_json,
        [s.raw for s in surgeries],
        lambda: table(
            ("id", "name", "created (UTC)", "video", "joints"),
            (
                (
                    s.id,
                    s.name,
                    when(s.created_at),
                    f"{s.video.info.get('frame_count')} frames" if s.video else None,
                    f"{s.joints.info.get('rows')} rows" if s.joints else None,
                )
                for s in surgeries
            ),
        ),
    )


@surgeries_app.command("get")
def surgeries_get(ctx: typer.Context, surgery_id: SurgeryId, as_json: AsJson = False) -> None:
    """Show a surgery and its uploads."""
    with root_settings(ctx).client() as client:
        surgery = client.surgeries.get(surgery_id)
    render(as_json, surgery.raw, lambda: _show_surgery(surgery))


@surgeries_app.command("delete")
def surgeries_delete(ctx: typer.Context, surgery_id: SurgeryId, as_json: AsJson = False) -> None:
    """Delete a surgery and everything it owns (uploads, jobs, results)."""
    with root_settings(ctx).client() as client:
        client.surgeries.delete(surgery_id)
    render(as_json, {"deleted": surgery_id}, lambda: err.print(f"deleted surgery {surgery_id}"))


def _upload(
    ctx: typer.Context, surgery_id: str, path: Path, what: str, as_json: bool, fps: float | None = None
) -> None:
    if not path.is_file():
        raise UsageError(f"no file {path}")
    with root_settings(ctx).client() as client:
        if what == "video":
            upload = client.surgeries.upload_video(surgery_id, path, fps=fps)
        else:
            upload = client.surgeries.upload_joints(surgery_id, path)
    render(
        as_json,
        upload.raw,
        lambda: err.print(f"uploaded {what} {upload.filename or path.name}: {_show_upload(upload, what)}"),
    )


@surgeries_app.command("upload-video")
def upload_video(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    path: Annotated[Path, typer.Argument(help="The video file (MP4, MKV, ...), or a zip or tar of numbered frames.")],
    fps: Annotated[
        float | None, typer.Option("--fps", help="A frame archive's rate (frame i at i / fps s; default 25).")
    ] = None,
    as_json: AsJson = False,
) -> None:
    """Upload (or replace) a surgery's video, streamed from disk."""
    _upload(ctx, surgery_id, path, "video", as_json, fps)


@surgeries_app.command("upload-joints")
def upload_joints(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    path: Annotated[Path, typer.Argument(help="The joint log CSV.")],
    as_json: AsJson = False,
) -> None:
    """Upload (or replace) a surgery's joint log, streamed from disk."""
    _upload(ctx, surgery_id, path, "joints", as_json)


# The uploads are also top-level commands: `ssts-client upload-video ID PATH`.
app.command("upload-video", help="Upload (or replace) a surgery's video (as `surgeries upload-video`).")(upload_video)
app.command("upload-joints", help="Upload (or replace) a surgery's joint log (as `surgeries upload-joints`).")(
    upload_joints
)


# ---- jobs


def _wait(client: Client, job_id: str, *, progress: bool, timeout: float | None, poll: float) -> Job:
    return client.jobs.wait(job_id, progress=progress, timeout=timeout, poll_s=poll, console=err)


NoProgress = Annotated[bool, typer.Option("--no-progress", help="No progress bar on stderr.")]
Timeout = Annotated[float | None, typer.Option("--timeout", help="Give up after this many seconds.")]
Poll = Annotated[float, typer.Option("--poll", help="Seconds between polls.", min=0.05)]


@jobs_app.command("create")
def jobs_create(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    kind: Annotated[Kind, typer.Argument(help="calibrate, train, segment, pipeline or retrain.")],
    params: Annotated[
        str | None,
        typer.Option("--params", help="The kind's params as a JSON object, or @FILE (docs/api.md, 'Jobs')."),
    ] = None,
    wait: Annotated[bool, typer.Option("--wait", help="Wait for the job to end (with a progress bar).")] = False,
    no_progress: NoProgress = False,
    timeout: Timeout = None,
    poll: Poll = 1.0,
    as_json: AsJson = False,
) -> None:
    """Queue a job; prints its id alone on stdout (or, with --wait, waits and shows the result)."""
    body = _load_params(params)
    with root_settings(ctx).client() as client:
        job = client.jobs.create(surgery_id, kind.value, body)
        if wait:
            job = _wait(client, job.id, progress=not no_progress and not as_json, timeout=timeout, poll=poll)
    if as_json:
        print_json(job.raw)
    elif wait:
        _show_job(job)
    else:
        err.print(f"queued {job.kind} job:")
        out.print(job.id)


@jobs_app.command("get")
def jobs_get(ctx: typer.Context, job_id: JobId, as_json: AsJson = False) -> None:
    """Show a job: status, progress, phase, message, error, result."""
    with root_settings(ctx).client() as client:
        job = client.jobs.get(job_id)
    render(as_json, job.raw, lambda: _show_job(job))


@jobs_app.command("list")
def jobs_list(ctx: typer.Context, surgery_id: SurgeryId, as_json: AsJson = False) -> None:
    """List a surgery's jobs, newest first."""
    with root_settings(ctx).client() as client:
        jobs = list(client.jobs.list(surgery_id))
    render(
        as_json,
        [j.raw for j in jobs],
        lambda: table(
            ("id", "kind", "status", "progress", "phase", "message"),
            ((j.id, j.kind, j.status, f"{j.progress:.0%}", j.phase, j.message) for j in jobs),
        ),
    )


@jobs_app.command("cancel")
def jobs_cancel(ctx: typer.Context, job_id: JobId, as_json: AsJson = False) -> None:
    """Cancel a job (a running one stops at its next progress step)."""
    with root_settings(ctx).client() as client:
        job = client.jobs.cancel(job_id)
    render(as_json, job.raw, lambda: err.print(f"job {job.id}: {job.status}, cancel requested"))


@jobs_app.command("wait")
def jobs_wait(
    ctx: typer.Context,
    job_id: JobId,
    no_progress: NoProgress = False,
    timeout: Timeout = None,
    poll: Poll = 1.0,
    as_json: AsJson = False,
) -> None:
    """Wait for a job to end, with a progress bar on stderr; exit 1 if it failed or was cancelled."""
    with root_settings(ctx).client() as client:
        job = _wait(client, job_id, progress=not no_progress and not as_json, timeout=timeout, poll=poll)
    render(as_json, job.raw, lambda: _show_job(job))


# ---- results


def _show_calibration(c: Calibration) -> None:
    _kv([("id", c.id), ("version", c.version), ("score", c.score), ("method", c.method), ("frames", c.frames)])
    out.print("T_cam_robot:")
    for row in c.T_cam_robot:
        out.print("  " + "  ".join(f"{v:10.4f}" for v in row))


@calibrations_app.command("latest")
def calibrations_latest(ctx: typer.Context, surgery_id: SurgeryId, as_json: AsJson = False) -> None:
    """Show the newest calibration (null / nothing before any)."""
    with root_settings(ctx).client() as client:
        latest = client.calibrations.latest(surgery_id)
    if as_json:
        print_json(latest.raw if latest else None)
    elif latest is None:
        err.print(f"surgery {surgery_id} has no calibration yet")
    else:
        _show_calibration(latest)


@calibrations_app.command("list")
def calibrations_list(ctx: typer.Context, surgery_id: SurgeryId, as_json: AsJson = False) -> None:
    """List every calibration, newest first."""
    with root_settings(ctx).client() as client:
        items = client.calibrations.list(surgery_id)
    render(
        as_json,
        [c.raw for c in items],
        lambda: table(
            ("id", "version", "score", "method", "frames", "created (UTC)"),
            ((c.id, c.version, f"{c.score:.4f}", c.method, len(c.frames), when(c.created_at)) for c in items),
        ),
    )


def _iou(value: Any) -> str | None:
    return f"{value:.3f}" if isinstance(value, int | float) else None


def _show_models(items: list[TrainedModel]) -> None:
    table(
        ("id", "version", "held-out IoU", "bytes", "created (UTC)"),
        ((m.id, m.version, _iou(m.metrics.get("heldout_iou")), m.checkpoint_bytes, when(m.created_at)) for m in items),
    )


@models_app.command("list")
def models_list(ctx: typer.Context, surgery_id: SurgeryId, as_json: AsJson = False) -> None:
    """List the trained models, newest first."""
    with root_settings(ctx).client() as client:
        items = client.models.list(surgery_id)
    render(as_json, [m.raw for m in items], lambda: _show_models(items))


@models_app.command("download")
def models_download(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    path: OutPath,
    model_id: Annotated[str | None, typer.Option("--model", help="A model's id; default the newest.")] = None,
    as_json: AsJson = False,
) -> None:
    """Download a model's safetensors checkpoint (`ssts segment --model FILE` reads it)."""
    with root_settings(ctx).client() as client:
        written = client.models.download_checkpoint(surgery_id, path, model_id=model_id)
    report_file(as_json, written)


@segmentations_app.command("list")
def segmentations_list(ctx: typer.Context, surgery_id: SurgeryId, as_json: AsJson = False) -> None:
    """List the segmentations, newest first."""
    with root_settings(ctx).client() as client:
        items: list[Segmentation] = client.segmentations.list(surgery_id)
    render(
        as_json,
        [s.raw for s in items],
        lambda: table(
            ("id", "version", "frames", "encoding", "created (UTC)"),
            ((s.id, s.version, s.frame_count, s.encoding, when(s.created_at)) for s in items),
        ),
    )


# ---- exports


@masks_app.command("download")
def masks_download(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    format: Annotated[Format, typer.Option("--format", "-f", help="The export format.", show_default=False)],
    path: OutPath,
    frames: FramesOpt = None,
    segmentation: SegmentationOpt = None,
    links: LinksOpt = None,
    as_json: AsJson = False,
) -> None:
    """Download the masks in one of the export formats (docs/api.md, 'Frames and pre-annotations')."""
    with root_settings(ctx).client() as client:
        written = client.masks.download(
            surgery_id, format.value, path, frames=frames, segmentation_id=segmentation,
            links=links.value if links else None,
        )
    report_file(as_json, written, format=format.value)


@frames_app.command("download")
def frames_download(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    n: Annotated[int, typer.Argument(help="The 0-based frame index.", min=0)],
    path: OutPath,
    as_json: AsJson = False,
) -> None:
    """Download frame N of the video as JPEG."""
    with root_settings(ctx).client() as client:
        written = client.frames.download(surgery_id, n, path)
    report_file(as_json, written, frame=n)


@frames_app.command("download-all")
def frames_download_all(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    path: OutPath,
    frames: Annotated[
        str | None, typer.Option("--frames", help="0-based frames: 'a-b', '1,5,9'; default every frame.")
    ] = None,
    as_json: AsJson = False,
) -> None:
    """Download the video's frames as JPEGs in a zip (frame_NNNNNN.jpg, 0-based)."""
    with root_settings(ctx).client() as client:
        written = client.frames.download_all(surgery_id, path, frames=frames)
    report_file(as_json, written, frames=frames)


@frames_app.command("link")
def frames_link(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    n: Annotated[int, typer.Argument(help="The 0-based frame index.", min=0)],
    as_json: AsJson = False,
) -> None:
    """Signed links to frame N's JPEG and mask, readable without a token until they expire."""
    with root_settings(ctx).client() as client:
        doc = client.frames.link(surgery_id, n)
    render(
        as_json,
        doc,
        lambda: _kv([("image", doc.get("image")), ("mask", doc.get("mask")), ("expires", doc.get("expires_at"))]),
    )


@cvat_app.command("export")
def cvat_export(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    path: OutPath,
    frames: FramesOpt = None,
    segmentation: SegmentationOpt = None,
    as_json: AsJson = False,
) -> None:
    """Write the masks as CVAT for images 1.1: the XML, or (FILE.zip) a zip of annotations.xml."""
    with root_settings(ctx).client() as client:
        written = cvat.export(client, surgery_id, path, frames=frames, segmentation_id=segmentation)
    report_file(as_json, written)


@cvat_app.command("push")
def cvat_push(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    cvat_url: CvatUrlOpt,
    task: CvatTaskOpt,
    cvat_token: CvatTokenOpt = None,
    cvat_user: CvatUserOpt = None,
    cvat_password: CvatPasswordOpt = None,
    frames: FramesOpt = None,
    segmentation: SegmentationOpt = None,
    as_json: AsJson = False,
) -> None:
    """Put the masks into a CVAT task made from the video, replacing those of an earlier push."""
    with root_settings(ctx).client() as client:
        result = cvat.push(
            client, surgery_id, cvat_url=cvat_url, task_id=task, access_token=cvat_token, user=cvat_user,
            password=cvat_password, frames=frames, segmentation_id=segmentation,
        )
    render(
        as_json,
        result.to_json(),
        lambda: err.print(
            f"CVAT task {task}: {result.shapes_created} masks on {result.frames} frames, "
            f"{result.shapes_removed} earlier ones removed"
            + (f", labels created: {', '.join(result.labels_created)}" if result.labels_created else "")
        ),
    )


@labelstudio_app.command("create-project")
def labelstudio_create_project(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    ls_url: LsUrlOpt,
    ls_token: LsTokenOpt,
    title: Annotated[str, typer.Option("--title", help="The project's title; default the surgery's name.")] = "",
    as_json: AsJson = False,
) -> None:
    """Make a Label Studio project whose labelling config shows the surgery's arms; print its id."""
    with root_settings(ctx).client() as client:
        surgery = client.surgeries.get(surgery_id)
    arms = [str(arm["name"]) for arm in ((surgery.description or {}).get("robot") or {}).get("arms") or []]
    with labelstudio.LabelStudio(ls_url, ls_token) as ls:
        made = ls.create_project(
            title or surgery.name or f"surgery {surgery_id}", labelstudio.label_config(arms or ["tool"])
        )
    render(as_json, made, lambda: print(made["id"]))


@labelstudio_app.command("push")
def labelstudio_push(
    ctx: typer.Context,
    surgery_id: SurgeryId,
    ls_url: LsUrlOpt,
    ls_token: LsTokenOpt,
    project: Annotated[int, typer.Option("--project", help="The Label Studio project's id.", show_default=False)],
    frames: FramesOpt = None,
    segmentation: SegmentationOpt = None,
    links: LinksOpt = None,
    public_url: Annotated[
        str | None,
        typer.Option(
            "--public-url", help="The SSTS server's address as labellers' browsers reach it; the image links go there.",
            show_default=False,
        ),
    ] = None,
    check_config: Annotated[
        bool,
        typer.Option("--check-config/--no-check-config", help="Check the project's BrushLabels 'tool' on 'image'."),
    ] = True,
    as_json: AsJson = False,
) -> None:
    """Put the masks into a Label Studio project as tasks with predictions; tasks it holds are updated."""
    try:
        public = labelstudio.public_base(public_url) if public_url is not None else None
    except ValueError as exc:
        raise UsageError(f"--public-url: {exc}") from exc
    with root_settings(ctx).client() as client:
        result = labelstudio.push(
            client, surgery_id, ls_url=ls_url, ls_token=ls_token, project=project, frames=frames,
            segmentation_id=segmentation, links=links.value if links else None, public_url=public,
            check_config=check_config,
        )
    render(
        as_json,
        result.to_json(),
        lambda: err.print(
            f"pushed {result.task_count} tasks into Label Studio project {project}: {result.created} created, "
            f"{result.updated} updated, {result.prediction_count} predictions"
        ),
    )


@app.command("health")
def health(ctx: typer.Context, as_json: AsJson = False) -> None:
    """Check that the server answers and is ready (/readyz; no token needed)."""
    with root_settings(ctx).client() as client:
        doc = client.health()
    render(as_json, doc, lambda: _kv([("status", doc.get("status")), *dict(doc.get("checks") or {}).items()]))


# The commands that bring labellers' corrections back (clients/_cli_corrections.py).
app.add_typer(corrections_app, name="corrections")
surgeries_app.command("set")(surgeries_set)
labelstudio_app.command("pull")(labelstudio_pull)
cvat_app.command("pull")(cvat_pull)


# ---- entry point


def run(argv: Sequence[str] | None = None) -> int:
    """Run the command line `argv` (default sys.argv[1:]); return the exit status."""
    try:
        status = app(args=list(argv) if argv is not None else None, prog_name="ssts-client", standalone_mode=False)
    except UsageError as exc:
        return _fail(str(exc), EXIT_USAGE)
    except ClientError as exc:
        return _fail(str(exc), EXIT_SERVER)
    except OSError as exc:  # a local file: missing, unreadable, a folder, disk full
        where = f"{exc.filename}: " if exc.filename and str(exc.filename) not in str(exc.strerror) else ""
        return _fail(f"{where}{exc.strerror or exc}", EXIT_USAGE)
    except (typer.Exit, typer.Abort) as exc:
        return int(getattr(exc, "exit_code", 1))
    except typer.TyperException as exc:
        # Usage errors arrive here with standalone_mode=False (Typer carries its own click);
        # a group called without a command has printed its help already, and has no message.
        code = int(getattr(exc, "exit_code", EXIT_USAGE))
        message = exc.format_message()
        return _fail(message, code) if message.strip() else code
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
    return status if isinstance(status, int) else 0


def _fail(message: str, status: int) -> int:
    # Not markup: messages quote URLs, configs and other tools' errors, brackets and all.
    err.print(f"error: {' '.join(message.split())}", markup=False)
    return status


def main() -> None:
    sys.exit(run())


if __name__ == "__main__":
    main()
