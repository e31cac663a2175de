"""One search of a box of corrections of the guess: a stochastic branch-and-bound over the box,
then Nelder-Mead from its best distinct poses. The robust method's global stage and the anchor
search of labellers' corrections both run it, in worker processes (`_parallel.run_jobs`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..geometry import camera_correction
from ..search import nelder_mead_refine, stochastic_branch_and_bound
from ._problem import Array
from ._types import TraceEntry


@dataclass(frozen=True)
class BoxResult:
    """Every pose the global search evaluated, and the local searches' results, best first."""

    x: NDArray[np.float64]  # (n, 6)
    score: NDArray[np.float64]  # (n,)
    iteration: NDArray[np.int64]
    local_x: list[Array]
    local_score: list[float]

    def record(self, trace: list[TraceEntry], prefix: str, k: int) -> None:
        """Append the search to `trace` as stages `{prefix}-global-{k}` and `{prefix}-local-{k}`."""
        best = -np.inf
        for x, s, it in zip(self.x, self.score, self.iteration, strict=True):
            best = max(best, float(s))
            trace.append(TraceEntry(f"{prefix}-global-{k}", int(it), tuple(x), float(s), best))
        for j, (x, s) in enumerate(zip(self.local_x, self.local_score, strict=True)):
            trace.append(TraceEntry(f"{prefix}-local-{k}", j, tuple(x), s, max(self.local_score)))


@dataclass(frozen=True)
class BoxSearch:
    """The box `lower`..`upper` of corrections x of `T_guess` about `pivot` (camera frame), and
    how to search it: `iterations` of branch-and-bound from `seed`, evaluating `start` first,
    then `local_starts` Nelder-Mead searches of `local_evaluations` from its best distinct poses."""

    T_guess: Array
    pivot: Array
    lower: Array
    upper: Array
    iterations: int
    seed: int
    local_starts: int
    local_evaluations: int
    start: Array

    def pose(self, x: Array) -> Array:
        """T_cam_robot of the correction x."""
        return camera_correction(x[:3], x[3:], self.pivot) @ self.T_guess

    def run(self, global_cost: Callable[[Array], float], local_cost: Callable[[Array], float]) -> BoxResult:
        """The global search on `global_cost`, then the local searches on `local_cost` (of x)."""
        found = stochastic_branch_and_bound(
            global_cost, self.lower, self.upper, self.iterations, np.random.default_rng(self.seed), start=self.start,
        )
        xs = np.array([e.x for e in found.trace])
        scores = np.array([e.value for e in found.trace])
        step = 0.05 * (self.upper - self.lower)
        local = []
        for start in distinct_best(xs, scores, self.local_starts, self.lower, self.upper):
            refined = nelder_mead_refine(local_cost, start, step, self.lower, self.upper,
                                         max_evaluations=self.local_evaluations)
            local.append((refined.value, refined.x))
        local.sort(key=lambda t: -t[0])
        return BoxResult(xs, scores, np.array([e.iteration for e in found.trace]),
                         [x for _, x in local], [v for v, _ in local])


def distinct_best(x: Array, score: Array, count: int, lower: Array, upper: Array) -> list[Array]:
    """The best poses that are at least 10% of the box apart from each other."""
    order = np.argsort(-score)
    width = upper - lower
    chosen: list[Array] = []
    for i in order:
        if all(np.max(np.abs(x[i] - c) / width) > 0.1 for c in chosen):
            chosen.append(x[i])
        if len(chosen) == count:
            break
    return chosen
