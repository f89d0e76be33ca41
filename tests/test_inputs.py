"""Inputs and windup (issue 11 item 5): ramp and recorded references, disturbance steps, measurement noise,
anti-windup (back-calculation, clamping), and costs / step specifications measured from the reference change.

Independent references, cited per test:

* the steady-state ramp error of a type-1 loop, e_ss = slope / K_v with K_v = lim_{s->0} s C(s) G(s)
  (Ogata, *Modern Control Engineering*, 5th ed., sec. 5-8, "static velocity error constant");
* :func:`_reference_loop`, a scipy ``solve_ivp`` (DOP853, rtol 1e-10) integration of the loop in state space
  (the plant by scipy's ``tf2ss``) with the saturation, the PID's integrator with back-calculation (Astrom &
  Hagglund, *Advanced PID Control*, 2006, sec. 3.5: x_i' = ki e + kb (sat(u) - u)), its derivative filter,
  the reference as a function of time, the disturbances, and the dead time by the method of steps: written
  here from the block diagram, sharing no code with the engine.
"""

from __future__ import annotations

import bisect
import subprocess
import sys

import numpy as np
import pytest
import scipy.integrate
import scipy.signal
from conftest import REPO

from fopidlab.config import config_from_dict, load_config, parse_yaml
from fopidlab.errors import ConfigError
from fopidlab.models.controllers import FOPID, PID, AntiWindup
from fopidlab.models.nonlinearities import Saturation
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.engine import Excitation, Loop, SimulationSettings, simulate
from fopidlab.sim.excitation import Noise, Signal
from fopidlab.sim.specs import change_info, step_info
from fopidlab.studies.simulate import simulate_config
from fopidlab.studies.tuning_study import run_tuning
from fopidlab.tuning.costs import outcome_specs

FOPDT = TransferFunctionPlant(num=[2.0], den=[10.0, 1.0], delay=0.5)  # the user loop
SAT = Saturation(limit=1.0)
PI_GAINS = (5.0, 1.0, 0.0)  # a PI for 2 e^{-0.5 s}/(10 s + 1) aggressive enough to wind up (40 % overshoot)


def _reference_loop(
    num, den, L, kp, ki, kd, t_final, *, N_F=100.0, kb=0.0, limit=np.inf, r=lambda t: 1.0, kinks=(0.0,),
    du=(np.inf, 0.0), dy=(np.inf, 0.0), grid=1e-2,
):  # fmt: skip
    """Independent reference: the plant num/den (scipy's tf2ss) behind the dead time L, w(t) = sat(u(t - L)) +
    d_u(t), y = C x + d_y(t); the PID on the error u = kp e + x_i + kd N_F (e - x_f), x_i' = ki e + kb (sat(u)
    - u) (back-calculation), x_f' = N_F (e - x_f) (the filter: kd N_F s / (s + N_F)); e = r(t) - y; at rest
    before t = 0 (u = 0 there). solve_ivp piece by piece between the breaks (multiples of L, the reference's
    ``kinks`` and the disturbance times, and those plus L), each piece reading w from the dense output of the
    pieces before."""
    A, B, C, _ = scipy.signal.tf2ss(num, den)
    n = A.shape[0]
    t_du, a_du = du
    t_dy, a_dy = dy
    d_u = lambda t: a_du if t >= t_du else 0.0  # noqa: E731
    d_y = lambda t: a_dy if t >= t_dy else 0.0  # noqa: E731
    starts: list[float] = []
    sols: list[object] = []

    def state(t):
        i = bisect.bisect_right(starts, t) - 1
        return sols[i](t) if i >= 0 else np.zeros(n + 2)

    def u_e(t, z):
        e = r(t) - ((C @ z[:n])[0] + d_y(t))
        return kp * e + z[n] + kd * N_F * (e - z[n + 1]), e

    def rhs_for(a):
        def rhs(t, z):
            s = t - L
            w = 0.0 if s < 0 else float(np.clip(u_e(s, state(min(max(s, a - L), a)))[0], -limit, limit))
            u, e = u_e(t, z)
            xi = ki * e + kb * (float(np.clip(u, -limit, limit)) - u)
            return np.concatenate([A @ z[:n] + B[:, 0] * (w + d_u(t)), [xi, N_F * (e - z[n + 1])]])

        return rhs

    breaks = set(np.arange(0.0, t_final, L).round(12)) | {t_final}
    for t in (t_du, t_dy, *kinks):
        if np.isfinite(t):
            breaks |= {t, t + L}
    edges = sorted(b for b in breaks if 0.0 <= b <= t_final)
    z = np.zeros(n + 2)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sol = scipy.integrate.solve_ivp(
            rhs_for(a), (a, b), z, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True
        )
        starts.append(a)
        sols.append(sol.sol)
        z = sol.y[:, -1]
    t = np.arange(0.0, t_final + 1e-9, grid)
    y = np.array([(C @ state(tt)[:n])[0] + d_y(tt) for tt in t])
    return t, y


def _fopdt_loop(kp, ki, kb, t_final, **kw):
    """:func:`_reference_loop` of the user's FOPDT 2 e^{-0.5 s}/(10 s + 1) with a PI and a unit step at 0."""
    return _reference_loop([2.0], [10.0, 1.0], 0.5, kp, ki, 0.0, t_final, kb=kb, **kw)


def _sim(loop, theta, t_final, exc=None, record=1e-2, **kw):
    s = SimulationSettings(t_final=t_final, record_dt=record, **kw)
    return simulate(loop, np.array([theta], dtype=float), s, excitation=exc)


# --------------------------------------------------------------------------------------------------------
# references
# --------------------------------------------------------------------------------------------------------


def test_ramp_tracking_of_a_type1_loop_matches_the_velocity_error_and_solve_ivp():
    """G = e^{-0.1 s}/(s (s + 1)), PD on the error (kp = 2, kd = 0.5, N_F = 100): type 1, K_v = kp = 2, so a
    ramp of slope 0.5 from t = 1 s leaves e_ss = 0.5 / 2 = 0.25 (Ogata sec. 5-8). The whole response within
    5e-6 of the solve_ivp reference (:func:`_reference_loop`), which checks the ramp's first-order-hold gain
    through the derivative's filter mode (a ramp as a staircase of 1 ms steps would be off by ~1e-3)."""
    plant = TransferFunctionPlant(num=[1.0], den=[1.0, 1.0, 0.0], delay=0.1)
    theta = (2.0, 0.0, 0.5)
    out = _sim(Loop(plant, PID(N_F=100.0)), theta, 30.0, Excitation(r=Signal.ramp(0.5, at=1.0)))
    assert out.e_rec[0][-1] == pytest.approx(0.25, abs=1e-6)
    ramp = lambda t: 0.5 * max(0.0, t - 1.0)  # noqa: E731
    t, y = _reference_loop([1.0], [1.0, 1.0, 0.0], 0.1, *theta, 8.0, r=ramp, kinks=(1.0,))
    k = t.size
    np.testing.assert_allclose(out.t_rec[:k], t, atol=1e-9)
    assert np.max(np.abs(out.y_rec[0][:k] - y)) < 5e-6  # measured 6.6e-7
    np.testing.assert_allclose(out.r_rec, [ramp(x) for x in out.t_rec], atol=1e-12)
    # a ramp is continuous: no kick in u at its start (a step would kick by kd N_F)
    assert np.max(np.abs(np.diff(out.u_rec[0][:300]))) < 0.5


def test_disturbance_rejection_matches_an_independent_solve_ivp():
    """The FOPDT loop with the PI, no saturation: a step at 0, an input (load) disturbance -0.3 at 20 s and an
    output disturbance 0.2 at 30 s. y within 1e-6 of the solve_ivp reference (:func:`_fopdt_loop`) at
    every 10 ms sample (the engine's FOH of the plant input is second order in dt = 1 ms)."""
    exc = Excitation(r=Signal.step(1.0), d_u=Signal.step(-0.3, at=20.0), d_y=Signal.step(0.2, at=30.0))
    out = _sim(Loop(FOPDT, PID()), PI_GAINS, 40.0, exc)
    t, y = _fopdt_loop(*PI_GAINS[:2], 0.0, 40.0, du=(20.0, -0.3), dy=(30.0, 0.2))
    np.testing.assert_allclose(out.t_rec, t, atol=1e-9)
    assert np.max(np.abs(out.y_rec[0] - y)) < 1e-6  # measured 5.9e-8
    # the load disturbance is being rejected (integral action): its deviation is down to a fifth by 30 s
    dev = np.abs(out.y_rec[0][(t >= 20.0) & (t < 30.0)] - 1.0)
    assert dev.max() > 0.03 and dev[-1] < 0.2 * dev.max()


def test_back_calculation_matches_an_independent_solve_ivp():
    """FOPDT + saturation +-1 + PI with back-calculation kb = 1: y within 5e-4 of the solve_ivp reference of
    the same loop (the engine holds the correction kb (v - u) over each 1 ms step from its start: first order
    in dt there), and far from the loop without anti-windup."""
    loop = Loop(FOPDT, PID(anti_windup=AntiWindup("back_calculation", 1.0)), [SAT])
    out = _sim(loop, PI_GAINS, 40.0)
    t, y = _fopdt_loop(*PI_GAINS[:2], 1.0, 40.0, limit=1.0)
    err = np.max(np.abs(out.y_rec[0] - y))
    assert err < 5e-4  # measured 5.4e-5
    _, y_wound = _fopdt_loop(*PI_GAINS[:2], 0.0, 40.0, limit=1.0)
    assert np.max(np.abs(y_wound - y)) > 50 * err
    plain = _sim(Loop(FOPDT, PID(), [SAT]), PI_GAINS, 40.0)
    assert np.max(np.abs(plain.y_rec[0] - y_wound)) < 1e-4  # the loop without anti-windup, same reference


# --------------------------------------------------------------------------------------------------------
# anti-windup
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("ctrl", "theta"),
    [
        (PID, PI_GAINS),
        (PID, (5.0, 1.0, 2.0)),
        (FOPID, (5.0, 1.0, 1.0, 0.9, 0.8)),  # a fractional integral s^-0.9 and derivative s^0.8
    ],
)
@pytest.mark.parametrize("windup", [AntiWindup("back_calculation", 1.0), AntiWindup("clamping")])
def test_anti_windup_cuts_the_overshoot_under_saturation(ctrl, theta, windup):
    """FOPDT + saturation +-1: the integral winds up while u is saturated and the step overshoots by 30-40 %
    (the issue's 44 % for a SIMC PID); either anti-windup brings it below 1 % and lowers the IAE."""
    wound = _sim(Loop(FOPDT, ctrl(), [SAT]), theta, 60.0)
    fixed = _sim(Loop(FOPDT, ctrl(anti_windup=windup), [SAT]), theta, 60.0)
    mp0 = outcome_specs(wound).overshoot_pct[0]
    mp1 = outcome_specs(fixed).overshoot_pct[0]
    assert mp0 > 25.0
    assert mp1 < 1.0
    assert fixed.iae[0] < wound.iae[0]


@pytest.mark.parametrize("windup", [AntiWindup("back_calculation", 1.0), AntiWindup("clamping")])
def test_anti_windup_is_inert_while_unsaturated(windup):
    """A limit the command never reaches (the kick kp + kd N_F is 2005): the anti-windup terms are exactly
    zero, the records bit-identical."""
    wide = [Saturation(limit=1e5)]
    th = (5.0, 0.5, 2.0)
    a = _sim(Loop(FOPDT, PID(), wide), th, 10.0)
    b = _sim(Loop(FOPDT, PID(anti_windup=windup), wide), th, 10.0)
    np.testing.assert_array_equal(a.y_rec, b.y_rec)
    np.testing.assert_array_equal(a.u_rec, b.u_rec)


def test_anti_windup_needs_a_saturation_first():
    with pytest.raises(ConfigError, match="saturation right after the controller"):
        _sim(Loop(FOPDT, PID(anti_windup=AntiWindup("clamping"))), PI_GAINS, 1.0)
    with pytest.raises(ConfigError, match="gain must be a number > 0"):
        AntiWindup("back_calculation")
    with pytest.raises(ConfigError, match="method must be one of"):
        AntiWindup("tracking", 1.0)


# --------------------------------------------------------------------------------------------------------
# noise
# --------------------------------------------------------------------------------------------------------


def test_noise_is_reproducible_and_enters_the_fed_back_y_only():
    """Noise with a seed: the same y twice, a different y for another seed or none. The controller sees y + n,
    so the loop answers exactly as to the reference r - n (linear between the same samples; PID on the
    error): the engine's noise path against its recorded-reference path, y to 1e-9."""
    loop = Loop(FOPDT, PID(derivative_on="error", N_F=100.0))
    th = (2.0, 0.3, 0.5)
    noisy = Excitation(r=Signal.step(1.0), noise=Noise(0.05, seed=7))
    a = _sim(loop, th, 10.0, noisy, record=1e-3)
    b = _sim(loop, th, 10.0, noisy, record=1e-3)
    np.testing.assert_array_equal(a.y_rec, b.y_rec)
    c = _sim(loop, th, 10.0, Excitation(r=Signal.step(1.0), noise=Noise(0.05, seed=8)), record=1e-3)
    clean = _sim(loop, th, 10.0, Excitation(r=Signal.step(1.0)), record=1e-3)
    assert np.max(np.abs(a.y_rec - c.y_rec)) > 1e-3
    assert np.max(np.abs(a.y_rec - clean.y_rec)) > 1e-3
    n = Noise(0.05, seed=7).samples(10_001)
    t = np.arange(10_001) * 1e-3
    as_ref = Excitation(r=Signal.from_record(t, 1.0 - n, hold="linear"))
    d = _sim(loop, th, 10.0, as_ref, record=1e-3)
    np.testing.assert_allclose(a.y_rec, d.y_rec, atol=1e-9)
    # the costs are those of the true error r - y (not r - y - n)
    e = 1.0 - a.y_rec[0]
    assert a.ise[0] == pytest.approx(np.trapezoid(e**2, t), rel=1e-3)


# --------------------------------------------------------------------------------------------------------
# costs and specifications from the reference change
# --------------------------------------------------------------------------------------------------------


def test_a_later_step_costs_and_specs_as_the_step_at_zero():
    """A loop at rest answers a step at t0 = 3 s as the one at 0 shifted (tests/test_simulation.py): so with
    the costs' clock started at the change, ISE, IAE, ITSE, ITAE and the step specifications equal the step
    at 0's (1e-9), where ITSE counted from 0 would add t0 ISE."""
    loop = Loop(FOPDT, PID(), [SAT])
    th = (5.0, 0.5, 2.0)
    at0 = _sim(loop, th, 30.0)
    at3 = _sim(loop, th, 33.0, Excitation.step(1.0, 3.0))
    for name in ("ise", "iae", "itse", "itae"):
        assert getattr(at3, name)[0] == pytest.approx(getattr(at0, name)[0], rel=1e-9), name
    s0, s3 = outcome_specs(at0), outcome_specs(at3)
    for name in ("rise_time", "settling_time", "overshoot_pct", "peak_time", "steady_state_error"):
        assert getattr(s3, name)[0] == pytest.approx(getattr(s0, name)[0], rel=1e-9, abs=1e-12), name
    assert at3.t_change == 3.0


def test_change_info_is_step_info_of_the_shifted_response():
    """A step from 2 to 3 at t0 = 1: overshoot relative to the output's change (y(t0) = 2 -> 3), not to 0."""
    t = np.linspace(0.0, 10.0, 1001)
    tau = np.clip(t - 1.0, 0.0, None)
    y = 2.0 + (1.0 - np.exp(-tau) * (np.cos(3 * tau) + np.sin(3 * tau) / 3))
    sp = change_info(t, y, t_change=1.0, reference=3.0)
    ref = step_info(tau[100:], y[100:] - 2.0, reference=1.0)
    np.testing.assert_allclose(sp.overshoot_pct, ref.overshoot_pct)
    np.testing.assert_allclose(sp.rise_time, ref.rise_time)
    assert 30.0 < sp.overshoot_pct[0] < 40.0  # exp(-pi/3) = 35.1 %


# --------------------------------------------------------------------------------------------------------
# config
# --------------------------------------------------------------------------------------------------------

USER_LOOP = """
plant: {type: transfer_function, num: [2], den: [10, 1], delay: 0.5}
nonlinearity: {type: saturation, limit: 1}
controller: {type: pid, kp: 5, ki: 0.5, kd: 0, anti_windup: {method: back_calculation, gain: 1}}
"""


def _cfg(sim: str, loop: str = USER_LOOP, source=None):
    return config_from_dict(parse_yaml(loop + sim), source)


def test_config_inputs():
    """Each key becomes the engine's excitation; a plain step at 0 stays the settings' own (no inputs)."""
    plain = _cfg("simulation: {reference: step, amplitude: 2}")
    assert plain.settings.inputs is None and plain.settings.r == 2.0
    c = _cfg(
        """simulation:
  t_final: 40
  reference: {type: step, amplitude: 1.5, time: 2}
  disturbances: [{at: input, time: 20, amplitude: -0.3}, {at: output, time: 30, amplitude: 0.2},
                 {at: input, time: 20, amplitude: 0.1}]
  noise: {std: 0.01, seed: 3}
"""
    )
    exc = c.settings.inputs
    assert c.settings.reference == "step" and c.settings.amplitude == 1.5
    np.testing.assert_allclose(exc.r.at([1.999, 2.0]), [0.0, 1.5])
    np.testing.assert_allclose(exc.d_u.at([19.9, 20.0]), [0.0, -0.2])  # the two input steps at 20 s add up
    np.testing.assert_allclose(exc.d_y.at([30.0]), [0.2])
    assert exc.noise == Noise(0.01, 3)
    ramp = _cfg("simulation: {reference: {type: ramp, slope: 0.5, time: 1}}").settings
    assert ramp.reference == "ramp"
    np.testing.assert_allclose(ramp.inputs.r.at([0.5, 3.0]), [0.0, 1.0])
    assert (
        _cfg(
            "controller: {type: pid, kp: 1}\n", loop=USER_LOOP.split("controller")[0]
        ).loop.controller.anti_windup
        is None
    )  # noqa: E501


@pytest.mark.parametrize(
    ("sim", "message"),
    [
        (
            "simulation: {reference: sine}",
            "simulation.reference: must be one of step, zero, ramp or a mapping",
        ),
        (
            "simulation: {reference: {type: ramp, amplitude: 1}}",
            "simulation.reference.amplitude: unknown key",
        ),
        ("simulation: {reference: {type: step, time: 0.0005}}", "not a multiple of the step"),
        ("simulation: {disturbances: [{at: plant, time: 1, amplitude: 1}]}", "at: must be input or output"),
        ("simulation: {disturbances: [{at: input, time: 1}]}", r"disturbances\[0\]\.amplitude: required"),
        ("simulation: {noise: {std: -1}}", "noise.std: must be >= 0"),
        ("simulation: {noise: {std: 0.1, seed: 1.5}}", "noise.seed: must be an integer"),
    ],
)
def test_config_input_errors(sim, message):
    with pytest.raises(ConfigError, match=message):
        _cfg(sim)


def test_config_anti_windup_errors():
    """Refused when the config is loaded, with the line: no saturation first, an unknown method, no gain."""
    no_sat = USER_LOOP.replace(
        "nonlinearity: {type: saturation, limit: 1}", "nonlinearity: {type: backlash, H: 0.1}"
    )
    with pytest.raises(ConfigError, match=r"<c>:4: controller.anti_windup: needs a saturation right after"):
        config_from_dict(parse_yaml(no_sat), "<c>")
    with pytest.raises(ConfigError, match="anti_windup.method: must be one of back_calculation, clamping"):
        _cfg("", loop=USER_LOOP.replace("back_calculation, gain: 1", "tracking"))
    with pytest.raises(ConfigError, match="anti_windup.gain: must be a number > 0"):
        _cfg("", loop=USER_LOOP.replace(", gain: 1", ""))


def test_csv_reference(tmp_path):
    """A recorded reference, linear between its samples: the samples (0, 0), (10, 5) are the ramp of slope
    0.5, so the loop answers exactly as to ``reference: ramp`` (1e-12); after the last sample it holds."""
    (tmp_path / "ref.csv").write_text("t,r\n0,0\n10,5\n")
    rec = _cfg("simulation: {t_final: 12, reference: {csv: ref.csv, column: r}}", source=tmp_path / "c.yaml")
    ramp = _cfg("simulation: {t_final: 12, reference: {type: ramp, slope: 0.5}}")
    assert rec.settings.reference == "csv"
    a, b = simulate_config(rec), simulate_config(ramp)
    k10 = np.searchsorted(a.record["t"], 10.0)
    np.testing.assert_allclose(a.record["y"][:k10], b.record["y"][:k10], atol=1e-12)
    np.testing.assert_allclose(a.record["r"][k10:], 5.0)
    assert "tracking" in a.summary
    held = _cfg(
        "simulation: {t_final: 12, reference: {csv: ref.csv, hold: step}}", source=tmp_path / "c.yaml"
    )
    np.testing.assert_allclose(held.settings.inputs.r.at([9.99, 10.0]), [0.0, 5.0])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("t,x\n0,1\n", "no column 'r'"),
        ("t,r\n0,1\n1,nan\n", "ref.csv:3: t = 1.0, r = nan: must be finite"),
        ("t,r\n0,1\n1,abc\n", "ref.csv:3: not a number"),
        ("t,r\n1,1\n0,2\n", "must be strictly increasing"),
    ],
)
def test_csv_reference_errors_are_one_line_exit_2(tmp_path, text, message):
    """The first case through the console script (a real process: its stderr and exit status), the others
    through the same CLI in-process (each console script costs ~2 s CPU of imports)."""
    (tmp_path / "ref.csv").write_text(text)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(USER_LOOP + "simulation: {reference: {csv: ref.csv, column: r}}\n")
    args = ["simulate", str(cfg), "--out", str(tmp_path / "o")]
    if message == "no column 'r'":
        cmd = [sys.executable, "-m", "fopidlab.cli", *args]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300)
        code, err = proc.returncode, proc.stderr
    else:
        from typer.testing import CliRunner

        from fopidlab.cli import app

        res = CliRunner().invoke(app, args)
        code, err = res.exit_code, res.stderr
        assert "Traceback" not in res.output
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fopidlab: error:") and message in lines[0], err


TUNING = """
name: aw_tuning
study: tuning
plant: {type: transfer_function, num: [2], den: [10, 1], delay: 0.5}
nonlinearity: {type: saturation, limit: 1}
controller: {type: pid, N_F: 100, anti_windup: {method: back_calculation, gain: 1}}
simulation:
  t_final: 30
  reference: {type: step, time: 1}
  disturbances: [{at: input, time: 15, amplitude: -0.3}]
  noise: {std: 0.01, seed: 1}
tuning:
  optimizers: [PSO]
  costs: [IAE]
  bounds: {b: {kp: [0.1, 10], ki: [0.01, 2], kd: [0, 5]}}
  quick: {repeats: 1, agents: 8, iterations: 8, t_final: 30}
"""


def test_tuning_with_anti_windup_and_inputs_runs_and_tunes(tmp_path):
    """A quick tuning run of the user loop with anti-windup, a later step, a load disturbance and noise: it
    finishes, every run ok, and its best IAE is that of its gains simulated again (the inputs reach the
    optimiser's cost) and below a mediocre hand-picked PI's."""
    cfg = config_from_dict(parse_yaml(TUNING))
    res = run_tuning(cfg, tmp_path / "run", jobs=1, quick=True, figures=False)
    df = res.results
    assert (df["status"] == "ok").all()
    best = df.iloc[int(np.argmin(df["best_cost"]))]
    th = [float(best[n]) for n in ("kp", "ki", "kd")]
    again = simulate(cfg.loop, np.array([th]), cfg.settings)
    assert again.iae[0] == pytest.approx(float(best["best_cost"]), rel=1e-12)
    hand = simulate(cfg.loop, np.array([[0.5, 0.05, 0.0]]), cfg.settings)
    assert float(best["best_cost"]) < hand.iae[0]
    # best/<box>_<cost>.yaml keeps the inputs and the anti-windup: simulated, the same IAE
    (yaml_path,) = (tmp_path / "run" / "quick" / "best").glob("*.yaml")
    again = simulate_config(load_config(yaml_path))
    assert again.summary["iae"] == pytest.approx(float(best["best_cost"]), rel=1e-12)
