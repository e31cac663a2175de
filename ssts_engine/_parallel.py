"""Run picklable jobs in fresh Python processes, one core each.

multiprocessing's spawn and forkserver re-import the caller's main module in every child,
which breaks any script without an `if __name__ == "__main__"` guard; fork is unsafe once
OpenCV's or torch's thread pools exist. A child started as `python -m ssts_engine._parallel`
imports only the engine, takes its job on stdin and answers on stdout.
"""

from __future__ import annotations

import importlib
import pickle
import subprocess
import sys
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def run_jobs(function: Callable[[T], R], jobs: Sequence[T], workers: int) -> list[R]:
    """`[function(job) for job in jobs]`, at most `workers` at a time in child processes."""
    if workers <= 1 or len(jobs) <= 1:
        return [function(job) for job in jobs]
    target = (function.__module__, function.__qualname__)
    results: list[Any] = [None] * len(jobs)
    pending = list(enumerate(jobs))
    while pending:
        batch, pending = pending[:workers], pending[workers:]
        running = []
        for index, job in batch:
            child = subprocess.Popen(
                [sys.executable, "-m", "ssts_engine._parallel"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            )
            assert child.stdin is not None
            child.stdin.write(pickle.dumps((target, job), protocol=pickle.HIGHEST_PROTOCOL))
            child.stdin.close()
            running.append((index, child))
        for index, child in running:
            assert child.stdout is not None and child.stderr is not None
            payload = child.stdout.read()
            error = child.stderr.read().decode(errors="replace")
            if child.wait() != 0:
                raise RuntimeError(f"a worker process failed: {error.strip().splitlines()[-1:]}")
            ok, value = pickle.loads(payload)
            if not ok:
                raise value
            results[index] = value
    return results


def _child() -> None:
    (module, name), job = pickle.loads(sys.stdin.buffer.read())
    function: Any = importlib.import_module(module)
    for part in name.split("."):
        function = getattr(function, part)
    try:
        answer = (True, function(job))
    except Exception as exc:  # sent back to the parent, which raises it
        answer = (False, exc)
    sys.stdout.buffer.write(pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL))


if __name__ == "__main__":
    _child()
