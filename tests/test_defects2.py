"""Issue 22, the rest of the defect list: provenance in every run folder, ``DiagnoseStudy``'s compute / run
contract, the files line, constant-input records, ``sweep.tables`` checked at load, and SIGKILL mid-write.

Reference values are computed in each test independently of the code under test (``git describe`` run
here, ``os.cpu_count()``, ``importlib.metadata``, the clock around the command, the files listed on disk).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from fopidlab.cli import app
from fopidlab.errors import ConfigError

runner = CliRunner()
REPO = Path(__file__).resolve().parents[1]
LOOP = """\
name: small
plant: {type: transfer_function, num: [1], den: [1, 2, 1]}
controller: {type: pid, kp: 2, ki: 1, kd: 0}
simulation: {t_final: 2, dt: 0.01}
"""
MODEL = "plant: {type: transfer_function, num: [1], den: [5, 1]}\n"


def _csv(path: Path, t: np.ndarray, u: np.ndarray, y: np.ndarray) -> Path:
    rows = (f"{a:g},{b:.12g},{c:.12g}\n" for a, b, c in zip(t, u, y, strict=True))
    path.write_text("t,u,y\n" + "".join(rows))
    return path


def _describe() -> str | None:
    """``git describe`` of the checkout, run here (what provenance.json must hold)."""
    if not (REPO / ".git").exists():
        return None
    res = subprocess.run(["git", "describe", "--always", "--dirty", "--tags"], cwd=REPO, capture_output=True,
                         text=True, timeout=10)  # fmt: skip
    return res.stdout.strip() or None if res.returncode == 0 else None


def _check_provenance(folder: Path, elapsed: float, seeds=None) -> dict:
    prov = json.loads((folder / "provenance.json").read_text())
    assert prov["versions"]["fopidlab"] == metadata.version("fopidlab")
    assert prov["git"]["commit"] == _describe()
    assert prov["machine"]["cpu_count"] == os.cpu_count()
    assert 0.0 < prov["wall_s"] <= elapsed + 0.01  # within the time the test saw the command take
    assert prov["seeds"] == seeds
    assert not (folder / "INCOMPLETE").exists()
    return prov


# --------------------------------------------------------------------------------------------------------
# 1. provenance
# --------------------------------------------------------------------------------------------------------


def test_simulate_analyze_sweep_and_diagnose_record_their_provenance(tmp_path, monkeypatch):
    from fopidlab.runreport.collect import read_run

    monkeypatch.chdir(tmp_path)
    noisy = LOOP.replace("simulation: {", "simulation: {noise: {std: 0.01, seed: 7}, ")
    (tmp_path / "cfg.yaml").write_text(noisy)
    t0 = time.perf_counter()
    res = runner.invoke(app, ["simulate", "cfg.yaml", "--out", "sim"])
    assert res.exit_code == 0, res.stderr
    _check_provenance(tmp_path / "sim", time.perf_counter() - t0, seeds={"noise": 7})
    prov = read_run(tmp_path / "sim").provenance  # the report shows it (no "not recorded" left)
    assert prov["seeds"] == "noise 7" and prov["fopidlab version"] == metadata.version("fopidlab")
    assert not any(v == "not recorded" for v in prov.values()), prov
    assert prov["machine"].endswith(f"{os.cpu_count()} CPUs")

    (tmp_path / "ana.yaml").write_text(
        LOOP + "study: analyze\nanalyze: {figures: false, simulate_cycle: false, disturbance: false}\n"
    )
    t0 = time.perf_counter()
    assert runner.invoke(app, ["analyze", "ana.yaml", "--out", "ana"]).exit_code == 0
    _check_provenance(tmp_path / "ana", time.perf_counter() - t0)
    assert read_run(tmp_path / "ana").provenance["wall time"] != "not recorded"

    (tmp_path / "sw.yaml").write_text(LOOP + "sweep:\n  grid: {controller.kp: [1.0, 2.0]}\n")
    t0 = time.perf_counter()
    assert runner.invoke(app, ["run", "sw.yaml", "--out", "sw"]).exit_code == 0
    _check_provenance(tmp_path / "sw", time.perf_counter() - t0)

    t = np.arange(80) * 0.5
    u = (t >= 5).astype(float)
    _csv(tmp_path / "d.csv", t, u, 1.2 * (1 - np.exp(-np.maximum(t - 5, 0) / 5)) * u)
    (tmp_path / "m.yaml").write_text(MODEL)
    t0 = time.perf_counter()
    res = runner.invoke(app, ["diagnose", "--model", "m.yaml", "--data", "d.csv", "--out", "dia", "--quick"])
    assert res.exit_code == 0, res.stderr
    _check_provenance(tmp_path / "dia", time.perf_counter() - t0)


def test_a_result_written_from_python_records_its_provenance(tmp_path):
    """Outside the CLI's run folder (``run_study(config, out_dir)``) the same file is written, with the
    seeds the result reports."""
    from fopidlab.config import config_from_dict, parse_yaml
    from fopidlab.studies import run_study

    text = LOOP.replace("simulation: {", "simulation: {noise: {std: 0.01, seed: 3}, ")
    cfg = config_from_dict(parse_yaml(text, "cfg.yaml"), None)
    t0 = time.perf_counter()
    result = run_study(cfg, tmp_path / "o")
    _check_provenance(tmp_path / "o", time.perf_counter() - t0, seeds={"noise": 3})
    assert result.seeds() == {"noise": 3}


# --------------------------------------------------------------------------------------------------------
# 2. DiagnoseStudy: compute computes, run writes
# --------------------------------------------------------------------------------------------------------


def test_diagnose_study_compute_writes_nothing_and_does_not_call_run(tmp_path, monkeypatch):
    from fopidlab.config import load_config
    from fopidlab.studies.diagnose import DiagnoseResult, DiagnoseStudy

    t = np.arange(80) * 0.5
    u = (t >= 5).astype(float)
    y = (1 - np.exp(-np.maximum(t - 6, 0) / 5)) * (t >= 6)  # the model's step response 1 s late
    _csv(tmp_path / "d.csv", t, u, y)
    study_doc = "name: dg\nstudy: diagnose\ndiagnose: {data: d.csv, max_effects: 1}\n"
    (tmp_path / "cfg.yaml").write_text(MODEL + study_doc)
    cfg = load_config(tmp_path / "cfg.yaml")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    study = DiagnoseStudy()

    def no_run(*args, **kwargs):
        raise AssertionError("compute called run")

    with monkeypatch.context() as m:
        m.setattr(DiagnoseStudy, "run", no_run)
        monkeypatch.chdir(tmp_path)
        result = study.compute(cfg, jobs=1, quick=True, progress=None)
    assert isinstance(result, DiagnoseResult) and result.files == [] and result.out_dir is None
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written anywhere
    assert result.summary["cause"] == "dead_time", result.summary["cause"]
    assert result.summary["parameters"]["dead_time"] == pytest.approx(1.0, abs=0.05)

    written = study.run(cfg, tmp_path / "out", quick=True)
    on_disk = {str(p) for p in (tmp_path / "out").iterdir()}
    assert written.files and set(written.files) <= on_disk
    assert json.loads((tmp_path / "out" / "diagnosis.json").read_text())["cause"] == "dead_time"


# --------------------------------------------------------------------------------------------------------
# 3. the files line
# --------------------------------------------------------------------------------------------------------


def test_files_are_one_readable_line_not_a_python_list():
    from fopidlab.text import files_line, plain_lines

    files = ["runs/backlash_pid/results.csv", "runs/backlash_pid/best.csv", "runs/backlash_pid/figures/c.png"]
    assert plain_lines({"name": "x", "files": files}) == [
        "name: x", "files in runs/backlash_pid/: results.csv, best.csv, figures/c.png",
    ]
    assert files_line(["results.csv"]) == "results.csv"
    assert plain_lines({"files": []}) == ["files: none"]
    assert "[" not in plain_lines({"files": files})[0]


def test_a_tuning_run_prints_its_files_without_brackets(tmp_path):
    text = (
        "study: tuning\nname: tn\nplant: {type: transfer_function, num: [1], den: [1, 1]}\n"
        "controller: {type: pid}\nsimulation: {t_final: 1, dt: 0.01}\n"
        "tuning: {optimizers: [PSO], costs: [ISE], bounds: {b: {kp: [0, 2], ki: [0, 1], kd: [0, 0.1]}},"
        " repeats: 1, agents: 3, iterations: 1}\n"
    )
    (tmp_path / "cfg.yaml").write_text(text)
    res = runner.invoke(app, ["run", str(tmp_path / "cfg.yaml"), "--out", str(tmp_path / "o"), "-j", "1"])
    assert res.exit_code == 0, res.stderr
    line = next(x for x in res.stdout.splitlines() if x.startswith("files"))
    assert line.startswith(f"files in {tmp_path / 'o'}/: ") and "[" not in line and "'" not in line
    names = line.split(": ", 1)[1].split(", ")
    assert "results.csv" in names and all((tmp_path / "o" / n).exists() for n in names)


# --------------------------------------------------------------------------------------------------------
# 4. a constant input
# --------------------------------------------------------------------------------------------------------


def test_diagnose_refuses_a_constant_input_like_identify(tmp_path):
    """u = 1 throughout, y at its level (3) with noise: no step in the record, nothing relates y to u."""
    rng = np.random.default_rng(0)
    t = np.arange(100) * 0.5
    data = _csv(tmp_path / "d.csv", t, np.ones(100), 3.0 + 0.02 * rng.standard_normal(100))
    (tmp_path / "m.yaml").write_text(MODEL)
    res = runner.invoke(app, ["diagnose", "--model", str(tmp_path / "m.yaml"), "--data", str(data),
                              "--out", str(tmp_path / "o")])  # fmt: skip
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1, res.output
    assert "the input u is constant (1) over the whole record" in lines[0]
    ident = runner.invoke(app, ["identify", "--data", str(data), "--out", str(tmp_path / "i")])
    assert ident.exit_code == 2  # identify refuses the same record


def test_a_step_from_rest_at_t0_is_still_a_record():
    """The catalogue's single-level TCLab case (tests/test_diagnosis_catalogue.py): u = 50 from t = 0, the
    output rising from its offset by K u (1 - e^{-t/tau}): accepted; the same u with the output already at
    its final level (offset + K u) is refused."""
    from fopidlab.sysid.adequacy import check_constant_input_is_a_step

    rng = np.random.default_rng(1)
    t = np.arange(801.0)
    u = np.full(t.size, 50.0)
    rise = 0.666594 * 50 * (1 - np.exp(-t / 181.6542))
    check_constant_input_is_a_step(u, 1.0 + rise + 0.3 * rng.standard_normal(t.size), "u", "d.csv")
    with pytest.raises(ConfigError, match="does not respond as to a step from rest"):
        check_constant_input_is_a_step(u, 1.0 + rise[-1] + 0.3 * rng.standard_normal(t.size), "u", "d.csv")
    check_constant_input_is_a_step(np.r_[0.0, u[1:]], np.zeros(t.size), "u", "d.csv")  # u changes: no check


# --------------------------------------------------------------------------------------------------------
# 5. sweep.tables at load
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        (
            "t1: {from: respons}",
            r"cfg\.yaml:8: sweep\.tables\.t1\.from: 'respons' is not a table of the study "
            r"\(response, metrics\)",
        ),
        ("response: {from: response}", r"cfg\.yaml:8: sweep\.tables\.response: 'response' is the name of a "
                                       r"long table"),
    ],
)
def test_sweep_tables_typos_are_refused_when_the_config_loads(tmp_path, spec, message):
    from fopidlab.config import load_config

    sweep = f"sweep:\n  grid: {{controller.kp: [1.0, 2.0]}}\n  tables:\n    {spec}\n"
    (tmp_path / "cfg.yaml").write_text(LOOP + sweep)
    with pytest.raises(ConfigError) as err:
        load_config(tmp_path / "cfg.yaml")  # nothing runs: the loader alone refuses it
    assert re.search(message, str(err.value)), str(err.value)


def test_every_declared_table_name_is_a_table_of_the_result(tmp_path):
    """Study.table_names against the result's own tables (simulate: one run, computed here)."""
    from fopidlab.config import config_from_dict, parse_yaml
    from fopidlab.studies.base import get_study

    study = get_study("simulate")
    result = study.compute(config_from_dict(parse_yaml(LOOP, "c.yaml"), None), jobs=1, quick=False,
                           progress=None)  # fmt: skip
    assert tuple(result.tables) == type(study).table_names


# --------------------------------------------------------------------------------------------------------
# 6. SIGKILL mid-write
# --------------------------------------------------------------------------------------------------------


def test_sigkill_mid_rewrite_never_leaves_the_old_marker_beside_new_files_unmarked(tmp_path):
    """tests/kill_mid_write.py kills simulate's, analyze's and diagnose's write of a new run into a folder
    that holds an earlier one, before each of its file moves: whenever any new file is there (or the old
    run's marker file is gone), INCOMPLETE is; a rerun leaves neither INCOMPLETE nor a temporary file."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run([sys.executable, str(REPO / "tests" / "kill_mid_write.py"), str(tmp_path)], env=env,
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    report = json.loads(res.stdout)
    assert set(report) == {"simulate", "analyze", "diagnose"}
    for command, got in report.items():
        kills = got["kills"]
        assert len(kills) >= 5, (command, kills)  # INCOMPLETE, >= 3 files, provenance.json
        for row in kills:
            assert row["signal"] == 9, row
            if row["new_files"] or not row["old_marker"]:
                assert row["incomplete"], (command, row)
        assert any(row["new_files"] for row in kills)  # the kills did land between new files
        assert got["after_rerun"] == [], (command, got["after_rerun"])


def test_a_data_header_naming_a_column_twice_is_one_clean_error(tmp_path):
    """'u' and ' u ' are one column once the header is stripped: refused, naming it (found by the fuzz
    test)."""
    from fopidlab.diagnosis.data import load_data
    from fopidlab.errors import ConfigError

    path = tmp_path / "d.csv"
    path.write_text("t,u,y, u \n" + "".join(f"{0.1 * k},{k % 2},{0.5 * k},{k % 2}\n" for k in range(60)))
    with pytest.raises(ConfigError, match=r"'u' more than once"):
        load_data(path, "open")
