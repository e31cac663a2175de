"""The contact sheet of a calibration: what its verdict rests on, at a glance.

One picture of the calibration frames as uploaded, in a grid, with the arms' outlines at the
guess and at T* drawn over each, the verdict and its reasons above, and each frame's own
figures under it. Outlines are traced on the full-resolution masks and drawn scaled, so they
lie where the projections lie.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from ._quality import CalibrationQuality

Image = NDArray[np.uint8]
RGB = tuple[int, int, int]

GUESS_RGB: RGB = (255, 0, 255)
TSTAR_RGB: RGB = (0, 255, 0)
VERDICT_RGB: dict[str, RGB] = {"ok": (90, 220, 90), "doubtful": (255, 190, 0), "failed": (255, 70, 70)}
_BACKGROUND: RGB = (24, 24, 24)
_TEXT: RGB = (235, 235, 235)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_PAD = 8
_LINE_PX = 20
_CAPTION_LINES = 2


def _text(
    canvas: Image, text: str, x: int, y: int, colour: RGB = _TEXT, scale: float = 0.5, bold: bool = False
) -> None:
    cv2.putText(canvas, text, (x, y), _FONT, scale, colour, 2 if bold else 1, cv2.LINE_AA)


def _wrap(text: str, width_px: int, scale: float = 0.5) -> list[str]:
    lines: list[str] = []
    line = ""
    for word in text.split():
        candidate = f"{line} {word}".strip()
        if line and cv2.getTextSize(candidate, _FONT, scale, 1)[0][0] > width_px:
            lines.append(line)
            line = word
        else:
            line = candidate
    return [*lines, line] if line else lines


def draw_outline(canvas: Image, mask: NDArray[np.uint8], scale: float, colour: RGB, thickness: int = 1) -> None:
    """The outline of a full-resolution mask drawn on its `scale`d picture."""
    contours, _ = cv2.findContours((mask != 0).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    # Pixel centres map as (x + 0.5) * scale - 0.5, as cv2.resize maps them.
    shift = 4
    scaled = [np.rint(((c.astype(np.float64) + 0.5) * scale - 0.5) * (1 << shift)).astype(np.int32) for c in contours]
    cv2.polylines(canvas, scaled, True, colour, thickness, cv2.LINE_8, shift)


def _caption(index: int, figures: Mapping[str, float] | None) -> list[str]:
    first = f"frame {index}"
    if not figures:
        return [first, ""]
    first += f"  F'1 {figures.get('f1_prime', float('nan')):.2f}"
    second = (
        f"colour change {figures.get('colour_both_sides', float('nan')):.0%}"
        f"  edges {figures.get('edges_both_sides', float('nan')):.0%}"
        f"  unseen {figures.get('unseen_share', float('nan')):.0%}"
    )
    return [first, second]


def _header(quality: CalibrationQuality | None, width: int) -> list[tuple[str, RGB, float, bool]]:
    """The header's lines: (text, colour, font scale, bold)."""
    if quality is None:
        return [("calibration: not judged", _TEXT, 0.6, True)]
    verdict = f"calibration: {quality.verdict.upper()}"
    lines: list[tuple[str, RGB, float, bool]] = [(verdict, VERDICT_RGB[quality.verdict], 0.6, True)]
    reasons = list(quality.reasons) or ["the label-free checks found nothing against T*"]
    for reason in reasons:
        lines.extend((line, _TEXT, 0.5, False) for line in _wrap(reason, width - 2 * _PAD))
    shown = ", ".join(f"{k} {v:.3g}" for k, v in quality.checks.items())
    lines.extend((line, (170, 170, 170), 0.45, False) for line in _wrap(shown, width - 2 * _PAD, 0.45))
    return lines


def contact_sheet(
    images: Mapping[int, Image],
    at_guess: Mapping[int, NDArray[np.uint8]],
    at_tstar: Mapping[int, NDArray[np.uint8]],
    quality: CalibrationQuality | None,
    thumb_width: int = 320,
    columns: int | None = None,
) -> Image:
    """The contact sheet (RGB) of the frames `images` (index -> raw RGB frame) with the masks'
    outlines at the guess (magenta) and at T* (green), the verdict and per-frame figures."""
    order: Sequence[int] = sorted(images)
    if not order:
        raise ValueError("a contact sheet needs at least one frame")
    h, w = images[order[0]].shape[:2]
    scale = thumb_width / w
    th = max(1, round(h * scale))
    cols = columns or min(len(order), max(1, math.ceil(math.sqrt(len(order) * 1.3))))
    rows = math.ceil(len(order) / cols)
    cell_w, cell_h = thumb_width + _PAD, th + _PAD + _CAPTION_LINES * _LINE_PX
    width = cols * cell_w + _PAD
    header = _header(quality, width)
    legend_y = _PAD + _LINE_PX * (len(header) + 1)
    top = legend_y + _PAD
    canvas = np.full((top + rows * cell_h + _PAD, width, 3), _BACKGROUND, np.uint8)
    for k, (line, colour, font_scale, bold) in enumerate(header):
        _text(canvas, line, _PAD, _PAD + _LINE_PX * (k + 1) - 4, colour, font_scale, bold)
    _text(canvas, "outline at the guess", _PAD, legend_y - 4, GUESS_RGB)
    _text(canvas, "outline at T*", _PAD + 200, legend_y - 4, TSTAR_RGB)
    for k, index in enumerate(order):
        x0 = _PAD + (k % cols) * cell_w
        y0 = top + (k // cols) * cell_h
        thumb = np.ascontiguousarray(cv2.resize(images[index], (thumb_width, th), interpolation=cv2.INTER_AREA))
        if index in at_guess:
            draw_outline(thumb, at_guess[index], scale, GUESS_RGB)
        if index in at_tstar:
            draw_outline(thumb, at_tstar[index], scale, TSTAR_RGB)
        canvas[y0 : y0 + th, x0 : x0 + thumb_width] = thumb
        figures = quality.frames.get(index) if quality is not None else None
        for line_no, line in enumerate(_caption(index, figures)):
            _text(canvas, line, x0, y0 + th + _LINE_PX * (line_no + 1) - 4, scale=0.45)
    return canvas
