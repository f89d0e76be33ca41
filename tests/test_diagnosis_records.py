"""Several records of one process (issue 18, item 4): ``--data`` given more than once, the first record the
estimation record, the others held out."""

from __future__ import annotations

import json

import numpy as np
import yaml
from typer.testing import CliRunner

from benchmarks.diagnosis_sweep import lsim_zoh, multilevel
from fopidlab.cli import app
from fopidlab.diagnosis.data import Data, combine_records
from fopidlab.diagnosis.fit import fit_blocks
from fopidlab.diagnosis.replay import ModelSimulator
from fopidlab.diagnosis.settings import DiagnosisSettings
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.engine import Loop

NUM, DEN, DT = [2.0], [5.0, 1.0], 0.5


def _record(u: np.ndarray, y: np.ndarray, src: str) -> Data:
    return Data(t=np.arange(u.size) * DT, y=y, u=u, r=None, dt=DT, kind="open", y_offset=0.0, u_offset=0.0,
                source=src)  # fmt: skip


def test_each_record_is_simulated_from_rest_and_the_others_are_held_out():
    """Two records combined: the nominal's simulation is each record's own from rest (scipy's lsim per
    record, the independent simulation; the second record does not inherit the first one's final state),
    the fit mask is the first record and the held-out mask the second."""
    rng = np.random.default_rng(3)
    u1, u2 = multilevel(rng, 120, (10, 30), 1.0), multilevel(rng, 80, (10, 30), 1.0)
    u1[-10:] = 1.0  # the first record ends far from rest
    d = combine_records([_record(u1, 0 * u1, "a.csv"), _record(u2, 0 * u2, "b.csv")])
    assert d.starts == (0, 120) and d.n == 200 and d.source == "a.csv + b.csv"
    sim = ModelSimulator(Loop(TransferFunctionPlant(num=NUM, den=DEN)), d, DiagnosisSettings())
    y, _ = sim.run([{}])
    ref = np.concatenate([lsim_zoh(NUM, DEN, u1, DT), lsim_zoh(NUM, DEN, u2, DT)])
    assert np.max(np.abs(y[0] - ref)) < 1e-3 * np.ptp(ref)
    fit = fit_blocks(d.n, DiagnosisSettings(), d.starts)
    assert fit[:120].all() and not fit[120:].any()


def test_cli_data_given_twice_scores_on_the_validation_record(tmp_path):
    """``fopidlab diagnose --data est.csv --data val.csv``: a dead time of 1.5 s hidden in both records
    (300 + 200 samples, noise 2 %), named from the estimation record and scored on the validation record
    alone (its 200 samples are the held-out samples)."""
    rng = np.random.default_rng(11)
    paths = []
    for name, n in (("est.csv", 300), ("val.csv", 200)):
        u = multilevel(rng, n, (10, 40), 1.0)
        y = lsim_zoh(NUM, DEN, u, DT, delay=1.5)
        y = y + 0.02 * np.std(y) * rng.standard_normal(n)
        p = tmp_path / name
        np.savetxt(p, np.column_stack([np.arange(n) * DT, u, y]), delimiter=",", header="t,u,y", comments="")
        paths.append(p)
    model = tmp_path / "m.yaml"
    model.write_text(yaml.safe_dump({"name": "two", "plant": {"type": "transfer_function", "num": NUM,
                                                               "den": DEN},
                                     "diagnose": {"extensions": ["dead_time", "gain", "lag"],
                                                  "refit": {"enabled": False}}}))  # fmt: skip
    out = tmp_path / "out"
    args = ["diagnose", "--model", str(model), "--data", str(paths[0]), "--data", str(paths[1])]
    r = CliRunner().invoke(app, [*args, "--out", str(out)])
    assert r.exit_code == 0, r.output
    d = json.loads((out / "diagnosis.json").read_text())
    assert d["cause"] == "dead_time", d["steps"] if "steps" in d else r.output
    assert abs(d["parameters"]["dead_time"] - 1.5) <= 0.5 * DT
    assert "est.csv + " in (out / "report.md").read_text()
    assert "fit on the first (300 samples), scored on the others, 200 samples (held out)" in (
        out / "report.md"
    ).read_text()
    # several closed-loop records: tests/test_diagnosis_closed_direct.py (each from its own reference change)
