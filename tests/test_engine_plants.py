"""Per-candidate plants run in dead-time order within each block (issue 19 item 3).

The engine orders a block's candidates by their whole-step dead times (``engine._delay_order``) so that the
kernel reads the delayed plant inputs run by run (``kernel_steps._read_runs``) instead of keeping a skewed
copy of the history with a scattered store per lane. The reference of every test here is the engine itself
with that ordering switched off (``_delay_order`` patched to None: the candidates in the caller's order, the
copy's path of ``_read_delayed_each``): every outcome array must be bit-identical (``np.array_equal``), as
the ordering and the run-by-run read change no arithmetic. The populations exercise what differs between the
two paths: a diverging block and an early-stopped one (a zeroed lane, where the run-by-run read hands over to
the copy, ``_runs_to_copy``), plants with their own A (``_plant_each3``) and full records."""

from __future__ import annotations

import numpy as np
import pytest

import fopidlab.sim.engine as engine
from fopidlab.models.controllers import FOPID, PID
from fopidlab.models.nonlinearities import Backlash
from fopidlab.models.plants import DcMotorPlant
from fopidlab.sim.engine import EarlyStop, Loop, Outcome, SimulationSettings, simulate
from fopidlab.sim.kernel_ring import RUN_MIN

FIELDS = ("ise", "iae", "itse", "itae", "y_peak", "t_peak", "y_final", "status", "y_rec", "u_rec", "v_rec",
          "ie", "isu", "iau", "tvu", "sat_time", "u_ss")  # fmt: skip


def _plants(rng: np.random.Generator, P: int, delays: list[float], own_a: bool = False) -> list[DcMotorPlant]:
    base = DcMotorPlant()
    gain = rng.uniform(0.8, 1.2, P)
    delay = rng.choice(delays, P)
    J = rng.choice([0.8, 1.0, 1.25], P) if own_a else np.ones(P)
    rows = zip(gain, delay, J, strict=True)
    return [DcMotorPlant(K_A=base.K_A * g, delay=float(d), J=base.J * j) for g, d, j in rows]


def _both(monkeypatch: pytest.MonkeyPatch, *args, **kw) -> tuple[Outcome, Outcome]:
    ordered = simulate(*args, **kw)
    with monkeypatch.context() as m:
        m.setattr(engine, "_delay_order", lambda *a: None)
        plain = simulate(*args, **kw)
    return ordered, plain


def _assert_same(a: Outcome, b: Outcome) -> None:
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), name


def test_delay_order_sorts_within_blocks_only():
    """Whole-step dead times that repeat: each block (two of 40 here, ``simulate``'s balanced blocks of at
    most 64) sorted stably by dead time, its members unchanged; no order for a shared dead time, fractions
    of a step, or more distinct dead times than one per RUN_MIN lanes."""
    rng = np.random.default_rng(0)
    plants = _plants(rng, 80, [0.008, 0.010, 0.012])
    order = engine._delay_order(plants, 80, 64, 1e-3)
    assert order is not None
    L = np.array([p.delay for p in plants])
    for b0 in (0, 40):
        blk = order[b0 : b0 + 40]
        assert sorted(blk) == list(range(b0, b0 + 40))
        assert np.all(np.diff(L[blk]) >= 0)
        np.testing.assert_array_equal(blk, b0 + np.argsort(L[b0 : b0 + 40], kind="stable"))
    assert engine._delay_order([DcMotorPlant()] * 80, 80, 64, 1e-3) is None
    assert engine._delay_order(_plants(rng, 80, [0.0085, 0.0105]), 80, 64, 1e-3) is None
    many = [DcMotorPlant(delay=0.001 * (5 + i % (40 // RUN_MIN + 1))) for i in range(80)]
    assert engine._delay_order(many, 80, 64, 1e-3) is None


@pytest.mark.parametrize("kind", ["pid", "fopid"])
def test_ordered_blocks_are_bit_identical(monkeypatch: pytest.MonkeyPatch, kind: str):
    """Two blocks of per-candidate DC servos (gain +-20 %, dead times 8, 10, 12 ms: the bench's ``plants``
    case), the PID and the FOPID loop (sub-stepped transient: the run-by-run read at every level), a full
    record."""
    rng = np.random.default_rng(1)
    P = 96
    controller = PID(N_F=1000.0, derivative_on="measurement") if kind == "pid" else FOPID(N_F=1000.0)
    loop = Loop(plant=DcMotorPlant(), controller=controller, nonlinearities=[Backlash(H=0.05, k=1.0)])
    n = 3 if kind == "pid" else 5
    th = rng.uniform(0.0, 75.0, (P, n))
    if kind == "fopid":
        th[:, 3:] = rng.uniform(0.0, 1.0, (P, 2))
    plants = _plants(rng, P, [0.008, 0.010, 0.012])
    assert engine._delay_order(plants, P, 64, 1e-3) is not None
    a, b = _both(monkeypatch, loop, th, SimulationSettings(t_final=1.0), plants=plants, block=64, full=True)
    assert np.all(a.status == 0)
    _assert_same(a, b)


def test_diverging_and_stopped_lanes_keep_their_bits(monkeypatch: pytest.MonkeyPatch):
    """Gains x30 against dead times of 30-80 ms: a third of the candidates diverge (their lanes zeroed at
    the checks, where the block leaves the run-by-run read); then the same population under early stop
    (stopped lanes, their records after the stop included), and plants with their own A (J varied)."""
    rng = np.random.default_rng(2)
    P = 120
    loop = Loop(plant=DcMotorPlant(), controller=PID(N_F=1000.0, derivative_on="measurement"),
                nonlinearities=[Backlash(H=0.05, k=1.0)])  # fmt: skip
    th = rng.uniform(0.0, 75.0, (P, 3)) * 30.0
    plants = _plants(rng, P, [0.03, 0.05, 0.08])
    a, b = _both(monkeypatch, loop, th, SimulationSettings(t_final=4.0), plants=plants, block=64)
    assert 10 < np.sum(a.status == 1) < P - 10
    _assert_same(a, b)
    th2 = rng.uniform(0.0, 75.0, (P, 3))
    own = _plants(rng, P, [0.008, 0.010, 0.012], own_a=True)
    s = SimulationSettings(t_final=1.5)
    at = np.quantile(simulate(loop, th2, s, plants=own).ise, 0.5)  # half of them stop
    stop = EarlyStop(weights=(1.0, 0.0, 0.0, 0.0), at=np.full(P, at))
    a, b = _both(monkeypatch, loop, th2, s, plants=own, block=64, early_stop=stop)
    assert 10 < np.sum(a.status == -1) < P - 10
    _assert_same(a, b)
