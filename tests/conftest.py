"""What every part of the suite shares: how pytest-xdist hands out the tests.

`make test` runs on two cores with `--dist loadfile`: each file goes whole to one worker, so
its module fixtures are built once. Session fixtures are built once per worker that needs
them; the folders below share costly ones across their files (a live server with a pipeline
run and a real Label Studio; a calibrated surgery for the CLI; generated calibration cases),
so each goes whole to one worker too, and those fixtures are built once per run.

Under xdist every worker, and every process a test starts, gets its share of the cores for
torch's, OpenCV's and the BLAS's thread pools: two workers each spinning up a pool as wide as
the machine would fight over the same cores (OpenMP's threads busy-wait between regions).
"""

from __future__ import annotations

import os
from typing import Any

import pytest
from xdist.scheduler import LoadFileScheduling

SHARED_SESSION_FIXTURES = ("tests/clients/", "tests/ssts_engine/cli/", "tests/ssts_engine/calibration/")


def work_unit(nodeid: str) -> str:
    """What one worker gets whole: the test's folder if it shares costly session fixtures, else its file."""
    path = nodeid.split("::", 1)[0]
    return next((folder for folder in SHARED_SESSION_FIXTURES if path.startswith(folder)), path)


class _FolderOrFileScheduling(LoadFileScheduling):
    """`--dist loadfile`, with each folder of SHARED_SESSION_FIXTURES one unit, handed out in
    collection order (see pytest_collection_modifyitems) instead of by number of tests: a unit of
    one long test would otherwise go last."""

    def __init__(self, config: pytest.Config, log: Any) -> None:
        config.option.loadscopereorder = False
        super().__init__(config, log)

    def _split_scope(self, nodeid: str) -> str:
        return work_unit(nodeid)


THREAD_POOL_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OPENCV_FOR_THREADS_NUM")


def pytest_configure(config: pytest.Config) -> None:
    """An xdist worker's thread pools: the cores shared out between the workers (before torch,
    OpenCV or numpy is imported, which read these once)."""
    workerinput = getattr(config, "workerinput", None)
    if workerinput is None:
        return
    share = max(1, (os.cpu_count() or 1) // int(workerinput["workercount"]))
    for name in THREAD_POOL_VARIABLES:
        os.environ.setdefault(name, str(share))


@pytest.hookimpl(tryfirst=True)  # before xdist's own, which would pick the plain loadfile
def pytest_xdist_make_scheduler(config: pytest.Config, log: Any) -> LoadFileScheduling | None:
    return _FolderOrFileScheduling(config, log) if config.getvalue("dist") == "loadfile" else None


@pytest.hookimpl(trylast=True)  # after the packages' hooks have marked their slow tests
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist, the units with slow tests are handed out first: a long unit handed
    out last keeps one core busy while the other idles. Items stay in pytest's order within a
    unit. A run without xdist keeps pytest's order, which sets up each database once."""
    if not hasattr(config, "workerinput"):  # only xdist's workers have it; they are what it schedules from
        return
    slow = {work_unit(item.nodeid) for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: (work_unit(item.nodeid) not in slow, work_unit(item.nodeid)))
