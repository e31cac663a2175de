import pytest

from ssts_engine._parallel import run_jobs
from ssts_engine.errors import SstsError


def square(x: int) -> int:
    return x * x


def refuse(x: int) -> int:
    raise SstsError(f"job {x} refused")


def test_results_come_back_in_order_from_child_processes():
    assert run_jobs(square, list(range(7)), workers=2) == [x * x for x in range(7)]
    assert run_jobs(square, [3], workers=2) == [9]


def test_an_error_in_a_child_is_raised_in_the_parent():
    with pytest.raises(SstsError, match="refused"):
        run_jobs(refuse, [1, 2], workers=2)
