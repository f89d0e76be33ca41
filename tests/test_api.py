"""The Python API and the result objects: docs/api.md runs as written, results written by ``write`` are the
files of the CLI, config loading does not depend on import order, ``import fopidlab`` stays cheap."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import REPO

import fopidlab as fl
from fopidlab.studies import Result, Study, get_study

ROOT = REPO
PYTHON_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def _fresh_python(code: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True)


def test_docs_api_examples_run(tmp_path, monkeypatch):
    """Every ```python block of docs/api.md, in order, in one namespace, in a temporary folder + configs/."""
    blocks = PYTHON_BLOCK.findall((ROOT / "docs" / "api.md").read_text(encoding="utf-8"))
    assert len(blocks) >= 5
    shutil.copytree(ROOT / "configs", tmp_path / "configs")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "docs_api"}
    for i, block in enumerate(blocks):
        exec(compile(block, f"docs/api.md block {i + 1}", "exec"), namespace)  # noqa: S102
    # what the examples promise: the files of the CLI and the diagnosis of the missing dead time
    assert {p.name for p in (tmp_path / "out" / "pid_eq58").iterdir()} == {
        "response.csv", "response.png", "metrics.csv", "summary.json",
    }  # fmt: skip
    tiny = tmp_path / "out" / "tiny"
    assert (tiny / "parts").is_dir() and (tiny / "results.csv").exists()
    # the in-memory tuning (no parts/) has the numbers of the written, resumable one (wall_s aside)
    written = pd.read_csv(tiny / "results.csv").drop(columns="wall_s")
    in_memory = namespace["tuned"].results.drop(columns="wall_s")
    pd.testing.assert_frame_equal(written, in_memory, check_dtype=False)
    # Oustaloup with N = 5 (configs/fopid_eq59.yaml): 2N + 1 = 11 zeros and 11 poles per fractional element
    zpk = namespace["rz"].to_frame()
    assert zpk.groupby(["element", "kind"]).size().tolist() == [11, 11, 11, 11]
    # the roots table is the report's Matignon test: its smallest |arg| and its count in the unstable sector
    st = namespace["st"]
    roots, m = st.to_frame(), st.summary["matignon"]
    assert len(roots) == m["degree"] and roots["abs_arg"].min() == pytest.approx(m["min_abs_arg"], rel=1e-12)
    assert int(roots["unstable_sector"].sum()) == m["n_unstable"]
    # the record was made with an 8-sample (0.8 s) dead time the nominal model lacks (docs/api.md)
    diag = namespace["diag"]
    assert diag.summary["cause"] == "dead_time"
    assert diag.summary["parameters"]["dead_time"] == pytest.approx(0.8, abs=0.1)


def test_load_config_needs_no_prior_import():
    """A tuning config loads in a fresh interpreter that imported nothing but fopidlab.config."""
    done = _fresh_python(
        "from fopidlab.config import load_config; c = load_config('configs/backlash_pid.yaml');"
        "print(c.study, sorted(c.sections))"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["tuning", "['tuning']"]


def test_import_fopidlab_is_cheap():
    """``import fopidlab`` (what ``fopidlab --help`` pays first) loads no numerics; the API loads on use."""
    done = _fresh_python(
        "import sys, fopidlab as fl; heavy = [m for m in ('numpy', 'numba', 'pandas', 'scipy') if m in "
        "sys.modules]; print(heavy); fl.load; print('fopidlab.api' in sys.modules)"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:2] == ["[]", "True"]


def test_simulate_result_write_matches_cli(tmp_path):
    """The result's table is the full record; write() gives the files of ``fopidlab simulate``."""
    from typer.testing import CliRunner

    from fopidlab.cli import app

    short = tmp_path / "short.yaml"  # configs/pid_eq58.yaml over 2 s
    short.write_text((ROOT / "configs" / "pid_eq58.yaml").read_text().replace("t_final: 20", "t_final: 2"))
    cfg = fl.load(short)
    res = fl.simulate(cfg)
    assert res.files == [] and not (tmp_path / "api").exists()  # nothing written yet
    files = res.write(tmp_path / "api")
    assert (
        [Path(f).name for f in files]
        == ["response.csv", "response.png", "metrics.csv", "summary.json"]
        == [Path(f).name for f in res.summary["files"]]
    )
    written = pd.read_csv(tmp_path / "api" / "response.csv")
    np.testing.assert_allclose(written.to_numpy(), res.to_frame().to_numpy(), rtol=1e-9, atol=1e-12)  # %.10g
    out = tmp_path / "cli"
    cli = CliRunner().invoke(app, ["simulate", str(short), "--out", str(out)])
    assert cli.exit_code == 0, cli.output
    for name in ("response.csv", "summary.json"):
        api_text = (tmp_path / "api" / name).read_text().replace(str(tmp_path / "api"), str(out))
        assert api_text == (out / name).read_text(), name
    assert "\n".join(res.summary_lines()).replace(str(tmp_path / "api"), str(out)) + "\n" == cli.stdout
    shorter = fl.simulate(cfg, t_final=1.0)  # a keyword override of one simulation setting
    assert shorter.summary["settings"]["t_final"] == 1.0 and len(shorter.to_frame()) == 1001


def test_study_classes_replace_the_runners():
    """Each study of configs/ is a Study subclass; running a study without a folder writes nothing."""
    for name in ("simulate", "tuning", "analyze", "loop_shaping", "incubator", "diagnose"):
        study = get_study(name)
        assert isinstance(study, Study) and study.name == name
    result = fl.run(ROOT / "configs" / "pid_eq58.yaml")
    assert isinstance(result, Result) and result.files == [] and result.summary["study"] == "simulate"
    with pytest.raises(ValueError, match="no tables"):
        Result(summary={"study": "x"}).to_frame()


def test_outputs_write_text_and_deferred_figures(tmp_path):
    """Files are written in the order added; a figure is drawn only when written, into its path."""
    from fopidlab.studies import Outputs

    drawn = []
    outputs = Outputs()
    outputs.add_text("a.csv", "x\n1\n")
    outputs.add_figure("figures/f.png", lambda path: (drawn.append(path), path.write_bytes(b"png")))
    assert outputs.names() == ["a.csv", "figures/f.png"] and outputs.text("a.csv") == "x\n1\n" and not drawn
    with pytest.raises(KeyError):
        outputs.text("figures/f.png")
    paths = outputs.write(tmp_path / "o")
    assert paths == [tmp_path / "o" / "a.csv", tmp_path / "o" / "figures" / "f.png"] == [paths[0], *drawn]
    assert (tmp_path / "o" / "a.csv").read_text() == "x\n1\n"
