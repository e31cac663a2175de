"""A small synthetic scene the segmentation tests share: a grey bar (the tool) on noisy reddish tissue."""

import numpy as np

SHAPE = (120, 160)


def bar(rows: tuple[int, int] = (50, 70), cols: tuple[int, int] = (20, 160)) -> np.ndarray:
    """The tool's 0/1 mask: a horizontal bar entering from the right edge."""
    m = np.zeros(SHAPE, np.uint8)
    m[rows[0] : rows[1], cols[0] : cols[1]] = 1
    return m


def tool_image(rng: np.random.Generator, tool: np.ndarray | None = None) -> np.ndarray:
    """RGB uint8: grey metal where `tool` (default: `bar()`) is 1, saturated tissue elsewhere, with noise."""
    image = np.empty((*SHAPE, 3), np.float64)
    image[:] = (170, 52, 45)
    image[(bar() if tool is None else tool).astype(bool)] = (150, 150, 152)
    return np.clip(image + rng.normal(0, 8, image.shape), 0, 255).astype(np.uint8)
