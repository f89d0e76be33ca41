"""The incubator study (Sousa & Barreto secs. VI-VII, Tables I-II) and its PSO options (S&B eqs. 23-25)."""

from __future__ import annotations

import copy
import csv
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, SB_TABLE2_THETA

from fopidlab.config import config_from_dict, load_config, parse_yaml
from fopidlab.errors import ConfigError
from fopidlab.sim.engine import simulate
from fopidlab.studies import run_study
from fopidlab.studies.incubator import IncubatorSpec, step_specs
from fopidlab.tuning.costs import JRT
from fopidlab.tuning.optimizers import PSO

ROOT = REPO
TABLE2 = SB_TABLE2_THETA
TABLE1_JRT = (4412.1988, 6468.20, 1.181)  # S&B Table I, J_RT row: rise, settling [s], overshoot [%]


def test_pso_linear_inertia_eq25_and_constriction():
    """S&B eq. 25: w[k] = w_f + (w_i - w_f)(N - k)/(N - 1), k = 1..N: 0.3 at k = 1, 0.01 at k = N = 20."""
    pso = PSO(10, 20, w=0.3, w_final=0.01, c1=1.2, c2=1.0, v_max_frac=None)
    w = np.array([pso.inertia(k) for k in range(1, 21)])
    assert w[0] == pytest.approx(0.3) and w[-1] == pytest.approx(0.01)
    np.testing.assert_allclose(np.diff(w), -(0.3 - 0.01) / 19, rtol=1e-12)
    assert PSO(10, 20).inertia(3) == pytest.approx(0.99**2)  # the default damping is unchanged
    assert "w_final" not in PSO().hyperparameters() and "constriction" not in PSO().hyperparameters()
    # S&B eq. 23: the constriction factor multiplies the whole velocity; from v = 0 the first move is
    # chi (c1 r1 (p - x) + c2 r2 (g - x)), so chi = 0.5 halves it (same seed, no clamp, inside the box)
    moves = []
    for chi in (1.0, 0.5):
        seen = []

        def cost(x, seen=seen):
            seen.append(x.copy())
            return np.sum((x - 0.5) ** 2, axis=1)

        PSO(6, 1, w=0.3, w_final=0.01, v_max_frac=None, constriction=chi).minimize(
            cost, np.full(2, -10.0), np.full(2, 10.0), np.random.default_rng(4)
        )
        moves.append(seen[1] - seen[0])
    np.testing.assert_allclose(moves[1], 0.5 * moves[0], rtol=1e-12)
    assert np.abs(moves[0]).max() > 0


def _loop_settings():
    cfg = load_config(ROOT / "configs" / "incubator_table2.yaml")
    return cfg, cfg.loop, cfg.settings


def test_table2_controller_against_table1():
    """With the documented choices (eq. 30 plant, u in [0, 255], A/D 0.1 degC, 6 decimals, y0 = 1 degC,
    stepinfo with yfinal = setpoint), S&B's Table II controller gives Table I's J_RT row: measured
    4426.1 s / 6468.5 s / 1.150 % against 4412.2 s / 6468.2 s / 1.181 %."""
    cfg, loop, s = _loop_settings()
    out = simulate(loop, TABLE2[None, :], s)
    sp = step_specs(out, s, IncubatorSpec())
    assert sp.rise_time[0] == pytest.approx(TABLE1_JRT[0], rel=5e-3)
    assert sp.settling_time[0] == pytest.approx(TABLE1_JRT[1], rel=1e-3)
    assert sp.overshoot_pct[0] == pytest.approx(TABLE1_JRT[2], rel=0.05)
    # the initial temperature is the choice that moves Table I most: y0 = 0 is 11 % / 15 % slower
    s0 = copy.deepcopy(s)
    s0.initial_output = 0.0
    sp0 = step_specs(simulate(loop, TABLE2[None, :], s0), s0, IncubatorSpec())
    assert sp0.rise_time[0] / TABLE1_JRT[0] - 1 == pytest.approx(0.112, abs=0.01)
    assert sp0.settling_time[0] / TABLE1_JRT[1] - 1 == pytest.approx(0.149, abs=0.01)


def test_jrt_with_last_sample_rewards_a_loop_that_does_not_track():
    """J_RT (eq. 27, r = -0.2) from stepinfo with yfinal = the last sample: a controller with no integral
    action (lam = 0.5: f_0..f_5(0.5) sum to 0) stays near y0, "settles" at once and scores ~19 against
    ~4900 for Table II; with yfinal = setpoint it never reaches 90 % and gets the penalty."""
    cfg, loop, s = _loop_settings()
    th = np.array([TABLE2, [0.0036, 0.0, 0.0255, 0.5, 0.61]])
    out = simulate(loop, th, s)
    cost = JRT(r=-0.2)
    last = cost(out, step_specs(out, s, IncubatorSpec(spec_final="last"), cost))
    ref = cost(out, step_specs(out, s, IncubatorSpec(spec_final="reference"), cost))
    assert last[1] < 100 < last[0]
    assert ref[1] == cost.penalty and ref[0] == pytest.approx(4905.0, rel=1e-3)


def _quick_config(tmp_path: Path) -> Path:
    text = (ROOT / "configs" / "incubator_pso.yaml").read_text()
    doc = parse_yaml(text)
    doc["simulation"]["t_final"] = 12000.0
    doc["simulation"]["dt"] = 50.0
    doc["incubator"]["sensitivity"] = {"initial_output": [0.0, 1.0], "spec_final": ["last"], "retune": True}
    doc["incubator"].update({"realizations": 2, "agents": 4, "iterations": 2})
    p = tmp_path / "inc.yaml"
    import yaml

    p.write_text(yaml.safe_dump(json.loads(json.dumps(doc))))
    return p


def test_quick_study_writes_tables_sensitivity_and_figures(tmp_path):
    cfg = load_config(_quick_config(tmp_path))
    summary = run_study(cfg, tmp_path / "out").summary
    out = tmp_path / "out"
    for name in ("tableI.csv", "tableII.csv", "results.csv", "convergence.csv", "sensitivity.csv",
                 "fig6_jitse.png", "fig7_jrt.png", "fig8_compare.png", "summary.json"):  # fmt: skip
        assert (out / name).is_file(), name
    t1 = list(csv.DictReader((out / "tableI.csv").open()))
    assert [r["cost"] for r in t1] == ["JITSE", "JRT", "S&B Table II controller"]
    assert float(t1[1]["paper_rise_time"]) == TABLE1_JRT[0]
    t2 = list(csv.DictReader((out / "tableII.csv").open()))
    assert len(t2) == 3 and all(0 <= float(t2[i]["kp"]) <= 0.1 for i in range(3))
    sens = list(csv.DictReader((out / "sensitivity.csv").open()))
    assert len(sens) == 3 * 3  # 3 values x (Table II + re-tuned J_ITSE + re-tuned J_RT)
    rows = {(r["parameter"], r["value"], r["controller"]): r for r in sens}
    assert float(rows[("initial_output", "0", "S&B Table II")]["rise_time"]) > float(
        rows[("initial_output", "1", "S&B Table II")]["rise_time"]
    )
    results = list(csv.DictReader((out / "results.csv").open()))
    assert len(results) == 4 and len({r["seed"] for r in results}) == 4
    assert summary["budget"] == {"realizations": 2, "agents": 4, "iterations": 2}
    # the same config gives the same numbers (seeded by run keys)
    again = run_study(cfg, tmp_path / "again").summary
    assert again["tableII"] == summary["tableII"]


def test_incubator_section_errors():
    base = parse_yaml((ROOT / "configs" / "incubator_pso.yaml").read_text())
    for patch, field in [
        ({"agents": 1}, "incubator.agents"),
        ({"costs": ["NOPE"]}, r"incubator.costs\[0\]"),
        ({"optimizer": {"PSO": {"bogus": 1}}}, "incubator.optimizer"),
        ({"bounds": {"kp": [0, 0.1]}}, "incubator.bounds"),
        ({"spec_final": "middle"}, "incubator.spec_final"),
        ({"sensitivity": {"colour": [1]}}, "incubator.sensitivity.colour"),
        ({"typo": 1}, "incubator.typo"),
    ]:
        doc = copy.deepcopy(base)
        doc["incubator"].update(patch)
        with pytest.raises(ConfigError, match=field):
            config_from_dict(doc)
    doc = copy.deepcopy(base)
    doc["controller"] = {"type": "pid", "kp": 1.0}
    with pytest.raises(ConfigError, match="controller.type"):
        run_study(config_from_dict(doc), Path("/nonexistent"))


def test_reference_file_holds_the_papers_numbers():
    """fopidlab/reference/sousa_barreto.json against the values quoted in these tests (S&B Tables I-II,
    sec. VII-A)."""
    ref = json.loads((ROOT / "fopidlab" / "reference" / "sousa_barreto.json").read_text())
    assert [ref["table_II"][k] for k in ("kp", "ki", "kd", "lam", "mu")] == list(TABLE2)
    jrt = ref["table_I"]["JRT"]
    assert (jrt["rise_time"], jrt["settling_time"], jrt["overshoot_pct"]) == TABLE1_JRT
    assert ref["matignon"]["min_abs_arg"] == 0.017794 and ref["matignon"]["wc_rad_s"] == 0.0022266
