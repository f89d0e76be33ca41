"""The batched kernel against converged references (the foundation issue's accuracy requirement).

* Linear loop (no backlash): an independent solver (scipy Radau, rtol 1e-8, dead time by the method of steps,
  controller from fractional.cascade_ss, see tests/reference_solver.py) — costs and step specs agree within
  0.5 % at the default dt = 1e-3 s.
* Backlash loop: the same kernel at dt/10 and at dt = 1e-5 s (dt -> 0) agree within 0.5 %.
* The Fig. 1 loop's limit cycle (Dakua & Pati Table 2, digital simulation: 0.1770, 0.1510 rad/s).
* Sequences (issue 10): a reference staircase, input and output disturbances and the open loop (both holds,
  fractional dead time) against the same Radau reference within 1e-3; a reference step at t = 3 s is the
  step at t = 0 shifted, bit for bit; a measured-like record's backlash is fitted back at the default step.
"""

from __future__ import annotations

import numpy as np
import pytest
from reference_solver import reference_open_loop, reference_response, reference_step

from fopidlab.errors import ConfigError
from fopidlab.models.controllers import FOPID, PID, NoController
from fopidlab.models.discretization import delayed_input_weights
from fopidlab.models.nonlinearities import Backlash, Saturation
from fopidlab.models.plants import DcMotorPlant, TransferFunctionPlant
from fopidlab.sim.engine import (
    STATUS_DIVERGED,
    Excitation,
    Loop,
    Signal,
    SimulationSettings,
    foh_matrices,
    plant_step,
    simulate,
    simulate_loops,
    simulate_open_loop,
)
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


# --------------------------------------------------------------------------------------------------------
# sequences, disturbances, per-candidate plants, open loop (issue 10)
# --------------------------------------------------------------------------------------------------------

STAIRCASE = Signal.staircase([0.0, 3.7, 8.2, 12.0], [1.0, -0.5, 2.0, 0.5])


def _costs_of(t, e, events):
    """ISE, IAE, ITAE of a record by the trapezoidal rule per inter-event interval (the error jumps at an
    event: left limit at an interval's end, right limit at the next one's start)."""
    edges = np.concatenate([[0.0], [x for x in events if 0 < x < t[-1]], [t[-1]]])
    out = np.zeros(3)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (t >= a - 1e-12) & (t <= b + 1e-12)
        tt, ee = t[m], e[m].copy()
        if b < t[-1]:  # the sample at b carries the right limit; the interval ends on the left one
            ee[-1] = ee[-2] + (ee[-2] - ee[-3])  # continuous y: extrapolate the last step
        out += [np.trapezoid(ee**2, tt), np.trapezoid(np.abs(ee), tt), np.trapezoid(tt * np.abs(ee), tt)]
    return out


def _sequence_check(kind, theta, ctrl, excitation, t_final, **ref_signals):
    t, y, u = reference_response(
        PLANT, kind, theta, derivative_on=ctrl.derivative_on, t_final=t_final, grid=1e-3, **ref_signals
    )
    s = SimulationSettings(t_final=t_final, record_dt=1e-3)
    out = simulate(Loop(PLANT, ctrl), np.array([theta]), s, excitation=excitation)
    np.testing.assert_allclose(out.t_rec, t, atol=1e-12)
    assert np.max(np.abs(out.y_rec[0] - y)) < 1e-3 * np.max(np.abs(y))
    assert np.max(np.abs(out.u_rec[0] - u)) < 1e-3 * np.max(np.abs(u))
    return out, t, y


@pytest.mark.parametrize(
    ("kind", "theta"),
    [
        ("pid", (75.0, 0.0, 56.228)),
        pytest.param("fopid", (3.8581, 0.6937, 75.0, 0.0058, 0.9998), marks=pytest.mark.slow),
    ],
)
def test_reference_staircase_matches_radau(kind, theta):
    """Steps at t = 0, 3.7, 8.2, 12 s with the derivative on the error (Table 7 ISE PID, eq. 59 FOPID): every
    later kick is resolved like the first. y and u (with its kd N_F kicks) within 1e-3 of the Radau reference
    at every 1 ms sample, the streamed ISE/IAE/ITAE within 1e-3 of the reference record's integrals."""
    out, t, y = _sequence_check(
        kind, theta, _controller(kind, "error"), Excitation(r=STAIRCASE), 13.0, r=STAIRCASE
    )
    ref = _costs_of(t, STAIRCASE.at(t) - y, STAIRCASE.times)
    np.testing.assert_allclose([out.ise[0], out.iae[0], out.itae[0]], ref, rtol=1e-3)
    np.testing.assert_allclose(out.r_rec, STAIRCASE.at(t))


def test_disturbances_match_radau():
    """An input (load) disturbance at the plant from t = 2 s and an output disturbance from t = 4 s (PID,
    derivative on the measurement, which the output step kicks): y, u within 1e-3 of the Radau reference."""
    d_u, d_y = Signal.step(-0.3, at=2.0), Signal.step(0.2, at=4.0)
    exc = Excitation(r=Signal.step(1.0), d_u=d_u, d_y=d_y)
    _sequence_check("pid", (75.0, 0.0, 56.228), PID(derivative_on="measurement"), exc, 6.0, d_u=d_u, d_y=d_y)


def test_step_later_is_the_step_at_zero_shifted():
    """A loop at rest answers a step at t = 3 s exactly as one at t = 0 (the sub-stepping restarts at every
    event): bit-identical records, derivative kick and backlash included."""
    loop = Loop(PLANT, PID(derivative_on="error"), [Backlash(H=0.05, k=1.0)])
    th = np.array([[75.0, 0.0, 56.228]])
    at0 = simulate(loop, th, SimulationSettings(t_final=4.0, record_dt=1e-3))
    at3 = simulate(
        loop, th, SimulationSettings(t_final=7.0, record_dt=1e-3), excitation=Excitation.step(1.0, 3.0)
    )
    np.testing.assert_array_equal(at3.y_rec[0, 3000:], at0.y_rec[0])
    np.testing.assert_array_equal(at3.u_rec[0, 3001:], at0.u_rec[0, 1:])
    assert at3.u_rec[0, 3000] == at0.u_rec[0, 0] == pytest.approx(75.0 + 56.228 * 1000.0)
    assert np.all(at3.y_rec[0, :3000] == 0.0)
    assert at0.ise[0] == pytest.approx(at3.ise[0], rel=1e-12)  # ISE is shift-invariant


def test_backlash_fitted_back_from_a_record_at_the_default_step():
    """Issue 10's measured case: DC servo (eq. 21) + 10 ms, PD on the error with N_F = 100, backlash H = 0.1,
    a reference staircase, a record every 10 ms. The record simulated at dt = 0.1 ms is the 'data'; a least-
    squares scan of H at the default 1 ms step finds it again (the diagnosis' old kernel gave 0.072)."""
    loop = Loop(
        PLANT, PID(kp=20.0, ki=0.0, kd=2.0, N_F=100.0, derivative_on="error"), [Backlash(H=0.1, k=1.0)]
    )
    r = Signal.staircase(
        np.arange(0.0, 6.0, 0.5), [0.5, -0.3, 0.8, 0.2, 1.0, -0.6, 0.4, 0.0, 0.7, -0.2, 0.3, 0.9]
    )
    exc = Excitation(r=r)
    th = loop.controller.theta()[None]
    data = simulate(loop, th, SimulationSettings(t_final=6.0, dt=1e-4, record_dt=0.01), excitation=exc)
    H = np.linspace(0.09, 0.11, 41)
    nl = np.zeros((1, H.size, 4))
    nl[0, :, 0], nl[0, :, 1] = H, 1.0
    scan = simulate(
        loop,
        np.repeat(th, H.size, 0),
        SimulationSettings(t_final=6.0, record_dt=0.01),
        excitation=exc,
        nl_params=nl,
    )
    sse = np.sum((scan.y_rec - data.y_rec) ** 2, axis=1)
    assert abs(H[np.argmin(sse)] - 0.1) <= 0.005
    assert np.max(np.abs(scan.y_rec[20] - data.y_rec[0])) < 1e-4 * np.ptp(data.y_rec)  # H = 0.1 itself


@pytest.mark.parametrize("hold", ["foh", "zoh"])
def test_open_loop_matches_radau_with_fractional_delay(hold):
    """The open loop (input record every 10 ms through the dead time L = 13.7 ms = (1 + 0.37) T and the plant)
    against Radau integrating the held / interpolated input piecewise: the ZOH split is exact (measured
    1.6e-15 of the output's range, asserted 1e-9); the FOH reads the delayed input linearly between t_k - L
    and t_k+1 - L, across the kink at a sample (measured 3.7e-5 of the output's range)."""
    plant = DcMotorPlant(delay=0.0137)
    rng = np.random.default_rng(3)
    u = np.repeat(rng.uniform(-1, 1, 30), 10) + 0.2 * np.sin(np.arange(300) * 0.05)
    out = simulate_open_loop([Loop(plant)], u, 0.01, hold)
    ref = reference_open_loop(plant, u, 0.01, hold)
    assert np.max(np.abs(out.y[0] - ref)) < (1e-9 if hold == "zoh" else 1e-4) * np.max(np.abs(ref))
    np.testing.assert_array_equal(out.v[0], u)  # no nonlinearity


def test_open_loop_nonlinearity_and_feedthrough():
    """The chain acts on the input samples (a backlash per candidate); a biproper plant without dead time
    passes the input through at t = 0 already (y(0) = D u(0))."""
    bip = TransferFunctionPlant(num=[2.0, 1.0], den=[1.0, 1.0], delay=0.0)
    u = np.linspace(1.0, 2.0, 50)
    for hold in ("foh", "zoh"):
        assert simulate_open_loop([Loop(bip)], u, 0.01, hold).y[0, 0] == pytest.approx(2.0)
    loops = [Loop(PLANT, nonlinearities=[Backlash(H=h, k=1.0)]) for h in (0.0, 0.3)]
    out = simulate_open_loop(loops, np.sin(np.arange(400) * 0.02), 0.01, "foh")
    assert np.max(np.abs(out.v[1])) == pytest.approx(1.0 - 0.3, abs=1e-3)
    assert not np.allclose(out.y[0], out.y[1])


def test_zoh_split_of_a_fractional_delay_closed_form():
    """Scalar plant x' = a x + v: the held input switches f h into the step; G[1] = Gamma((1-f) h) =
    (e^{a(1-f)h} - 1)/a and G[0] + G[1] = Gamma(h) (exact ZOH)."""
    a, h, L = -3.0, 0.1, 0.137  # L = (1 + 0.37) h
    Phi, G, H, Di = delayed_input_weights(np.array([[a]]), np.array([[1.0]]), 0.0, L, h, "zoh")
    assert Di == 1
    assert G[1, 0] == pytest.approx((np.exp(a * 0.63 * h) - 1) / a, rel=1e-12)
    assert G[0, 0] + G[1, 0] == pytest.approx((np.exp(a * h) - 1) / a, rel=1e-12)
    assert Phi[0, 0] == pytest.approx(np.exp(a * h), rel=1e-14)


def test_per_candidate_plants_and_chains():
    """A population of different plants (gains, dead times, orders) and nonlinearity chains: each candidate
    equals itself simulated alone; the same plant given per candidate equals the shared path exactly."""
    th = np.array([[75.0, 0.0, 56.228]] * 3)
    s = SimulationSettings(t_final=3.0)
    ctrl = PID(derivative_on="measurement")
    shared = simulate(Loop(PLANT, ctrl), th[:2], s)
    each = simulate(Loop(PLANT, ctrl), th[:2], s, plants=[PLANT, DcMotorPlant()])
    np.testing.assert_array_equal(each.y_rec, shared.y_rec)
    plants = [
        PLANT,
        TransferFunctionPlant(num=[5.0], den=[1.0, 3.0, 0.0], delay=0.01),
        DcMotorPlant(delay=0.01),
    ]
    chains = [[Backlash(H=0.05, k=1.0)], [Saturation(limit=5.0)], [Backlash(H=0.2, k=1.0)]]
    loops = [
        Loop(p, PID(kp=75.0, ki=0.0, kd=56.228, derivative_on="measurement"), c)
        for p, c in zip(plants, chains, strict=True)
    ]
    together = simulate_loops(loops, s)
    for i, lp in enumerate(loops):
        alone = simulate(lp, th[:1], s)
        np.testing.assert_allclose(together.y_rec[i], alone.y_rec[0], rtol=1e-12, atol=1e-12)
        assert together.ise[i] == pytest.approx(alone.ise[0], rel=1e-12)


def test_divergence_is_relative_to_the_loop_scale():
    """pid_eq58 with amplitude 1e7 is a normal result (it reported DIVERGED with an absolute 1e6 limit): the
    linear loop scales by 1e7 exactly; a truly unstable loop is still flagged at any amplitude."""
    loop = Loop(PLANT, PID(derivative_on="measurement"))
    th = np.array([[72.69, 0.0, 74.997]])
    one = simulate(loop, th, SimulationSettings(t_final=5.0))
    big = simulate(loop, th, SimulationSettings(t_final=5.0, amplitude=1e7))
    assert big.status[0] == 0
    np.testing.assert_allclose(big.y_rec, 1e7 * one.y_rec, rtol=1e-12, atol=1e-12 * 1e7)
    assert big.ise[0] == pytest.approx(1e14 * one.ise[0], rel=1e-12)
    unstable = Loop(TransferFunctionPlant(num=[1.0], den=[1.0, 1.0], delay=0.01), PID())
    out = simulate(unstable, np.array([[-5.0, 0.0, 0.0]]), SimulationSettings(t_final=50, amplitude=1e7))
    assert out.status[0] == STATUS_DIVERGED


def test_signal_helpers_and_grid_check():
    sig = Signal.from_samples([0.0, 0.0, 1.0, 1.0, -2.0], 0.01)
    np.testing.assert_allclose(sig.times, [0.0, 0.02, 0.04])
    np.testing.assert_allclose(sig.at([0.0, 0.019, 0.02, 0.05]), [0.0, 0.0, 1.0, -2.0])
    loop = Loop(PLANT, PID())
    with pytest.raises(ConfigError, match="not a multiple"):
        simulate(loop, None, SimulationSettings(t_final=1.0), excitation=Excitation.step(1.0, 0.0005))


@pytest.mark.parametrize("Dp", [0.0, 0.3])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_fused_plant_step_is_the_generic_step_bit_for_bit(n, Dp):
    """Strictly proper plants of order 1-3 step in one fused pass over the block (:func:`plant_step`); its
    arithmetic must be the generic loop nest's, operation for operation (biproper ones take the nest). The
    reference is the same plant padded with a fourth, decoupled state whose coefficients are all zero (exact:
    ``t + 0 * 0 = t``), which takes the generic path: the states and outputs must agree to the last bit, step
    after step."""
    rng = np.random.default_rng(n)
    nb, steps = 37, 50
    Phi = 0.5 * rng.standard_normal((n, n)) / n + 0.4 * np.eye(n)
    G0, G1, Cp = rng.standard_normal(n), rng.standard_normal(n), rng.standard_normal(n)
    pad = lambda a: np.pad(a, [(0, 1)] * a.ndim)  # noqa: E731
    fused = (Phi, G0, G1, Cp)
    generic = tuple(pad(a) for a in fused)
    x_f = rng.standard_normal((n, nb))
    x_g = np.vstack([x_f, np.zeros((1, nb))])
    xt, y_f, y_g = np.empty((n + 1, nb)), np.empty(nb), np.empty(nb)
    for _ in range(steps):
        w0, w1 = rng.standard_normal(nb), rng.standard_normal(nb)
        plant_step(*fused, Dp, x_f, xt, w0, w1, y_f, n, nb)
        plant_step(*generic, Dp, x_g, xt, w0, w1, y_g, n + 1, nb)
        assert np.array_equal(x_f, x_g[:n]) and np.array_equal(y_f, y_g)
    assert np.all(x_g[n] == 0.0)


def _modal_phi(n: int, rng: np.random.Generator) -> np.ndarray:
    """A tridiagonal Phi as a fractional plant's modal realization discretizes: real poles on the diagonal
    and 2 x 2 blocks of complex pairs (every third state starts one), zero elsewhere."""
    Phi = np.diag(rng.uniform(0.2, 0.99, n))
    for i in range(0, n - 1, 3):
        Phi[i, i + 1], Phi[i + 1, i] = rng.uniform(-0.3, 0.3, 2)
    return Phi


@pytest.mark.parametrize("kind", ["shared", "each_c", "each"])
@pytest.mark.parametrize("n", [4, 7, 33])
def test_band_plant_step_is_the_dense_nest_bit_for_bit(n, kind):
    """A tridiagonal Phi (the modal realization of fractional plants: ~30 states, docs/performance.md round
    21) steps by :func:`_plant_step_band`, three products a state instead of n: its states and outputs must
    be the dense nest's (plant_step, _plant_step_c, plant_step_each) to the last bit, step after step, for a
    plant shared by the block, with C and D per candidate, and wholly per candidate. And the kernel's test
    for the band: true for such a Phi at every level, false with one entry off it."""
    from fopidlab.sim.kernel_steps import (
        _plant_step_band,
        _plant_step_c,
        _tridiagonal,
        plant_step_each,
    )

    rng = np.random.default_rng(n)
    nb, b0, steps = 37, 5, 40
    P = b0 + nb
    if kind == "each":
        Phi = np.stack([_modal_phi(n, rng) for _ in range(P)], axis=2)
        G0, G1 = rng.standard_normal((n, P)), rng.standard_normal((n, P))
    else:
        Phi = _modal_phi(n, rng)[:, :, None]
        G0, G1 = rng.standard_normal((n, 1)), rng.standard_normal((n, 1))
    shared = kind == "shared"
    Cp = rng.standard_normal((n, 1 if shared else P))
    Dp = rng.standard_normal(1 if shared else P)
    x_b = rng.standard_normal((n, nb))
    x_d = x_b.copy()
    xt, y_b, y_d = np.empty((n, nb)), np.empty(nb), np.empty(nb)
    for _ in range(steps):
        w0, w1 = rng.standard_normal(nb), rng.standard_normal(nb)
        _plant_step_band(Phi, G0, G1, Cp, Dp, x_b, xt, w0, w1, y_b, n, nb, b0, kind == "each", not shared)
        if kind == "each":
            lanes = slice(b0, b0 + nb)
            plant_step_each(Phi[:, :, lanes], G0[:, lanes], G1[:, lanes], Cp[:, lanes], Dp[lanes], x_d, xt,
                            w0, w1, y_d, n, nb)  # fmt: skip
        elif kind == "each_c":
            _plant_step_c(Phi[:, :, 0], G0[:, 0], G1[:, 0], Cp, Dp, x_d, xt, w0, w1, y_d, n, nb, b0, False)
        else:
            plant_step(Phi[:, :, 0], G0[:, 0], G1[:, 0], Cp[:, 0], Dp[0], x_d, xt, w0, w1, y_d, n, nb)
        assert x_b.tobytes() == x_d.tobytes() and y_b.tobytes() == y_d.tobytes()
    levels = np.stack([Phi, Phi])
    assert _tridiagonal(levels)
    levels[1, n - 1, 0, -1] = 1e-300  # one entry two places off the band, at one level and candidate
    assert not _tridiagonal(levels)
