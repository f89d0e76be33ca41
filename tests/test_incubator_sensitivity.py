"""The incubator sensitivity as a sweep (configs/incubator_sensitivity.yaml, ``sweep.each``) against the
incubator study's own ``incubator.sensitivity`` (configs/incubator_pso.yaml).

Reference: [old] the rows fopidlab.studies.incubator's special-purpose sensitivity code writes for the same
loop and budget (sensitivity.csv), computed in the test from the same config.
"""

from __future__ import annotations

import copy
import math

from conftest import CONFIGS

from fopidlab.config import config_from_dict, load_config, parse_yaml
from fopidlab.studies import run_study

#: the short names of incubator.sensitivity -> the config paths the sweep varies
PATHS = {
    "initial_output": "simulation.initial_output", "t_final": "simulation.t_final",
    "spec_final": "incubator.spec_final", "spec_origin": "incubator.spec_origin",
    **{k: f"controller.{k}" for k in ("u_max", "u_min", "adc_step", "decimals", "wc", "M")},
}  # fmt: skip
#: the columns of Table I that both write
TABLE1 = ("rise_time", "settling_time", "overshoot_pct", "steady_state_error", "J_JITSE", "J_JRT")


def _label(v: object) -> object:
    return "none" if v is None else v


def test_shipped_sweep_covers_the_old_sensitivity_values():
    """Every (parameter, value) of incubator_pso.yaml's sensitivity is one point of the sweep, in order, with
    the rest of the config unchanged."""
    old = parse_yaml((CONFIGS / "incubator_pso.yaml").read_text())["incubator"]["sensitivity"]
    new = load_config(CONFIGS / "incubator_sensitivity.yaml")
    want = [(PATHS[k], _label(v)) for k, vs in old.items() if k != "retune" for v in vs]
    got = [(p.coordinates["parameter"], p.coordinates["value"]) for p in new.sweep.points]
    assert got == want and len(got) == 33
    base = new.sweep.points[2].config  # simulation.initial_output = 1.0: the config's own value
    assert base.settings.initial_output == 1.0 and base.loop.controller.u_max == 255.0
    assert new.sweep.points[-1].config.sections["incubator"].spec_origin == "initial"
    assert new.sweep.points[-1].config.settings.initial_output == 1.0


def _docs() -> tuple[dict, dict]:
    """A cut-down pair: incubator_pso's sensitivity (old code, no re-tuning) and incubator_sensitivity's
    sweep over the same values, with the same name (the same tuning seeds) and budget."""
    each = {
        "simulation.initial_output": [0.0, 1.0],
        "controller.adc_step": [None],
        "incubator.spec_final": ["last"],
    }
    new = parse_yaml((CONFIGS / "incubator_sensitivity.yaml").read_text())
    old = parse_yaml((CONFIGS / "incubator_pso.yaml").read_text())
    old["incubator"]["sensitivity"] = {
        "initial_output": [0.0, 1.0], "adc_step": [None], "spec_final": ["last"], "retune": False,
    }  # fmt: skip
    new["sweep"]["each"] = each
    for doc in (old, new):
        doc["name"] = "inc"
        doc["simulation"].update(t_final=12000.0, dt=50.0)
        doc["incubator"].update(realizations=2, agents=4, iterations=2)
    return copy.deepcopy(old), new


def _same(a: object, b: object) -> bool:
    """Equal, to rounding: the old code evaluates S&B's controller in a batch of one, the study's Table I in
    a batch of three (J_ITSE is summed row by row, so that its sum does not depend on the batch: equal since
    round 9 of docs/performance.md; 1-3 ulp apart before, by a 2-D reduction's order)."""
    if isinstance(a, float) and isinstance(b, float):
        return math.isnan(b) if math.isnan(a) else math.isclose(a, b, rel_tol=4e-16, abs_tol=0.0)
    return a == b


def test_sweep_gives_the_old_sensitivity_rows_of_the_table2_controller():
    """[old]: S&B's Table II controller at every point: the sweep's Table I rows equal the old code's, every
    column to rounding (1 ulp); at a point that changes nothing the tuned rows equal the old run's Table I
    too. (The old code's re-tuned rows seed each point with its own run-key variant; the sweep's points
    share the config's seeds, so those rows are not compared.)"""
    old_doc, new_doc = _docs()
    old = run_study(config_from_dict(old_doc, "old.yaml"))
    new = run_study(config_from_dict(new_doc, "new.yaml"))
    old_rows = old.rows["sensitivity"]
    sens = [r for r in new.rows["sensitivity"] if r["controller"] == "S&B Table II controller"]
    assert len(old_rows) == len(sens) == 4
    for o, n in zip(old_rows, sens, strict=True):
        assert (PATHS[o["parameter"]], "none" if o["value"] == "null" else o["value"]) == (
            n["parameter"],
            n["value"],
        )
        assert all(_same(o[c], n[c]) for c in TABLE1), (o, n)
    # the unchanged point (initial_output = 1.0) reruns the old study: same seeds, same Table I and II
    at = [r for r in new.rows["sensitivity"] if r["value"] == 1.0]
    assert [r["controller"] for r in at] == [r["cost"] for r in old.rows["tableI"]]
    for r, o in zip(at, old.rows["tableI"], strict=True):
        assert all(_same(o[c], r[c]) for c in TABLE1)
    gains = [r for r in new.rows["sensitivity_gains"] if r["value"] == 1.0]
    assert [g["kp"] for g in gains] == [o["kp"] for o in old.rows["tableII"]]
    # the changes move Table I the way the old rows say: y0 = 0 is slower than y0 = 1
    assert sens[0]["rise_time"] > sens[1]["rise_time"]
