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
