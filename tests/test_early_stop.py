"""Exact early stopping (fopidlab.tuning.optimizers.base, cutoffs; fopidlab.studies.tuning.population_cost).

The reference is each optimiser run without early stopping: with a :class:`StoppableCost` that returns, above
a candidate's cutoff, a value as uninformative as the contract allows (the cutoff itself: the tie case, or
a value between the cutoff and the exact cost), the result must be the same, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from fopidlab.tuning.optimizers import REGISTRY, StoppableCost, get_optimizer
from fopidlab.tuning.optimizers.base import Optimizer, State

NAMES = sorted(REGISTRY)
SHIFT = np.array([1.3, -2.1, 0.7])


def rastrigin(x: np.ndarray) -> np.ndarray:
    z = x - SHIFT
    return 10.0 * z.shape[-1] + np.sum(z**2 - 10.0 * np.cos(2.0 * np.pi * z), axis=-1)


class Lossy:
    """A stoppable cost that hides every value at or above the cutoff (``mode`` says how) and counts them."""

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self.hidden = 0
        self.total = 0

    def __call__(self, x: np.ndarray, cutoff: np.ndarray) -> np.ndarray:
        f = rastrigin(x)
        above = f >= cutoff
        self.hidden += int(above.sum())
        self.total += f.size
        if self.mode == "cutoff":
            return np.where(above, cutoff, f)
        return np.where(above, 0.5 * (cutoff + f), f)  # a lower bound of f, at least the cutoff


def _same(a, b) -> None:
    np.testing.assert_array_equal(a.best_x, b.best_x)
    assert a.best_cost == b.best_cost
    np.testing.assert_array_equal(a.history, b.history)
    np.testing.assert_array_equal(a.final_x, b.final_x)
    assert a.n_evals == b.n_evals


@pytest.mark.parametrize("mode", ["cutoff", "between"])
@pytest.mark.parametrize("name", NAMES)
def test_early_stopped_optimiser_equals_exact(name: str, mode: str) -> None:
    opt = get_optimizer(name, n_agents=12, n_iter=40)
    lo, hi = -5.12 * np.ones(3), 5.12 * np.ones(3)
    lossy = Lossy(mode)
    for seed in (1, 2, 3):
        exact = opt.minimize(rastrigin, lo, hi, np.random.default_rng(seed))
        stopped = opt.minimize(StoppableCost(lossy), lo, hi, np.random.default_rng(seed))
        _same(exact, stopped)
        assert np.all(stopped.final_cost <= exact.final_cost)  # the hidden ones are lower bounds
    # the test has teeth: a good part of the evaluations was hidden (every optimiser declares a cutoff)
    assert lossy.hidden > 0.3 * lossy.total, (lossy.hidden, lossy.total)


@pytest.mark.parametrize("name", NAMES)
def test_lockstep_cutoffs_are_per_search(name: str) -> None:
    """minimize_many concatenates the searches' cutoffs in the order of their populations."""
    opt = get_optimizer(name, n_agents=8, n_iter=15)
    lo, hi = -5.12 * np.ones(3), 5.12 * np.ones(3)
    seeds = (11, 12, 13)
    exact = [opt.minimize(rastrigin, lo, hi, np.random.default_rng(s)) for s in seeds]
    many = opt.minimize_many(StoppableCost(Lossy("cutoff")), lo, hi, [np.random.default_rng(s) for s in seeds])
    for a, b in zip(exact, many, strict=True):
        _same(a, b)


def test_cutoff_never_below_best_and_default_is_none() -> None:
    """An algorithm without a cutoff gets +inf (no early stop); a declared cutoff is raised to the best cost."""

    class Lazy(Optimizer):
        name = "LAZY"
        doi = ""

        def step(self, state: State, iteration: int, rng: np.random.Generator) -> np.ndarray:
            return state.x

    class Low(Lazy):
        def cutoff(self, state: State) -> float:
            return -1.0

    st = State(x=np.zeros((3, 1)), cost=np.array([3.0, 2.0, 1.0]), best_x=np.zeros(1), best_cost=1.0,
               lower=np.zeros(1), upper=np.ones(1), n_iter=1)  # fmt: skip
    assert np.all(Lazy(3, 1)._cutoffs(st) == np.inf)
    np.testing.assert_array_equal(Low(3, 1)._cutoffs(st), [1.0, 1.0, 1.0])
