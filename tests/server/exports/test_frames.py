"""`GET /v1/surgeries/{id}/frames/{n}.jpg`: the video's frame n (0-based), as JPEG."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ssts_engine import io
from ssts_engine.synth import SyntheticSurgeryFiles

from ..helpers import assert_problem
from ..testclient import TestClient

Headers = dict[str, str]


@pytest.mark.parametrize("frame", [0, 1, 14, 29])
def test_frame_is_the_videos(
    client: TestClient, auth: Headers, video_surgery: str, synthetic: SyntheticSurgeryFiles, frame: int
) -> None:
    response = client.get(f"/v1/surgeries/{video_surgery}/frames/{frame}.jpg", headers=auth)
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/jpeg"
    got = cv2.cvtColor(cv2.imdecode(np.frombuffer(response.content, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    frames = io.read_frames(synthetic.video, [frame, min(frame + 1, 29), max(frame - 1, 0)])
    expected = frames[frame].astype(np.float64)
    error = np.abs(got.astype(np.float64) - expected).mean()
    assert got.shape == expected.shape and error < 4.0, error  # JPEG at quality 90
    for other in {min(frame + 1, 29), max(frame - 1, 0)} - {frame}:  # and not a neighbour
        assert np.abs(got.astype(np.float64) - frames[other]).mean() > error


@pytest.mark.parametrize("frame", ["30", "-1", "1000"])
def test_frame_outside_the_video_is_404(client: TestClient, auth: Headers, video_surgery: str, frame: str) -> None:
    response = client.get(f"/v1/surgeries/{video_surgery}/frames/{frame}.jpg", headers=auth)
    assert_problem(response, 404, "frame-not-found", "frames 0-29", f"no frame {frame}")


def test_no_video_is_409(client: TestClient, auth: Headers, surgery_id: str) -> None:
    response = client.get(f"/v1/surgeries/{surgery_id}/frames/0.jpg", headers=auth)
    assert_problem(response, 409, "video-missing", "PUT /v1/surgeries/")
