"""clients.cvat.export: the CVAT for images 1.1 XML, bare or as the zip CVAT's importer takes."""

from __future__ import annotations

import zipfile
from pathlib import Path

import httpx
import pytest

from clients import ApiError, Client
from clients.cvat import export

from .conftest import PipelineRun


def test_xml_and_zip_hold_the_servers_cvat_export(
    pipeline: PipelineRun, pipeline_client: Client, tmp_path: Path
) -> None:
    reference = httpx.get(
        f"{pipeline_client.base_url}/v1/surgeries/{pipeline.surgery_id}/masks",
        params={"format": "cvat", "frames": "1-3"},
        headers={"Authorization": f"Bearer {pipeline.token}"},
    ).content
    assert reference.startswith(b"<") and b"<annotations" in reference

    xml = export(pipeline_client, pipeline.surgery_id, tmp_path / "cvat.xml", frames="1-3")
    assert xml.read_bytes() == reference

    archive = export(pipeline_client, pipeline.surgery_id, tmp_path / "cvat.ZIP", frames=[1, 2, 3])
    with zipfile.ZipFile(archive) as z:
        assert z.namelist() == ["annotations.xml"]  # at the root, as CVAT's importer looks for it
        assert z.read("annotations.xml") == reference
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cvat.ZIP", "cvat.xml"]


def test_a_refused_export_writes_nothing(client: Client, uploaded: str, tmp_path: Path) -> None:
    for name in ("cvat.zip", "cvat.xml"):
        with pytest.raises(ApiError, match="segment"):
            export(client, uploaded, tmp_path / name)
    assert list(tmp_path.iterdir()) == []
