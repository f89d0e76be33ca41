"""The batched kernel against converged references (the foundation issue's accuracy requirement).

* Linear loop (no backlash): an independent solver (scipy Radau, rtol 1e-10, dead time by the method of steps,
  controller from fractional.cascade_ss, see tests/reference_solver.py) — costs and step specs agree within
  0.5 % at the default dt = 1e-3 s.
* Backlash loop: the same kernel at dt/10 and at dt = 1e-5 s (dt -> 0) agree within 0.5 %.
* The Fig. 1 loop's limit cycle (Dakua & Pati Table 2, digital simulation: 0.1770, 0.1510 rad/s).
"""

from __future__ import annotations

import numpy as np
import pytest
from reference_solver import reference_step

from fopidlab.models.controllers import FOPID, PID, NoController
from fopidlab.models.nonlinearities import Backlash, Saturation
from fopidlab.models.plants import DcMotorPlant, TransferFunctionPlant
from fopidlab.sim.engine import STATUS_DIVERGED, Loop, SimulationSettings, foh_matrices, simulate
from fopidlab.sim.specs import step_info

PLANT = DcMotorPlant()  # eq. 21, L = 0.01 s
# Controllers of the paper: Table 7 ISE row (PI-D), eq. 58 (PD), eq. 59 (FOPID), Table 10 IAE-1 row.
CASES = [
    ("pid", (75.0, 0.0, 56.228), "measurement"),
    ("pid", (75.0, 0.0, 56.228), "error"),
    ("pid", (72.69, 0.0, 74.997), "measurement"),
    ("fopid", (3.8581, 0.6937, 75.0, 0.0058, 0.9998), "error"),
    ("fopid", (73.68, 75.0, 74.95, 0.0, 1.0), "error"),
    ("fopid", (10.0, 5.0, 20.0, 0.5, 1.5), "error"),  # complex closed-loop modes of the fractional filter
]


def _controller(kind: str, derivative_on: str):
    return PID(derivative_on=derivative_on) if kind == "pid" else FOPID(derivative_on=derivative_on)


def _summaries(t, y):
    e = 1.0 - y
    sp = step_info(t, y)
    return {
        "ISE": np.trapezoid(e**2, t),
        "IAE": np.trapezoid(np.abs(e), t),
        "ITAE": np.trapezoid(t * np.abs(e), t),
        "Tr": sp.rise_time[0],
        "Ts": sp.settling_time[0],
        "Mp": sp.overshoot_pct[0],
        "peak": sp.peak[0],
    }


def _kernel_summaries(loop, theta, dt, t_final):
    out = simulate(loop, np.array([theta]), SimulationSettings(dt=dt, t_final=t_final), full=True)
    s = _summaries(out.t_rec, out.y_rec[0])
    s["ISE_k"], s["IAE_k"], s["ITAE_k"] = out.ise[0], out.iae[0], out.itae[0]
    return s


@pytest.mark.parametrize(("kind", "theta", "derivative_on"), CASES)
def test_linear_loop_matches_converged_reference(kind, theta, derivative_on):
    t_final = 10.0
    t_ref, y_ref = reference_step(PLANT, kind, theta, derivative_on=derivative_on, t_final=t_final)
    ref = _summaries(t_ref, y_ref)
    got = _kernel_summaries(Loop(PLANT, _controller(kind, derivative_on)), theta, 1e-3, t_final)
    for key in ("ISE", "IAE", "ITAE", "Tr", "Ts", "peak"):
        assert got[key] == pytest.approx(ref[key], rel=5e-3), key
    # the kernel's streaming (full-resolution) integrals agree with the record's
    for key in ("ISE", "IAE", "ITAE"):
        assert got[key + "_k"] == pytest.approx(ref[key], rel=5e-3), key
    assert got["Mp"] == pytest.approx(ref["Mp"], abs=0.05)  # overshoot in percentage points


@pytest.mark.parametrize(("kind", "theta", "derivative_on"), CASES[:5])
def test_backlash_loop_converged_at_default_dt(kind, theta, derivative_on):
    loop = Loop(PLANT, _controller(kind, derivative_on), [Backlash(H=0.05, k=1.0)])
    t_final = 10.0
    base = _kernel_summaries(loop, theta, 1e-3, t_final)
    tenth = _kernel_summaries(loop, theta, 1e-4, t_final)
    fine = _kernel_summaries(loop, theta, 1e-5, t_final)
    for key in ("ISE_k", "IAE_k", "ITAE_k", "Tr", "Ts", "peak"):
        assert base[key] == pytest.approx(fine[key], rel=5e-3), key
        assert base[key] == pytest.approx(tenth[key], rel=5e-3), key
    assert base["Mp"] == pytest.approx(fine["Mp"], abs=0.05)


def test_start_substeps_are_needed_and_sufficient():
    """Why the kernel sub-steps the start transient: with a plain first-order hold at 1 ms the
    derivative-on-error kick (kd N_F, decaying in 1 ms) reaches the plant through a two-sample ramp and the
    IAE is off by ~3 % (PID, Table 7 ISE gains) and ~19 % (FOPID eq. 59); with the automatic schedule both
    agree with dt = 1e-5 s to 1e-3."""
    for ctrl, theta in (
        (PID(derivative_on="error"), [75.0, 0.0, 56.228]),
        (FOPID(), [3.8581, 0.6937, 75.0, 0.0058, 0.9998]),
    ):
        loop = Loop(PLANT, ctrl, [Backlash(H=0.05, k=1.0)])
        th = np.array([theta])
        plain = simulate(loop, th, SimulationSettings(dt=1e-3, t_final=10, substeps=1))
        auto = simulate(loop, th, SimulationSettings(dt=1e-3, t_final=10))
        ref = simulate(loop, th, SimulationSettings(dt=1e-5, t_final=10))
        assert auto.iae[0] == pytest.approx(ref.iae[0], rel=1e-3)
        assert abs(plain.iae[0] / ref.iae[0] - 1) > 0.02


def test_table7_ise_row_with_derivative_on_measurement():
    """Dakua & Pati Table 7, ISE row (K_P 75, K_I 0, K_D 56.228): T_R 1.175 s, M_P 11.285 %, with the
    derivative on the measurement (shared/papers/README.md)."""
    loop = Loop(PLANT, PID(derivative_on="measurement"), [Backlash(H=0.05, k=1.0)])
    out = simulate(loop, np.array([[75.0, 0.0, 56.228]]))
    sp = step_info(out.t_rec, out.y_rec, peak=out.y_peak, peak_time=out.t_peak)
    assert sp.rise_time[0] == pytest.approx(1.175, rel=0.02)
    assert sp.overshoot_pct[0] == pytest.approx(11.285, abs=0.3)
    assert sp.settling_time[0] == pytest.approx(3.885, rel=0.02)


def test_fig1_limit_cycle_matches_table2_simulation():
    """Dakua & Pati Table 2, digital simulation: X0 = 0.1770, w0 = 0.1510 rad/s.

    Measured on the error over [1000, 1500] s (the cycle needs ~500 s to settle): frequency from the mean
    period between upward zero crossings, amplitude as the first Fourier harmonic over whole periods (the
    describing function's X)."""
    loop = Loop(PLANT, NoController(), [Backlash(H=0.05, k=1.0)])
    out = simulate(
        loop, None, SimulationSettings(t_final=1500, reference="zero", initial_output=1.0), full=True
    )
    t, e = out.t_rec, out.e_rec[0]
    m = t >= 1000
    t, e = t[m], e[m] - e[m].mean()
    up = np.where((e[:-1] < 0) & (e[1:] >= 0))[0]
    tc = t[up] - e[up] * (t[up + 1] - t[up]) / (e[up + 1] - e[up])
    w0 = 2 * np.pi / np.mean(np.diff(tc))
    whole = (t >= tc[0]) & (t < tc[-1])
    tt, ee = t[whole], e[whole]
    X0 = 2 * np.hypot(np.mean(ee * np.sin(w0 * tt)), np.mean(ee * np.cos(w0 * tt)))
    assert X0 == pytest.approx(0.1770, rel=0.015)
    assert w0 == pytest.approx(0.1510, rel=0.01)


def test_unstable_candidate_is_flagged_not_crashing():
    plant = TransferFunctionPlant(num=[1.0], den=[1.0, 1.0], delay=0.01)
    loop = Loop(plant, PID())  # kp = -5 makes the loop unstable (pole at +4); kp = 5 is stable
    out = simulate(loop, np.array([[-5.0, 0.0, 0.0], [5.0, 0.0, 0.0]]), SimulationSettings(t_final=50))
    assert out.status[0] == STATUS_DIVERGED
    assert out.status[1] == 0
    assert np.all(np.isfinite(out.ise))


def test_population_results_do_not_depend_on_block_or_position():
    rng = np.random.default_rng(7)
    thetas = rng.uniform(0, 1, (37, 5)) * np.array([75, 75, 75, 1, 1])
    loop = Loop(PLANT, FOPID(), [Backlash(H=0.05, k=1.0)])
    s = SimulationSettings(t_final=3.0)
    a = simulate(loop, thetas, s, block=8)
    b = simulate(loop, thetas[::-1], s, block=32)
    np.testing.assert_array_equal(a.ise, b.ise[::-1])
    np.testing.assert_array_equal(a.y_rec, b.y_rec[::-1])


def test_nonlinearity_chain_and_per_candidate_parameters():
    loop = Loop(PLANT, PID(), [Saturation(limit=5.0), Backlash(H=0.05, k=1.0)])
    thetas = np.array([[20.0, 0.0, 5.0]] * 2)
    nl = np.zeros((2, 2, 4))
    nl[0, :, :2] = [-5.0, 5.0]
    nl[1, 0, :2] = [0.05, 1.0]
    nl[1, 1, :2] = [0.25, 1.0]
    out = simulate(loop, thetas, SimulationSettings(t_final=5.0), full=True, nl_params=nl)
    assert np.all(np.abs(out.u_rec[:, 1:]) > 0)
    assert out.ise[0] != out.ise[1]
    # saturation first: |v| <= 5 + H
    assert np.max(np.abs(out.v_rec[0])) <= 5.0 + 1e-12


def test_foh_matrices_scalar_closed_form():
    a, h = -3.0, 0.1
    Phi, G0, G1 = foh_matrices(np.array([[a]]), np.array([[1.0]]), h)
    ez = np.exp(a * h)
    assert Phi[0, 0] == pytest.approx(ez)
    lam = (ez - 1 - a * h) / (a * a * h)
    assert G1[0, 0] == pytest.approx(lam)
    assert G0[0, 0] + G1[0, 0] == pytest.approx((ez - 1) / a)


def test_fractional_delay_interpolates():
    """A dead time that is not a multiple of dt is read with linear interpolation: L = 0.0105 s at dt = 1e-3
    lies between the L = 0.010 and L = 0.011 results."""
    th = np.array([[75.0, 0.0, 56.228]])
    vals = []
    for L in (0.010, 0.0105, 0.011):
        loop = Loop(DcMotorPlant(delay=L), PID(derivative_on="measurement"), [Backlash(H=0.05, k=1.0)])
        vals.append(simulate(loop, th, SimulationSettings(t_final=5)).ise[0])
    assert min(vals[0], vals[2]) < vals[1] < max(vals[0], vals[2])


def test_result_depends_only_on_the_candidate_itself():
    """Candidates whose fastest modes need different start sub-step schedules share a call: each result
    equals the candidate simulated alone (the schedule is the candidate's own, not the population's)."""
    loop = Loop(PLANT, FOPID(), [Backlash(H=0.05, k=1.0)])
    th = np.array(
        [[3.8581, 0.6937, 75.0, 0.0058, 0.9998], [10.0, 5.0, 20.0, 0.5, 0.05], [1.0, 0.0, 0.0, 0.5, 0.5]]
    )
    s = SimulationSettings(t_final=2.0)
    together = simulate(loop, th, s)
    for i in range(len(th)):
        alone = simulate(loop, th[i : i + 1], s)
        assert together.ise[i] == alone.ise[0]
        np.testing.assert_array_equal(together.y_rec[i], alone.y_rec[0])
