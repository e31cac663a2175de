"""The labelling config a project needs to show our predictions, and the check that it has it.

Our tasks put the frame's URL in `data.image` and one prediction of `brushlabels` regions
`from_name: "tool"`, `to_name: "image"`, labelled with the arms' names (`left`, `right`; `tool`
for a segmentation saved before arms were told apart). So the config must have
`<Image name="image" value="$image"/>` and `<BrushLabels name="tool" toName="image">` holding a
`<Label>` for each label the predictions use; otherwise Label Studio imports the tasks and
shows no masks.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from typing import Any
from xml.sax.saxutils import escape

from ._errors import LabelStudioError

FROM_NAME = "tool"
TO_NAME = "image"
DATA_KEY = "image"

_COLOURS = ("#ff0000", "#0000ff", "#00c000", "#ff9900", "#cc00cc", "#00cccc")


def label_config(labels: Sequence[str] = ("tool",)) -> str:
    """A labelling config that shows our predictions: one brush Label per label (arm)."""
    items = "\n".join(
        f'    <Label value="{escape(label, {chr(34): "&quot;"})}" background="{_COLOURS[i % len(_COLOURS)]}"/>'
        for i, label in enumerate(labels)
    )
    return (
        f'<View>\n  <Image name="{TO_NAME}" value="${DATA_KEY}" zoom="true"/>\n'
        f'  <BrushLabels name="{FROM_NAME}" toName="{TO_NAME}">\n{items}\n  </BrushLabels>\n</View>'
    )


LABEL_CONFIG = label_config()


def used_labels(tasks: Iterable[dict[str, Any]]) -> list[str]:
    """The brush labels the tasks' predictions use, in order of first use."""
    labels: dict[str, None] = {}
    for task in tasks:
        for prediction in task.get("predictions") or []:
            for region in prediction.get("result") or []:
                labels.update(dict.fromkeys(region.get("value", {}).get("brushlabels") or []))
    return list(labels)


def check_label_config(config: str, labels: Sequence[str] = ("tool",), *, project: int | None = None) -> None:
    """Refuse a labelling config that would not show our predictions.

    Raises:
        LabelStudioError: no `<Image name="image" value="$image">`, no `<BrushLabels name="tool"
            toName="image">`, or a label the predictions use missing from the BrushLabels.
    """
    which = f"project {project}'s labelling config" if project is not None else "the labelling config"
    hint = f"; use a config such as {' '.join(label_config(labels or ('tool',)).split())}"
    try:
        root = ET.fromstring(config)
    except ET.ParseError as exc:
        raise LabelStudioError(f"{which} is not XML ({exc}){hint}") from exc
    tags = [(el.tag.lower(), el) for el in root.iter()]
    images = [el for tag, el in tags if tag == "image" and el.get("name") == TO_NAME]
    if not images:
        raise LabelStudioError(f'{which} has no <Image name="{TO_NAME}" value="${DATA_KEY}">{hint}')
    if images[0].get("value") != f"${DATA_KEY}":
        raise LabelStudioError(
            f'{which}: <Image name="{TO_NAME}"> reads {images[0].get("value")!r}, but our tasks put the '
            f'frame\'s URL in "{DATA_KEY}": set value="${DATA_KEY}"'
        )
    brushes = [el for tag, el in tags if tag == "brushlabels" and el.get("name") == FROM_NAME]
    if not brushes:
        raise LabelStudioError(f'{which} has no <BrushLabels name="{FROM_NAME}" toName="{TO_NAME}">{hint}')
    targets = [t.strip() for t in (brushes[0].get("toName") or "").split(",")]
    if TO_NAME not in targets:
        raise LabelStudioError(
            f'{which}: <BrushLabels name="{FROM_NAME}"> is bound to {brushes[0].get("toName")!r}, '
            f'not to the image "{TO_NAME}": set toName="{TO_NAME}"'
        )
    have = {el.get("value") for el in brushes[0].iter() if el.tag.lower() == "label"}
    missing = [label for label in labels if label not in have]
    if missing:
        raise LabelStudioError(
            f'{which}: <BrushLabels name="{FROM_NAME}"> has no <Label> for {", ".join(map(repr, missing))}, '
            f'which the masks use: add <Label value="..."/> for each'
        )
