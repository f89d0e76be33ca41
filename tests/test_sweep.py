"""Sweeps (fopidlab.config.Sweep, fopidlab.studies.sweep) and the sweep configs of Dakua & Pati's tables.

References:

* [DP24] Dakua & Pati (2024): Table 2 (analytical X0 = 0.1794, w0 = 0.1512 rad/s; simulation 0.1770 at
  0.1510 rad/s), sec. 5 (Fig. 25: the FOPID controllers quench the limit cycle), sec. 6 (Fig. 27: at
  L = 0.5 s the optimization PID eq. 58 loses stability, FOPID eq. 81 does not).
* [main] the numbers the special-purpose code on main (08ff992, fopidlab/studies/limit_cycle.py and the
  robustness rows of fopidlab/studies/loop_shaping.py) wrote for configs/limit_cycle.yaml and
  configs/robustness.yaml: table03.csv (10 significant digits) and robustness.csv (6 digits).
* [RH] the relay-with-hysteresis describing function N(X) = (4M / pi X)(sqrt(1 - (h/X)^2) - j h/X)
  (Atherton 1975; Slotine & Li 1991, sec. 5.2): -1/N(X) has the constant imaginary part -pi h / (4M), so
  the harmonic balance G(jw) = -1/N(X) gives w from Im G(jw) = -pi h / (4M) and X = 4M |G(jw)| / pi,
  solved here by hand with brentq, independently of fopidlab.analysis.describing.
* [RX] the exact relay oscillation of a first-order-plus-dead-time plant (Astrom & Hagglund 1984's
  switching argument, with hysteresis): piecewise exponentials between switchings, derived in
  :func:`_relay_exact`.
"""

from __future__ import annotations

import copy
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from fopidlab.config import config_from_dict, load_config, parse_yaml
from fopidlab.errors import ConfigError
from fopidlab.studies import run_study
from fopidlab.studies import sweep as sweep_module
from fopidlab.studies.analyze import AnalyzeStudy
from fopidlab.studies.base import Study

REPO = Path(__file__).resolve().parent.parent

#: a cheap loop for the mechanism tests: FOPDT 2 e^{-0.5 s} / (10 s + 1), a PI, margins only
CHEAP = """\
name: cheap
study: analyze
plant: {type: transfer_function, num: [2], den: [10, 1], delay: 0.5}
controller: {type: pid, kp: 1.0, ki: 0.1, kd: 0.0}
analyze: {simulate_cycle: false, simulate_step: false, figures: false, w_range: [1.0e-3, 1.0e+2]}
sweep:
  grid:
    plant.delay: [0.5, 1.0]
  zip:
    controller.kp: [1.0, 2.0, 3.0]
    controller.ki: [0.1, 0.2, 0.3]
"""


def _load(text: str, source: str = "cfg.yaml"):
    return config_from_dict(parse_yaml(text, source), source)


def _read(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.open()))


# --------------------------------------------------------------------------------------------------------
# the section: points, validation
# --------------------------------------------------------------------------------------------------------


def test_points_grid_times_zip_in_order():
    cfg = _load(CHEAP)
    coords = [p.coordinates for p in cfg.sweep.points]
    assert len(coords) == 6  # 2 delays x 3 zipped controller settings
    assert coords[0] == {"plant.delay": 0.5, "controller.kp": 1.0, "controller.ki": 0.1}
    assert coords[4] == {"plant.delay": 1.0, "controller.kp": 2.0, "controller.ki": 0.2}
    p = cfg.sweep.points[5].config
    assert (p.loop.plant.delay, p.loop.controller.kp, p.loop.controller.ki) == (1.0, 3.0, 0.3)
    assert (
        sweep_module.point_folder(cfg.sweep.points[1])
        == "controller.ki=0.2,controller.kp=2.0,plant.delay=0.5"
    )


def test_each_varies_one_path_at_a_time_inside_the_grid():
    """``sweep.each``: every value of every each path alone, the other each paths at the config's own values
    (kp 1.0, ki 0.1), crossed with the grid (outermost); the point names its path and value."""
    text = CHEAP.replace(
        "  zip:\n    controller.kp: [1.0, 2.0, 3.0]\n    controller.ki: [0.1, 0.2, 0.3]\n",
        "  each:\n    controller.kp: [2.0, 3.0]\n    controller.ki: [0.2]\n",
    )
    cfg = _load(text)
    coords = [p.coordinates for p in cfg.sweep.points]
    assert len(coords) == 2 * 3  # 2 delays x (2 + 1) one-at-a-time values
    assert coords[0] == {"plant.delay": 0.5, "parameter": "controller.kp", "value": 2.0}
    assert coords[5] == {"plant.delay": 1.0, "parameter": "controller.ki", "value": 0.2}
    gains = [(p.config.loop.controller.kp, p.config.loop.controller.ki) for p in cfg.sweep.points[:3]]
    assert gains == [(2.0, 0.1), (3.0, 0.1), (1.0, 0.2)]
    assert (
        sweep_module.point_folder(cfg.sweep.points[2]) == "parameter=controller.ki,plant.delay=0.5,value=0.2"
    )
    with pytest.raises(ConfigError, match=r"sweep.each.plant.delay: swept twice"):
        _load(
            text.replace("    controller.ki: [0.2]\n", "    controller.ki: [0.2]\n    plant.delay: [2.0]\n")
        )


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        # an unknown path: the schema's own message, at the swept field's line (line 8: the grid's key)
        (
            "    plant.delya: [0.5, 1.0]",
            r"cfg.yaml:8: sweep.grid.plant.delya\[0\]: .*plant.delya: unknown key",
        ),
        # a bad value at one point: its own line
        (
            "    plant.delay:\n      - 0.5\n      - -1.0",
            r"cfg.yaml:10: sweep.grid.plant.delay\[1\]: .*plant.delay",
        ),
        ("    name: [a, b]", r"cfg.yaml:8: sweep.grid.name: 'name' cannot be swept"),
        ("    plant.delay: []", r"sweep.grid.plant.delay: must be a non-empty list"),
    ],
)
def test_a_bad_path_or_value_is_one_line_with_its_line(edit, message):
    text = CHEAP.replace("    plant.delay: [0.5, 1.0]", edit)
    with pytest.raises(ConfigError, match=message) as err:
        _load(text)
    assert "\n" not in str(err.value)


def test_zip_lengths_and_labels_are_checked():
    with pytest.raises(ConfigError, match=r"sweep.zip.controller.ki: 2 values, the other zip axes have 3"):
        _load(CHEAP.replace("controller.ki: [0.1, 0.2, 0.3]", "controller.ki: [0.1, 0.2]"))
    whole = CHEAP.replace("    controller.kp: [1.0, 2.0, 3.0]\n    controller.ki: [0.1, 0.2, 0.3]\n",
                          "    controller: [{type: pid, kp: 1}, {type: pid, kp: 2}]\n")  # fmt: skip
    with pytest.raises(ConfigError, match=r"needs its label in sweep.names.controller"):
        _load(whole)
    many = "\n".join(
        f"    {k}: {list(range(100, 111))}"
        for k in ("controller.kd", "controller.N_F", "analyze.n_X", "analyze.n_w")
    )
    huge = CHEAP.replace("    plant.delay: [0.5, 1.0]", "    plant.delay: [0.5, 1.0]\n" + many)
    with pytest.raises(ConfigError, match=r"sweep: 87846 points, more than 10000"):  # 2 x 11^4 x 3
        _load(huge)  # refused before any point is built
    cfg = _load(whole + "  names: {controller: [soft, hard]}\n")
    assert [p.coordinates["controller"] for p in cfg.sweep.points[:2]] == ["soft", "hard"]


def test_cli_refuses_a_bad_sweep_with_exit_2(tmp_path):
    from typer.testing import CliRunner

    from fopidlab.cli import app

    path = tmp_path / "bad.yaml"
    path.write_text(CHEAP.replace("controller.kp: [1.0, 2.0, 3.0]", "controller.kq: [1.0, 2.0, 3.0]"))
    res = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2
    assert f"{path}:10: sweep.zip.controller.kq[0]" in res.output and "Traceback" not in res.output


# --------------------------------------------------------------------------------------------------------
# running: long tables, folders, resume, derived tables
# --------------------------------------------------------------------------------------------------------


def test_long_tables_folders_and_resume(tmp_path, monkeypatch):
    cfg = _load(CHEAP)
    res = run_study(cfg, tmp_path)
    rows = _read(tmp_path / "margins_summary.csv")
    assert len(rows) == 6 and list(rows[0])[:3] == ["plant.delay", "controller.kp", "controller.ki"]
    # each point is its own analysis: its folder holds the same phase margin as the long table's row
    for point, row in zip(cfg.sweep.points, rows, strict=True):
        own = _read(tmp_path / "points" / sweep_module.point_folder(point) / "margins_summary.csv")
        assert float(own[0]["phase_margin_deg"]) == pytest.approx(float(row["phase_margin_deg"]), rel=1e-12)
    assert res.summary["points_reused"] == 0
    # the phase margin drops with the delay at the same controller (PM(L) = PM(0.5) - wc (L - 0.5) 180/pi)
    pm = {(float(r["plant.delay"]), float(r["controller.kp"])): float(r["phase_margin_deg"]) for r in rows}
    wc = {
        (float(r["plant.delay"]), float(r["controller.kp"])): float(r["gain_crossover_rad_s"]) for r in rows
    }
    assert pm[(1.0, 1.0)] == pytest.approx(pm[(0.5, 1.0)] - math.degrees(wc[(0.5, 1.0)] * 0.5), rel=1e-9)

    # a rerun reuses every finished point; a point whose point.json is gone (interrupted) is recomputed alone
    calls = []

    def counting(self, config, out_dir=None, **kw):
        calls.append(out_dir)
        return Study.run(self, config, out_dir, **kw)

    monkeypatch.setattr(AnalyzeStudy, "run", counting)
    again = run_study(cfg, tmp_path)
    assert again.summary["points_reused"] == 6 and calls == []
    (tmp_path / "points" / sweep_module.point_folder(cfg.sweep.points[3]) / "point.json").unlink()
    third = run_study(cfg, tmp_path)
    assert third.summary["points_reused"] == 5 and len(calls) == 1
    assert _read(tmp_path / "margins_summary.csv") == rows
    # a changed point (another kp) has another key: recomputed, not read
    changed = _load(CHEAP.replace("[1.0, 2.0, 3.0]", "[1.0, 2.0, 3.5]"))
    assert run_study(changed, tmp_path).summary["points_reused"] == 4


def test_derived_table_filters_renames_and_compares(tmp_path):
    ref = tmp_path / "ref.json"
    ref.write_text(json.dumps({"t": {"rows": [{"L": 1.0, "pm": 40.0}]}}))
    text = CHEAP + (
        "  tables:\n"
        "    pm_at_L1:\n"
        "      from: margins_summary\n"
        "      where: {plant.delay: 1.0}\n"
        "      columns: {L: plant.delay, kp: controller.kp, pm: phase_margin_deg}\n"
        "      digits: 4\n"
        f"      reference: {{file: {ref}, table: t, match: [L], values: [pm]}}\n"
    )
    res = run_study(_load(text), tmp_path)
    rows = _read(tmp_path / "pm_at_L1.csv")
    assert [r["kp"] for r in rows] == ["1", "2", "3"] and list(rows[0]) == [
        "L", "kp", "pm", "paper_pm", "diff_pct_pm",
    ]  # fmt: skip
    table = res.tables["pm_at_L1"]
    assert np.allclose(table["diff_pct_pm"], 100 * (table["pm"] - 40.0) / 40.0)
    assert rows[0]["pm"] == f"{table['pm'][0]:.4g}"


# --------------------------------------------------------------------------------------------------------
# a loop that is not the paper's: FOPDT + relay with hysteresis, swept over h and the delay
# --------------------------------------------------------------------------------------------------------

RELAY = """\
name: relay
study: analyze
plant: {type: transfer_function, num: [2], den: [10, 1], delay: 0.5}
nonlinearity: {type: relay, M: 1.0, hysteresis: 0.1}
simulation: {reference: zero, dt: 1.0e-3, t_final: 20}
analyze: {figures: false, simulate_step: false, disturbance: false, zero_input_t_final: 120}
sweep:
  grid:
    nonlinearity.hysteresis: [0.05, 0.2]
    plant.delay: [0.5, 1.0]
"""


def _relay_by_hand(h: float, L: float, M: float = 1.0) -> tuple[float, float]:
    """[RH]: w from Im G(jw) = -pi h / (4M) where Re G < 0 (-1/N lies in the left half plane: the phase of G
    in (-180, -90) deg), X from |G(jw)| = pi X / (4M)."""

    def G(w: float) -> complex:
        return 2.0 * np.exp(-1j * w * L) / (10j * w + 1.0)

    # the branch between arg G = -90 deg (Im G = -|G|) and arg G = -180 deg (Im G = 0)
    w90 = brentq(lambda w: math.atan(10 * w) + w * L - math.pi / 2, 1e-4, 100.0)
    w180 = brentq(lambda w: math.atan(10 * w) + w * L - math.pi, 1e-4, 100.0)
    w = brentq(lambda w: G(w).imag + math.pi * h / (4 * M), w90, w180)
    return 4.0 * M * abs(G(w)) / math.pi, w


def _relay_exact(h: float, L: float, K: float = 2.0, T: float = 10.0, M: float = 1.0) -> tuple[float, float]:
    """[RX]: the exact symmetric relay oscillation of K e^{-Ls} / (Ts + 1): the relay switches to -M when y
    rises through h; y keeps rising for L to a = KM - (KM - h) e^{-L/T}, then falls to -h after
    t1 = L + T ln((a + KM) / (KM - h)) (the half period, w = pi / t1); the amplitude is the first harmonic of
    that piecewise-exponential y (= -e, the relay input), integrated with quad (half-wave symmetry)."""
    a = K * M - (K * M - h) * math.exp(-L / T)
    t1 = L + T * math.log((a + K * M) / (K * M - h))
    w = math.pi / t1

    def y(t: float) -> float:
        return (
            K * M + (h - K * M) * math.exp(-t / T)
            if t <= L
            else -K * M + (a + K * M) * math.exp(-(t - L) / T)
        )

    re = quad(lambda t: y(t) * math.cos(w * t), 0.0, t1, points=[L])[0]
    im = quad(lambda t: y(t) * math.sin(w * t), 0.0, t1, points=[L])[0]
    return 2.0 / t1 * math.hypot(re, im), w


def test_relay_hysteresis_sweep_against_the_hand_solution_and_the_simulation(tmp_path):
    res = run_study(_load(RELAY), tmp_path)
    rows = [r for r in res.tables["cycles"].to_dict("records")]
    assert len(rows) == 4 * 2  # analytical + simulation per point
    for r in rows:
        h, L = r["nonlinearity.hysteresis"], r["plant.delay"]
        X, w = _relay_by_hand(h, L)
        if r["method"] == "analytical":
            assert r["amplitude"] == pytest.approx(X, rel=1e-7)
            assert r["frequency_rad_s"] == pytest.approx(w, rel=1e-7)
        else:
            # the simulated cycle is the exact one [RX] to the step's resolution (dt / half period ~ 4e-4)
            X_exact, w_exact = _relay_exact(h, L)
            assert r["amplitude"] == pytest.approx(X_exact, rel=1e-3)
            assert r["frequency_rad_s"] == pytest.approx(w_exact, rel=1e-3)
            # and the DF, which neglects the harmonics of the exponential-segment e(t), is off by 3-7 %
            # here (measured: 3.2 to 7.0 % in amplitude, -3.2 to -6.6 % in frequency)
            assert r["amplitude"] == pytest.approx(X, rel=0.08)
            assert r["frequency_rad_s"] == pytest.approx(w, rel=0.08)
    over = res.tables["overview"].to_dict("records")
    assert all(o["oscillating"] and o["df_stable_cycles"] == 1 for o in over)


# --------------------------------------------------------------------------------------------------------
# Dakua & Pati's tables as sweeps
# --------------------------------------------------------------------------------------------------------


def _paper_config(name: str, **changes):
    raw = copy.deepcopy(dict(load_config(REPO / "configs" / f"{name}.yaml").raw))
    for key, value in changes.items():
        section, _, sub = key.partition("__")
        if sub:
            raw[section] = dict(raw[section], **{sub: value})
        else:
            raw[section] = value
    return config_from_dict(raw)


def test_limit_cycle_tables_2_to_4(tmp_path):
    """[DP24] Table 2 from configs/limit_cycle.yaml on a 2 x 2 part of its grid; Tables 3 and 4 keep their
    layout (delay_s / H, method, amplitude, frequency) with the paper's values beside.

    Cheaper than the config (the full one: ``test_limit_cycle_table03_equals_main``, ``-m slow``): no step
    response (no table reads it) and dt = 5 ms for the 1500 s zero-input record, which the config's comment
    says is converged; measured here: the Table 2 simulated cycle 0.1762116045 at 0.1504178423 rad/s
    against 0.176211613 at 0.1504178483 rad/s at the config's 1 ms (5e-8 relative), 1.3 s CPU instead of
    ~6 s."""
    sweep = {"grid": {"plant.delay": [0.01, 0.5], "nonlinearity.H": [0.05, 0.25]}}
    cfg = _paper_config("limit_cycle", analyze__figures=False, analyze__simulate_step=False)
    sim = dict(cfg.raw["simulation"], dt=5e-3)
    raw = dict(cfg.raw, sweep=dict(cfg.raw["sweep"], **sweep), simulation=sim)
    res = run_study(config_from_dict(raw), tmp_path)
    t2 = {r["method"]: r for r in _read(tmp_path / "table02.csv")}
    assert float(t2["analytical"]["amplitude"]) == pytest.approx(0.1794, abs=5e-4)
    assert float(t2["analytical"]["frequency_rad_s"]) == pytest.approx(0.1512, abs=5e-4)
    assert float(t2["simulation"]["frequency_rad_s"]) == pytest.approx(0.1510, rel=0.015)
    # [main] the 1 ms simulation's cycle (MAIN_TABLE03): the 5 ms record converged to it
    assert float(t2["simulation"]["amplitude"]) == pytest.approx(0.176211613, rel=1e-6)
    assert float(t2["simulation"]["frequency_rad_s"]) == pytest.approx(0.1504178483, rel=1e-6)
    assert float(t2["graphical"]["amplitude"]) == pytest.approx(
        float(t2["analytical"]["amplitude"]), rel=1e-2
    )
    assert float(t2["analytical"]["paper_amplitude"]) == 0.1794
    t4 = res.tables["table04"]
    assert list(t4.columns[:4]) == ["H", "method", "amplitude", "frequency_rad_s"]
    # backlash and the plant are positively homogeneous: X scales with H at the same frequency
    a = t4[t4["method"] == "analytical"].set_index("H")
    assert a.loc[0.25, "amplitude"] / a.loc[0.05, "amplitude"] == pytest.approx(5.0, rel=1e-7)
    assert a.loc[0.25, "frequency_rad_s"] == pytest.approx(a.loc[0.05, "frequency_rad_s"], rel=1e-9)
    t3 = _read(tmp_path / "table03.csv")
    assert [(r["delay_s"], r["method"]) for r in t3][:3] == [
        ("0.01", "analytical"), ("0.01", "graphical"), ("0.01", "simulation"),
    ]  # fmt: skip
    lc = (tmp_path / "limit_cycles.csv").read_text()
    assert "unstable" in lc  # the threshold cycle just above the play [DP24 Fig. 4 loop]


#: [main] table03.csv of configs/limit_cycle.yaml: (delay, method) -> (amplitude, frequency)
MAIN_TABLE03 = {
    (0.01, "analytical"): (0.1793621945, 0.1512151868),
    (0.01, "graphical"): (0.1793626992, 0.1512152564),
    (0.01, "simulation"): (0.176211613, 0.1504178483),
    (0.1, "analytical"): (0.1894528807, 0.1525158943),
    (0.1, "graphical"): (0.1894535038, 0.1525159693),
    (0.1, "simulation"): (0.1863923233, 0.1518257229),
    (0.5, "analytical"): (0.2541024875, 0.1579727378),
    (0.5, "graphical"): (0.2541056249, 0.1579729223),
    (0.5, "simulation"): (0.251524889, 0.1576547816),
}


@pytest.mark.slow
def test_limit_cycle_table03_equals_main(tmp_path):
    """[main] Table 3 regenerated by the sweep equals the special-purpose study's, to its 10 digits."""
    sweep = {"grid": {"plant.delay": [0.01, 0.1, 0.5], "nonlinearity.H": [0.05]}}
    cfg = _paper_config("limit_cycle", analyze__figures=False)
    run_study(config_from_dict(dict(cfg.raw, sweep=dict(cfg.raw["sweep"], **sweep))), tmp_path)
    for r in _read(tmp_path / "table03.csv"):
        X, w = MAIN_TABLE03[(float(r["delay_s"]), r["method"])]
        assert float(r["amplitude"]) == pytest.approx(X, rel=1e-9)
        assert float(r["frequency_rad_s"]) == pytest.approx(w, rel=1e-9)


def test_quench(tmp_path):
    """[DP24] sec. 5: no predicted cycle for FOPID eq. 59 (exact s^alpha or Oustaloup) and its simulation
    settles; PID eq. 58 (derivative on the measurement) keeps a small cycle that the simulation confirms."""
    cfg = _paper_config("quench", analyze__figures=False, analyze__simulate_step=False)
    ctrls = cfg.raw["sweep"]["zip"]["controller"]
    raw = dict(cfg.raw, sweep=dict(cfg.raw["sweep"], zip={"controller": [ctrls[0], ctrls[2]]},
                                   names={"controller": ["PID eq. 58", "FOPID eq. 59"]}))  # fmt: skip
    res = run_study(config_from_dict(raw), tmp_path)
    q = {r["controller"]: r for r in res.tables["quench"].to_dict("records")}
    assert q["FOPID eq. 59"]["predicted_cycles"] == 0 and q["FOPID eq. 59"]["sim_oscillating"] is False
    assert q["PID eq. 58"]["predicted_stable_cycles"] == 1 and q["PID eq. 58"]["sim_oscillating"] is True
    lc = res.tables["limit_cycles"]
    fopid = lc[lc["controller"] == "FOPID eq. 59"]
    assert set(fopid["variant"]) == {"exact", "oustaloup"}
    assert all(str(c).startswith("no limit cycle") for c in fopid["criterion"])


#: [main] robustness.csv rows (controller, delay, H) -> (residual_oscillation, IAE, settling_time_s,
#: linear_phase_margin_deg, linear_gain_margin_dB)
MAIN_ROBUSTNESS = {
    ("PID eq. 58", 0.5, 0.05): (1246.69, 43.2047, 59.9714, -0.997496, -0.195168),
    ("FOPID eq. 81", 0.5, 0.05): (0.00596447, 1.91863, 8.75682, 25.5212, 2.92),
}


def test_robustness_rows(tmp_path):
    """[DP24] sec. 6 / Fig. 27: at L = 0.5 s the optimization PID (eq. 58) loses stability; FOPID eq. 81
    does not; the rows equal [main]'s robustness.csv to its 6 digits."""
    cfg = _paper_config("robustness", analyze__figures=False)
    grid = dict(cfg.raw["sweep"]["grid"])
    grid.update(controller=[grid["controller"][0], grid["controller"][3]], **{"plant.delay": [0.5]},
                **{"nonlinearity.H": [0.05]})  # fmt: skip
    raw = dict(
        cfg.raw, sweep=dict(cfg.raw["sweep"], grid=grid, names={"controller": ["PID eq. 58", "FOPID eq. 81"]})
    )
    run_study(config_from_dict(raw), tmp_path)
    rows = _read(tmp_path / "robustness.csv")
    assert float(rows[0]["linear_phase_margin_deg"]) < 0 < float(rows[1]["linear_phase_margin_deg"])
    assert float(rows[1]["residual_oscillation"]) < 0.05 < float(rows[0]["residual_oscillation"])
    for r in rows:
        want = MAIN_ROBUSTNESS[(r["controller"], float(r["delay_s"]), float(r["H"]))]
        got = [float(r[k]) for k in ("residual_oscillation", "IAE", "settling_time_s",
                                     "linear_phase_margin_deg", "linear_gain_margin_dB")]  # fmt: skip
        assert got == pytest.approx(want, rel=5e-6)


def test_paper_configs_load_as_sweeps():
    """configs/limit_cycle.yaml: Table 3's delays x Table 4's widths [DP24], 9 points; robustness.yaml:
    4 controllers x 3 x 3; an ``analyze`` key or value the options refuse is one line naming it."""
    cfg = load_config(REPO / "configs" / "limit_cycle.yaml")
    assert {a.path: a.labels for a in cfg.sweep.axes} == {
        "plant.delay": [0.01, 0.1, 0.5], "nonlinearity.H": [0.005, 0.05, 0.25],
    }  # fmt: skip
    assert cfg.sections["analyze"].X_range_over == (1.000000001, 1000.0) and cfg.sections["analyze"].graphical
    rob = load_config(REPO / "configs" / "robustness.yaml")
    assert len(rob.sweep.points) == 36 and rob.sweep.points[9].coordinates["controller"] == "FOPID eq. 59"
    bad = "study: analyze\nplant: {type: dc_motor}\nanalyze:\n  "
    with pytest.raises(ConfigError, match=r"cfg.yaml:4: analyze.X_range_overr: unknown key"):
        _load(bad + "X_range_overr: [1, 2]\n")
    with pytest.raises(ConfigError, match=r"cfg.yaml:4: analyze.w_range: must be \[low, high\] with 0 < low"):
        _load(bad + "w_range: [10, 1]\n")
    with pytest.raises(ConfigError, match=r"analyze.n_X: must be an integer in \[50, 100000\]"):
        _load(bad + "n_X: 3\n")


def test_design_x_sweep_designs_meet_their_specs_at_their_own_X(tmp_path):
    """configs/design_x_pid.yaml on two amplitudes: each converged paper-start design meets eqs. 60-61 at
    its own X when re-evaluated (fopidlab.analysis.loopshape.evaluate, phase within 1e-3 deg of 60, |T(jwc)|
    within 1e-4 of 1: the study's convergence tolerances), and the X = 0.3 design differs from the X = 0.1794
    one (N(X) moves the constraints) [docs/reproduction.md, design amplitude]."""
    from fopidlab.analysis.loopshape import LoopSpec, evaluate
    from fopidlab.models.nonlinearities import Backlash
    from fopidlab.models.plants import DcMotorPlant

    cfg = _paper_config("design_x_pid", loop_shaping__objectives=["paper"])
    raw = dict(cfg.raw, sweep=dict(cfg.raw["sweep"], grid={"loop_shaping.design_X": [0.1794, 0.3]}))
    res = run_study(config_from_dict(raw), tmp_path)
    rows = res.tables["design_X"].to_dict("records")
    assert {r["design_X"] for r in rows} == {0.1794, 0.3} and "Tr" not in res.tables["table11"]
    converged = [r for r in rows if r["converged"]]
    assert {r["design_X"] for r in converged} == {0.1794, 0.3}
    for r in converged:
        spec = LoopSpec(plant=DcMotorPlant(delay=0.01), backlash=Backlash(0.05), design_X=r["design_X"],
                        wc=1.0, phase_margin_deg=60.0)  # fmt: skip
        ev = evaluate(spec, "pid", [r["kp"], r["ki"], r["kd"]])
        assert ev["phase_margin_deg"] == pytest.approx(60.0, abs=1e-3)
        assert ev["gain_at_wc"] == pytest.approx(1.0, abs=1e-4)
    by_x = {r["design_X"]: r["kp"] for r in converged}
    assert abs(by_x[0.3] - by_x[0.1794]) > 0.1
