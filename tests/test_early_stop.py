"""Exact early stopping (fopidlab.tuning.optimizers.optimizer, cutoffs; tuning.runner.population_cost).

The reference is each optimiser run without early stopping: with a :class:`StoppableCost` that returns, above
a candidate's cutoff, a value as uninformative as the contract allows (the cutoff itself: the tie case, or
a value between the cutoff and the exact cost), the result must be the same, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS

from fopidlab.config import load_config
from fopidlab.models.controllers import FOPID, AntiWindup
from fopidlab.models.nonlinearities import Saturation
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.engine import STATUS_STOPPED, EarlyStop, Loop, SimulationSettings, simulate
from fopidlab.sim.excitation import Excitation, Noise, Signal
from fopidlab.studies import tuning_study as tuning
from fopidlab.studies.tuning_study import population_cost, seed_of
from fopidlab.tuning import runner
from fopidlab.tuning.costs import get_cost
from fopidlab.tuning.optimizers import REGISTRY, StoppableCost, get_optimizer
from fopidlab.tuning.optimizers.optimizer import Optimizer, State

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
    many = opt.minimize_many(
        StoppableCost(Lossy("cutoff")), lo, hi, [np.random.default_rng(s) for s in seeds]
    )
    for a, b in zip(exact, many, strict=True):
        _same(a, b)


def test_cutoff_never_below_best_and_default_is_none() -> None:
    """No declared cutoff: +inf (no early stop); a declared cutoff is raised to the best cost."""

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


# ---------------------------------------------------------------------------------------------- the kernel


def _fopid_population(P: int, seed: int):
    cfg = load_config(CONFIGS / "backlash_fopid.yaml")
    rng = np.random.default_rng(seed)
    thetas = rng.random((P, 5)) * np.array([75.0, 75.0, 75.0, 2.0, 2.0])
    return cfg.loop, thetas


@pytest.mark.parametrize("weights", [(1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (1.0, 0.0, 1.0, 0.0)])
def test_kernel_stops_exactly_past_the_bound(weights) -> None:
    """A candidate below its bound is simulated exactly (every output, records included, bit for bit, although
    its lanes were compacted); one stopped early reports a partial cost above its bound and below the exact
    one. Bounds: the median of the exact costs, so that about half stop (at various times) and the blocks
    (P = 70, block 32: 3 blocks of 24) compact several times."""
    loop, thetas = _fopid_population(70, 5)
    s = SimulationSettings(t_final=4.0)
    full = simulate(loop, thetas, s, block=32)
    w = np.array(weights)
    exact = w @ np.stack([full.ise, full.iae, full.itse, full.itae])
    at = np.full(70, np.median(exact[full.status == 0]))
    at[::7] = np.inf  # some never stop
    out = simulate(loop, thetas, s, block=32, early_stop=EarlyStop(weights, at))
    part = w @ np.stack([out.ise, out.iae, out.itse, out.itae])
    stopped = out.status == STATUS_STOPPED
    assert 10 < stopped.sum() < 60
    live = out.status == 0
    assert np.array_equal(live, (full.status == 0) & ~stopped)
    for name in ("ise", "iae", "itse", "itae", "y_peak", "t_peak", "y_final"):
        np.testing.assert_array_equal(getattr(out, name)[live], getattr(full, name)[live], err_msg=name)
    np.testing.assert_array_equal(out.y_rec[live], full.y_rec[live])
    assert np.all(exact[stopped] >= at[stopped]) and np.all(part[stopped] > at[stopped])
    assert np.all(part[stopped] <= exact[stopped] * (1 + 1e-12))
    # a stopped candidate's values are its own: the same alone as in the population
    i = int(np.flatnonzero(stopped)[0])
    alone = simulate(loop, thetas[i : i + 1], s, early_stop=EarlyStop(weights, at[i : i + 1]))
    assert alone.status[0] == STATUS_STOPPED and alone.ise[0] == out.ise[i] and alone.itae[0] == out.itae[i]


def test_no_early_stop_after_a_later_reference_jump() -> None:
    """A jump of r lowers the running integrals by its trapezoid correction: no stop before the last jump."""
    loop, thetas = _fopid_population(8, 6)
    s = SimulationSettings(t_final=4.0)
    until_jump = simulate(loop, thetas, SimulationSettings(t_final=3.0))  # ISE over [0, 3 s]
    ok = (until_jump.status == 0) & (until_jump.ise < 100.0)  # (one unstable candidate grows past 1e10)
    stop = EarlyStop((1.0, 0.0, 0.0, 0.0), 0.5 * until_jump.ise)  # passed well before 3 s
    one_step = simulate(loop, thetas, s, early_stop=stop)
    assert np.all(one_step.status[ok] == STATUS_STOPPED) and np.all(one_step.ise[ok] < until_jump.ise[ok])
    exc = Excitation(r=Signal.staircase([0.0, 3.0], [1.0, 0.5]))
    jumped = simulate(loop, thetas, s, excitation=exc, early_stop=stop)
    assert np.all(jumped.status[ok] == STATUS_STOPPED) and np.all(jumped.ise[ok] >= until_jump.ise[ok])


def test_early_stop_rejects_negative_weights() -> None:
    with pytest.raises(ValueError, match="nonnegative"):
        EarlyStop((1.0, -1.0, 0.0, 0.0), np.zeros(1))


# ---------------------------------------------------------------------------------------------- the study


@pytest.mark.parametrize("cost_name", ["ISE", "ITAE", "ZLG"])
def test_study_groups_equal_with_and_without_early_stop(cost_name: str) -> None:
    """The tuning study's objective stops candidates early for integral costs only, and every optimiser's
    results (best gains, best cost, convergence) equal those of the full simulations (FOPID, lambda, mu in
    [0, 2], 2 s horizon, 3 repeats of 8 agents x 6 iterations)."""
    cfg = load_config(CONFIGS / "backlash_fopid.yaml")
    s = SimulationSettings(t_final=2.0)
    cost = get_cost(cost_name)
    fn = population_cost(cfg.loop, s, cost, 1.0 if cost_name == "ITAE" else 0.0)
    assert isinstance(fn, StoppableCost) == (cost_name != "ZLG")
    if cost_name == "ZLG":  # not stoppable: both runs below would call the same plain function
        return
    lo, hi = [0.0] * 5, [75.0, 75.0, 75.0, 2.0, 2.0]
    for name in NAMES:
        opt = get_optimizer(name, n_agents=8, n_iter=6)
        rngs = [[np.random.default_rng(seed_of(f"es={name},{r}")) for r in range(3)] for _ in range(2)]
        exact = opt.minimize_many(lambda x: fn(x), lo, hi, rngs[0])
        stopped = opt.minimize_many(fn, lo, hi, rngs[1])
        for a, b in zip(exact, stopped, strict=True):
            _same(a, b)


def test_run_group_passes_the_cutoffs_to_the_simulator(monkeypatch) -> None:
    """The study's group runner keeps the objective stoppable (it maps free to full parameters in between):
    an ISE group's simulations get cutoffs after the first iteration, a ZLG group's never."""
    seen: list[bool] = []

    def spy(*args, **kwargs):
        seen.append(kwargs.get("early_stop") is not None)
        return simulate(*args, **kwargs)

    monkeypatch.setattr(runner, "simulate", spy)  # population_cost looks simulate up there
    groups = tuning.expand_groups(load_config(CONFIGS / "backlash_pid.yaml"), quick=True)
    for cost_name, expect in (("ISE", True), ("ZLG", False)):
        seen.clear()
        g = next(g for g in groups if g.cost == cost_name and g.optimizer == "PSO")
        part = tuning.run_group(g)
        assert all(row["status"] == "ok" for row in part["rows"])
        assert seen and any(seen) == expect


@pytest.mark.parametrize("method", ["back_calculation", "clamping"])
def test_compaction_carries_the_inputs_lanes(method: str) -> None:
    """Early stop compacts a block's lanes; the anti-windup row and the ramp gain of the modes move with their
    candidate. Reference: the same population simulated without early stop (the exact costs), on the
    issue's user loop 2 e^{-0.5 s}/(10 s + 1) + saturation +-1 + FOPID with anti-windup, a ramp on top of the
    step and measurement noise: every live candidate bit-identical, every stopped one above its bound."""
    plant = TransferFunctionPlant(num=[2.0], den=[10.0, 1.0], delay=0.5)
    kb = 1.0 if method == "back_calculation" else None
    loop = Loop(plant, FOPID(anti_windup=AntiWindup(method, kb)), [Saturation(limit=1.0)])
    rng = np.random.default_rng(11)
    thetas = np.column_stack([rng.uniform(1, 8, 60), rng.uniform(0.2, 2, 60), rng.uniform(0, 2, 60),
                              rng.uniform(0.7, 1.2, 60), rng.uniform(0.3, 1.0, 60)])  # fmt: skip
    exc = Excitation(r=Signal.ramp(0.05, at=0.0, initial=1.0), noise=Noise(0.01, 3))
    s = SimulationSettings(t_final=8.0, dt=0.01)
    full = simulate(loop, thetas, s, block=32, excitation=exc)
    at = np.full(60, np.median(full.iae[full.status == 0]))
    out = simulate(loop, thetas, s, block=32, excitation=exc, early_stop=EarlyStop((0.0, 1.0, 0.0, 0.0), at))
    stopped = out.status == STATUS_STOPPED
    live = out.status == 0
    assert 10 < stopped.sum() < 50
    for name in ("ise", "iae", "itse", "itae", "y_peak", "y_final"):
        np.testing.assert_array_equal(getattr(out, name)[live], getattr(full, name)[live], err_msg=name)
    assert np.all(out.iae[stopped] > at[stopped])
    assert np.all(out.iae[stopped] <= full.iae[stopped] * (1 + 1e-12))


def test_a_costs_only_tuning_call_records_two_points_and_keeps_the_costs_bits():
    """tuning/problem.costs_only_settings: a cost that is a sum of the kernel's error integrals runs its
    tuning calls with a two-point record (the 2,001-point one was ~12 % of a P = 300 PID call, unread);
    every accumulator, y_final and status are the same bits as with the full record, with and without early
    stop, on Dakua & Pati's servo loop (backlash, dead time, FOPID with orders across [0, 2]). A spec cost
    (ZLG), a record_dt and a caller whose constraints read the record keep their settings."""
    from fopidlab.models.nonlinearities import Backlash
    from fopidlab.models.plants import DcMotorPlant
    from fopidlab.tuning.problem import costs_only_settings

    loop = Loop(DcMotorPlant(delay=0.01), FOPID(N_F=1000.0), [Backlash(H=0.05)])
    rng = np.random.default_rng(7)
    thetas = np.column_stack([rng.uniform(0, 75, (60, 3)), rng.uniform(0, 2, (60, 2))])
    s = SimulationSettings(t_final=2.0)
    fast = costs_only_settings(s, get_cost("ITAE"))
    assert fast.record_points == 1 and s.record_points == 2000
    full = simulate(loop, thetas, s)
    stop = EarlyStop((0.0, 0.0, 0.0, 1.0), np.full(60, np.median(full.itae)))
    for es in (None, stop):
        a, b = simulate(loop, thetas, s, early_stop=es), simulate(loop, thetas, fast, early_stop=es)
        assert b.y_rec.shape == (60, 2) and a.y_rec.shape[1] > 1000
        for f in ("ise", "iae", "itse", "itae", "y_peak", "t_peak", "y_final", "status", "ie", "isu", "iau",
                  "tvu", "sat_time"):  # fmt: skip
            assert getattr(a, f).tobytes() == getattr(b, f).tobytes(), f
    assert costs_only_settings(s, get_cost("ZLG")) is s
    assert costs_only_settings(s, get_cost("ISE"), record_needed=True) is s
    with_dt = SimulationSettings(t_final=2.0, record_dt=0.01)
    assert costs_only_settings(with_dt, get_cost("ISE")) is with_dt
