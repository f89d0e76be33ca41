"""``fopidlab analyze``: margins, describing-function limit cycles and the simulated cycle of user loops.

References (each test names the one it uses):
* [CF] closed form of the relay with hysteresis on a FOPDT plant: the locus -1/N(X) of the relay
  (N = 4M/(pi X) (sqrt(1 - (h/X)^2) - j h/X), Atherton 1975) is the horizontal line Im = -pi h/(4M),
  Re = -(pi/(4M)) sqrt(X^2 - h^2); the cycle is where Im G(jw) = -pi h/(4M) with Re G < 0, then
  X = sqrt((4M Re G/pi)^2 + h^2). Solved below from the explicit G(jw) = K e^{-jwL}/(1 + jw tau).
* [PC] python-control 0.10 ``stability_margins`` on frequency-response data (mag, phase, omega) of an
  explicit L(jw) with the exact delay (no Pade): an independent crossing finder (its own interpolation and
  Brent steps) and its conventions (PM = mod(arg L, 360) - 180, GM closest to 1); for the sampled loop its
  'poly' method on a discrete transfer function built by ``control.sample_system`` (an independent ZOH).
* [SB] Sousa & Barreto sec. VII-A: the gain crossover w_c = 0.0022266 rad/s of the Table II loop, as
  fopidlab.analysis.stability reports it.
* [DP24] Dakua & Pati (2024) Table 2: analytical X0 = 0.1794, w0 = 0.1512 rad/s (the search of
  configs/limit_cycle.yaml, fopidlab.analysis.describing.find_limit_cycles with its analyze box and grids).
* [FV] the final-value theorem on the P loop C = kp, G(0) = K: y = kp K r / (1 + kp K) before an input
  disturbance d, (kp K r + K d) / (1 + kp K) after it.
"""

from __future__ import annotations

# python-control (and the matplotlib.pyplot it imports, ~2 s) is imported in the tests that use it, not
# here: every pytest-xdist worker imports every test module at collection
import json
import math

import numpy as np
import pytest
import scipy.optimize
from conftest import REPO
from typer.testing import CliRunner

import fopidlab.studies  # noqa: F401  (registers the studies, as the CLI does)
from fopidlab.analysis.describing import (
    chain_describing_function,
    find_limit_cycles,
    loop_gain_for,
    tabulated_describing_function,
)
from fopidlab.analysis.loop_analysis import analyze_loop
from fopidlab.analysis.stability import stability_report
from fopidlab.cli import app
from fopidlab.config import config_from_dict, load_config
from fopidlab.models.nonlinearities import Backlash, Relay, Saturation
from fopidlab.models.plants import DcMotorPlant

# module-scoped fixtures: under pytest-xdist (`make test`: -n 2 --dist loadgroup) the module stays on one
# worker, so they are built once
pytestmark = pytest.mark.xdist_group("test_analyze")

FOPDT = {"type": "transfer_function", "num": [2.0], "den": [10.0, 1.0], "delay": 0.5}
K, TAU, LD = 2.0, 10.0, 0.5


def G_fopdt(w):
    """The FOPDT plant written out (not through the library)."""
    return K * np.exp(-1j * w * LD) / (1.0 + 1j * w * TAU)


def _config(**sections):
    return config_from_dict({"name": "user_loop", "plant": FOPDT, **sections})


#: the search for Table 2 (configs/limit_cycle.yaml's analyze section: X in H [1 + 1e-9, 1000], H = 0.05)
TABLE2_BOX = dict(X_range=(0.05 * (1 + 1e-9), 50.0), w_range=(1e-4, 1e4), n_X=2000, n_w=6000)


def _primary(cycles):
    return max((c for c in cycles if c.stable), key=lambda c: c.X)


# --------------------------------------------------------------------------------------------------------
# FOPDT + relay with hysteresis
# --------------------------------------------------------------------------------------------------------

M, HYST = 1.0, 0.02


@pytest.fixture(scope="module")
def relay_result():
    cfg = _config(
        nonlinearity={"type": "relay", "M": M, "hysteresis": HYST},
        simulation={"reference": "zero", "t_final": 50.0, "dt": 1e-3},
    )
    return analyze_loop(cfg, simulate_step=False)


def test_relay_fopdt_cycle_equals_closed_form(relay_result):
    """[CF]: the predicted stable cycle equals the closed-form harmonic balance to 1e-9."""
    line = -math.pi * HYST / (4.0 * M)
    w90 = scipy.optimize.brentq(lambda w: G_fopdt(w).real, 0.1, 3.0)  # Re G = 0 (phase -90 deg)
    w180 = scipy.optimize.brentq(lambda w: G_fopdt(w).imag, w90, 4.0)  # Im G = 0 (phase -180 deg)
    w0 = scipy.optimize.brentq(lambda w: G_fopdt(w).imag - line, w90, w180)
    X0 = math.hypot(4.0 * M * G_fopdt(w0).real / math.pi, HYST)
    c = _primary(relay_result.cycles["exact"])
    assert c.stable and c.w == pytest.approx(w0, rel=1e-9) and c.X == pytest.approx(X0, rel=1e-9)
    assert relay_result.data["describing_function"]["method"] == "analytic (relay)"


def test_relay_fopdt_simulation_within_4pct(relay_result):
    """The zero-input simulation settles on the predicted cycle: first harmonic of the relay input and the
    frequency within 4 % of the describing function (the DF neglects the square wave's harmonics)."""
    sim = relay_result.simulated
    assert sim.settled and sim.oscillating, sim.message
    c = _primary(relay_result.cycles["exact"])
    assert sim.amplitude == pytest.approx(c.X, rel=0.04) and sim.frequency == pytest.approx(c.w, rel=0.04)
    (row,) = relay_result.tables["prediction_vs_simulation"]
    assert row["predicted_amplitude"] == c.X and abs(row["amplitude_diff_pct"]) < 4.0


def test_relay_numeric_describing_function_finds_the_analytic_cycle():
    """Analytic where known, numeric fallback: the chain-of-one numeric DF (the operator's first harmonic,
    tabulated) finds the analytic cycle to 1e-3 (the quadrature of a switching relay is O(1/n))."""
    L = loop_gain_for(config_from_dict({"plant": FOPDT}).loop.plant)
    relay = Relay(M, HYST)
    box = dict(X_range=(1e-4, 10.0), w_range=(1e-4, 200.0))
    exact = _primary(find_limit_cycles(L, relay, **box))
    grid = np.geomspace(1e-4, 10.0, 4000)
    numeric = _primary(
        find_limit_cycles(L, tabulated_describing_function(chain_describing_function([relay]), grid), **box)
    )
    assert numeric.X == pytest.approx(exact.X, rel=1e-3) and numeric.w == pytest.approx(exact.w, rel=1e-3)


# --------------------------------------------------------------------------------------------------------
# FOPDT + saturation + PID: the linear margins
# --------------------------------------------------------------------------------------------------------

PIDC = {"type": "pid", "kp": 2.0, "ki": 0.4, "kd": 0.5, "N_F": 20.0}


def L_pid(w):
    s = 1j * w
    return (PIDC["kp"] + PIDC["ki"] / s + PIDC["kd"] * PIDC["N_F"] * s / (s + PIDC["N_F"])) * G_fopdt(w)


@pytest.fixture(scope="module")
def sat_result():
    cfg = _config(
        nonlinearity={"type": "saturation", "limit": 1.0}, controller=PIDC, simulation={"t_final": 30.0}
    )
    return analyze_loop(cfg)


def test_saturation_pid_margins_match_python_control(sat_result):
    """[PC] on the exact frequency response: every phase crossing (w, GM) and the gain crossing (w, PM)."""
    import control
    m = sat_result.margins[0]
    lo, hi = m.w_range
    w = np.geomspace(lo, hi, 10_000)  # python-control's FRD smoothing grows ~n^2: 10^4 points, ~1 s
    z = L_pid(w)
    gm, pm, _sm, wpc, wgc, _ws = control.stability_margins(
        (np.abs(z), np.degrees(np.angle(z)), w), returnall=True
    )
    assert len(m.phase_crossings) == len(wpc) and len(m.gain_crossings) == len(wgc) == 1
    for p, g_ref, w_ref in zip(m.phase_crossings, gm, wpc, strict=True):
        # python-control interpolates |L| between its samples: 1e-4 at the high-frequency crossings
        assert p.w == pytest.approx(w_ref, rel=1e-6) and p.gain_margin == pytest.approx(g_ref, rel=1e-4)
    assert m.gain_crossings[0].w == pytest.approx(wgc[0], rel=1e-6)
    assert m.gain_crossings[0].phase_margin_deg == pytest.approx(pm[0], abs=1e-4)
    s = m.summary()
    gm1, pm1, *_ = control.stability_margins((np.abs(z), np.degrees(np.angle(z)), w))
    assert s["gain_margin"] == pytest.approx(gm1, rel=1e-5) and s["phase_margin_deg"] == pytest.approx(
        pm1, abs=1e-4
    )


def test_saturation_pid_sensitivity_peaks_and_delay_margin(sat_result):
    """Ms, Mt against a 10^6-point brute force of the explicit L; the delay margin moves the crossing onto -1
    (with the extra dead time, L(j w_c) = -1 to 1e-9); the bandwidth is where |T| is -3 dB of its DC 1."""
    s = sat_result.margins[0].summary()
    w = np.geomspace(1e-4, 200.0, 1_000_000)
    z = L_pid(w)
    assert s["Ms"] == pytest.approx(np.max(np.abs(1 / (1 + z))), rel=1e-6)
    assert s["Mt"] == pytest.approx(np.max(np.abs(z / (1 + z))), rel=1e-6)
    wc, dm = s["gain_crossover_rad_s"], s["delay_margin_s"]
    assert L_pid(wc) * np.exp(-1j * wc * dm) == pytest.approx(-1.0, abs=1e-9)
    Tb = L_pid(s["bandwidth_rad_s"]) / (1 + L_pid(s["bandwidth_rad_s"]))
    assert abs(Tb) == pytest.approx(1 / math.sqrt(2), rel=1e-6)


def test_saturation_pid_no_limit_cycle_and_quenched(sat_result):
    """The saturation's locus is the real axis left of -1, the Nyquist curve crosses that axis at
    -1/GM = -0.142 at most: an honest "none", and the simulation from y(0) = 1 is quenched."""
    assert sat_result.cycles == {"exact": []}
    (row,) = sat_result.tables["limit_cycles"]
    assert row["stable"] is None and row["criterion"].startswith("no limit cycle")
    assert not sat_result.simulated.oscillating
    assert sat_result.data["step_response"]["status"] == "ok"


# --------------------------------------------------------------------------------------------------------
# third-order plant + backlash + FOPID (exact s^alpha)
# --------------------------------------------------------------------------------------------------------

THIRD = {"type": "transfer_function", "num": [1.0], "den": [0.5, 1.5, 1.0, 0.0]}  # 1 / (s (s + 1)(0.5 s + 1))
FOPIDC = {"type": "fopid", "kp": 1.5, "ki": 0.5, "lam": 0.9, "kd": 0.3, "mu": 0.9, "N_F": 100.0}


@pytest.fixture(scope="module")
def fopid_result():
    cfg = config_from_dict(
        {"plant": THIRD, "nonlinearity": {"type": "backlash", "H": 0.05}, "controller": FOPIDC,
         "simulation": {"reference": "zero", "t_final": 20.0}}
    )  # fmt: skip
    return analyze_loop(cfg, simulate_step=False)


def test_fopid_backlash_cycle_solves_harmonic_balance_with_exact_powers(fopid_result):
    """The exact variant's cycle solves 1 + N(X) C(jw) G(jw) = 0 with C written out with numpy's principal
    complex powers and G by polyval (not the library's loop gain): residual < 1e-9."""
    c = _primary(fopid_result.cycles["exact"])
    s = 1j * c.w
    smu = s ** FOPIDC["mu"]
    C = (
        FOPIDC["kp"]
        + FOPIDC["ki"] * s ** -FOPIDC["lam"]
        + FOPIDC["kd"] * smu * FOPIDC["N_F"] / (smu + FOPIDC["N_F"])
    )
    G = 1.0 / np.polyval(THIRD["den"], s)
    assert abs(1.0 + Backlash(0.05).describing_function(c.X) * C * G) < 1e-9
    assert c.X / 0.05 == pytest.approx(5.27, abs=0.01)  # well above the play: the DF's good regime
    real = _primary(fopid_result.cycles["oustaloup"])  # the realization the simulator runs
    assert real.X == pytest.approx(c.X, rel=2e-3) and real.w == pytest.approx(c.w, rel=2e-3)


def test_fopid_backlash_prediction_within_1pct_of_simulation(fopid_result):
    sim = fopid_result.simulated
    assert sim.settled and sim.oscillating, sim.message
    for variant in ("exact", "oustaloup"):
        c = _primary(fopid_result.cycles[variant])
        assert sim.amplitude == pytest.approx(c.X, rel=0.01) and sim.frequency == pytest.approx(c.w, rel=0.01)


# --------------------------------------------------------------------------------------------------------
# a chain of nonlinearities (numeric DF of the chain's operator)
# --------------------------------------------------------------------------------------------------------


def test_chain_describing_function_composes_the_operators():
    """Backlash then a saturation that never acts is the backlash (eq. 17) to 1e-7; a saturation at 0.1
    after it caps the first harmonic at 4 * 0.1 / pi (a square wave of amplitude 0.1, [GVV68])."""
    X = np.geomspace(0.06, 5.0, 9)
    b = Backlash(0.05)
    wide = chain_describing_function([b, Saturation(limit=100.0)])(X)
    assert np.max(np.abs(wide - b.describing_function(X))) < 1e-7
    tight = chain_describing_function([b, Saturation(limit=0.1)], n_samples=1 << 15)(np.array([1e4]))
    assert abs(tight[0]) * 1e4 == pytest.approx(0.4 / math.pi, rel=1e-4)


def test_chain_loop_uses_numeric_df_and_finds_the_backlash_cycle():
    """Fig. 1 loop with backlash + an inactive saturation: the numeric chain DF finds the analytic backlash
    cycle (Table 2's) to 1e-5 (interpolation in X and quadrature), and says it is numeric."""
    loop = load_config(REPO / "configs" / "backlash_open_loop.yaml").loop
    loop.nonlinearities = [Backlash(0.05), Saturation(limit=100.0)]
    res = analyze_loop(loop, simulate_cycle=False, simulate_step=False, n_X=1000)
    assert res.data["describing_function"]["method"].startswith("numeric")
    c = _primary(res.cycles["exact"])
    ref = _primary(find_limit_cycles(loop_gain_for(loop.plant), Backlash(0.05), **TABLE2_BOX))
    assert c.X == pytest.approx(ref.X, rel=1e-5) and c.w == pytest.approx(ref.w, rel=1e-5)


# --------------------------------------------------------------------------------------------------------
# a discrete controller: S&B Table II
# --------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def incubator():
    cfg = load_config(REPO / "configs" / "incubator_table2.yaml")
    return cfg, analyze_loop(cfg, simulate_cycle=False)


def test_incubator_continuous_crossover_is_stability_wc(incubator):
    """[SB]: the continuous form's gain crossover is fopidlab stability's w_c (1e-9) and S&B's 0.0022266."""
    cfg, res = incubator
    cont = next(m for m in res.margins if m.variant == "continuous")
    wc = stability_report(cfg.loop.plant, cfg.loop.controller)["wc"]
    assert [g.w for g in cont.gain_crossings] == [pytest.approx(wc, rel=1e-9)]
    assert wc == pytest.approx(0.0022266, rel=1e-4)


def test_incubator_sampled_margins_match_python_control_zoh(incubator):
    """[PC] 'poly' method on C(z) G(z) with G(z) from control.sample_system (independent ZOH), the
    feedthrough delayed by one sample as the sampled kernel reads y(kT^-)."""
    import control
    cfg, res = incubator
    ctrl, plant = cfg.loop.controller, cfg.loop.plant
    T = ctrl.T
    num, den = plant.transfer_function()
    Gz = control.sample_system(control.tf(num, den), T, method="zoh")
    D = num[0] / den[0] if len(num) == len(den) else 0.0
    Gs = Gz - D * control.tf([1.0, -1.0], [1.0, 0.0], T)
    w = ctrl.coefficients(rounded=False)
    Cz = control.tf(w, np.r_[1.0, -1.0, np.zeros(len(w) - 2)], T)
    gm, pm, _sm, wpc, wgc, _ws = control.stability_margins(Cz * Gs, returnall=True)
    samp = res.margins[0]
    assert samp.variant == "sampled"
    keep = wgc < math.pi / T
    assert [g.w for g in samp.gain_crossings] == [pytest.approx(x, rel=1e-6) for x in wgc[keep]]
    assert [g.phase_margin_deg for g in samp.gain_crossings] == [pytest.approx(x, abs=1e-4) for x in pm[keep]]
    keep = (wpc > 0) & (wpc < math.pi / T)
    assert [p.gain_margin for p in samp.phase_crossings] == [pytest.approx(x, rel=1e-5) for x in gm[keep]]
    assert res.data["describing_function"]["method"] == "none"
    assert any("u_min" in n for n in res.data["notes"])


# --------------------------------------------------------------------------------------------------------
# the paper's loop and the command line
# --------------------------------------------------------------------------------------------------------


def test_paper_loop_equals_table2_and_the_limit_cycle_study():
    """[DP24] Table 2 analytical (0.1794, 0.1512 rad/s, +-5e-4), equal (1e-9) to the limit_cycle study's
    search (configs/limit_cycle.yaml's box and grids), plus the unstable cycle just above the play."""
    res = analyze_loop(load_config(REPO / "configs" / "backlash_open_loop.yaml"), simulate_step=False)
    study = find_limit_cycles(loop_gain_for(DcMotorPlant()), Backlash(0.05), **TABLE2_BOX)
    ours = res.cycles["exact"]
    assert len(ours) == len(study) == 2
    for a, b in zip(ours, study, strict=True):
        assert a.X == pytest.approx(b.X, rel=1e-9) and a.w == pytest.approx(b.w, rel=1e-9)
        assert a.stable == b.stable
    c = _primary(ours)
    assert abs(c.X - 0.1794) <= 5e-4 and abs(c.w - 0.1512) <= 5e-4
    assert res.simulated.settled and res.simulated.amplitude == pytest.approx(0.17621, abs=1e-4)


def test_cycle_at_the_play_is_flagged_as_an_artefact_and_not_simulated():
    """configs/fopid_eq59.yaml (Dakua & Pati eq. 59): with the exact s^-0.0058 the Nyquist curve meets the
    locus's far tail at X/H - 1 < 1e-3 and w < 1e-5 rad/s (the limit N -> 0 at X -> H); the analysis says so
    and does not size the simulation by that "cycle" (the loop's own 20 s; it is quenched, as in Fig. 25)."""
    res = analyze_loop(load_config(REPO / "configs" / "fopid_eq59.yaml"), simulate_step=False)
    (c,) = res.cycles["exact"]
    assert c.X / 0.05 - 1 < 1e-3 and c.w < 1e-5
    assert [r["threshold_artefact"] for r in res.tables["limit_cycles"] if r["variant"] == "exact"] == [True]
    assert any("artefact" in n for n in res.data["notes"])
    assert res.data["simulation"]["t_final"] == 20.0 and not res.simulated.oscillating


def _strict_json(text: str):
    def bad(token):
        raise AssertionError(f"non-standard JSON constant {token}")

    return json.loads(text, parse_constant=bad)


def test_cli_analyze_writes_json_csv_and_figures(tmp_path):
    cfg = tmp_path / "relay.yaml"
    cfg.write_text(
        "plant: {type: transfer_function, num: [2.0], den: [10.0, 1.0], delay: 0.5}\n"
        "nonlinearity: [{type: relay, M: 1.0, hysteresis: 0.02}, {type: saturation, limit: 0.8}]\n"
        "controller: {type: pid, kp: 1.0, ki: 0.0, kd: 0.0}\n"
        "simulation: {reference: zero, t_final: 20.0, dt: 2.0e-3}\n"
    )
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["analyze", str(cfg), "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    data = _strict_json(r.stdout)
    assert data["describing_function"]["method"].startswith("numeric (first harmonic of the operator relay")
    # kp = 1: the bare FOPDT, |G| = 1 at w = sqrt(K^2 - 1)/tau, PM = 180 - atan(w tau) - w L (in degrees)
    wc = math.sqrt(K**2 - 1) / TAU
    pm_ref = 180.0 - math.degrees(math.atan(wc * TAU) + wc * LD)
    assert data["margins"][0]["phase_margin_deg"] == pytest.approx(pm_ref, abs=1e-9)
    c = max((c for c in data["limit_cycles"]["exact"] if c["stable"]), key=lambda c: c["amplitude"])
    # the saturation at 0.8 scales the relay's square wave: the cycle is the relay's with M = 0.8
    L = loop_gain_for(config_from_dict({"plant": FOPDT}).loop.plant)
    ref = _primary(find_limit_cycles(L, Relay(0.8, 0.02), X_range=(1e-4, 100.0), w_range=(1e-4, 200.0)))
    assert c["amplitude"] == pytest.approx(ref.X, rel=2e-3) and c["frequency_rad_s"] == pytest.approx(
        ref.w, rel=2e-3
    )
    assert _strict_json((out / "analysis.json").read_text()) == data
    for name in ("bode.png", "nyquist.png", "step.png", "zero_input.png", "margins.csv", "limit_cycles.csv"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "margins.csv").read_text().splitlines()[0].startswith("variant,kind,frequency_rad_s")


@pytest.mark.parametrize(
    "args, message",
    [
        (["analyze", "no/such.yaml"], "no/such.yaml: no such file"),
        (["analyze", "BAD"], "nonlinearity.kind: unknown key"),
    ],
)
def test_cli_analyze_bad_input_one_line_exit_2(tmp_path, args, message):
    if args[1] == "BAD":
        bad = tmp_path / "bad.yaml"
        bad.write_text(
            "plant: {type: transfer_function, num: [1.0], den: [1.0, 1.0]}\n"
            "nonlinearity: {type: relay, M: 1, kind: 2}\n"
        )
        args = ["analyze", str(bad)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fopidlab: error:") and message in lines[0]


def test_disturbance_response_final_values_and_figure(tmp_path):
    """[FV] kp = 1 on the FOPDT: y settles at 2/3 after the unit step and at 4/3 after the unit input
    disturbance at half the horizon; disturbance.png is drawn."""
    cfg = _config(controller={"type": "pid", "kp": 1.0, "ki": 0.0, "kd": 0.0}, simulation={"t_final": 80.0})
    res = analyze_loop(cfg, simulate_cycle=False)
    info = res.data["disturbance_response"]
    assert info["at_s"] == 40.0 and info["y_final"] == pytest.approx(4.0 / 3.0, rel=1e-6)
    t, y = res.disturbance.t_rec, res.disturbance.y_rec[0]
    assert y[np.searchsorted(t, 39.9)] == pytest.approx(2.0 / 3.0, rel=1e-5)  # the tail: ~2e-6 at 40 s
    assert res.step.y_rec[0][-1] == pytest.approx(2.0 / 3.0, rel=1e-6)  # the step alone, no disturbance
    files = [p.name for p in res.write(tmp_path)]
    assert "disturbance.png" in files and (tmp_path / "disturbance.png").stat().st_size > 0
