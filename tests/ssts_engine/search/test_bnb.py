import numpy as np
import pytest

from ssts_engine.search import nelder_mead_refine, stochastic_branch_and_bound


def _peaks(x: np.ndarray) -> float:
    # A narrow global peak at (0.6, -0.3, 0.2) beside a broad local one at the origin.
    global_peak = np.exp(-np.sum((x - [0.6, -0.3, 0.2]) ** 2) / 0.05)
    local_peak = 0.7 * np.exp(-np.sum(x**2) / 0.5)
    return float(global_peak + local_peak)


LOWER = np.full(3, -1.0)
UPPER = np.full(3, 1.0)


def test_finds_the_narrow_global_peak():
    found = stochastic_branch_and_bound(_peaks, LOWER, UPPER, 600, np.random.default_rng(0), start=np.zeros(3))
    assert found.value > 0.8
    assert np.allclose(found.x, [0.6, -0.3, 0.2], atol=0.15)


def test_deterministic_for_a_seed_and_different_for_another():
    a = stochastic_branch_and_bound(_peaks, LOWER, UPPER, 100, np.random.default_rng(3))
    b = stochastic_branch_and_bound(_peaks, LOWER, UPPER, 100, np.random.default_rng(3))
    c = stochastic_branch_and_bound(_peaks, LOWER, UPPER, 100, np.random.default_rng(4))
    assert [e.value for e in a.trace] == [e.value for e in b.trace]
    assert [e.value for e in a.trace] != [e.value for e in c.trace]


def test_trace_and_progress():
    seen: list[tuple[int, float]] = []
    found = stochastic_branch_and_bound(
        _peaks, LOWER, UPPER, 50, np.random.default_rng(0), start=np.zeros(3),
        progress=lambda it, best: seen.append((it, best)),
    )
    assert len(found.trace) == 1 + 2 * 50  # the start, then two children per iteration
    assert np.allclose(found.trace[0].x, 0.0)
    assert [it for it, _ in seen] == list(range(1, 51))
    bests = [b for _, b in seen]
    assert bests == sorted(bests) and bests[-1] == found.value
    assert all(np.all(e.x >= LOWER) and np.all(e.x <= UPPER) for e in found.trace)


def test_rejects_an_empty_box():
    with pytest.raises(ValueError, match="upper > lower"):
        stochastic_branch_and_bound(_peaks, UPPER, LOWER, 10, np.random.default_rng(0))


def test_nelder_mead_climbs_to_the_peak_it_starts_near():
    found = nelder_mead_refine(_peaks, np.array([0.5, -0.2, 0.1]), np.full(3, 0.05), LOWER, UPPER, 300)
    assert np.allclose(found.x, [0.6, -0.3, 0.2], atol=0.02)
    assert 0 < found.evaluations <= 310


def test_nelder_mead_stays_in_the_box():
    found = nelder_mead_refine(lambda x: float(x.sum()), np.full(3, 0.9), np.full(3, 0.2), LOWER, UPPER, 200)
    assert np.all(found.x <= UPPER + 1e-12)
    assert found.value == pytest.approx(3.0, abs=1e-3)
