"""The tables a constrained or robust tuning study adds: ``constraints.csv`` and ``family.csv``.

* ``constraints.csv`` -- for each best controller, every constrained quantity checked *independently* of the
  batch the optimiser used: Ms, Mt, PM and GM by :func:`fopidlab.analysis.margins.loop_margins` (scalar root
  finding on the exact loop gain) on the loop (and on every member of the family), the simulated quantities
  from a fresh simulation; with the bound and whether it holds.
* ``family.csv`` -- the robust controller (tuned over the family) beside the nominal one (tuned for the
  nominal plant alone) on a dense check grid of the family (``check_points`` per range, crossed with the
  samples): each member's parameters, both costs and both constraint violations; the summary states the
  worst case of each and by how much the robust one is lower.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from fopidlab.analysis.describing import loop_gain_for
from fopidlab.analysis.margins import loop_margins
from fopidlab.sim.engine import Loop, SimulationSettings, simulate
from fopidlab.tuning.constraints import FREQUENCY_QUANTITIES, Constraints
from fopidlab.tuning.costs import get_cost
from fopidlab.tuning.family import FamilySpec, members
from fopidlab.tuning.problem import TuningProblem

__all__ = ["constraint_rows", "family_rows", "margin_values"]

_SUMMARY_KEY = {"Ms": "Ms", "Mt": "Mt", "PM": "phase_margin_deg", "GM": "gain_margin"}


def margin_values(
    loop: Loop, theta: np.ndarray, w_range: tuple[float, float] | None = None
) -> dict[str, float]:
    """Ms, Mt, PM, GM of one loop with parameters ``theta`` by the scalar analysis (loop_margins)."""
    from fopidlab.analysis.batch_margins import BatchLoopGain, batch_band

    ctrl = loop.controller
    c = dataclasses.replace(ctrl, **dict(zip(ctrl.param_names, (float(v) for v in theta), strict=True)))
    band = w_range or batch_band(BatchLoopGain(ctrl, np.atleast_2d(theta), loop.plant))
    m = loop_margins(loop_gain_for(loop.plant, c), band, delay=float(loop.plant.delay))
    s = m.summary()
    out = {q: float(s[k]) for q, k in _SUMMARY_KEY.items()}
    for q in ("PM", "GM"):  # no crossing: nothing to violate (the batch's convention)
        if math.isnan(out[q]):
            out[q] = math.inf
    return out


def constraint_rows(
    loops: list[Loop], settings: SimulationSettings, constraints: Constraints, best: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """One row per (best controller, member, constrained quantity): value, bound, holds (module docstring)."""
    rows: list[dict[str, Any]] = []
    if not best:
        return rows
    names = loops[0].controller.param_names
    th = np.array([[b[n] for n in names] for b in best], dtype=float)
    for j, lp in enumerate(loops):
        freq: list[dict[str, float]] = [{}] * len(best)
        if constraints.frequency:
            freq = [margin_values(lp, t, constraints.w_range) for t in th]
        tvals: dict[str, np.ndarray] = {}
        if constraints.time:
            tvals = constraints.time_values(simulate(lp, th, settings))
        for i, b in enumerate(best):
            for bd in constraints.bounds:
                q = (
                    freq[i][bd.quantity]
                    if bd.quantity in FREQUENCY_QUANTITIES
                    else float(tvals[bd.quantity][i])
                )
                v = float(bd.violation(np.array([q]))[0])
                rows.append({
                    "row": b["row"], "bounds": b["bounds"], "cost": b["cost"], "member": j,
                    "quantity": bd.quantity, "value": q, "min": bd.lower, "max": bd.upper,
                    "holds": bool(v <= 0.0),
                })  # fmt: skip
    return rows


def family_rows(
    raw: dict, study: str, loop: Loop, settings: SimulationSettings, family: FamilySpec,
    constraints: Constraints, cost: str, cost_params: dict[str, Any], robust: dict[str, Any],
    nominal: dict[str, Any] | None,
) -> tuple[list[dict[str, Any]], dict[str, float]]:  # fmt: skip
    """The check-grid table of one (box, cost) and its worst cases (module docstring)."""
    check = members(raw, family, study, check=True)
    params = dict(cost_params)
    offset = float(params.pop("time_offset", 0.0))
    problem = TuningProblem(
        loop, settings, get_cost(cost, **params), offset, constraints, [m.loop for m in check],
        family.aggregate, family.alpha,
    )  # fmt: skip
    names = loop.controller.param_names
    picks = [robust] + ([nominal] if nominal is not None else [])
    th = np.array([[p[n] for n in names] for p in picks], dtype=float)
    ev = problem.evaluate_members(th)
    rows = []
    for j, m in enumerate(check):
        row: dict[str, Any] = {"member": j, **m.values, "cost_robust": float(ev.cost[0, j]),
                               "violation_robust": float(ev.violation[0, j])}  # fmt: skip
        if nominal is not None:
            row["cost_nominal"] = float(ev.cost[1, j])
            row["violation_nominal"] = float(ev.violation[1, j])
        rows.append(row)
    worst = {"members": float(len(check)), "worst_robust": float(ev.cost[0].max())}
    if nominal is not None:
        worst["worst_nominal"] = float(ev.cost[1].max())
        worst["lower_by_pct"] = 100.0 * (1.0 - worst["worst_robust"] / worst["worst_nominal"])
    return rows, worst
