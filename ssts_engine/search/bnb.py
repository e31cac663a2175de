"""Stochastic branch-and-bound (Papazov & Burschka 2011; Gruijthuijsen et al. 2016).

A binary tree partitions the search box. Each iteration descends from the root, at each
node taking the child with the better value with an annealed probability (exploration
first, exploitation later), bisects the leaf it reaches along its widest dimension,
evaluates one random point in each half, and propagates the best value up to the root.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]


@dataclass(frozen=True)
class Evaluation:
    iteration: int
    x: Vector
    value: float
    best: float


@dataclass(frozen=True)
class BranchAndBoundResult:
    x: Vector
    value: float
    trace: list[Evaluation]


def stochastic_branch_and_bound(
    cost: Callable[[Vector], float],
    lower: Vector,
    upper: Vector,
    iterations: int,
    rng: np.random.Generator,
    start: Vector | None = None,
    p_better_start: float = 0.6,
    p_better_end: float = 0.95,
    progress: Callable[[int, float], None] | None = None,
) -> BranchAndBoundResult:
    """Maximise `cost` over the box [lower, upper].

    `start` (e.g. the initial guess) is evaluated first, at iteration 0, as the root's
    sample. The probability of descending into the better child grows linearly from
    `p_better_start` to `p_better_end`. Deterministic for a given `rng` state.
    """
    lower = np.asarray(lower, np.float64)
    upper = np.asarray(upper, np.float64)
    if lower.shape != upper.shape or np.any(upper <= lower):
        raise ValueError("branch-and-bound needs a box with upper > lower in every dimension")
    if iterations < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")
    dim = lower.size
    width = upper - lower
    capacity = 1 + 2 * iterations
    lo = np.empty((capacity, dim))
    hi = np.empty((capacity, dim))
    value = np.full(capacity, -np.inf)
    children = np.full((capacity, 2), -1, np.int64)
    parent = np.full(capacity, -1, np.int64)

    trace: list[Evaluation] = []
    x0 = rng.uniform(lower, upper) if start is None else np.clip(np.asarray(start, np.float64), lower, upper)
    lo[0], hi[0], value[0] = lower, upper, cost(x0)
    best_x, best = x0, float(value[0])
    trace.append(Evaluation(0, x0, best, best))
    n = 1
    for it in range(1, iterations + 1):
        p_better = p_better_start + (p_better_end - p_better_start) * (it - 1) / max(1, iterations - 1)
        node = 0
        while children[node, 0] >= 0:
            a, b = children[node]
            better, worse = (a, b) if value[a] >= value[b] else (b, a)
            node = int(better if rng.random() < p_better else worse)
        # Bisect along the widest dimension relative to the whole box.
        axis = int(np.argmax((hi[node] - lo[node]) / width))
        mid = 0.5 * (lo[node, axis] + hi[node, axis])
        for k in range(2):
            c = n
            n += 1
            lo[c], hi[c] = lo[node], hi[node]
            if k == 0:
                hi[c, axis] = mid
            else:
                lo[c, axis] = mid
            x = rng.uniform(lo[c], hi[c])
            value[c] = cost(x)
            parent[c] = node
            children[node, k] = c
            if value[c] > best:
                best, best_x = float(value[c]), x
            trace.append(Evaluation(it, x, float(value[c]), best))
        # Propagate the best value of the subtree up to the root.
        up = node
        while up >= 0:
            value[up] = max(value[up], value[children[up, 0]], value[children[up, 1]])
            up = int(parent[up])
        if progress is not None:
            progress(it, best)
    return BranchAndBoundResult(x=best_x, value=best, trace=trace)
