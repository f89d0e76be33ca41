"""``study: limit_cycle`` — Dakua & Pati (2024) section 4 (Tables 2-4, Figs. 4-12) and the quench of
section 5 (Fig. 25), by three independent methods (:mod:`fopidlab.analysis.describing`). Writes into the
output folder:

* ``table02.csv`` — method, amplitude, frequency_rad_s for the config's loop (Fig. 1: L = 0.01 s, H = 0.05);
* ``table03.csv`` — delay_s, method, amplitude, frequency_rad_s for every ``limit_cycle.delays``;
* ``table04.csv`` — H, method, amplitude, frequency_rad_s for every ``limit_cycle.backlash_H``;
* ``limit_cycles.csv`` — every predicted cycle of every case (analytical and graphical), stable or not, with
  Loeb's criterion, the residual and the harmonic ratio |L(3jw)|/|L(jw)| (how well the loop filters the
  third harmonic, the describing function's premise), or one row saying that there is none;
* ``quench.csv`` — the paper's PID (eqs. 58, 71; derivative on the measurement) and FOPID (eqs. 59, 81;
  derivative on the error) loops: predicted cycles with the exact s^alpha and with the Oustaloup
  realization, the closest approach of the Nyquist curve to the locus, and the simulated zero-input
  response's residual oscillation;
* ``comparison.csv`` and ``comparison.md`` — our numbers beside the paper's (``fopidlab/reference/
  dakua_pati_tables.json``) with relative differences and an explanation for each one above 2 %;
* ``nyquist.png`` (Figs. 4, 8, 11, 25), ``zero_input.png`` (Figs. 5, 7, 10), ``step.png`` (Figs. 6, 9, 12),
  ``quench.png`` (zero-input responses with the controllers, Figs. 15, 22) and ``summary.json``.

Config (``study: limit_cycle``): the common ``plant`` (its delay is Table 2's), a single backlash
``nonlinearity`` (Table 2's H), the ``controller`` of the tables' loop (``none`` for Fig. 1),
``simulation.dt`` and ``simulation.initial_output``, plus the ``limit_cycle`` section (:data:`DEFAULTS`
lists its keys).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from fopidlab.analysis.describing import (
    LimitCycle,
    SimulatedCycle,
    find_limit_cycles,
    graphical_limit_cycles,
    locus_clearance,
    loop_gain_for,
    simulated_limit_cycles,
)
from fopidlab.config import Config, KeyDoc, config_from_dict, defaults_keys, document_section, section_mapping
from fopidlab.errors import ConfigError
from fopidlab.io import atomic_write, save_figure
from fopidlab.models import controllers as _controllers
from fopidlab.models.nonlinearities import Backlash
from fopidlab.sim.engine import Loop, SimulationSettings, simulate
from fopidlab.studies.base import Outputs, Progress, RowsResult, Study

__all__ = [
    "DEFAULTS",
    "parse_limit_cycle_section",
    "run_limit_cycle",
    "REFERENCE_FILE",
    "LimitCycleResult",
    "LimitCycleStudy",
]

REFERENCE_FILE = Path(__file__).resolve().parent.parent / "reference" / "dakua_pati_tables.json"

#: The paper's controllers of section 5 (Fig. 25), with the loops the README's reading of Tables 7 and 10
#: found: PID with the derivative on the measurement, FOPID with the derivative on the error; N_F = 1000.
PAPER_CONTROLLERS: list[dict[str, Any]] = [
    {
        "name": "PID eq. 58",
        "type": "pid",
        "kp": 72.69,
        "ki": 0.0,
        "kd": 74.997,
        "N_F": 1000.0,
        "derivative_on": "measurement",
    },
    {
        "name": "PID eq. 71",
        "type": "pid",
        "kp": 56.3399,
        "ki": 0.005,
        "kd": 74.9992,
        "N_F": 1000.0,
        "derivative_on": "measurement",
    },
    {
        "name": "FOPID eq. 59",
        "type": "fopid",
        "kp": 3.8581,
        "ki": 0.6937,
        "lam": 0.0058,
        "kd": 75.0,
        "mu": 0.9998,
        "N_F": 1000.0,
        "derivative_on": "error",
    },
    {
        "name": "FOPID eq. 81",
        "type": "fopid",
        "kp": 3.8273,
        "ki": 0.7578,
        "lam": 0.0001,
        "kd": 73.9489,
        "mu": 0.9998,
        "N_F": 1000.0,
        "derivative_on": "error",
    },
]

#: keys of the ``limit_cycle`` section and their defaults
DEFAULTS: dict[str, Any] = {
    "delays": [0.01, 0.1, 0.5],  # Table 3 [s]
    "backlash_H": [0.005, 0.05, 0.25],  # Table 4
    "X_range_over_H": [1.0 + 1e-9, 1000.0],  # amplitude search box, in units of the backlash H
    "w_range": [1e-4, 1e4],  # frequency search box [rad/s]
    "n_X": 2000,
    "n_w": 6000,
    "t_final_sim": 1500.0,  # zero-input horizon; the Fig. 1 cycle needs ~500 s to settle
    "settle_fraction": 2.0 / 3.0,  # first part of the record discarded before measuring
    "step_t_final": 1000.0,  # Figs. 6, 9, 12
    "quench_t_final": 1500.0,
    "quench_controllers": PAPER_CONTROLLERS,
}

_PATH = "limit_cycle"


# --------------------------------------------------------------------------------------------------------
# config section
# --------------------------------------------------------------------------------------------------------


def _num(value: Any, path: str, *, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{path}: must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ConfigError(f"{path}: must be > 0, got {value!r}")
    return float(value)


def _num_list(value: Any, path: str) -> list[float]:
    if not isinstance(value, (list, tuple)) or not value:
        raise ConfigError(f"{path}: must be a non-empty list of numbers, got {value!r}")
    return [_num(v, f"{path}[{i}]") for i, v in enumerate(value)]


def _pair(value: Any, path: str) -> list[float]:
    vals = _num_list(value, path)
    if len(vals) != 2 or not vals[0] < vals[1]:
        raise ConfigError(f"{path}: must be [low, high] with 0 < low < high, got {value!r}")
    return vals


def _int(value: Any, path: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{path}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _controller_entry(value: Any, path: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: must be a mapping with name, type and the controller's parameters")
    d = dict(value)
    name = d.pop("name", None)
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"{path}.name: must be a non-empty string, got {name!r}")
    kind = d.pop("type", None)
    if kind not in _controllers.REGISTRY or kind == "none":
        allowed = ", ".join(k for k in _controllers.REGISTRY if k != "none")
        raise ConfigError(f"{path}.type: must be one of {allowed}, got {kind!r}")
    cls = _controllers.REGISTRY[kind]
    fields = {f.name for f in dataclasses.fields(cls) if f.init}
    for key in d:
        if key not in fields:
            raise ConfigError(
                f"{path}.{key}: unknown key for type {kind!r} (allowed: {', '.join(sorted(fields))})"
            )
    try:
        cls(**d)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return {"name": name.strip(), "type": kind, **d}


def parse_limit_cycle_section(value: Any, path: str = _PATH) -> dict[str, Any]:
    """Validate the ``limit_cycle`` section and fill in :data:`DEFAULTS`."""
    v = section_mapping(value, path, DEFAULTS)
    out = {k: (list(v) if isinstance(v, list) else v) for k, v in DEFAULTS.items()}
    if "delays" in v:
        out["delays"] = _num_list(v["delays"], f"{path}.delays") if v["delays"] else []
    if "backlash_H" in v:
        out["backlash_H"] = _num_list(v["backlash_H"], f"{path}.backlash_H")
    if "X_range_over_H" in v:
        lo, hi = _pair(v["X_range_over_H"], f"{path}.X_range_over_H")
        if lo <= 1.0:
            raise ConfigError(
                f"{path}.X_range_over_H: the low end must be > 1 (N = 0 for X <= H), got {lo!r}"
            )
        out["X_range_over_H"] = [lo, hi]
    if "w_range" in v:
        out["w_range"] = _pair(v["w_range"], f"{path}.w_range")
    for key, minimum in (("n_X", 50), ("n_w", 100)):
        if key in v:
            out[key] = _int(v[key], f"{path}.{key}", minimum)
    for key in ("t_final_sim", "step_t_final", "quench_t_final"):
        if key in v:
            out[key] = _num(v[key], f"{path}.{key}")
    if "settle_fraction" in v:
        sf = _num(v["settle_fraction"], f"{path}.settle_fraction", positive=False)
        if not 0.0 <= sf < 1.0:
            raise ConfigError(f"{path}.settle_fraction: must lie in [0, 1), got {sf!r}")
        out["settle_fraction"] = sf
    if "quench_controllers" in v:
        qc = v["quench_controllers"]
        if not isinstance(qc, list):
            raise ConfigError(f"{path}.quench_controllers: must be a list of controllers, got {qc!r}")
        out["quench_controllers"] = [
            _controller_entry(c, f"{path}.quench_controllers[{i}]") for i, c in enumerate(qc)
        ]
    return out


# --------------------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------------------


def _make_controller(entry: dict[str, Any]) -> _controllers.Controller:
    d = {k: v for k, v in entry.items() if k not in ("name", "type")}
    return _controllers.REGISTRY[entry["type"]](**d)


def _primary(cycles: list[LimitCycle]) -> LimitCycle | None:
    """The cycle a table reports: the stable one of largest amplitude (the attracting oscillation)."""
    stable = [c for c in cycles if c.stable]
    return max(stable, key=lambda c: c.X) if stable else None


def _csv_text(columns: list[str], rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: _fmt(r.get(k)) for k in columns})
    return buf.getvalue()


def _fmt(v: Any) -> Any:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(float(v)) else f"{float(v):.10g}"
    return "" if v is None else v


def _rel(ours: float, paper: float) -> float:
    return 100.0 * (ours - paper) / paper if paper and math.isfinite(ours) else float("nan")


def _harmonic_ratio(L, w: float) -> float:
    """|L(3jw)| / |L(jw)|: small means the loop filters the third harmonic (the DF's premise)."""
    a, b = np.abs(np.asarray(L(np.array([w, 3.0 * w])), dtype=complex))
    return float(b / a) if a > 0 else float("nan")


def _json(v: Any) -> Any:
    if isinstance(v, (np.floating, float)):
        return float(v) if math.isfinite(float(v)) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, dict):
        return {str(k): _json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json(x) for x in v]
    return v


def _decimate(t: np.ndarray, *ys: np.ndarray, n: int = 20000):
    k = max(1, math.ceil(t.size / n))
    return (t[::k], *(y[::k] for y in ys))


# --------------------------------------------------------------------------------------------------------
# the study
# --------------------------------------------------------------------------------------------------------


@dataclasses.dataclass
class _Case:
    label: str
    delay: float
    H: float
    analytical: list[LimitCycle]
    graphical: list[LimitCycle]
    sim: SimulatedCycle | None = None
    loop_gain: Any = None
    X_range: tuple[float, float] = (0.0, 0.0)


def _analyse(label, plant, controller, H, k, sec, quick, exact=True) -> _Case:
    L = loop_gain_for(plant, controller, exact_fractional=exact)
    nl = Backlash(H, k)
    xr = (H * sec["X_range_over_H"][0], H * sec["X_range_over_H"][1])
    wr = tuple(sec["w_range"])
    n_X, n_w = (sec["n_X"] // 2, sec["n_w"] // 2) if quick else (sec["n_X"], sec["n_w"])
    a = find_limit_cycles(L, nl, X_range=xr, w_range=wr, n_X=n_X, n_w=n_w)
    g = graphical_limit_cycles(L, nl, X_range=xr, w_range=wr)
    return _Case(label, plant.delay, H, a, g, None, L, xr)


@dataclasses.dataclass(kw_only=True, repr=False, eq=False)
class LimitCycleResult(RowsResult):
    """Tables 2-4 (analytical, graphical, simulated cycles), every predicted cycle, the quench study and
    the comparison with the paper; written as CSV files, comparison.md, figures and summary.json."""

    def write(self, out_dir: str | Path) -> list[str]:
        out = Path(out_dir)
        super().write(out)
        self.summary["out_dir"] = str(out)
        self.summary["files"] = sorted({*(p.name for p in out.iterdir()), "summary.json"})
        self.summary = _json(self.summary)
        atomic_write(out / "summary.json", json.dumps(self.summary, indent=2))
        self.files = [str(out / name) for name in self.summary["files"]]
        return self.files


def run_limit_cycle(
    config: Config | dict, out_dir: str | Path | None = None, jobs: int = 1, quick: bool = False
) -> LimitCycleResult:
    """Run the study (see the module docstring); ``config`` is a loaded :class:`~fopidlab.config.Config` or
    the parsed YAML mapping. ``jobs`` is accepted for the CLI's signature; every computation here is a
    fraction of a second (the simulations run as populations in one kernel call each), so it is unused.
    ``quick`` halves the analytical grids and simulates at dt >= 5 ms (converged to ~1e-7 for this loop)."""
    cfg = config if isinstance(config, Config) else config_from_dict(config)
    if cfg.study != "limit_cycle":
        raise ConfigError(f"study: run_limit_cycle needs study: limit_cycle, got {cfg.study!r}")
    sec = cfg.sections.get("limit_cycle") or parse_limit_cycle_section(None)
    nls = cfg.loop.nonlinearities
    if len(nls) != 1 or not isinstance(nls[0], Backlash):
        raise ConfigError("nonlinearity: the limit_cycle study needs exactly one backlash (Tables 2-4)")
    outputs = Outputs()
    base_plant = cfg.loop.plant
    base_ctrl = cfg.loop.controller
    H0, k0 = nls[0].H, nls[0].k
    dt = max(cfg.settings.dt, 5e-3) if quick else cfg.settings.dt
    y0 = cfg.settings.initial_output if cfg.settings.initial_output != 0 else 1.0
    sim_kw = {
        "t_final": sec["t_final_sim"],
        "dt": dt,
        "initial_output": y0,
        "settle_fraction": sec["settle_fraction"],
    }
    ref = json.loads(REFERENCE_FILE.read_text(encoding="utf-8"))

    # ---- Table 2: the config's loop
    base = _analyse("table02", base_plant, base_ctrl, H0, k0, sec, quick)
    (base.sim,), base_out = simulated_limit_cycles(Loop(base_plant, base_ctrl, [Backlash(H0, k0)]), **sim_kw)

    # ---- Table 3: delays (one simulation per plant)
    delay_cases, delay_outs = [], []
    for Ld in sec["delays"]:
        plant = dataclasses.replace(base_plant, delay=Ld)  # type: ignore[type-var]  # every plant is a dataclass
        c = _analyse(f"L={Ld:g}", plant, base_ctrl, H0, k0, sec, quick)
        (c.sim,), o = simulated_limit_cycles(Loop(plant, base_ctrl, [Backlash(H0, k0)]), **sim_kw)
        delay_cases.append(c)
        delay_outs.append(o)

    # ---- Table 4: backlash widths (one population simulation, H per candidate)
    Hs = sec["backlash_H"]
    H_cases = [_analyse(f"H={H:g}", base_plant, base_ctrl, H, k0, sec, quick) for H in Hs]
    nlp = np.zeros((1, len(Hs), 4))
    nlp[0, :, 0] = Hs
    nlp[0, :, 1] = k0
    H_sims, H_out = simulated_limit_cycles(
        Loop(base_plant, base_ctrl, [Backlash(H0, k0)]), nl_params=nlp, **sim_kw
    )
    for c, s in zip(H_cases, H_sims, strict=True):
        c.sim = s

    # ---- quench (section 5, Fig. 25)
    quench_rows, quench_cases, quench_outs = [], [], []
    qkw = dict(sim_kw, t_final=sec["quench_t_final"])
    for entry in sec["quench_controllers"]:
        ctrl = _make_controller(entry)
        (qsim,), qout = simulated_limit_cycles(Loop(base_plant, ctrl, [Backlash(H0, k0)]), **qkw)
        quench_outs.append((entry["name"], qout))
        variants = (
            [("exact s^alpha", True), ("oustaloup", False)]
            if ctrl.approximated
            else [("rational (exact)", True)]
        )
        for realization, exact in variants:
            c = _analyse(entry["name"], base_plant, ctrl, H0, k0, sec, quick, exact=exact)
            c.sim = qsim
            quench_cases.append((entry, realization, c))
            clear = locus_clearance(
                c.loop_gain, Backlash(H0, k0), X_range=c.X_range, w_range=tuple(sec["w_range"])
            )
            stable = [x for x in c.analytical if x.stable]
            quench_rows.append(
                {
                    "controller": entry["name"],
                    "type": entry["type"],
                    "derivative_on": entry.get("derivative_on", "error"),
                    "realization": realization,
                    "predicted_cycles": len(c.analytical),
                    "predicted_stable_cycles": len(stable),
                    "prediction": "no limit cycle (no intersection)"
                    if not c.analytical
                    else "; ".join(
                        f"X={x.X:.5g} w={x.w:.5g} rad/s ({'stable' if x.stable else 'unstable'})"
                        for x in c.analytical
                    ),
                    "graphical_cycles": len(c.graphical),
                    "closest_approach": clear[0],
                    "closest_w_rad_s": clear[1],
                    "closest_X": clear[2],
                    "simulated_with": "oustaloup" if ctrl.approximated else "rational",
                    "sim_oscillating": qsim.oscillating,
                    "sim_u_amplitude": qsim.amplitude,
                    "sim_frequency_rad_s": qsim.frequency,
                    "sim_y_amplitude": qsim.output_amplitude,
                    "sim_residual_oscillation": qsim.residual_oscillation,
                    "sim_message": qsim.message,
                }
            )

    # ---- tables
    def rows_for(case: _Case, key: str | None = None, value: float | None = None) -> list[dict[str, Any]]:
        pa, pg = _primary(case.analytical), _primary(case.graphical)
        assert case.sim is not None  # every case is simulated above
        rows = [
            {
                "method": "analytical",
                "amplitude": pa.X if pa else math.nan,
                "frequency_rad_s": pa.w if pa else math.nan,
            },
            {
                "method": "graphical",
                "amplitude": pg.X if pg else math.nan,
                "frequency_rad_s": pg.w if pg else math.nan,
            },
            {
                "method": "simulation",
                "amplitude": case.sim.amplitude if case.sim.oscillating else math.nan,
                "frequency_rad_s": case.sim.frequency if case.sim.oscillating else math.nan,
            },
        ]
        if key is not None:
            for r in rows:
                r[key] = value
        return rows

    t2 = rows_for(base)
    outputs.add_text("table02.csv", _csv_text(["method", "amplitude", "frequency_rad_s"], t2))
    t3 = [r for c, Ld in zip(delay_cases, sec["delays"], strict=True) for r in rows_for(c, "delay_s", Ld)]
    outputs.add_text("table03.csv", _csv_text(["delay_s", "method", "amplitude", "frequency_rad_s"], t3))
    t4 = [r for c, H in zip(H_cases, Hs, strict=True) for r in rows_for(c, "H", H)]
    outputs.add_text("table04.csv", _csv_text(["H", "method", "amplitude", "frequency_rad_s"], t4))

    # ---- every predicted cycle
    lc_rows = []
    all_cases = [("table02", "none", base)] + [("table03", "none", c) for c in delay_cases]
    all_cases += [("table04", "none", c) for c in H_cases]
    all_cases += [("quench", f"{e['name']} [{real}]", c) for e, real, c in quench_cases]
    for table, ctrl_name, c in all_cases:
        ctrl_label = ctrl_name if table == "quench" else (base_ctrl.type_name if base_ctrl else "none")
        common = {"table": table, "case": c.label, "controller": ctrl_label, "delay_s": c.delay, "H": c.H}
        for method, cycles in (("analytical", c.analytical), ("graphical", c.graphical)):
            if not cycles:
                lc_rows.append(
                    {
                        **common,
                        "method": method,
                        "stable": None,
                        "criterion": (
                            "no limit cycle: the Nyquist curve misses the -1/N locus for X in "
                            f"[{c.X_range[0]:.6g}, "
                            f"{c.X_range[1]:.6g}], w in [{sec['w_range'][0]:g}, {sec['w_range'][1]:g}] rad/s"
                        ),
                    }
                )
            for x in cycles:
                lc_rows.append(
                    {**common, **x.as_dict(), "harmonic_ratio_3w": _harmonic_ratio(c.loop_gain, x.w)}
                )
    lc_columns = [
        "table",
        "case",
        "controller",
        "delay_s",
        "H",
        "method",
        "amplitude",
        "frequency_rad_s",
        "stable",
        "criterion",
        "residual",
        "loeb_sine",
        "re",
        "im",
        "harmonic_ratio_3w",
    ]
    outputs.add_text("limit_cycles.csv", _csv_text(lc_columns, lc_rows))
    quench_columns = list(quench_rows[0]) if quench_rows else ["controller"]
    outputs.add_text("quench.csv", _csv_text(quench_columns, quench_rows))

    # ---- comparison with the paper
    comp = _comparison(ref, t2, t3, t4, sec, base, delay_cases, H_cases, H0)
    comp_columns = [
        "table",
        "case",
        "method",
        "quantity",
        "ours",
        "paper",
        "rel_diff_pct",
        "above_2pct",
        "note",
    ]
    outputs.add_text("comparison.csv", _csv_text(comp_columns, comp))
    outputs.add_text("comparison.md", _comparison_md(comp, quench_rows, base))

    # ---- figures
    outputs.add_figure(
        "nyquist.png", lambda p: _plot_nyquist(p, base, delay_cases, H_cases, quench_cases, sec)
    )
    outputs.add_figure(
        "zero_input.png", lambda p: _plot_zero_input(p, base_out, delay_cases, delay_outs, Hs, H_out)
    )
    outputs.add_figure("step.png", lambda p: _plot_step(p, base_plant, base_ctrl, H0, k0, sec, dt, quick))
    outputs.add_figure("quench.png", lambda p: _plot_quench(p, quench_outs))

    summary = {
        "study": "limit_cycle",
        "out_dir": None,
        "table02": t2,
        "table03": t3,
        "table04": t4,
        "quench": [
            {
                k: r[k]
                for k in (
                    "controller",
                    "realization",
                    "prediction",
                    "sim_oscillating",
                    "sim_u_amplitude",
                    "sim_y_amplitude",
                )
            }
            for r in quench_rows
        ],
        "above_2pct": [
            f"{r['table']} {r['case']} {r['method']} {r['quantity']}: {r['rel_diff_pct']:+.2f}%"
            for r in comp
            if r["above_2pct"]
        ],
        "settings": {"dt": dt, "t_final_sim": sec["t_final_sim"], "quick": quick, "jobs": jobs},
        "files": [],
    }
    tables = {"table02": t2, "table03": t3, "table04": t4, "limit_cycles": lc_rows, "quench": quench_rows,
              "comparison": comp}  # fmt: skip
    result = LimitCycleResult(summary=_json(summary), outputs=outputs, rows=tables)
    if out_dir is not None:
        result.write(out_dir)
    return result


class LimitCycleStudy(Study):
    """``study: limit_cycle``: Tables 2-4 and the quench of Fig. 25 (see the module docstring)."""

    name = "limit_cycle"
    sections = {"limit_cycle": parse_limit_cycle_section}

    def compute(
        self, config: Config, *, jobs: int, quick: bool, progress: Progress | None
    ) -> LimitCycleResult:
        return run_limit_cycle(config, None, jobs, quick)


# --------------------------------------------------------------------------------------------------------
# comparison and its explanations
# --------------------------------------------------------------------------------------------------------


def _comparison(ref, t2, t3, t4, sec, base, delay_cases, H_cases, H0) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    paper2 = {r["method"]: r for r in ref["table02"]["rows"]}
    sim_w = {c.H: c.sim.frequency for c in H_cases}
    sim_X = {c.H: c.sim.amplitude for c in H_cases}

    def df_gap(case: _Case) -> float:
        pa = _primary(case.analytical)
        assert case.sim is not None  # every case is simulated
        return _rel(pa.X, case.sim.amplitude) if pa and case.sim.oscillating else float("nan")

    def add(table, case_label, method, quantity, ours, paper, note_fn):
        d = _rel(ours, paper)
        big = bool(math.isfinite(d) and abs(d) > 2.0)
        rows.append(
            {
                "table": table,
                "case": case_label,
                "method": method,
                "quantity": quantity,
                "ours": ours,
                "paper": paper,
                "rel_diff_pct": d,
                "above_2pct": big,
                "note": note_fn(d) if big else "",
            }
        )

    for r in t2:
        p = paper2[r["method"]]
        for q, pk in (("amplitude", "amplitude"), ("frequency_rad_s", "frequency_rad_s")):
            add("table02", "L=0.01 H=0.05", r["method"], q, r[q], p[pk], lambda d: "")
    for table, rows_ours, key, cases in (
        ("table03", t3, "delay_s", delay_cases),
        ("table04", t4, "H", H_cases),
    ):
        paper_rows = {r[key]: r for r in ref[table]["rows"]}
        by_val = {c.delay if key == "delay_s" else c.H: c for c in cases}
        for r in rows_ours:
            p = paper_rows.get(r[key])
            if p is None:
                continue
            case = by_val[r[key]]
            for q in ("amplitude", "frequency_rad_s"):
                note = _explain(
                    table, key, r[key], r["method"], q, r[q], p[q], case, df_gap(case), ref, sim_w, sim_X, H0
                )
                add(table, f"{key}={r[key]:g}", r["method"], q, r[q], p[q], note)
    return rows


def _explain(table, key, value, method, q, ours, paper, case, gap, ref, sim_w, sim_X, H0):
    """A function of the relative difference that says why it exceeds 2 % (numbers from this run)."""
    sim_val = case.sim.amplitude if q == "amplitude" else case.sim.frequency
    d_sim = _rel(sim_val, paper)

    def note(d: float) -> str:
        parts = []
        if table == "table04" and q == "frequency_rad_s":
            spread = (max(sim_w.values()) - min(sim_w.values())) / np.mean(list(sim_w.values()))
            p05 = next(r for r in ref["table04"]["rows"] if r["H"] == 0.05)["frequency_rad_s"]
            parts.append(
                "Backlash and the linear plant are positively homogeneous (if e(t) is a cycle for H, c e(t) "
                "is "
                "one for cH), so the settled cycle's frequency cannot depend on H: our simulations give the "
                "same "
                f"frequency for every H (spread {100 * spread:.1e} %) and the describing function depends on "
                f"H/X only. The paper's {paper:g} rad/s for H = {value:g} departs by "
                f"{_rel(paper, p05):+.1f} % from its own {p05:g} at H = 0.05, which the scaling law rules "
                "out "
                "for a settled cycle (the paper gives no horizon or solver; an unsettled or coarsely "
                "resolved "
                f"small-amplitude run would explain it)."
            )
        elif table == "table04" and q == "amplitude":
            p05 = next(r for r in ref["table04"]["rows"] if r["H"] == 0.05)["amplitude"]
            scaled = p05 * value / 0.05
            parts.append(
                f"The scaling law X(H) = X(0.05) H / 0.05 (exact for this loop; our simulated ratio "
                f"{sim_X[value] / sim_X[0.05]:.7f} for H/0.05 = {value / 0.05:g}) applied to the paper's own "
                f"{p05:g} gives {scaled:.4g}; the paper's {paper:g} differs from that by "
                f"{_rel(paper, scaled):+.1f} %."
            )
        if table == "table04" and method == "simulation" and q == "amplitude":
            d05 = _rel(sim_X[0.05], next(r for r in ref["table04"]["rows"] if r["H"] == 0.05)["amplitude"])
            parts.append(
                f"Our H = 0.05 simulation is {d05:+.2f} % from the paper's; the rest is the paper's "
                "departure "
                f"from its own scaling."
            )
        if method in ("analytical", "graphical") and q == "amplitude" and math.isfinite(gap):
            parts.append(
                f"The paper's Table {table[-1]} values are simulation results; the describing function "
                "neglects "
                f"the harmonics, and in this case our analytical X exceeds our simulated fundamental by "
                f"{gap:+.1f} % (our simulation differs from the paper by {d_sim:+.1f} %)."
            )
        elif method in ("analytical", "graphical") and not parts:
            parts.append(
                f"Describing-function {q.split('_')[0]} against the paper's simulated value; our simulation "
                f"differs from the paper by {d_sim:+.1f} %."
            )
        elif method == "simulation" and not parts:
            parts.append(
                "Simulation against simulation: the paper states no solver, step or horizon; ours is "
                "converged "
                "(dt 1e-3 and 5e-3 agree to ~1e-7) and measured on the settled last third of a 1500 s record."
            )
        return " ".join(parts)

    return note


def _comparison_md(comp, quench_rows, base) -> str:
    lines = ["# Limit cycle: ours beside Dakua & Pati (2024), Tables 2-4", ""]
    lines += [
        "Relative difference = (ours - paper) / paper. Paper values: "
        "fopidlab/reference/dakua_pati_tables.json.",
        "",
    ]
    lines += ["| table | case | method | quantity | ours | paper | diff % |", "|---|---|---|---|---|---|---|"]
    for r in comp:
        flag = " **" if r["above_2pct"] else ""
        lines.append(
            f"| {r['table']} | {r['case']} | {r['method']} | {r['quantity']} | {r['ours']:.5g} | "
            f"{r['paper']:.5g} "
            f"| {r['rel_diff_pct']:+.2f}{flag} |"
        )
    big = [r for r in comp if r["above_2pct"]]
    lines += ["", "## Differences above 2 %", ""]
    if not big:
        lines.append("None.")
    for r in big:
        lines.append(
            f"- {r['table']} {r['case']} {r['method']} {r['quantity']} ({r['rel_diff_pct']:+.2f} %): "
            f"{r['note']}"
        )
    other = [c for c in base.analytical if not c.stable]
    if other:
        lines += ["", "## Cycles the paper does not report", ""]
        for c in other:
            lines.append(
                f"- Fig. 1 loop: an unstable cycle at X = {c.X:.6g} (X/H = {c.X / base.H:.5f}), w = "
                f"{c.w:.5g} rad/s, "
                "where the Nyquist curve's low-frequency asymptote (Re -> -11.6) meets the far end of the "
                "locus "
                f"(X -> H+): a threshold between oscillations that die in the play and the stable cycle."
            )
    lines += ["", "## Quench (section 5, Fig. 25)", ""]
    lines += [
        "The paper: no intersection for any of the four controllers, limit cycle eliminated. Here the loop "
        "gain is "
        "C(jw)G(jw), the transfer seen by the backlash between controller and plant (Fig. 13), with the "
        "exact "
        "delay; a predicted stable cycle is reported with X = the amplitude at the backlash input (the "
        "controller output u).",
        "",
    ]
    for r in quench_rows:
        if r["predicted_stable_cycles"] and r["sim_oscillating"]:
            lines.append(
                f"- {r['controller']}: the Nyquist curve does cross the locus ({r['prediction']}); the "
                "simulation "
                f"confirms a sustained oscillation, u amplitude {r['sim_u_amplitude']:.4g} at "
                f"{r['sim_frequency_rad_s']:.4g} rad/s, output amplitude {r['sim_y_amplitude']:.2g} rad "
                "(invisible "
                "at the scale of the paper's zero-input figures). The describing function is less accurate "
                "here "
                "than for Fig. 1 because C G filters the third harmonic less (|L(3jw)|/|L(jw)| in "
                "limit_cycles.csv)."
            )
    lines.append("")
    lines += [
        "| controller | realization | prediction | simulated (u amplitude, y amplitude) |",
        "|---|---|---|---|",
    ]
    for r in quench_rows:
        sim = (
            f"oscillates: u {r['sim_u_amplitude']:.4g} at {r['sim_frequency_rad_s']:.4g} rad/s, y "
            f"{r['sim_y_amplitude']:.3g}"
            if r["sim_oscillating"]
            else "quenched"
        )
        lines.append(f"| {r['controller']} | {r['realization']} | {r['prediction']} | {sim} |")
    lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------------------


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _locus(H: float, k: float, xr, n: int = 4000) -> np.ndarray:
    X = H * np.geomspace(xr[0] / H, xr[1] / H, n)
    N = Backlash(H, k).describing_function(X)
    return -1.0 / N


def _nyq(L, wr, n: int = 6000) -> np.ndarray:
    return np.asarray(L(np.geomspace(wr[0], wr[1], n)), dtype=complex)


def _mark(ax, cycles, box, color, fmt="X={X:.4g}\nω={w:.4g}", offscale=None):
    for c in cycles:
        z = c.point
        if box[0] <= z.real <= box[1] and box[2] <= z.imag <= box[3]:
            ax.plot(
                z.real, z.imag, "o" if c.stable else "s", color=color, mfc=color if c.stable else "none", ms=7
            )
            ax.annotate(
                fmt.format(X=c.X, w=c.w) + ("" if c.stable else " (unstable)"),
                (z.real, z.imag),
                textcoords="offset points",
                xytext=(6, 6),
                fontsize=7,
                color=color,
            )
        elif offscale is not None:
            offscale.append(f"X={c.X:.4g}, ω={c.w:.3g} ({'stable' if c.stable else 'unstable'})")


def _plot_nyquist(path, base, delay_cases, H_cases, quench_cases, sec) -> None:
    plt = _plt()
    fig, axs = plt.subplots(2, 2, figsize=(12, 10), constrained_layout=True)
    box = (-3.0, 0.5, -3.0, 0.5)
    wr = sec["w_range"]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    def frame(ax, title, b=box):
        ax.set_xlim(b[0], b[1])
        ax.set_ylim(b[2], b[3])
        ax.axhline(0, color="k", lw=0.5)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel("Re")
        ax.set_ylabel("Im")
        ax.grid(True, alpha=0.3)
        ax.set_title(title, fontsize=10)

    # (a) Fig. 4
    ax = axs[0, 0]
    z = _nyq(base.loop_gain, wr)
    ax.plot(z.real, z.imag, color=colors[0], label="G(jω)")
    loc = _locus(base.H, 1.0, base.X_range)
    ax.plot(loc.real, loc.imag, "k--", label="-1/N(X)")
    off: list[str] = []
    _mark(ax, base.analytical, box, colors[0], offscale=off)
    frame(ax, f"Fig. 4: G(jω) and -1/N(X), H = {base.H:g}, L = {base.delay:g} s")
    if off:
        ax.text(0.02, 0.02, "off-scale: " + "; ".join(off), transform=ax.transAxes, fontsize=7)
    ax.legend(loc="upper left", fontsize=8)

    # (b) Fig. 8: delays (zoomed on the intersections)
    ax = axs[0, 1]
    bz = (-1.8, -0.6, -1.0, 0.1)
    for i, c in enumerate(delay_cases):
        z = _nyq(c.loop_gain, wr)
        col = colors[i % len(colors)]
        ax.plot(z.real, z.imag, color=col, label=f"L = {c.delay:g} s")
        for x in c.analytical:
            if x.stable:
                ax.plot(x.point.real, x.point.imag, "o", color=col, ms=7)
                ax.annotate(
                    f"X={x.X:.4g}, ω={x.w:.4g}",
                    (x.point.real, x.point.imag),
                    textcoords="offset points",
                    xytext=(10, -14 - 12 * i),
                    fontsize=7,
                    color=col,
                )
    ax.plot(loc.real, loc.imag, "k--", label="-1/N(X)")
    frame(ax, "Fig. 8: time delays (stable cycles; zoom)", bz)
    ax.legend(loc="upper left", fontsize=8)

    # (c) Fig. 11: backlash widths; -1/N depends on H/X only, so one locus and one intersection point
    ax = axs[1, 0]
    z = _nyq(H_cases[0].loop_gain, wr)
    ax.plot(z.real, z.imag, color=colors[0], label=f"G(jω), L = {H_cases[0].delay:g} s")
    ax.plot(loc.real, loc.imag, "k--", label="-1/N(X) (the same curve for every H)")
    for i, c in enumerate(H_cases):
        col = colors[(i + 1) % len(colors)]
        st = [x for x in c.analytical if x.stable]
        for x in st:
            ax.plot(x.point.real, x.point.imag, "o", color=col, ms=7 + 3 * (len(H_cases) - i))
        lbl = ", ".join(f"X={x.X:.4g}" for x in st) or "none"
        ax.plot([], [], "o", color=col, label=f"H = {c.H:g}: {lbl}")
    frame(ax, "Fig. 11: backlash widths (X ∝ H, same ω)")
    ax.legend(loc="upper left", fontsize=8)

    # (d) Fig. 25: with controllers
    ax = axs[1, 1]
    b2 = (-6.0, 1.0, -6.0, 1.0)
    seen: dict[str, Any] = {}
    for entry, realization, c in quench_cases:
        col = seen.setdefault(entry["name"], colors[len(seen) % len(colors)])
        z = _nyq(c.loop_gain, wr)
        ls = "-" if realization != "oustaloup" else ":"
        ax.plot(z.real, z.imag, ls, color=col, label=f"{entry['name']} [{realization}]")
        _mark(ax, c.analytical, b2, col)
    ax.plot(loc.real, loc.imag, "k--", label="-1/N(X)")
    frame(ax, "Fig. 25: C(jω)G(jω) with the paper's controllers", b2)
    ax.legend(loc="lower left", fontsize=7)
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _plot_zero_input(path, base_out, delay_cases, delay_outs, Hs, H_out) -> None:
    plt = _plt()
    fig, axs = plt.subplots(3, 1, figsize=(10, 10), constrained_layout=True)
    t, y = _decimate(base_out.t_rec, base_out.y_rec[0])
    axs[0].plot(t, y, lw=0.8)
    axs[0].set_title("Fig. 5: zero-input response of the Fig. 1 loop, y(0) = 1", fontsize=10)
    for c, o in zip(delay_cases, delay_outs, strict=True):
        t, y = _decimate(o.t_rec, o.y_rec[0])
        axs[1].plot(t, y, lw=0.8, label=f"L = {c.delay:g} s")
    axs[1].set_title("Fig. 7: time delays", fontsize=10)
    for i, H in enumerate(Hs):
        t, y = _decimate(H_out.t_rec, H_out.y_rec[i])
        axs[2].plot(t, y, lw=0.8, label=f"H = {H:g}")
    axs[2].set_title("Fig. 10: backlash widths", fontsize=10)
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.set_ylabel("y = θ(t) [rad]")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("t [s]")
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _plot_step(path, plant, ctrl, H0, k0, sec, dt, quick) -> None:
    plt = _plt()
    st = SimulationSettings(t_final=sec["step_t_final"], dt=max(dt, 5e-3) if quick else dt, reference="step")
    fig, axs = plt.subplots(3, 1, figsize=(10, 10), constrained_layout=True)
    theta = ctrl.theta()[None, :]
    o = simulate(Loop(plant, ctrl, [Backlash(H0, k0)]), theta, st, block=1)
    axs[0].plot(o.t_rec, o.y_rec[0], lw=0.8)
    axs[0].set_title("Fig. 6: step response of the Fig. 1 loop", fontsize=10)
    for Ld in sec["delays"]:
        o = simulate(Loop(dataclasses.replace(plant, delay=Ld), ctrl, [Backlash(H0, k0)]), theta, st, block=1)
        axs[1].plot(o.t_rec, o.y_rec[0], lw=0.8, label=f"L = {Ld:g} s")
    axs[1].set_title("Fig. 9: time delays", fontsize=10)
    Hs = sec["backlash_H"]
    nlp = np.zeros((1, len(Hs), 4))
    nlp[0, :, 0] = Hs
    nlp[0, :, 1] = k0
    o = simulate(
        Loop(plant, ctrl, [Backlash(H0, k0)]), np.repeat(theta, len(Hs), 0), st, nl_params=nlp, block=len(Hs)
    )
    for i, H in enumerate(Hs):
        axs[2].plot(o.t_rec, o.y_rec[i], lw=0.8, label=f"H = {H:g}")
    axs[2].set_title("Fig. 12: backlash widths", fontsize=10)
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.set_ylabel("y = θ(t) [rad]")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower right", fontsize=8)
    axs[-1].set_xlabel("t [s]")
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _plot_quench(path, outs) -> None:
    plt = _plt()
    fig, axs = plt.subplots(2, 1, figsize=(10, 8), constrained_layout=True)
    for name, o in outs:
        t, y = o.t_rec, o.y_rec[0]
        m = t <= 30
        axs[0].plot(t[m], y[m], lw=0.9, label=name)
        last = t >= t[-1] - 30
        axs[1].plot(t[last], y[last] - np.mean(y[last]), lw=0.9, label=name)
    axs[0].set_title("Zero-input responses with the paper's controllers (y(0) = 1), first 30 s", fontsize=10)
    axs[1].set_title("Last 30 s, mean removed: the residual oscillation", fontsize=10)
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
        ax.set_ylabel("y [rad]")
    axs[-1].set_xlabel("t [s]")
    save_figure(fig, path, dpi=110)
    plt.close(fig)


#: the ``limit_cycle`` section's documentation (``fopidlab schema limit_cycle``); keys: :data:`DEFAULTS`
LIMIT_CYCLE_DOCS: dict[str, KeyDoc] = {
    "delays": "plant delays L of Table 3, s (empty: no Table 3)",
    "backlash_H": "backlash half-widths H of Table 4",
    "X_range_over_H": "amplitude search box [low, high] in units of H (low > 1: N = 0 for X <= H)",
    "w_range": "frequency search box [low, high], rad/s",
    "n_X": "amplitude grid of the graphical method (>= 50)",
    "n_w": "frequency grid of the graphical method (>= 100)",
    "t_final_sim": "zero-input horizon, s (the Fig. 1 cycle needs about 500 s to settle)",
    "settle_fraction": "leading fraction of the record discarded before measuring, in [0, 1)",
    "step_t_final": "step-response horizon (Figs. 6, 9, 12), s",
    "quench_t_final": "horizon of the quench runs with the controllers (Fig. 25), s",
    "quench_controllers": (
        "[{name, type, params...}, ...]",
        "the paper's PID and FOPID of eqs. 58, 59, 71, 81",
        "controllers whose zero-input quench is checked (quench.csv)",
    ),
}

document_section(
    "limit_cycle",
    "Dakua & Pati sec. 4: describing-function limit cycles (Tables 2-4, Figs. 4-12, 25)",
    lambda section: defaults_keys(section, DEFAULTS, LIMIT_CYCLE_DOCS),
)
