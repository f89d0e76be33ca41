"""Where the closed-loop verdict, the effort metrics and the settled flag reach the outputs: ``analyze``
(analysis.json, margins_summary, overview), ``stability``, ``simulate`` (summary, metrics.csv), a simulate
sweep's per-point metrics table and the tuning rows; each checked against an independent value (the
closed-loop roots, a closed form or a hand computation stated in the test)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from fopidlab.analysis.loop_analysis import AnalyzeOptions, analyze_loop
from fopidlab.analysis.loop_analysis import analysis_lines as format_analysis
from fopidlab.analysis.nyquist import continuous_verdict
from fopidlab.config import config_from_dict, load_config
from fopidlab.models.controllers import PID
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.effort import effort_metrics
from fopidlab.sim.engine import Loop, SimulationSettings, simulate
from fopidlab.sim.excitation import Excitation, Noise, Signal
from fopidlab.sim.response import settled
from fopidlab.studies.commands import stability
from fopidlab.studies.simulate import simulate_config
from fopidlab.studies.tuning_study import expand_groups, run_group

# the process plant 1.5 e^{-2s} / ((8s + 1)(3s + 1))
PROCESS = {"type": "transfer_function", "num": [1.5], "den": [24.0, 11.0, 1.0], "delay": 2.0}


def _config(doc: dict):
    return config_from_dict(doc)


def test_analyze_labels_an_unstable_loop():
    """PI kp 4, ki 0.4 on the process plant: GM 0.80, PM -11 deg (the issue's numbers) now beside the
    verdict UNSTABLE with 2 RHP poles (the Pade-cascade closed loop's eigenvalues agree)."""
    cfg = _config({"name": "issue", "plant": PROCESS, "controller": {"type": "pid", "kp": 4.0, "ki": 0.4}})
    opt = AnalyzeOptions(simulate_cycle=False, simulate_step=False, figures=False)
    res = analyze_loop(cfg, options=opt)
    over = res.tables["overview"][0]
    assert over["cl_stable"] is False and over["cl_rhp_poles"] == 2
    assert over["linear_gain_margin"] == pytest.approx(0.80125, rel=1e-4)
    ms = res.tables["margins_summary"][0]
    assert ms["closed_loop"].startswith("UNSTABLE (2") and ms["cl_stable"] is False
    assert res.data["closed_loop"]["exact"]["rational_check"]["n_rhp"] == 2
    text = "\n".join(format_analysis(res.data))
    assert "not stability margins" in text and "closed loop [exact] by Nyquist: UNSTABLE" in text
    stable = analyze_loop(
        _config({"name": "ok", "plant": PROCESS, "controller": {"type": "pid", "kp": 1.0, "ki": 0.1}}),
        options=opt,
    )
    assert stable.tables["overview"][0]["cl_stable"] is True
    assert "not stability margins" not in "\n".join(format_analysis(stable.data))


def test_stability_command_gives_nyquist_for_delayed_loops():
    cfg = _config({"name": "issue", "plant": PROCESS, "controller": {"type": "pid", "kp": 4.0, "ki": 0.4}})
    res = stability(cfg)
    assert res.summary["matignon"]["checked"] is False
    assert res.summary["nyquist"]["exact"]["n_rhp_closed_loop"] == 2
    assert any(line.startswith("  Nyquist [exact]: UNSTABLE") for line in res.summary_lines())


def test_settled_against_a_first_order_closed_form():
    """y = 1 - e^{-t/T} (T = 2): its 2 % settling time is T ln 50 = 7.8 s; a horizon of 3 T ends before it
    (unsettled), one of 6 T after it (settled); a growing response never settles."""
    T = 2.0
    for horizon, expected in ((3 * T, False), (6 * T, True)):
        t = np.linspace(0.0, horizon, 3001)
        assert bool(settled(t, 1.0 - np.exp(-t / T))[0]) is expected
    t = np.linspace(0.0, 10.0, 1001)
    assert not settled(t, np.exp(0.3 * t) * np.sin(t))[0]


def test_simulate_flags_an_unsettled_response_and_reports_effort():
    """PI kp 1, ki 0.1 on the process plant: settled by 150 s but not by 20 s (its 2 % settling time is
    36.7 s). IE of a setpoint step: u_ss = 1 / 1.5 = ki * integral(e), so IE = 1 / (1.5 * 0.1) = 6.667."""
    doc = {"name": "pi", "plant": PROCESS, "controller": {"type": "pid", "kp": 1.0, "ki": 0.1},
           "simulation": {"t_final": 150.0, "dt": 0.01}}  # fmt: skip
    long = simulate_config(_config(doc))
    assert long.summary["settled"] is True and "warnings" not in long.summary
    assert long.summary["effort"]["IE"] == pytest.approx(1.0 / 0.15, rel=1e-3)
    assert long.summary["closed_loop"]["cl_stable"] is True
    row = long.tables["metrics"].iloc[0]
    assert row["settled"] and row["cl_rhp_poles"] == 0 and row["IE"] == pytest.approx(1.0 / 0.15, rel=1e-3)
    short = simulate_config(_config({**doc, "simulation": {"t_final": 20.0, "dt": 0.01}}))
    assert short.summary["settled"] is False and "unsettled final value" in short.summary["warnings"][0]
    assert any(line.startswith("  UNSETTLED") for line in short.summary_lines())


def test_saturation_share_closed_form():
    """P control kp = 10 of 1/(5 s + 1) behind a saturation at 2, unit step: v = 2 until kp (1 - y) = 2,
    y = 2 (1 - e^{-t/5}), so the clip lasts t_sat = -5 ln(1 - 0.8 / 2) = 2.554 s of the 10 s horizon."""
    cfg = _config({
        "name": "sat", "plant": {"type": "transfer_function", "num": [1.0], "den": [5.0, 1.0]},
        "nonlinearity": {"type": "saturation", "limit": 2.0}, "controller": {"type": "pid", "kp": 10.0},
        "simulation": {"t_final": 10.0, "dt": 0.001},
    })  # fmt: skip
    out = simulate(cfg.loop, settings=cfg.settings, full=True)
    share = effort_metrics(out, cfg.settings)[0]["sat_share"]
    assert share == pytest.approx(-5.0 * math.log(1.0 - 0.8 / 2.0) / 10.0, abs=2e-4)


def test_u_std_under_noise_is_kp_sigma():
    """P control kp = 2 of a slow plant 1/(20 s + 1) with white measurement noise sigma = 0.01 at dt = 0.01:
    the plant passes almost none of it back (its noise bandwidth is 1/20 of the 50 Hz sampling), so after
    settling u = kp (r - y - n) has std close to kp sigma = 0.02."""
    loop = Loop(TransferFunctionPlant([1.0], [20.0, 1.0]), PID(kp=2.0))
    s = SimulationSettings(t_final=200.0, dt=0.01)
    exc = Excitation(r=Signal.step(1.0), noise=Noise(std=0.01, seed=3))
    out = simulate(loop, settings=s, full=True, excitation=exc)
    assert effort_metrics(out, s)[0]["u_std"] == pytest.approx(0.02, rel=0.05)


def test_simulate_sweep_writes_a_metrics_table(tmp_path):
    """Two points (kp 1 and 4): one metrics row each, the verdict per point as the Nyquist count gives it."""
    path = tmp_path / "sweep.yaml"
    path.write_text(
        "name: sw\nstudy: simulate\n"
        "plant: {type: transfer_function, num: [1.5], den: [24, 11, 1], delay: 2.0}\n"
        "controller: {type: pid, kp: 1.0, ki: 0.1}\nsimulation: {t_final: 30, dt: 0.01}\n"
        "sweep:\n  grid: {controller.kp: [1.0, 4.0]}\n",
        encoding="utf-8",
    )
    from fopidlab.studies.base import run_study

    run_study(load_config(path), tmp_path / "out")
    m = pd.read_csv(tmp_path / "out" / "metrics.csv")
    assert list(m["controller.kp"]) == [1.0, 4.0] and list(m["cl_stable"]) == [True, False]
    assert list(m["cl_rhp_poles"]) == [0, 2] and "IE" in m.columns and "settled" in m.columns


def test_tuning_rows_carry_verdict_effort_and_quick_keeps_the_horizon():
    doc = {
        "name": "tiny", "study": "tuning",
        "plant": {"type": "transfer_function", "num": [2.0], "den": [10.0, 1.0], "delay": 0.5},
        "controller": {"type": "pid", "N_F": 100.0}, "simulation": {"t_final": 30.0, "dt": 0.01},
        "tuning": {"optimizers": ["PSO"], "costs": ["IAE"], "repeats": 2, "agents": 4, "iterations": 2,
                   "bounds": {"b": {"kp": [0.1, 3.0], "ki": [0.05, 1.0], "kd": [0.0, 0.0]}}},
    }  # fmt: skip
    cfg = _config(doc)
    (group,) = expand_groups(cfg, quick=True)
    assert group.settings.t_final == 30.0  # no tuning.quick.t_final: the config's horizon
    rows = run_group(group)["rows"]
    for r in rows:
        v = continuous_verdict(cfg.loop.plant, PID(kp=r["kp"], ki=r["ki"], kd=0.0, N_F=100.0))
        assert r["cl_stable"] is v.stable and r["cl_rhp_poles"] == v.n_rhp
        assert r["settled"] in (True, False)
        assert r["IE"] == pytest.approx(1.0 / (2.0 * r["ki"]), rel=0.02)  # u_ss = 1/2 = ki IE
        assert r["TV_u"] > 0 and r["sat_share"] == 0.0 and r["u_std"] is not None
    quick_doc = {**doc, "tuning": {**doc["tuning"], "quick": {"t_final": 10.0}}}
    assert expand_groups(_config(quick_doc), quick=True)[0].settings.t_final == 10.0
