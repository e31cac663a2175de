"""Fixtures of the job tests: a surgery with its video and joint log uploaded."""

from __future__ import annotations

import pytest

from ..helpers import Inputs
from ..testclient import TestClient


@pytest.fixture
def uploaded(client: TestClient, auth: dict[str, str], surgery_id: str, inputs: Inputs) -> str:
    """The id of a surgery whose video and joint log are uploaded."""
    for kind, body in (("video", inputs.video), ("joints", inputs.joints)):
        response = client.put(f"/v1/surgeries/{surgery_id}/{kind}", content=body, headers=auth)
        assert response.status_code == 200, response.text
    return surgery_id
