"""Reports a person can look at: a grid of overlay pictures and a one-page HTML summary."""

from __future__ import annotations

import html
from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

Image = NDArray[np.uint8]


def picture_grid(pictures: Sequence[Image], columns: int = 3, width: int = 480) -> Image:
    """RGB pictures, each scaled to `width` pixels wide, in rows of `columns` on a black canvas."""
    if not pictures:
        raise ValueError("picture_grid needs at least one picture")
    scaled = [cv2.resize(p, (width, round(p.shape[0] * width / p.shape[1])), interpolation=cv2.INTER_AREA)
              for p in pictures]
    height = max(p.shape[0] for p in scaled)
    rows = (len(scaled) + columns - 1) // columns
    grid = np.zeros((rows * height, min(columns, len(scaled)) * width, 3), np.uint8)
    for k, p in enumerate(scaled):
        r, c = divmod(k, columns)
        grid[r * height: r * height + p.shape[0], c * width: (c + 1) * width] = p
    return grid


def html_report(title: str, facts: Sequence[tuple[str, str]], pictures: Sequence[tuple[str, str]]) -> str:
    """A self-contained HTML page: a table of (label, value) facts, then (relative path, caption) pictures."""
    rows = "\n".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in facts)
    figures = "\n".join(
        f'<figure><img src="{html.escape(src)}" alt="{html.escape(cap)}"><figcaption>{html.escape(cap)}'
        "</figcaption></figure>"
        for src, cap in pictures
    )
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 2em; color: #222; }}
table {{ border-collapse: collapse; margin-bottom: 2em; }}
th, td {{ text-align: left; padding: 0.3em 1em; border-bottom: 1px solid #ddd; }}
figure {{ display: inline-block; margin: 0 1em 1em 0; }}
img {{ width: 480px; }}
figcaption {{ font-size: 0.9em; color: #555; }}
</style></head><body>
<h1>{html.escape(title)}</h1>
<table>
{rows}
</table>
{figures}
</body></html>
"""
