"""Every command accepts a fractional plant: one FOPDT-alpha loop (saturation, FOPID) through simulate,
analyze, stability, realize, a tuning run, a sweep and diagnose, each through the CLI (exit 0 and the
command's own output checked against a number computed here where one exists)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from fopidlab.cli import app
from fopidlab.config import load_config
from fopidlab.models.plants import FopdtAlphaPlant, FractionalApproximation
from fopidlab.sim.engine import Loop, simulate_open_loop

runner = CliRunner()

LOOP = {
    "name": "frac",
    "plant": {"type": "fopdt_alpha", "K": 1.0, "T": 1.0, "alpha": 0.7, "delay": 0.1},
    "nonlinearity": {"type": "saturation", "limit": 2.0},
    "controller": {"type": "fopid", "kp": 1.0, "ki": 0.8, "lam": 0.9, "kd": 0.1, "mu": 0.5, "N_F": 100},
    "simulation": {"t_final": 5.0, "dt": 0.01},
}


def _write(tmp_path: Path, doc: dict, name: str = "loop.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc))
    return p


def _ok(args: list[str]) -> str:
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return result.output


def test_simulate(tmp_path):
    _ok(["simulate", str(_write(tmp_path, LOOP)), "--out", str(tmp_path / "sim")])
    s = json.loads((tmp_path / "sim" / "summary.json").read_text())
    rows = np.genfromtxt(tmp_path / "sim" / "response.csv", delimiter=",", names=True)
    assert s["status"] == "ok" and s["y_final"] == pytest.approx(float(rows["y"][-1]), abs=1e-9)
    assert 0.7 < s["y_final"] < 1.1  # integral action: on its way to the reference at t = 5 s


def test_analyze(tmp_path):
    doc = {**LOOP, "study": "analyze", "analyze": {"n_w": 300, "n_X": 60, "disturbance": False}}
    _ok(["analyze", str(_write(tmp_path, doc)), "--out", str(tmp_path / "an")])
    d = json.loads((tmp_path / "an" / "analysis.json").read_text())
    assert d["loop"]["plant"]["type"] == "fopdt_alpha"
    assert d["loop"]["plant"]["den"] == [[1.0, 0.7], [1.0, 0.0]]
    m = d["margins"][0]
    # the gain crossover from the exact formula, found here by bisection on |C(jw) G(jw)| = 1
    from fopidlab.analysis.stability import continuous_controller, controller_response

    cfg = load_config(tmp_path / "loop.yaml")
    c = continuous_controller(cfg.loop.controller)

    def mag(w: float) -> float:
        return abs(complex(controller_response(c, np.array([w]))[0] * cfg.loop.plant.freq_response(w)))

    lo, hi = 0.1, 10.0
    for _ in range(80):
        mid = (lo * hi) ** 0.5
        lo, hi = (mid, hi) if mag(mid) > 1 else (lo, mid)
    assert m["gain_crossover_rad_s"] == pytest.approx(lo, rel=1e-6)


def test_stability_matignon_on_the_fractional_plant(tmp_path):
    doc = {**LOOP, "plant": {**LOOP["plant"], "delay": 0.0}}
    out = _ok(["stability", str(_write(tmp_path, doc)), "--json"])
    rep = json.loads(out)
    m = rep["matignon"]
    assert m["checked"] and m["stable"]
    # Q(sigma), q = 0.01: den_G Cd + num_G Cn, Cd = sigma^90 (sigma^50 + 100), the plant's s^0.7 = sigma^70
    assert [210, 1.0] in m["polynomial"]


def test_realize_and_plant_export(tmp_path):
    _ok(["realize", str(_write(tmp_path, LOOP)), "--out", str(tmp_path / "re")])
    d = json.loads((tmp_path / "re" / "realization.json").read_text())
    p = d["plant"]
    A = np.array(p["ss"]["A"])
    assert A.shape[0] == p["states"] and p["error"] <= 1e-4
    assert np.all(np.linalg.eigvals(A).real < 0)


def test_tuning_run(tmp_path):
    cfg = Path(__file__).parent.parent / "configs" / "fopdt_alpha_fopid.yaml"
    doc = yaml.safe_load(cfg.read_text())
    doc["tuning"].update(
        {"optimizers": ["PSO"], "costs": ["ISE"], "repeats": 1, "agents": 4, "iterations": 2}
    )
    doc["simulation"]["t_final"] = 5.0
    _ok(["run", str(_write(tmp_path, doc)), "--out", str(tmp_path / "run")])
    assert any((tmp_path / "run").rglob("*.yaml"))


def test_sweep_over_alpha(tmp_path):
    doc = {**LOOP, "study": "simulate", "sweep": {"grid": {"plant.alpha": [0.5, 0.9]}}}
    out = _ok(["run", str(_write(tmp_path, doc)), "--out", str(tmp_path / "sw")])
    assert "0.5" in out and "0.9" in out


def test_diagnose_a_fractional_model(tmp_path):
    """An open-loop record of the FOPDT-alpha plant behind a saturation (limit 2), diagnosed with the linear
    fractional model: the command names the saturation and its limit. The input takes four levels (3, -1, 1,
    -2.5; two beyond the limit): on two levels a saturation is a gain error and is not even tried. The
    catalogue is the saturation's competitors on such a record (the other static input nonlinearities, a gain
    error, a dead time): the lag on a fractional model (exact operator: test_fractional_diagnosis) is left out
    because its realizations reach ~1400 states and cost ~20 s of CPU here (docs/performance.md)."""
    dt, n = 0.05, 240
    t = np.arange(n) * dt
    u = np.array([3.0, -1.0, 1.0, -2.5])[(t // 1.5).astype(int) % 4]
    coarse = {"band": [0.03, 30.0], "tol": 2e-3}  # a small realization: the diagnosis simulates it many times
    plant = FopdtAlphaPlant(
        K=1.0, T=1.0, alpha=0.7, delay=0.1, approximation=FractionalApproximation(**coarse)
    )
    from fopidlab.models.nonlinearities import Saturation

    y = simulate_open_loop([Loop(plant, nonlinearities=[Saturation(limit=2.0)])], u, dt, "zoh").y[0]
    y = y + np.random.default_rng(1).normal(0, 0.002, n)
    csv = tmp_path / "data.csv"
    np.savetxt(csv, np.column_stack([t, u, y]), delimiter=",", header="t,u,y", comments="")
    catalogue = ["saturation", "dead_zone", "backlash", "gain", "dead_time"]
    model = _write(
        tmp_path,
        {
            "name": "frac",
            "plant": {**LOOP["plant"], "approximation": coarse},
            "diagnose": {"extensions": catalogue},
        },
        "model.yaml",
    )
    out = _ok(
        ["diagnose", "--model", str(model), "--data", str(csv), "--out", str(tmp_path / "dg"), "--quick"]
    )
    assert "cause: saturation" in out
    d = json.loads((tmp_path / "dg" / "diagnosis.json").read_text())
    assert d["verdict"] == "cause" and d["cause"] == "saturation"
    assert d["parameters"]["saturation"] == pytest.approx(2.0, rel=0.01)  # the record's limit, 2.0
