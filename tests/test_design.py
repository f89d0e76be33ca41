"""Constrained, composite, robust and multi-objective tuning (issue 20 items 3-5): the pieces, each against an
independent computation done here (no simulation unless said)."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import scipy.optimize

from fopidlab.analysis.batch_margins import BatchLoopGain, batch_margins
from fopidlab.analysis.describing import loop_gain_for
from fopidlab.analysis.margins import loop_margins
from fopidlab.errors import ConfigError
from fopidlab.models.controllers import FOPID, PID
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.tuning.constraints import Bound, parse_constraints
from fopidlab.tuning.costs import CompositeCost, get_cost
from fopidlab.tuning.family import aggregate, members, parse_family
from fopidlab.tuning.optimizers import MULTI_OBJECTIVE, NSGA2, REGISTRY, StoppableCost, get_optimizer
from fopidlab.tuning.optimizers.optimizer import INFEASIBLE, feasibility_key, violation_cutoff
from fopidlab.tuning.pareto import hypervolume, knee, non_dominated


# ----------------------------------------------------------------------------- batched margins
@pytest.mark.parametrize(
    "ctrl, plant",
    [
        (FOPID(N_F=10), TransferFunctionPlant([1.5], [24, 11, 1], delay=2.0)),  # issue 20's process plant
        (PID(N_F=100), TransferFunctionPlant([1.0], [1.0, 1.0], delay=0.5)),  # FOPDT
        (FOPID(N_F=1000), TransferFunctionPlant([2.0], [1.0, 3.0, 0.0], delay=0.1)),  # integrating
    ],
)
def test_batch_margins_match_the_scalar_analysis(ctrl, plant):
    """Ms, Mt, PM, GM of 12 random candidates in one batch = loop_margins (scalar Brent / bounded search on
    the exact loop gain) one loop at a time, on the same band."""
    rng = np.random.default_rng(7)
    n = len(ctrl.param_names)
    lo = np.array([0.1, 0.01, 0.0, 0.5, 0.3][:n])
    hi = np.array([2.0, 0.5, 2.0, 1.3, 1.2][:n])
    th = lo + rng.random((12, n)) * (hi - lo)
    bm = batch_margins(BatchLoopGain(ctrl, th, plant))
    for i in range(th.shape[0]):
        c = dataclasses.replace(ctrl, **dict(zip(ctrl.param_names, th[i], strict=True)))
        s = loop_margins(loop_gain_for(plant, c), bm.w_range, n=bm.n).summary()  # the same grid
        assert bm.Ms[i] == pytest.approx(s["Ms"], rel=1e-7)
        assert bm.Mt[i] == pytest.approx(s["Mt"], rel=1e-7)
        pm = s["phase_margin_deg"] if np.isfinite(s["phase_margin_deg"]) else np.inf
        gm = s["gain_margin"] if np.isfinite(s["gain_margin"]) else np.inf
        assert bm.PM[i] == pytest.approx(pm, rel=1e-7, abs=1e-7)
        assert bm.GM[i] == pytest.approx(gm, rel=1e-7)


def test_batch_margins_per_candidate_plants():
    """A family: each row its own plant (gain and delay differ) = the rows evaluated one plant at a time."""
    ctrl = PID(N_F=100)
    plants = [
        TransferFunctionPlant([k], [1.0, 1.0], delay=L) for k, L in ((0.8, 0.5), (1.2, 1.5), (1.0, 1.0))
    ]
    th = np.array([[0.5, 0.4, 0.1]] * 3)
    together = batch_margins(BatchLoopGain(ctrl, th, plants), (1e-3, 1e2), 4000)
    for i, p in enumerate(plants):
        alone = batch_margins(BatchLoopGain(ctrl, th[i : i + 1], p), (1e-3, 1e2), 4000)
        assert together.Ms[i] == alone.Ms[0] and together.PM[i] == alone.PM[0]


# ----------------------------------------------------------------------------- Deb's rule in the base
def test_feasibility_key_orders_as_debs_rule():
    f = np.array([5.0, 1.0, 1e6, 3.0, 2.0])
    v = np.array([0.0, 0.0, 0.0, 0.5, 0.1])
    k = feasibility_key(f, v)
    # feasible by objective, then infeasible by violation (whatever their objectives)
    assert list(np.argsort(k)) == [1, 0, 2, 4, 3]
    assert np.all(k[3:] >= INFEASIBLE) and np.all(np.isfinite(k))
    assert violation_cutoff(np.array([10.0]))[0] == 0.0
    assert violation_cutoff(feasibility_key(np.array([0.0]), np.array([0.25])))[0] == pytest.approx(0.25)


def _constrained(x: np.ndarray) -> np.ndarray:
    """min x0^2 + x1^2 subject to x0 >= 1: the optimum is (1, 0) with objective 1 (KKT), on the boundary, so
    the search must keep infeasible candidates ranked by violation and feasible ones by objective."""
    return np.column_stack([x[:, 0] ** 2 + x[:, 1] ** 2, np.maximum(1.0 - x[:, 0], 0.0)])


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_every_optimiser_handles_constraints_by_debs_rule(name):
    """Each registered algorithm, unchanged, finds the constrained optimum through the base class's keys."""
    opt = get_optimizer(name, n_agents=20, n_iter=60)
    res = opt.minimize(_constrained, [-2.0, -2.0], [2.0, 2.0], np.random.default_rng(3))
    assert res.feasible and res.best_violation == 0.0 and res.best_x[0] >= 1.0
    assert res.best_objective == pytest.approx(1.0, abs=0.02)
    assert res.best_cost == res.best_objective  # a feasible best: its key is its objective


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_early_stop_stays_exact_with_constraints(name):
    """A cost honouring the cutoffs (any value >= the cutoff where the exact key is >= it: here a value
    just above the cutoff, or the violation alone for a candidate already infeasible) gives the same best,
    history and populations as the exact cost."""

    def lazy(x: np.ndarray, cutoff: np.ndarray) -> np.ndarray:
        exact = _constrained(x)
        key = feasibility_key(exact[:, 0], exact[:, 1])
        past = key >= cutoff
        out = exact.copy()
        obj_level = past & (cutoff < INFEASIBLE) & (exact[:, 1] == 0)
        out[obj_level, 0] = cutoff[obj_level] * (1 + 1e-9) + 1e-12  # a partial integral past the cutoff
        out[past & (exact[:, 1] > 0), 0] = 1e6  # not simulated: penalty and the violation known beforehand
        return out

    opt = get_optimizer(name, n_agents=10, n_iter=20)
    a = opt.minimize(_constrained, [-2.0, -2.0], [2.0, 2.0], np.random.default_rng(11))
    b = opt.minimize(StoppableCost(lazy), [-2.0, -2.0], [2.0, 2.0], np.random.default_rng(11))
    assert np.array_equal(a.best_x, b.best_x) and np.array_equal(a.history, b.history)
    assert a.best_objective == b.best_objective


# ----------------------------------------------------------------------------- constraints and costs
def test_constraint_parsing_names_the_field():
    c = parse_constraints(
        {"Ms": {"max": 1.4}, "PM": {"min": 45}, "overshoot": {"max": 10}, "TV_u": {"max": 3}}
    )
    assert [b.quantity for b in c.frequency] == ["Ms", "PM"]
    assert [b.quantity for b in c.time] == ["overshoot", "TV_u"]
    for bad, field in (
        ({"Mz": {"max": 1}}, "tuning.constraints.Mz"),
        ({"Ms": {"maximum": 1}}, "tuning.constraints.Ms.maximum"),
        ({"Ms": {"min": 2, "max": 1}}, "tuning.constraints.Ms"),
        ({"Ms": {"max": float("nan")}}, "tuning.constraints.Ms.max"),
        ({"frequency_grid": {"points": 5}}, "tuning.constraints.frequency_grid.points"),
    ):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            parse_constraints(bad)


def test_bound_violation_is_relative_and_summed():
    b = Bound("Ms", upper=1.4)
    assert b.violation(np.array([1.3, 1.4, 2.1])) == pytest.approx([0.0, 0.0, 0.5])
    pm = Bound("PM", lower=45.0)
    assert pm.violation(np.array([30.0, 60.0])) == pytest.approx([1 / 3, 0.0])
    assert Bound("overshoot", upper=0.0).violation(np.array([2.0]))[0] == 2.0  # zero bound: absolute


def test_composite_cost_is_the_weighted_sum_and_round_trips_its_label():
    c = CompositeCost({"IAE": 1, "ISE": 2.5e-7, "ITAE": 0.05})
    assert c.name == "IAE+2.5e-07ISE+0.05ITAE"
    assert get_cost(c.name).terms == c.terms
    assert c.integral_weights() == pytest.approx((2.5e-7, 1.0, 0.0, 0.05))

    class Out:  # a two-candidate outcome (the accumulators a cost reads)
        ise, iae, itse, itae = np.array([2.0, 4.0]), np.array([1.0, 3.0]), np.zeros(2), np.array([10.0, 20.0])
        status = np.array([0, 1])

    v = c(Out())
    assert v[0] == pytest.approx(1.0 + 2.5e-7 * 2.0 + 0.05 * 10.0)
    assert v[1] == c.penalty  # diverged: the penalty
    assert CompositeCost({"IAE": 1, "ZLG": 1}).integral_weights() is None  # spec-based term: no early stop
    with pytest.raises(ValueError, match="weight"):
        CompositeCost({"IAE": -1})


# ----------------------------------------------------------------------------- families
def test_cvar_mean_worst_against_sorting_by_hand():
    v = np.array([[1.0, 5.0, 3.0, 2.0, 4.0]])
    assert aggregate(v, "mean")[0] == 3.0
    assert aggregate(v, "worst")[0] == 5.0
    assert aggregate(v, "cvar", 0.6)[0] == pytest.approx((5 + 4) / 2)  # the worst 40 % = 2 members
    assert aggregate(v, "cvar", 0.7)[0] == pytest.approx((5 + 0.5 * 4) / 1.5)  # 1.5 members
    assert aggregate(v, "cvar", 0.0)[0] == pytest.approx(3.0)


def _raw():
    return {"plant": {"type": "transfer_function", "num": [1.5], "den": [24, 11, 1], "delay": 2.0},
            "controller": {"type": "pid"}}  # fmt: skip


def test_family_members_grid_lhs_and_seed():
    spec = parse_family({"parameters": {"plant.delay": [1.0, 3.0], "plant.gain": [0.5, 1.5]}, "points": 3})
    ms = members(_raw(), spec, "s")
    assert len(ms) == 9
    for m in ms:  # the member's plant: gain x 1.5 / (24 s^2 + 11 s + 1), its delay
        num, den = m.loop.plant.transfer_function()
        assert m.loop.plant.delay == m.values["plant.delay"]
        assert num[-1] / den[-1] == pytest.approx(1.5 * m.values["plant.gain"])  # the DC gain
    lhs = parse_family({"parameters": {"plant.delay": [1.0, 3.0]}, "sampling": "lhs", "points": 8})
    d = np.sort([m.values["plant.delay"] for m in members(_raw(), lhs, "s")])
    assert np.array_equal(np.floor((d - 1.0) / 0.25), np.arange(8))  # one sample per stratum
    again = [m.values for m in members(_raw(), lhs, "s")]
    other = [m.values for m in members(_raw(), lhs, "t")]
    assert again == [m.values for m in members(_raw(), lhs, "s")] and again != other  # seeded by the study
    for bad, field in (
        ({"parameters": {"controller.kp": [0, 1]}}, "parameters.controller.kp"),
        ({"parameters": {"plant.delay": [2, 1]}}, "parameters.plant.delay"),
        ({"parameters": {"plant.delay": [1, 2]}, "aggregate": {"cvar": 1.5}}, "aggregate.cvar"),
        ({"parameters": {"plant.delay": [1, 2]}, "sampling": "sobol"}, "sampling"),
    ):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            parse_family(bad)


# ----------------------------------------------------------------------------- Pareto fronts
def test_non_dominated_against_brute_force():
    f = np.random.default_rng(5).random((60, 3))
    mask = non_dominated(f)
    for i, j in itertools.product(range(60), range(60)):
        if mask[i] and i != j:
            assert not (np.all(f[j] <= f[i]) and np.any(f[j] < f[i]))
    for i in np.flatnonzero(~mask):
        assert any(np.all(f[j] <= f[i]) and np.any(f[j] < f[i]) for j in range(60))


def test_hypervolume_exact_cases_and_monte_carlo():
    # 2-D staircase by hand: points (1,3), (2,2), (3,1) below (4,4): 3*1 + 2*1 + 1*1 = 6
    assert hypervolume(np.array([[1.0, 3], [2, 2], [3, 1]]), np.array([4.0, 4])) == pytest.approx(6.0)
    # 3-D: one point = its box; two nested = the outer one
    assert hypervolume(np.array([[0.5, 0.5, 0.5]]), np.ones(3)) == pytest.approx(0.125)
    rng = np.random.default_rng(2)
    f = rng.random((15, 3))
    f = f[non_dominated(f)]
    u = rng.random((200_000, 3)) * 1.1
    mc = np.mean(np.any(np.all(f[None] <= u[:, None], axis=2), axis=1)) * 1.1**3
    assert hypervolume(f, np.full(3, 1.1)) == pytest.approx(mc, abs=4e-3)  # MC std ~ 1.5e-3


def test_nsga2_front_of_a_known_problem():
    """Schaffer's problem f1 = x^2, f2 = (x - 2)^2: the Pareto set is x in [0, 2]; NSGA-II's front lies in
    it, is non-dominated, spread over it, and seeded runs repeat."""

    def schaffer(x: np.ndarray) -> np.ndarray:
        return np.column_stack([x[:, 0] ** 2, (x[:, 0] - 2) ** 2, np.zeros(len(x))])

    opt = get_optimizer("NSGA2", n_agents=20, n_iter=30)
    assert isinstance(opt, NSGA2) and "NSGA2" in MULTI_OBJECTIVE and "NSGA2" not in REGISTRY
    res = opt.minimize(schaffer, [-5.0], [5.0], np.random.default_rng(1))
    x, f = res.extra["front_x"][:, 0], res.extra["front_f"]
    assert np.all((x > -0.05) & (x < 2.05)) and np.all(non_dominated(f))
    assert x.min() < 0.3 and x.max() > 1.7 and len(x) >= 10
    again = opt.minimize(schaffer, [-5.0], [5.0], np.random.default_rng(1))
    assert np.array_equal(again.extra["front_f"], f)
    assert 0 <= knee(f) < len(f)


def test_nyquist_count_against_roots_and_the_critical_gain():
    """Z (closed-loop RHP poles) of the batch = the roots of the characteristic polynomial on rational PID
    loops (stable, open-loop unstable and integrating plants), and on a delayed loop the P-control stability
    limit of e^{-Ls}/(Ts + 1): kp_u = sqrt(1 + (w_u T)^2) with w_u L + atan(w_u T) = pi (Z = 0 below, 2
    above, 4 past the second crossing)."""
    rng = np.random.default_rng(0)
    N = 20.0
    for num, den in (([1.5], [24, 11, 1]), ([1.0, 2.0], [1, 1, -2]), ([2.0], [1, 3, 0])):
        plant = TransferFunctionPlant(num, den, delay=0.0)
        th = np.column_stack([rng.uniform(0, 6, 25), rng.uniform(0, 3, 25), rng.uniform(0, 3, 25)])
        bm = batch_margins(BatchLoopGain(PID(N_F=N), th, plant))
        for i, (kp, ki, kd) in enumerate(th):
            cn = kp * np.array([1, N, 0]) + ki * np.array([0, 1, N]) + kd * N * np.array([1, 0, 0])
            char = np.polyadd(np.polymul([1, N, 0], den), np.polymul(cn, num))
            assert bm.Z[i] == int(np.sum(np.roots(char).real > 0))
    L, T = 1.0, 1.0
    # each phase crossing w_k L + atan(w_k T) = (2k - 1) pi with |L| = kp / sqrt(1 + (w_k T)^2) > 1 is one
    # encirclement of -1 (two RHP poles)
    wk = [scipy.optimize.brentq(lambda w, k=k: w * L + np.arctan(w * T) - (2 * k - 1) * np.pi, 1e-3, 100.0)
          for k in (1, 2, 3)]  # fmt: skip
    ku = np.hypot(1.0, wk[0] * T)
    kps = np.array([0.98 * ku, 1.02 * ku, 6.0 * ku])
    expected = [2 * sum(kp > np.hypot(1.0, w * T) for w in wk) for kp in kps]
    th = np.column_stack([kps, np.zeros(3), np.zeros(3)])
    z = batch_margins(BatchLoopGain(PID(), th, TransferFunctionPlant([1.0], [T, 1.0], delay=L))).Z
    assert list(z) == expected == [0, 2, 4]


def test_effort_costs_read_the_accumulators():
    """IE = |ie|, ISU, IAU, TV_u the accumulators as they are, SAT = sat_time over the horizon from the
    reference change; a diverged candidate costs the penalty; a composite mixes them."""

    class Out:
        ie, isu, iau = np.array([-0.5, 2.0]), np.array([3.0, 4.0]), np.array([1.5, 0.5])
        tvu, sat_time = np.array([7.0, 1.0]), np.array([2.5, 0.0])
        t_rec, t_change, status = np.linspace(0.0, 20.0, 11), 10.0, np.array([0, 0])

    o = Out()
    assert list(get_cost("IE")(o)) == [0.5, 2.0]
    assert list(get_cost("ISU")(o)) == [3.0, 4.0] and list(get_cost("IAU")(o)) == [1.5, 0.5]
    assert list(get_cost("TV_u")(o)) == [7.0, 1.0]
    assert list(get_cost("SAT")(o)) == [0.25, 0.0]  # 2.5 s of the 10 s from the change on
    assert list(get_cost("ISU+0.5TV_u")(o)) == [3.0 + 3.5, 4.0 + 0.5]
    o.status = np.array([0, 1])
    assert get_cost("TV_u")(o)[1] == 1e6
