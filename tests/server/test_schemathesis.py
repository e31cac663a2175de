"""Requests generated from the OpenAPI schema (Schemathesis), in-process on SQLite, with a real token:
no answer is a 500, every status is documented, every answer fits its schema, and invalid input
is refused.

Positive and negative examples are generated for each operation, a bounded number of them.
Path parameters name a real surgery with its video, joint log and a segmentation (except for the
deletes, which would take it away from the operations after them), so the generated input
reaches the routes' own checks rather than stopping at 404.
"""

from __future__ import annotations

import os
import secrets
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import hypothesis
import pytest
import schemathesis
from schemathesis.checks import not_a_server_error
from schemathesis.core.parameters import ParameterLocation
from schemathesis.specs.openapi.checks import (
    negative_data_rejection,
    response_schema_conformance,
    status_code_conformance,
)

from server.app import create_app
from server.auth.service import create_token
from server.config import Settings
from server.db.engine import transaction
from server.runtime import Runtime
from ssts_engine.synth import SyntheticSurgeryFiles

from .exports.conftest import build_mask, save_segmentation
from .testclient import TestClient

# Examples per operation and generation mode: about a minute for the whole API on two cores
# (70-110 s measured while other test runs shared them).
MAX_EXAMPLES = int(os.environ.get("SSTS_SCHEMATHESIS_EXAMPLES", "15"))
CHECKS = [not_a_server_error, status_code_conformance, response_schema_conformance, negative_data_rejection]


# Made when the module is imported: Schemathesis reads the schema to make one test per operation.
# Its database is migrated, and its surgery made, by the `api` fixture.
_DATA_DIR = tempfile.TemporaryDirectory(prefix="ssts-schemathesis-")
APP = create_app(Settings(data_dir=Path(_DATA_DIR.name), worker_in_process=False, device="cpu",
                          queue_name=f"ssts-schemathesis-{os.getpid()}-{secrets.token_hex(4)}"))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)
# Unknown query parameters and body members are ignored, as most APIs do (Label Studio sends more
# members than its protocol lists): not generated as invalid input. Derandomized: every run sends
# the same requests, so a failure is the code's, not the draw's; SSTS_SCHEMATHESIS_EXAMPLES=100
# searches deeper.
schema.config.generation.update(
    max_examples=MAX_EXAMPLES, modes=["positive", "negative"], allow_extra_parameters=False, deterministic=True
)


@dataclass
class Api:
    headers: dict[str, str]
    surgery_id: str


@pytest.fixture(scope="module")
def api(synthetic: SyntheticSurgeryFiles) -> Iterator[Api]:
    with TestClient(APP) as client:  # the lifespan migrates the database
        runtime: Runtime = APP.state.runtime
        with transaction(runtime.sessions) as session:
            headers = {"Authorization": f"Bearer {create_token(session, 'fuzz').secret}"}
        surgery_id = client.post("/v1/surgeries", content=synthetic.surgery.read_bytes(), headers=headers).json()["id"]
        for part, path in (("video", synthetic.video), ("joints", synthetic.joints)):
            response = client.put(f"/v1/surgeries/{surgery_id}/{part}", content=path.read_bytes(), headers=headers)
            assert response.status_code == 200, response.text
        info = client.get(f"/v1/surgeries/{surgery_id}", headers=headers).json()["video"]["info"]
        save_segmentation(runtime, surgery_id, {i: build_mask(i, info["height"], info["width"]) for i in range(3)})
        yield Api(headers, surgery_id)


@pytest.mark.slow
@schema.parametrize()
@hypothesis.settings(deadline=None, suppress_health_check=list(hypothesis.HealthCheck))
def test_the_api_holds_against_generated_requests(case: Any, api: Api) -> None:
    path = case.path_parameters or {}
    if "surgery_id" in path and case.method != "DELETE" and not case.meta.is_negative_at(ParameterLocation.PATH):
        path["surgery_id"] = api.surgery_id
    case.call_and_validate(headers=api.headers, checks=CHECKS)
