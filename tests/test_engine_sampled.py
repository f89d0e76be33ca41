"""The engine's sampled-data variant shares the continuous engine's rules: one relative divergence rule
(:func:`fopidlab.sim.engine.divergence_bound`)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SB_EQ31, SB_T, SB_TABLE2, SB_TABLE2_THETA, SB_WC

from fopidlab.models.discrete import DiscreteFOPID
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.engine import Loop, SimulationSettings, simulate


def _loop() -> Loop:
    ctrl = DiscreteFOPID(**SB_TABLE2, T=SB_T, wc=SB_WC)  # no clamp, no rounding: a linear loop
    return Loop(TransferFunctionPlant(**SB_EQ31), ctrl)


def test_sampled_divergence_is_relative_to_the_loop_scale():
    """The S&B incubator loop (eq. 31, Table II gains, no MCU limits) is linear: a step of 1e7 gives 1e7
    times the unit response (its output passes 1e6 within the first minutes, which the absolute limit of
    1e6 called "diverged"); a truly unstable loop (gains 50) is still flagged at that amplitude."""
    th = np.array([SB_TABLE2_THETA, [50.0, 50.0, 50.0, 1.0, 1.0]])
    one = simulate(_loop(), th, SimulationSettings(t_final=50000.0, dt=100.0, amplitude=1.0))
    big = simulate(_loop(), th, SimulationSettings(t_final=50000.0, dt=100.0, amplitude=1e7))
    assert list(one.status) == [0, 1]
    assert list(big.status) == [0, 1]
    assert np.max(np.abs(big.y_rec[0])) > 1e6
    np.testing.assert_allclose(big.y_rec[0], 1e7 * one.y_rec[0], rtol=1e-12, atol=1e-12 * 1e7)
    assert big.ise[0] / one.ise[0] == pytest.approx(1e14, rel=1e-12)  # ISE scales with the square


def test_sampled_output_offset_counts_in_the_scale():
    """An output offset is part of the sampled loop's absolute output: the loop at rest at y0 = 5e6 with
    the reference there too is a normal result (|y| ~ 5e6 > the absolute 1e6 from the first sample)."""
    s = SimulationSettings(t_final=50000.0, dt=100.0, amplitude=5e6 + 1.0, initial_output=5e6)
    out = simulate(_loop(), np.array([SB_TABLE2_THETA]), s)
    assert list(out.status) == [0]
    assert abs(out.y_final[0] - (5e6 + 1.0)) < 1e-3
