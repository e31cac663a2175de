"""client.masks and client.frames: downloads equal the server's answers, and are atomic."""

from __future__ import annotations

import io
import json
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import httpx
import pytest

from clients import ApiError, Client, ConnectionFailed
from clients.cli import run
from clients.exports import FORMATS

from .conftest import PipelineRun
from .stubs import Reply, StubServer
from .test_labelstudio import unsigned


def direct(client: Client, token: str, path: str, **params: str) -> bytes:
    """The server's answer, fetched with plain httpx: the reference the downloads must equal."""
    response = httpx.get(client.base_url + path, params=params, headers={"Authorization": f"Bearer {token}"})
    assert response.status_code == 200, response.text
    return response.content


def test_the_formats_are_the_servers() -> None:
    from server.exports.service import FORMATS as SERVER_FORMATS

    assert tuple(SERVER_FORMATS) == FORMATS


@pytest.mark.parametrize("format", FORMATS)
def test_masks_download_is_the_servers_export(
    format: str, pipeline: PipelineRun, pipeline_client: Client, tmp_path: Path
) -> None:
    target = tmp_path / "sub" / f"masks.{format}"
    written = pipeline_client.masks.download(pipeline.surgery_id, format, target)
    assert written == target
    body = target.read_bytes()
    reference = direct(pipeline_client, pipeline.token, f"/v1/surgeries/{pipeline.surgery_id}/masks", format=format)
    if format == "labelstudio":  # its image links are signed anew each hour
        assert unsigned(json.loads(body)) == unsigned(json.loads(reference))
    else:
        assert body == reference
    if format == "png-zip":
        names = zipfile.ZipFile(io.BytesIO(body)).namelist()
        assert {f"{i:05d}.png" for i in range(5)} <= set(names) and "frames.json" in names
    elif format == "coco":
        assert [image["id"] for image in json.loads(body)["images"]] == [0, 1, 2, 3, 4]
    elif format == "labelstudio":
        assert [task["data"]["frame"] for task in json.loads(body)] == [0, 1, 2, 3, 4]
    elif format == "cvat":
        assert [image.get("id") for image in ET.fromstring(body).findall("image")] == ["0", "1", "2", "3", "4"]
    elif format == "cvat-video":
        assert {m.get("frame") for m in ET.fromstring(body).iterfind("track/mask[@outside='0']")} <= set("01234")
    elif format == "cvat-mask":
        listed = zipfile.ZipFile(io.BytesIO(body)).read("ImageSets/Segmentation/default.txt").decode().split()
        assert listed == [f"frame_{i:06d}" for i in range(5)]
    else:
        index = json.loads(zipfile.ZipFile(io.BytesIO(body)).read("frames.json"))
        assert [f["rgb"] for f in index["frames"]] == [f"rgb/{i:09d}.png" for i in range(5)]
    assert sorted(p.name for p in target.parent.iterdir()) == [target.name]  # no temporary file left


def test_masks_of_some_frames_and_of_a_named_segmentation(
    pipeline: PipelineRun, pipeline_client: Client, tmp_path: Path
) -> None:
    sid = (pipeline.job.result or {})["segmentation_id"]
    path = pipeline_client.masks.download(pipeline.surgery_id, "coco", tmp_path / "c.json", frames=[1, 3])
    assert [image["id"] for image in json.loads(path.read_text())["images"]] == [1, 3]
    path = pipeline_client.masks.download(
        pipeline.surgery_id, "coco", tmp_path / "c.json", frames="0-2", segmentation_id=sid
    )
    assert [image["id"] for image in json.loads(path.read_text())["images"]] == [0, 1, 2]
    tasks = pipeline_client.masks.labelstudio_tasks(pipeline.surgery_id, frames="4")
    assert [t["data"]["frame"] for t in tasks] == [4] and tasks[0]["predictions"][0]["result"] is not None


def test_labelstudio_links_signed_or_plain(pipeline: PipelineRun, pipeline_client: Client, tmp_path: Path) -> None:
    base = f"{pipeline_client.base_url}/v1/surgeries/{pipeline.surgery_id}/frames/0.jpg"
    (plain,) = pipeline_client.masks.labelstudio_tasks(pipeline.surgery_id, frames=[0], links="plain")
    assert plain["data"]["image"] == base
    path = pipeline_client.masks.download(pipeline.surgery_id, "labelstudio", tmp_path / "ls.json", frames="0")
    (signed,) = json.loads(path.read_text())
    assert signed["data"]["image"].startswith(base + "?") and "signature=" in signed["data"]["image"]
    # A signed link reads the frame without a token.
    response = httpx.get(signed["data"]["image"])
    assert response.status_code == 200 and response.content[:3] == b"\xff\xd8\xff"


def test_frame_links_read_without_a_token(pipeline: PipelineRun, pipeline_client: Client, tmp_path: Path) -> None:
    links = pipeline_client.frames.link(pipeline.surgery_id, 2)
    assert set(links) >= {"image", "mask", "expires", "expires_at"}
    jpeg = pipeline_client.frames.download(pipeline.surgery_id, 2, tmp_path / "f2.jpg").read_bytes()
    assert httpx.get(links["image"]).content == jpeg
    assert httpx.get(links["mask"]).content[:8] == b"\x89PNG\r\n\x1a\n"


def test_frame_and_frame_mask_downloads(pipeline: PipelineRun, pipeline_client: Client, tmp_path: Path) -> None:
    jpeg = pipeline_client.frames.download(pipeline.surgery_id, 3, tmp_path / "f3.jpg").read_bytes()
    assert jpeg[:3] == b"\xff\xd8\xff"
    assert jpeg == direct(pipeline_client, pipeline.token, f"/v1/surgeries/{pipeline.surgery_id}/frames/3.jpg")
    png = pipeline_client.frames.download_mask(pipeline.surgery_id, 3, tmp_path / "m3.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_error_answer_leaves_the_target_untouched(client: Client, uploaded: str, tmp_path: Path) -> None:
    target = tmp_path / "masks.zip"
    with pytest.raises(ApiError) as caught:
        client.masks.download(uploaded, "png-zip", target)
    assert caught.value.status == 409 and caught.value.slug == "no-segmentation"
    assert list(tmp_path.iterdir()) == []
    target.write_bytes(b"the previous export")
    with pytest.raises(ApiError) as caught:
        client.frames.download(uploaded, 30, target)  # frames are 0..29
    assert caught.value.slug == "frame-not-found"
    assert target.read_bytes() == b"the previous export" and list(tmp_path.iterdir()) == [target]


def test_unknown_format_and_bad_frames_are_the_servers_problems(
    pipeline: PipelineRun, pipeline_client: Client, tmp_path: Path
) -> None:
    with pytest.raises(ApiError) as caught:
        pipeline_client.masks.download(pipeline.surgery_id, "voc", tmp_path / "x")
    assert caught.value.status == 400 and caught.value.slug == "export-format-unknown"
    with pytest.raises(ApiError) as caught:
        pipeline_client.masks.download(pipeline.surgery_id, "coco", tmp_path / "x", frames="0-9")
    assert caught.value.status == 409 and caught.value.extra["missing"]
    assert list(tmp_path.iterdir()) == []


def test_a_connection_cut_mid_download_leaves_no_partial_file(tmp_path: Path) -> None:
    half = b"x" * 50_000
    with StubServer(lambda r: Reply(200, half, "application/zip", declared_length=100_000)) as stub:
        target = tmp_path / "masks.zip"
        target.write_bytes(b"old")
        with Client(stub.url, "t") as c, pytest.raises(ConnectionFailed, match="during the download"):
            c.masks.download("s", "png-zip", target)
    assert target.read_bytes() == b"old" and list(tmp_path.iterdir()) == [target]


def test_download_into_a_folder_is_refused(client: Client, tmp_path: Path) -> None:
    with pytest.raises(IsADirectoryError):
        client.frames.download("s", 0, tmp_path)


def test_frames_download_all(pipeline: PipelineRun, pipeline_client: Client, tmp_path: Path) -> None:
    target = tmp_path / "frames.zip"
    assert pipeline_client.frames.download_all(pipeline.surgery_id, target, frames=[3, 1]) == target
    reference = direct(pipeline_client, pipeline.token, f"/v1/surgeries/{pipeline.surgery_id}/frames.zip", frames="1,3")
    assert target.read_bytes() == reference
    archive = zipfile.ZipFile(target)
    assert archive.namelist() == ["frame_000001.jpg", "frame_000003.jpg"]
    single = pipeline_client.frames.download(pipeline.surgery_id, 3, tmp_path / "f3.jpg").read_bytes()
    assert archive.read("frame_000003.jpg") == single  # the same JPEG as the one-frame route
    every = pipeline_client.frames.download_all(pipeline.surgery_id, tmp_path / "all.zip")
    assert len(zipfile.ZipFile(every).namelist()) == 30
    assert sorted(p.name for p in tmp_path.iterdir()) == ["all.zip", "f3.jpg", "frames.zip"]


def test_cli_frames_download_all_and_the_new_formats(
    capsys: pytest.CaptureFixture[str], pipeline: PipelineRun, pipeline_client: Client, tmp_path: Path
) -> None:
    prefix = ["--url", pipeline_client.base_url, "--token", pipeline.token]
    out = tmp_path / "f.zip"
    args = ["frames", "download-all", pipeline.surgery_id, "-o", str(out)]
    assert run([*prefix, *args, "--frames", "0-2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"path": str(out), "bytes": out.stat().st_size, "frames": "0-2"}
    assert zipfile.ZipFile(out).namelist() == [f"frame_{i:06d}.jpg" for i in range(3)]
    for fmt in ("cvat-mask", "cvat-video", "dataset"):
        target = tmp_path / fmt
        assert run([*prefix, "masks", "download", pipeline.surgery_id, "-f", fmt, "-o", str(target), "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["format"] == fmt and target.stat().st_size > 0
    assert run([*prefix, *args, "--frames", "0-99"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "frames=" in err and len(err.splitlines()) == 1
