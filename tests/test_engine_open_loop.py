"""The open loop is the engine's one kernel with the feedback path open (:func:`simulate_open_loop`).

References: a static plant (y = K v(t - L), no state) gives the record in closed form, for both holds and
whole or fractional dead times; a population of different plants, dead times and chains equals each loop
simulated alone (the kernel's candidates are independent)."""

from __future__ import annotations

import numpy as np
import pytest

from fopidlab.models.nonlinearities import Backlash, Saturation
from fopidlab.models.plants import DcMotorPlant, TransferFunctionPlant
from fopidlab.sim.engine import Loop, simulate_open_loop

DT = 0.01


def _shift(v: np.ndarray, d: int) -> np.ndarray:
    """v[k - d] with zeros before the record."""
    return np.concatenate([np.zeros(d), v[: v.size - d]]) if d else v.copy()


@pytest.mark.parametrize("samples", [0.0, 2.0, 2.37, 0.4])
def test_static_plant_reads_the_delayed_input_exactly(samples):
    """y = 2 v(t_k - L) at the record's right limits. ZOH: the held value, v[k - D] for L = D dt, v[k - D - 1]
    for L = (D + f) dt, f > 0. FOH: the linear interpolation (1 - f) v[k - D] + f v[k - D - 1]. The input
    is zero before the record (a ramp from it to v[0] under the FOH)."""
    rng = np.random.default_rng(5)
    u = rng.uniform(-1.0, 1.0, 200)
    plant = TransferFunctionPlant(num=[2.0], den=[1.0], delay=samples * DT)
    D, f = int(np.floor(samples + 1e-9)), samples - np.floor(samples + 1e-9)
    zoh = simulate_open_loop([Loop(plant)], u, DT, "zoh").y[0]
    foh = simulate_open_loop([Loop(plant)], u, DT, "foh").y[0]
    np.testing.assert_allclose(zoh, 2.0 * _shift(u, D + (1 if f > 1e-9 else 0)), rtol=0, atol=1e-14)
    np.testing.assert_allclose(foh, 2.0 * ((1 - f) * _shift(u, D) + f * _shift(u, D + 1)), rtol=0, atol=1e-14)


def test_population_equals_each_loop_alone():
    """Plants, dead times (whole, fractional, under one step) and chains differing per candidate, in one
    call per chain: each row is the loop simulated on its own."""
    rng = np.random.default_rng(6)
    u = np.repeat(rng.uniform(-2.0, 2.0, 40), 15)
    loops = [
        Loop(DcMotorPlant(delay=0.0137), nonlinearities=[Backlash(H=0.1)]),
        Loop(DcMotorPlant(delay=0.004), nonlinearities=[Backlash(H=0.3)]),
        Loop(
            TransferFunctionPlant(num=[2.0, 1.0], den=[1.0, 1.0], delay=0.02),
            nonlinearities=[Backlash(H=0.2)],
        ),
        Loop(DcMotorPlant(delay=0.0), nonlinearities=[Saturation(limit=0.5)]),
        Loop(TransferFunctionPlant(num=[3.0], den=[0.5, 1.0], delay=0.031)),
    ]
    for hold in ("zoh", "foh"):
        together = simulate_open_loop(loops, u, DT, hold)
        for i, lp in enumerate(loops):
            alone = simulate_open_loop([lp], u, DT, hold)
            np.testing.assert_allclose(together.y[i], alone.y[0], rtol=1e-13, atol=1e-13)
            np.testing.assert_array_equal(together.v[i], alone.v[0])


def test_record_only_runs_equal_the_full_runs_and_name_no_costs():
    """``costs=False`` (the diagnosis' closed-loop replays and friction loops: the record is all they read)
    leaves the record, y_final and the status of a full run bit for bit (PID and FOPID loops with a backlash
    and a saturation, a reference step and an input disturbance, one diverging candidate), and its costs
    are NaN, not stale numbers; early stopping needs the costs and is refused without them."""
    from fopidlab.models.controllers import FOPID, PID
    from fopidlab.sim.engine import EarlyStop, SimulationSettings, simulate
    from fopidlab.sim.excitation import Excitation, Signal

    plant = DcMotorPlant(delay=0.05)
    s = SimulationSettings(t_final=3.0, dt=1e-3, record_dt=1e-2)
    exc = Excitation(r=Signal.from_samples(np.repeat([0.0, 1.0, 0.5], 100), 0.01), d_u=Signal.constant(0.2))
    chain = [Saturation(limit=2.0), Backlash(H=0.02)]
    pid_gains = np.array([[5.0, 1.0, 0.5], [40.0, 30.0, 9.0], [1e5, 1e5, 500.0]])  # the last one diverges
    cases = [
        (Loop(plant, PID(kp=5.0, ki=1.0, kd=0.5), chain[1:]), pid_gains),
        (Loop(plant, FOPID(kp=5.0, ki=1.0, kd=0.5, lam=0.9, mu=0.7), chain), None),
    ]
    for loop, thetas in cases:
        full = simulate(loop, thetas, s, full=True, excitation=exc)
        rec = simulate(loop, thetas, s, full=True, excitation=exc, costs=False)
        for name in ("y_rec", "u_rec", "v_rec", "y_final", "status"):
            assert np.asarray(getattr(rec, name)).tobytes() == np.asarray(getattr(full, name)).tobytes(), name
        assert np.all(np.isnan(rec.ise)) and np.all(np.isnan(rec.tvu)) and np.all(np.isfinite(full.ise[:1]))
    assert list(full.status) == [0]  # (the FOPID's one candidate)
    assert list(simulate(cases[0][0], pid_gains, s, excitation=exc).status) == [0, 0, 1]
    with pytest.raises(ValueError, match="early_stop needs the costs"):
        stop = EarlyStop(weights=(1.0, 0.0, 0.0, 0.0), at=np.ones(3))
        simulate(cases[0][0], cases[0][1], s, costs=False, early_stop=stop)
