"""Model-discrepancy diagnosis (fopidlab.diagnosis, ``fopidlab diagnose``, ``study: diagnose``).

Hidden-effect tests. Each case draws, from its seed (``numpy.random.default_rng``, no global state), the size
of a hidden effect (dead time, extra lag, backlash, dead zone, saturation or gain error), simulates the *true*
plant -- the nominal model plus that effect -- and hands fopidlab only the nominal model and the "measured"
record: the true output plus Gaussian noise of 1 % of its standard deviation, quantized to 0.2 % of its
range. The truth is simulated independently of the diagnosis' own simulators: open loop by scipy's ``lsim``
on a 20 x finer zero-order-hold grid (the dead time a shift on that grid), closed loop by
:func:`fopidlab.sim.engine.simulate` at a 40 x finer step (the diagnosis runs the engine with a plant per
candidate at a 10 x finer step). The diagnosis must name the cause and estimate its parameter within the
stated tolerance (the issue's: a dead time within one sample or 10 %, whichever is larger; a backlash H
within 20 %).

Plants and loops (reference values):

* the DC servo of Dakua & Pati (2024) eq. 21 (``DcMotorPlant`` defaults, Table 1 with B = 0.0225), dead time
  L = 0.01 s (sec. 2.5), open loop from a multilevel input, and closed with the Table 7 ISE-row PID
  (K_P = 75, K_I = 0, K_D = 56.228, N_F = 1000, derivative on the measurement: papers/README.md) with the
  Fig. 13 backlash k = 1, H = 0.05, unit step;
* the neonatal incubator of Sousa & Barreto eq. 30 (ARX at Ts = 1000 s, a = [1, -1.5483, 0.5580],
  b = [0.0044, 0.0455, -0.0474]), open loop from a multilevel input sampled every 100 s, and closed with the
  Table II discrete FOPID (k_p = 0.0063584, k_i = 0.084473, k_d = 0.098577, lambda = 0.97507, mu = 0.6848;
  T_c = 100 s, M = 5, w_c = 0.0022266 rad/s: sec. VI, VII-A) and set point 36.1 degC (sec. VI); its MCU
  limits (command in [0, 255], A/D step 0.1 degC, six decimals) are the choices of
  configs/incubator_table2.yaml.

Effect sizes are drawn from ranges where the effect changes the record by several times the noise (a
"meaningful" size); the null case (no effect) must give ``none``. The >= 30-case confusion table over all
four scenarios is ``test_confusion_table`` (slow); the fast suite runs one seeded case per effect and
scenario.
"""

from __future__ import annotations

import functools
import json
import math
import zlib
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
import yaml
from conftest import REALDATA, REPO
from typer.testing import CliRunner

from benchmarks.diagnosis_sweep import multilevel  # levels uniform in [-amp, amp], random holds
from fopidlab.cli import app
from fopidlab.config import load_config
from fopidlab.diagnosis import (
    Data,
    DiagnosisSettings,
    RetuneSettings,
    autocorrelation,
    cross_correlation,
    diagnose,
    extended_loop,
    load_data,
    nrmse_fit,
    residual_tests,
    simulate_closed_loop,
)
from fopidlab.diagnosis.extensions import default_catalogue
from fopidlab.errors import ConfigError
from fopidlab.models.controllers import FOPID, PID
from fopidlab.models.discrete import DiscreteFOPID
from fopidlab.models.nonlinearities import Backlash, DeadZone, Saturation
from fopidlab.models.plants import ArxPlant, DcMotorPlant, TransferFunctionPlant
from fopidlab.sim.engine import Loop, SimulationSettings, simulate, simulate_open_loop

runner = CliRunner()
#: the tests that share diagnosed_case's seeded cases: on one pytest-xdist worker, so each is diagnosed once
same_cases = pytest.mark.xdist_group("diagnosis_seeded_servo_open")
#: the closed-loop cases share nothing with the open-loop ones: a group of their own (a worker need not run
#: all ~50 s of seeded diagnoses in one piece while the other one idles at the end of `make test`)
same_closed_cases = pytest.mark.xdist_group("diagnosis_seeded_servo_closed")

EFFECTS = ("dead_time", "lag", "backlash", "dead_zone", "saturation", "gain")
#: the default catalogue but the friction family, for the first-order and ARX records of thermal-type
#: processes below (the output-side effects, the wrong dead time): a friction is a force-to-velocity stage's
#: effect (its tests: test_diagnosis_friction, test_diagnosis_stribeck, and the servo cases here, which keep
#: the whole catalogue), and each friction candidate runs the engine's closed loop at 10 sub-steps: ~1/3 to
#: 3/4 of such a diagnosis' CPU, the same verdicts and numbers (2026-12-24). The slow sweeps keep it all.
NO_FRICTION = DiagnosisSettings(
    extensions=tuple(e for e in default_catalogue() if e not in ("friction", "stribeck", "stribeck_velocity"))
)


# --------------------------------------------------------------------------------------------------------
# the hidden-effect generator
# --------------------------------------------------------------------------------------------------------


def incubator_plant() -> ArxPlant:
    """Sousa & Barreto eq. 30."""
    return ArxPlant(a=[1.0, -1.5483, 0.5580], b=[0.0044, 0.0455, -0.0474], ts=1000.0)


def incubator_controller() -> DiscreteFOPID:
    """Sousa & Barreto Table II, T_c = 100 s, M = 5, w_c = 0.0022266 rad/s; MCU limits of
    configs/incubator_table2.yaml."""
    return DiscreteFOPID(
        kp=0.0063584,
        ki=0.084473,
        kd=0.098577,
        lam=0.97507,
        mu=0.6848,
        T=100.0,
        M=5,
        wc=0.0022266,
        u_min=0.0,
        u_max=255.0,
        adc_step=0.1,
        decimals=6,
    )


def servo_pid() -> PID:
    """Dakua & Pati Table 7, ISE row, derivative on the measurement (papers/README.md)."""
    return PID(kp=75.0, ki=0.0, kd=56.228, N_F=1000.0, derivative_on="measurement")


#: scenario -> record layout and the effect ranges (gain: a factor 1 + x or 1 / (1 + x), x in the range)
SCENARIOS: dict[str, dict] = {
    "servo_open": dict(
        kind="open",
        dt=0.1,
        N=2000,
        hold=(20, 80),
        amp=1.0,
        ranges=dict(
            dead_time=(0.5, 2.0),
            lag=(1.0, 4.0),
            backlash=(0.08, 0.3),
            dead_zone=(0.1, 0.4),
            saturation=(0.4, 0.75),
            gain=(0.25, 0.5),
        ),
    ),
    "incubator_open": dict(
        kind="open",
        dt=100.0,
        N=800,
        hold=(10, 40),
        amp=10.0,
        ranges=dict(
            dead_time=(300.0, 2000.0),
            lag=(500.0, 3000.0),
            backlash=(1.0, 3.0),
            dead_zone=(1.0, 4.0),
            saturation=(4.0, 7.5),
            gain=(0.25, 0.5),
        ),
    ),
    "servo_closed": dict(
        kind="closed",
        dt=0.01,
        N=2001,
        amplitude=1.0,
        ranges=dict(
            dead_time=(0.05, 0.15),
            lag=(0.05, 0.15),
            backlash=(0.1, 0.25),
            dead_zone=(1.0, 5.0),
            saturation=(10.0, 30.0),
            gain=(0.25, 0.5),
        ),
    ),
    # The incubator loop's heater command is saturated at 255 for the whole rise and then sits at one level
    # (~140 for 36.1 degC): a dead zone acts there as a gain error at that one level, as on a single-step open
    # loop, so it is not among this scenario's hidden effects (the diagnosis still tries it).
    "incubator_closed": dict(
        kind="closed",
        dt=100.0,
        N=301,
        amplitude=36.1,
        effects=("dead_time", "lag", "backlash", "saturation", "gain"),
        ranges=dict(
            dead_time=(150.0, 600.0),
            lag=(150.0, 600.0),
            backlash=(5.0, 20.0),
            saturation=(160.0, 230.0),
            gain=(0.25, 0.5),
        ),
    ),
}


def nominal_loop(scenario: str) -> Loop:
    if scenario == "servo_open":
        return Loop(DcMotorPlant(delay=0.01))
    if scenario == "incubator_open":
        return Loop(incubator_plant())
    if scenario == "servo_closed":
        return Loop(DcMotorPlant(delay=0.01), servo_pid(), [Backlash(H=0.05, k=1.0)])
    return Loop(incubator_plant(), incubator_controller())


def true_open_loop(loop: Loop, u: np.ndarray, dt: float, fine: int = 20) -> np.ndarray:
    """Reference simulation independent of fopidlab's discretization: scipy ``lsim`` of the plant's transfer
    function on a ``fine`` x finer grid with the input held (ZOH), the dead time a shift on that grid, the
    input nonlinearities applied to the held samples."""
    v = np.asarray(u, dtype=float)
    for nl in loop.nonlinearities:
        v = nl(v)
    num, den = loop.plant.transfer_function()
    h = dt / fine
    vf = np.repeat(v, fine)
    shift = int(round(loop.plant.delay / h))
    vf = np.concatenate([np.zeros(shift), vf])[: vf.size]
    _, yf, _ = scipy.signal.lsim((num, den), vf, np.arange(vf.size) * h, interp=False)
    return yf[::fine][: u.size]


def true_closed_loop(loop: Loop, N: int, dt: float, amplitude: float, fine: int = 40) -> np.ndarray:
    st = SimulationSettings(t_final=(N - 1) * dt, dt=dt / fine, reference="step", amplitude=amplitude)
    out = simulate(loop, None, st, full=True)
    pos = np.searchsorted(out.t_rec, np.arange(N) * dt - 1e-6 * dt / fine)
    return out.y_rec[0, pos]


def case_seed(scenario: str, effects: tuple[str, ...], seed: int) -> int:
    return zlib.crc32(f"{scenario}|{'+'.join(effects)}|{seed}".encode())


def make_case(scenario: str, effects: tuple[str, ...], seed: int) -> tuple[Loop, Data, dict[str, float]]:
    """(nominal loop, measured record, hidden truth {effect: size}) for one seeded case."""
    rng = np.random.default_rng(case_seed(scenario, effects, seed))
    cfg = SCENARIOS[scenario]
    nominal = nominal_loop(scenario)
    truth = {}
    for e in effects:
        lo, hi = cfg["ranges"][e]
        v = float(rng.uniform(lo, hi))
        if e == "gain":
            v = 1.0 + v if rng.random() < 0.5 else 1.0 / (1.0 + v)
        truth[e] = v
    true_loop, _ = extended_loop(nominal, truth)
    N, dt = cfg["N"], cfg["dt"]
    u = r = None
    if cfg["kind"] == "open":
        u = multilevel(rng, N, cfg["hold"], cfg["amp"])
        y = true_open_loop(true_loop, u, dt)
    else:
        y = true_closed_loop(true_loop, N, dt, cfg["amplitude"])
        r = np.full(N, cfg["amplitude"])
    noisy = y + rng.normal(0.0, 0.01 * float(np.std(y)), N)
    q = 0.002 * float(np.ptp(y))
    data = Data(
        t=np.arange(N) * dt,
        y=q * np.round(noisy / q),
        u=u,
        r=r,
        dt=dt,
        kind=cfg["kind"],
        y_offset=0.0,
        u_offset=0.0,
        source=f"{scenario}/{'+'.join(effects) or 'none'}/{seed}",
    )
    return nominal, data, truth


def tolerance_ok(name: str, true: float, est: float, dt: float) -> bool:
    """The issue's tolerances (dead time: one sample or 10 %, backlash H: 20 %) and this file's for the rest
    (lag 15 %, gain 5 %, dead zone 15 %, saturation 10 %)."""
    err = abs(est - true)
    if name == "dead_time":
        return err <= max(dt, 0.1 * true)
    rel = {"backlash": 0.20, "lag": 0.15, "gain": 0.05, "dead_zone": 0.15, "saturation": 0.10}[name]
    return err <= rel * abs(true)


def _cause_set(cause) -> set[str]:
    return {cause} if isinstance(cause, str) else set(cause)


# --------------------------------------------------------------------------------------------------------
# simulators: exact against independent references
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_open_loop_simulator_is_exact(hold):
    """ZOH: exact against lsim on a 20 x finer held grid with a fractional dead time (2.35 samples, a
    multiple of the fine step). FOH: against lsim with linear interpolation of the input (dead time 2
    samples)."""
    rng = np.random.default_rng(3)
    dt, N = 0.1, 400
    u = multilevel(rng, N, (5, 30), 1.0)
    u[:5] = 0.0  # at rest: no jump at t = 0 (where a held and an interpolated input differ by convention)
    # ZOH: a fractional dead time is exact; FOH: exact for whole samples (a fractional one is interpolated)
    plant = DcMotorPlant(delay=0.235 if hold == "zoh" else 0.2)
    y = simulate_open_loop([Loop(plant)], u, dt, hold).y[0]
    if hold == "zoh":
        ref = true_open_loop(Loop(plant), u, dt)
    else:
        num, den = plant.transfer_function()
        fine = 20
        tf = np.arange((N - 1) * fine + 1) * dt / fine
        uf = np.interp(tf - plant.delay, np.arange(N) * dt, u, left=0.0)
        ref = scipy.signal.lsim((num, den), uf, tf)[1][::fine]
    assert np.max(np.abs(y - ref)) <= 1e-6 * np.max(np.abs(ref))


def test_open_loop_biproper_plant_from_the_first_sample():
    """The incubator's ARX (S&B eq. 30, b0 != 0: the output jumps with the held input) without dead time,
    input nonzero from the first sample: y(0) = D u(0), as lsim on the 20 x finer held grid."""
    rng = np.random.default_rng(4)
    u = 50.0 + multilevel(rng, 200, (3, 12), 40.0)
    loop = Loop(incubator_plant())
    y = simulate_open_loop([loop], u, 100.0, "zoh").y[0]
    ref = true_open_loop(loop, u, 100.0)
    assert abs(y[0]) > 0.1 and np.max(np.abs(y - ref)) <= 1e-6 * np.max(np.abs(ref))


@pytest.mark.parametrize(
    "loop",
    [
        Loop(DcMotorPlant(delay=0.01), servo_pid(), [Backlash(H=0.05)]),
        Loop(
            DcMotorPlant(delay=0.037),
            PID(kp=20.0, ki=1.0, kd=10.0),
            [Saturation(limit=50.0), Backlash(H=0.05)],
        ),
        Loop(
            DcMotorPlant(delay=0.01),
            FOPID(kp=3.8581, ki=0.6937, lam=0.0058, kd=75.0, mu=0.9998),
            [Backlash(H=0.05)],
        ),
        Loop(DcMotorPlant(delay=0.0005), PID(kp=20.0, ki=1.0, kd=10.0), [DeadZone(width=0.5)]),
    ],
    ids=["pid_measurement", "pid_error_saturation", "fopid_eq59", "short_delay"],
)
def test_closed_loop_record_simulation_matches_simulate(loop):
    """The record simulation (the engine with a plant and a chain per candidate, the reference as a sequence
    of record samples) is the computation of fopidlab.sim.engine.simulate of the loop alone: agreement to
    round-off. The FOPID is Dakua & Pati eq. 59."""
    dt, sub, N = 0.01, 10, 801
    out = simulate(
        loop, None, SimulationSettings(t_final=(N - 1) * dt, dt=dt / sub, amplitude=1.0), full=True
    )
    y, u = simulate_closed_loop([loop, loop], np.ones(N), dt, sub)
    assert np.max(np.abs(y[0] - out.y_rec[0, ::sub])) < 1e-9
    assert np.max(np.abs(u[1] - out.u_rec[0, ::sub])) < 1e-9 * np.max(np.abs(out.u_rec))


# --------------------------------------------------------------------------------------------------------
# metrics and residual tests
# --------------------------------------------------------------------------------------------------------


def test_nrmse_fit_is_matlab_compare():
    """MATLAB compare: 100 (1 - ||y - yhat|| / ||y - mean(y)||); a perfect model 100 %, the mean 0 %."""
    y = np.array([0.0, 1.0, 2.0, 3.0])
    assert nrmse_fit(y, y) == 100.0
    assert nrmse_fit(y, np.full(4, 1.5)) == pytest.approx(0.0)
    assert nrmse_fit(y, y + 0.5) == pytest.approx(100.0 * (1.0 - 1.0 / math.sqrt(5.0)))


def test_residual_tests_white_and_delayed():
    """White residuals independent of the input stay inside the 99 % band 2.58/sqrt(N) (MATLAB resid); a
    residual made of the input 3 samples earlier shows up at lag +3 of the cross-correlation."""
    rng = np.random.default_rng(11)
    N = 4000
    u = rng.normal(size=N)
    e = rng.normal(size=N)
    rt = residual_tests(e, u, 25, "open")
    assert rt["bound_99"] == pytest.approx(2.58 / math.sqrt(N))
    assert len(rt["autocorrelation_outside"]) <= 1 and len(rt["cross_correlation_outside"]) <= 1
    e2 = np.concatenate([np.zeros(3), u[:-3]]) + 0.1 * e
    ccf = cross_correlation(e2, u, 10)
    assert int(np.argmax(ccf)) - 10 == 3 and ccf.max() > 0.9
    assert autocorrelation(e, 5)[0] == pytest.approx(1.0)
    rt2 = residual_tests(e2, u, 25, "open")
    assert not rt2["independent_of_past_input"]
    assert any("recent inputs" in h for h in rt2["suggestions"])


# --------------------------------------------------------------------------------------------------------
# hidden effects (fast suite: one seeded case per scenario and effect)
# --------------------------------------------------------------------------------------------------------


@functools.cache
def diagnosed_case(scenario: str, effects: tuple[str, ...], seed: int):
    """(nominal, data, truth, diagnose(nominal, data)) of :func:`make_case`, computed once per worker: the
    same seeded case is checked by several tests (hidden effect, profile interval, extended model); the
    diagnosis is deterministic and the tests only read it."""
    nominal, data, truth = make_case(scenario, effects, seed)
    return nominal, data, truth, diagnose(nominal, data)


def _check_case(scenario: str, effects: tuple[str, ...], seed: int = 0):
    nominal, data, truth, d = diagnosed_case(scenario, effects, seed)
    assert _cause_set(d.cause) == (set(effects) or {"none"}), (truth, d.cause, d.parameters, d.steps)
    for name, true in truth.items():
        assert tolerance_ok(name, true, d.parameters[name], data.dt), (name, true, d.parameters[name])
    if effects:
        assert d.fit_after > d.fit_before
    else:
        assert d.parameters == {} and d.fit_after == d.fit_before
    return d, truth


@same_cases
@pytest.mark.parametrize("effect", EFFECTS)
def test_hidden_effect_servo_open_loop(effect):
    _check_case("servo_open", (effect,))


@same_closed_cases
@pytest.mark.parametrize("effect", EFFECTS)
def test_hidden_effect_servo_closed_loop(effect):
    d, _ = _check_case("servo_closed", (effect,))
    if effect == "backlash":  # the nominal loop has Fig. 13's backlash: the extension re-estimates its H
        assert [nl.type_name for nl in d.extended.nonlinearities] == ["backlash"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hidden_effect_incubator_open_loop(seed):
    """The effect itself is drawn from the seed (as the issue's tests do)."""
    effect = EFFECTS[np.random.default_rng(seed + 100).integers(len(EFFECTS))]
    _check_case("incubator_open", (effect,), seed)


@pytest.mark.parametrize("effect", ["dead_time", "saturation", "gain"])
def test_hidden_effect_incubator_closed_loop(effect):
    d, truth = _check_case("incubator_closed", (effect,))
    if effect == "dead_time":  # the incubator's measured-vs-simulated question: step numbers before/after
        st = d.metrics["step"]
        assert abs(st["extended"]["overshoot_pct"] - st["measured"]["overshoot_pct"]) < abs(
            st["nominal"]["overshoot_pct"] - st["measured"]["overshoot_pct"]
        )


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_null_case_is_none(scenario):
    """The nominal model explains the record up to noise: no false alarm."""
    d, _ = _check_case(scenario, ())
    assert d.cause == "none" and d.verdict == "none" and d.residual_nominal["passes"]
    assert d.residual_nominal["white"] or len(d.residual_nominal["autocorrelation_outside"]) <= 3


@pytest.mark.parametrize(
    "scenario, effects",
    [("servo_open", ("dead_time", "dead_zone")), ("incubator_open", ("backlash", "dead_time"))],
)
def test_two_effects_found_by_forward_selection(scenario, effects):
    d, truth = _check_case(scenario, effects, seed=1)
    assert isinstance(d.cause, list) and len(d.cause) == 2


@pytest.mark.slow
def test_confusion_table():
    """>= 30 seeded cases over all four scenarios: the cause is right in >= 90 % of them, ``none`` is never
    claimed for a meaningful effect nor an effect for a null case. Prints the confusion table."""
    pairs = [
        ("dead_time", "dead_zone"),
        ("backlash", "dead_time"),
        ("lag", "saturation"),
        ("dead_time", "gain"),
    ]
    rows = []
    for scenario in SCENARIOS:
        for seed in (10, 11):
            hidden = SCENARIOS[scenario].get("effects", EFFECTS)
            ok_pairs = [pr for pr in pairs if set(pr) <= set(hidden)]
            for effects in [(), *((e,) for e in hidden), ok_pairs[seed % len(ok_pairs)]]:
                nominal, data, truth = make_case(scenario, effects, seed)
                d = diagnose(nominal, data)
                true = "+".join(sorted(effects)) or "none"
                found = "+".join(sorted(_cause_set(d.cause)))
                est_ok = all(
                    n in d.parameters and tolerance_ok(n, v, d.parameters[n], data.dt)
                    for n, v in truth.items()
                )
                rows.append((scenario, true, found, est_ok))
    table: dict[tuple[str, str], int] = {}
    for _, true, found, _ in rows:
        table[(true, found)] = table.get((true, found), 0) + 1
    print("\nconfusion (true -> found: count)")
    for (true, found), n in sorted(table.items()):
        print(f"  {true:22s} -> {found:22s} {n}")
    right = sum(t == f for _, t, f, _ in rows)
    assert len(rows) >= 30
    assert right >= 0.9 * len(rows)
    assert not [r for r in rows if r[1] != "none" and r[2] == "none"]
    assert not [r for r in rows if r[1] == "none" and r[2] != "none"]
    assert sum(ok for *_, ok in rows) >= 0.9 * len(rows)  # parameters within tolerance


# --------------------------------------------------------------------------------------------------------
# data validation: one clear line, exit 2
# --------------------------------------------------------------------------------------------------------


def _write_csv(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


@pytest.fixture
def model_file(tmp_path: Path) -> Path:
    p = tmp_path / "model.yaml"
    p.write_text("plant: {type: transfer_function, num: [2.0], den: [5.0, 1.0]}\n")
    return p


def _good_rows(n: int = 60) -> list[str]:
    return [f"{k * 0.5},{1.0 if k >= 5 else 0.0},{0.0}" for k in range(n)]


@pytest.mark.parametrize(
    "header, rows, message",
    [
        ("t,v,y", _good_rows(), "missing column(s) u"),
        ("t,u,y", [*_good_rows(59), "29.5,1.0,nan"], "missing value (NaN)"),
        ("t,u,y", [*_good_rows(59), "29.5,1.0,abc"], "non-numeric value 'abc'"),
        ("t,u,y", [*_good_rows(30), "14.0,1.0,0.0", *_good_rows(60)[31:]], "not strictly increasing"),
        ("t,u,y", [*_good_rows(30), *[f"{k * 0.5 + 3.0},1.0,0.0" for k in range(30, 60)]], "irregular time"),
        ("t,u,y", _good_rows(20), "too few samples (20)"),
    ],
    ids=["missing_column", "nan", "non_numeric", "non_monotonic", "irregular", "too_few"],
)
def test_bad_data_exit_2_one_line(tmp_path, model_file, header, rows, message):
    _assert_diagnose_refuses(tmp_path, model_file, header, rows, message)


def _assert_diagnose_refuses(tmp_path: Path, model_file: Path, header: str, rows: list[str], message: str):
    """``fopidlab diagnose`` on this CSV: exit 2 and one line ``fopidlab: error: ...`` containing message."""
    data = _write_csv(tmp_path / "data.csv", header, rows)
    result = runner.invoke(
        app, ["diagnose", "--model", str(model_file), "--data", str(data), "--out", str(tmp_path / "out")]
    )
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("fopidlab: error:"), result.output
    assert message in lines[0]


def test_closed_loop_data_need_r(tmp_path):
    """A model with a controller means closed-loop data: r is required (u alone is not enough)."""
    data = _write_csv(tmp_path / "d.csv", "t,u,y", _good_rows())
    with pytest.raises(ConfigError, match=r"missing column\(s\) r"):
        load_data(data, "closed")


def test_jitter_is_resampled(tmp_path):
    """Sample-time jitter below 5 % (TCLab's 0.99-1.01 s) is tolerated: the record goes onto a uniform
    grid, the input held so its steps stay steps."""
    t = np.arange(80) * 1.0 + np.where(np.arange(80) % 3 == 1, 0.01, 0.0)
    rows = [f"{tk},{1.0 if k >= 10 else 0.0},{0.1 * k}" for k, tk in enumerate(t)]
    d = load_data(_write_csv(tmp_path / "j.csv", "t,u,y", rows), "open")
    assert d.resampled and d.jitter == pytest.approx(0.01, abs=1e-9)
    assert d.dt == pytest.approx(79.01 / 79.0) and np.all(np.diff(d.t) > 0)
    assert set(np.unique(d.u)) == {0.0, 1.0}


def test_columns_and_offsets(tmp_path):
    rows = [f"{k},{50.0 if k >= 3 else 0.0},{21.0 + 0.01 * k},x" for k in range(60)]
    p = _write_csv(tmp_path / "c.csv", "Time,Q1,T1,label", rows)
    s = DiagnosisSettings(columns={"t": "Time", "u": "Q1", "y": "T1"}, y_offset="initial", u_offset=10.0)
    d = load_data(p, "open", s)
    assert d.y_offset == pytest.approx(21.01)  # mean of the 3 samples before the first input change
    assert d.u[0] == -10.0 and d.u[-1] == 40.0


# --------------------------------------------------------------------------------------------------------
# CLI, outputs, extended model, study
# --------------------------------------------------------------------------------------------------------


def _export_case(
    tmp_path: Path, scenario: str, effects: tuple[str, ...], seed: int = 0
) -> tuple[Path, Path, dict]:
    nominal, data, truth = make_case(scenario, effects, seed)
    from fopidlab.diagnosis import loop_to_dict

    model = tmp_path / "model.yaml"
    model.write_text(yaml.safe_dump({"name": scenario, **json.loads(json.dumps(loop_to_dict(nominal)))}))
    cols = {"t": data.t, "y": data.y}
    if data.kind == "open":
        cols["u"] = data.u
    else:
        cols["r"] = data.r
    csv = tmp_path / "data.csv"
    np.savetxt(csv, np.column_stack(list(cols.values())), delimiter=",", header=",".join(cols), comments="")
    return model, csv, truth


@same_cases
def test_open_loop_outputs(tmp_path):
    """The files of a diagnosis (what ``fopidlab diagnose`` writes: :func:`write_outputs` on its result) for
    the servo_open backlash case, diagnosed once per worker (``diagnosed_case``, shared with
    test_hidden_effect_servo_open_loop[backlash]); the command's own wiring (model and CSV loading, the
    printed cause, diagnosis.json) is tested by test_fractional_commands.py::test_diagnose_a_fractional_model,
    test_diagnosis_refit.py::test_arx_with_a_negative_real_pole_is_kept_discrete, test_diagnosis_records.py
    and test_extended_model_reproduces_the_diagnosis below."""
    from fopidlab.diagnosis import write_outputs

    nominal, data, truth, diag = diagnosed_case("servo_open", ("backlash",), 0)
    out = tmp_path / "out"
    summary = write_outputs(diag, out, "servo_open")
    d = json.loads((out / "diagnosis.json").read_text())
    assert d["cause"] == summary["cause"]
    for key in ("cause", "parameters", "fit_before", "fit_after", "gain", "candidates", "residual_tests"):
        assert key in d
    assert d["cause"] == "backlash"
    assert d["parameters"]["backlash"] == pytest.approx(truth["backlash"], rel=0.2)
    assert d["gain"] == pytest.approx(d["fit_after"] - d["fit_before"])
    # the whole default catalogue (all but the opt-in fractional_order) was tried on the model as given (and
    # again with the model re-fitted; sensor_lag is the same record as lag: not simulated separately; the
    # Stribeck companions stribeck, stribeck_velocity are fitted only on top of a friction found)
    as_given = [c for c in d["candidates"] if not c["on_top_of"] and not c["refit"]]
    assert len(as_given) == len(default_catalogue()) - 3
    for name in ("report.md", "compare.png", "residuals.png", "candidates.png", "extended_model.yaml"):
        assert (out / name).stat().st_size > 0
    assert "backlash" in (out / "report.md").read_text()
    cfg = load_config(out / "extended_model.yaml")  # loadable by fopidlab simulate / run
    assert [nl.type_name for nl in cfg.loop.nonlinearities] == ["backlash"]
    assert cfg.loop.nonlinearities[0].H == pytest.approx(d["parameters"]["backlash"])
    sim = runner.invoke(app, ["simulate", str(out / "extended_model.yaml"), "--out", str(tmp_path / "sim")])
    assert sim.exit_code == 0, sim.output


@same_closed_cases
def test_extended_model_reproduces_the_diagnosis(tmp_path):
    """Closed loop: ``fopidlab simulate`` on extended_model.yaml gives the diagnosis' extended prediction
    (the in-process diagnosis of the same case: ``diagnosed_case``, shared with
    test_hidden_effect_servo_closed_loop[dead_time] on its worker)."""
    model, csv, truth = _export_case(tmp_path, "servo_closed", ("dead_time",))
    out = tmp_path / "out"
    result = runner.invoke(app, ["diagnose", "--model", str(model), "--data", str(csv), "--out", str(out)])
    assert result.exit_code == 0, result.output
    d = json.loads((out / "diagnosis.json").read_text())
    assert d["cause"] == "dead_time"
    cfg = load_config(out / "extended_model.yaml")
    assert cfg.loop.plant.delay == pytest.approx(0.01 + d["parameters"]["dead_time"])
    sim = simulate(cfg.loop, None, cfg.settings, full=True)
    y_yaml = sim.y_rec[0, :: int(round(0.01 / cfg.settings.dt))]
    nominal, data, _, diag = diagnosed_case("servo_closed", ("dead_time",), 0)
    assert np.max(np.abs(y_yaml[: data.n] - diag.y_extended)) < 1e-6
    rt = d["retune"]  # re-tuned by the tuning study on the extended model, never worse than the nominal
    assert rt is not None and (out / "retune" / "results.csv").exists()
    assert rt["cost_retuned_controller"] <= rt["cost_nominal_controller"]


def test_study_diagnose_config(tmp_path):
    """``study: diagnose`` in a config, run by ``fopidlab run``; the data path relative to the config; its
    ``extensions`` (the linear effects and the input nonlinearities: the whole catalogue on this record is
    test_hidden_effect_incubator_open_loop's) and ``max_effects`` keys."""
    model, csv, truth = _export_case(tmp_path, "incubator_open", ("gain",))
    doc = yaml.safe_load(model.read_text())
    catalogue = ["dead_time", "lag", "gain", "offset", "backlash", "dead_zone", "saturation"]
    diag = {"data": csv.name, "max_effects": 1, "extensions": catalogue}
    doc.update({"name": "inc", "study": "diagnose", "diagnose": diag})
    cfg_path = tmp_path / "diag.yaml"
    cfg_path.write_text(yaml.safe_dump(doc))
    result = runner.invoke(app, ["run", str(cfg_path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    d = json.loads((tmp_path / "o" / "diagnosis.json").read_text())
    assert d["cause"] == "gain" and d["parameters"]["gain"] == pytest.approx(truth["gain"], rel=0.05)
    assert d["settings"]["extensions"] == catalogue and d["settings"]["max_effects"] == 1


def test_diagnose_section_errors(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text(
        "plant: {type: transfer_function, num: [1], den: [1, 1]}\ndiagnose:\n  extensions: [stiction]\n"
    )
    result = runner.invoke(app, ["diagnose", "--model", str(p), "--data", "x.csv"])
    assert result.exit_code == 2
    # (friction and its Stribeck curve are catalogue entries since issue 18; a made-up name is not)
    assert "diagnose.extensions[0]: unknown extension 'stiction'" in result.output
    assert ":3:" in result.output  # the line of the offending key


def test_single_level_input_leaves_nonlinearities_out():
    """A single step (or a PRBS) cannot tell a dead zone or a saturation from a gain error: they are not
    tried, and a hidden gain error is named as such."""
    dt, N = 0.5, 400
    plant = TransferFunctionPlant(num=[2.0], den=[20.0, 1.0])
    u = np.where(np.arange(N) >= 10, 1.0, 0.0)
    y = true_open_loop(Loop(TransferFunctionPlant(num=[2.6], den=[20.0, 1.0])), u, dt)
    y = y + np.random.default_rng(5).normal(0, 0.005, N)
    d = diagnose(
        Loop(plant),
        Data(t=np.arange(N) * dt, y=y, u=u, r=None, dt=dt, kind="open", y_offset=0.0, u_offset=0.0),
    )
    assert d.cause == "gain" and d.parameters["gain"] == pytest.approx(1.3, rel=0.01)
    assert any("not identifiable" in s for s in d.steps)
    assert {c.to_dict()["extension"][0] for c in d.candidates if not c.base and c.plant is None} == {
        "dead_time",
        "lag",
        "gain",
        "offset",
        "sensor_clip",  # output-side effects: a clipped, quantized or curved step is not a scaled step
        "sensor_quant",
        "output_map",
        "sensor_fold",  # issue 18: a folded, held-back or drifting reading is not a scaled step either,
        "sensor_hysteresis",
        "sensor_drift",
        "rate_limit",  # nor is a ramp where the step was
    }


@pytest.mark.slow
@pytest.mark.skipif(not REALDATA.exists(), reason="../shared/realdata not present")
@pytest.mark.parametrize(
    "config", ["diagnose_tclab.yaml", "diagnose_dcmotor.yaml", "diagnose_apm_heater.yaml"]
)
def test_real_recordings_under_a_minute(tmp_path, config, monkeypatch):
    """Acceptance: ``fopidlab diagnose`` runs on each real recording in under a minute."""
    import time

    repo = REPO
    monkeypatch.chdir(repo)
    t0 = time.perf_counter()
    result = runner.invoke(app, ["run", f"configs/{config}", "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    assert time.perf_counter() - t0 < 60.0


def test_spec_matching_recovers_a_dead_time(tmp_path):
    """Only the measured step numbers are known (the incubator's situation, Sousa & Barreto sec. VII): a dead
    time hidden in the Dakua & Pati servo loop (PID of Table 7, ISE row) is found from its overshoot and
    settling time alone, and the study writes the extended model."""
    from fopidlab.diagnosis import SpecTarget, match_step_specs, run_spec_match

    nominal = nominal_loop("servo_closed")
    s = SimulationSettings(t_final=6.0, dt=2e-3, amplitude=1.0)
    true, _ = extended_loop(nominal, {"dead_time": 0.09})
    out = simulate(true, None, s)
    from fopidlab.diagnosis import _spec_of

    os_, ts = _spec_of(out, 0, s)
    target = SpecTarget(
        overshoot_pct=os_, settling_time=ts, extensions=("dead_time", "gain"), pairs=(), grid=21
    )
    res = match_step_specs(nominal, s, target)
    assert res["best"]["effects"].keys() == {"dead_time"}
    assert res["best"]["effects"]["dead_time"] == pytest.approx(0.09, abs=0.01)
    summary = run_spec_match(
        nominal, s, DiagnosisSettings(target=target, retune=RetuneSettings(enabled=False)), tmp_path, "servo"
    )
    assert summary["cause"] == "dead_time"
    cfg = load_config(tmp_path / "extended_model.yaml")
    assert cfg.loop.plant.delay == pytest.approx(0.01 + summary["parameters"]["dead_time"])


# --------------------------------------------------------------------------------------------------------
# verdicts: none / cause / unexplained; effects outside the catalogue; the sensor range
# --------------------------------------------------------------------------------------------------------


def first_order_case(kind: str, seed: int, noise: float) -> tuple[Loop, Data, float]:
    """A first-order plant 2 / (5 s + 1) (dt 0.5 s, 800 samples, multilevel input), the record changed by an
    effect on the output side: ``clip`` (the sensor's range ends at 60 % of the true peak), ``disturbance``
    (a slow sinusoid of 30 % of the output's spread: a load the model does not know) or ``wiener`` (a static
    output nonlinearity y + 0.3 y^2, beyond the catalogue's Wiener map's range) or ``resonance`` (an
    unmodelled mode at 0.5 rad/s, damping 0.1, in series). Returns (nominal loop, record, the clipping
    limit or nan)."""
    rng = np.random.default_rng(zlib.crc32(f"first_order|{kind}|{seed}".encode()))
    loop = Loop(TransferFunctionPlant(num=[2.0], den=[5.0, 1.0]))
    N, dt = 800, 0.5
    u = multilevel(rng, N, (20, 60), 1.0)
    y = true_open_loop(loop, u, dt)
    limit = math.nan
    if kind == "clip":
        limit = 0.6 * float(y.max())
        y = np.minimum(y, limit)
    elif kind == "disturbance":
        y = y + 0.3 * np.std(y) * np.sin(2 * np.pi * np.arange(N) * dt / 150.0)
    elif kind == "wiener":
        y = y + 0.3 * y**2
    elif kind == "resonance":  # an unmodelled lightly damped mode (0.5 rad/s, damping 0.1) in series
        y = true_open_loop(Loop(TransferFunctionPlant(num=[2.0], den=[20.0, 6.0, 5.4, 1.0])), u, dt)
    y = y + rng.normal(0.0, noise * float(np.std(y)), N)
    data = Data(t=np.arange(N) * dt, y=y, u=u, r=None, dt=dt, kind="open", y_offset=0.0, u_offset=0.0,
                source=f"first_order/{kind}/{seed}")  # fmt: skip
    return loop, data, limit


@functools.cache
def diagnosed_first_order(kind: str, seed: int, noise: float):
    """(loop, data, diagnose(loop, data)) of :func:`first_order_case`, once per worker: the resonance case
    (seed 0) is read by two tests (``same_resonance``); the tests only read it."""
    loop, data, _ = first_order_case(kind, seed, noise)
    return loop, data, diagnose(loop, data, NO_FRICTION)


same_resonance = pytest.mark.xdist_group("diagnosis_first_order_resonance")


@same_resonance
@pytest.mark.parametrize(
    "kind, seed, noise",
    [("disturbance", 0, 0.01), ("disturbance", 1, 0.05), ("resonance", 0, 0.01), ("resonance", 1, 0.05)],
)
def test_out_of_catalogue_effect_is_unexplained(kind, seed, noise):
    """An input-driven effect the catalogue does not have (the resonance) is never ``none``: its residual
    stays predictable from the input (after the best partial extension too) and the verdict is
    ``unexplained`` with pointers. A slow load the input does not drive (the disturbance) is the noise
    model's business since issue 18 (MATLAB resid's rule): never a cause, its colour reported by a coloured
    noise model."""
    loop, data, d = diagnosed_first_order(kind, seed, noise)
    if kind == "disturbance":
        assert d.verdict != "cause", (d.cause, d.parameters, d.steps)
        assert d.residual_nominal["noise_model"]["ar_order"] >= 1
        return
    assert d.verdict == "unexplained", (d.cause, d.parameters, d.steps)
    assert d.pointers
    if d.parameters:  # a partial explanation: flagged as partial
        assert d.remaining["predictable"]


@pytest.mark.parametrize("seed, noise", [(0, 0.01), (1, 0.05)])
def test_sensor_clipping_is_named(seed, noise):
    """A linear model of a process whose measurement is clipped at the top by the sensor range: the cause is
    the sensor range, its limit within 10 % of the truth, the extended model explains the record."""
    loop, data, limit = first_order_case("clip", seed, noise)
    d = diagnose(loop, data, NO_FRICTION)
    assert d.verdict == "cause" and d.cause == "sensor_clip", (d.cause, d.parameters, d.steps)
    assert d.parameters["sensor_clip"] == pytest.approx(limit, rel=0.10)
    assert d.fit_after > d.fit_before + 10.0


@same_resonance
def test_unexplained_report_claims_no_fit(tmp_path):
    """The report of an ``unexplained`` record says so and lists what the residual points at (an unmodelled
    resonance: a slow load is the noise model's business since issue 18, ``none``)."""
    loop, data, d = diagnosed_first_order("resonance", 0, 0.01)
    from fopidlab.diagnosis import write_outputs

    summary = write_outputs(d, tmp_path, "resonant")
    text = (tmp_path / "report.md").read_text()
    assert summary["verdict"] == "unexplained"
    assert "**Verdict: unexplained.**" in text and "up to noise" not in text
    assert d.pointers and all(p in text for p in d.pointers)


def test_short_record_verdict():
    """61 samples (the TCLab 10 s record's length): too short for the remaining-structure test's correction
    (14 terms), which then claims nothing; the verdict still comes from the residual tests."""
    loop, data, _ = first_order_case("disturbance", 0, 0.01)
    n = 61
    short = Data(t=data.t[:n], y=data.y[:n], u=data.u[:n], r=None, dt=data.dt, kind="open", y_offset=0.0,
                 u_offset=0.0, source="short")  # fmt: skip
    d = diagnose(loop, short, NO_FRICTION)
    assert d.verdict in ("none", "unexplained", "cause") and d.remaining["predictable"] is False


def test_chance_exceedances_is_the_binomial_quantile():
    """resid's 25 lags at 1 % each: P(X <= 1) = 0.974 < 0.99 <= P(X <= 2) = 0.998 (binomial(25, 0.01))."""
    from fopidlab.sysid.residuals import chance_exceedances

    assert chance_exceedances(25) == 2 and chance_exceedances(10) == 1
    p1 = sum(math.comb(25, k) * 0.01**k * 0.99 ** (25 - k) for k in range(2))
    assert p1 < 0.99


# --------------------------------------------------------------------------------------------------------
# records that cannot support a diagnosis: one line, exit 2
# --------------------------------------------------------------------------------------------------------


def _rows(u, y, dt=0.5):
    return [f"{k * dt},{a},{b}" for k, (a, b) in enumerate(zip(u, y, strict=True))]


@pytest.mark.parametrize(
    "u, y, message",
    [
        (np.zeros(80), np.zeros(80), "the output y is zero over the whole record"),
        (np.r_[np.zeros(10), np.ones(70)], np.full(80, 3.0), "the output y is constant (3)"),
        (np.zeros(80), np.linspace(0, 1, 80), "the input u never leaves its offset"),
    ],
    ids=["all_zero", "constant_y", "zero_input"],
)
def test_record_that_cannot_be_diagnosed(tmp_path, model_file, u, y, message):
    _assert_diagnose_refuses(tmp_path, model_file, "t,u,y", _rows(u, y), message)


def test_too_few_samples_for_the_models_order(tmp_path):
    """A 12th-order model (12 + 13 coefficients, 2 effects: 27 parameters, 108 samples) on 60 samples."""
    model = tmp_path / "m.yaml"
    den = [float(c) for c in np.poly(-np.arange(1.0, 13.0))]
    model.write_text(yaml.safe_dump({"plant": {"type": "transfer_function", "num": [1.0] * 13, "den": den}}))
    u = np.r_[np.zeros(5), np.ones(55)]
    data = _write_csv(tmp_path / "d.csv", "t,u,y", _rows(u, np.cumsum(u) * 0.01))
    result = runner.invoke(
        app, ["diagnose", "--model", str(model), "--data", str(data), "--out", str(tmp_path)]
    )
    assert result.exit_code == 2 and "too few samples (60) for a model with 27 parameters" in result.output


# --------------------------------------------------------------------------------------------------------
# parametric vs structural: the re-fit-only candidate (an ARX model fitted without the process' dead time)
# --------------------------------------------------------------------------------------------------------


def wrong_delay_case(seed: int, noise: float, delay: int, den: list[float]) -> tuple[Loop, Data]:
    """The issue's measured situation, seeded: a process 2 / den(s) with a dead time of ``delay`` samples
    (dt 1 s, 1000 samples, multilevel input, noise ``noise`` x std(y)); the user's nominal model is an
    ARX(2, 2) fitted by least squares to the record *without* an input delay."""
    from fopidlab.sysid.arx import least_squares_arx

    rng = np.random.default_rng(zlib.crc32(f"wrong_delay|{seed}|{delay}|{den}".encode()))
    dt, N = 1.0, 1000
    u = multilevel(rng, N, (10, 40), 1.0)
    y = true_open_loop(Loop(TransferFunctionPlant(num=[2.0], den=den, delay=delay * dt)), u, dt)
    y = y + rng.normal(0.0, noise * float(np.std(y)), N)
    nominal = Loop(least_squares_arx(u, y, 2, 2, 0, dt).to_plant())
    data = Data(t=np.arange(N) * dt, y=y, u=u, r=None, dt=dt, kind="open", y_offset=0.0, u_offset=0.0,
                source=f"wrong_delay/{delay}/{seed}")  # fmt: skip
    return nominal, data


@pytest.mark.parametrize(
    "seed, noise, delay, den",
    [(0, 0.01, 3, [10.0, 1.0]), (3, 0.05, 5, [10.0, 1.0]), (2, 0.02, 3, [30.0, 13.0, 1.0])],
    ids=["fopdt_3", "fopdt_5_noisy", "second_order_3"],
)
def test_refit_names_the_missing_dead_time(tmp_path, seed, noise, delay, den):
    """The re-fit (delayest + arxstruc on the fit blocks) beats every extension on top of the wrong model;
    the verdict names the dead time within one sample, and the extended model written is the re-fitted
    ARX with that delay."""
    nominal, data = wrong_delay_case(seed, noise, delay, den)
    d = diagnose(nominal, data, NO_FRICTION)
    assert d.refit is not None, d.steps
    assert d.cause == "dead_time" and abs(d.parameters["dead_time"] - delay * data.dt) <= data.dt, (
        d.parameters
    )
    assert d.fit_after > d.fit_before + 5.0
    assert d.explanation["chosen"] == "parametric", d.steps
    assert any(st.startswith("parametric vs structural: mis-estimated parameters") for st in d.steps)
    from fopidlab.diagnosis import write_outputs

    write_outputs(d, tmp_path, "wrong_delay")
    cfg = load_config(tmp_path / "extended_model.yaml")
    assert cfg.loop.plant.type_name == "arx" and cfg.loop.plant.delay_samples == d.refit["structure"]["nk"]
    np.testing.assert_allclose(cfg.loop.plant.a, d.refit["a"])
    assert "re-fitting the nominal model" in (tmp_path / "report.md").read_text()


@pytest.mark.parametrize("seed", [2, 3])
def test_refit_adds_no_dead_time_when_there_is_none(seed):
    """A second-order process without dead time and the ARX(2, 2) fitted to it: the re-fit may raise the
    orders (an equation-error ARX needs more to simulate well), but any dead time it names is within one
    sample of the truth, 0."""
    nominal, data = wrong_delay_case(seed, 0.01, 0, [30.0, 13.0, 1.0])
    d = diagnose(nominal, data, NO_FRICTION)
    assert d.parameters.get("dead_time", 0.0) <= data.dt, (d.cause, d.parameters, d.steps)
    if d.refit is not None:
        assert d.fit_after > d.fit_before or d.cause == "refit"


# --------------------------------------------------------------------------------------------------------
# uncertainty: profile-likelihood intervals
# --------------------------------------------------------------------------------------------------------


@same_cases
@pytest.mark.parametrize("effect", ["dead_zone", "gain", "dead_time"])
def test_profile_interval_covers_the_truth(effect):
    """The 95 % profile-likelihood interval of the named effect's parameter contains the hidden value, is
    narrower than 10 % of it (the record resolves it), and does not reach the ends of the search range."""
    nominal, data, truth, d = diagnosed_case("servo_open", (effect,), 0)
    iv = d.intervals[effect]
    assert iv["low"] <= truth[effect] <= iv["high"], (truth, iv)
    assert iv["low"] <= d.parameters[effect] <= iv["high"]
    assert iv["high"] - iv["low"] < 0.1 * truth[effect]
    assert not iv["at_lower_bound"] and not iv["at_upper_bound"]


@pytest.mark.slow
def test_wrong_structure_and_out_of_catalogue_sweep():
    """Seeds 10-12 x noise 1 % and 3 %: (a) ARX(2, 2) fitted without the process' dead time -- a first-order
    process with 3 or 5 samples of dead time, and a second-order process with 4 samples: the re-fit names
    it within one sample in every case (the second-order one only since the delay search scores the
    held-out output-error simulation: before, the equation-error ARX's small first input coefficient let it
    absorb one or two samples, 4 of 6 within one, measured 2026-12-15);
    (b) a sensor clipped at 60 % of the true peak: named, the limit within 10 %; (c) a load disturbance and a
    unmodelled resonance (out of the catalogue): ``unexplained`` for the disturbance, never ``none`` for
    either (a Wiener map is in the catalogue now: tests/test_diagnosis_catalogue.py)."""
    for seed in (10, 11, 12):
        for noise in (0.01, 0.03):
            for delay, den, tol in ((3, [10.0, 1.0], 1), (5, [10.0, 1.0], 1), (4, [30.0, 13.0, 1.0], 1)):
                nominal, data = wrong_delay_case(seed, noise, delay, den)
                d = diagnose(nominal, data)
                assert d.cause == "dead_time" and d.refit is not None, (seed, noise, delay, d.steps)
                assert abs(d.parameters["dead_time"] - delay * data.dt) <= tol * data.dt
            loop, data, limit = first_order_case("clip", seed, noise)
            d = diagnose(loop, data)
            assert d.cause == "sensor_clip" and d.parameters["sensor_clip"] == pytest.approx(limit, rel=0.1)
            loop, data, _ = first_order_case("disturbance", seed, noise)
            assert diagnose(loop, data).verdict == "unexplained", (seed, noise)
            # an unmodelled resonance: never "none" (a dead time can stand in for its phase lag in part,
            # docs/case-studies.md, "Validation: sensor effects ...")
            loop, data, _ = first_order_case("resonance", seed, noise)
            assert diagnose(loop, data).verdict != "none", (seed, noise)


@pytest.mark.skipif(not REALDATA.exists(), reason="../shared/realdata not present")
def test_tclab_10s_record_names_the_second_lag(tmp_path, monkeypatch):
    """docs/case-studies.md, TCLab 10 s record (jckantor/cbe30338-book ``Model_Data.csv``, the data the
    authors fitted their first-order model K = 0.6666 degC/%, tau = 181.65 s to): with K and tau re-fitted a
    second lag of 26.5 s reaches a held-out fit of 98.1 % (88.3 % nominal; the authors' two-state model has a
    second, sensor lag). Until issue 18 the re-fit was rejected because its residual is not white on 61
    samples; with a noise model of its own the colour is the noise model's, and the lag is the cause."""
    monkeypatch.chdir(REPO)
    result = runner.invoke(app, ["run", "configs/diagnose_tclab_10s.yaml", "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    d = json.loads((tmp_path / "o" / "diagnosis.json").read_text())
    assert d["verdict"] == "cause" and d["fit_before"] == pytest.approx(88.3, abs=0.1)
    lead = d["explanation"]["effect_with_refit"]
    assert lead["label"] == "lag, model re-fitted" and lead["fit_heldout"] == pytest.approx(98.1, abs=0.2)
    assert "den[0] 181.7 -> 145.1" in lead["refit_change"]
