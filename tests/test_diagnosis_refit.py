"""Parametric vs structural: the diagnosis fits every candidate twice, on the model as given and with the
nominal model's own parameters re-estimated (fopidlab.diagnosis.refit, issue 12 item 1).

Seeded cases of models fitted under the wrong structure. The "measured" record is simulated independently of
the diagnosis (scipy ``lsim`` on a 20 x finer zero-order-hold grid, :func:`test_diagnosis.true_open_loop`)
plus Gaussian noise; the user's nominal model is fitted to that record by least squares under the wrong
structure (scipy ``least_squares`` on the same independent simulator, a delay grid for an FOPDT model, or
ARX least squares without the input delay). The diagnosis must name the missing mechanism -- the dead time
within one sample, the missing pole's time constant within 15 % -- and re-estimate the model's own parameters
back to the process' (the process' gain 2 and time constants are the reference values: they generated the
record).

The diagnoses here try the default catalogue but the friction family (:data:`CATALOGUE`): friction is a
force-to-velocity stage's effect (its tests: test_diagnosis_friction, test_diagnosis_stribeck, and the
servo's hidden-effect cases in test_diagnosis), and each friction candidate runs the engine's closed loop at
10 sub-steps: ~3/4 of an open-loop diagnosis' CPU on these records (test_tf_misestimated_model_is_parametric
5.6 -> 1.2 s, the same verdict, re-fit and fit to the last digit, measured 2026-12-24). The records with
a backlash or a dead zone keep the whole catalogue: there a friction is a real competitor of the
input-side effect.
"""

from __future__ import annotations

import functools
import json
import zlib

import numpy as np
import pytest
import scipy.optimize
import scipy.signal
import yaml
from test_diagnosis import multilevel, true_open_loop, wrong_delay_case
from typer.testing import CliRunner

from fopidlab.cli import app
from fopidlab.config import load_config
from fopidlab.diagnosis import Data, DiagnosisSettings, diagnose, parse_diagnose_section, write_outputs
from fopidlab.diagnosis.extensions import EXTENSIONS, default_catalogue
from fopidlab.diagnosis.fit import fit_blocks
from fopidlab.diagnosis.refit import (
    ARX_AROUND,
    ARX_NOT_JOINT,
    ARX_STRUCTURE,
    ArxAround,
    TfParameters,
    gauss_newton,
    joint_arx,
    negative_real_poles,
    refit_arx,
)
from fopidlab.diagnosis.replay import ModelSimulator
from fopidlab.errors import ConfigError
from fopidlab.models.nonlinearities import Backlash, DeadZone
from fopidlab.models.plants import ArxPlant, DcMotorPlant, TransferFunctionPlant
from fopidlab.sim.engine import Loop

runner = CliRunner()
#: the default catalogue but the friction family (module docstring)
CATALOGUE = [e for e in default_catalogue() if e not in ("friction", "stribeck", "stribeck_velocity")]
S = DiagnosisSettings(extensions=tuple(CATALOGUE))


@functools.cache
def tf_case(
    seed: int, noise: float, den: tuple[float, ...], delay: float, model: str
) -> tuple[Loop, Data, np.ndarray]:
    """A process 2 e^{-delay s} / den(s) (dt 1 s, 600 samples, multilevel input, noise ``noise`` x std(y))
    and the user's model fitted to the record by least squares: ``first_order`` K / (tau s + 1) without a
    delay, ``fopdt`` K e^{-Ls} / (tau s + 1) (L on a 0.5 s grid, the best; simulated on a 4 x finer grid:
    the user's fit need not be exact). Returns (nominal, record, fitted [K, tau, L])."""
    rng = np.random.default_rng(zlib.crc32(f"tf_refit|{seed}|{den}|{delay}".encode()))
    dt, N = 1.0, 600
    u = multilevel(rng, N, (15, 50), 1.0)
    y = true_open_loop(Loop(TransferFunctionPlant(num=[2.0], den=list(den), delay=delay)), u, dt)
    y = y + rng.normal(0.0, noise * float(np.std(y)), N)

    def sim(K: float, tau: float, L: float) -> np.ndarray:
        """:func:`true_open_loop` (lsim, ZOH on a 4 x finer grid) of K e^{-Ls} / (tau s + 1) as its exact
        recursion y[k+1] = a y[k] + K (1 - a) v[k], a = e^{-h/tau} (scipy lfilter: the ~500 calls of the
        fits below cost 0.05 s instead of 4 s; checked against lsim at the fitted model below)."""
        h = dt / 4
        a = np.exp(-h / tau)
        v = np.concatenate([np.zeros(int(round(L / h))), np.repeat(u, 4)])[: 4 * N]
        return scipy.signal.lfilter([0.0, K * (1.0 - a)], [1.0, -a], v)[::4]

    best = (np.inf, [1.0, 1.0, 0.0])
    for L in np.arange(0.0, 5.01, 0.5) if model == "fopdt" else [0.0]:
        r = scipy.optimize.least_squares(
            lambda q, L=L: sim(q[0], q[1], L) - y, [1.0, 5.0], bounds=([0.01, 0.1], [100.0, 100.0])
        )
        if r.cost < best[0]:
            best = (r.cost, [float(r.x[0]), float(r.x[1]), float(L)])
    K, tau, L = best[1]
    lsim = true_open_loop(Loop(TransferFunctionPlant(num=[K], den=[tau, 1.0], delay=L)), u, dt, fine=4)
    np.testing.assert_allclose(sim(K, tau, L), lsim, rtol=0.0, atol=1e-9 * float(np.std(y)))
    nominal = Loop(TransferFunctionPlant(num=[K], den=[tau, 1.0], delay=L))
    data = Data(t=np.arange(N) * dt, y=y, u=u, r=None, dt=dt, kind="open", y_offset=0.0, u_offset=0.0,
                source=f"tf_refit/{model}/{seed}")  # fmt: skip
    return nominal, data, np.array(best[1])


# --------------------------------------------------------------------------------------------------------
# the transfer function's parameters
# --------------------------------------------------------------------------------------------------------


def test_tf_parameters_normalise_at_the_lowest_order_coefficient():
    """2 / (30 s^2 + 13 s + 1): K = 2, den[0] = 30, den[1] = 13 (already normalised); plant(0) is the model;
    an offset log 2 on the gain doubles the numerator (hand calculation). The DC servo (an integrator,
    Dakua & Pati eq. 21: den 0.2025 s^3 + 20.2522 s^2 + 1.025 s, num 0.6) has the velocity gain
    0.6 / 1.025 and its own dead time (0.01 s) as parameters."""
    p = TfParameters(TransferFunctionPlant(num=[2.0], den=[30.0, 13.0, 1.0]))
    assert p.names == ("gain", "den[0]", "den[1]")
    assert p.nominal_values() == pytest.approx({"gain": 2.0, "den[0]": 30.0, "den[1]": 13.0})
    num, den = p.plant(np.zeros(3)).transfer_function()
    np.testing.assert_allclose(num, [2.0 / 30.0])
    np.testing.assert_allclose(den, [1.0, 13.0 / 30.0, 1.0 / 30.0])
    assert p.plant(np.array([np.log(2.0), 0.0, 0.0])).transfer_function()[0] == pytest.approx([4.0 / 30.0])
    servo = TfParameters(DcMotorPlant(), delay_unit=0.01)
    assert servo.names == ("gain", "den[0]", "den[1]", "delay")
    assert servo.nominal_values()["gain"] == pytest.approx(0.6 / 1.025, rel=1e-4)
    assert servo.nominal_values()["den[0]"] == pytest.approx(0.2025 / 1.025, rel=1e-3)
    assert servo.values(np.array([0.0, 0.0, 0.0, -0.5]))["delay"] == pytest.approx(0.005)  # additive
    fixed = TfParameters(DcMotorPlant(), fix=("delay", "gain"))
    assert fixed.free == ("den[0]", "den[1]") and fixed.fixed == ("gain", "delay")


# --------------------------------------------------------------------------------------------------------
# transfer-function models fitted under the wrong structure
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed, noise", [(0, 0.02), (1, 0.05)])
def test_tf_missing_dead_time_is_named_with_the_model_refitted(tmp_path, seed, noise):
    """2 e^{-4s} / (10 s + 1) and a first-order model fitted without the dead time (its time constant grows
    to ~15 s to mimic the delay). On the model as given the dead time is only partly right; with the model
    re-fitted jointly the diagnosis names dead_time 4 s within one sample, the time constant back to 10 s
    within 5 %, and writes that model."""
    nominal, data, fitted = tf_case(seed, noise, (10.0, 1.0), 4.0, "first_order")
    assert fitted[1] > 12.0  # the wrong model's time constant absorbed the delay
    d = diagnose(nominal, data, S)
    assert d.cause == "dead_time" and abs(d.parameters["dead_time"] - 4.0) <= data.dt, (d.parameters, d.steps)
    assert d.explanation["chosen"] == "both", d.steps
    assert d.refit["parameters"]["den[0]"] == pytest.approx(10.0, rel=0.05)
    assert d.refit["parameters"]["gain"] == pytest.approx(2.0, rel=0.03)
    given = d.explanation["as_given"]["fit_heldout"]
    assert d.fit_after > given + 5.0  # re-fitting adds more than 5 points over the effect alone
    write_outputs(d, tmp_path, "tf_delay")
    plant = load_config(tmp_path / "extended_model.yaml").loop.plant
    num, den = plant.transfer_function()
    assert plant.delay == pytest.approx(d.parameters["dead_time"])
    assert num[-1] / den[-1] == pytest.approx(d.refit["parameters"]["gain"], rel=1e-6)
    assert "Parametric vs structural: chosen: **both**" in (tmp_path / "report.md").read_text()


@pytest.mark.parametrize("seed", [0, 1])
def test_tf_missing_pole_is_named_as_a_lag(seed):
    """2 / ((10 s + 1)(4 s + 1)) and an FOPDT model fitted to it (the second pole absorbed by a dead time of
    ~2.5 s). The joint re-fit names the missing pole: a lag, with {lag, den[0]} = {4, 10} s within 15 %, and
    the model's stand-in dead time shrinks below half a sample."""
    nominal, data, fitted = tf_case(seed, 0.02, (40.0, 14.0, 1.0), 0.0, "fopdt")
    assert fitted[2] >= 1.5
    d = diagnose(nominal, data, S)
    assert d.cause == "lag", (d.cause, d.parameters, d.steps)
    taus = sorted([d.parameters["lag"], d.refit["parameters"]["den[0]"]])
    assert taus == pytest.approx([4.0, 10.0], rel=0.15)
    assert d.refit["parameters"]["delay"] < 0.5 * data.dt


def test_tf_misestimated_model_is_parametric():
    """2 / (10 s + 1) with the model 1.5 / (14 s + 1): no mechanism is missing. The re-fit only (no new
    effect) wins, the cause is ``refit`` with the gain and time constant back within 3 % and no effect named;
    with ``diagnose.refit.fix: [den[0]]`` the time constant stays 14 and a mechanism is needed instead."""
    _, data, _ = tf_case(2, 0.02, (10.0, 1.0), 0.0, "first_order")
    nominal = Loop(TransferFunctionPlant(num=[1.5], den=[14.0, 1.0]))
    d = diagnose(nominal, data, S)
    assert d.cause == "refit" and d.parameters == {}, (d.cause, d.parameters, d.steps)
    assert d.explanation["chosen"] == "parametric"
    assert d.refit["parameters"]["gain"] == pytest.approx(2.0, rel=0.03)
    assert d.refit["parameters"]["den[0]"] == pytest.approx(10.0, rel=0.03)
    assert d.fit_after > 95.0 > d.fit_before
    s = parse_diagnose_section({"refit": {"fix": ["den[0]"]}, "extensions": CATALOGUE})
    fixed = diagnose(nominal, data, s)
    assert fixed.refit is None or fixed.refit["parameters"]["den[0]"] == pytest.approx(14.0)
    assert fixed.explanation["refit_only"]["refit_change"].startswith("gain 1.5 ->")


# --------------------------------------------------------------------------------------------------------
# ARX: the delay and order search
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed, noise", [(10, 0.01), (12, 0.03)])
def test_arx_delay_of_a_second_order_process_within_one_sample(seed, noise):
    """2 e^{-4s} / (30 s^2 + 13 s + 1) and the ARX(2, 2) fitted without the delay: the one-step prediction
    loss cannot tell nk = 5 from 6 or 7 (the first input coefficient K ts^2 / (2 tau_1 tau_2) ~ 0.03 is
    small), the held-out output-error simulation can: the dead time (nk - 1) ts = 4 s within one sample
    (before the output-error scoring: 5 or 6 s on these seeds, measured 2026-12-15)."""
    nominal, data = wrong_delay_case(seed, noise, 4, [30.0, 13.0, 1.0])
    n = data.n
    fit = np.minimum((np.arange(n) * 16) // n, 15) % 2 == 0
    r = refit_arx(nominal.plant, data, fit, ~fit, 25)
    assert r is not None and abs(r.dead_time_change - 4.0) <= data.dt, r.describe()
    assert negative_real_poles(np.r_[r.plant.a, np.zeros(max(0, r.nb - r.na - 1))]).size == 0
    assert r.fit_hold > 94.0


def test_arx_missing_pole_is_named():
    """A second-order process 2 / (30 s^2 + 13 s + 1) (poles 10 s and 3 s) and an ARX(1, 1) fitted to it by
    least squares: the order search adds the missing pole (na >= 2) and says so."""
    from fopidlab.sysid.arx import least_squares_arx

    _, data = wrong_delay_case(4, 0.01, 0, [30.0, 13.0, 1.0])
    nominal = Loop(least_squares_arx(data.u, data.y, 1, 1, 1, data.dt).to_plant())
    n = data.n
    fit = np.minimum((np.arange(n) * 16) // n, 15) % 2 == 0
    r = refit_arx(nominal.plant, data, fit, ~fit, 25)
    assert r is not None and r.na >= 2, r
    assert "more pole(s)" in r.describe()
    assert r.fit_hold > 90.0 and r.rel_improvement > 0.5


def test_arx_with_a_negative_real_pole_is_kept_discrete(tmp_path):
    """The ARX(2, 2) fitted without the delay to a noisy record (seed 8, 5 % noise) has a pole at z = -0.01:
    no continuous equivalent. The diagnosis keeps it discrete (its difference equation scores it), re-fits
    it, names the 4-sample dead time within one sample, and the CLI writes a loadable extended model; a
    ``study: diagnose`` config with that model runs the same way under ``fopidlab run`` (the config would
    refuse the plant for a simulation), with the note; on a record at another sampling time it refuses with
    one line that says why."""
    nominal, data = wrong_delay_case(8, 0.05, 4, [30.0, 13.0, 1.0])
    assert negative_real_poles(nominal.plant.a).size == 1
    model = tmp_path / "m.yaml"
    p = nominal.plant
    model.write_text(
        yaml.safe_dump(
            {"plant": {"type": "arx", "a": p.a, "b": p.b, "ts": p.ts}, "diagnose": {"extensions": CATALOGUE}}
        )
    )
    csv = tmp_path / "d.csv"
    rows = [f"{t},{u},{y}" for t, u, y in zip(data.t, data.u, data.y, strict=True)]
    csv.write_text("t,u,y\n" + "\n".join(rows) + "\n")
    out = tmp_path / "out"
    result = runner.invoke(app, ["diagnose", "--model", str(model), "--data", str(csv), "--out", str(out)])
    assert result.exit_code == 0, result.output
    # the diagnosis itself, read from the command's diagnosis.json (the library call it wraps, not run twice)
    d = json.loads(next(out.rglob("diagnosis.json")).read_text())
    assert d["cause"] == "dead_time" and abs(d["parameters"]["dead_time"] - 4.0) <= data.dt
    assert "kept discrete" in d["selection"][0] and d["fit_after"] > d["fit_before"] + 10.0
    ext = load_config(next(out.rglob("extended_model.yaml"))).loop.plant
    assert isinstance(ext, ArxPlant) and negative_real_poles(ext.a).size == 0
    # a study: diagnose config with that model loads (kept discrete) and fopidlab run says so, as above
    config = tmp_path / "study.yaml"
    study = {"study": "diagnose", "name": "negpole", "plant": {"type": "arx", "a": p.a, "b": p.b, "ts": p.ts},
             "diagnose": {"data": str(csv), "extensions": CATALOGUE}}  # fmt: skip
    config.write_text(yaml.safe_dump(study))
    assert isinstance(load_config(config).loop.plant, ArxPlant)
    ran = runner.invoke(app, ["run", str(config), "--quick", "--out", str(tmp_path / "run")])
    assert ran.exit_code == 0, ran.output
    assert "cause: dead_time" in ran.output and "note: plant: the ARX model has a pole" in ran.output
    assert "kept discrete" in ran.output
    slow = Data(t=data.t * 2, y=data.y, u=data.u, r=None, dt=2.0, kind="open", y_offset=0.0, u_offset=0.0,
                source="dt2")  # fmt: skip
    with pytest.raises(ConfigError, match="only as its own difference equation.*sampled every 2 s"):
        diagnose(nominal, slow)


# --------------------------------------------------------------------------------------------------------
# ARX: the coefficients re-estimated jointly with an effect
# --------------------------------------------------------------------------------------------------------


@functools.cache
def arx_nonlinear_case(seed: int, nonlinearity: str, noise: float = 0.02) -> tuple[Loop, Data]:
    """The issue's ARX situation with a mechanism on top: a process 2 e^{-3s} / (10 s + 1) behind a backlash
    (half-width 0.2) or a dead zone (half-width 0.2) on the held input (dt 1 s, 1000 samples, multilevel
    input in [-1, 1], noise ``noise`` x std(y)), simulated independently
    (:func:`test_diagnosis.true_open_loop`, scipy ``lsim`` on a 20 x finer grid, the nonlinearity on the
    held samples); the user's nominal model is an ARX(2, 2) least-squares fitted to the record *without* an
    input delay."""
    from fopidlab.sysid.arx import least_squares_arx

    rng = np.random.default_rng(zlib.crc32(f"arx_joint|{seed}|{nonlinearity}".encode()))
    dt, N = 1.0, 1000
    u = multilevel(rng, N, (10, 40), 1.0)
    nl = Backlash(H=0.2) if nonlinearity == "backlash" else DeadZone(width=0.2)
    y = true_open_loop(
        Loop(TransferFunctionPlant(num=[2.0], den=[10.0, 1.0], delay=3.0), nonlinearities=[nl]), u, dt
    )
    y = y + rng.normal(0.0, noise * float(np.std(y)), N)
    nominal = Loop(least_squares_arx(u, y, 2, 2, 0, dt).to_plant())
    data = Data(t=np.arange(N) * dt, y=y, u=u, r=None, dt=dt, kind="open", y_offset=0.0, u_offset=0.0,
                source=f"arx_joint/{nonlinearity}/{seed}/{noise}")  # fmt: skip
    return nominal, data


def test_arx_effects_around_the_difference_equation_match_the_engine():
    """Every catalogue effect is either around an ARX's difference equation or part of its structure; the
    joint fit's simulation (the difference equation with the effects around it) equals the engine's
    simulation of the extended model (the ARX's continuous ZOH equivalent in the open-loop kernel) at the
    samples, to 1e-9 of the output's scale: the two are independent implementations of one model."""
    assert set(ARX_AROUND) | set(ARX_STRUCTURE) | set(ARX_NOT_JOINT) == set(EXTENSIONS)
    assert not set(ARX_AROUND) & set(ARX_STRUCTURE) and not set(ARX_NOT_JOINT) & (
        set(ARX_AROUND) | set(ARX_STRUCTURE)
    )
    nominal, data = arx_nonlinear_case(0, "backlash")
    s = DiagnosisSettings()
    sim = ModelSimulator(nominal, data, s)
    plant = ArxPlant(a=[1.0, -1.2, 0.4], b=[0.05, 0.1], ts=1.0, delay_samples=3)
    around = ArxAround(data.u, data.y, fit_blocks(data.n, s), sim.ctx, nominal.controller)
    for effects in (
        {"backlash": 0.15, "saturation": 0.7, "offset": 0.05, "sensor_clip": 1.2},
        {"dead_zone": 0.1, "quantization": 0.05, "input_map": 0.2, "output_map": 0.1, "sensor_quant": 0.02},
        {"sensor_fold": -0.1, "sensor_drift": 1e-3, "offset": -0.02},
    ):
        y_engine = sim.with_plant(plant).run([effects])[0][0]
        np.testing.assert_allclose(
            around.simulate(plant, effects), y_engine, atol=1e-9 * float(np.std(data.y))
        )
    # the output-error fit (analytic Jacobian through the sensor side) recovers an ARX and an offset exactly
    # from a noise-free record of that model: a = [1, -0.9], b = [0.19] at nk = 4 (the ZOH equivalent of
    # 2 e^{-3s}/(10 s + 1) to 3 digits), offset 0.05, behind a backlash 0.15 and a sensor range 1.0
    truth = ArxPlant(a=[1.0, -0.9], b=[0.19], ts=1.0, delay_samples=4)
    effects = {"backlash": 0.15, "offset": 0.05, "sensor_clip": 1.0}
    exact = ArxAround(data.u, around.simulate(truth, effects), around.fit_mask, sim.ctx, nominal.controller)
    score, _, theta, fitted = exact.fit({**effects, "offset": 0.0}, (1, 1, 4), np.array([0.15, -0.85]), 50)
    np.testing.assert_allclose(theta, [0.19, -0.9], atol=1e-8)
    assert fitted["offset"] == pytest.approx(0.05, abs=1e-8) and score < 1e-12


def test_gauss_newton_reaches_the_least_squares_solution():
    """The damped Gauss-Newton of the joint fit on y = exp(-k t), k = 0.3, from k = 0.05: exact data, so the
    minimum is k = 0.3 with zero residual (hand calculation)."""
    t = np.linspace(0.0, 10.0, 50)
    y = np.exp(-0.3 * t)
    z, r = gauss_newton(lambda z: y - np.exp(-z[0] * t), lambda z: (t * np.exp(-z[0] * t))[:, None],
                        np.array([0.05]), 30)  # fmt: skip
    assert z[0] == pytest.approx(0.3, abs=1e-10) and float(r @ r) < 1e-20


@pytest.mark.parametrize("nonlinearity, noise", [("backlash", 0.02), ("dead_zone", 0.02), ("backlash", 0.05)])
def test_arx_joint_refit_names_the_nonlinearity_and_the_dead_time(tmp_path, nonlinearity, noise):
    """The ARX(2, 2) fitted without the delay to a process with a dead time of 3 s and a backlash (or a dead
    zone) of 0.2 (:func:`arx_nonlinear_case`; those values generated the record). The linear structure
    search alone bends its delay and poles around the nonlinearity, and the effect fitted on that re-fitted
    ARX with its coefficients held (the sequential fit) is far off: backlash 0.103, dead zone 0.043 on seed
    0, and main before the joint fit named neither ("unexplained", measured 2026-12-15). With the
    coefficients, delay and orders re-estimated jointly the diagnosis names the nonlinearity within 3 %
    (0.1992, 0.2003) and the dead time within one sample (3 s), the process' single pole, and writes that
    model (seeds 0-3 of both: 8 of 8 within 0.5 % and the dead time exact, docs/case-studies.md). At 5 %
    noise the least-squares ARX(2, 2) has a pole on the negative real axis (z = -0.083): the model is kept
    discrete and the joint fit runs on its re-fitted ARX the same way (main: backlash 0.187 + gain x 1.30,
    no dead time)."""
    nominal, data = arx_nonlinear_case(0, nonlinearity, noise)
    d = diagnose(nominal, data)  # the whole catalogue: friction competes with an input-side effect
    assert isinstance(d.cause, list) and set(d.cause) == {nonlinearity, "dead_time"}, (d.cause, d.steps)
    assert d.parameters[nonlinearity] == pytest.approx(0.2, rel=0.03)
    assert abs(d.parameters["dead_time"] - 3.0) <= data.dt
    assert d.explanation["chosen"] == "both" and d.verdict == "cause"
    assert d.refit["joint"] and d.refit["structure"]["na"] == 1  # the process' one pole
    sequential = d.refit["sequential"]["parameters"][nonlinearity]
    assert abs(sequential - 0.2) > 0.25 * 0.2, sequential
    if negative_real_poles(nominal.plant.a).size:
        assert noise == 0.05 and "kept discrete" in d.steps[0] and d.fit_after > 94.0
        return
    assert d.fit_after > 97.0 > d.explanation["as_given"]["fit_heldout"] + 10.0
    if nonlinearity == "backlash":
        write_outputs(d, tmp_path, "arx_backlash")
        loop = load_config(tmp_path / "extended_model.yaml").loop
        assert isinstance(loop.plant, ArxPlant) and loop.plant.a == pytest.approx(d.refit["a"])
        assert [nl.H for nl in loop.nonlinearities] == pytest.approx([d.parameters["backlash"]])
        # diagnose.refit.fix: [delay] keeps the re-fit's delay in the joint fit too
        s = DiagnosisSettings()
        fit = fit_blocks(data.n, s)
        arx = refit_arx(nominal.plant, data, fit, ~fit, s.max_lag, ("delay",))
        ctx = ModelSimulator(nominal, data, s).ctx
        joint = joint_arx(arx, data, fit, ctx, {"backlash": 0.1}, nominal.controller, ("delay",))
        assert joint.plant.delay_samples == arx.nk == 0 and joint.delays == [0]


# --------------------------------------------------------------------------------------------------------
# the diagnose.refit key
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "section, message",
    [
        ("refit: 3", "diagnose.refit: must be true, false or a mapping"),
        ("refit: {bogus: 1}", "diagnose.refit.bogus: unknown key (allowed: enabled, fix)"),
        ("refit: {enabled: yes please}", "diagnose.refit.enabled: must be true or false"),
        ("refit: {fix: den}", "diagnose.refit.fix: must be a list of parameter names"),
        (
            "refit: {fix: [gain, tau]}",
            "m.yaml:4: diagnose.refit.fix[1]: unknown parameter 'tau' for a transfer_function plant "
            "(one of gain, den[0])",
        ),
    ],
)
def test_refit_key_errors_name_the_field(tmp_path, section, message):
    """Schema errors of ``diagnose.refit``: one line, the field (and, for a parameter the plant does not
    have, the line and the allowed names), exit 2."""
    model = tmp_path / "m.yaml"
    plant = "plant: {type: transfer_function, num: [2.0], den: [5.0, 1.0]}"
    model.write_text(f"{plant}\ndiagnose:\n  max_lag: 20\n  {section}\n")
    csv = tmp_path / "d.csv"
    csv.write_text("t,u,y\n" + "\n".join(f"{k * 0.5},{float(k > 5)},{0.01 * k}" for k in range(80)) + "\n")
    result = runner.invoke(
        app, ["diagnose", "--model", str(model), "--data", str(csv), "--out", str(tmp_path)]
    )
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("fopidlab: error:") and message in lines[0], lines


def test_refit_off_leaves_the_model_as_given():
    """``refit: false``: no joint candidate, the structural answer of the model as given (the partial dead
    time of the first-order case above)."""
    nominal, data, _ = tf_case(0, 0.02, (10.0, 1.0), 4.0, "first_order")
    d = diagnose(nominal, data, parse_diagnose_section({"refit": False, "extensions": CATALOGUE}))
    assert d.refit is None and d.explanation == {}
    assert not any(c.plant is not None for c in d.candidates)


@pytest.mark.slow
def test_wrong_structure_sweep():
    """Seeds 20-23 x noise 1 %, 3 %, 5 %: a first-order model fitted without the dead time (2 e^{-4s} /
    (10 s + 1)) gets dead_time within one sample; an FOPDT fitted to a second-order process gets a lag (the
    missing pole) within 15 %; the ARX(2, 2) fitted without the delay to the second-order process with 4
    samples of dead time gets it within one sample."""
    for seed in (20, 21, 22, 23):
        for noise in (0.01, 0.03, 0.05):
            nominal, data, _ = tf_case(seed, noise, (10.0, 1.0), 4.0, "first_order")
            d = diagnose(nominal, data)
            assert d.cause == "dead_time" and abs(d.parameters["dead_time"] - 4.0) <= 1.0, (seed, noise)
            nominal, data, _ = tf_case(seed, noise, (40.0, 14.0, 1.0), 0.0, "fopdt")
            d = diagnose(nominal, data)
            assert d.cause == "lag", (seed, noise, d.steps)
            taus = sorted([d.parameters["lag"], d.refit["parameters"]["den[0]"]])
            assert taus == pytest.approx([4.0, 10.0], rel=0.15), (seed, noise, taus)
            nominal, data = wrong_delay_case(seed, noise, 4, [30.0, 13.0, 1.0])
            d = diagnose(nominal, data)
            assert d.cause == "dead_time" and abs(d.parameters["dead_time"] - 4.0) <= 1.0, (seed, noise)
