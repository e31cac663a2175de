"""The demo's report: a picture grid and an HTML page."""

import numpy as np
import pytest

from ssts_engine.report import html_report, picture_grid


def test_grid_places_scaled_pictures_in_rows():
    red = np.zeros((570, 760, 3), np.uint8)
    red[..., 0] = 255
    blue = np.zeros((100, 200, 3), np.uint8)
    blue[..., 2] = 255
    grid = picture_grid([red, blue, red, blue], columns=3, width=100)
    assert grid.shape == (2 * 75, 3 * 100, 3)
    assert (grid[10, 10] == (255, 0, 0)).all() and (grid[10, 110] == (0, 0, 255)).all()
    assert (grid[80, 110] == 0).all(), "the empty third cell of row two stays black"
    assert (grid[60, 150] == 0).all(), "a shorter picture leaves the rest of its cell black"


def test_grid_needs_pictures():
    with pytest.raises(ValueError):
        picture_grid([])


def test_html_escapes_what_it_is_given():
    page = html_report("<demo>", [("IoU", "0.9 & more")], [("overlays/00001.png", 'frame "1"')])
    assert "<title>&lt;demo&gt;</title>" in page
    assert "<td>0.9 &amp; more</td>" in page
    assert '<img src="overlays/00001.png" alt="frame &quot;1&quot;">' in page
