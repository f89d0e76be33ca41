"""The engine's effort accumulators (issue 20 item 2): IE, the integrals of u^2 and |u - u_ss|, the total
variation of u and the time in saturation, streamed by the kernel at the full resolution.

References: (1) an independent computation from a full-resolution record (``record_dt = dt``, no sub-steps:
a PI loop has no fast mode) by numpy's trapezoidal rule; (2) closed forms: the IE of a PI loop under a unit
load step at the plant input is -1/ki (Astrom & Hagglund, Advanced PID Control, 2006, sec. 4.4: at steady
state u = ki * integral(e) must cancel the load), and a P loop on 1/(s + 1), whose error is
e(t) = c + b exp(-a t) with a = 1 + kp, c = 1/a, b = kp/a (first-order algebra; with a saturation at L first,
the plant input is L until kp e(t) = L, at t* = -ln(1 - (kp - L)/(kp L)))."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fopidlab.models.controllers import FOPID, PID
from fopidlab.models.discrete import DiscreteFOPID
from fopidlab.models.nonlinearities import Backlash, Saturation
from fopidlab.models.plants import DcMotorPlant, TransferFunctionPlant
from fopidlab.sim.engine import (
    EarlyStop,
    Excitation,
    Loop,
    Signal,
    SimulationSettings,
    simulate,
)

DT = 1e-3


def _trapz(x: np.ndarray, dt: float) -> np.ndarray:
    return dt * (np.sum(x, axis=-1) - 0.5 * (x[..., 0] + x[..., -1]))


def test_effort_matches_the_full_resolution_record():
    """A PI loop with a saturation and a load step at t = 2 s (not an event: no sub-steps anywhere): every
    accumulator equals the trapezoidal rule on the record at dt (the total variation: the jump from rest at
    t = 0, then the record's differences)."""
    plant = TransferFunctionPlant(num=[1.0], den=[1.0, 1.0], delay=0.05)
    loop = Loop(plant, PID(), [Saturation(lower=-1.0, upper=1.0)])
    th = np.array([[3.0, 2.0, 0.0], [0.8, 1.1, 0.0], [6.0, 0.5, 0.0]])
    exc = Excitation(r=Signal.step(1.0), d_u=Signal.step(0.3, at=2.0))
    out = simulate(loop, th, SimulationSettings(t_final=6.0, dt=DT, record_dt=DT), excitation=exc)
    assert out.u_rec is not None and out.v_rec is not None
    e = 1.0 - out.y_rec
    u, v = out.u_rec, out.v_rec
    np.testing.assert_allclose(out.ise, _trapz(e * e, DT), rtol=1e-12)  # the oracle reads the record right
    np.testing.assert_allclose(out.u_ss, 1.0 / 1.0 - 0.3)  # r / G(0) - d_u
    np.testing.assert_allclose(out.ie, _trapz(e, DT), rtol=1e-11)
    np.testing.assert_allclose(out.isu, _trapz(u * u, DT), rtol=1e-11)
    np.testing.assert_allclose(out.iau, _trapz(np.abs(u - 0.7), DT), rtol=1e-11)
    tv = np.abs(u[:, 0]) + np.sum(np.abs(np.diff(u, axis=1)), axis=1)
    np.testing.assert_allclose(out.tvu, tv, rtol=1e-11)
    clipped = (u != v).astype(float)
    np.testing.assert_allclose(out.sat_time, _trapz(clipped, DT), rtol=1e-11, atol=1e-15)
    assert np.all(out.sat_time > 0.1) and np.all(out.sat_time < 6.0)  # each winds up past the limit a while


@pytest.mark.parametrize(
    "plant",
    [
        TransferFunctionPlant(num=[1.0], den=[1.0, 1.0], delay=0.2),
        TransferFunctionPlant(num=[1.0], den=[1.0, 1.0, 0.0], delay=0.1),
    ],
)
def test_ie_of_a_load_step_is_minus_one_over_ki(plant):
    """Unit load step at the plant input, r = 0: IE = -1/ki for any stable PI loop (a lag with dead time;
    an integrating 1/(s (s + 1)), whose u_ss is -d_u; both gain pairs stable with slowest poles near -0.2)."""
    ki = np.array([0.4, 0.25]) if plant.den[-1] != 0.0 else np.array([0.2, 0.5])
    kp = np.array([0.5, 0.3]) if plant.den[-1] != 0.0 else np.array([1.0, 2.0])
    th = np.column_stack([kp, ki, np.zeros(2)])
    exc = Excitation(d_u=Signal.step(1.0))
    out = simulate(Loop(plant, PID()), th, SimulationSettings(t_final=120.0, dt=0.01), excitation=exc)
    assert list(out.status) == [0, 0]
    np.testing.assert_allclose(out.ie, -1.0 / ki, rtol=1e-6)
    np.testing.assert_allclose(out.u_ss, -1.0)  # finite DC gain: 0 / G(0) - 1; integrator: -d_u


def test_p_loop_closed_forms():
    """P control of 1/(s + 1), unit step: IE, the integral of u^2 and the total variation against the closed
    form; with a saturation at L = 2 (kp = 4) the clipping lasts t* = -ln(0.75). Without a dead time the
    engine holds the latest plant input over a step (first-order, see the engine's docstring): at dt = 1e-4
    the integrals are within 6e-5 (relative) of the closed form, first order in dt (1.8e-4 at dt = 1e-3)."""
    kp, T, dt = 4.0, 8.0, 1e-4
    plant = TransferFunctionPlant(num=[1.0], den=[1.0, 1.0])
    out = simulate(Loop(plant, PID()), np.array([[kp, 0.0, 0.0]]), SimulationSettings(t_final=T, dt=dt))
    a = 1.0 + kp
    c, b = 1.0 / a, kp / a
    ie = c * T + b * (1 - math.exp(-a * T)) / a
    isu = kp**2 * (
        c * c * T + 2 * c * b * (1 - math.exp(-a * T)) / a + b * b * (1 - math.exp(-2 * a * T)) / (2 * a)
    )
    tv = kp + (kp * (b + c) - kp * (c + b * math.exp(-a * T)))  # the jump to kp, then monotone down
    assert out.ie[0] == pytest.approx(ie, rel=2e-4)
    assert out.isu[0] == pytest.approx(isu, rel=2e-4)
    assert out.tvu[0] == pytest.approx(tv, rel=2e-4)
    assert out.sat_time[0] == 0.0
    sat = simulate(
        Loop(plant, PID(), [Saturation(lower=-2.0, upper=2.0)]), np.array([[kp, 0.0, 0.0]]),
        SimulationSettings(t_final=2.0, dt=dt),
    )  # fmt: skip
    assert sat.sat_time[0] == pytest.approx(-math.log(0.75), abs=2 * dt)


def test_effort_on_every_path():
    """Per-candidate plants (u_ss per plant), groups of different sub-stepping levels (merged), early stop
    (partial, finite) and an event (a reference jump: both limits) give finite accumulators; the record
    check with a reference staircase at dt holds across the jumps (TV counts each jump once)."""
    plants = [
        DcMotorPlant(),
        TransferFunctionPlant(num=[2.0], den=[1.0, 1.0]),
        TransferFunctionPlant(num=[0.5], den=[3.0, 1.0]),
    ]
    th = np.array([[1.0, 0.5, 0.0], [1.0, 0.5, 0.0], [2.0, 1.0, 0.0]])
    out = simulate(Loop(DcMotorPlant(), PID()), th, SimulationSettings(t_final=2.0), plants=plants)
    np.testing.assert_allclose(out.u_ss, [0.0, 0.5, 2.0])
    fop = Loop(DcMotorPlant(), FOPID(N_F=1000.0), [Backlash(H=0.05)])
    thf = np.array([[20.0, 5.0, 1.0, 0.9, 0.5], [5.0, 1.0, 0.0, 0.5, 0.5], [30.0, 30.0, 30.0, 0.5, 0.9]])
    o = simulate(fop, thf, SimulationSettings(t_final=2.0))
    stop = simulate(
        fop, thf, SimulationSettings(t_final=2.0), early_stop=EarlyStop((0, 1, 0, 0), o.iae * 0.5)
    )
    for res in (out, o, stop):
        for name in ("ie", "isu", "iau", "tvu", "sat_time"):
            assert np.all(np.isfinite(getattr(res, name))), name
    assert np.all(stop.isu <= o.isu) and np.all(stop.tvu <= o.tvu)
    # a reference staircase: events at 1 s and 2 s (the derivative-free loop needs no sub-steps)
    loop = Loop(TransferFunctionPlant(num=[1.0], den=[1.0, 1.0]), PID())
    exc = Excitation(r=Signal.staircase(np.array([0.0, 1.0, 2.0]), np.array([1.0, -0.5, 2.0])))
    rec = simulate(
        loop, np.array([[2.0, 1.0, 0.0]]), SimulationSettings(t_final=3.0, record_dt=DT), excitation=exc
    )
    assert rec.u_rec is not None and rec.r_rec is not None
    e = rec.r_rec - rec.y_rec[0]
    u = rec.u_rec[0]
    # the record holds the right limits at a jump; the left limits are the continuous signal's, the trapezoid
    # of both sides equals the trapezoid of the right-limit record plus the jump's half-step correction
    k1, k2 = 1000, 2000
    u_left = {k: u[k] - 2.0 * (rec.r_rec[k] - rec.r_rec[k - 1]) for k in (k1, k2)}  # kp * (jump of r)
    e_left = {k: e[k] - (rec.r_rec[k] - rec.r_rec[k - 1]) for k in (k1, k2)}
    tv = abs(u[0]) + np.sum(np.abs(np.diff(u)))
    tv += sum(abs(u[k] - u_left[k]) + abs(u_left[k] - u[k - 1]) - abs(u[k] - u[k - 1]) for k in (k1, k2))
    assert rec.tvu[0] == pytest.approx(tv, rel=1e-11)
    ie = _trapz(e, DT) - sum(0.5 * DT * (e[k] - e_left[k]) for k in (k1, k2))
    assert rec.ie[0] == pytest.approx(ie, rel=1e-10)
    isu = _trapz(u * u, DT) - sum(0.5 * DT * (u[k] ** 2 - u_left[k] ** 2) for k in (k1, k2))
    assert rec.isu[0] == pytest.approx(isu, rel=1e-10)


def test_sampled_outcome_has_effort_fields():
    """The sampled controller's outcome carries the same fields, computed in the one kernel (checked against
    its record in tests/test_engine_sampled.py); u_ss counts the output offset y0 (y = y0 + G u)."""
    loop = Loop(
        TransferFunctionPlant(num=[2.0], den=[1.0, 1.0]),
        DiscreteFOPID(kp=1.0, ki=0.5, kd=0.0, lam=1.0, mu=1.0, T=0.1),
    )
    out = simulate(loop, None, SimulationSettings(t_final=5.0, dt=0.01, amplitude=3.0, initial_output=1.0))
    assert out.u_ss[0] == pytest.approx((3.0 - 1.0) / 2.0)
    for name in ("ie", "isu", "iau", "tvu"):
        assert np.isfinite(getattr(out, name)[0]) and getattr(out, name)[0] != 0.0, name
