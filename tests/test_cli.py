"""The command line: version, help, simulate / run outputs, bench, one-line user errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import REPO
from typer.testing import CliRunner

from fopidlab import __version__, studies
from fopidlab.cli import app
from fopidlab.config import STUDY_SECTIONS, known_studies
from fopidlab.studies import simulate as simulate_module

runner = CliRunner()

SHORT_PID = """\
name: short_pid
plant: {type: dc_motor, delay: 0.01}
nonlinearity: {type: backlash, H: 0.05, k: 1}
controller: {type: pid, kp: 72.69, ki: 0, kd: 74.997, N_F: 1000, derivative_on: measurement}
simulation: {t_final: 2, dt: 1e-3}
"""

SHORT_ZERO = """\
plant: {type: dc_motor, delay: 0.01}
nonlinearity: {type: backlash, H: 0.05, k: 1}
simulation: {t_final: 30, dt: 1e-2, reference: zero, initial_output: 1}
"""


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.stdout.strip() == f"fopidlab {__version__}"


@pytest.mark.parametrize("args", [[], ["simulate"], ["run"], ["bench"]])
def test_help(args):
    result = runner.invoke(app, [*args, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage" in result.stdout
    if args == ["simulate"]:
        assert "--out" in result.stdout
    if args == ["run"]:
        assert "--jobs" in result.stdout and "--quick" in result.stdout
    if args == ["bench"]:
        assert "--json" in result.stdout


def test_no_args_shows_help():
    result = runner.invoke(app, [])
    assert "simulate" in result.output and "bench" in result.output


def _config(tmp_path: Path, text: str, name: str = "cfg") -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


def test_simulate_writes_csv_png_summary(tmp_path):
    cfg = _config(tmp_path, SHORT_PID)
    out = tmp_path / "out"
    result = runner.invoke(app, ["simulate", str(cfg), "--out", str(out)])
    assert result.exit_code == 0, result.output
    df = pd.read_csv(out / "response.csv")
    assert list(df.columns) == ["t", "r", "e", "u", "v", "y"]
    assert len(df) == 2001
    assert df["t"].iloc[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(df["e"], df["r"] - df["y"], atol=1e-8)
    assert (df["r"] == 1.0).all()
    png = (out / "response.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["name"] == "short_pid" and summary["status"] == "ok"
    assert summary["step"]["rise_time"] > 0
    text = result.stdout
    for word in ("final value", "peak", "ISE", "IAE", "rise time", "settling time", "overshoot"):
        assert word in text, text


def test_simulate_default_out_dir_and_stride(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = _config(tmp_path, SHORT_ZERO, name="zero_in")
    result = runner.invoke(app, ["simulate", str(cfg), "--every", "10"])
    assert result.exit_code == 0, result.output
    df = pd.read_csv(tmp_path / "runs" / "zero_in" / "response.csv")
    assert len(df) == 301 and df["t"].iloc[1] == pytest.approx(0.1)
    assert (df["r"] == 0.0).all() and df["y"].iloc[0] == pytest.approx(1.0)
    assert "oscillation" in result.stdout or "no steady oscillation" in result.stdout


def test_simulate_csv_decimation_cap(tmp_path, monkeypatch):
    monkeypatch.setattr(simulate_module, "MAX_CSV_ROWS", 501)
    cfg = _config(tmp_path, SHORT_PID)
    result = runner.invoke(app, ["simulate", str(cfg), "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    df = pd.read_csv(tmp_path / "o" / "response.csv")
    assert len(df) == 501 and df["t"].iloc[1] == pytest.approx(4e-3)
    assert "every 4 samples" in result.stdout


def test_run_dispatches_on_study(tmp_path):
    cfg = _config(tmp_path, "study: simulate\n" + SHORT_PID)
    out = tmp_path / "run_out"
    result = runner.invoke(app, ["run", str(cfg), "--out", str(out), "--jobs", "2", "--quick"])
    assert result.exit_code == 0, result.output
    assert (out / "response.csv").exists() and (out / "response.png").exists()
    # every registered study has a Study class (each module of fopidlab/studies/ imported by the listing)
    assert set(known_studies()) == set(studies.STUDIES) >= {"simulate", "tuning", "analyze", "diagnose"}


def test_run_registered_study(tmp_path, monkeypatch):
    calls = []

    class Fake(studies.Study):  # no ``name`` in the body: registered by hand below, undone after the test
        def compute(self, config, *, jobs, quick, progress):
            calls.append((config.name, jobs, quick))
            return studies.Result(summary={"study": "fake", "best": {"cost": 0.5}})

    monkeypatch.setitem(STUDY_SECTIONS, "fake", {})
    monkeypatch.setitem(studies.STUDIES, "fake", Fake)
    cfg = _config(tmp_path, "study: fake\nplant: {type: dc_motor}\n", name="f")
    result = runner.invoke(app, ["run", str(cfg), "-j", "3", "--out", str(tmp_path / "x")])
    assert result.exit_code == 0, result.output
    assert calls == [("f", 3, False)]
    assert "cost: 0.5" in result.stdout
    assert (tmp_path / "x").is_dir()  # the (empty) result was written there


def test_run_bad_jobs_is_one_line(tmp_path):
    cfg = _config(tmp_path, SHORT_PID)
    result = runner.invoke(app, ["run", str(cfg), "--jobs", "0"])
    assert result.exit_code == 2
    assert result.stderr.strip() == "fopidlab: error: --jobs: must be an integer >= 1, got 0"


def test_unwritable_out_dir_is_one_line(tmp_path):
    cfg = _config(tmp_path, SHORT_PID)
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    result = runner.invoke(app, ["simulate", str(cfg), "--out", str(blocker / "sub")])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fopidlab: error: ")


def test_bench_json_small_population():
    result = runner.invoke(app, ["bench", "--json", "--population", "4"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    for kind in ("pid", "fopid", "fopid2"):
        r = data[kind]
        assert r["population"] == 4 and r["steps"] == 20000
        assert r["sims_per_s"] > 0
        assert r["agent_steps_per_s"] == pytest.approx(r["sims_per_s"] * r["steps"])
        if "ratio" in r:  # (the reference kernels found: the tuning study's call timed beside them too)
            assert r["costs_only_sims_per_s"] > 0
            assert r["costs_only_ratio"] == pytest.approx(r["costs_only_sims_per_s"] / r["ref_sims_per_s"])
    assert data["settings"]["t_final"] == 20.0 and data["settings"]["dt"] == 1e-3


def test_bench_text():
    result = runner.invoke(app, ["bench", "-P", "2"])
    assert result.exit_code == 0, result.output
    assert "simulations/s" in result.stdout and "agent-steps/s" in result.stdout
    assert "pid" in result.stdout and "fopid" in result.stdout


def test_simulate_refuses_a_controller_without_values(tmp_path):
    """Issue 11 item 4: `simulate` on a tuning config (its controller has no gains) used to run with
    kp = ki = kd = 0; now one line, exit 2, naming the missing parameters."""
    config = str(REPO / "configs" / "backlash_pid.yaml")
    result = runner.invoke(app, ["simulate", config, "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines() == [
        "fopidlab: error: controller: no value for any of kp, ki, kd (a tuning config's controller is a "
        "template the study fills in); give the gains to simulate it"
    ]


def test_help_into_a_closed_pipe_exits_without_a_traceback():
    """``fopidlab identify --help | head -1``: the reader goes away before the help is written. Click turns
    the broken pipe into exit 1 with its streams silenced; the group's error handling must let that exit
    through (it once crashed with a traceback looking up an exception class that typer does not have)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "fopidlab.cli", "identify", "--help"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # before the interpreter has started: the help's first write meets EPIPE
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) in (0, 1)
    assert "Traceback" not in err
