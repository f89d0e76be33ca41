"""``study: incubator`` -- Sousa & Barreto's PSO-tuned embedded discrete FOPID (Tables I-II, Figs. 6-8).

The loop is the config's (S&B Fig. 3: plant, a ``discrete_fopid`` controller with the MCU's limits, the
setpoint as ``simulation.amplitude``); the controller's kp, ki, kd, lam, mu are what the swarm tunes (the
config's values are ignored), its T, M, wc and limits are fixed. An ``incubator`` section::

    incubator:
      optimizer: {PSO: {w: 0.3, w_final: 0.01, c1: 1.2, c2: 1.0, v_max_frac: null}}   # S&B sec. VI, eq. 25
      agents: 10
      iterations: 20
      realizations: 20
      costs: [JITSE, {JRT: {r: -0.2}}]         # S&B eqs. 26-27 (JITSE sampled at the controller's T)
      bounds: {kp: [0, 0.1], ki: [0, 0.1], kd: [0, 0.1], lam: [0, 1], mu: [0, 1]}
      spec_origin: zero                        # stepinfo's yinit: zero (MATLAB default) | initial (y0)
      sensitivity:                             # Table I against each unstated choice, one at a time
        initial_output: [0, 5, 10, 20, 25]
        u_max: [200, 255, 300]
        adc_step: [null, 0.01, 0.1, 0.5]
        t_final: [15000, 20000, 30000]
        retune: true                           # also rerun the PSO (both costs) for every value
      quick: {realizations: 2, agents: 4, iterations: 3}   # --quick: this budget, and no re-tuning

Seeds: realization r of cost c has the seed of ``cost=<c>,realization=<r>,study=<name>`` (SHA-256, as in
:mod:`fopidlab.studies.tuning_study`); the 20 realizations of a cost run in lockstep
(:meth:`~fopidlab.tuning.optimizers.optimizer.Optimizer.minimize_many`), one simulation of 200 candidates per
iteration.

Outputs: ``tableI.csv`` (rise time, settling time, overshoot, steady-state error and both costs of the best
controller per cost, with S&B's values), ``tableII.csv`` (the best parameters per cost, S&B's J_RT row),
``results.csv`` (every realization), ``convergence.csv``, ``sensitivity.csv``, ``fig6_jitse.png``,
``fig7_jrt.png`` (responses of the 20 g_best and the convergence curves, the best highlighted),
``fig8_compare.png`` (best J_ITSE vs best J_RT vs S&B's Table II) and ``summary.json``.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from fopidlab.configuration.document import Config
from fopidlab.configuration.keydocs import KeyDoc, SchemaKey, dataclass_keys, document_section
from fopidlab.errors import ConfigError
from fopidlab.io import atomic_write, rows_csv, save_figure
from fopidlab.sim.engine import Loop, Outcome, SimulationSettings, simulate
from fopidlab.sim.specs import StepSpecs, step_info
from fopidlab.studies.base import Outputs, Progress, RowsResult, Study
from fopidlab.tuning.costs import Cost, get_cost
from fopidlab.tuning.optimizers import get_optimizer
from fopidlab.tuning.runner import run_key, seed_of

__all__ = ["IncubatorSpec", "parse_incubator", "run_incubator", "PAPER"]


def _paper() -> dict[str, Any]:
    """S&B's Tables I-II from fopidlab/reference/sousa_barreto.json (where they are cited)."""
    ref = json.loads((Path(__file__).resolve().parents[1] / "reference" / "sousa_barreto.json").read_text())
    t1 = {c: dict(ref["table_I"][c]) for c in ("JITSE", "JRT")}
    return {"tableI": t1, "tableII": {k: ref["table_II"][k] for k in ("kp", "ki", "kd", "lam", "mu")}}


#: S&B's published Tables I-II (the reference file has them with citations)
PAPER = _paper()
PARAMS = ("kp", "ki", "kd", "lam", "mu")
SENSITIVE = ("initial_output", "u_max", "u_min", "adc_step", "decimals", "t_final", "wc", "M", "spec_final",
             "spec_origin")  # fmt: skip
CHOICES = {"spec_origin": ("zero", "initial"), "spec_final": ("reference", "last")}


@dataclass
class IncubatorSpec:
    optimizer: str = "PSO"
    optimizer_params: dict[str, Any] = field(
        default_factory=lambda: {"w": 0.3, "w_final": 0.01, "c1": 1.2, "c2": 1.0, "v_max_frac": None}
    )
    agents: int = 10
    iterations: int = 20
    realizations: int = 20
    costs: list[tuple[str, dict[str, Any]]] = field(
        default_factory=lambda: [("JITSE", {}), ("JRT", {"r": -0.2})]
    )
    bounds: dict[str, tuple[float, float]] = field(
        default_factory=lambda: {"kp": (0, 0.1), "ki": (0, 0.1), "kd": (0, 0.1), "lam": (0, 1), "mu": (0, 1)}
    )
    spec_origin: str = "zero"
    spec_final: str = "reference"
    sensitivity: dict[str, list[Any]] = field(default_factory=dict)
    retune: bool = True
    quick: dict[str, int] = field(default_factory=lambda: {"realizations": 2, "agents": 4, "iterations": 3})


def _int(v: Any, path: str, lo: int = 1) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ConfigError(f"{path}: must be an integer >= {lo}, got {v!r}")
    return int(v)


def _named(v: Any, path: str) -> tuple[str, dict[str, Any]]:
    if isinstance(v, str):
        return v, {}
    if isinstance(v, dict) and len(v) == 1:
        ((name, params),) = v.items()
        if params is None:
            params = {}
        if not isinstance(params, dict):
            raise ConfigError(f"{path}.{name}: must be a mapping of parameters")
        return str(name), dict(params)
    raise ConfigError(f"{path}: must be a name or {{NAME: {{parameter: value}}}}, got {v!r}")


def parse_incubator(value: Any, path: str = "incubator") -> IncubatorSpec:
    """The ``incubator`` section -> :class:`IncubatorSpec` (every key checked)."""
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: must be a mapping")
    spec = IncubatorSpec()
    allowed = [f.name for f in dataclasses.fields(IncubatorSpec) if f.name not in ("optimizer_params",)]
    for key in value:
        if key not in allowed:
            raise ConfigError(f"{path}.{key}: unknown key (allowed: {', '.join(allowed)})")
    if "optimizer" in value:
        spec.optimizer, spec.optimizer_params = _named(value["optimizer"], f"{path}.optimizer")
    for key in ("agents", "iterations", "realizations"):
        if key in value:
            setattr(spec, key, _int(value[key], f"{path}.{key}", 2 if key == "agents" else 1))
    if "costs" in value:
        if not isinstance(value["costs"], list) or not value["costs"]:
            raise ConfigError(f"{path}.costs: must be a non-empty list")
        spec.costs = [_named(c, f"{path}.costs[{i}]") for i, c in enumerate(value["costs"])]
        for i, (name, params) in enumerate(spec.costs):
            try:
                get_cost(name, **params)
            except (ValueError, TypeError) as exc:
                raise ConfigError(f"{path}.costs[{i}]: {exc}") from None
    try:
        get_optimizer(spec.optimizer, **spec.optimizer_params)
    except (KeyError, ValueError, TypeError) as exc:
        raise ConfigError(f"{path}.optimizer: {exc}") from None
    if "bounds" in value:
        b = value["bounds"]
        if not isinstance(b, dict) or set(b) != set(PARAMS):
            raise ConfigError(f"{path}.bounds: must give [lower, upper] for each of {', '.join(PARAMS)}")
        for k, v in b.items():
            ok = isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)
            if not ok or not v[0] < v[1]:
                raise ConfigError(f"{path}.bounds.{k}: must be [lower, upper] with lower < upper, got {v!r}")
        spec.bounds = {k: (float(b[k][0]), float(b[k][1])) for k in PARAMS}
    for key, options in CHOICES.items():
        if key in value:
            if value[key] not in options:
                raise ConfigError(f"{path}.{key}: must be one of {', '.join(options)}, got {value[key]!r}")
            setattr(spec, key, value[key])
    if "sensitivity" in value:
        sens = value["sensitivity"]
        if not isinstance(sens, dict):
            raise ConfigError(f"{path}.sensitivity: must be a mapping")
        for k, v in sens.items():
            if k == "retune":
                if not isinstance(v, bool):
                    raise ConfigError(f"{path}.sensitivity.retune: must be true or false")
                spec.retune = v
                continue
            if k not in SENSITIVE:
                raise ConfigError(
                    f"{path}.sensitivity.{k}: unknown (allowed: {', '.join(SENSITIVE)}, retune)"
                )
            if not isinstance(v, list) or not v:
                raise ConfigError(f"{path}.sensitivity.{k}: must be a non-empty list of values")
            spec.sensitivity[k] = list(v)
    if "retune" in value:
        if not isinstance(value["retune"], bool):
            raise ConfigError(f"{path}.retune: must be true or false")
        spec.retune = value["retune"]
    if "quick" in value:
        q = value["quick"]
        if not isinstance(q, dict) or set(q) - {"realizations", "agents", "iterations"}:
            raise ConfigError(f"{path}.quick: allowed keys are realizations, agents, iterations")
        spec.quick = {**spec.quick, **{k: _int(v, f"{path}.quick.{k}") for k, v in q.items()}}
    return spec


# --------------------------------------------------------------------------------------------------------
# evaluation
# --------------------------------------------------------------------------------------------------------


def step_specs(
    out: Outcome, s: SimulationSettings, spec: IncubatorSpec, cost: Cost | None = None
) -> StepSpecs:
    """Step characteristics as the paper's tables and J_RT use them (MATLAB ``stepinfo``):

    * ``spec_final: reference`` (default): ``stepinfo(y, t, yfinal = setpoint)``; ``last``: yfinal is the last
      sample (``stepinfo(y, t)``). With ``last`` a loop that does not track at all "settles" at once on its
      own final value and J_RT rewards it (its E_ep term weighs degC against seconds): the re-tuned J_RT rows
      of sensitivity.csv show it. E_ep is |setpoint - y(t_final)| either way.
    * ``spec_origin: zero`` (default): yinit = 0, MATLAB's default; ``initial``: yinit = y0.
    """
    kw = {}
    if cost is not None and hasattr(cost, "settling_threshold"):
        kw = {"settling_threshold": cost.settling_threshold, "rise_limits": cost.rise_limits}  # type: ignore[attr-defined]  # a settling-time cost
    sp = step_info(
        out.t_rec, out.y_rec, y_final=out.reference if spec.spec_final == "reference" else None,
        y0=s.initial_output if spec.spec_origin == "initial" else 0.0, reference=out.reference,
        peak=out.y_peak, peak_time=out.t_peak, **kw,
    )  # fmt: skip
    sp.steady_state_error = out.reference - out.y_rec[:, -1]
    return sp


def _cost_fn(loop: Loop, s: SimulationSettings, cost: Cost, spec: IncubatorSpec):
    def f(thetas: np.ndarray) -> np.ndarray:
        out = simulate(loop, thetas, s)
        return cost(out, step_specs(out, s, spec, cost) if cost.needs_specs else None)

    return f


def _make_cost(name: str, params: dict[str, Any], ctrl: Any) -> Cost:
    if name.upper() == "JITSE" and "sample_period" not in params:
        params = {**params, "sample_period": float(ctrl.T)}  # eq. 26 sums over the controller's instants
    return get_cost(name, **params)


def _evaluate(
    loop: Loop, s: SimulationSettings, thetas: np.ndarray, costs: list[Cost], spec: IncubatorSpec
) -> list[dict[str, Any]]:
    """Step characteristics and every cost of each row of ``thetas``."""
    out = simulate(loop, thetas, s)
    sp = step_specs(out, s, spec)
    vals = {c.name: c(out, step_specs(out, s, spec, c) if c.needs_specs else None) for c in costs}
    rows = []
    for i in range(thetas.shape[0]):
        rows.append({
            "rise_time": float(sp.rise_time[i]), "settling_time": float(sp.settling_time[i]),
            "overshoot_pct": float(sp.overshoot_pct[i]),
            "steady_state_error": float(sp.steady_state_error[i]), "y_final": float(out.y_final[i]),
            **{f"J_{k}": float(v[i]) for k, v in vals.items()}, "status": int(out.status[i]),
        })  # fmt: skip
    return rows


def _tune(
    loop: Loop, s: SimulationSettings, spec: IncubatorSpec, budget: dict[str, int], name: str, tag: str = ""
) -> dict[str, dict[str, Any]]:
    """Run the PSO for every cost; per cost the realizations' results, best first."""
    lower = np.array([spec.bounds[k][0] for k in PARAMS])
    upper = np.array([spec.bounds[k][1] for k in PARAMS])
    out: dict[str, dict[str, Any]] = {}
    for cname, cparams in spec.costs:
        cost = _make_cost(cname, cparams, loop.controller)
        opt = get_optimizer(spec.optimizer, n_agents=budget["agents"], n_iter=budget["iterations"],
                            **spec.optimizer_params)  # fmt: skip
        keys = [run_key(study=name, cost=cname, realization=r, **({"variant": tag} if tag else {}))
                for r in range(budget["realizations"])]  # fmt: skip
        rngs = [np.random.default_rng(seed_of(k)) for k in keys]
        res = opt.minimize_many(_cost_fn(loop, s, cost, spec), lower, upper, rngs)
        order = np.argsort([r.best_cost for r in res], kind="stable")
        out[cost.name] = {
            "results": res,
            "keys": keys,
            "order": order,
            "best": res[int(order[0])],
            "cost": cost,
        }
    return out


def _with(
    config: Config, spec: IncubatorSpec, key: str, value: Any
) -> tuple[Loop, SimulationSettings, IncubatorSpec]:
    """The loop, settings and study options with one unstated choice changed."""
    loop = copy.deepcopy(config.loop)
    s = copy.deepcopy(config.settings)
    sp = copy.deepcopy(spec)
    if key in CHOICES:
        if value not in CHOICES[key]:
            raise ConfigError(f"must be one of {', '.join(CHOICES[key])}, got {value!r}")
        setattr(sp, key, value)
    elif key in ("initial_output", "t_final"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"must be a number, got {value!r}")
        setattr(s, key, float(value))
    else:
        setattr(loop.controller, key, value)
        loop.controller.__post_init__()  # type: ignore[attr-defined]  # every controller is a checked dataclass
    return loop, s, sp


# --------------------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------------------


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fig_runs(path: Path, loop: Loop, s: SimulationSettings, run: dict[str, Any], title: str) -> None:
    plt = _plt()
    res, best = run["results"], int(run["order"][0])
    thetas = np.array([r.best_x for r in res])
    out = simulate(loop, thetas, s, full=True)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for i in range(len(res)):
        if i != best:
            a1.plot(out.t_rec, out.y_rec[i], color="0.7", lw=0.8)
    a1.plot(out.t_rec, out.y_rec[best], color="C3", lw=1.6, label="best g_best")
    a1.axhline(out.reference, color="k", ls="--", lw=0.8, label="setpoint")
    a1.set_xlabel("t [s]"), a1.set_ylabel("temperature [degC]"), a1.legend(loc="lower right")
    a1.set_title(f"(a) responses of the {len(res)} g_best")
    for i, r in enumerate(res):
        a2.plot(np.arange(r.history.size), r.history, color="C3" if i == best else "0.7",
                lw=1.6 if i == best else 0.8)  # fmt: skip
    a2.set_yscale("log"), a2.set_xlabel("iteration"), a2.set_ylabel(run["cost"].name)
    a2.set_title("(b) convergence of the objective")
    fig.suptitle(title)
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def _fig_compare(path: Path, loop: Loop, s: SimulationSettings, rows: dict[str, np.ndarray]) -> None:
    plt = _plt()
    out = simulate(loop, np.array(list(rows.values())), s, full=True)
    assert out.v_rec is not None  # full=True records v
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6.5), constrained_layout=True)
    for i, label in enumerate(rows):
        a1.plot(out.t_rec, out.y_rec[i], lw=1.3, ls="--" if "S&B" in label else "-", label=label)
        a2.step(out.t_rec, out.v_rec[i], where="post", lw=1.0, label=label)
    a1.axhline(out.reference, color="k", ls=":", lw=0.8)
    a1.set_ylabel("temperature [degC]"), a1.legend(loc="lower right"), a1.grid(alpha=0.3)
    a2.set_ylabel("heater command"), a2.set_xlabel("t [s]"), a2.grid(alpha=0.3)
    a1.set_title("best g_best per objective (S&B Fig. 8) and S&B's Table II controller")
    save_figure(fig, path, dpi=120)
    plt.close(fig)


# --------------------------------------------------------------------------------------------------------
# the runner
# --------------------------------------------------------------------------------------------------------


@dataclass(kw_only=True, repr=False, eq=False)
class IncubatorResult(RowsResult):
    """The incubator study: every run (``results``), convergence, Tables I-II, the sensitivity rows;
    written as CSV files, the figures of S&B Figs. 6-8 and summary.json."""

    def seeds(self) -> Any:
        """cost/realization -> its seed (the hash of its coordinates)."""
        rows = self.rows.get("results", [])
        return {f"{r['cost']}/{r['realization']}": r["seed"] for r in rows if "seed" in r}

    def write(self, out_dir: str | Path) -> list[str]:
        files = super().write(out_dir)
        path = Path(out_dir) / "summary.json"
        self.summary["files"] = [*files, str(path)]
        atomic_write(path, json.dumps(self.summary, indent=2, default=str) + "\n")
        self.files = self.summary["files"]
        return self.files


def run_incubator(config: Config, out_dir: str | Path | None = None, quick: bool = False) -> IncubatorResult:
    """Run the study (see the module docstring); write it under ``out_dir`` (``out_dir/quick`` for
    ``quick``) when given."""
    spec: IncubatorSpec = config.sections.get("incubator", IncubatorSpec())
    ctrl = config.loop.controller
    if not ctrl.sampled or ctrl.type_name != "discrete_fopid":
        raise ConfigError("controller.type: the incubator study tunes a discrete_fopid controller")
    budget = {k: getattr(spec, k) for k in ("realizations", "agents", "iterations")}
    if quick:
        budget = {**budget, **spec.quick}
    outputs = Outputs()
    t0 = time.perf_counter()
    loop, s = config.loop, config.settings
    runs = _tune(loop, s, spec, budget, config.name)
    costs = [r["cost"] for r in runs.values()]
    table2 = np.array([PAPER["tableII"][k] for k in PARAMS])

    # results.csv, convergence.csv
    results, conv = [], []
    for cname, run in runs.items():
        thetas = np.array([r.best_x for r in run["results"]])
        ev = _evaluate(loop, s, thetas, costs, spec)
        for i, (r, key) in enumerate(zip(run["results"], run["keys"], strict=True)):
            results.append({"cost": cname, "realization": i, "seed": seed_of(key), "best_cost": r.best_cost,
                            **dict(zip(PARAMS, map(float, r.best_x), strict=True)), **ev[i]})  # fmt: skip
            conv += [{"cost": cname, "realization": i, "iteration": t, "best_cost": float(v)}
                     for t, v in enumerate(r.history)]  # fmt: skip
    outputs.add_text("results.csv", rows_csv(results))
    outputs.add_text("convergence.csv", rows_csv(conv))

    # Tables I and II
    best = {c: np.asarray(run["best"].best_x) for c, run in runs.items()}
    ev_best = _evaluate(loop, s, np.array([*best.values(), table2]), costs, spec)

    def table1_row(label: str, e: dict[str, Any], paper: dict[str, float]) -> dict[str, Any]:
        keys = ("rise_time", "settling_time", "overshoot_pct", "steady_state_error")
        costs_ = {k: v for k, v in e.items() if k.startswith("J_")}
        return {
            "cost": label,
            **{k: e[k] for k in keys},
            **costs_,
            **{f"paper_{k}": v for k, v in paper.items()},
        }

    tI, tII = [], []
    for (c, th), e in zip(best.items(), ev_best, strict=False):
        tI.append(table1_row(c, e, PAPER["tableI"].get(c, {})))
        tII.append({"cost": c, **dict(zip(PARAMS, map(float, th), strict=True)),
                    "best_cost": runs[c]["best"].best_cost})  # fmt: skip
    tI.append(table1_row("S&B Table II controller", ev_best[-1], PAPER["tableI"]["JRT"]))
    tII.append({"cost": "S&B Table II (J_RT)", **PAPER["tableII"]})
    outputs.add_text("tableI.csv", rows_csv(tI))
    outputs.add_text("tableII.csv", rows_csv(tII))

    # sensitivity.csv: Table I against each unstated choice (Table II controller, and re-tuned)
    sens: list[dict[str, Any]] = []
    for key, values in spec.sensitivity.items():
        for value in values:
            try:
                lp, sp, vs = _with(config, spec, key, value)
            except ConfigError as exc:
                raise ConfigError(f"incubator.sensitivity.{key}: {exc}") from None
            row0 = {"parameter": key, "value": "null" if value is None else value}
            e = _evaluate(lp, sp, table2[None, :], costs, vs)[0]
            sens.append({**row0, "controller": "S&B Table II", **e})
            if spec.retune and not quick:
                rr = _tune(lp, sp, vs, budget, config.name, tag=f"{key}={value}")
                for c, run in rr.items():
                    th = np.asarray(run["best"].best_x)
                    e = _evaluate(lp, sp, th[None, :], costs, vs)[0]
                    sens.append({**row0, "controller": f"re-tuned {c}", **dict(zip(PARAMS, map(float, th),
                                 strict=True)), **e})  # fmt: skip
    if sens:
        outputs.add_text("sensitivity.csv", rows_csv(sens))

    # figures
    for c, fname, fig in (
        ("JITSE", "fig6_jitse.png", "S&B Fig. 6: J_ITSE"),
        ("JRT", "fig7_jrt.png", "S&B Fig. 7: J_RT"),
    ):
        if c in runs:
            outputs.add_figure(fname, partial(_fig_runs, loop=loop, s=s, run=runs[c], title=fig))
    compared = {**{f"best {c}": th for c, th in best.items()}, "S&B Table II": table2}
    outputs.add_figure("fig8_compare.png", partial(_fig_compare, loop=loop, s=s, rows=compared))
    summary = {
        "study": "incubator",
        "name": config.name,
        "quick": quick,
        "budget": budget,
        "optimizer": {spec.optimizer: spec.optimizer_params},
        "spec_origin": spec.spec_origin,
        "spec_final": spec.spec_final,
        "settings": {
            "t_final": s.t_final,
            "dt": s.dt,
            "setpoint": s.amplitude,
            "initial_output": s.initial_output,
        },
        "controller_fixed": {
            k: getattr(ctrl, k) for k in ("T", "M", "wc", "u_min", "u_max", "adc_step", "decimals")
        },
        "tableI": {r["cost"]: {k: r[k] for k in ("rise_time", "settling_time", "overshoot_pct")} for r in tI},
        "tableII": {r["cost"]: {k: r[k] for k in PARAMS} for r in tII},
        "paper": PAPER,
        "wall_s": time.perf_counter() - t0,
        "files": [],
    }
    tables = {"results": results, "convergence": conv, "tableI": tI, "tableII": tII}
    if spec.sensitivity:  # only then a table of the study (a sweep may name its own derived table so)
        tables["sensitivity"] = sens
    result = IncubatorResult(summary=summary, outputs=outputs, rows=tables)
    if out_dir is not None:
        result.write(Path(out_dir) / "quick" if quick else Path(out_dir))
    return result


class IncubatorStudy(Study):
    """``study: incubator`` (single process: the whole study is a few seconds of simulation). Writes under
    ``out_dir/quick`` for ``quick``."""

    name = "incubator"
    #: not declared: ``sensitivity`` is a table of the study only with an ``incubator.sensitivity`` section
    #: (configs/incubator_sensitivity.yaml's sweep names its derived Table I rows so): checked on the first
    #: point, where the tables are known
    table_names = None
    sections = {"incubator": parse_incubator}

    def compute(
        self, config: Config, *, jobs: int, quick: bool, progress: Progress | None
    ) -> IncubatorResult:
        return run_incubator(config, None, quick=quick)

    def run(
        self, config: Config, out_dir: str | Path | None = None, jobs: int = 1, quick: bool = False,
        progress: Progress | None = None,
    ) -> IncubatorResult:  # fmt: skip
        return run_incubator(config, out_dir, quick=quick)


#: the ``incubator`` section's documentation (``fopidlab schema incubator``); keys: IncubatorSpec's fields
INCUBATOR_DOCS: dict[str, KeyDoc] = {
    "optimizer": (
        "name or {NAME: {param: value}}",
        "PSO",
        "the optimizer and its hyperparameters (S&B: PSO)",
    ),
    "agents": "population size (>= 2)",
    "iterations": "iterations per tuning (>= 1)",
    "realizations": "independent tunings per cost (>= 1)",
    "costs": ("[name or {NAME: {param: value}}, ...]", "the costs tuned for (S&B: J_ITSE and J_RT)"),
    "bounds": ("{kp, ki, kd, lam, mu: [low, high]}", "the search box, every FOPID parameter"),
    "spec_origin": (
        " | ".join(CHOICES["spec_origin"]),
        "step specs measured from y = 0 (MATLAB) or from y(0)",
    ),
    "spec_final": (
        " | ".join(CHOICES["spec_final"]),
        "the step's final value: the set-point or the last sample",
    ),
    "sensitivity": (
        "{name: [value, ...]}",
        f"one-at-a-time sweeps of {', '.join(SENSITIVE)}; `retune: false` keeps the gains",
    ),
    "retune": "re-tune at every sensitivity point (also sensitivity.retune); false: keep the tuned gains",
    "quick": ("{realizations, agents, iterations}", "the --quick budget"),
}


def _incubator_keys(section: str) -> list[SchemaKey]:
    names = [f.name for f in dataclasses.fields(IncubatorSpec) if f.name != "optimizer_params"]
    return dataclass_keys(section, IncubatorSpec, INCUBATOR_DOCS, names=names)


document_section("incubator", "Sousa & Barreto's neonatal incubator study (Tables I-II)", _incubator_keys)
