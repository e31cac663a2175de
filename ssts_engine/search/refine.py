"""Local refinement of a point found by the global search."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]


@dataclass(frozen=True)
class RefineResult:
    x: Vector
    value: float
    evaluations: int


def nelder_mead_refine(
    cost: Callable[[Vector], float],
    start: Vector,
    step: Vector,
    lower: Vector,
    upper: Vector,
    max_evaluations: int = 200,
    tolerance: float = 1e-4,
) -> RefineResult:
    """Maximise `cost` near `start` with Nelder-Mead (initial simplex of size `step`), in the box."""
    start = np.clip(np.asarray(start, np.float64), lower, upper)
    simplex = [start] + [np.clip(start + np.eye(start.size)[i] * step[i], lower, upper)
                         for i in range(start.size)]
    # A vertex clipped onto `start` would make the simplex degenerate: step the other way.
    for i in range(1, len(simplex)):
        if np.allclose(simplex[i], start):
            simplex[i] = np.clip(start - np.eye(start.size)[i - 1] * step[i - 1], lower, upper)
    count = 0

    def negative(x: Vector) -> float:
        nonlocal count
        count += 1
        return -cost(np.clip(x, lower, upper))

    # Imported on first use: scipy.optimize takes half a second to import, which every process
    # that imports the engine (the API, a CLI that reports a bad option) would pay.
    from scipy.optimize import minimize

    res = minimize(
        negative,
        start,
        method="Nelder-Mead",
        bounds=list(zip(lower, upper, strict=True)),
        options={"initial_simplex": np.array(simplex), "maxfev": max_evaluations,
                 "xatol": tolerance, "fatol": tolerance},
    )
    x = np.clip(res.x, lower, upper)
    return RefineResult(x=x, value=float(-res.fun), evaluations=count)
