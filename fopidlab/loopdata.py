"""Results of the linear and describing-function analyses as data objects, and the engine's records as a
time response: what ``fl.margins``, ``fl.limit_cycles`` and ``TimeResponse(outcome)`` return.

Each is a :class:`~fopidlab.studies.base.Result` (``summary``, ``tables``, ``to_frame()``, ``plot()``,
``write(dir)``, ``summary_lines()``), so a margin computation, a limit-cycle search and a simulation read
the same way as a study. They wrap :mod:`fopidlab.analysis` and :mod:`fopidlab.sim.engine` without
changing them: the engine's :class:`~fopidlab.sim.engine.Outcome` stays the kernel's plain arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from fopidlab.analysis.loop_analysis import AnalysisResult, LoopVariant
from fopidlab.analysis.margins import Margins
from fopidlab.errors import ConfigError
from fopidlab.frequency import FrequencyResponse, frequency_grid
from fopidlab.io import rows_csv, save_figure
from fopidlab.plotting import new_figure
from fopidlab.results import Result
from fopidlab.sim.engine import Outcome
from fopidlab.text import fmt

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = ["LimitCyclesResult", "MarginsResult", "TimeResponse", "analysis_figure", "bode_axes"]

RESPONSE_COLUMNS = ("t", "r", "e", "u", "v", "y")


@dataclass(kw_only=True, repr=False, eq=False)
class TimeResponse(Result):
    """One candidate's record of an engine :class:`~fopidlab.sim.engine.Outcome` as a table: ``t, r, e,
    u, v, y`` (u and v only for a full record, ``simulate(..., full=True)``), its costs in ``summary``."""

    outcome: Outcome
    index: int = 0
    summary: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        o, i = self.outcome, self.index
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < o.y_rec.shape[0]:
            raise ConfigError(f"index: must be an integer in [0, {o.y_rec.shape[0]}), got {i!r}")
        if not self.summary:
            self.summary = {
                k: float(getattr(o, k)[i])
                for k in ("ise", "iae", "itse", "itae", "y_peak", "t_peak", "y_final")
            }
            self.summary["status"] = int(o.status[i])
        self.outputs.add_figure("response.png", lambda path: save_figure(self.plot(), path, dpi=110))

    @property
    def columns(self) -> dict[str, np.ndarray]:
        o, i = self.outcome, self.index
        t = o.t_rec
        y = o.y_rec[i]
        r = np.full_like(t, o.reference) if o.r_rec is None else o.r_rec
        cols = {"t": t, "r": r, "e": r - y}
        if o.u_rec is not None and o.v_rec is not None:
            cols |= {"u": o.u_rec[i], "v": o.v_rec[i]}
        return cols | {"y": y}

    @property
    def tables(self) -> dict[str, pd.DataFrame]:
        import pandas as pd

        return {"response": pd.DataFrame(self.columns)}

    def write(self, out_dir: Any) -> list[str]:
        self.outputs.add_text("response.csv", rows_csv(self.to_frame().to_dict("records")))
        return super().write(out_dir)

    def plot(self) -> Figure:
        """Y and r; u and v below when recorded."""
        c = self.columns
        full = "u" in c
        fig = new_figure(2 if full else 1)
        ax = fig.axes
        ax[0].plot(c["t"], c["r"], "k--", lw=1, label="r")
        ax[0].plot(c["t"], c["y"], lw=1.2, label="y")
        ax[0].set_ylabel("output")
        if full:
            ax[1].plot(c["t"], c["u"], lw=1, label="u")
            ax[1].plot(c["t"], c["v"], lw=1, label="v")
            ax[1].set_ylabel("plant input")
        ax[-1].set_xlabel("t [s]")
        for a in ax:
            a.grid(True, alpha=0.3)
            a.legend(loc="best", fontsize=8)
        return fig


def bode_axes(axes: Any, variants: list[LoopVariant], margins: list[Margins], delay: float) -> None:
    """Bode plot of each loop-gain variant into two axes, the crossings marked (o gain, □ phase)."""
    a1, a2 = axes
    colors = [f"C{i}" for i in range(10)]
    for i, (v, m) in enumerate(zip(variants, margins, strict=True)):
        col = colors[i % 10]
        w = frequency_grid(v.w_range, 3000)
        fr = FrequencyResponse(w=w, values=np.asarray(v.L(w), dtype=complex), delay=delay, name=v.name)
        ls = "-" if i == 0 else "--"
        a1.semilogx(w, fr.magnitude_db, ls, color=col, label=v.name)
        a2.semilogx(w, fr.phase_deg, ls, color=col)
        for g in m.gain_crossings:
            a1.plot(g.w, 0.0, "o", color=col, ms=5)
        for p in m.phase_crossings:
            a1.plot(p.w, -p.gain_margin_db, "s", color=col, mfc="none", ms=5)
    a1.axhline(0, color="k", lw=0.6)
    a1.set_ylabel("|L(jω)| [dB]")
    a1.legend(loc="upper right", fontsize=8)
    a2.set_ylabel("arg L(jω) [deg]")
    a2.set_xlabel("ω [rad/s]")
    for ax in (a1, a2):
        ax.grid(True, which="both", alpha=0.3)


def _nyquist_axes(ax: Any, res: AnalysisResult, radius: float | None = None) -> None:
    """The Nyquist curve of each variant, the -1/N(X) locus and the predicted cycles (filled: stable)."""
    for i, v in enumerate(res.variants):
        z = np.asarray(v.L(frequency_grid(v.w_range, 8000)), dtype=complex)
        ax.plot(z.real, z.imag, "-" if i == 0 else "--", color=f"C{i % 10}", label=f"L(jω) [{v.name}]")
        for c in res.cycles.get(v.name, []):
            ax.plot(
                c.point.real, c.point.imag, "o", color=f"C{i % 10}", mfc=f"C{i % 10}" if c.stable else "none"
            )
    if res.df is not None:
        X = np.geomspace(res.X_range[0], res.X_range[1], 3000)
        N = np.asarray(res.df(X), dtype=complex)
        locus = -1.0 / N[N != 0]
        ax.plot(locus.real, locus.imag, "k:", lw=1.5, label="-1/N(X)")
    # the scale of the stable cycles (an unstable one at a threshold can lie at |L| ~ 1e5)
    cycles = [abs(c.point) for cs in res.cycles.values() for c in cs if c.stable and np.isfinite(c.point)]
    r = radius or max([1.6, *(1.5 * x for x in cycles)])
    ax.plot(-1.0, 0.0, "k+", ms=12, mew=2)
    ax.set_xlim(-r, 0.4 * r)
    ax.set_ylim(-r, 0.4 * r)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)


def analysis_figure(res: AnalysisResult) -> Figure:
    """Bode (left) and Nyquist with the locus (right); the step response below when simulated."""
    rows = 3 if res.step is not None else 2
    fig = new_figure(size=(12.0, 3.2 * rows))
    fig.clear()
    grid = fig.add_gridspec(rows, 2)
    a1 = fig.add_subplot(grid[0, 0])
    a2 = fig.add_subplot(grid[1, 0], sharex=a1)
    bode_axes((a1, a2), res.variants, res.margins, float(res.data["loop"]["plant"]["delay"]))
    _nyquist_axes(fig.add_subplot(grid[0:2, 1]), res)
    if res.step is not None:
        ax = fig.add_subplot(grid[2, :])
        o = res.step
        ax.plot(o.t_rec, o.y_rec[0], label="y (step)")
        ax.plot(o.t_rec, np.full_like(o.t_rec, o.reference) if o.r_rec is None else o.r_rec, "k--", label="r")
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"{res.name}: {res.data['loop_line']}", fontsize=10)
    return fig


@dataclass(kw_only=True, repr=False, eq=False)
class MarginsResult(Result):
    """Every gain and phase crossing of the linear loop gain (nonlinearities left out), per variant (exact,
    oustaloup, sampled, continuous: :func:`fopidlab.analysis.loop_analysis.loop_variants`):
    ``summary["margins"]`` the headline margins, tables ``margins_summary`` (one row per variant) and
    ``crossings``."""

    margins: list[Margins]
    variants: list[LoopVariant]
    delay: float = 0.0

    def __post_init__(self) -> None:
        self.outputs.add_text("margins_summary.csv", rows_csv([m.summary() for m in self.margins]))
        self.outputs.add_text("crossings.csv", rows_csv([r for m in self.margins for r in m.rows()]))
        self.outputs.add_figure("bode.png", lambda path: save_figure(self.plot(), path, dpi=110))

    @property
    def tables(self) -> dict[str, pd.DataFrame]:
        import pandas as pd

        return {
            "margins_summary": pd.DataFrame([m.summary() for m in self.margins]),
            "crossings": pd.DataFrame([r for m in self.margins for r in m.rows()]),
        }

    def __getitem__(self, variant: str) -> Margins:
        for m in self.margins:
            if m.variant == variant:
                return m
        raise KeyError(f"no variant {variant!r} (have {[m.variant for m in self.margins]})")

    def summary_lines(self) -> list[str]:
        lines = [f"{self.summary['name']}: margins of the linear loop gain (nonlinearities left out)"]
        for s in self.summary["margins"]:
            lines.append(
                f"  [{s['variant']}] GM {fmt(s['gain_margin'])} ({fmt(s['gain_margin_db'], 4)} dB) at "
                f"{fmt(s['phase_crossover_rad_s'])} rad/s, PM {fmt(s['phase_margin_deg'], 4)} deg at "
                f"{fmt(s['gain_crossover_rad_s'])} rad/s, delay margin {fmt(s['delay_margin_s'])} s, "
                f"Ms {fmt(s['Ms'], 4)}"
            )
        return lines

    def plot(self) -> Figure:
        """Bode plot of each variant with its crossings."""
        fig = new_figure(2)
        bode_axes(fig.axes, self.variants, self.margins, self.delay)
        fig.axes[0].set_title(f"{self.summary['name']}: loop gain (o gain, □ phase crossings)", fontsize=10)
        return fig


@dataclass(kw_only=True, repr=False, eq=False)
class LimitCyclesResult(Result):
    """The describing-function limit cycles of a loop (every solution of ``1 + N(X) L(jw) = 0`` in the
    amplitude box, with Loeb's stability): ``cycles`` variant -> list of
    :class:`~fopidlab.analysis.describing.LimitCycle`, table ``limit_cycles``, ``plot()`` the Nyquist
    curve with the -1/N(X) locus."""

    analysis: AnalysisResult

    def __post_init__(self) -> None:
        self.outputs.add_text("limit_cycles.csv", rows_csv(self.analysis.tables["limit_cycles"]))
        self.outputs.add_figure("nyquist.png", lambda path: save_figure(self.plot(), path, dpi=110))

    @property
    def cycles(self) -> dict[str, list[Any]]:
        return self.analysis.cycles

    @property
    def tables(self) -> dict[str, pd.DataFrame]:
        import pandas as pd

        return {"limit_cycles": pd.DataFrame(self.analysis.tables["limit_cycles"])}

    def summary_lines(self) -> list[str]:
        d = self.analysis.data["describing_function"]
        if d["method"] == "none":
            return [f"{self.summary['name']}: the loop has no nonlinearity (no describing function)"]
        lo, hi = d["X_range"]
        lines = [f"{self.summary['name']}: describing function ({d['method']}), X in [{fmt(lo)}, {fmt(hi)}]"]
        for variant, cycles in self.cycles.items():
            if not cycles:
                lines.append(f"  [{variant}] none: the Nyquist curve misses the -1/N(X) locus in the box")
            for c in cycles:
                st = "stable" if c.stable else "unstable"
                lines.append(f"  [{variant}] X = {fmt(c.X)}, w = {fmt(c.w)} rad/s ({st})")
        return lines

    def plot(self) -> Figure:
        """Nyquist curve, -1/N(X) locus, predicted cycles (filled: stable)."""
        fig = new_figure(size=(7.0, 6.5))
        _nyquist_axes(fig.axes[0], self.analysis)
        fig.axes[0].set_title(f"{self.summary['name']}: Nyquist curve and -1/N(X)", fontsize=10)
        return fig


def cycles_summary(analysis: AnalysisResult) -> dict[str, Any]:
    """Plain data of the predicted cycles: variant -> [{amplitude, frequency_rad_s, stable}]."""
    return {
        v: [{"amplitude": c.X, "frequency_rad_s": c.w, "stable": c.stable} for c in cs if math.isfinite(c.X)]
        for v, cs in analysis.cycles.items()
    }
