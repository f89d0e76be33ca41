"""The sampled controller runs in the one kernel with the continuous engine's rules: one relative divergence
rule (:func:`fopidlab.sim.engine.divergence_bound`), the excitation (reference staircase, load steps), early
stop, per-candidate plants and the effort accumulators.

The excitation's reference is a step-by-step Python loop written here (the exact ZOH step of 1/(s + 1),
x <- e^-T x + (1 - e^-T) (u + d_u), u from the difference equation's weights w . e-history)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SB_EQ31, SB_T, SB_TABLE2, SB_TABLE2_THETA, SB_WC

from fopidlab.models.discrete import DiscreteFOPID
from fopidlab.models.nonlinearities import Saturation
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.engine import (
    STATUS_STOPPED,
    EarlyStop,
    Excitation,
    Loop,
    Signal,
    SimulationSettings,
    simulate,
)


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


LAG = TransferFunctionPlant(num=[1.0], den=[1.0, 1.0])
CTRL = DiscreteFOPID(kp=1.0, ki=0.8, kd=0.05, lam=0.9, mu=0.7, T=0.1, wc=2.0)
THETAS = np.array([[1.0, 0.8, 0.05, 0.9, 0.7], [2.0, 0.5, 0.0, 1.0, 1.0], [0.5, 1.5, 0.1, 0.7, 0.5]])


def _reference(theta, n, r_of_k, du_of_k):
    """y(kT^-) and the held u, k = 0..n, of the sampled PI-like loop on 1/(s + 1)."""
    w = CTRL.coefficients(theta)
    a = np.exp(-CTRL.T)
    x, u, hist, ys, us = 0.0, 0.0, np.zeros(w.size), [], []
    for k in range(n):
        ys.append(x)
        hist = np.concatenate([[r_of_k(k) - x], hist[:-1]])
        u = u + float(w @ hist)
        us.append(u)
        x = a * x + (1.0 - a) * (u + du_of_k(k))
    ys.append(x)
    return np.array(ys), np.array(us)


def test_sampled_excitation_matches_the_step_by_step_loop():
    """A reference staircase (1 at t = 0, -0.5 at t = 1 s) and a load step of 0.5 at t = 2 s."""
    exc = Excitation(
        r=Signal.staircase(np.array([0.0, 1.0]), np.array([1.0, -0.5])), d_u=Signal.step(0.5, at=2.0)
    )
    out = simulate(
        Loop(LAG, CTRL), THETAS, SimulationSettings(t_final=4.0, dt=0.1), excitation=exc, full=True
    )
    assert out.u_rec is not None and out.r_rec is not None
    for i, th in enumerate(THETAS):
        ys, us = _reference(th, 40, lambda k: 1.0 if k < 10 else -0.5, lambda k: 0.5 if k >= 20 else 0.0)
        np.testing.assert_allclose(out.y_rec[i], ys, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.u_rec[i, 1:], us, rtol=1e-12, atol=1e-12)
    assert out.r_rec[5] == 1.0 and out.r_rec[15] == -0.5


def test_sampled_per_candidate_plants_early_stop_and_effort():
    """Per-candidate plants equal one run per plant; early stop freezes the candidates past their bound and
    leaves the others' results unchanged; the effort accumulators equal the record's sums (u held over each
    step: h u^2 per step; the total variation from rest; IE the trapezoid of a continuous output)."""
    plants = [LAG, TransferFunctionPlant(num=[2.0], den=[3.0, 1.0], delay=0.15), LAG]
    loop = Loop(LAG, CTRL, [Saturation(lower=-2.0, upper=2.0)])
    s = SimulationSettings(t_final=6.0, dt=0.02)
    each = simulate(loop, THETAS, s, plants=plants, full=True)
    for i, p in enumerate(plants):
        one = simulate(Loop(p, CTRL, loop.nonlinearities), THETAS[i : i + 1], s, full=True)
        np.testing.assert_allclose(each.y_rec[i], one.y_rec[0], rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(each.ise[i], one.ise[0], rtol=1e-12)
    np.testing.assert_allclose(each.u_ss, [1.0, 0.5, 1.0])  # r / G(0)
    h = 0.02
    assert each.u_rec is not None and each.v_rec is not None
    u = each.u_rec
    np.testing.assert_allclose(each.isu, h * np.sum(u[:, 1:] ** 2, axis=1), rtol=1e-12)
    np.testing.assert_allclose(
        each.iau, h * np.sum(np.abs(u[:, 1:] - each.u_ss[:, None]), axis=1), rtol=1e-12
    )
    tv = np.abs(u[:, 0]) + np.sum(np.abs(np.diff(u, axis=1)), axis=1)
    np.testing.assert_allclose(each.tvu, tv, rtol=1e-12)
    clipped = (each.u_rec[:, 1:] != each.v_rec[:, 1:]).astype(float)
    np.testing.assert_allclose(each.sat_time, h * np.sum(clipped, axis=1), rtol=1e-12, atol=1e-15)
    e = 1.0 - each.y_rec  # strictly proper plants: y continuous, the record's trapezoid is the kernel's
    np.testing.assert_allclose(each.ie, h * (e.sum(axis=1) - 0.5 * (e[:, 0] + e[:, -1])), rtol=1e-11)
    free = simulate(loop, THETAS, s)
    bound = free.iae.copy()
    bound[1] = 0.2 * free.iae[1]
    stop = simulate(loop, THETAS, s, early_stop=EarlyStop((0.0, 1.0, 0.0, 0.0), bound))
    assert list(stop.status) == [0, STATUS_STOPPED, 0]
    assert 0.2 * free.iae[1] < stop.iae[1] < free.iae[1]
    for name in ("ise", "iae", "itae", "isu", "tvu"):
        np.testing.assert_array_equal(getattr(stop, name)[[0, 2]], getattr(free, name)[[0, 2]])
