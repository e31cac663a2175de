"""The contact sheet: its size, and outlines drawn where the projections are."""

import numpy as np
import pytest

from ssts_engine.calibration import CalibrationQuality, contact_sheet
from ssts_engine.calibration._overview import GUESS_RGB, TSTAR_RGB

H, W = 570, 760


def rectangle(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    mask = np.zeros((H, W), np.uint8)
    mask[y0 : y1 + 1, x0 : x1 + 1] = 1
    return mask


def colour_of(k: int) -> tuple[int, int, int]:
    """Frame k's flat colour: one no text or outline on the sheet is drawn in."""
    return (100 + k, 30, 200)


def frames(n: int) -> dict[int, np.ndarray]:
    return {3 * k: np.full((H, W, 3), colour_of(k), np.uint8) for k in range(n)}


QUALITY = CalibrationQuality(
    verdict="doubtful",
    reasons=("another pose that draws something else scored nearly as well",),
    checks={"edges_both_sides": 0.31},
    frames={0: {"f1_prime": 0.8, "edges_both_sides": 0.3, "out_of_view_share": 0.0}},
)


def coloured(picture: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    return np.all(picture == np.array(rgb, np.uint8), axis=2)


def test_the_sheet_holds_every_frame_in_a_grid_under_its_header() -> None:
    sheet = contact_sheet(frames(19), {}, {}, QUALITY, thumb_width=200)
    assert sheet.dtype == np.uint8 and sheet.ndim == 3 and sheet.shape[2] == 3
    thumb_h = round(H * 200 / W)
    # Each thumbnail is a flat patch of its frame's grey level: find each one whole.
    corners = []
    for k in range(19):
        ys, xs = np.nonzero(coloured(sheet, colour_of(k)))
        assert ys.max() - ys.min() + 1 == thumb_h and xs.max() - xs.min() + 1 == 200
        assert len(ys) == thumb_h * 200
        corners.append((int(ys.min()), int(xs.min())))
    tops, lefts = sorted({y for y, _ in corners}), sorted({x for _, x in corners})
    assert len(lefts) == 5 and len(tops) == 4, "19 frames in 5 columns and 4 rows, in frame order"
    assert corners == sorted(corners) and tops[0] > 40, "the header (verdict, reasons) sits above"
    assert sheet.shape[1] == 5 * (200 + 8) + 8 and sheet.shape[0] > tops[-1] + thumb_h


def test_outlines_lie_on_the_scaled_projections() -> None:
    images = frames(2)
    guess = {0: rectangle(100, 100, 299, 249)}
    tstar = {0: rectangle(380, 200, 599, 479), 3: rectangle(0, 0, 379, 284)}
    sheet = contact_sheet(images, guess, tstar, QUALITY, thumb_width=380, columns=2)
    s = 380 / W
    # Locate frame 0's thumbnail by its colour, then compare in its coordinates.
    ys, xs = np.nonzero(coloured(sheet, colour_of(0)))
    top, left = ys.min(), xs.min()
    thumb = sheet[top : top + round(H * s), left : left + 380]

    def expected_outline(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        # The rectangle's outer pixel edges at x0 - 0.5 and x1 + 0.5, scaled as cv2.resize maps pixels.
        ex0, ex1 = (x0 + 0.5) * s - 0.5, (x1 + 0.5) * s - 0.5
        ey0, ey1 = (y0 + 0.5) * s - 0.5, (y1 + 0.5) * s - 0.5
        yy, xx = np.mgrid[0 : thumb.shape[0], 0 : thumb.shape[1]]
        inside = (xx >= ex0 - 1.5) & (xx <= ex1 + 1.5) & (yy >= ey0 - 1.5) & (yy <= ey1 + 1.5)
        deep = (xx > ex0 + 1.5) & (xx < ex1 - 1.5) & (yy > ey0 + 1.5) & (yy < ey1 - 1.5)
        return inside & ~deep

    for rect, colour in (((100, 100, 299, 249), GUESS_RGB), ((380, 200, 599, 479), TSTAR_RGB)):
        drawn = coloured(thumb, colour)
        band = expected_outline(*rect)
        assert drawn.any()
        assert not (drawn & ~band).any(), "every outline pixel lies within 1.5 px of the scaled projection's edge"
        # ... and the outline goes all the way round: every side of the rectangle has its pixels.
        ys, xs = np.nonzero(drawn)
        x0, y0, x1, y1 = (round((v + 0.5) * s - 0.5) for v in rect)
        assert abs(xs.min() - x0) <= 1 and abs(xs.max() - x1) <= 1
        assert abs(ys.min() - y0) <= 1 and abs(ys.max() - y1) <= 1
        assert drawn[:, xs.min()].sum() > 0.8 * (y1 - y0) and drawn[ys.min(), :].sum() > 0.8 * (x1 - x0)
    # Frame 3's thumbnail has its own T* outline and no guess outline.
    ys3, xs3 = np.nonzero(coloured(sheet, colour_of(1)))
    other = sheet[ys3.min() : ys3.min() + round(H * s), xs3.min() : xs3.min() + 380]
    assert coloured(other, TSTAR_RGB).any() and not coloured(other, GUESS_RGB).any()


def test_the_verdict_is_written_in_its_colour() -> None:
    for verdict, colour in (("ok", (90, 220, 90)), ("failed", (255, 70, 70))):
        q = CalibrationQuality(verdict=verdict, reasons=(), checks={}, frames={})  # type: ignore[arg-type]
        sheet = contact_sheet(frames(1), {}, {}, q, thumb_width=160)
        header = sheet[: sheet.shape[0] - round(H * 160 / W)]
        assert coloured(header, colour).sum() > 50


def test_no_frames_is_refused() -> None:
    with pytest.raises(ValueError, match="at least one frame"):
        contact_sheet({}, {}, {}, None)
