"""Analysis of any loop the config schema describes: linear margins, describing-function limit cycles, the
simulated cycle beside the prediction, and the figures (``fopidlab analyze CONFIG``).

:func:`analyze_loop` takes a loaded config (or a :class:`~fopidlab.sim.engine.Loop`) with any plant (its
dead time kept exact), any controller (none, pid, fopid, discrete_fopid) and any chain of nonlinearities (or
none), and returns an :class:`AnalysisResult`:

* **margins** of the linear loop (nonlinearities removed; :mod:`fopidlab.analysis.margins`), for each
  *variant* of the loop gain: ``exact`` (exact delay; for a fractional controller exact ``s^alpha``, and
  ``oustaloup``, the realization the simulator runs, beside it); for a sampled controller ``sampled`` (the
  plant's ZOH equivalent at T with ``C(z)``, ``z = e^{jwT}``, as :mod:`fopidlab.analysis.stability` checks
  it; ``w < pi/T``) and ``continuous`` (the FOPID it approximates, S&B eq. 1, the form whose crossover S&B
  quote), both on ``(w_low, pi/T)``;
* **describing-function limit cycles** (:func:`fopidlab.analysis.describing.find_limit_cycles`, every
  solution in the box with Loeb's criterion) with the analytic DF of a single nonlinearity, or, for a chain
  or a nonlinearity without an analytic DF, the numeric DF of the chain's own operator
  (:func:`~fopidlab.analysis.describing.chain_describing_function`, tabulated in X); an empty list is the
  honest "no limit cycle in the box", and the box is part of the result;
* the **simulated zero-input response** (:func:`fopidlab.analysis.describing.simulated_limit_cycles`: the
  first harmonic of the nonlinearity's input with the settled check) from the config's initial output, or,
  when it is 0, from the predicted stable cycle's output amplitude (a small start would leave a relay with
  hysteresis unswitched), beside each predicted stable cycle;
* the **step response** (y and r, u and v).

The frequency band is found from the loop (:func:`frequency_band`) unless given. The library is silent;
:meth:`AnalysisResult.write` writes ``analysis.json`` (no NaN or Infinity: null), the tables as CSV and the
figures ``bode.png``, ``nyquist.png``, ``step.png`` and ``zero_input.png``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from fopidlab.analysis.band import frequency_band
from fopidlab.analysis.describing import (
    LimitCycle,
    SimulatedCycle,
    amplitude_box,
    chain_describing_function,
    characteristic_amplitudes,
    describing_function_of,
    find_limit_cycles,
    graphical_limit_cycles,
    has_analytic_describing_function,
    loop_gain_for,
    simulated_limit_cycles,
    tabulated_describing_function,
)
from fopidlab.analysis.loop_analysis_plots import write_figures
from fopidlab.analysis.margins import (
    LoopGain,
    Margins,
    loop_margins,
    margin_grid_size,
    sampled_loop_gain,
)
from fopidlab.analysis.nyquist import Verdict, loop_verdicts, verdict_columns
from fopidlab.analysis.stability import continuous_controller, controller_response
from fopidlab.configuration.document import Config
from fopidlab.errors import ConfigError
from fopidlab.io import atomic_write, write_rows_csv
from fopidlab.models.plants import FractionalPlant, Plant, TransferFunctionPlant
from fopidlab.sim.engine import Loop, Outcome, SimulationSettings, simulate
from fopidlab.sim.excitation import Excitation, Signal
from fopidlab.sim.response import response_summary, response_table
from fopidlab.sim.specs import step_info
from fopidlab.text import fmt

if TYPE_CHECKING:
    from fopidlab.models.discrete import DiscreteFOPID

__all__ = [
    "AnalysisResult",
    "AnalyzeOptions",
    "LoopVariant",
    "analysis_lines",
    "analyze_loop",
    "frequency_band",
    "loop_variants",
]


#: steps of one zero-input simulation at most (the horizon is shortened, never the step refined, beyond)
MAX_SIM_STEPS = 3_000_000
#: periods of the slowest predicted stable cycle the zero-input simulation covers at least
SIM_PERIODS = 40


#: |y| beyond which a step response counts as diverged for its settling time (NaN then)
STEP_BOUND = 1e3


#: the widest band / amplitude box a config may ask for (beyond it |L| and N(X) over- or underflow)
RANGE_LIMITS = (1e-12, 1e12)
#: the largest search grids (each grid point is a few complex arrays of the loop gain: 1e6 points ~ 50 MB)
MAX_N_X, MAX_N_W = 100_000, 1_000_000


@dataclass(frozen=True)
class AnalyzeOptions:
    """What a config's ``analyze`` section sets (None: the automatic choice of :func:`analyze_loop`).

    ``w_range``: the frequency band of the margins and the DF search; ``X_range_over``: the amplitude box in
    units of the chain's largest characteristic amplitude (backlash H, relay level ...); ``n_X``, ``n_w``:
    the search grids; ``graphical``: also the polyline intersections of the Nyquist curve and the locus
    (:func:`~fopidlab.analysis.describing.graphical_limit_cycles`, the paper's second method);
    ``zero_input_t_final``: a fixed zero-input horizon at ``simulation.dt`` (default: ``simulation.t_final``
    lengthened to :data:`SIM_PERIODS` periods of the slowest predicted cycle); ``settle_fraction``: the part
    of that record discarded before measuring; ``step_t_final``: the step response's horizon (default
    ``simulation.t_final``); ``disturbance``: also the response to an input-disturbance step of the step's
    amplitude at half the horizon; ``figures``: draw the PNGs."""

    w_range: tuple[float, float] | None = None
    X_range_over: tuple[float, float] | None = None
    n_X: int | None = None
    n_w: int | None = None
    graphical: bool = False
    zero_input_t_final: float | None = None
    settle_fraction: float | None = None
    step_t_final: float | None = None
    simulate_cycle: bool = True
    simulate_step: bool = True
    disturbance: bool = True
    figures: bool = True

    def __post_init__(self) -> None:
        for name in ("w_range", "X_range_over"):
            rng = getattr(self, name)
            if rng is not None and not 0 < rng[0] < rng[1]:
                raise ConfigError(f"analyze.{name}: must be [low, high] with 0 < low < high, got {list(rng)}")
        for name in ("w_range", "X_range_over"):
            rng = getattr(self, name)
            if rng is not None and not (RANGE_LIMITS[0] <= rng[0] and rng[1] <= RANGE_LIMITS[1]):
                raise ConfigError(
                    f"analyze.{name}: must lie within [{RANGE_LIMITS[0]:g}, {RANGE_LIMITS[1]:g}], "
                    f"got {list(rng)}"
                )
        for name, low, high in (("n_X", 50, MAX_N_X), ("n_w", 100, MAX_N_W)):
            n = getattr(self, name)
            if n is not None and not low <= n <= high:
                raise ConfigError(f"analyze.{name}: must be an integer in [{low}, {high}], got {n}")
        for name in ("zero_input_t_final", "step_t_final"):
            t = getattr(self, name)
            if t is not None and not t > 0:
                raise ConfigError(f"analyze.{name}: must be > 0, got {t}")
        sf = self.settle_fraction
        if sf is not None and not 0.0 <= sf < 1.0:
            raise ConfigError(f"analyze.settle_fraction: must lie in [0, 1), got {sf}")


@dataclass
class LoopVariant:
    """One form of the linear loop gain: its name, ``w -> L(jw)`` and the band it is searched on."""

    name: str
    L: LoopGain
    w_range: tuple[float, float]
    description: str


# --------------------------------------------------------------------------------------------------------
# the loop-gain variants (the frequency band: fopidlab.analysis.band)
# --------------------------------------------------------------------------------------------------------


def _frequency_plant(plant: Plant) -> Plant:
    """The plant's transfer function computed once, as a plain transfer-function plant with the same delay:
    an ARX plant recomputes its continuous equivalent (a matrix logarithm) on every frequency response. A
    fractional plant is its own: its response is the exact formula, not its realization's polynomials."""
    if isinstance(plant, FractionalPlant):
        return plant
    num, den = plant.transfer_function()
    return TransferFunctionPlant(list(num), list(den), delay=float(plant.delay))


def loop_variants(loop: Loop, w_range: tuple[float, float] | None = None) -> list[LoopVariant]:
    """The loop gains analysed (module docstring); the first is the primary one."""
    plant, ctrl = _frequency_plant(loop.plant), loop.controller
    if ctrl.sampled:
        band = w_range or frequency_band(loop)
        c = continuous_controller(ctrl)

        def continuous(w: np.ndarray) -> np.ndarray:
            with np.errstate(divide="ignore", invalid="ignore"):
                return controller_response(c, w) * plant.freq_response(w)

        out = []
        Ls = sampled_loop_gain(plant, ctrl)
        if Ls is not None:
            T = cast("DiscreteFOPID", ctrl).T
            out.append(LoopVariant("sampled", Ls, band, f"C(z) G_zoh(z), z = e^(jwT), T = {T:g} s"))
        out.append(LoopVariant("continuous", continuous, band, "kp + ki s^-lam + kd s^mu (S&B eq. 1)"))
        return out
    exact = loop_gain_for(plant, ctrl, exact_fractional=True)
    band = w_range or frequency_band(loop, exact)
    if ctrl.approximated:  # a fractional controller: exact s^alpha and its realization
        realized = loop_gain_for(plant, ctrl, exact_fractional=False)
        return [
            LoopVariant("exact", exact, band, "exact s^alpha and exact delay"),
            LoopVariant("oustaloup", realized, band, "Oustaloup realization (as simulated), exact delay"),
        ]
    return [LoopVariant("exact", exact, band, "exact delay (rational controller)")]


# --------------------------------------------------------------------------------------------------------
# the result
# --------------------------------------------------------------------------------------------------------


def _jsonable(v: Any) -> Any:
    """Plain JSON data: NaN and infinities become None, numpy scalars Python ones, complex [re, im]."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(float(v)) else None
    if isinstance(v, (complex, np.complexfloating)):
        return [_jsonable(v.real), _jsonable(v.imag)]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_jsonable(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    return v


@dataclass
class AnalysisResult:
    """Everything :func:`analyze_loop` found. ``data``: the JSON document; ``tables``: name -> rows."""

    name: str
    data: dict[str, Any]
    tables: dict[str, list[dict[str, Any]]]
    variants: list[LoopVariant] = field(repr=False, default_factory=list)
    margins: list[Margins] = field(repr=False, default_factory=list)
    cycles: dict[str, list[LimitCycle]] = field(repr=False, default_factory=dict)
    simulated: SimulatedCycle | None = field(repr=False, default=None)
    zero_input: Outcome | None = field(repr=False, default=None)
    step: Outcome | None = field(repr=False, default=None)
    df: Callable[[np.ndarray], np.ndarray] | None = field(repr=False, default=None)
    X_range: tuple[float, float] = (math.nan, math.nan)
    graphical: list[LimitCycle] | None = field(repr=False, default=None)
    disturbance: Outcome | None = field(repr=False, default=None)
    figures: bool = True
    #: the primary closed-loop verdict (:func:`fopidlab.analysis.nyquist.loop_verdicts`)
    verdict: Verdict | None = field(repr=False, default=None)

    def to_json(self) -> str:
        return json.dumps(_jsonable(self.data), indent=2, allow_nan=False) + "\n"

    def summary_lines(self) -> list[str]:
        """What ``fopidlab analyze`` prints (:func:`analysis_lines`)."""
        return analysis_lines(self.data)

    def write(self, out_dir: str | Path) -> list[Path]:
        """analysis.json, one CSV per table and the figures into ``out_dir``; returns the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = []
        for name, rows in self.tables.items():
            path = out / f"{name}.csv"
            write_rows_csv(path, [{k: _csv(v) for k, v in r.items()} for r in rows])
            files.append(path)
        if self.figures:
            files += write_figures(self, out)
        path = out / "analysis.json"
        self.data["files"] = [p.name for p in files] + [path.name]
        atomic_write(path, self.to_json())
        return [*files, path]


def analysis_lines(d: dict[str, Any]) -> list[str]:
    """Human-readable lines of an analysis (``AnalysisResult.data``): what ``fopidlab analyze`` prints."""
    from fopidlab.analysis.nyquist import verdict_text

    lines = [f"{d['name']}: {d['loop_line']}"]
    for name, v in d.get("closed_loop", {}).items():
        lines.append(f"  closed loop [{name}] by Nyquist: {verdict_text(v)}")
    for s in d["margins"]:
        label = s.get("closed_loop")
        of = "" if label in (None, "stable") else f" (closed loop {label}: not stability margins)"
        lines.append(
            f"  margins [{s['variant']}]{of} on [{fmt(s['w_min_rad_s'])}, {fmt(s['w_max_rad_s'])}] rad/s: "
            f"GM {fmt(s['gain_margin'])} ({fmt(s['gain_margin_db'], 4)} dB) at "
            f"{fmt(s['phase_crossover_rad_s'])} rad/s, PM {fmt(s['phase_margin_deg'], 4)} deg at "
            f"{fmt(s['gain_crossover_rad_s'])} rad/s, "
            f"delay margin {fmt(s['delay_margin_s'])} s"
        )
        lines.append(
            f"    Ms {fmt(s['Ms'], 4)}, Mt {fmt(s['Mt'], 4)}, bandwidth {fmt(s['bandwidth_rad_s'])} rad/s; "
            f"{s['n_gain_crossings']} gain and {s['n_phase_crossings']} phase crossing(s) (margins.csv)"
        )
    df = d["describing_function"]
    if df["method"] == "none":
        lines.append("  describing function: the loop has no nonlinearity")
    else:
        lines.append(
            f"  describing function ({df['method']}), "
            f"X in [{fmt(df['X_range'][0])}, {fmt(df['X_range'][1])}]:"
        )
        for variant, cycles in d["limit_cycles"].items():
            if not cycles:
                lines.append(f"    [{variant}] none: the Nyquist curve misses the -1/N(X) locus in the box")
            for c in cycles:
                st = "stable" if c["stable"] else "unstable"
                lines.append(
                    f"    [{variant}] X = {fmt(c['amplitude'])}, w = {fmt(c['frequency_rad_s'])} rad/s ({st})"
                )
    sim = d.get("simulation")
    if sim:
        head = f"  simulated from y(0) = {fmt(sim['initial_output'])}, {fmt(sim['t_final'])} s: "
        if sim["oscillating"]:
            lines.append(
                head + f"X = {fmt(sim['amplitude'])}, w = {fmt(sim['frequency_rad_s'])} rad/s (settled)"
            )
        else:
            lines.append(head + (sim["message"] or "no oscillation"))
        for r in d["comparison"]:
            if not sim["oscillating"]:
                lines.append(
                    f"    [{r['variant']}] the predicted stable cycle is not reached from this start"
                )
                continue
            lines.append(
                f"    [{r['variant']}] prediction vs simulation: "
                f"amplitude {fmt(r['amplitude_diff_pct'], 3)} %, "
                f"frequency {fmt(r['frequency_diff_pct'], 3)} %"
            )
    for note in d["notes"]:
        lines.append(f"  note: {note}")
    return lines


def _csv(v: Any) -> Any:
    if isinstance(v, (float, np.floating)) and not math.isfinite(float(v)):
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    return "" if v is None else v


# --------------------------------------------------------------------------------------------------------
# the analysis
# --------------------------------------------------------------------------------------------------------


def _describe(loop: Loop) -> dict[str, Any]:
    ctrl = loop.controller
    if isinstance(loop.plant, FractionalPlant):  # terms [coef, order] and the realization simulated
        r = loop.plant.realization()
        plant = {"type": loop.plant.type_name, **loop.plant.terms(), "delay": loop.plant.delay,
                 "realization": {"states": r.order, "band": list(r.band), "error": r.error}}  # fmt: skip
    else:
        num, den = loop.plant.transfer_function()
        plant = {"type": loop.plant.type_name, "num": list(num), "den": list(den), "delay": loop.plant.delay}
    return {
        "plant": plant,
        "nonlinearity": [nl.to_dict() for nl in loop.nonlinearities],
        "controller": {"type": ctrl.type_name, **dataclasses.asdict(ctrl)},
    }  # fmt: skip


def _loop_line(loop: Loop) -> str:
    ctrl = loop.controller.type_name
    nls = " + ".join(nl.type_name for nl in loop.nonlinearities) or "no nonlinearity"
    return f"{ctrl} controller -> {nls} -> {loop.plant.type_name} plant (delay {loop.plant.delay:g} s)"


def _describing_function(loop: Loop, n_X: int, X_range_over: tuple[float, float] | None = None):
    """(df, method, X_range, extra X points) of the loop's chain, or None without a nonlinearity.
    ``X_range_over``: the amplitude box in units of the chain's largest characteristic amplitude (a box
    that scales with the backlash's H, as Dakua & Pati's Table 4 needs), instead of :func:`amplitude_box`."""
    nls = loop.nonlinearities
    if not nls:
        return None
    X_range, extra = amplitude_box(nls)
    if X_range_over is not None:
        scale = max(characteristic_amplitudes(nls), default=1.0)
        X_range, extra = (scale * X_range_over[0], scale * X_range_over[1]), np.array([])
    grid = np.unique(np.concatenate([np.geomspace(*X_range, 2 * n_X), extra]))
    if len(nls) == 1 and has_analytic_describing_function(nls[0]):
        df = describing_function_of(nls[0])
        if nls[0].costly_describing_function:  # e.g. the quantizer's sum over its steps
            return (
                tabulated_describing_function(df, grid),
                f"analytic ({nls[0].type_name}, tabulated)",
                X_range,
                extra,
            )
        return df, f"analytic ({nls[0].type_name})", X_range, extra
    df = tabulated_describing_function(chain_describing_function(nls), grid)
    what = " -> ".join(nl.type_name for nl in nls)
    return df, f"numeric (first harmonic of the operator {what})", X_range, extra


def _output_amplitude(loop: Loop, df, c: LimitCycle) -> float:
    """The output's first harmonic on a predicted cycle: |G(jw)| |N(X)| X."""
    G = abs(complex(loop.plant.freq_response(np.array([c.w]))[0]))
    return float(G * abs(complex(df(np.array([c.X]))[0])) * c.X)


def _simulate_zero_input(
    loop, settings, df, stable: list[LimitCycle], settle_fraction: float, t_fixed: float | None = None
):
    """The zero-input simulation: over ``t_fixed`` at the settings' dt when given, else over the settings'
    horizon, lengthened to :data:`SIM_PERIODS` periods of the slowest predicted stable cycle."""
    y0 = settings.initial_output
    t_final, dt = settings.t_final, settings.dt
    if t_fixed is not None:
        if y0 == 0.0:
            y0 = max((_output_amplitude(loop, df, c) for c in stable), default=1.0)
        stable, t_final = [], t_fixed
    if stable:
        t_final = max(t_final, SIM_PERIODS * 2.0 * math.pi / min(c.w for c in stable))
        dt_cycle = 2.0 * math.pi / max(c.w for c in stable) / 400.0  # 400 samples per period
        dt = min(dt, dt_cycle)
        if t_final / dt > MAX_SIM_STEPS:  # coarser, down to 400 samples per period, then shorter
            dt = min(dt_cycle, t_final / MAX_SIM_STEPS)
        if y0 == 0.0:
            y0 = max(_output_amplitude(loop, df, c) for c in stable)
    if y0 == 0.0:
        y0 = 1.0
    t_final = min(t_final, dt * MAX_SIM_STEPS)
    (sim,), out = simulated_limit_cycles(
        loop, t_final=t_final, dt=dt, initial_output=y0, settle_fraction=settle_fraction
    )
    return sim, out, {"initial_output": y0, "t_final": t_final, "dt": dt, "settle_fraction": settle_fraction}


def _at_threshold(c: LimitCycle, thresholds: list[float]) -> float | None:
    """The characteristic amplitude of the chain that ``c.X`` lies within 0.1 % above, if any: there
    N(X) -> 0 and the locus runs off to infinity, where a loop gain that grows without bound (an integrator)
    meets it at a vanishing frequency; such a "cycle" is an artefact of the limit, not an oscillation a
    simulation can show (Dakua & Pati's Fig. 1 loop below 1e-4 rad/s, configs/limit_cycle.yaml)."""
    return next((a for a in thresholds if a < c.X < a * 1.001), None)


def _nearest_stable(cycles: list[LimitCycle], sim: SimulatedCycle) -> LimitCycle | None:
    """The predicted stable cycle the simulation settled on (nearest in log amplitude and log frequency),
    or the largest stable one when the simulation does not oscillate; None without a stable cycle."""
    stable = [c for c in cycles if c.stable]
    if not stable:
        return None
    if not sim.oscillating:
        return max(stable, key=lambda c: c.X)
    return min(stable, key=lambda c: abs(math.log(c.X / sim.amplitude)) + abs(math.log(c.w / sim.frequency)))


def _primary(cycles: list[LimitCycle], artefacts: list[LimitCycle]) -> LimitCycle | None:
    """The cycle a table reports: the stable one of largest amplitude (the attracting oscillation)."""
    stable = [c for c in cycles if c.stable and c not in artefacts]
    return max(stable, key=lambda c: c.X) if stable else None


def _cycles_table(res: AnalysisResult, variant: str, artefacts: list[LimitCycle]) -> list[dict[str, Any]]:
    """One row per method (analytical, graphical when computed, simulation): the amplitude and frequency of
    the primary cycle (NaN: none), Dakua & Pati's Table 2 layout."""
    nan = math.nan
    rows = []
    methods = [("analytical", res.cycles.get(variant))]
    if res.graphical is not None:
        methods.append(("graphical", res.graphical))
    for method, cycles in methods:
        if cycles is None:
            continue
        c = _primary(cycles, artefacts)
        rows.append({"method": method, "amplitude": c.X if c else nan, "frequency_rad_s": c.w if c else nan})
    sim = res.simulated
    if sim is not None:
        rows.append(
            {
                "method": "simulation",
                "amplitude": sim.amplitude if sim.oscillating else nan,
                "frequency_rad_s": sim.frequency if sim.oscillating else nan,
            }
        )
    return rows


def _overview(res: AnalysisResult, variant: str, artefacts: list[LimitCycle]) -> dict[str, Any]:
    """The analysis in one row (a sweep stacks them): the primary variant's linear margins, the DF cycles,
    the zero-input simulation, the step response's IAE and settling time (NaN when |y| left
    :data:`STEP_BOUND`)."""
    nan = math.nan
    cycles = res.cycles.get(variant, [])
    stable = [c for c in cycles if c.stable]
    row: dict[str, Any] = {
        "df_cycles": len(cycles) if res.df is not None else 0,
        "df_stable_cycles": len(stable),
        "df_X": max((c.X for c in stable), default=nan),
        "df_w_rad_s": max(stable, key=lambda c: c.X).w if stable else nan,
    }
    sim = res.simulated
    if sim is not None:
        row.update(
            residual_oscillation=float(sim.residual_oscillation),
            oscillating=bool(sim.oscillating),
            sim_amplitude=sim.amplitude if sim.oscillating else nan,
            sim_frequency_rad_s=sim.frequency if sim.oscillating else nan,
        )
    step = res.step
    if step is not None:
        y = np.asarray(step.y_rec)[0]
        ts = nan
        if np.all(np.isfinite(y)) and np.max(np.abs(y)) < STEP_BOUND:
            ts = float(step_info(np.asarray(step.t_rec), y).settling_time[0])
        row.update(IAE=float(np.asarray(step.iae).ravel()[0]), settling_time_s=ts)
    summary = next(m for m in res.margins if m.variant == variant).summary()
    row.update(verdict_columns(res.verdict))
    row["cl_verdict"] = res.verdict.label if res.verdict is not None else None
    row.update({f"linear_{k}": v for k, v in summary.items() if k != "variant"})
    return row


def _variant_verdicts(verdicts: dict[str, Verdict], names: list[str]) -> dict[str, dict[str, Any]]:
    """Per margins variant, the closed loop's verdict as columns of margins_summary: ``closed_loop`` (the
    label), ``cl_stable`` and ``cl_rhp_poles``. The ``oustaloup`` variant (the realization as simulated)
    takes the rational cross-check of the exact verdict, which is that realization's closed loop."""
    out: dict[str, dict[str, Any]] = {}
    for name in names:
        v = verdicts.get(name)
        if v is not None:
            out[name] = {"closed_loop": v.label, **verdict_columns(v)}
        elif name == "oustaloup" and "exact" in verdicts and verdicts["exact"].rational is not None:
            r = verdicts["exact"].rational
            n = r.get("n_rhp")
            label = (
                "undetermined"
                if n is None
                else (
                    "stable"
                    if r["stable"]
                    else (
                        "marginal"
                        if r["marginal"] and n == 0
                        else f"UNSTABLE ({n} closed-loop poles in the RHP)"
                    )
                )
            )
            out[name] = {"closed_loop": label, "cl_stable": None if n is None else bool(r["stable"]),
                         "cl_rhp_poles": n}  # fmt: skip
    return out


def _disturbance_response(loop: Loop, st: SimulationSettings) -> tuple[Outcome, dict[str, Any]]:
    """The step response with an input (load) disturbance step of the step's amplitude at half the horizon,
    at the plant input (:mod:`fopidlab.sim.excitation`): how the loop rejects a load change."""
    at = 0.5 * st.t_final
    exc = Excitation(r=Signal.step(st.amplitude), d_u=Signal.step(st.amplitude, at))
    out = simulate(loop, settings=st, full=True, excitation=exc)
    y = np.asarray(out.y_rec)[0]
    t = np.asarray(out.t_rec)
    before, after = y[(t >= 0.9 * at) & (t < at)], y[t >= at]
    info = {
        "disturbance": "input", "at_s": at, "amplitude": st.amplitude,
        "peak_deviation": float(np.max(np.abs(after - before[-1]))) if before.size and after.size else None,
        "y_final": float(y[-1]),
    }  # fmt: skip
    return out, info


def _pct(ours: float, ref: float) -> float:
    return 100.0 * (ours - ref) / ref if ref and math.isfinite(ours) and math.isfinite(ref) else math.nan


def analyze_loop(
    config: Config | Loop,
    *,
    settings: SimulationSettings | None = None,
    name: str | None = None,
    w_range: tuple[float, float] | None = None,
    n_X: int = 2000,
    simulate_cycle: bool = True,
    simulate_step: bool = True,
    settle_fraction: float = 2.0 / 3.0,
    options: AnalyzeOptions | None = None,
) -> AnalysisResult:
    """Margins, describing-function limit cycles, the simulated cycle and the step response of the loop.

    ``config``: a loaded :class:`~fopidlab.config.Config` (its loop, settings and name) or a bare
    :class:`~fopidlab.sim.engine.Loop` (``settings`` default :class:`SimulationSettings`). ``w_range``
    overrides :func:`frequency_band`; ``n_X`` is the amplitude grid of the DF search. ``options`` (a
    config's ``analyze`` section) overrides these and sets the rest (:class:`AnalyzeOptions`)."""
    opt = options if options is not None else AnalyzeOptions()
    w_range = opt.w_range or w_range
    n_X = opt.n_X or n_X
    settle_fraction = opt.settle_fraction if opt.settle_fraction is not None else settle_fraction
    simulate_cycle = simulate_cycle and opt.simulate_cycle
    simulate_step = simulate_step and opt.simulate_step
    if isinstance(config, Config):
        loop, settings, name = config.loop, settings or config.settings, name or config.name
    elif isinstance(config, Loop):
        loop, settings, name = config, settings or SimulationSettings(), name or "loop"
    else:
        raise ConfigError(f"analyze: expected a config or a loop, got {type(config).__name__}")
    if w_range is not None and not 0 < w_range[0] < w_range[1]:
        raise ConfigError(f"analyze: w_range must satisfy 0 < low < high, got {w_range!r}")
    variants = loop_variants(loop, w_range)
    notes: list[str] = []
    artefacts: list[LimitCycle] = []  # predicted at a threshold of the chain (see _at_threshold)
    if loop.controller.sampled:
        if variants[0].name != "sampled":
            notes.append("the dead time is not a multiple of T: the sampled loop is not analysed")
        own = ("u_min", "u_max", "adc_step", "decimals")
        limits = [k for k in own if getattr(loop.controller, k, None) is not None]
        if limits:
            notes.append(
                f"the controller's own limits ({', '.join(limits)}) are in the simulation only, not in the "
                "margins or the describing function"
            )
    delay = float(loop.plant.delay)
    margins = [loop_margins(v.L, v.w_range, variant=v.name, delay=delay) for v in variants]
    rows_margins = [r for m in margins for r in m.rows()]
    verdicts = loop_verdicts(loop.plant, loop.controller)
    closed = _variant_verdicts(verdicts, [v.name for v in variants])
    data: dict[str, Any] = {
        "name": name,
        "loop": _describe(loop),
        "loop_line": _loop_line(loop),
        "variants": [
            {"name": v.name, "description": v.description, "w_range": list(v.w_range)} for v in variants
        ],
        "margins": [{**m.summary(), **closed.get(m.variant, {})} for m in margins],
        "crossings": rows_margins,
        "closed_loop": {name: v.as_dict() for name, v in verdicts.items()},
    }
    result = AnalysisResult(name, data, {}, variants, margins, figures=opt.figures)
    result.verdict = next(iter(verdicts.values()), None)
    if loop.nonlinearities:
        notes.append("closed-loop verdict and margins: of the linear loop (the nonlinearities removed)")

    # ---- describing function
    dfinfo = _describing_function(loop, n_X, opt.X_range_over)
    cycle_rows: list[dict[str, Any]] = []
    if dfinfo is None:
        data["describing_function"] = {"method": "none", "X_range": None}
        data["limit_cycles"] = {}
    else:
        df, method, X_range, extra = dfinfo
        result.df, result.X_range = df, X_range
        data["describing_function"] = {"method": method, "X_range": list(X_range)}
        thresholds = characteristic_amplitudes(loop.nonlinearities)
        for v in variants:
            n_w = opt.n_w or max(6000, margin_grid_size(v.w_range, delay, per_decade=600))
            cycles = find_limit_cycles(
                v.L, df, X_range=X_range, w_range=v.w_range, n_X=n_X, n_w=n_w,
                X_points=extra if extra.size else None,
            )  # fmt: skip
            result.cycles[v.name] = cycles
            if opt.graphical and v is variants[0]:
                result.graphical = graphical_limit_cycles(v.L, df, X_range=X_range, w_range=v.w_range)
            for c in cycles:
                at = _at_threshold(c, thresholds)
                cycle_rows.append({"variant": v.name, **c.as_dict(), "threshold_artefact": at is not None})
                if at is not None:
                    artefacts.append(c)
                    notes.append(
                        f"[{v.name}] the cycle X = {c.X:.6g}, w = {c.w:.4g} rad/s lies within 0.1 % "
                        f"above the threshold {at:.6g} where N(X) -> 0: an artefact of that limit, not an "
                        "oscillation (not simulated)"
                    )
            if not cycles:
                cycle_rows.append(
                    {"variant": v.name, "method": "analytical", "stable": None,
                     "criterion": f"no limit cycle: the Nyquist curve misses the -1/N(X) locus for X in "
                     f"[{X_range[0]:.6g}, {X_range[1]:.6g}], "
                     f"w in [{v.w_range[0]:.6g}, {v.w_range[1]:.6g}] rad/s"}
                )  # fmt: skip
        data["limit_cycles"] = {
            k: [{**c.as_dict(), "threshold_artefact": c in artefacts} for c in cs]
            for k, cs in result.cycles.items()
        }

    # ---- simulation from a zero-input start
    comparison: list[dict[str, Any]] = []
    if simulate_cycle:
        # the simulator runs the realization: compare with the variant it runs (the last one listed for a
        # fractional controller, the sampled loop for a discrete one)
        sim_variant = variants[-1].name if loop.controller.approximated else variants[0].name
        stable = [c for c in result.cycles.get(sim_variant, []) if c.stable and c not in artefacts]
        df = result.df if result.df is not None else (lambda X: np.ones_like(np.asarray(X, dtype=complex)))
        sim, out, sim_settings = _simulate_zero_input(
            loop, settings, df, stable, settle_fraction, opt.zero_input_t_final
        )
        result.simulated, result.zero_input = sim, out
        data["simulation"] = {
            **sim_settings,
            "oscillating": sim.oscillating,
            "settled": sim.settled,
            "amplitude": sim.amplitude,
            "frequency_rad_s": sim.frequency,
            "half_peak_to_peak": sim.half_p2p,
            "output_amplitude": sim.output_amplitude,
            "residual_oscillation": sim.residual_oscillation,
            "window": list(sim.window),
            "message": sim.message,
        }
        for vname, cycles in result.cycles.items():
            near = _nearest_stable([c for c in cycles if c not in artefacts], sim)
            if near is not None:
                comparison.append(
                    {
                        "variant": vname,
                        "predicted_amplitude": near.X,
                        "predicted_frequency_rad_s": near.w,
                        "simulated_amplitude": sim.amplitude if sim.oscillating else math.nan,
                        "simulated_frequency_rad_s": sim.frequency if sim.oscillating else math.nan,
                        "amplitude_diff_pct": _pct(near.X, sim.amplitude) if sim.oscillating else math.nan,
                        "frequency_diff_pct": _pct(near.w, sim.frequency) if sim.oscillating else math.nan,
                        "simulated_with": sim_variant,
                        "settled": sim.settled,
                    }
                )
        if not comparison:
            comparison.append(
                {"variant": "none predicted",
                 "simulated_amplitude": sim.amplitude if sim.oscillating else 0.0,
                 "simulated_frequency_rad_s": sim.frequency if sim.oscillating else math.nan,
                 "settled": sim.settled, "note": sim.message or "no sustained oscillation"}
            )  # fmt: skip
    data["comparison"] = [r for r in comparison if "amplitude_diff_pct" in r]

    # ---- step response
    if simulate_step:
        st = dataclasses.replace(settings, reference="step", initial_output=0.0)
        if opt.step_t_final is not None:
            st = dataclasses.replace(st, t_final=opt.step_t_final)
        if settings.reference != "step":
            st = dataclasses.replace(st, amplitude=1.0)
        result.step = simulate(loop, settings=st, full=True)
        data["step_response"] = {
            "t_final": st.t_final, "dt": st.dt, "amplitude": st.amplitude,
            **response_summary(result.step, st),
        }  # fmt: skip
        if opt.disturbance and loop.controller.sampled:
            notes.append(
                "disturbance response: not simulated (the sampled loop's simulation takes a step only)"
            )
        elif opt.disturbance:
            result.disturbance, data["disturbance_response"] = _disturbance_response(loop, st)
    data["notes"] = notes
    result.tables = {
        "margins": rows_margins,
        "margins_summary": data["margins"],
        "limit_cycles": cycle_rows,
        "prediction_vs_simulation": comparison,
    }
    result.tables["cycles"] = _cycles_table(result, variants[0].name, artefacts)
    result.tables["overview"] = [_overview(result, variants[0].name, artefacts)]
    if result.step is not None:
        result.tables["step_response"] = [
            dict(zip(("t", "r", "e", "u", "v", "y"), row, strict=True))
            for row in np.column_stack(list(response_table(result.step).values()))[
                :: max(1, result.step.t_rec.size // 2000)
            ]
        ]
    return result
