"""Tuning a user's own loop, end to end through the CLI (issue 11 items 3, 4, 6): loops that are not the
papers', controllers with some parameters fixed, ``best/<box>_<cost>.yaml`` -> ``simulate`` / ``realize`` ->
the C code compiles; config errors caught at load; failed runs exit 3 and are retried.

The check behind every tuned loop: the best cost a tuning run reports is recomputed independently by
``fopidlab simulate`` on the written ``best/*.yaml`` (a fresh config load and a full-record simulation): the
two agree to 1e-9 relative, so the file holds the loop and the controller that were tuned.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import brentq
from typer.testing import CliRunner

from fopidlab.cli import app
from fopidlab.config import load_config
from fopidlab.errors import ConfigError
from fopidlab.studies import tuning_study as tuning
from fopidlab.studies.tuning_study import population_cost, run_tuning
from fopidlab.tuning import runner as tuning_runner
from fopidlab.tuning.costs import get_cost

# module-scoped fixtures: under pytest-xdist (`make test`: -n 2 --dist loadgroup) the module stays on one
# worker, so they are built once
pytestmark = pytest.mark.xdist_group("test_user_loops_tuning")

runner = CliRunner()
CC = shutil.which("cc") or shutil.which("gcc")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]

# FOPDT 2 e^{-0.5 s} / (10 s + 1), actuator saturation +-1, a PI: the PID with kd fixed at 0 by a degenerate
# bound (the search is 2-D: kp, ki)
FOPDT_PI = """
name: fopdt_pi
study: tuning
plant: {type: transfer_function, num: [2], den: [10, 1], delay: 0.5}
nonlinearity: {type: saturation, limit: 1}
controller: {type: pid, N_F: 100}
simulation: {t_final: 40, dt: 0.01}
tuning:
  optimizers: [PSO]
  costs: [IAE, ISE]
  repeats: 10
  bounds:
    k5: {kp: [0, 5], ki: [0, 2], kd: [0, 0]}
  quick: {repeats: 2, agents: 4, iterations: 3, t_final: 20}
"""

# a third-order plant 1/(s + 1)^3 behind a backlash, a FOPID whose orders the controller section fixes
THIRD_FOPID = """
name: third_fopid
study: tuning
plant: {type: transfer_function, num: [1], den: [1, 3, 3, 1]}
nonlinearity: {type: backlash, H: 0.02}
controller: {type: fopid, lam: 0.9, mu: 0.6, N_F: 100, approximation: {N: 3, band: [0.01, 100]}}
simulation: {t_final: 30, dt: 0.01}
tuning:
  optimizers: [GWO]
  costs: [ITAE]
  bounds:
    g3: {kp: [0.1, 3], ki: [0.05, 1], kd: [0, 2]}
  quick: {repeats: 2, agents: 4, iterations: 2, t_final: 10}
"""

# a slow heater with dead time under a sampled discrete FOPID (the incubator's controller kind) with a
# clamped output; kd and mu fixed by tuning.fixed (a PI^lambda)
DISCRETE_PILAMBDA = """
name: heater_discrete
study: tuning
plant: {type: transfer_function, num: [0.5], den: [200, 1], delay: 20}
controller: {type: discrete_fopid, T: 5, M: 4, u_min: 0, u_max: 100}
simulation: {t_final: 2000, dt: 1, amplitude: 30}
tuning:
  optimizers: [PSO]
  costs: [IAE]
  fixed: {kd: 0, mu: 1}
  bounds:
    b1: {kp: [0, 20], ki: [0, 0.5], lam: [0.5, 1]}
  quick: {repeats: 2, agents: 4, iterations: 2, t_final: 1000}
"""

# name -> (config, the cost whose best/*.yaml is realized, box, free and fixed parameters)
LOOPS = {
    "fopdt_pi": (FOPDT_PI, "IAE", "k5", {"kp": (0, 5), "ki": (0, 2)}, {"kd": 0.0}),
    "third_fopid": (THIRD_FOPID, "ITAE", "g3", {"kp": (0.1, 3), "ki": (0.05, 1), "kd": (0, 2)},
                    {"lam": 0.9, "mu": 0.6}),
    "heater_discrete": (DISCRETE_PILAMBDA, "IAE", "b1", {"kp": (0, 20), "ki": (0, 0.5), "lam": (0.5, 1)},
                        {"kd": 0.0, "mu": 1.0}),
}  # fmt: skip


def _write(tmp_path: Path, text: str, name: str = "loop") -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


def _invoke(*args: str):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """name -> (config file, run folder) of the loop's quick tuning study through the CLI, run once."""
    done: dict[str, tuple[Path, Path]] = {}

    def get(name: str) -> tuple[Path, Path]:
        if name not in done:
            folder = tmp_path_factory.mktemp(name)
            config = _write(folder, LOOPS[name][0], name)
            res = _invoke("run", config, "--out", folder / "run", "--quick", "--jobs", "1")
            assert res.exit_code == 0, res.output
            assert "study: tuning (quick)" in res.stdout and "shortened:" in res.stdout
            done[name] = (config, folder / "run")
        return done[name]

    return get


@pytest.mark.parametrize("name", sorted(LOOPS))
def test_user_loop_quick_tuning_to_simulate_and_realize(tmp_path, quick_run, name):
    _, cost, box, free, fixed = LOOPS[name]
    _, run_dir = quick_run(name)
    df = pd.read_csv(run_dir / "quick" / "results.csv")
    assert (df["status"] == "ok").all() and len(df) == 2 * df["cost"].nunique()
    for p, (lo, hi) in free.items():
        assert df[p].between(lo, hi).all(), p
    for p, value in fixed.items():  # fixed parameters: their value in every row, never searched
        assert (df[p] == value).all(), p

    best_file = run_dir / "quick" / "best" / f"{box}_{cost}.yaml"
    best_row = df.loc[df["cost"] == cost].sort_values("best_cost").iloc[0]
    cfg = load_config(best_file)
    assert cfg.study == "simulate"
    for p in cfg.loop.controller.param_names:
        assert getattr(cfg.loop.controller, p) == best_row[p], p

    sim_dir = tmp_path / "sim"
    res = _invoke("simulate", best_file, "--out", sim_dir)
    assert res.exit_code == 0, res.output
    summary = json.loads((sim_dir / "summary.json").read_text())
    # the independent recomputation: simulate's cost of the written config == the tuning run's best cost
    assert summary[cost.lower()] == pytest.approx(best_row["best_cost"], rel=1e-9, abs=0)

    real_dir = tmp_path / "realize"
    res = _invoke("realize", run_dir, "--cost", cost, "--out", real_dir)
    assert res.exit_code == 0, res.output
    assert res.stdout.splitlines()[0] == f"{best_file}:"
    (c_file,) = real_dir.glob("*_controller.c")
    if CC is None:
        pytest.skip("no C compiler")
    done = subprocess.run([CC, *CFLAGS, "-c", str(c_file), "-o", str(tmp_path / "c.o")], capture_output=True)
    assert done.returncode == 0, done.stderr.decode()


def test_best_config_is_taken_by_stability(quick_run):
    """The FOPID loop's best/*.yaml as it is for `stability` (Matignon's test needs the gains it holds)."""
    _, run_dir = quick_run("third_fopid")
    res = _invoke("stability", run_dir / "quick" / "best" / "g3_ITAE.yaml", "--json")
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)
    best = load_config(run_dir / "quick" / "best" / "g3_ITAE.yaml").loop.controller
    assert (rep["controller"]["lam"], rep["controller"]["mu"]) == (0.9, 0.6)
    assert rep["controller"]["kp"] == best.kp


def test_best_config_is_taken_by_analyze(tmp_path, quick_run):
    """The PI loop's best/*.yaml as it is for `analyze`; its phase margin against an independent
    calculation: L(jw) = (kp + ki/(jw)) 2 e^{-0.5 jw} / (10 jw + 1) (kd = 0: the derivative branch is zero),
    the gain crossover by brentq on |L| = 1, PM = 180 deg + arg L(jwc)."""
    _, run_dir = quick_run("fopdt_pi")
    best = run_dir / "quick" / "best" / "k5_IAE.yaml"
    res = _invoke("analyze", best, "--out", tmp_path / "an")
    assert res.exit_code == 0, res.output
    (exact,) = [m for m in json.loads((tmp_path / "an" / "analysis.json").read_text())["margins"]
                if m["variant"] == "exact"]  # fmt: skip
    c = load_config(best).loop.controller

    def loop_gain(w: float) -> complex:
        s = 1j * w
        return (c.kp + c.ki / s) * 2.0 * np.exp(-0.5 * s) / (10.0 * s + 1.0)

    wc = brentq(lambda w: abs(loop_gain(w)) - 1.0, 1e-3, 100.0)
    pm = 180.0 + np.degrees(np.angle(loop_gain(wc)))
    assert exact["gain_crossover_rad_s"] == pytest.approx(wc, rel=1e-6)
    assert exact["phase_margin_deg"] == pytest.approx(pm, rel=1e-6)


def test_realize_run_dir_lists_the_choices(tmp_path, quick_run):
    config, run_dir = quick_run("fopdt_pi")
    res = _invoke("realize", run_dir, "--out", tmp_path / "r")
    assert res.exit_code == 2
    assert res.stderr.strip().splitlines() == [
        f"fopidlab: error: {run_dir / 'quick' / 'best'}: 2 best controllers; choose one with --cost COST "
        "and/or --box BOX among k5_IAE, k5_ISE (<box>_<cost>)"
    ]
    res = _invoke("realize", run_dir, "--cost", "ITAE")
    assert res.exit_code == 2 and "nothing matches --cost ITAE" in res.stderr and "k5_ISE" in res.stderr
    res = _invoke("realize", tmp_path, "--out", tmp_path / "r")
    assert res.exit_code == 2 and "no best/<box>_<cost>.yaml in this folder" in res.stderr
    res = _invoke("realize", config, "--box", "k5")
    assert res.exit_code == 2 and "--box: only with the folder of a tuning run" in res.stderr


# --------------------------------------------------------------------------------------------------------
# fixed parameters: three spellings, one search; the search is over the free parameters only
# --------------------------------------------------------------------------------------------------------

PI_BASE = """
name: pi
study: tuning
plant: {type: transfer_function, num: [2], den: [10, 1], delay: 0.5}
nonlinearity: {type: saturation, limit: 1}
controller: {type: pid, N_F: 100CTRL}
simulation: {t_final: 8, dt: 0.01}
tuning: {optimizers: [PSO], costs: [IAE], repeats: 2, agents: 4, iterations: 3,FIXED
  bounds: {k5: {BOX}}}
"""


def _pi(
    tmp_path: Path, ctrl: str = "", fixed: str = "", box: str = "", name: str = "pi",
    bounds: str = "kp: [0, 5], ki: [0, 2]",
):  # fmt: skip
    text = PI_BASE.replace("CTRL", ctrl).replace("FIXED", fixed).replace("BOX", bounds + box)
    return load_config(_write(tmp_path, text, name))


def test_fixed_parameter_three_ways_give_one_search(tmp_path):
    """kd: [0, 0], tuning.fixed {kd: 0} and the controller section's kd: 0 are one and the same 2-D search
    (same run ids, seeds, numbers); each row's best cost is the cost of its full (kp, ki, 0) vector,
    recomputed here by the population cost of the loop with kd = 0 inserted by hand."""
    frames = []
    for i, kw in enumerate(({"box": ", kd: [0, 0]"}, {"fixed": " fixed: {kd: 0},"}, {"ctrl": ", kd: 0"})):
        cfg = _pi(tmp_path, **kw, name=f"pi{i}")
        frames.append(run_tuning(cfg, None, jobs=1, figures=False).results.drop(columns=["wall_s"]))
    pd.testing.assert_frame_equal(frames[0], frames[1])
    pd.testing.assert_frame_equal(frames[0], frames[2])
    df = frames[0]
    assert (df["kd"] == 0).all() and (df["n_evals"] == 4 * 4).all()
    full = np.column_stack([df["kp"], df["ki"], np.zeros(len(df))])
    recomputed = population_cost(cfg.loop, cfg.settings, get_cost("IAE"))(full)
    np.testing.assert_allclose(recomputed, df["best_cost"], rtol=1e-12)


# --------------------------------------------------------------------------------------------------------
# config errors caught when the config is loaded: one line naming field and line
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"box": ""}, r"pi\.yaml:9: tuning\.bounds\.k5: kd neither bounded nor fixed: give kd: \[low, "),
        ({"box": ", kd: [1, 0]"}, r"pi\.yaml:9: tuning\.bounds\.k5\.kd: low must not exceed high"),
        ({"box": ", kd: [0, 0], kx: [0, 1]"},
         r"pi\.yaml:9: tuning\.bounds\.k5\.kx: unknown parameter \(the parameters of pid: kp, ki, kd\)"),
        ({"box": ", kd: [0, 1]", "fixed": " fixed: {kd: 0},"},
         r"pi\.yaml:9: tuning\.bounds\.k5\.kd: also in tuning\.fixed"),
        ({"bounds": "kp: [1, 1], ki: [1, 1], kd: [0, 0]"},
         r"pi\.yaml:9: tuning\.bounds\.k5: nothing to search"),
        ({"box": ", kd: [0, 0]", "fixed": " quick: {agents: 1},"},
         r"pi\.yaml:8: tuning\.quick\.agents: PSO with the --quick budget: n_agents must be >= 2, got 1"),
        ({"box": ", kd: [0, 0]", "fixed": " quick: {t_final: 0.012},"},
         r"pi\.yaml:8: tuning\.quick\.t_final: must be at least two steps of simulation\.dt "
         r"\(0\.012 < 2 \* 0\.01\)"),
    ],
)  # fmt: skip
def test_tuning_config_errors_at_load(tmp_path, kw, message):
    with pytest.raises(ConfigError, match=message):
        _pi(tmp_path, **kw)


def test_orders_outside_0_2_and_nan_cost_parameters_at_load(tmp_path):
    fopid = THIRD_FOPID.replace("lam: 0.9, mu: 0.6, ", "").replace(
        "kd: [0, 2]}", "kd: [0, 2], lam: [0.5, 2.5], mu: [0, 1]}"
    )
    lam = r"x\.yaml:12: tuning\.bounds\.g3\.lam: 2\.5 is not a value fopid accepts "
    with pytest.raises(ConfigError, match=lam + r"\(controller\.lam must be in \[0, 2\], got 2\.5\)"):
        load_config(_write(tmp_path, fopid, "x"))
    nan_beta = THIRD_FOPID.replace("costs: [ITAE]", "costs: [{ZLG: {beta: .nan}}]")
    with pytest.raises(
        ConfigError, match=r"y\.yaml:10: tuning\.costs\[0\]\.ZLG\.beta: must be a finite number"
    ):
        load_config(_write(tmp_path, nan_beta, "y"))


# --------------------------------------------------------------------------------------------------------
# loud failures: exit 3 with the reasons, failed groups retried
# --------------------------------------------------------------------------------------------------------


def test_failed_runs_exit_3_and_are_retried(tmp_path, monkeypatch):
    """A group whose optimisation raises (here ISE's, by a patched objective) -> its 2 runs are 'error: ...'
    rows, `run` prints the count per reason and exits 3; the rerun recomputes that group (only)."""
    config = _write(tmp_path, FOPDT_PI)
    real = tuning.population_cost

    def broken(loop, settings, cost, time_offset=0.0):
        if cost.name == "ISE":
            raise RuntimeError("simulated worker failure")
        return real(loop, settings, cost, time_offset)

    monkeypatch.setattr(tuning_runner, "population_cost", broken)  # run_group looks it up there
    out = tmp_path / "run"
    res = _invoke("run", config, "--out", out, "--quick", "--jobs", "1")
    assert res.exit_code == 3, res.output
    assert res.stderr.splitlines() == [
        "fopidlab: 2 run(s) failed, by reason:",
        "  2 x error: RuntimeError: simulated worker failure",
    ]
    assert "failed_runs: 2" in res.stdout
    monkeypatch.setattr(tuning_runner, "population_cost", real)
    res = _invoke("run", config, "--out", out, "--quick", "--jobs", "1")
    assert res.exit_code == 0, res.output
    assert "groups: 2 (1 reused from parts/, 1 computed)" in res.stdout
    df = pd.read_csv(out / "quick" / "results.csv")
    assert (df["status"] == "ok").all()
