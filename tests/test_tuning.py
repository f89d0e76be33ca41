"""The tuning study (Dakua & Pati 2024, section 5.1): lockstep optimisation, identity and seeds, workers and
resume, the paper's Table 7 loop, and the statistics of ``fopidlab stats``."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import REPO
from plugin_controllers import IdealPI

from fopidlab.config import config_from_dict, load_config, parse_yaml
from fopidlab.errors import ConfigError
from fopidlab.models import controllers
from fopidlab.sim.engine import SimulationSettings, simulate
from fopidlab.studies.tuning_study import (
    expand_groups,
    gain_columns,
    parse_tuning,
    population_cost,
    run_group,
    run_key,
    run_tuning,
    seed_of,
)
from fopidlab.tuning.costs import get_cost, outcome_specs
from fopidlab.tuning.optimizers import REGISTRY, get_optimizer
from fopidlab.tuning.row_metrics import METRIC_COLUMNS
from fopidlab.tuning.stats import compare_optimizers, holm

# module-scoped fixtures: under pytest-xdist (`make test`: -n 2 --dist loadgroup) the module stays on one
# worker, so they are built once
pytestmark = pytest.mark.xdist_group("test_tuning")

ROOT = REPO
REFERENCE = json.loads((ROOT / "fopidlab" / "reference" / "dakua_pati_tuning.json").read_text())


def _config(text: str, tmp_path: Path, name: str = "t"):
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return load_config(path)


# --------------------------------------------------------------------------------------------------------
# lockstep == sequential
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(REGISTRY))
@pytest.mark.parametrize("config", ["backlash_pid.yaml", "backlash_fopid.yaml"])
def test_lockstep_equals_sequential_on_the_simulated_cost(name, config):
    """minimize_many drives R runs through ONE cost call per iteration; each result must be bit-identical
    to minimize() with the same generator. For the FOPID (lambda, mu in [0, 2]) this needs the simulator to
    give each candidate its own start sub-step schedule: with one schedule per population, 13 of 20 runs
    of 6 agents x 6 iterations differed in the 6th-7th digit."""
    cfg = load_config(ROOT / "configs" / config)
    settings = SimulationSettings(t_final=2.0)
    D = len(cfg.loop.controller.param_names)
    lo, hi = [0.0] * D, [75.0, 75.0, 75.0, 2.0, 2.0][:D]
    for cost_name in ("ITAE", "ZLG"):
        fn = population_cost(cfg.loop, settings, get_cost(cost_name))
        opt = get_optimizer(name, n_agents=5, n_iter=3)
        seeds = [seed_of(f"test={name},{cost_name},{r}") for r in range(3)]
        many = opt.minimize_many(fn, lo, hi, [np.random.default_rng(s) for s in seeds])
        for s, res in zip(seeds, many, strict=True):
            one = opt.minimize(fn, lo, hi, np.random.default_rng(s))
            assert np.array_equal(one.best_x, res.best_x)
            assert one.best_cost == res.best_cost
            assert np.array_equal(one.history, res.history)
            assert np.array_equal(one.final_x, res.final_x)
            assert np.array_equal(one.final_cost, res.final_cost)
            assert one.n_evals == res.n_evals == 5 * 4


def test_run_identity_and_seed():
    key = run_key(
        study="backlash_fopid", repeat=3, optimizer="GWO", cost="ISE", controller="fopid", bounds="lm01"
    )
    assert key == "bounds=lm01,controller=fopid,cost=ISE,optimizer=GWO,repeat=3,study=backlash_fopid"
    # the specified derivation: first 8 bytes of SHA-256 of the key, little endian
    assert seed_of(key) == int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")
    cfg = load_config(ROOT / "configs" / "backlash_fopid.yaml")
    groups = expand_groups(cfg)
    assert len(groups) == 2 * 5 * 5
    ids = [rid for g in groups for rid in g.run_ids]
    assert len(ids) == len(set(ids)) == 2 * 5 * 5 * 10
    assert len({seed_of(i) for i in ids}) == len(ids)
    assert key in ids


# --------------------------------------------------------------------------------------------------------
# the runner: outputs, --jobs independence, failures, resume after SIGKILL
# --------------------------------------------------------------------------------------------------------


def _without_wall(path: Path) -> pd.DataFrame:
    return pd.read_csv(path).drop(columns=["wall_s"])


def _same_outputs(a: Path, b: Path) -> None:
    pd.testing.assert_frame_equal(_without_wall(a / "results.csv"), _without_wall(b / "results.csv"))
    for name in ("convergence.csv", *(p.name for p in a.glob("table*.csv"))):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.fixture(scope="module")
def quick_pid_runs(tmp_path_factory):
    """The real PID config under --quick, once with 1 worker and once with 2."""
    cfg = load_config(ROOT / "configs" / "backlash_pid.yaml")
    out1 = tmp_path_factory.mktemp("jobs1")
    out2 = tmp_path_factory.mktemp("jobs2")
    s1 = run_tuning(cfg, out1, jobs=1, quick=True)
    s2 = run_tuning(cfg, out2, jobs=2, quick=True, figures=False)
    return out1 / "quick", out2 / "quick", s1, s2


def test_quick_pid_run_writes_the_files(quick_pid_runs):
    out, _, summary, _ = quick_pid_runs
    for name in ("results.csv", "convergence.csv", "table06.csv", "table07.csv", "manifest.json"):
        assert (out / name).is_file(), name
    assert len(list((out / "parts").glob("*.json"))) == 25
    figs = {p.name for p in (out / "figures").glob("*.png")}
    assert {"zero_input_best.png", "step_best.png", "convergence_k75_ITAE.png"} <= figs
    df = pd.read_csv(out / "results.csv")
    assert list(df.columns) == [
        "run_id", "study", "controller", "bounds", "cost", "optimizer", "repeat", "seed", "best_cost",
        "kp", "ki", "kd", "lam", "mu", "n_evals", "wall_s", "status", *METRIC_COLUMNS,
    ]  # fmt: skip
    assert len(df) == 5 * 5 * 2 and (df["status"] == "ok").all()
    assert (df["n_evals"] == 6 * 6).all()
    assert df["lam"].isna().all()
    t6 = pd.read_csv(out / "table06.csv")
    assert list(t6.columns) == ["cost", "statistic", "ALO", "PSO", "GWO", "WOA", "MFO"]
    assert list(t6["statistic"][:4]) == ["mean", "std", "max", "min"] and len(t6) == 20
    t7 = pd.read_csv(out / "table07.csv")
    assert list(t7["row"]) == ["ISE", "IAE", "ITSE", "ITAE", "ZLG"]
    assert {"best_cost", "kp", "ki", "kd", "Tr", "Ts", "Mp", "Ess"} <= set(t7.columns)
    conv = pd.read_csv(out / "convergence.csv")
    assert len(conv) == len(df) * 6
    assert (conv.groupby("run_id")["best_cost"].apply(lambda s: s.is_monotonic_decreasing)).all()
    man = json.loads((out / "manifest.json").read_text())
    assert man["quick"] is True and man["finished"] is not None and len(man["seeds"]) == 50
    assert man["seeds"][df["run_id"][0]] == int(df["seed"][0])
    assert {"config_hash", "versions", "git", "machine", "started"} <= set(man)
    assert summary.summary["failed_runs"] == 0 and summary.files[-1] == str(out / "manifest.json")


def test_jobs_do_not_change_results(quick_pid_runs):
    out1, out2, _, _ = quick_pid_runs
    _same_outputs(out1, out2)


def test_failed_group_is_recorded_not_dropped(tmp_path):
    """An optimisation that raises gives one row per run with status 'error: ...' (lam outside [0, 2])."""
    cfg = load_config(ROOT / "configs" / "backlash_fopid.yaml")
    g = expand_groups(cfg, quick=True)[0]
    g.upper = [75.0, 75.0, 75.0, 3.0, 1.0]
    part = run_group(g, tmp_path / "part.json")
    assert len(part["rows"]) == 2
    assert all(r["status"].startswith("error: ConfigError") for r in part["rows"])
    assert json.loads((tmp_path / "part.json").read_text())["rows"] == part["rows"]


KILL_CONFIG = """
name: killme
study: tuning
plant: {type: dc_motor, delay: 0.01}
nonlinearity: {type: backlash, H: 0.05, k: 1}
controller: {type: pid, N_F: 1000, derivative_on: measurement}
simulation: {t_final: 10}
tuning:
  optimizers: [ALO, PSO, GWO]
  costs: [ISE, ITAE, ZLG]
  bounds: {k75: {kp: [0, 75], ki: [0, 75], kd: [0, 75]}}
  tables: {statistics: {k75: table06}, best: table07}
  quick: {repeats: 2, agents: 8, iterations: 20, t_final: 8}
"""


def test_sigkill_then_rerun_resumes_and_equals_an_uninterrupted_run(tmp_path):
    cfg_path = tmp_path / "killme.yaml"
    cfg_path.write_text(KILL_CONFIG)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "fopidlab.cli", "run", str(cfg_path), "--out", str(out), "--jobs", "2"]
    cmd.append("--quick")
    parts = out / "quick" / "parts"
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (parts.is_dir() and any(parts.glob("*.json"))):
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its loky workers (a session of their own)
        proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in parts.glob("*.json")}
    assert 1 <= len(before) < 9, "the kill must land mid-way"
    assert not (out / "quick" / "results.csv").exists()

    # the rerun: the same command, in this process (a new interpreter and its two loky workers cost ~6 s CPU
    # of imports; the killed run above is the subprocess whose CLI and workers die)
    from typer.testing import CliRunner

    from fopidlab.cli import app

    done = CliRunner().invoke(app, cmd[3:])
    assert done.exit_code == 0, done.output
    assert f"9 ({len(before)} reused" in done.stdout
    for name, mtime in before.items():  # finished groups were not repeated
        assert (parts / name).stat().st_mtime_ns == mtime

    ref = tmp_path / "uninterrupted"
    run_tuning(load_config(cfg_path), ref, jobs=1, quick=True, figures=False)
    _same_outputs(ref / "quick", out / "quick")


def test_config_errors_are_one_line_with_the_field(tmp_path):
    base = KILL_CONFIG.replace("name: killme\n", "")
    with pytest.raises(ConfigError, match=r"x\.yaml:8: tuning\.optimizers\[2\]: unknown optimizer 'GWX'"):
        _config(base.replace("[ALO, PSO, GWO]", "[ALO, PSO, GWX]"), tmp_path, "x")
    # a parameter neither bounded nor fixed: caught when the config is loaded (issue 11 item 3)
    with pytest.raises(ConfigError, match=r"y\.yaml:10: tuning\.bounds\.k75: kd neither bounded nor fixed"):
        _config(base.replace("kd: [0, 75]}}", "}}"), tmp_path, "y")
    with pytest.raises(ConfigError, match=r"tuning\.quick\.speed: unknown key"):
        _config(base.replace("t_final: 8}", "speed: 8}"), tmp_path, "z")
    with pytest.raises(ConfigError, match=r"tuning: required"):
        expand_groups(config_from_dict(parse_yaml("study: tuning\nplant: {type: dc_motor}\n"), "w.yaml"))


# --------------------------------------------------------------------------------------------------------
# the paper's Table 7 loop
# --------------------------------------------------------------------------------------------------------


def test_table7_gains_give_table7_rise_time_and_overshoot():
    """Dakua & Pati (2024), section 5.1.1, Table 7 (transcribed in fopidlab/reference/dakua_pati_tuning.json):
    the best PID per cost with its step specifications. On the loop of configs/backlash_pid.yaml (derivative
    on the measured output) the paper's own gains reproduce rise time within 2 % and overshoot within
    0.3 percentage points for all five rows."""
    cfg = load_config(ROOT / "configs" / "backlash_pid.yaml")
    assert cfg.loop.controller.derivative_on == "measurement"
    rows = REFERENCE["table07"]["rows"]
    names = ["ISE", "IAE", "ITSE", "ITAE", "ZLG"]
    th = np.array([[rows[n]["kp"], rows[n]["ki"], rows[n]["kd"]] for n in names])
    sp = outcome_specs(simulate(cfg.loop, th, cfg.settings, full=True))
    for i, n in enumerate(names):
        assert abs(sp.rise_time[i] / rows[n]["Tr"] - 1) <= 0.02, (n, sp.rise_time[i], rows[n]["Tr"])
        assert abs(sp.overshoot_pct[i] - rows[n]["Mp"]) <= 0.3, (n, sp.overshoot_pct[i], rows[n]["Mp"])


# --------------------------------------------------------------------------------------------------------
# statistics
# --------------------------------------------------------------------------------------------------------


def test_holm_adjustment():
    """Holm (1979), Scand. J. Statist. 6(2):65-70: sorted p_(i) times (m - i), running max, capped at 1."""
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
    np.testing.assert_allclose(holm([0.5, 0.001]), [0.5, 0.002])
    assert np.isnan(holm([np.nan, 0.02])[0]) and holm([np.nan, 0.02])[1] == 0.02


def _synthetic(values: dict[str, np.ndarray], cost: str = "ISE") -> pd.DataFrame:
    rows = []
    for o, v in values.items():
        for r, x in enumerate(v):
            rows.append(
                {"bounds": "k75", "cost": cost, "optimizer": o, "repeat": r, "best_cost": x, "status": "ok"}
            )
    return pd.DataFrame(rows)


def test_stats_on_a_synthetic_table():
    """A < B < C in every one of n = 10 repeats: mean ranks 1, 2, 3; Friedman (1937)
    chi^2 = 12 / (n k (k+1)) sum R_j^2 - 3 n (k+1) = 12/120 (10^2 + 20^2 + 30^2) - 120 = 20 (k = 3, df = 2,
    p = e^-10); every Wilcoxon signed-rank test has all 10 differences of one sign, exact two-sided
    p = 2 / 2^10 (Wilcoxon 1945), Holm-adjusted x3 -> 0.00586; A is significantly best."""
    rng = np.random.default_rng(0)
    base = rng.random(10)
    df = _synthetic({"A": base, "B": base + 1 + rng.random(10), "C": base + 3 + rng.random(10)})
    summary, pairs = compare_optimizers(df)
    row = summary.iloc[0]
    assert row["n_repeats"] == 10
    np.testing.assert_allclose(row["friedman_chi2"], 20.0)
    np.testing.assert_allclose(row["friedman_p"], np.exp(-10.0), rtol=1e-9)
    assert (row["mean_rank_A"], row["mean_rank_B"], row["mean_rank_C"]) == (1.0, 2.0, 3.0)
    np.testing.assert_allclose(pairs["p"], 2 / 2**10)
    np.testing.assert_allclose(pairs["p_holm"], 3 * 2 / 2**10)
    assert row["best"] == "A" and bool(row["best_significant"])
    # identical distributions (a permutation): no significant best; a failed run drops its repeat
    df2 = _synthetic({"A": base, "B": base[::-1], "C": np.roll(base, 3)})
    df2.loc[0, "status"] = "error: x"
    s2, _ = compare_optimizers(df2)
    assert s2.iloc[0]["n_repeats"] == 9 and not s2.iloc[0]["best_significant"]
    # the same optimum up to floating-point noise: ties at 6 significant digits, "significant" on raw values
    df3 = _synthetic({"A": 0.68 + base * 1e-13, "B": 0.68 + 2e-13 + base * 1e-13, "C": 0.68 + 4e-13 + base})
    assert not compare_optimizers(df3)[0].iloc[0]["best_significant"]
    assert compare_optimizers(df3, digits=None)[0].iloc[0]["best_significant"]


def test_stats_command(tmp_path, quick_pid_runs):
    from typer.testing import CliRunner

    from fopidlab.cli import app

    out = quick_pid_runs[0]
    res = CliRunner().invoke(app, ["stats", str(out)])
    assert res.exit_code == 0, res.output
    assert "table06:" in res.output and "table07:" in res.output and "k75 ZLG: chi2" in res.output
    st = pd.read_csv(out / "stats.csv")
    assert list(st["cost"]) == ["ISE", "IAE", "ITSE", "ITAE", "ZLG"]
    assert len(pd.read_csv(out / "stats_pairwise.csv")) == 5 * 10
    res = CliRunner().invoke(app, ["stats", str(tmp_path / "nothing")])
    assert res.exit_code == 2 and "no such run folder" in res.output


def test_time_offset_weights_by_t_plus_t0():
    """{ITSE: {time_offset: t0}} is int (t + t0) e^2 = ITSE + t0 ISE (zero error before a step at t0)."""
    cfg = load_config(ROOT / "configs" / "backlash_pid.yaml")
    s = SimulationSettings(t_final=3.0)
    th = np.array([[75.0, 0.0, 56.228], [72.69, 0.0, 74.997]])
    out = simulate(cfg.loop, th, s)
    np.testing.assert_array_equal(population_cost(cfg.loop, s, get_cost("ITSE"), 1.0)(th), out.itse + out.ise)
    np.testing.assert_array_equal(
        population_cost(cfg.loop, s, get_cost("ITAE"), 2.0)(th), out.itae + 2.0 * out.iae
    )
    with pytest.raises(ConfigError, match="time_offset applies to ITSE and ITAE only"):
        parse_tuning(
            {"optimizers": ["PSO"], "costs": [{"ISE": {"time_offset": 1}}], "bounds": {"b": {"kp": [0, 1]}}}
        )


# --------------------------------------------------------------------------------------------------------
# result columns from the controller's own parameter names
# --------------------------------------------------------------------------------------------------------


def test_result_columns_follow_the_controllers_parameter_names(tmp_path, monkeypatch):
    """results.csv and the best table carry Kc, Ti (not kp..mu); each row's values, re-simulated, give its
    best cost (so they sit in the right columns); the shipped family keeps its kp..mu layout."""
    monkeypatch.setitem(controllers.REGISTRY, "ideal_pi", IdealPI)
    assert gain_columns(("kp", "ki", "kd")) == ("kp", "ki", "kd", "lam", "mu")  # PID: the paper layout
    cfg = _config(
        "name: ipi\nstudy: tuning\nplant: {type: dc_motor}\nnonlinearity: {type: backlash, H: 0.05}\n"
        "controller: {type: ideal_pi}\nsimulation: {t_final: 2}\n"
        "tuning: {optimizers: [PSO], costs: [IAE], repeats: 2, agents: 4, iterations: 2,\n"
        "  bounds: {b: {Kc: [1, 20], Ti: [0.5, 5]}}, tables: {statistics: {b: t_stats}, best: t_best}}\n",
        tmp_path,
    )
    run_tuning(cfg, tmp_path / "out", jobs=1, figures=False)
    df = pd.read_csv(tmp_path / "out" / "results.csv")
    assert list(df.columns) == [
        "run_id", "study", "controller", "bounds", "cost", "optimizer", "repeat", "seed", "best_cost",
        "Kc", "Ti", "n_evals", "wall_s", "status", *METRIC_COLUMNS,
    ]  # fmt: skip
    assert (df["status"] == "ok").all() and df["Kc"].between(1, 20).all() and df["Ti"].between(0.5, 5).all()
    out = simulate(cfg.loop, df[["Kc", "Ti"]].to_numpy(), cfg.settings)
    np.testing.assert_allclose(out.iae, df["best_cost"], rtol=1e-12)
    best = pd.read_csv(tmp_path / "out" / "t_best.csv")
    assert {"Kc", "Ti"} <= set(best.columns) and not {"kp", "lam"} & set(best.columns)
