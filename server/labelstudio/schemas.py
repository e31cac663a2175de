"""The Label Studio ML backend protocol's bodies (label-studio-ml-backend's `label_studio_ml/api.py`).

Label Studio sends more members than these (`params.login`, `hostname`, `access_token`, ...);
they are accepted and ignored.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, StrictInt, StrictStr


class PredictRequest(BaseModel):
    """`POST /predict`: `{"tasks": [...], "project": "id.timestamp", "label_config": ..., "params": {...}}`."""

    model_config = ConfigDict(extra="allow")

    tasks: list[dict[str, Any]] = Field(
        default_factory=list,
        description="Label Studio tasks; those of a labelstudio export carry `data.surgery` and `data.frame`.",
    )
    project: StrictStr | StrictInt | None = Field(
        default=None, description="Label Studio's `{project id}.{created timestamp}`."
    )
    label_config: str | None = None
    params: dict[str, Any] | None = None


class Prediction(BaseModel):
    """One task's prediction, as in a task's `predictions` list (and the labelstudio export's)."""

    model_version: str = Field(
        description="`ssts-segmentation-v{N}`, N the surgery's segmentation version; `ssts-segmentation` for no answer."
    )
    score: float | None = Field(
        description=(
            "How sure the segmentation is of the frame's masks, 0..1, tool or no tool: 1 - the frame's usefulness "
            "as a correction (GET .../suggested-frames). Label Studio lists the lowest first: the frames most worth "
            "a labeller's correction; null for no answer."
        )
    )
    result: list[dict[str, Any]] = Field(description="Brush regions (brushlabels, RLE); empty for no answer.")


class PredictResponse(BaseModel):
    """One prediction per task, in the order of the request's tasks."""

    results: list[Prediction]


class SetupRequest(BaseModel):
    """`POST /setup`: `{"project", "schema", "hostname", "access_token", "extra_params"}`."""

    model_config = ConfigDict(extra="allow")

    project: StrictStr | StrictInt | None = Field(
        default=None, description="Label Studio's `{project id}.{created timestamp}`."
    )
    label_schema: str | None = Field(default=None, alias="schema", description="The project's labelling config.")
    extra_params: Any = Field(
        default=None,
        description=(
            'The connection\'s Extra params: `{"surgery": "<id>", "labels": {"<arm>": "<Label value>"}, '
            '"frame_base": 0}`, each optional (docs/api.md, Label Studio ML backend).'
        ),
    )


class SetupResponse(BaseModel):
    model_version: str


class HealthResponse(BaseModel):
    status: str = Field(description="`UP` while the server answers.")
    model_class: str
