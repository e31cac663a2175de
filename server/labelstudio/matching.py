"""How a Label Studio task and project are read: which surgery and frame a task shows, and which
of the project's brush labels each arm's mask goes to.

A task of our labelstudio export names its frame in `data.surgery` and `data.frame` (0-based).
A task of a team's own project names neither: its surgery comes from the connection's
`extra_params` and its frame from the image's URL or file name (`frame_number`).
"""

from __future__ import annotations

import datetime as dt
import json
import re
import uuid
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import PurePosixPath
from typing import Any
from urllib.parse import parse_qs, unquote, urlsplit

from .errors import ExtraParamsInvalid

# Our frame route (`.../frames/123.jpg`, always 0-based), then any image file name whose last run
# of digits before the extension is the frame: frame_000123.jpg, 00123.png, 4f2a-frame_12.jpeg
# (Label Studio prefixes uploaded files with a hash and a hyphen).
_OUR_FRAME = re.compile(r"/v1/surgeries/[0-9a-fA-F-]{32,36}/frames/([0-9]{1,9})\.jpg$")
_FILE_FRAME = re.compile(r"([0-9]{1,9})\.(?:jpe?g|png|bmp|tiff?|webp|gif)$", re.IGNORECASE)
_KNOWN_PARAMS = frozenset({"surgery", "labels", "frame_base"})


@dataclass(frozen=True)
class ConnectionParams:
    """A connection's `extra_params`, checked: `{"surgery": id, "labels": {arm: label}, "frame_base": 0|1}`."""

    surgery: uuid.UUID | None = None
    labels: Mapping[str, str] | None = None
    frame_base: int = 0

    def to_json(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"frame_base": self.frame_base}
        if self.surgery is not None:
            doc["surgery"] = str(self.surgery)
        if self.labels is not None:
            doc["labels"] = dict(self.labels)
        return doc


def connection_params(raw: Any) -> ConnectionParams:
    """`extra_params` as Label Studio sends them (an object, its JSON text, or nothing), checked.

    Raises:
        ExtraParamsInvalid: not an object, an unknown key, a surgery that is not an id, labels
            that are not names, a frame_base other than 0 or 1.
    """
    if raw is None or raw == "" or raw == {}:
        return ConnectionParams()
    if isinstance(raw, str):
        try:
            raw = json.loads(raw)
        except ValueError as exc:
            raise ExtraParamsInvalid(f"extra_params is not JSON ({exc})") from exc
    if not isinstance(raw, dict):
        raise ExtraParamsInvalid(f"extra_params must be a JSON object, got {type(raw).__name__}")
    unknown = sorted(set(raw) - _KNOWN_PARAMS)
    if unknown:
        raise ExtraParamsInvalid(f"extra_params has unknown keys {unknown}")
    surgery = raw.get("surgery")
    try:
        surgery_id = uuid.UUID(surgery) if surgery is not None else None
    except (ValueError, TypeError, AttributeError) as exc:
        raise ExtraParamsInvalid(f"extra_params.surgery must be a surgery id, got {surgery!r}") from exc
    labels = raw.get("labels")
    if labels is not None and not (
        isinstance(labels, dict) and all(isinstance(k, str) and isinstance(v, str) for k, v in labels.items())
    ):
        raise ExtraParamsInvalid('extra_params.labels must map arm names to label values, e.g. {"left": "Grasper"}')
    frame_base = raw.get("frame_base", 0)
    if frame_base not in (0, 1) or isinstance(frame_base, bool):
        raise ExtraParamsInvalid(f"extra_params.frame_base must be 0 or 1, got {frame_base!r}")
    return ConnectionParams(surgery=surgery_id, labels=labels, frame_base=int(frame_base))


def project_uid(project: Mapping[str, Any]) -> str | None:
    """The uid Label Studio's model calls name a project by (`{id}.{created_at as whole seconds}`,
    its `api_connector`), from the project a webhook sends (`id`, ISO `created_at`); None without them."""
    project_id, created = project.get("id"), project.get("created_at")
    if isinstance(project_id, bool) or not isinstance(project_id, int) or not isinstance(created, str):
        return None
    try:
        when = dt.datetime.fromisoformat(created)
    except ValueError:
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=dt.UTC)  # Label Studio stores UTC
    return f"{project_id}.{int(when.timestamp())}"


def frame_number(value: Any, frame_base: int = 0) -> int | None:
    """The 0-based frame an image reference shows, or None: our frame URL, else the file name's
    last run of digits before its extension (`frame_000123.jpg`, `00123.png`, `.../frames/123.jpg`),
    less `frame_base`. A Label Studio local-files URL (`?d=folder/frame_12.jpg`) is read by its `d`."""
    if not isinstance(value, str) or not value:
        return None
    parts = urlsplit(value)
    path = unquote(parts.path)
    found = _OUR_FRAME.search(path)
    if found is not None:
        return int(found.group(1))
    local = parse_qs(parts.query).get("d")
    name = PurePosixPath(unquote(local[0]) if local else path).name
    found = _FILE_FRAME.search(name)
    if found is None:
        return None
    frame = int(found.group(1)) - frame_base
    return frame if frame >= 0 else None


def task_reference(task: Mapping[str, Any], image_key: str, params: ConnectionParams) -> tuple[uuid.UUID, int] | None:
    """The (surgery, 0-based frame) a task shows, or None when it cannot be told."""
    data = task.get("data")
    if not isinstance(data, dict):
        return None
    surgery: uuid.UUID | None = params.surgery
    if surgery is None:
        try:
            surgery = uuid.UUID(str(data.get("surgery")))
        except ValueError:
            return None
    frame = data.get("frame")
    if isinstance(frame, str) and frame.isascii() and frame.isdigit():
        frame = int(frame)
    if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
        frame = frame_number(data.get(image_key), params.frame_base)
    return None if frame is None else (surgery, frame)


@dataclass(frozen=True)
class BrushTarget:
    """The project's brush tag and its image: `from_name`, `to_name`, the task data key of the
    image (`$image` -> `image`) and the tag's Label values with their `predicted_values`."""

    from_name: str
    to_name: str
    image_key: str
    labels: tuple[tuple[str, tuple[str, ...]], ...]  # (value, predicted_values)

    def label_for(self, arm: str, mapping: Mapping[str, str] | None = None) -> str | None:
        """The Label an arm's mask is given: the connection's mapping (to a Label the config has), then a Label whose
        `predicted_values` name the arm, then one of the arm's name, then the only Label; None
        when none fits (the arm is left out)."""
        values = [value for value, _ in self.labels]
        if mapping and mapping.get(arm) in values:
            return mapping[arm]
        for value, predicted in self.labels:
            if arm in predicted:
                return value
        for value in values:
            if value.casefold() == arm.casefold():
                return value
        return values[0] if len(values) == 1 else None


DEFAULT_TARGET = BrushTarget("tool", "image", "image", ())


def brush_target(label_config: str | None, default: BrushTarget = DEFAULT_TARGET) -> BrushTarget:
    """The first BrushLabels tag of a labelling config and the Image it labels; `default` when the
    config has none (or is not XML)."""
    if not label_config:
        return default
    try:
        root = ET.fromstring(label_config)  # expat does not fetch external entities
    except ET.ParseError:
        return default
    images = {el.get("name"): el.get("value") or "" for el in root.iter() if el.tag.lower() == "image"}
    for tag in root.iter():
        if tag.tag.lower() != "brushlabels":
            continue
        name, to_names = tag.get("name"), [t.strip() for t in (tag.get("toName") or "").split(",") if t.strip()]
        target = next((t for t in to_names if t in images), None)
        if not name or target is None:
            continue
        labels = tuple(
            (el.get("value") or "", _split_values(el.get("predicted_values")))
            for el in tag.iter() if el.tag.lower() == "label" and el.get("value")
        )
        return BrushTarget(name, target, images[target].lstrip("$"), labels)
    return default


def _split_values(text: str | None) -> tuple[str, ...]:
    return tuple(v.strip() for v in (text or "").split(",") if v.strip())


def check_labels(target: BrushTarget, params: ConnectionParams, arms: Sequence[str] = ()) -> None:
    """Raise ExtraParamsInvalid when the connection maps an arm to a Label the project lacks."""
    if not params.labels or not target.labels:
        return
    have = {value for value, _ in target.labels}
    wrong = {arm: label for arm, label in params.labels.items() if label not in have}
    if wrong:
        raise ExtraParamsInvalid(
            f"extra_params.labels maps {wrong} to labels that <BrushLabels name=\"{target.from_name}\"> lacks; "
            f"its labels are {sorted(have)}"
        )
    unknown = sorted(set(params.labels) - set(arms)) if arms else []
    if unknown:
        raise ExtraParamsInvalid(f"extra_params.labels names {unknown}, which are not the surgery's arms {list(arms)}")
