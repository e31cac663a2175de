"""Run picklable jobs in fresh Python processes, one core each.

multiprocessing's spawn and forkserver re-import the caller's main module in every child,
which breaks any script without an `if __name__ == "__main__"` guard; fork is unsafe once
OpenCV's or torch's thread pools exist. A child started as `python -m ssts_engine._worker`
imports only the engine, takes its jobs on stdin and answers on stdout.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def run_jobs(function: Callable[[T], R], jobs: Sequence[T], workers: int) -> list[R]:
    """`[function(job) for job in jobs]` on `workers` child processes (one per core).

    The jobs are dealt round-robin, so each child starts once and runs its share in turn.
    """
    if workers <= 1 or len(jobs) <= 1:
        return [function(job) for job in jobs]
    target = (function.__module__, function.__qualname__)
    shares = [list(range(k, len(jobs), workers)) for k in range(min(workers, len(jobs)))]
    children = []
    for share in shares:
        child = subprocess.Popen(
            [sys.executable, "-m", "ssts_engine._worker"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )
        assert child.stdin is not None
        child.stdin.write(pickle.dumps((target, [jobs[i] for i in share]), protocol=pickle.HIGHEST_PROTOCOL))
        child.stdin.close()
        children.append(child)
    results: list[Any] = [None] * len(jobs)
    for share, child in zip(shares, children, strict=True):
        assert child.stdout is not None and child.stderr is not None
        payload = child.stdout.read()
        error = child.stderr.read().decode(errors="replace")
        if child.wait() != 0:
            raise RuntimeError(f"a worker process failed: {error.strip().splitlines()[-1:]}")
        ok, value = pickle.loads(payload)
        if not ok:
            raise value
        for i, result in zip(share, value, strict=True):
            results[i] = result
    return results
