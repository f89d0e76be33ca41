"""The engine's sampled-data variant (a discrete_fopid in the continuous loop) against an independent
step-by-step reference.

Reference: the plant discretized by ``scipy.signal.cont2discrete(..., method="zoh")`` at the controller
period T (exact for the held input), a plain Python loop of S&B eq. 29 with the MCU's limits (quantized
sample y(kT^-), rounding, clamp), and -- for the integral costs -- the exact intra-sample output from
scipy.linalg.expm integrated by Simpson's rule. Plant: S&B eq. 31 (biproper: its output jumps with the held
input).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.signal
from conftest import REPO, SB_EQ31, SB_T, SB_TABLE2_THETA, SB_WC

from fopidlab.config import load_config
from fopidlab.models.discrete import DiscreteFOPID, round_half_away
from fopidlab.models.nonlinearities import Saturation
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.engine import Loop, Outcome, SimulationSettings, record_stride, simulate
from fopidlab.studies.incubator import IncubatorSpec, step_specs
from fopidlab.tuning.costs import JITSE, JRT

# S&B eq. 31 (denominator read as s^2 + 0.0005834 s + 1.282e-8, papers/README.md) and Table II
EQ31, TABLE2, WC, T = SB_EQ31, SB_TABLE2_THETA, SB_WC, SB_T


def _ctrl(**kw) -> DiscreteFOPID:
    base = dict(kp=TABLE2[0], ki=TABLE2[1], kd=TABLE2[2], lam=TABLE2[3], mu=TABLE2[4], T=T, wc=WC)
    return DiscreteFOPID(**{**base, **kw})


def _reference(plant, ctrl, theta, n_T, r, y0):
    """y(kT^-) for k = 0..n_T and the held commands, by cont2discrete + a Python loop."""
    A, B, C, D = plant.state_space()
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, C, D), T, method="zoh")
    w = ctrl.coefficients(theta)
    lo = -np.inf if ctrl.u_min is None else ctrl.u_min
    hi = np.inf if ctrl.u_max is None else ctrl.u_max
    x = np.zeros((A.shape[0], 1))
    u, hist, ys, us = 0.0, np.zeros(w.size), [], []
    for _ in range(n_T):
        y = y0 + (Cd @ x).item() + Dd.item() * u
        ys.append(y)
        q = y if ctrl.adc_step is None else ctrl.adc_step * np.floor(y / ctrl.adc_step + 0.5)
        hist = np.concatenate([[round_half_away(r - q, ctrl.decimals)], hist[:-1]])
        u = min(max(float(round_half_away(u + w @ hist, ctrl.decimals)), lo), hi)
        us.append(u)
        x = Ad @ x + Bd * u
    ys.append(y0 + (Cd @ x).item() + Dd.item() * u)
    return np.array(ys), np.array(us)


@pytest.mark.parametrize("dt", [100.0, 25.0])
@pytest.mark.parametrize(
    "limits",
    [
        dict(),
        dict(u_min=0.0, u_max=255.0, adc_step=0.1, decimals=6),
        dict(u_min=0.0, u_max=120.0, adc_step=0.5),
    ],
)
def test_samples_match_step_by_step_reference(dt, limits):
    plant = TransferFunctionPlant(**EQ31)
    ctrl = _ctrl(**limits)
    s = SimulationSettings(t_final=20000.0, dt=dt, amplitude=36.1, initial_output=0.0)
    out = simulate(Loop(plant, ctrl), TABLE2[None, :], s, full=True)
    ref_y, ref_u = _reference(plant, ctrl, TABLE2, 200, 36.1, 0.0)
    n_sub = round(T / dt)
    np.testing.assert_allclose(out.y_rec[0, ::n_sub], ref_y, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out.u_rec[0, 1::n_sub], ref_u, rtol=1e-9, atol=1e-9)
    assert out.status[0] == 0 and out.reference == 36.1


def test_initial_output_is_an_offset_and_costs_are_exact_integrals():
    """y = y0 + G u (the plant at rest at the ambient y0); ISE/ITSE against Simpson on the exact
    intra-sample output (expm), 64 sub-intervals per sample."""
    plant = TransferFunctionPlant(**EQ31)
    ctrl = _ctrl(u_min=0.0, u_max=255.0)
    y0, r = 25.0, 36.1
    s = SimulationSettings(t_final=10000.0, dt=10.0, amplitude=r, initial_output=y0)
    out = simulate(Loop(plant, ctrl), TABLE2[None, :], s)
    _, us = _reference(plant, ctrl, TABLE2, 100, r, y0)
    A, B, C, D = plant.state_space()
    taus = np.linspace(0.0, T, 65)
    blocks = [scipy.linalg.expm(np.block([[A * t, B * t], [np.zeros((1, 3))]])) for t in taus]
    x = np.zeros(2)
    ise = itse = 0.0
    for k, u in enumerate(us):
        y = np.array([y0 + C[0] @ (E[:2, :2] @ x + E[:2, 2] * u) + D.item() * u for E in blocks])
        e2 = (r - y) ** 2
        ise += scipy.integrate.simpson(e2, x=taus)
        itse += scipy.integrate.simpson((k * T + taus) * e2, x=taus)
        x = blocks[-1][:2, :2] @ x + blocks[-1][:2, 2] * u
    assert out.y_rec[0, 0] == y0
    assert out.ise[0] == pytest.approx(ise, rel=2e-4)
    assert out.itse[0] == pytest.approx(itse, rel=2e-4)


def test_fractional_dead_time_is_exact():
    """L = 150 s: with h = 100 s (split step, f = 0.5) and h = 50 s (L = 3 h) the samples agree."""
    plant = TransferFunctionPlant(**EQ31, delay=150.0)
    ctrl = _ctrl(u_min=0.0, u_max=255.0)
    a = simulate(Loop(plant, ctrl), TABLE2[None, :], SimulationSettings(2e4, 100.0, amplitude=36.1),
                 full=True)  # fmt: skip
    b = simulate(Loop(plant, ctrl), TABLE2[None, :], SimulationSettings(2e4, 50.0, amplitude=36.1),
                 full=True)  # fmt: skip
    np.testing.assert_allclose(a.y_rec[0], b.y_rec[0, ::2], rtol=1e-9, atol=1e-9)
    no_delay = simulate(Loop(TransferFunctionPlant(**EQ31), ctrl), TABLE2[None, :],
                        SimulationSettings(20000.0, 100.0, amplitude=36.1), full=True)  # fmt: skip
    assert np.abs(a.y_rec[0] - no_delay.y_rec[0]).max() > 0.5  # the delay matters


def test_population_rows_equal_single_runs_and_loop_saturation():
    rng = np.random.default_rng(3)
    th = np.column_stack([rng.uniform(0, 0.1, (9, 3)), rng.uniform(0, 1, (9, 2))])
    loop = Loop(TransferFunctionPlant(**EQ31), _ctrl(decimals=6, adc_step=0.1), [Saturation(0.0, 255.0)])
    s = SimulationSettings(t_final=20000.0, dt=50.0, amplitude=36.1)
    pop = simulate(loop, th, s)
    for i in range(len(th)):
        one = simulate(loop, th[i : i + 1], s)
        np.testing.assert_array_equal(one.y_rec[0], pop.y_rec[i])
        assert one.ise[0] == pop.ise[i]
    full = simulate(loop, th[:1], s, full=True)
    assert full.v_rec.max() <= 255.0 and full.u_rec.max() > 255.0  # the loop's actuator saturates u


def test_costs_read_the_sampled_outcome():
    """J_ITSE (S&B eq. 26) reads y(kT) from the record: with the record at T it is the sampled sum."""
    s = SimulationSettings(t_final=20000.0, dt=10.0, amplitude=36.1, record_points=201)
    out = simulate(Loop(TransferFunctionPlant(**EQ31), _ctrl(u_min=0.0, u_max=255.0)), TABLE2[None, :], s)
    assert np.allclose(np.diff(out.t_rec), 100.0)
    ref_y, _ = _reference(
        TransferFunctionPlant(**EQ31), _ctrl(u_min=0.0, u_max=255.0), TABLE2, 200, 36.1, 0.0
    )
    k = np.arange(201)
    assert JITSE()(out)[0] == pytest.approx(np.sum(k * T * (36.1 - ref_y) ** 2), rel=1e-12)
    assert JITSE(sample_period=T)(out)[0] == pytest.approx(JITSE()(out)[0], rel=1e-12)
    assert np.isfinite(JRT()(out)[0])


def test_divergence_is_flagged():
    """An unstable loop (huge gains, no clamp) is frozen and flagged, its costs finite."""
    th = np.array([TABLE2, [50.0, 50.0, 50.0, 1.0, 1.0]])
    out = simulate(Loop(TransferFunctionPlant(**EQ31), _ctrl()), th, SimulationSettings(50000.0, 100.0))
    assert list(out.status) == [0, 1]
    assert np.all(np.isfinite(out.ise))


def test_record_stride_keeps_sampling_instants():
    assert record_stride(2000, 10, 2001) == 1
    assert record_stride(2000, 10, 500) == 5  # divides n_sub
    assert record_stride(2000, 10, 101) == 20  # a multiple of n_sub
    assert record_stride(2000, 7, 500) == 7


def _fine_step_incubator(loop, theta, s, fine: int):
    """The incubator loop without the engine: the plant's ODE integrated by classical RK4 at T / ``fine``
    (the command is held over each sample, so every RK4 step sees a constant input), S&B eq. 29 with the
    MCU's limits in a Python loop, the costs by the trapezoidal rule on the fine grid (output right limit at
    a sample, left limit before the next), the peak on the fine grid. Returns y(t^-) at every fine step and
    the Outcome fields."""
    ctrl = loop.controller
    A, B, C, D = loop.plant.state_space()
    B, C, Dd = B[:, 0], C[0], float(D.ravel()[0])
    w = ctrl.coefficients(theta)
    r, y0, T = s.amplitude, s.initial_output, ctrl.T
    h = T / fine
    n_T = int(round(s.t_final / T))
    x = np.zeros(A.shape[0])
    u, hist = 0.0, np.zeros(w.size)
    y_minus = [y0]
    acc = np.zeros(4)  # ise, iae, itse, itae
    peak, t_peak = y0, 0.0
    for k in range(n_T):
        q = ctrl.adc_step * np.floor(y_minus[-1] / ctrl.adc_step + 0.5)
        hist = np.concatenate([[round_half_away(r - q, ctrl.decimals)], hist[:-1]])
        u = min(max(float(round_half_away(u + w @ hist, ctrl.decimals)), ctrl.u_min), ctrl.u_max)
        for i in range(fine):
            t0 = k * T + i * h
            ya = y0 + C @ x + Dd * u
            k1 = A @ x + B * u
            k2 = A @ (x + 0.5 * h * k1) + B * u
            k3 = A @ (x + 0.5 * h * k2) + B * u
            k4 = A @ (x + h * k3) + B * u
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            yb = y0 + C @ x + Dd * u
            ea, eb = r - ya, r - yb
            acc += 0.5 * h * np.array([ea**2 + eb**2, abs(ea) + abs(eb), t0 * ea**2 + (t0 + h) * eb**2,
                                       t0 * abs(ea) + (t0 + h) * abs(eb)])  # fmt: skip
            for yy, tt in ((ya, t0), (yb, t0 + h)):
                if yy > peak:
                    peak, t_peak = yy, tt
            y_minus.append(yb)
    return np.array(y_minus), acc, peak, t_peak


def test_incubator_loop_against_fine_step_integration():
    """Accuracy of the sampled-data variant on the whole incubator loop (configs/incubator_table2.yaml: the
    ARX plant of S&B eq. 30 in continuous time, Table II controller, A/D quantizer, six decimals, clamp,
    y0 = 1 degC): every quantity the incubator study reports -- Table I's rise time, settling time,
    overshoot, steady-state error, J_ITSE and J_RT, and the streamed ISE/IAE/ITSE/ITAE, peak, peak time and
    final value -- against the independent RK4 integration at T / 100, within 1e-3 relative. (Measured: the
    specifications, costs, peak and final value agree to < 5e-12; the streamed integrals to < 1e-5, the
    trapezoidal rule at the simulation step of 10 s against the reference's 1 s.)"""
    cfg = load_config(REPO / "configs" / "incubator_table2.yaml")
    loop, s = cfg.loop, cfg.settings
    out = simulate(loop, TABLE2[None, :], s)
    fine = 100
    y_minus, acc, peak, t_peak = _fine_step_incubator(loop, TABLE2, s, fine)
    t_fine = np.arange(y_minus.size) * T / fine
    stride = int(round((out.t_rec[1] - out.t_rec[0]) / (T / fine)))
    ref = Outcome(
        ise=acc[[0]], iae=acc[[1]], itse=acc[[2]], itae=acc[[3]], y_peak=np.array([peak]),
        t_peak=np.array([t_peak]), y_final=y_minus[[-1]], status=np.zeros(1, dtype=np.int8),
        t_rec=t_fine[::stride], y_rec=y_minus[None, ::stride], reference=s.amplitude,
    )  # fmt: skip
    np.testing.assert_allclose(ref.t_rec, out.t_rec, rtol=1e-12)
    spec = IncubatorSpec()
    jitse, jrt = JITSE(sample_period=T), JRT(r=-0.2)
    got, want = {}, {}
    for d, o in ((got, out), (want, ref)):
        sp = step_specs(o, s, spec, jrt)
        d.update(rise=sp.rise_time[0], settling=sp.settling_time[0], overshoot=sp.overshoot_pct[0],
                 ess=sp.steady_state_error[0], jitse=jitse(o)[0], jrt=jrt(o, sp)[0])  # fmt: skip
        d.update({k: getattr(o, k)[0] for k in ("ise", "iae", "itse", "itae", "y_peak", "t_peak", "y_final")})
    for k in want:
        assert got[k] == pytest.approx(want[k], rel=1e-3), (k, got[k], want[k])
    assert 0 < want["overshoot"] < 5 and abs(want["ess"]) > 1e-3  # a real overshoot and error to compare
