"""Errors of the Label Studio ML backend."""

from __future__ import annotations

from ..errors import BadRequest, PayloadTooLarge, UnprocessableContent


class ExtraParamsInvalid(BadRequest):
    """The model connection's `extra_params` cannot be used; Label Studio shows the detail."""

    slug = "labelstudio-extra-params-invalid"
    title = "The Label Studio connection's extra_params are invalid"

    def __init__(self, detail: str) -> None:
        super().__init__(
            f"{detail}. In Label Studio, the project's Settings -> Model -> the connection's Extra params take "
            '{"surgery": "<surgery id>", "labels": {"<arm>": "<Label value>"}, "frame_base": 0}; every key is '
            "optional"
        )


class TooManyTasks(PayloadTooLarge):
    """A `/predict` call with more tasks than `SSTS_LABELSTUDIO_MAX_TASKS`."""

    slug = "labelstudio-too-many-tasks"
    title = "Too many tasks in one prediction request"


class WebhookPayloadMissing(UnprocessableContent):
    """An annotation event came without its annotation and task."""

    slug = "labelstudio-webhook-payload-missing"
    title = "The webhook sent no payload"
