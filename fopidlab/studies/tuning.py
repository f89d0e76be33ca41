"""``study: tuning`` -- the metaheuristic tuning study of Dakua & Pati (2024), section 5.1 (Tables 5-10).

A config with ``study: tuning`` gives the loop (plant, nonlinearity, controller form: its ``N_F``,
``derivative_on``, ``approximation`` ... fixed; a parameter it gives is a fixed value for the boxes that do
not bound it) and a ``tuning`` section::

    tuning:
      optimizers: [ALO, PSO, GWO, WOA, MFO]    # a name, or {NAME: {hyperparameter: value}}
      costs: [ISE, IAE, ITSE, ITAE, {ZLG: {beta: 1.5}}]   # {ITSE: {time_offset: 1}}: weight t + 1 s
      repeats: 10                              # independent runs per (bounds, cost, optimizer)
      agents: 30
      iterations: 100
      bounds:                                  # one or more named boxes of controller parameters
        lm01: {kp: [0, 75], ki: [0, 75], kd: [0, 75], lam: [0, 1], mu: [0, 1]}
        pi: {kp: [0, 75], ki: [0, 75], lam: [1, 1]}   # [v, v] fixes a parameter in this box
      fixed: {kd: 0}                           # optional: fixed in every box that does not bound it
      tables:                                  # optional: file stems of the paper-style tables
        statistics: {lm01: table08}            #   cost x (mean, std, max, min) x optimizer per box
        best: table10                          #   the best run per cost (and box) with its step specs
      quick: {repeats: 2, agents: 6, iterations: 5}   # the --quick budget (these defaults; t_final: the
                                                      # config's horizon unless given)
      compare: [pid_eq58.yaml]                 # optional: simulate-study configs overlaid in figures

Any controller, any subset of its parameters. The optimisers search the parameters a box bounds with
low < high; the rest are fixed: at ``[v, v]``, else at ``tuning.fixed``'s value, else at the value the
controller section gives; a parameter none of these gives is an error (:func:`resolve_boxes`). A PI is the PID
with ``kd`` fixed at 0, a FOPID with fixed orders a box without ``lam`` and ``mu``; results.csv still has a
column per parameter (fixed ones filled in). Every bound and fixed value is checked against the controller,
and the ``--quick`` budget against the optimisers and ``simulation.dt``, when the config is loaded
(:func:`check_tuning`), so these errors are one line with the field's line, never a failed worker.

Grid and identity. The study expands bounds x cost x optimizer x repeat. A run's identity is its sorted
coordinate string, ``bounds=lm01,controller=fopid,cost=ISE,optimizer=GWO,repeat=3,study=backlash_fopid``:
the key of its row in ``results.csv`` and its seed (the first 8 bytes of the string's SHA-256, little endian,
into ``np.random.default_rng``) -- so a run's numbers depend on nothing but its coordinates, not on the
order, the grid's other members or the number of workers. There is no global random state.

Lockstep. The batched simulator is slow per candidate on tiny populations (its per-step overhead is paid per
call), so the ``repeats`` runs of one (bounds, cost, optimizer) *group* are driven together by
:meth:`~fopidlab.tuning.optimizers.base.Optimizer.minimize_many`: one simulation of 10 x 30 = 300 candidates
per
iteration instead of ten of 30 (5-9 times the throughput). Each run keeps its own generator and state and a
candidate's simulated cost does not depend on the other candidates of the call, so the results are those of
ten separate :meth:`minimize` calls (tested).

Parallelism and resume. Groups (not repeats) are fanned out over ``--jobs`` joblib (loky) workers, or over
the workers of a dask cluster (``runner: {backend: dask, scheduler: tcp://HOST:PORT}`` or ``--backend dask
--scheduler ...``, see :mod:`fopidlab.studies.backends`). The driver writes each finished group's rows and
convergence histories atomically (a temporary file, then ``os.replace``) to
``parts/<group id>.json``, together with a hash of everything that determines its numbers (loop, settings,
budget, optimizer and cost parameters, package version). A rerun reuses every part whose hash matches and
computes the rest, so a study killed at any moment (even by SIGKILL) loses only the groups in flight, and the
tables -- always rebuilt from the parts -- equal an uninterrupted run's. ``--quick`` writes under
``DIR/quick/`` so that a smoke test never overwrites a full study's parts.

Outputs (``runs/<name>/`` by default): ``results.csv`` (one row per run, every run, failures included with
their ``status``), ``convergence.csv`` (run id, iteration, best cost so far), the tables the config names,
``best/<box>_<cost>.yaml`` (the loop with the best controller of that box and cost: a complete ``study:
simulate`` config, every parameter filled in, the horizon the cost was computed over; ``fopidlab simulate``,
``analyze``, ``realize`` and ``stability`` take it as it is, ``fopidlab realize RUN_DIR`` picks it),
``figures/`` (convergence per cost, zero-input and step responses of the best controllers: Figs. 15-19) and
``manifest.json`` (config and hash, package versions, git commit, seeds, start and end time, machine).
``wall_s`` of a run is its group's wall time divided by the group's runs (they ran together): the only
column that differs between two executions of the same study.

Failures. A run whose optimisation raised is a row with ``status = "error: ..."`` (and no gains); one whose
every candidate diverged is ``infeasible``. :meth:`TuningResult.failures` counts them per reason (``fopidlab
run`` prints the counts and exits with code 3), and a part with an error row is never reused: a rerun
retries the group. A ``--quick`` run's summary says so and lists what it shortened.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from functools import partial
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fopidlab.configuration.builders import check_sizes
from fopidlab.configuration.document import Config, load_config
from fopidlab.configuration.keydocs import (
    REQUIRED,
    KeyDoc,
    SchemaKey,
    dataclass_keys,
    document_section,
    schema_keys,
)
from fopidlab.configuration.yaml_lines import locate as _locate_error
from fopidlab.errors import ConfigError, brief
from fopidlab.io import atomic_write, run_folder_lock, save_figure
from fopidlab.models.controllers import Controller
from fopidlab.sim.engine import EarlyStop, Loop, SimulationSettings, simulate
from fopidlab.studies.backends import RunnerSpec, map_unordered, parse_runner
from fopidlab.studies.base import Outputs, Progress, Result, Study
from fopidlab.studies.row_metrics import METRIC_COLUMNS, row_metrics
from fopidlab.tuning.constraints import Constraints, parse_constraints
from fopidlab.tuning.costs import COSTS, CompositeCost, Cost, get_cost, outcome_specs
from fopidlab.tuning.family import FamilySpec, check_members, members, parse_family
from fopidlab.tuning.optimizers import MULTI_OBJECTIVE, StoppableCost, get_optimizer
from fopidlab.tuning.optimizers import REGISTRY as OPTIMIZERS
from fopidlab.tuning.optimizers.base import INFEASIBLE
from fopidlab.tuning.pareto import parse_objectives
from fopidlab.tuning.problem import TuningProblem
from fopidlab.tuning.tuner import register_tuner
from fopidlab.version import __version__

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "QuickBudget",
    "TuningSpec",
    "Group",
    "parse_tuning",
    "run_key",
    "seed_of",
    "population_cost",
    "expand_groups",
    "run_group",
    "run_tuning",
    "TuningResult",
    "TuningStudy",
    "RESULT_COLUMNS",
    "gain_columns",
    "result_columns",
]

#: the bounds label of a family study's nominal-plant runs: ``<box>_nominal``
NOMINAL_SUFFIX = "_nominal"
#: the (F)OPID family's gain columns: a pid, fopid or discrete_fopid study's results share this layout
#: (a PID's lam, mu stay empty), so that the paper's PID and FOPID tables line up column by column
GAIN_COLUMNS = ("kp", "ki", "kd", "lam", "mu")
_RUN_COLUMNS = ("run_id", "study", "controller", "bounds", "cost", "optimizer", "repeat", "seed", "best_cost")
_TAIL_COLUMNS = ("n_evals", "wall_s", "status")


def gain_columns(param_names: Iterable[str]) -> tuple[str, ...]:
    """The gain columns of results.csv for a controller with these ``param_names``: the family layout
    :data:`GAIN_COLUMNS` when they are among its names, else the controller's own names in its order (so a
    parameter is never dropped)."""
    names = tuple(param_names)
    return GAIN_COLUMNS if set(names) <= set(GAIN_COLUMNS) else names


def result_columns(param_names: Iterable[str]) -> tuple[str, ...]:
    """Columns of results.csv, in order (run_id first: the key), for a controller's ``param_names``."""
    return (*_RUN_COLUMNS, *gain_columns(param_names), *_TAIL_COLUMNS, *METRIC_COLUMNS)


#: columns of results.csv for the shipped (F)OPID-family controllers
RESULT_COLUMNS = result_columns(GAIN_COLUMNS)
STATISTICS = ("mean", "std", "max", "min")
#: bump when a change alters the numbers of a run: parts written under another value are recomputed
PART_FORMAT = 3

_NAME_RE = re.compile(r"^[A-Za-z0-9_]+$")
_FILE_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


# --------------------------------------------------------------------------------------------------------
# the ``tuning`` section
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class QuickBudget:
    """The ``--quick`` budget: a few runs of a small swarm (smoke tests, CI). The horizon stays the config's
    unless ``t_final`` is given: a shorter one than a slow plant's response ranks controllers by a transient
    (two controllers got the same IAE over the former default 5 s)."""

    repeats: int = 2
    agents: int = 6
    iterations: int = 5
    t_final: float | None = None


@dataclass
class TuningSpec:
    """The parsed ``tuning`` section (names and parameters in config order)."""

    optimizers: list[tuple[str, dict[str, Any]]]
    costs: list[tuple[str, dict[str, Any]]]
    bounds: dict[str, dict[str, tuple[float, float]]]
    repeats: int = 10
    agents: int = 30
    iterations: int = 100
    statistics_tables: dict[str, str] = field(default_factory=dict)
    best_table: str | None = None
    quick: QuickBudget = field(default_factory=QuickBudget)
    compare: list[str] = field(default_factory=list)
    fixed: dict[str, float] = field(default_factory=dict)
    constraints: Constraints = field(default_factory=Constraints)
    family: FamilySpec | None = None
    objectives: list[str] = field(default_factory=list)


TUNING_KEYS = (
    "optimizers", "costs", "repeats", "agents", "iterations", "bounds", "fixed", "tables", "quick", "compare",
    "constraints", "family", "objectives",
)  # fmt: skip


def _plain(value: Any) -> Any:
    """LineDict / LineList trees -> plain dicts and lists (for hashing and JSON)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _int(value: Any, path: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{path}: must be an integer, got {brief(value)}")
    if value < minimum:
        raise ConfigError(f"{path}: must be >= {minimum}, got {value}")
    return int(value)


def _num(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{path}: must be a finite number, got {brief(value)}")
    return float(value)


def _check_finite(value: Any, path: str) -> None:
    """Refuse a NaN or infinite number anywhere in an optimiser's or cost's parameters (``beta: .nan``
    would otherwise make every candidate's cost NaN, found only inside a worker)."""
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite(v, f"{path}.{k}")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_finite(v, f"{path}[{i}]")
    elif isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{path}: must be a finite number, got {brief(value)}")


def _composite(item: Any, where: str) -> str | None:
    """A composite cost ``{IAE: 1, TV_u: 0.05}`` (every value a number) -> its label, else None."""
    if not (isinstance(item, dict) and item and all(_is_number(v) for v in item.values())):
        return None
    try:
        return CompositeCost({str(k): v for k, v in item.items()}).name
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _named_list(value: Any, path: str, registry: dict[str, Any], what: str) -> list[tuple[str, dict]]:
    """``[NAME, {NAME: {param: value}}, ...]`` -> [(canonical name, params)]; names checked, unique. Costs
    may also be composite, ``{IAE: 1, TV_u: 0.05}`` (named by their label, ``IAE+0.05TV_u``)."""
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{path}: must be a non-empty list of {what} names")
    by_upper = {k.upper(): k for k in registry}
    out: list[tuple[str, dict]] = []
    for i, item in enumerate(value):
        where = f"{path}[{i}]"
        params: dict[str, Any] | None
        label = _composite(item, where) if what == "cost" else None
        if label is not None:
            if label in (n for n, _ in out):
                raise ConfigError(f"{where}: {what} {label} given twice")
            out.append((label, {}))
            continue
        if isinstance(item, str):
            name, params = item, {}
        elif isinstance(item, dict) and len(item) == 1:
            name, params = next(iter(item.items()))
            if params is None:
                params = {}
            if not isinstance(params, dict):
                raise ConfigError(f"{where}.{name}: must be a mapping of parameters, got {brief(params)}")
            params = _plain(params)
        else:
            raise ConfigError(
                f"{where}: must be a {what} name or a one-key mapping {{NAME: {{param: value}}}}"
            )
        if not isinstance(name, str) or name.upper() not in by_upper:
            raise ConfigError(f"{where}: unknown {what} {brief(name)} (known: {', '.join(registry)})")
        canonical = by_upper[name.upper()]
        if canonical in (n for n, _ in out):
            raise ConfigError(f"{where}: {what} {canonical} given twice")
        _check_finite(params, f"{where}.{name}")
        out.append((canonical, params))
    return out


def parse_tuning(value: Any, path: str = "tuning") -> TuningSpec:
    """Parse and check the ``tuning`` section (see the module docstring for the schema).

    Optimiser and cost parameters are checked by instantiating them here, so a typo fails at load time with
    the field's line, not in a worker half-way through a study.
    """
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: must be a mapping")
    for key in value:
        if key not in TUNING_KEYS:
            raise ConfigError(f"{path}.{key}: unknown key (allowed: {', '.join(TUNING_KEYS)})")
    for key in ("optimizers", "costs", "bounds"):
        if key not in value and not (key == "costs" and "objectives" in value):
            raise ConfigError(f"{path}.{key}: required")
    optimizers = _named_list(
        value["optimizers"], f"{path}.optimizers", {**OPTIMIZERS, **MULTI_OBJECTIVE}, "optimizer"
    )
    costs = _named_list(value["costs"], f"{path}.costs", COSTS, "cost") if "costs" in value else []
    repeats = _int(value.get("repeats", 10), f"{path}.repeats", 1)
    agents = _int(value.get("agents", 30), f"{path}.agents", 1)
    iterations = _int(value.get("iterations", 100), f"{path}.iterations", 1)
    _check_optimizers(optimizers, agents, iterations, f"{path}.optimizers")
    for i, (name, params) in enumerate(costs):
        params = dict(params)
        offset = params.pop("time_offset", 0.0)
        if offset and name not in TIME_OFFSET_BASE:
            raise ConfigError(f"{path}.costs[{i}]: {name}: time_offset applies to ITSE and ITAE only")
        _num(offset, f"{path}.costs[{i}].{name}.time_offset")
        try:
            get_cost(name, **params)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{path}.costs[{i}]: {name}: {exc}") from None

    raw_bounds = value["bounds"]
    if not isinstance(raw_bounds, dict) or not raw_bounds:
        raise ConfigError(f"{path}.bounds: must be a mapping of named boxes, e.g. k75: {{kp: [0, 75], ...}}")
    bounds: dict[str, dict[str, tuple[float, float]]] = {}
    for bid, box in raw_bounds.items():
        where = f"{path}.bounds.{bid}"
        if not isinstance(bid, str) or not _NAME_RE.match(bid):
            raise ConfigError(f"{path}.bounds: box names must be letters, digits and _, got {bid!r}")
        if not isinstance(box, dict) or not box:
            raise ConfigError(f"{where}: must be a mapping parameter: [low, high]")
        bounds[bid] = {}
        for pname, lohi in box.items():
            if not isinstance(lohi, list) or len(lohi) != 2:
                raise ConfigError(f"{where}.{pname}: must be [low, high] (or [value, value]: fixed)")
            lo, hi = _num(lohi[0], f"{where}.{pname}"), _num(lohi[1], f"{where}.{pname}")
            if lo > hi:
                raise ConfigError(
                    f"{where}.{pname}: low must not exceed high, got [{lo}, {hi}] ([value, value] fixes it)"
                )
            bounds[bid][str(pname)] = (lo, hi)
    raw_fixed = value.get("fixed", {}) or {}
    if not isinstance(raw_fixed, dict):
        raise ConfigError(f"{path}.fixed: must be a mapping parameter: value, e.g. {{kd: 0}}")
    fixed = {str(k): _num(v, f"{path}.fixed.{k}") for k, v in raw_fixed.items()}
    for bid, box in bounds.items():
        both = [n for n in box if n in fixed]
        if both:
            raise ConfigError(
                f"{path}.bounds.{bid}.{both[0]}: also in {path}.fixed; a parameter is bounded or fixed"
            )

    stats_tables: dict[str, str] = {}
    best_table = None
    tables = value.get("tables", {}) or {}
    if not isinstance(tables, dict):
        raise ConfigError(f"{path}.tables: must be a mapping with statistics and/or best")
    for key in tables:
        if key not in ("statistics", "best"):
            raise ConfigError(f"{path}.tables.{key}: unknown key (allowed: statistics, best)")
    st = tables.get("statistics", {}) or {}
    if not isinstance(st, dict):
        raise ConfigError(f"{path}.tables.statistics: must be a mapping box name: file stem")
    for bid, stem in st.items():
        if bid not in bounds:
            raise ConfigError(f"{path}.tables.statistics.{bid}: no such box in {path}.bounds")
        if not isinstance(stem, str) or not _NAME_RE.match(stem):
            raise ConfigError(f"{path}.tables.statistics.{bid}: must be a file stem (letters, digits, _)")
        stats_tables[bid] = stem
    if "best" in tables:
        best_table = tables["best"]
        if not isinstance(best_table, str) or not _NAME_RE.match(best_table):
            raise ConfigError(f"{path}.tables.best: must be a file stem (letters, digits, _)")
    _check_table_names(stats_tables, best_table, path)

    quick = QuickBudget()
    q = value.get("quick", {}) or {}
    if not isinstance(q, dict):
        raise ConfigError(f"{path}.quick: must be a mapping (repeats, agents, iterations, t_final)")
    for key in q:
        if key not in ("repeats", "agents", "iterations", "t_final"):
            raise ConfigError(
                f"{path}.quick.{key}: unknown key (allowed: repeats, agents, iterations, t_final)"
            )
    kw: dict[str, Any] = {}
    for key in ("repeats", "agents", "iterations"):
        if key in q:
            kw[key] = _int(q[key], f"{path}.quick.{key}", 1)
    if q.get("t_final") is not None:
        kw["t_final"] = _num(q["t_final"], f"{path}.quick.t_final")
        if kw["t_final"] <= 0:
            raise ConfigError(f"{path}.quick.t_final: must be > 0")
    quick = replace(quick, **kw)
    _check_optimizers(optimizers, quick.agents, quick.iterations, f"{path}.quick", "the --quick budget")

    compare = value.get("compare", []) or []
    if not isinstance(compare, list) or not all(isinstance(c, str) for c in compare):
        raise ConfigError(f"{path}.compare: must be a list of config file names (relative to this config)")
    constraints = parse_constraints(value.get("constraints"), f"{path}.constraints")
    family = parse_family(value.get("family"), f"{path}.family")
    objectives = parse_objectives(value.get("objectives"), f"{path}.objectives", optimizers)
    return TuningSpec(
        optimizers=optimizers, costs=costs, bounds=bounds, repeats=repeats, agents=agents,
        iterations=iterations, statistics_tables=stats_tables, best_table=best_table, quick=quick,
        compare=list(compare), fixed=fixed, constraints=constraints, family=family, objectives=objectives,
    )  # fmt: skip


def _check_optimizers(
    optimizers: list[tuple[str, dict[str, Any]]], agents: int, iterations: int, path: str, budget: str = ""
) -> None:
    """Instantiate each optimiser with this budget, so that a bad hyperparameter or a swarm too small for
    it (GWO needs 3 agents) fails at load time with the field's line, not in a worker."""
    for i, (name, params) in enumerate(optimizers):
        try:
            get_optimizer(name, n_agents=agents, n_iter=iterations, **params)
        except (TypeError, ValueError) as exc:
            if budget:  # the quick budget: name the quick key that is too small
                key = "agents" if "agents" in str(exc) else "iterations"
                raise ConfigError(f"{path}.{key}: {name} with {budget}: {exc}") from None
            raise ConfigError(f"{path}[{i}]: {name}: {exc}") from None


#: file stems the study (and ``fopidlab stats``) write into the run folder: a table may not take one
RESERVED_STEMS = ("results", "convergence", "manifest", "stats", "stats_pairwise")


def _check_table_names(statistics: dict[str, str], best: str | None, path: str) -> None:
    """Each table its own file: no reserved stem (a table named ``results`` would replace results.csv), no
    stem twice (compared without case, as a case-insensitive file system would)."""
    named = [(f"{path}.tables.statistics.{bid}", stem) for bid, stem in statistics.items()]
    if best is not None:
        named.append((f"{path}.tables.best", best))
    seen: dict[str, str] = {}
    for where, stem in named:
        if stem.lower() in RESERVED_STEMS:
            raise ConfigError(
                f"{where}: {stem!r} is the name of a file the study writes ({', '.join(RESERVED_STEMS)}); "
                "choose another"
            )
        if stem.lower() in seen:
            raise ConfigError(f"{where}: {stem!r} is already the table of {seen[stem.lower()]}")
        seen[stem.lower()] = where


# --------------------------------------------------------------------------------------------------------
# identity, seeds, the cost of a population
# --------------------------------------------------------------------------------------------------------


def run_key(**coords: Any) -> str:
    """The sorted-parameter name of a run or group: ``a=1,b=x,...`` (keys sorted)."""
    return ",".join(f"{k}={coords[k]}" for k in sorted(coords))


def seed_of(key: str) -> int:
    """Seed of a run: the first 8 bytes of SHA-256 of its key, as a little-endian unsigned integer."""
    return int.from_bytes(hashlib.sha256(key.encode("utf-8")).digest()[:8], "little")


#: the integral a time offset adds to each time-weighted cost: int (t + t0) e^2 = ITSE + t0 ISE, same for |e|
TIME_OFFSET_BASE = {"ITSE": "ise", "ITAE": "iae"}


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


def _hash(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------------------------------------
# groups
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SearchBox:
    """One box of ``tuning.bounds`` resolved against the controller: the searched parameters and their
    bounds, and the fixed ones with their values (a degenerate bound ``[v, v]``, ``tuning.fixed``, or the
    value the controller section gives)."""

    name: str
    param_names: tuple[str, ...]  # every parameter of the controller, in theta order
    free: tuple[str, ...]  # the searched ones, in theta order
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    fixed: dict[str, float]

    def full_thetas(self, free_thetas: np.ndarray) -> np.ndarray:
        """Parameter vectors of the controller (P x all) from the searched coordinates (P x free)."""
        free_thetas = np.atleast_2d(np.asarray(free_thetas, dtype=float))
        template = np.array([self.fixed.get(n, np.nan) for n in self.param_names])
        full = np.repeat(template[None, :], free_thetas.shape[0], axis=0)
        full[:, [self.param_names.index(n) for n in self.free]] = free_thetas
        return full


def resolve_boxes(config: Config, spec: TuningSpec) -> list[SearchBox]:
    """Each box of ``spec`` against ``config``'s controller; every problem a ConfigError naming the field.

    A parameter of the controller is searched when its box bounds it with low < high; otherwise it is fixed,
    at ``[v, v]``, at ``tuning.fixed``'s value, or at the value the config's controller section gives (in
    that order); a parameter none of these gives, or a name the controller does not have, is an error. Each
    bound and fixed value is checked by building the controller with it (a FOPID's orders lie in [0, 2]).
    """
    ctrl = config.loop.controller
    names = tuple(ctrl.param_names)
    if not names:
        raise ConfigError("controller: the tuning study needs a controller with parameters")
    section = config.raw.get("controller")
    given = section if isinstance(section, dict) else {}
    known = f"(the parameters of {ctrl.type_name}: {', '.join(names)})"
    for n in spec.fixed:
        if n not in names:
            raise ConfigError(f"tuning.fixed.{n}: unknown parameter {known}")
        _check_value(ctrl, n, spec.fixed[n], f"tuning.fixed.{n}")
    boxes = []
    for bid, box in spec.bounds.items():
        where = f"tuning.bounds.{bid}"
        for n in box:
            if n not in names:
                raise ConfigError(f"{where}.{n}: unknown parameter {known}")
        free, lower, upper, fixed, missing = [], [], [], {}, []
        for n in names:
            if n in box:
                lo, hi = box[n]
                for v in (lo, hi):
                    _check_value(ctrl, n, v, f"{where}.{n}")
                if lo < hi:
                    free.append(n)
                    lower.append(lo)
                    upper.append(hi)
                else:
                    fixed[n] = lo
            elif n in spec.fixed:
                fixed[n] = spec.fixed[n]
            elif n in given:
                fixed[n] = float(getattr(ctrl, n))
            else:
                missing.append(n)
        if missing:
            raise ConfigError(
                f"{where}: {', '.join(missing)} neither bounded nor fixed: give {missing[0]}: [low, high] to "
                f"search it, or fix it by {missing[0]}: [v, v], tuning.fixed or the controller section"
            )
        if not free:
            raise ConfigError(f"{where}: nothing to search, every parameter is fixed (give one low < high)")
        boxes.append(SearchBox(bid, names, tuple(free), tuple(lower), tuple(upper), fixed))
    return boxes


def _check_value(ctrl: Controller, name: str, value: float, where: str) -> None:
    """The controller accepts ``value`` for ``name`` (its own checks, by building it with the value)."""
    try:
        dataclasses.replace(ctrl, **{name: value})
    except (ConfigError, ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {value:g} is not a value {ctrl.type_name} accepts ({exc})") from None


def _check_quick_horizon(config: Config, spec: TuningSpec) -> None:
    """The --quick horizon (when one is given) is at least two steps of dt and within the size limits."""
    if spec.quick.t_final is None:
        return
    settings = copy.copy(config.settings)
    settings.t_final = spec.quick.t_final
    if round(settings.t_final / settings.dt) < 2:
        raise ConfigError(
            f"tuning.quick.t_final: must be at least two steps of simulation.dt "
            f"({settings.t_final:g} < 2 * {settings.dt:g})"
        )
    try:  # the size limits, checked at load for the full budget, for the quick horizon
        check_sizes(config.loop, settings)
    except ConfigError as exc:
        raise ConfigError(f"tuning.quick.t_final: {exc}") from None


def check_tuning(config: Config) -> None:
    """The load-time check of a tuning config (:func:`fopidlab.config.register_study`'s ``check``): the
    section is there, every box resolves against the controller, and an explicit ``tuning.quick.t_final``
    fits ``simulation.dt`` (without one --quick keeps the config's horizon)."""
    spec = config.sections.get("tuning")
    if spec is None:
        raise ConfigError("tuning: required for study 'tuning'")
    resolve_boxes(config, spec)
    if spec.family is not None:
        for bid in spec.bounds:
            if bid.endswith(NOMINAL_SUFFIX):
                raise ConfigError(f"tuning.bounds.{bid}: a family study names its nominal runs <box>_nominal")
        check_members(config.raw, spec.family, config.name)
    if spec.objectives and spec.family is not None:
        raise ConfigError("tuning.family: not available with tuning.objectives (a Pareto study has one loop)")
    quick = config.raw.get("tuning", {}).get("quick") or {}
    if isinstance(quick, dict) and quick.get("t_final") is not None:
        _check_quick_horizon(config, spec)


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


def _settings_dict(s: SimulationSettings) -> dict[str, Any]:
    d = {k: getattr(s, k) for k in s.__dataclass_fields__ if k != "inputs"}  # (the keys of before)
    if s.inputs is not None:  # a reference record, disturbances, noise: by content (a repr elides arrays)
        d["inputs"] = s.inputs.digest()
    return d


def _effective(config: Config, quick: bool) -> tuple[TuningSpec, SimulationSettings]:
    spec = config.sections.get("tuning")
    if spec is None:
        raise ConfigError(_where(config, "tuning: required for study 'tuning'"))
    settings = copy.copy(config.settings)
    if quick:
        q = spec.quick
        try:
            _check_quick_horizon(config, spec)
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
    spec, settings = _effective(config, quick)
    ctrl = config.loop.controller
    try:
        boxes = resolve_boxes(config, spec)
    except ConfigError as exc:
        raise ConfigError(_where(config, str(exc))) from None
    names = tuple(ctrl.param_names)
    loop_raw = {k: _plain(config.raw.get(k)) for k in ("plant", "nonlinearity", "controller")}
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
                "settings": _settings_dict(settings), "group": g.gid, "runs": run_ids,
                "optimizer": [oname, oparams, spec.agents, spec.iterations], "cost": [cname, cparams],
                "bounds": hashed_bounds,
            }  # fmt: skip
            if spec.constraints:  # (absent keys: the parts of unconstrained studies stay valid)
                hashed["constraints"] = [spec.constraints.as_dict(), spec.constraints.w_range,
                                         spec.constraints.points]  # fmt: skip
            if role == "family" and spec.family is not None:
                hashed["family"] = spec.family.as_dict()
            g.spec_hash = _hash(hashed)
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
        _write_part(Path(part_path), part)
    return part


def _write_part(path: Path, part: dict[str, Any]) -> None:
    atomic_write(path, json.dumps(part) + "\n")


def _part_path(parts_dir: Path, gid: str) -> Path:
    return parts_dir / f"{gid}.json"


def _load_part(path: Path, group: Group) -> dict[str, Any] | None:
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


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _part_is_sound(part: dict[str, Any], group: Group) -> bool:
    """The rows of ``part`` are the group's runs, in order, with the result columns and typed values, and
    each run that did not fail has a convergence history of numbers."""
    rows, conv = part.get("rows"), part.get("convergence")
    if not (isinstance(rows, list) and isinstance(conv, dict) and len(rows) == len(group.run_ids)):
        return False
    if part.get("group_id") != group.gid or not _is_number(part.get("n_sims")):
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
        if not all(row[k] is None or _is_number(row[k]) for k in numeric):
            return False
        if not (isinstance(row["n_evals"], int) and row["n_evals"] >= 0):
            return False
        if row["status"] not in ("ok", "infeasible") and not row["status"].startswith("error: "):
            return False
        history = conv.get(rid)
        if not row["status"].startswith("error: ") and not (
            isinstance(history, list) and history and all(_is_number(v) for v in history)
        ):
            return False
    return True


def _estimated_cost(g: Group) -> float:
    """Relative work of a group, for dispatching the longest first (better load balance at the end)."""
    return len(g.box.free) * (1.1 if get_cost(g.cost).needs_specs else 1.0) * max(1, len(g.members or ()))


# --------------------------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------------------------


def _results_frame(rows: list[dict[str, Any]], param_names: Iterable[str]):
    import pandas as pd

    df = pd.DataFrame(rows, columns=list(result_columns(param_names)))
    for col in ("best_cost", *gain_columns(param_names), "wall_s"):
        df[col] = pd.to_numeric(df[col], errors="coerce").astype(float)
    for col in ("repeat", "n_evals"):
        df[col] = df[col].astype(int)
    df["seed"] = df["seed"].astype("uint64")
    return df


def statistics_table(df, bounds: str, costs: list[str], optimizers: list[str]):
    """Table 6 / 8 / 9 layout: rows (cost, statistic in mean, std, max, min), columns the optimisers.

    Statistics over the runs with ``status == "ok"``; ``std`` is the sample standard deviation (ddof = 1, as
    MATLAB's ``std``); a cell with no such run is empty.
    """
    import pandas as pd

    ok = df[(df["bounds"] == bounds) & (df["status"] == "ok")]
    records = []
    for c in costs:
        for stat in STATISTICS:
            rec: dict[str, Any] = {"cost": c, "statistic": stat}
            for o in optimizers:
                v = ok.loc[(ok["cost"] == c) & (ok["optimizer"] == o), "best_cost"].to_numpy(float)
                if v.size == 0:
                    rec[o] = np.nan
                elif stat == "mean":
                    rec[o] = float(np.mean(v))
                elif stat == "std":
                    rec[o] = float(np.std(v, ddof=1)) if v.size > 1 else np.nan
                elif stat == "max":
                    rec[o] = float(np.max(v))
                else:
                    rec[o] = float(np.min(v))
            records.append(rec)
    return pd.DataFrame(records, columns=["cost", "statistic", *optimizers])


def best_runs(df, bounds_ids: list[str], costs: list[str]) -> list[dict[str, Any]]:
    """The best run (lowest best_cost; ties: the first in grid order) per cost and box, in the order of
    Tables 7 / 10 (cost-major; label ``COST`` for one box, ``COST-i`` for the i-th of several)."""
    out = []
    for c in costs:
        for i, bid in enumerate(bounds_ids):
            sub = df[(df["bounds"] == bid) & (df["cost"] == c) & (df["status"] == "ok")]
            if sub.empty:
                continue
            best = sub.iloc[int(np.argmin(sub["best_cost"].to_numpy(float)))]
            label = c if len(bounds_ids) == 1 else f"{c}-{i + 1}"
            out.append({"row": label, **best.to_dict()})
    return out


def _specs_of_best(loop: Loop, settings: SimulationSettings, best: list[dict[str, Any]]) -> list[dict]:
    """Step characteristics (MATLAB stepinfo) of each best controller from a full-resolution record."""
    if not best:
        return []
    names = loop.controller.param_names
    th = np.array([[b[n] for n in names] for b in best], dtype=float)
    s = copy.copy(settings)
    s.reference, s.initial_output = "step", 0.0
    out = simulate(loop, th, s, full=True)
    sp = outcome_specs(out)
    return [
        {"Tr": float(sp.rise_time[i]), "Ts": float(sp.settling_time[i]), "Mp": float(sp.overshoot_pct[i]),
         "Ess": float(sp.steady_state_error[i])}
        for i in range(len(best))
    ]  # fmt: skip


def best_table(loop: Loop, settings: SimulationSettings, best: list[dict[str, Any]]):
    """Table 7 / 10 layout: per cost (and box) the best run's cost, gains and step specifications."""
    import pandas as pd

    names = list(loop.controller.param_names)
    specs = _specs_of_best(loop, settings, best)
    records = [
        {"row": b["row"], "cost": b["cost"], "bounds": b["bounds"], "optimizer": b["optimizer"],
         "repeat": int(b["repeat"]), "best_cost": b["best_cost"], **{n: b[n] for n in names}, **sp,
         **{k: b.get(k) for k in METRIC_COLUMNS}, "run_id": b["run_id"]}
        for b, sp in zip(best, specs, strict=True)
    ]  # fmt: skip
    cols = ["row", "cost", "bounds", "optimizer", "repeat", "best_cost", *names]
    cols += ["Tr", "Ts", "Mp", "Ess", *METRIC_COLUMNS, "run_id"]
    return pd.DataFrame(records, columns=cols)


def _csv_text(df) -> str:
    return df.to_csv(index=False, lineterminator="\n")


# --------------------------------------------------------------------------------------------------------
# best/<box>_<cost>.yaml: the loop with the best controller, a config every other command takes
# --------------------------------------------------------------------------------------------------------

#: folder of a run's best-controller configs, ``best/<box>_<cost>.yaml``
BEST_DIR = "best"


def best_config(config: Config, settings: SimulationSettings, best: dict[str, Any]) -> dict[str, Any]:
    """The config document of ``config``'s loop with the controller of the ``best`` run (a row of
    :func:`best_runs`): every parameter filled in, the horizon the cost was computed over, ``study:
    simulate``. Plant, nonlinearity and the rest of the controller and simulation sections are the tuning
    config's own, so the loop is the one that was tuned."""
    raw = config.raw
    names = config.loop.controller.param_names
    section = _plain(raw.get("controller") or {})
    ctrl = {"type": section.pop("type", config.loop.controller.type_name)}
    ctrl.update({n: float(best[n]) for n in names})
    ctrl.update({k: v for k, v in section.items() if k not in names})
    sim = _plain(raw.get("simulation") or {})
    for key in ("t_final", "dt", "amplitude", "initial_output"):
        sim[key] = float(getattr(settings, key))
    if isinstance(settings.reference, str):
        sim.setdefault("reference", settings.reference)
    ref = sim.get("reference")
    if isinstance(ref, dict) and isinstance(ref.get("csv"), str) and config.source is not None:
        ref["csv"] = str((Path(config.source).parent / ref["csv"]).resolve())  # best/ is in another folder
    doc: dict[str, Any] = {
        "name": f"{config.name}_{best['bounds']}_{best['cost']}",
        "description": (
            f"the best {best['cost']} controller of tuning study {config.name}, box {best['bounds']} "
            f"({best['optimizer']}, repeat {int(best['repeat'])}): {best['cost']} = {best['best_cost']!r}"
        ),
        "study": "simulate",
        "plant": _plain(raw["plant"]),
    }
    if raw.get("nonlinearity") is not None:
        doc["nonlinearity"] = _plain(raw["nonlinearity"])
    doc["controller"] = ctrl
    doc["simulation"] = sim
    return doc


def best_config_text(
    config: Config, settings: SimulationSettings, best: dict[str, Any], quick: bool,
    cost_params: dict[str, Any] | None = None,
) -> str:  # fmt: skip
    """:func:`best_config` as YAML, with a header saying where it comes from (and the cost's parameters: a
    ``time_offset`` cost is not the plain integral that ``simulate`` reports)."""
    import yaml

    source = str(config.source) if config.source is not None else "(a config built in Python)"
    head = [
        f"# written by fopidlab {__version__}: the best {best['cost']} run of box {best['bounds']} of the",
        f"# tuning study {config.name} ({source}), run {best['run_id']}",
        f"# {best['cost']} = {best['best_cost']!r} over t_final = {settings.t_final:g} s"
        + (f", cost parameters {json.dumps(cost_params)}" if cost_params else "")
        + (" (a --quick run: shortened budget and horizon)" if quick else ""),
        "# fopidlab simulate / analyze / realize / stability take this file as it is",
    ]
    body = yaml.safe_dump(best_config(config, settings, best), sort_keys=False, default_flow_style=None)
    return "\n".join(head) + "\n" + body


def best_config_path(run_dir: str | Path, cost: str | None = None, box: str | None = None) -> Path:
    """The ``best/<box>_<cost>.yaml`` of the tuning run in ``run_dir`` that ``cost`` and ``box`` pick (either
    may be left out when it leaves one file). A folder without ``best/`` but with ``quick/best/`` (only a
    --quick run was made) uses that. Absent or ambiguous: a ConfigError listing the choices."""
    run = Path(run_dir)
    folder = run / BEST_DIR
    if not folder.is_dir() and (run / "quick" / BEST_DIR).is_dir():
        folder = run / "quick" / BEST_DIR
    stems = sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []
    if not stems:
        raise ConfigError(
            f"{run}: no {BEST_DIR}/<box>_<cost>.yaml in this folder (a tuning run writes them: "
            "fopidlab run CONFIG, then give its run folder)"
        )

    def parts(stem: str) -> tuple[str, str]:  # <box>_<cost>: a cost name has no underscore, a box may
        b, _, c = stem.rpartition("_")
        return b, c

    picked = [
        st for st in stems
        if (cost is None or parts(st)[1].upper() == cost.upper())
        and (box is None or parts(st)[0] == box)  # exactly: --box k is not k_2
    ]  # fmt: skip
    if len(picked) == 1:
        return folder / f"{picked[0]}.yaml"
    asked = " ".join(f"--{k} {v}" for k, v in (("cost", cost), ("box", box)) if v is not None)
    what = f"nothing matches {asked}" if not picked else f"{len(picked)} best controllers"
    choices = ", ".join(picked or stems)
    raise ConfigError(
        f"{folder}: {what}; choose one with --cost COST and/or --box BOX among {choices} (<box>_<cost>)"
    )


# --------------------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw_convergence(path: Path, df, conv, bid: str, cost: str, optimizers: list[str]) -> None:
    """Median best-so-far over the repeats, band min..max, per optimiser (one figure per cost and box)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    for o in optimizers:
        ids = df.loc[(df["bounds"] == bid) & (df["cost"] == cost) & (df["optimizer"] == o), "run_id"]
        curves = [conv[i] for i in ids if i in conv]
        if not curves:
            continue
        H = np.array(curves)
        it = np.arange(H.shape[1])
        (line,) = ax.plot(it, np.median(H, axis=0), lw=1.4, label=o)
        ax.fill_between(it, H.min(axis=0), H.max(axis=0), color=line.get_color(), alpha=0.15, lw=0)
    ax.set_xlabel("iteration")
    ax.set_ylabel(f"best {cost} so far")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(f"{cost}, box {bid}: median over repeats, band min..max")
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _draw_best(
    path: Path, loop: Loop, settings: SimulationSettings, best: list[dict[str, Any]],
    compare: list[tuple[str, Loop]], ref: str, y0: float,
) -> None:  # fmt: skip
    """Responses of the best controllers (Figs. 15-18) and of the configs to compare with (Fig. 19)."""
    plt = _pyplot()
    names = loop.controller.param_names
    th = np.array([[b[n] for n in names] for b in best], dtype=float)
    labels = [f"{b['row']}: " + ", ".join(f"{n}={b[n]:.4g}" for n in names) for b in best]
    s = copy.copy(settings)
    s.reference, s.initial_output = ref, y0
    if ref == "zero":  # the zero-input figure: none of the config's inputs
        s.inputs = None
    o = simulate(loop, th, s, full=True)
    extra = [(label, simulate(cl, None, s, full=True)) for label, cl in compare]
    fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
    for i, label in enumerate(labels):
        ax.plot(o.t_rec, o.y_rec[i], lw=1.1, label=label)
    for label, oc in extra:
        ax.plot(oc.t_rec, oc.y_rec[0], "k--", lw=1.1, label=label)
    if ref == "step":
        ax.axhline(1.0, color="gray", lw=0.8, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("y")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    what = "zero input, y(0) = 1" if ref == "zero" else "unit step"
    ax.set_title(f"best controllers per cost ({what})")
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _add_figures(
    outputs: Outputs, loop: Loop, settings: SimulationSettings, df, conv, best: list[dict[str, Any]],
    spec: TuningSpec, compare: list[tuple[str, Loop]],
) -> None:  # fmt: skip
    """The study's figures, drawn when the result is written: convergence per cost and box, responses."""
    optimizers = [o for o, _ in spec.optimizers]
    for bid in spec.bounds:
        for c, _ in spec.costs:
            draw = partial(_draw_convergence, df=df, conv=conv, bid=bid, cost=c, optimizers=optimizers)
            outputs.add_figure(f"figures/convergence_{bid}_{c}.png", draw)
    if best:
        for kind, ref, y0 in (("zero_input", "zero", 1.0), ("step", "step", 0.0)):
            draw = partial(
                _draw_best, loop=loop, settings=settings, best=best, compare=compare, ref=ref, y0=y0
            )
            outputs.add_figure(f"figures/{kind}_best.png", draw)


# --------------------------------------------------------------------------------------------------------
# manifest
# --------------------------------------------------------------------------------------------------------


def _git_commit() -> dict[str, Any]:
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True,
            text=True, timeout=10, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": head, "dirty": bool(dirty)}


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": sys.version.split()[0]}
    for pkg in ("fopidlab", "numpy", "scipy", "numba", "pandas", "joblib", "matplotlib", "pyyaml"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _json(obj: Any) -> str:
    def default(v: Any) -> Any:
        if isinstance(v, np.generic):
            return v.item()
        if isinstance(v, (Path, tuple)):
            return str(v) if isinstance(v, Path) else list(v)
        raise TypeError(f"not JSON serialisable: {type(v).__name__}")

    return json.dumps(obj, indent=2, default=default) + "\n"


# --------------------------------------------------------------------------------------------------------
# the runner
# --------------------------------------------------------------------------------------------------------


def _compare_loops(config: Config, spec: TuningSpec) -> list[tuple[str, Loop]]:
    base = config.source.parent if config.source is not None else Path(".")
    out = []
    for name in spec.compare:
        cfg = load_config(base / name)
        out.append((f"{cfg.name}: {cfg.description or cfg.loop.controller.type_name}", cfg.loop))
    return out


@dataclass(kw_only=True, repr=False, eq=False)
class TuningResult(Result):
    """A tuning study: ``results`` (one row per run), ``convergence`` (run id -> best cost per iteration),
    the paper-style tables, the best runs, the manifest; written as results.csv, convergence.csv, the
    tables, figures/ and manifest.json (the manifest last: its ``finished`` marks a complete folder)."""

    results: Any  # pandas.DataFrame, the rows of results.csv
    convergence: dict[str, list[float]]
    paper_tables: dict[str, Any]  # file stem -> DataFrame
    best: list[dict[str, Any]]
    manifest: dict[str, Any]
    compute_s: float  # wall time of the computation (the written manifest adds the writing)

    @property
    def tables(self) -> dict[str, Any]:
        import pandas as pd

        conv = pd.DataFrame(
            [
                (rid, it, v)
                for rid in self.results["run_id"]
                for it, v in enumerate(self.convergence.get(rid, []))
            ],
            columns=["run_id", "iteration", "best_cost"],
        )
        return {"results": self.results, "convergence": conv, **self.paper_tables}

    def plot(self) -> Any:
        """The convergence: mean best cost per iteration of each optimizer, min-max band (a Figure)."""
        from fopidlab.plotting import convergence_figure

        return convergence_figure(self.tables["convergence"], self.results)

    def failures(self) -> dict[str, int]:
        """Runs that did not give a controller, by status: ``infeasible`` (every candidate diverged) or
        ``error: ...`` (the optimisation raised; the group is retried by the next run)."""
        failed = self.results.loc[self.results["status"] != "ok", "status"]
        return {str(k): int(v) for k, v in failed.value_counts(sort=False).items()}

    def write(self, out_dir: str | Path) -> list[str]:
        t0 = time.perf_counter()
        files = super().write(out_dir)
        manifest_path = Path(out_dir) / "manifest.json"
        wall = self.compute_s + time.perf_counter() - t0
        self.manifest["finished"] = _now()
        self.manifest["wall_s"] = wall
        atomic_write(manifest_path, _json(self.manifest))
        self.files = [*files, str(manifest_path)]
        self.summary.update(out=str(out_dir), wall_s=round(wall, 2), files=self.files)
        return self.files


def run_tuning(
    config: Config,
    out_dir: str | Path | None = None,
    jobs: int = 2,
    quick: bool = False,
    *,
    progress: Progress | None = None,
    figures: bool = True,
) -> TuningResult:
    """Run the tuning study of ``config``; return its result. Silent: nothing is printed; ``progress``
    (optional) is told about every finished group.

    With ``out_dir`` (``out_dir/quick`` for ``quick``) the study resumes from and keeps its groups in
    ``parts/`` there, and the result is written there; without, everything stays in memory. A second run
    into the same folder while one holds it is a ConfigError (:func:`fopidlab.io.run_folder_lock`).
    """
    spec, settings = _effective(config, quick)
    if spec.objectives:  # multi-objective: Pareto fronts by NSGA-II (fopidlab.studies.tuning_pareto)
        from fopidlab.studies.tuning_pareto import run_pareto

        return run_pareto(config, out_dir, quick, figures=figures)  # type: ignore[return-value]
    runner: RunnerSpec = config.sections.get("runner") or RunnerSpec()
    if out_dir is not None:
        out_dir = Path(out_dir) / "quick" if quick else Path(out_dir)
    compare = _compare_loops(config, spec)
    groups = expand_groups(config, quick)
    if out_dir is None:
        return _run_groups(
            config, None, jobs, quick, spec, settings, compare, groups, progress, figures, runner
        )
    with run_folder_lock(out_dir):  # one run per folder: the next lines delete its temporary files
        return _run_groups(
            config, out_dir, jobs, quick, spec, settings, compare, groups, progress, figures, runner
        )


def tuning_frame(config: Config, out_dir: Path | None) -> pd.DataFrame:
    """The re-tune's runner (:mod:`fopidlab.tuning.tuner`): one process, no figures, the results table."""
    return run_tuning(config, out_dir, jobs=1, figures=False).results


register_tuner(tuning_frame)  # the diagnosis' re-tune runs the study through it, without importing it


def _run_groups(
    config: Config, out_dir: Path | None, jobs: int, quick: bool, spec: TuningSpec,
    settings: SimulationSettings, compare: list[tuple[str, Loop]], groups: list[Group],
    progress: Progress | None, figures: bool, runner: RunnerSpec,
) -> TuningResult:  # fmt: skip
    """:func:`run_tuning`'s work (holding the run folder's lock when there is a folder)."""
    parts_dir = out_dir / "parts" if out_dir is not None else None
    if parts_dir is not None:
        parts_dir.mkdir(parents=True, exist_ok=True)
        # temporary files left by a run killed while writing (one run per folder at a time)
        for stale in parts_dir.glob(".*.tmp"):
            stale.unlink(missing_ok=True)
    started = _now()
    t_start = time.perf_counter()

    manifest: dict[str, Any] = {
        "study": "tuning",
        "name": config.name,
        "config_file": str(config.source) if config.source is not None else None,
        "config": _plain(config.raw),
        "config_hash": _hash({"config": _plain(config.raw), "quick": quick}),
        "quick": quick,
        "effective": {
            "repeats": spec.repeats,
            "agents": spec.agents,
            "iterations": spec.iterations,
            "settings": _settings_dict(settings),
        },
        "versions": _versions(),
        "git": _git_commit(),
        "machine": {
            "platform": platform.platform(),
            "machine": platform.machine(),
            "processor": platform.processor(),
            "cpu_count": os.cpu_count(),
            "node": platform.node(),
        },
        "jobs": jobs,
        "runner": runner.describe(),
        "started": started,
        "finished": None,
        "seeds": {rid: s for g in groups for rid, s in zip(g.run_ids, g.seeds, strict=True)},
    }
    if out_dir is not None:
        atomic_write(out_dir / "manifest.json", _json(manifest))

    parts: dict[str, dict[str, Any]] = {}
    todo: list[Group] = []
    for g in groups:
        part = _load_part(_part_path(parts_dir, g.gid), g) if parts_dir is not None else None
        if part is not None:
            parts[g.gid] = part
        else:
            todo.append(g)
    reused = len(parts)
    done = reused
    if progress is not None:
        progress(done, len(groups), "")
    todo.sort(key=_estimated_cost, reverse=True)  # longest first; results do not depend on the order
    computed_sims = 0
    # the workers (local processes or dask) only compute; the driver writes each part as it arrives
    for part in map_unordered(run_group, todo, jobs, runner):
        if parts_dir is not None:
            _write_part(_part_path(parts_dir, part["group_id"]), part)
        parts[part["group_id"]] = part
        computed_sims += part["n_sims"]
        done += 1
        if progress is not None:
            progress(done, len(groups), part["group_id"])
    compute_wall = time.perf_counter() - t_start

    # -- results, convergence, tables: always rebuilt from the parts, in grid order
    rows = [row for g in groups for row in parts[g.gid]["rows"]]
    df = _results_frame(rows, config.loop.controller.param_names)
    outputs = Outputs()
    outputs.add_text("results.csv", _csv_text(df))
    conv: dict[str, list[float]] = {}
    for g in groups:
        conv.update(parts[g.gid]["convergence"])
    lines = ["run_id,iteration,best_cost"]
    for rid in df["run_id"]:
        for it, v in enumerate(conv.get(rid, [])):
            lines.append(f'"{rid}",{it},{v!r}')
    outputs.add_text("convergence.csv", "\n".join(lines) + "\n")

    costs = [c for c, _ in spec.costs]
    optimizers = [o for o, _ in spec.optimizers]
    tables: dict[str, Any] = {}
    for bid, stem in spec.statistics_tables.items():
        tables[stem] = statistics_table(df, bid, costs, optimizers)
        outputs.add_text(f"{stem}.csv", _csv_text(tables[stem]))
    best = best_runs(df, list(spec.bounds), costs)
    best_files = [f"{BEST_DIR}/{b['bounds']}_{b['cost']}.yaml" for b in best]
    cost_params = dict(spec.costs)
    for b, name in zip(best, best_files, strict=True):
        outputs.add_text(name, best_config_text(config, settings, b, quick, cost_params[b["cost"]]))
    if spec.best_table is not None:
        tables[spec.best_table] = best_table(config.loop, settings, best)
        outputs.add_text(f"{spec.best_table}.csv", _csv_text(tables[spec.best_table]))
    design_summary = _design_tables(config, settings, spec, df, best, costs, tables, outputs)
    if figures:
        _add_figures(outputs, config.loop, settings, df, conv, best, spec, compare)

    manifest["finished"] = _now()  # both again when written (the manifest of a folder counts the writing)
    manifest["wall_s"] = time.perf_counter() - t_start
    manifest["compute_wall_s"] = compute_wall
    manifest["groups"] = {"total": len(groups), "reused": reused, "computed": len(groups) - reused}
    manifest["computed_simulations"] = computed_sims
    summary: dict[str, Any] = {
        "study": "tuning (quick)" if quick else "tuning",
        "name": config.name,
        **({"quick": _quick_line(config)} if quick else {}),
        "out": None,
        "runs": len(df),
        "failed_runs": int((df["status"] != "ok").sum()),
        "groups": f"{len(groups)} ({reused} reused from parts/, {len(groups) - reused} computed)",
        "budget": f"{spec.agents} agents x {spec.iterations} iterations x {spec.repeats} repeats",
        "simulations_computed": computed_sims,
        "wall_s": round(time.perf_counter() - t_start, 2),
        "sims_per_s": round(computed_sims / compute_wall, 1) if computed_sims and compute_wall > 0 else None,
        "best": {b["row"]: f"{b['best_cost']:.6g} ({b['optimizer']}, repeat {b['repeat']})" for b in best},
        "best_configs": ", ".join(best_files) if best_files else "none (no run succeeded)",
        **design_summary,
        "files": [],
    }
    result = TuningResult(
        summary=summary, outputs=outputs, results=df, convergence=conv, paper_tables=tables, best=best,
        manifest=manifest, compute_s=time.perf_counter() - t_start,
    )  # fmt: skip
    if out_dir is not None:
        result.write(out_dir)
    return result


def _design_tables(
    config: Config, settings: SimulationSettings, spec: TuningSpec, df, best: list[dict[str, Any]],
    costs: list[str], tables: dict[str, Any], outputs: Outputs,
) -> dict[str, Any]:  # fmt: skip
    """constraints.csv and family.csv (:mod:`fopidlab.tuning.design_report`); the summary lines they add."""
    import pandas as pd

    from fopidlab.tuning.design_report import constraint_rows, family_rows

    summary: dict[str, Any] = {}
    if spec.constraints:
        loops = [config.loop]
        if spec.family is not None:
            loops += [m.loop for m in members(config.raw, spec.family, config.name)]
        rows = constraint_rows(loops, settings, spec.constraints, best)
        tables["constraints"] = pd.DataFrame(rows)
        outputs.add_text("constraints.csv", _csv_text(tables["constraints"]))
        summary["constraints"] = (
            f"{sum(r['holds'] for r in rows)} of {len(rows)} checks hold (constraints.csv; member 0 is the "
            "nominal loop)" if rows else "no feasible best controller"
        )  # fmt: skip
    if spec.family is not None:
        nominal_ids = [f"{bid}{NOMINAL_SUFFIX}" for bid in spec.bounds]
        nominal = {
            (b["bounds"][: -len(NOMINAL_SUFFIX)], b["cost"]): b for b in best_runs(df, nominal_ids, costs)
        }
        fam: list[dict[str, Any]] = []
        for b in best:
            params = dict(spec.costs).get(b["cost"], {})
            rows, worst = family_rows(
                config.raw, config.name, config.loop, settings, spec.family, spec.constraints, b["cost"],
                params, b, nominal.get((b["bounds"], b["cost"])),
            )  # fmt: skip
            fam += [{"bounds": b["bounds"], "cost": b["cost"], **r} for r in rows]
            n = int(worst["members"])
            line = f"worst {b['cost']} on the {n}-member check grid: robust {worst['worst_robust']:.6g}"
            if "worst_nominal" in worst:
                line += f", nominal-tuned {worst['worst_nominal']:.6g}"
                pct = worst["lower_by_pct"]
                line += f" (robust {abs(pct):.1f} % {'lower' if pct >= 0 else 'higher'})"
            summary[f"family {b['bounds']} {b['cost']}"] = line
        tables["family"] = pd.DataFrame(fam)
        outputs.add_text("family.csv", _csv_text(tables["family"]))
    return summary


def _quick_line(config: Config) -> str:
    changes = quick_changes(config)
    shortened = ", ".join(f"{k} {v}" for k, v in changes.items()) or "nothing (the budget is the full one)"
    return f"a reduced run (--quick), outputs under quick/; shortened: {shortened}"


class TuningStudy(Study):
    """``study: tuning``: the grid of bounds x cost x optimizer x repeat (see the module docstring). Its
    computation needs the output folder (``parts/``, to resume), so it overrides :meth:`Study.run`."""

    name = "tuning"
    sections = {"tuning": parse_tuning, "runner": parse_runner}

    @staticmethod
    def check(config: Config) -> None:
        check_tuning(config)

    def compute(self, config: Config, *, jobs: int, quick: bool, progress: Progress | None) -> TuningResult:
        return run_tuning(config, None, jobs, quick, progress=progress)

    def run(
        self, config: Config, out_dir: str | Path | None = None, jobs: int = 1, quick: bool = False,
        progress: Progress | None = None,
    ) -> TuningResult:  # fmt: skip
        return run_tuning(config, out_dir, jobs, quick, progress=progress)


# --------------------------------------------------------------------------------------------------------
# the ``tuning`` section's documentation (``fopidlab schema tuning``): the keys are the parser's TUNING_KEYS
# --------------------------------------------------------------------------------------------------------

TUNING_DOCS: dict[str, KeyDoc] = {
    "optimizers": (
        "[name or {NAME: {param: value}}, ...]", REQUIRED,
        f"the metaheuristics, with optional hyperparameters (known: {', '.join(OPTIMIZERS)}; "
        f"multi-objective: {', '.join(MULTI_OBJECTIVE)})",
    ),
    "costs": (
        "[name or {NAME: {param: value}} or {TERM: weight, ...}, ...]", REQUIRED,
        f"the cost functions ({', '.join(COSTS)}); ITSE/ITAE take time_offset: weight t + offset; "
        "{IAE: 1, TV_u: 0.05} is a weighted sum of terms, named IAE+0.05TV_u (not required with objectives)",
    ),
    "repeats": ("integer", TuningSpec.repeats, "independent runs per (bounds, cost, optimizer), >= 1"),
    "agents": ("integer", TuningSpec.agents, "population size, >= 1"),
    "iterations": ("integer", TuningSpec.iterations, "iterations per run, >= 1"),
    "bounds": (
        "{BOX: {param: [low, high]}}", REQUIRED,
        "named boxes over the controller's parameters: [low, high] searches one, [v, v] fixes it",
    ),
    "fixed": ("{param: value}", "{}", "values of parameters a box does not bound (else the controller's)"),
    "tables": ("mapping", "{}", "file stems of the paper-style tables (keys below)"),
    "tables.statistics": (
        "{BOX: file stem}", "{}", "cost x (mean, std, max, min) x optimizer table per box (Tables 6, 8, 9)",
    ),
    "tables.best": ("file stem or null", None, "best run per cost and box, step specs (Tables 7, 10)"),
    "quick": ("mapping", QuickBudget(), "the --quick budget (keys below)"),
    "compare": ("[string, ...]", [], "simulate configs (relative paths) overlaid in the figures"),
    "constraints": (
        "{QUANTITY: {min: a, max: b}}", "{}",
        "bounds every candidate must meet, ranked by Deb's feasibility rule in every optimiser: Ms, Mt, PM "
        "(deg), GM (ratio) from the exact loop gain (any of them also requires closed-loop stability), "
        "overshoot (%), rise_time, settling_time, steady_state_error, or any cost by name (TV_u, SAT, ...)",
    ),
    "constraints.frequency_grid": (
        "{band: [low, high], points: n}", "auto",
        "the frequency grid of Ms, Mt, PM, GM (rad/s; default: from the plants, as dense as the delay needs)",
    ),
    "family": ("mapping or null", None, "robust tuning over a plant family (keys below)"),
    "family.parameters": (
        "{PATH: [low, high] or {values: [...]}}", REQUIRED,
        "plant.* / nonlinearity* config paths (plant.gain scales the plant) with a range or samples",
    ),
    "family.sampling": ("grid | lhs | monte_carlo", "grid", "how members are drawn from the ranges"),
    "family.points": ("integer", 3, "grid: points per range; lhs, monte_carlo: members in all (seeded)"),
    "family.aggregate": ("mean | worst | {cvar: alpha}", "worst", "how a candidate's member costs combine"),
    "family.nominal": ("boolean", True, "also tune the nominal plant alone (box BOX_nominal) for family.csv"),
    "family.check_points": ("integer", 7, "per range: the dense grid family.csv checks both controllers on"),
    "objectives": (
        "[name, name(, name)] or null", None,
        "2 or 3 objectives for a Pareto study (optimizers: [NSGA2]): costs by name, Ms or Mt",
    ),
}  # fmt: skip

QUICK_DOCS: dict[str, KeyDoc] = {
    "repeats": "runs per group under --quick",
    "agents": "population under --quick",
    "iterations": "iterations under --quick",
    "t_final": "horizon under --quick, s (> 0); null: the config's simulation.t_final",
}


def _tuning_keys(section: str) -> list[SchemaKey]:
    quick = dataclass_keys(section, QuickBudget, QUICK_DOCS, prefix="quick.")
    out: list[SchemaKey] = []
    for row in schema_keys(section, TUNING_KEYS, TUNING_DOCS):
        out.append(row)
        out.extend(quick if row.key == "quick" else [])
    return out


document_section(
    "tuning", "the tuning study's grid: optimizers x costs x bounds x repeats (Tables 5-10)", _tuning_keys
)
