"""Tests of fopidlab.tuning.optimizers (ALO, PSO, GWO, WOA, MFO).

Tolerances were set after measuring (numpy PCG64 streams, seeds as below; 30 agents x 100 iterations):

* sphere, D = 3 in [-10, 10]^3, 10 seeds: worst best-cost measured ALO 8.8e-12, PSO 2.7e-12, MFO 3.4e-16,
  WOA 1.1e-20, GWO 1.7e-31 -> every seed must reach < 1e-8.
* sphere, D = 5 in [-10, 10]^5: worst ALO 2.3e-8, MFO 3.9e-8, PSO 4.2e-9, WOA 5.4e-16, GWO 1.3e-20
  -> every seed must reach < 1e-5.
* Rastrigin, D = 3 in [-5.12, 5.12]^3 (local minima at ~0.995 k): medians ALO 0.995, MFO 0.995,
  PSO 0.50, WOA ~0, GWO 0 -> median of 10 seeds < 2.0 and the best seed < 1e-6.
* mealpy 3.0.2 comparison, shifted Rastrigin D = 5 in [-5.12, 5.12]^5, 10 seeds each: see
  ``test_quality_matches_mealpy_rastrigin``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from fopidlab.tuning.optimizers import (
    ALO,
    GWO,
    MFO,
    PSO,
    REGISTRY,
    WOA,
    Optimizer,
    OptimResult,
    get_optimizer,
)

NAMES = ["ALO", "PSO", "GWO", "WOA", "MFO"]
SHIFT5 = np.array([1.3, -2.1, 0.7, 2.9, -0.4])


def sphere(x: np.ndarray) -> np.ndarray:
    return np.sum(x**2, axis=-1)


def rastrigin(x: np.ndarray) -> np.ndarray:
    return 10.0 * x.shape[-1] + np.sum(x**2 - 10.0 * np.cos(2.0 * np.pi * x), axis=-1)


def shifted_sphere(x: np.ndarray) -> np.ndarray:
    return sphere(x - SHIFT5)


def shifted_rastrigin(x: np.ndarray) -> np.ndarray:
    return rastrigin(x - SHIFT5)


def run(name: str, cost, D: int, lim: float, seed: int, **hyper) -> OptimResult:
    opt = get_optimizer(name, **hyper)
    return opt.minimize(cost, -lim * np.ones(D), lim * np.ones(D), np.random.default_rng(seed))


class Recorder:
    """Vectorised cost wrapper recording every call."""

    def __init__(self, fn):
        self.fn = fn
        self.calls: list[np.ndarray] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        assert x.ndim == 2
        self.calls.append(np.array(x, copy=True))
        return self.fn(x)


# ----------------------------------------------------------------------------- registry / API
def test_registry():
    assert set(REGISTRY) == set(NAMES)
    for key, cls in REGISTRY.items():
        assert issubclass(cls, Optimizer)
        assert cls.name == key
        assert cls.doi.startswith("10.")
        assert cls.doi in (cls.__doc__ or "")
        assert "bounds" in (cls.__doc__ or "").lower()
    assert isinstance(get_optimizer("pso"), PSO)
    with pytest.raises(KeyError):
        get_optimizer("DE")


def test_pso_defaults_are_table5():
    h = PSO().hyperparameters()
    assert h["n_agents"] == 30 and h["n_iter"] == 100
    assert (h["w"], h["w_damp"], h["c1"], h["c2"]) == (1.0, 0.99, 1.5, 2.0)


# ----------------------------------------------------------------------------- 1. reproducibility
@pytest.mark.parametrize("name", NAMES)
def test_same_seed_bit_identical_different_seed_differs(name):
    a = run(name, rastrigin, 4, 5.12, seed=7, n_agents=12, n_iter=25)
    np.random.seed(123)  # the global state must play no role
    state = np.random.get_state()
    b = run(name, rastrigin, 4, 5.12, seed=7, n_agents=12, n_iter=25)
    after = np.random.get_state()
    assert state[0] == after[0] and np.array_equal(state[1], after[1]) and state[2:] == after[2:]
    c = run(name, rastrigin, 4, 5.12, seed=8, n_agents=12, n_iter=25)
    assert np.array_equal(a.best_x, b.best_x) and a.best_cost == b.best_cost
    assert np.array_equal(a.history, b.history) and np.array_equal(a.final_x, b.final_x)
    assert not np.array_equal(a.final_x, c.final_x)
    assert not np.array_equal(a.history, c.history)


# ----------------------------------------------------------------------------- 2. convergence
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(("D", "tol"), [(3, 1e-8), (5, 1e-5)])
def test_sphere_convergence(name, D, tol):
    """All 10 seeds reach ``tol`` on the sphere in [-10, 10]^D (measured worst: module docstring)."""
    best = np.array([run(name, sphere, D, 10.0, seed=s).best_cost for s in range(10)])
    assert best.max() < tol, best


@pytest.mark.parametrize("name", NAMES)
def test_rastrigin_convergence(name):
    """Rastrigin D=3, 10 seeds: median best < 2.0 (two local-minimum levels) and best seed < 1e-6."""
    best = np.array([run(name, rastrigin, 3, 5.12, seed=s).best_cost for s in range(10)])
    assert np.median(best) < 2.0, best
    assert best.min() < 1e-6, best


# ----------------------------------------------------------------------------- 3. bounds, 4. budget
@pytest.mark.parametrize("name", NAMES)
def test_bounds_budget_history(name):
    # FOPID-like box; the minimiser lies outside it in several coordinates, so agents press on the bounds.
    lower = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    upper = np.array([75.0, 75.0, 75.0, 1.0, 2.0])
    centre = np.array([-5.0, 80.0, 30.0, 1.5, 0.5])
    rec = Recorder(lambda x: np.sum(((x - centre) / (upper - lower)) ** 2, axis=1))
    n_agents, n_iter = 17, 100
    opt = get_optimizer(name, n_agents=n_agents, n_iter=n_iter)
    res = opt.minimize(rec, lower, upper, np.random.default_rng(3))

    allx = np.concatenate(rec.calls)
    assert np.all(allx >= lower) and np.all(allx <= upper)
    # budget: one vectorised call per iteration (plus the initial population), P rows each
    assert len(rec.calls) == n_iter + 1
    assert all(c.shape == (n_agents, 5) for c in rec.calls)
    assert res.n_evals == allx.shape[0] == opt.budget == n_agents * (n_iter + 1)
    # history: best-so-far, non-increasing, length n_iter + 1, consistent with the recorded calls
    assert res.history.shape == (n_iter + 1,)
    assert np.all(np.diff(res.history) <= 0)
    per_call_best = np.minimum.accumulate([rec.fn(c).min() for c in rec.calls])
    np.testing.assert_array_equal(res.history, per_call_best)
    assert res.best_cost == res.history[-1]
    assert any(np.array_equal(res.best_x, row) for row in allx)
    assert rec.fn(res.best_x[None])[0] == res.best_cost
    # the constrained optimum is the projection of the centre on the box (measured worst over 5 seeds:
    # 4.4 % of the box width, WOA; tolerance 10 %)
    err = np.abs(res.best_x - np.clip(centre, lower, upper)) / (upper - lower)
    assert err.max() < 0.1, res.best_x
    assert res.final_x.shape == (n_agents, 5) and res.final_cost.shape == (n_agents,)
    assert res.algorithm == name and res.hyper["n_agents"] == n_agents


# ----------------------------------------------------------------------------- 5. mealpy oracle
def _mealpy_model(name: str, epoch: int = 100):
    mealpy = pytest.importorskip("mealpy")
    module = getattr(mealpy, name)
    return getattr(module, f"Original{name}")(epoch=epoch, pop_size=30)


#: mealpy's best fitnesses on the comparisons below, recorded with the mealpy of ``version`` (its runs are
#: deterministic given the seed): mealpy's ALO costs O(epoch^2) a run, and the nine oracles of ``make test``
#: were ~10 s of its CPU, ~3/4 of this file's. ``make test`` reads them where the installed mealpy is that
#: version and recomputes one cheap case live (:func:`test_recorded_mealpy_oracle_is_live`); ``-m slow``
#: recomputes them all; ``python tests/test_optimizers.py --record`` rewrites the file
MEALPY_RECORD = Path(__file__).with_name("mealpy_oracle.json")


def _oracle_key(name: str, fn, lim: float, seeds, epoch: int) -> str:
    return f"{name}|{fn.__name__}|{lim!r}|{epoch}|{','.join(str(int(s)) for s in seeds)}"


def _recorded() -> dict:
    mealpy = pytest.importorskip("mealpy")
    if not MEALPY_RECORD.is_file():
        return {}
    rec = json.loads(MEALPY_RECORD.read_text())
    return rec["best"] if rec.get("mealpy") == mealpy.__version__ else {}


def _mealpy_best(name: str, fn, lim: float, seeds, epoch: int = 100, live: bool = False) -> np.ndarray:
    """mealpy's best fitness per seed: recorded (:data:`MEALPY_RECORD`) unless ``live`` or not recorded."""
    hit = None if live else _recorded().get(_oracle_key(name, fn, lim, seeds, epoch))
    if hit is not None:
        return np.array(hit)
    return _mealpy_live(name, fn, lim, seeds, epoch)


def _mealpy_live(name: str, fn, lim: float, seeds, epoch: int) -> np.ndarray:
    from mealpy import FloatVar

    out = []
    for s in seeds:
        problem = {
            "bounds": FloatVar(lb=(-lim,) * 5, ub=(lim,) * 5),
            "obj_func": lambda x: float(fn(np.asarray(x)[None])[0]),
            "minmax": "min",
            "log_to": None,
        }
        out.append(_mealpy_model(name, epoch).solve(problem, seed=int(s)).target.fitness)
    return np.array(out)


# PSO is compared with mealpy's own hyperparameters (w = 0.4 constant, c1 = c2 = 2.05, |v| <= 0.5 (ub - lb)),
# so that the comparison is of implementations, not of settings.
MEALPY_MATCHED = {"PSO": {"w": 0.4, "w_damp": 1.0, "c1": 2.05, "c2": 2.05, "v_max_frac": 0.5}}


@pytest.mark.parametrize("n_iter", [50, pytest.param(100, marks=pytest.mark.slow)])
@pytest.mark.parametrize("name", NAMES)
def test_quality_matches_mealpy_rastrigin(name, n_iter):
    """Shifted Rastrigin D=5 in [-5.12, 5.12]^5, 30 agents x n_iter, 10 seeds each; ours vs mealpy
    ``Original*`` with epoch = n_iter.

    Criterion (each algorithm): a one-sided Mann-Whitney U test of "ours is stochastically worse" does not
    reject at 1 %, the median of ours is at most 3x mealpy's, and ours beats random search with the same
    budget (30 (n_iter + 1) points; median 20.6 at 100, 24.3 at 50).

    * n_iter = 100 (``-m slow``): measured medians (ours / mealpy) ALO 5.47/7.46, PSO 2.06/3.07, GWO
      3.66/5.48, WOA 11.7/21.2, MFO 1.99/5.98; smallest p = 0.69. Over three further seed sets of 10 the
      largest median ratio was 2.0 and the smallest p 0.013.
    * n_iter = 50 (``make test``; mealpy's ALO costs O(epoch^2) per run, 4x less): medians ALO 6.47/12.9,
      PSO 4.83/4.01, GWO 4.18/4.69, WOA 14.4/19.5, MFO 3.98/9.62; smallest p = 0.31. Over three further
      seed sets of 10 (mealpy seeds 10-39, ours 1010-1039) the largest median ratio was 1.72 (WOA) and the
      smallest p 0.038 (WOA).
    """
    from scipy.stats import mannwhitneyu

    lim = 5.12
    hyper = dict(MEALPY_MATCHED.get(name, {}), n_iter=n_iter)
    ours = np.array(
        [run(name, shifted_rastrigin, 5, lim, seed=1000 + s, **hyper).best_cost for s in range(10)]
    )
    theirs = _mealpy_best(name, shifted_rastrigin, lim, range(10), epoch=n_iter)
    p = mannwhitneyu(ours, theirs, alternative="greater").pvalue
    assert p > 0.01, (ours, theirs, p)
    assert np.median(ours) <= 3.0 * np.median(theirs), (ours, theirs)
    budget = 30 * (n_iter + 1)
    rs = np.array(
        [shifted_rastrigin(np.random.default_rng(s).uniform(-lim, lim, (budget, 5))).min() for s in range(10)]
    )
    assert np.median(ours) < np.median(rs), (ours, rs)


@pytest.mark.parametrize("n_iter", [70, pytest.param(100, marks=pytest.mark.slow)])
@pytest.mark.parametrize("name", ["ALO", "GWO", "WOA", "MFO"])
def test_quality_matches_mealpy_shifted_sphere(name, n_iter):
    """Shifted sphere D=5 in [-10, 10]^5, 30 agents x n_iter (mealpy: epoch = n_iter), 10 seeds: median of
    ours within 1.5 decades of mealpy's (or better).

    Measured log10(median ours / median mealpy) at n_iter = 100 (``-m slow``): ALO +0.00, GWO +0.15, WOA
    +0.81, MFO -6.6 (mealpy's MFO spirals surplus moths around the best flame and is greedy); at 70 (``make
    test``, mealpy's ALO half the cost): over four seed sets of 10 (mealpy 0-39, ours 1000-1039) ALO -0.67 ..
    +0.20, GWO +0.14 .. +0.40, WOA -0.36 .. +0.35, MFO -4.4 .. -3.0 (at 50 ALO reached +2.04: too short).
    Catches e.g. a WOA that draws the random whale per agent instead of per coordinate (+2.1). PSO is not
    compared on the sphere: mealpy's greedy position replacement speeds unimodal convergence by ~5 decades
    (1e-16 vs 1e-11 with equal settings), a property of mealpy's variant, not of PSO.
    """
    lim = 10.0
    ours = np.array(
        [run(name, shifted_sphere, 5, lim, seed=1000 + s, n_iter=n_iter).best_cost for s in range(10)]
    )
    theirs = _mealpy_best(name, shifted_sphere, lim, range(10), epoch=n_iter)
    assert np.log10(np.median(ours) / np.median(theirs)) < 1.5, (ours, theirs)


#: the oracles ``make test`` reads from :data:`MEALPY_RECORD`: (name, function, box half-width, epoch)
ORACLE_CASES = [*((n, shifted_rastrigin, 5.12, 50) for n in NAMES)] + [
    (n, shifted_sphere, 10.0, 70) for n in ("ALO", "GWO", "WOA", "MFO")
]


def test_recorded_mealpy_oracle_is_live():
    """The record is what the installed mealpy computes: one of its cases (PSO's, ~0.3 s) recomputed live
    equals it (to rounding: the record is JSON). A mealpy of another version reads no record at all."""
    if not _recorded():
        pytest.skip("no mealpy record for the installed mealpy version: every oracle runs live")
    name, fn, lim, epoch = ORACLE_CASES[1]
    assert name == "PSO"
    np.testing.assert_allclose(
        _mealpy_best(name, fn, lim, range(10), epoch),
        _mealpy_best(name, fn, lim, range(10), epoch, live=True),
        rtol=1e-12,
        atol=1e-300,
    )


@pytest.mark.slow
def test_recorded_mealpy_oracle_is_current():
    """Every recorded oracle recomputed live (the ~10 s ``make test`` saves)."""
    if not _recorded():
        pytest.skip("no mealpy record for the installed mealpy version")
    for name, fn, lim, epoch in ORACLE_CASES:
        np.testing.assert_allclose(
            _mealpy_best(name, fn, lim, range(10), epoch),
            _mealpy_best(name, fn, lim, range(10), epoch, live=True),
            rtol=1e-12,
            atol=1e-300,
            err_msg=name,
        )


def record_mealpy_oracle() -> None:
    """Rewrite :data:`MEALPY_RECORD` with the installed mealpy's results on :data:`ORACLE_CASES`."""
    import mealpy

    best = {
        _oracle_key(n, fn, lim, range(10), ep): _mealpy_live(n, fn, lim, range(10), ep).tolist()
        for n, fn, lim, ep in ORACLE_CASES
    }
    doc = {"mealpy": mealpy.__version__, "numpy": np.__version__, "seeds": "0-9", "best": best}
    MEALPY_RECORD.write_text(json.dumps(doc, indent=1) + "\n")


# ----------------------------------------------------------------------------- 6. validation
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(
    ("kwargs", "exc"),
    [
        ({"n_agents": 1}, ValueError),
        ({"n_agents": 0}, ValueError),
        ({"n_agents": 2.5}, TypeError),
        ({"n_agents": True}, TypeError),
        ({"n_iter": 0}, ValueError),
        ({"n_iter": "100"}, TypeError),
        ({"bogus": 1.0}, TypeError),
    ],
)
def test_invalid_common_hyper(name, kwargs, exc):
    with pytest.raises(exc):
        get_optimizer(name, **kwargs)


@pytest.mark.parametrize(
    ("cls", "kwargs", "exc"),
    [
        (PSO, {"w": -0.1}, ValueError),
        (PSO, {"w": float("nan")}, ValueError),
        (PSO, {"w_damp": 0.0}, ValueError),
        (PSO, {"w_damp": 1.01}, ValueError),
        (PSO, {"c1": -1.0}, ValueError),
        (PSO, {"c2": "2"}, TypeError),
        (PSO, {"v_max_frac": 0.0}, ValueError),
        (WOA, {"b": 0.0}, ValueError),
        (WOA, {"p_spiral": 1.5}, ValueError),
        (MFO, {"b": -1.0}, ValueError),
        (GWO, {"n_agents": 2}, ValueError),
        (GWO, {"w": 1.0}, TypeError),
        (ALO, {"c1": 1.0}, TypeError),
    ],
)
def test_invalid_algorithm_hyper(cls, kwargs, exc):
    with pytest.raises(exc):
        cls(**kwargs)


def test_invalid_minimize_arguments():
    opt = GWO(n_agents=5, n_iter=2)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError):
        opt.minimize(sphere, [0.0, 1.0], [1.0, 1.0], rng)  # lower == upper
    with pytest.raises(ValueError):
        opt.minimize(sphere, [0.0, np.inf], [1.0, 2.0], rng)
    with pytest.raises(TypeError):
        opt.minimize(sphere, [0.0], [1.0], 0)  # not a Generator
    with pytest.raises(ValueError, match="non-finite"):
        opt.minimize(lambda x: np.full(len(x), np.nan), [0.0], [1.0], rng)
    with pytest.raises(ValueError, match="shape"):
        opt.minimize(lambda x: np.zeros((len(x), 3)), [0.0], [1.0], rng)


# ----------------------------------------------------------------------------- algorithm details
def test_alo_ratio_schedule_and_walk():
    T = 100
    assert ALO.ratio(10, T) == 1.0
    assert ALO.ratio(11, T) == pytest.approx(100 * 0.11)
    assert ALO.ratio(51, T) == pytest.approx(1e3 * 0.51)
    assert ALO.ratio(76, T) == pytest.approx(1e4 * 0.76)
    assert ALO.ratio(91, T) == pytest.approx(1e5 * 0.91)
    assert ALO.ratio(100, T) == pytest.approx(1e6)
    rng = np.random.default_rng(1)
    lo, hi = np.array([-10.0, 0.0]), np.array([10.0, 75.0])
    centres = np.array([[1.0, 20.0], [-3.0, 60.0]])
    for t in (1, 30, 60, 100):
        I = ALO.ratio(t, T)
        w = ALO.random_walk(np.repeat(centres, 500, axis=0), t, T, lo, hi, rng)
        span = np.maximum(np.abs(lo), np.abs(hi)) / I
        assert np.all(np.abs(w - np.repeat(centres, 500, axis=0)) <= span + 1e-12)
    # roulette: proportional to 1/f for positive costs, defined for non-positive ones
    f = np.array([1.0, 2.0, 4.0])
    idx = ALO.roulette(f, 70000, np.random.default_rng(2))
    np.testing.assert_allclose(np.bincount(idx, minlength=3) / idx.size, [4 / 7, 2 / 7, 1 / 7], atol=0.01)
    idx = ALO.roulette(np.array([-1.0, 0.0, 3.0]), 1000, np.random.default_rng(2))
    assert idx.min() >= 0 and idx.max() <= 2
    assert np.all(ALO.roulette(np.zeros(4), 100, np.random.default_rng(2)) < 4)


def test_mfo_flame_number_schedule():
    opt = MFO(n_agents=30, n_iter=100)
    nums = [opt.flame_number(t) for t in range(1, 101)]
    assert nums[0] == 30 and nums[-1] == 1
    assert all(a >= b for a, b in zip(nums, nums[1:], strict=False))


def test_non_positive_costs_work():
    """Shifted costs (negative values) must not break any algorithm (ALO's 1/f roulette in particular)."""
    for name in NAMES:
        res = run(name, lambda x: sphere(x) - 5.0, 3, 10.0, seed=0)
        assert -5.0 <= res.best_cost < -5.0 + 1e-6, (name, res.best_cost)


if __name__ == "__main__" and sys.argv[1:] == ["--record"]:
    record_mealpy_oracle()
