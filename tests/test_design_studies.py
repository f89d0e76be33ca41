"""The constrained / robust / multi-objective tuning studies end to end, on tiny budgets (issue 20)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from fopidlab.config import config_from_dict, load_config
from fopidlab.errors import ConfigError
from fopidlab.studies.tuning_study import run_tuning
from fopidlab.tuning.pareto import non_dominated

ROOT = Path(__file__).resolve().parent.parent
PLANT = {"type": "transfer_function", "num": [1.5], "den": [24, 11, 1], "delay": 2.0}


def _pareto_doc(**tuning):
    return {
        "name": "pareto_tiny", "study": "tuning", "plant": PLANT,
        "nonlinearity": {"type": "saturation", "limit": 1.5},
        "controller": {"type": "pid", "N_F": 10},
        "simulation": {"t_final": 60, "dt": 0.05},
        "tuning": {"optimizers": ["NSGA2"], "objectives": ["IAE", "TV_u", "Ms"], "repeats": 2, "agents": 8,
                   "iterations": 3, "bounds": {"pid": {"kp": [0, 3], "ki": [0, 0.4], "kd": [0, 6]}},
                   "constraints": {"Ms": {"max": 3.0}}, **tuning},
    }  # fmt: skip


def test_pareto_study_fronts_are_non_dominated(tmp_path):
    res = run_tuning(config_from_dict(_pareto_doc()), tmp_path, jobs=1, figures=False)
    fr = pd.read_csv(tmp_path / "pareto.csv")
    objectives = ["IAE", "TV_u", "Ms"]
    assert len(fr) > 0 and set(fr["repeat"]) == {0, 1}
    for _r, sub in fr.groupby("repeat"):  # each repeat's front: no member dominates another
        assert non_dominated(sub[objectives].to_numpy()).all()
    merged = fr[fr["merged"] == 1][objectives].to_numpy()
    assert non_dominated(merged).all()
    # the merged flag is exactly the non-dominated set of all repeats' points
    assert np.array_equal(non_dominated(fr[objectives].to_numpy()), fr["merged"].to_numpy() == 1)
    assert (fr["Ms"] <= 3.0 + 1e-9).all()  # the constraint holds on every front point
    hv = pd.read_csv(tmp_path / "hypervolume.csv")
    per = hv[hv["repeat"].isin(["0", "1"])]["hypervolume"].to_numpy(float)
    assert len(per) == 2 and np.all(per > 0)
    assert hv.loc[hv["repeat"] == "mean", "hypervolume"].iloc[0] == pytest.approx(per.mean())
    assert hv.loc[hv["repeat"] == "merged", "hypervolume"].iloc[0] >= per.max() - 1e-12
    for stem in ("knee", "IAE", "TV_u", "Ms"):  # best/ configs load as simulate configs
        cfg = load_config(tmp_path / "best" / f"pid_{stem}.yaml")
        assert cfg.study == "simulate"
    knee = yaml.safe_load((tmp_path / "best" / "pid_knee.yaml").read_text())["controller"]
    assert any(np.allclose([knee["kp"], knee["ki"], knee["kd"]], row) for row in
               fr[fr["merged"] == 1][["kp", "ki", "kd"]].to_numpy())  # fmt: skip
    again = run_tuning(config_from_dict(_pareto_doc()), None, jobs=1, figures=False)
    assert again.tables["pareto"].equals(res.tables["pareto"])  # seeded by the run keys


@pytest.mark.parametrize(
    "change, field",
    [
        ({"objectives": ["IAE"]}, "tuning.objectives"),
        ({"objectives": ["IAE", "Foo"]}, r"tuning.objectives\[1\]"),
        ({"optimizers": ["PSO"]}, "tuning.optimizers"),
        ({"constraints": {"Ms": {"max": "x"}}}, r"tuning.constraints.Ms.max"),
    ],
)
def test_pareto_and_constraint_keys_name_the_field(change, field):
    doc = _pareto_doc(**change)
    with pytest.raises(ConfigError, match=field):
        config_from_dict(doc)


def test_family_study_writes_the_robust_and_nominal_comparison():
    doc = {
        "name": "family_tiny", "study": "tuning", "plant": PLANT, "controller": {"type": "pid", "kd": 0.0},
        "simulation": {"t_final": 60, "dt": 0.05},
        "tuning": {"optimizers": ["PSO"], "costs": [{"IAE": 1, "ISE": 0.5}], "repeats": 1, "agents": 6,
                   "iterations": 3, "bounds": {"pi": {"kp": [0.05, 2], "ki": [0.01, 0.3]}},
                   "constraints": {"Ms": {"max": 2.0}},
                   "family": {"parameters": {"plant.delay": [1.5, 2.5], "plant.gain": {"values": [0.8, 1.2]}},
                              "points": 2, "aggregate": {"cvar": 0.5}, "check_points": 3}},
    }  # fmt: skip
    res = run_tuning(config_from_dict(doc), None, jobs=1, figures=False)
    df = res.results
    assert set(df["bounds"]) == {"pi", "pi_nominal"} and set(df["cost"]) == {"IAE+0.5ISE"}
    fam = res.tables["family"]
    assert len(fam) == 3 * 2  # 3 delays x 2 gains on the check grid
    # the robust controller's aggregate over the training members (delays 1.5, 2.5 x gains) is its best cost:
    # recompute it from family.csv's members at those delays (CVaR 0.5 of 4 = mean of the worst 2)
    train = fam[fam["plant.delay"].isin([1.5, 2.5])]["cost_robust"].to_numpy()
    best = df.loc[df["bounds"] == "pi", "best_cost"].iloc[0]
    assert df.loc[df["bounds"] == "pi", "status"].iloc[0] == "ok"
    assert best == pytest.approx(np.sort(train)[-2:].mean(), rel=1e-9)
    assert "worst IAE+0.5ISE on the 6-member check grid" in res.summary["family pi IAE+0.5ISE"]
    cons = res.tables["constraints"]
    assert set(cons["member"]) == {0, 1, 2, 3, 4}  # the nominal loop and the 4 training members


def test_robust_fopid_beats_the_nominal_tuned_one_on_its_worst_case():
    """configs/robust_fopid.yaml on a small budget (16 agents x 15 iterations, the 2 x 2 corners of delay
    [1.5, 2.5] x gain [0.7, 1.3] as the family, derivative order fixed at 1): on the dense 5 x 5 check grid
    (family.csv, every member simulated afresh) the robust FOPID's worst IAE is lower than that of the FOPID
    tuned on the nominal plant alone -- by about 20 % here (the full config: 23.5 %, docs/case-studies.md) --
    and the summary states the figure family.csv gives."""
    doc = yaml.safe_load((ROOT / "configs" / "robust_fopid.yaml").read_text(encoding="utf-8"))
    doc["simulation"] = {"t_final": 100, "dt": 0.05}
    doc["tuning"].update(repeats=1, agents=16, iterations=15)
    doc["tuning"]["bounds"] = {
        "f": {"kp": [0, 3], "ki": [0, 0.5], "kd": [0, 6], "lam": [0.8, 1.2], "mu": [1, 1]}
    }
    doc["tuning"]["family"].update(points=2, check_points=5)
    res = run_tuning(config_from_dict(doc), None, jobs=1, figures=False)
    fam = res.tables["family"]
    assert len(fam) == 25 and (fam["violation_robust"] == 0).all()
    worst_r, worst_n = fam["cost_robust"].max(), fam["cost_nominal"].max()
    assert worst_r < 0.9 * worst_n
    pct = 100 * (1 - worst_r / worst_n)
    assert f"robust {pct:.1f} % lower" in res.summary["family f IAE"]
    # the nominal-tuned controller is the better one on the nominal plant: the trade is real
    nominal_row = fam[(fam["plant.delay"] == 2.0) & (fam["plant.gain"] == 1.0)].iloc[0]
    assert nominal_row["cost_nominal"] < nominal_row["cost_robust"]


def test_problem_early_stop_and_skips_are_exact():
    """The constrained family problem with cutoffs (candidates the frequency-domain constraints already rule
    out are not simulated; the others stop at the member level c or M c) gives the optimiser exactly the
    decisions of the problem evaluated in full: the same best, history and final population."""
    from fopidlab.models.controllers import PID
    from fopidlab.models.plants import TransferFunctionPlant
    from fopidlab.sim.engine import Loop, SimulationSettings
    from fopidlab.tuning.constraints import parse_constraints
    from fopidlab.tuning.costs import get_cost
    from fopidlab.tuning.optimizers import get_optimizer
    from fopidlab.tuning.optimizers.optimizer import INFEASIBLE
    from fopidlab.tuning.problem import TuningProblem

    plants = [TransferFunctionPlant([k], [1.0, 1.0], delay=L) for k, L in ((0.8, 0.8), (1.2, 1.2))]
    members = [Loop(p, PID()) for p in plants]
    settings = SimulationSettings(t_final=20.0, dt=0.05)
    for agg in ("worst", "mean"):
        problem = TuningProblem(
            members[0], settings, get_cost("IAE"), constraints=parse_constraints({"Ms": {"max": 1.6}}),
            members=members, aggregate=agg,
        )  # fmt: skip
        def full(th, _p=problem):
            return _p(np.column_stack([th, np.zeros(len(th))]))

        def lazy(th, cutoff, _p=problem):
            return _p(np.column_stack([th, np.zeros(len(th))]), cutoff)

        from fopidlab.tuning.optimizers import StoppableCost

        opt = get_optimizer("PSO", n_agents=8, n_iter=6)
        a = opt.minimize(full, [0.05, 0.02], [1.5, 1.5], np.random.default_rng(4))
        b = opt.minimize(StoppableCost(lazy), [0.05, 0.02], [1.5, 1.5], np.random.default_rng(4))
        assert np.array_equal(a.best_x, b.best_x) and np.array_equal(a.history, b.history)
        assert np.array_equal(a.final_x, b.final_x) and a.best_objective == b.best_objective
        assert a.feasible  # the search went from infeasible keys to feasible ones: both cutoff kinds ran
        assert a.history[0] >= INFEASIBLE > a.history[-1]
