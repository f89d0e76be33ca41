"""The tuning runner: a run's identity and seed (:func:`run_key`, :func:`seed_of`), the population cost
(:func:`population_cost`), the groups of runs driven in lockstep (:func:`expand_groups`, :func:`run_group`)
and their checkpoints (``parts/<group id>.json``, reused when their hash matches).

Below the study layer, so that the diagnosis' re-tune and the incubator use it without importing a study;
:mod:`fopidlab.studies.tuning_study` (the study: tables, figures, export) drives it. The module docstring
there describes identity, lockstep, parallelism and resume.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fopidlab.configuration.document import Config
from fopidlab.configuration.yaml_lines import locate as _locate_error
from fopidlab.errors import ConfigError
from fopidlab.io import atomic_write
from fopidlab.sim.engine import EarlyStop, Loop, SimulationSettings, simulate
from fopidlab.tuning.constraints import Constraints
from fopidlab.tuning.costs import Cost, get_cost
from fopidlab.tuning.family import members
from fopidlab.tuning.optimizers import StoppableCost, get_optimizer
from fopidlab.tuning.optimizers.optimizer import INFEASIBLE
from fopidlab.tuning.problem import TuningProblem, costs_only_settings
from fopidlab.tuning.row_metrics import METRIC_COLUMNS, row_metrics
from fopidlab.version import __version__

if TYPE_CHECKING:
    pass
from typing import TYPE_CHECKING

from fopidlab.tuning.spec import (
    NOMINAL_SUFFIX,
    PART_FORMAT,
    TIME_OFFSET_BASE,
    check_quick_horizon,
    gain_columns,
    is_number,
    plain_data,
    resolve_boxes,
    result_columns,
)

if TYPE_CHECKING:
    from fopidlab.tuning.spec import SearchBox, TuningSpec




# --------------------------------------------------------------------------------------------------------
# identity, seeds, the cost of a population
# --------------------------------------------------------------------------------------------------------


__all__ = [
    "Group",
    "run_key",
    "seed_of",
    "population_cost",
    "stop_weights",
    "stop_bound",
    "quick_changes",
    "expand_groups",
    "run_group",
]


def run_key(**coords: Any) -> str:
    """The sorted-parameter name of a run or group: ``a=1,b=x,...`` (keys sorted)."""
    return ",".join(f"{k}={coords[k]}" for k in sorted(coords))


def seed_of(key: str) -> int:
    """Seed of a run: the first 8 bytes of SHA-256 of its key, as a little-endian unsigned integer."""
    return int.from_bytes(hashlib.sha256(key.encode("utf-8")).digest()[:8], "little")


def population_cost(
    loop: Loop, settings: SimulationSettings, cost: Cost, time_offset: float = 0.0
) -> Callable[[np.ndarray], np.ndarray] | StoppableCost:
    """The optimisers' vectorised cost: one costs-only simulation of the whole population, then ``cost``.

    Spec-based costs (ZLG) read the decimated output record with the full-resolution peak merged in (the
    cost plug-in does that from the outcome). Diverged candidates get the cost's finite penalty. A
    candidate's cost depends on nothing but itself (the simulator gives each candidate its own start
    sub-step schedule), which is what makes lockstep repeats equal to separate runs.

    ``time_offset`` t0 (ITSE, ITAE only) weights the error by ``t + t0`` instead of ``t``: the cost of a loop
    whose step is applied at t0 on a clock that starts at 0 (Simulink's Step block applies it at t = 1 s by
    default), computed exactly as ``ITSE + t0 ISE`` / ``ITAE + t0 IAE`` because the error is zero before the
    step. docs/reproduction.md shows that Dakua & Pati's printed ITSE values are those with t0 = 1 s.

    An integral cost (nonnegative weights of the accumulators, t0 >= 0 included) comes back as a
    :class:`StoppableCost`: a candidate stops once its running cost passes its optimiser's cutoff
    (:class:`~fopidlab.sim.engine.EarlyStop`, docs/simulation.md "Early stopping"), so the optimisers' results
    are those of the full simulations.
    """
    base = TIME_OFFSET_BASE.get(cost.name) if time_offset else None
    weights = stop_weights(cost, time_offset)
    settings = costs_only_settings(settings, cost)

    def evaluate(thetas: np.ndarray, cutoff: np.ndarray | None = None) -> np.ndarray:
        stop = None if weights is None or cutoff is None else EarlyStop(weights, stop_bound(cutoff))
        out = simulate(loop, thetas, settings, early_stop=stop)
        if base is not None:
            attr = cost.name.lower()
            out = replace(out, **{attr: getattr(out, attr) + time_offset * getattr(out, base)})
        return cost(out)

    return evaluate if weights is None else StoppableCost(evaluate)


def stop_weights(cost: Cost, time_offset: float = 0.0) -> tuple[float, float, float, float] | None:
    """The accumulator weights of ``cost`` with its time offset (``ITSE + t0 ISE``), or ``None`` where the
    cost is no nonnegative combination of them (no early stop)."""
    w = cost.integral_weights()
    if w is None or time_offset < 0.0:
        return None
    base = TIME_OFFSET_BASE.get(cost.name) if time_offset else None
    if base is None:
        return w
    out = list(w)
    out[("ise", "iae", "itse", "itae").index(base)] += time_offset
    return (out[0], out[1], out[2], out[3])


def stop_bound(cutoff: np.ndarray) -> np.ndarray:
    """The kernel's stop level for an optimiser's cutoff: a relative 1e-12 above it, so that the cost
    computed afterwards from the partial integrals (in another order, without the kernel's FMA contraction)
    is still at or above the cutoff: that is all the optimiser's exactness needs."""
    c = np.asarray(cutoff, dtype=float)
    return c + 1e-12 * np.abs(c)


def stable_hash(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode("utf-8")).hexdigest()


@dataclass
class Group:
    """One (bounds, cost, optimizer) cell of the grid: its ``repeats`` runs are evaluated in lockstep."""

    gid: str
    coords: dict[str, str]  # study, controller, bounds, cost, optimizer
    run_ids: list[str]
    seeds: list[int]
    optimizer: str
    optimizer_params: dict[str, Any]
    cost: str
    cost_params: dict[str, Any]
    param_names: tuple[str, ...]
    lower: list[float]  # of the searched parameters (box.free)
    upper: list[float]
    agents: int
    iterations: int
    loop: Loop
    settings: SimulationSettings
    box: SearchBox
    spec_hash: str = ""
    constraints: Constraints = field(default_factory=Constraints)
    #: a plant family's member loops (robust tuning), None: the loop alone (also the family's nominal group)
    members: list[Loop] | None = None
    aggregate: str = "worst"
    alpha: float = 0.0

    def problem(self) -> TuningProblem:
        """The group's vectorised evaluation (cost, constraints, family) over the full parameter vectors."""
        params = dict(self.cost_params)
        offset = float(params.pop("time_offset", 0.0))
        return TuningProblem(
            self.loop, self.settings, get_cost(self.cost, **params), offset, self.constraints, self.members,
            self.aggregate, self.alpha,
        )  # fmt: skip


def settings_dict(s: SimulationSettings) -> dict[str, Any]:
    d = {k: getattr(s, k) for k in s.__dataclass_fields__ if k != "inputs"}  # (the keys of before)
    if s.inputs is not None:  # a reference record, disturbances, noise: by content (a repr elides arrays)
        d["inputs"] = s.inputs.digest()
    return d


def effective_spec(config: Config, quick: bool) -> tuple[TuningSpec, SimulationSettings]:
    spec = config.sections.get("tuning")
    if spec is None:
        raise ConfigError(_where(config, "tuning: required for study 'tuning'"))
    settings = copy.copy(config.settings)
    if quick:
        q = spec.quick
        try:
            check_quick_horizon(config, spec)
        except ConfigError as exc:
            raise ConfigError(_where(config, str(exc))) from None
        spec = replace(spec, repeats=q.repeats, agents=q.agents, iterations=q.iterations)
        if q.t_final is not None:
            settings.t_final = q.t_final
    return spec, settings


def quick_changes(config: Config) -> dict[str, str]:
    """What --quick shortens (or lengthens): key -> "full -> quick", only the keys that change."""
    spec = config.sections["tuning"]
    q = spec.quick
    pairs = {
        "repeats": (spec.repeats, q.repeats), "agents": (spec.agents, q.agents),
        "iterations": (spec.iterations, q.iterations),
        "t_final": (config.settings.t_final, config.settings.t_final if q.t_final is None else q.t_final),
    }  # fmt: skip
    return {k: f"{a:g} -> {b:g}" + (" s" if k == "t_final" else "") for k, (a, b) in pairs.items() if a != b}


def _where(config: Config, message: str) -> str:
    return _locate_error(message, config.raw, str(config.source) if config.source is not None else None)


def expand_groups(config: Config, quick: bool = False) -> list[Group]:
    """The study's groups in grid order (bounds, cost, optimizer as the config lists them)."""
    spec, settings = effective_spec(config, quick)
    ctrl = config.loop.controller
    try:
        boxes = resolve_boxes(config, spec)
    except ConfigError as exc:
        raise ConfigError(_where(config, str(exc))) from None
    names = tuple(ctrl.param_names)
    loop_raw = {k: plain_data(config.raw.get(k)) for k in ("plant", "nonlinearity", "controller")}
    for name in names:  # tuned (or fixed, hashed with the box) values, not part of the loop's identity
        if isinstance(loop_raw["controller"], dict):
            loop_raw["controller"].pop(name, None)
    groups = []
    roles: list[str | None] = [None]
    fam_loops: list[Loop] | None = None
    if spec.family is not None:
        roles = ["family", "nominal"] if spec.family.nominal else ["family"]
        fam_loops = [m.loop for m in members(config.raw, spec.family, config.name)]
    for box in boxes:
        bid, lower, upper = box.name, list(box.lower), list(box.upper)
        # an all-searched box hashes as before fixed parameters existed (its parts stay valid)
        hashed_bounds: list[Any] = [names, lower, upper]
        if box.fixed:
            hashed_bounds = [list(box.free), lower, upper, dict(sorted(box.fixed.items()))]
        for cname, cparams, oname, oparams, role in (
            (c, cp, o, op, r) for c, cp in spec.costs for o, op in spec.optimizers for r in roles
        ):
            # a family's nominal-plant comparison runs as box ``<box>_nominal`` (results.csv's columns
            # stay those of every tuning study)
            coords = {
                "study": config.name, "controller": ctrl.type_name,
                "bounds": f"{bid}{NOMINAL_SUFFIX}" if role == "nominal" else bid, "cost": cname,
                "optimizer": oname,
            }  # fmt: skip
            run_ids = [run_key(**coords, repeat=r) for r in range(spec.repeats)]
            g = Group(
                gid=run_key(**coords), coords=coords, run_ids=run_ids,
                seeds=[seed_of(k) for k in run_ids],
                optimizer=oname, optimizer_params=dict(oparams), cost=cname, cost_params=dict(cparams),
                param_names=names, lower=lower, upper=upper, agents=spec.agents,
                iterations=spec.iterations, loop=config.loop, settings=settings, box=box,
                constraints=spec.constraints, members=fam_loops if role == "family" else None,
                aggregate=spec.family.aggregate if spec.family else "worst",
                alpha=spec.family.alpha if spec.family else 0.0,
            )  # fmt: skip
            hashed: dict[str, Any] = {
                "format": PART_FORMAT, "version": __version__, "loop": loop_raw,
                "settings": settings_dict(settings), "group": g.gid, "runs": run_ids,
                "optimizer": [oname, oparams, spec.agents, spec.iterations], "cost": [cname, cparams],
                "bounds": hashed_bounds,
            }  # fmt: skip
            if spec.constraints:  # (absent keys: the parts of unconstrained studies stay valid)
                hashed["constraints"] = [spec.constraints.as_dict(), spec.constraints.w_range,
                                         spec.constraints.points]  # fmt: skip
            if role == "family" and spec.family is not None:
                hashed["family"] = spec.family.as_dict()
            g.spec_hash = stable_hash(hashed)
            groups.append(g)
    return groups


def run_group(group: Group, part_path: str | Path | None = None) -> dict[str, Any]:
    """Run one group's repeats in lockstep; return (and, given ``part_path``, write atomically) its part.

    Never raises for a failure of the optimisation itself: every run of the group is then a row with
    ``status = "error: ..."`` (and no gains), so that a failed run is recorded, not dropped.
    """
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    convergence: dict[str, list[float]] = {}
    try:
        opt = get_optimizer(
            group.optimizer, n_agents=group.agents, n_iter=group.iterations, **group.optimizer_params
        )
        params = dict(group.cost_params)
        offset = float(params.pop("time_offset", 0.0))
        cost = get_cost(group.cost, **params)
        if group.constraints or group.members:
            full_cost: Callable[[np.ndarray], np.ndarray] | StoppableCost = group.problem().as_cost()
        else:
            full_cost = population_cost(group.loop, group.settings, cost, offset)
        box = group.box

        def fn(free_thetas: np.ndarray, cutoff: np.ndarray | None = None) -> np.ndarray:
            # the optimiser searches the free parameters only; the cutoffs (early stop) pass through
            full = box.full_thetas(free_thetas)
            return full_cost(full, cutoff) if isinstance(full_cost, StoppableCost) else full_cost(full)

        objective = StoppableCost(fn) if isinstance(full_cost, StoppableCost) else fn
        rngs = [np.random.default_rng(s) for s in group.seeds]
        results = opt.minimize_many(objective, group.lower, group.upper, rngs)
        wall = (time.perf_counter() - t0) / len(results)
        best = np.vstack([box.full_thetas(res.best_x) for res in results])
        metrics = row_metrics(group.loop, group.settings, best)
        for r, (rid, seed, res) in enumerate(zip(group.run_ids, group.seeds, results, strict=True)):
            gains = dict.fromkeys(gain_columns(group.param_names))
            for name, value in zip(group.param_names, box.full_thetas(res.best_x)[0], strict=True):
                gains[name] = float(value)
            ok = res.best_objective < cost.penalty and res.feasible
            status = "ok" if ok else "infeasible"
            rows.append({
                "run_id": rid, **group.coords, "repeat": r, "seed": seed,
                "best_cost": float(res.best_objective), **gains, "n_evals": int(res.n_evals), "wall_s": wall,
                "status": status, **metrics[r],
            })  # fmt: skip
            # keys of infeasible best-so-far candidates (>= INFEASIBLE) are no costs: NaN in convergence.csv
            convergence[rid] = [float(v) if v < INFEASIBLE else math.nan for v in res.history]
    except Exception as exc:
        wall = (time.perf_counter() - t0) / max(1, len(group.run_ids))
        msg = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
        rows = [
            {
                "run_id": rid,
                **group.coords,
                "repeat": r,
                "seed": seed,
                "best_cost": None,
                **dict.fromkeys(gain_columns(group.param_names)),
                "n_evals": 0,
                "wall_s": wall,
                "status": f"error: {msg}",
                **dict.fromkeys(METRIC_COLUMNS),
            }
            for r, (rid, seed) in enumerate(zip(group.run_ids, group.seeds, strict=True))
        ]
        convergence = {}
    part = {
        "format": PART_FORMAT,
        "group_id": group.gid,
        "spec_hash": group.spec_hash,
        "wall_s": time.perf_counter() - t0,
        "n_sims": int(sum(row["n_evals"] for row in rows)),
        "rows": rows,
        "convergence": convergence,
    }
    if part_path is not None:
        write_part(Path(part_path), part)
    return part


def write_part(path: Path, part: dict[str, Any]) -> None:
    atomic_write(path, json.dumps(part) + "\n")


def part_file(parts_dir: Path, gid: str) -> Path:
    return parts_dir / f"{gid}.json"


def load_part(path: Path, group: Group) -> dict[str, Any] | None:
    """A finished part of ``group`` with the expected hash and contents, or None: missing, unreadable, from
    another spec, or corrupt (edited rows, a truncated convergence history ...) -- then it is recomputed."""
    try:
        part = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(part, dict) or part.get("spec_hash") != group.spec_hash:
        return None
    if part.get("format") != PART_FORMAT:
        return None
    rows = part.get("rows")
    if isinstance(rows, list) and any(
        isinstance(row, dict) and str(row.get("status", "")).startswith("error: ") for row in rows
    ):
        return None  # a failed group is never done: a rerun retries it
    return part if _part_is_sound(part, group) else None


def _part_is_sound(part: dict[str, Any], group: Group) -> bool:
    """The rows of ``part`` are the group's runs, in order, with the result columns and typed values, and
    each run that did not fail has a convergence history of numbers."""
    rows, conv = part.get("rows"), part.get("convergence")
    if not (isinstance(rows, list) and isinstance(conv, dict) and len(rows) == len(group.run_ids)):
        return False
    if part.get("group_id") != group.gid or not is_number(part.get("n_sims")):
        return False
    for r, (row, rid, seed) in enumerate(zip(rows, group.run_ids, group.seeds, strict=True)):
        if not isinstance(row, dict) or set(row) != set(result_columns(group.param_names)):
            return False
        if (row["run_id"], row["repeat"], row["seed"]) != (rid, r, seed):
            return False
        if not isinstance(row["status"], str):
            return False
        if any(row[k] != v for k, v in group.coords.items()):
            return False
        numeric = ("best_cost", *gain_columns(group.param_names), "wall_s")
        if not all(row[k] is None or is_number(row[k]) for k in numeric):
            return False
        if not (isinstance(row["n_evals"], int) and row["n_evals"] >= 0):
            return False
        if row["status"] not in ("ok", "infeasible") and not row["status"].startswith("error: "):
            return False
        history = conv.get(rid)
        if not row["status"].startswith("error: ") and not (
            isinstance(history, list) and history and all(is_number(v) for v in history)
        ):
            return False
    return True


def estimated_cost(g: Group) -> float:
    """Relative work of a group, for dispatching the longest first (better load balance at the end)."""
    return len(g.box.free) * (1.1 if get_cost(g.cost).needs_specs else 1.0) * max(1, len(g.members or ()))
