"""Our exports read by datumaro, the library CVAT's importers are built on, back to the stored
pixels. datumaro lives in its own environment, `.venv-datumaro` (scripts/setup.sh --test): each test
runs `datumaro_reader.py` there. Without it the tests are skipped, except in CI (`CI` set),
where they fail."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from ..testclient import TestClient
from .conftest import ARM_FRAMES, SEGMENTED, Segmented

pytestmark = pytest.mark.slow  # each starts an interpreter that imports datumaro (1-3 s)
Headers = dict[str, str]
REPO = Path(__file__).resolve().parents[3]
DATUMARO_PYTHON = REPO / ".venv-datumaro" / "bin" / "python"
READER = Path(__file__).with_name("datumaro_reader.py")
Masks = dict[tuple[str, str], NDArray[np.bool_]]


class DatumaroFailed(Exception):
    """datumaro could not read the export."""


def datumaro_python() -> Path:
    if DATUMARO_PYTHON.is_file():
        return DATUMARO_PYTHON
    venv = DATUMARO_PYTHON.parent.parent
    message = f"{venv} is missing: scripts/setup.sh --test (make setup-test) installs datumaro there"
    if os.environ.get("CI"):
        pytest.fail(message)
    pytest.skip(message + " (CI runs these tests)")


def read_with_datumaro(kind: str, body: bytes, folder: Path) -> tuple[dict[str, Any], Masks]:
    """The export's labels and items as datumaro reads them, and per (item, label) the union
    of its masks (annotations marked `outside` left out)."""
    python = datumaro_python()
    export, out = folder / f"{kind}.export", folder / f"{kind}.npz"
    export.write_bytes(body)
    run = subprocess.run(
        [str(python), str(READER), kind, str(export), str(out)], capture_output=True, text=True, timeout=300,
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )
    if run.returncode != 0:
        print(run.stderr[-4000:], file=sys.stderr)
        raise DatumaroFailed(run.stderr.strip().splitlines()[-1] if run.stderr.strip() else f"exit {run.returncode}")
    masks: Masks = {}
    with np.load(out) as arrays:
        doc: dict[str, Any] = json.loads(str(arrays["manifest"]))
        for k, entry in enumerate(doc["masks"]):
            if entry["attributes"].get("outside"):
                continue
            key = (entry["item"], entry["label"])
            mask = arrays[f"mask_{k}"]
            masks[key] = masks[key] | mask if key in masks else mask
    return doc, masks


def _export(client: TestClient, surgery_id: str, auth: Headers, fmt: str) -> bytes:
    response = client.get(f"/v1/surgeries/{surgery_id}/masks", params={"format": fmt}, headers=auth)
    assert response.status_code == 200, response.text
    return bytes(response.content)


def _check_arms(masks: Masks, labels: dict[int, NDArray[np.uint8]]) -> None:
    expected = {
        (f"frame_{i:06d}", name): labels[i] == value
        for i in labels
        for value, name in ((1, "left"), (2, "right"))
        if (labels[i] == value).any()
    }
    assert set(masks) == set(expected)
    for key, mask in masks.items():
        assert mask.shape == expected[key].shape and np.array_equal(mask, expected[key]), key


@pytest.mark.parametrize(("fmt", "labels"), [
    ("cvat-mask", ["background", "left", "right"]), ("cvat", ["left", "right"]), ("coco", ["left", "right"]),
])
def test_datumaro_reads_the_arms(
    client: TestClient, auth: Headers, two_arms: Any, tmp_path: Path, fmt: str, labels: list[str]
) -> None:
    surgery_id, label_maps, _, _ = two_arms
    doc, masks = read_with_datumaro(fmt, _export(client, surgery_id, auth, fmt), tmp_path)
    assert doc["labels"] == labels
    assert sorted(doc["items"]) == [f"frame_{i:06d}" for i in ARM_FRAMES]  # frame 5 too, without masks
    _check_arms(masks, label_maps)


@pytest.mark.parametrize("fmt", ["cvat-mask", "coco"])
def test_datumaro_reads_a_binary_segmentation(
    client: TestClient, auth: Headers, segmented: Segmented, tmp_path: Path, fmt: str
) -> None:
    doc, masks = read_with_datumaro(fmt, _export(client, segmented.surgery_id, auth, fmt), tmp_path)
    assert "tool" in doc["labels"]
    assert set(masks) == {(f"frame_{i:06d}", "tool") for i in SEGMENTED if segmented.masks[i].any()}
    for (item, _), mask in masks.items():
        assert np.array_equal(mask, segmented.masks[int(item.removeprefix("frame_"))]), item


@pytest.mark.xfail(
    raises=DatumaroFailed, strict=True,
    reason="datumaro 1.13.12's cvat importer cannot read a <mask> inside a <track>: it takes the frame size "
    "from the enclosing <image>, which a track has not (AttributeError). CVAT's own importer reads them "
    "(test_cvat_formats.py); this turns into a failure when datumaro can.",
)
def test_datumaro_reads_cvat_video(client: TestClient, auth: Headers, two_arms: Any, tmp_path: Path) -> None:
    surgery_id, label_maps, _, _ = two_arms
    _, masks = read_with_datumaro("cvat-video", _export(client, surgery_id, auth, "cvat-video"), tmp_path)
    _check_arms(masks, label_maps)
