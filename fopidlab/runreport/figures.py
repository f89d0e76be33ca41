"""The report's figures, drawn from a run folder's tables and rendered as inline SVG.

Why redraw instead of embedding the PNGs only: SVG stays sharp at any zoom and is text in the page; the
run's own PNGs follow as images. Each figure gets its own ``svg.hashsalt`` so that the clip-path ids of
several inline SVGs never collide in one page (they would clip one figure with another's rectangle).
"""

from __future__ import annotations

import io
import re
from typing import TYPE_CHECKING, Any

import numpy as np

from fopidlab.plotting import convergence_figure, new_figure, table_figure

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from fopidlab.runreport.collect import RunFolder

__all__ = ["comparison_figures", "figures_of", "is_record", "svg"]

#: points a time record is thinned to in a figure
MAX_POINTS = 2000


def svg(fig: Figure, salt: str) -> str:
    """The figure as an ``<svg>`` element (no XML prolog), ids salted with ``salt``."""
    import matplotlib

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.hashsalt": salt, "svg.fonttype": "none"}):
        fig.savefig(buf, format="svg")
    text = buf.getvalue()
    text = text[text.index("<svg") :]
    text = re.sub(r"<metadata>.*?</metadata>", "", text, flags=re.S)
    # ids matplotlib does not salt (glyphs, line ids): prefix them all, and their references
    text = re.sub(r'id="([^"]+)"', rf'id="{salt}-\1"', text)
    text = re.sub(r"url\(#([^)]+)\)", rf"url(#{salt}-\1)", text)
    text = re.sub(r'xlink:href="#([^"]+)"', rf'xlink:href="#{salt}-\1"', text)
    return re.sub(r'<svg ([^>]*?)width="[^"]*" height="[^"]*"', r'<svg \1width="100%"', text, count=1)


def is_record(frame: pd.DataFrame) -> bool:
    """A time record (a column t and more rows than a table shows): drawn, not listed."""
    from fopidlab.runreport.collect import MAX_ROWS

    return "t" in frame.columns and len(frame) > MAX_ROWS


def _thin(frame: pd.DataFrame) -> pd.DataFrame:
    step = max(1, len(frame) // MAX_POINTS)
    return frame.iloc[::step]


def _record_by_point(frame: pd.DataFrame, title: str, axes: list[str]) -> Figure:
    """A sweep's stacked records: y (and r) against t, one curve per point."""
    fig = new_figure(size=(8.0, 3.6))
    ax = fig.axes[0]
    for key, g in list(frame.groupby(axes, sort=False))[:12]:
        label = ", ".join(
            f"{a}={v}" for a, v in zip(axes, key if isinstance(key, tuple) else (key,), strict=True)
        )
        f = _thin(g)
        ax.plot(f["t"], f["y"] if "y" in f.columns else f.iloc[:, -1], lw=1, label=label)
    ax.set_xlabel("t [s]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    ax.set_title(title, fontsize=10)
    return fig


def _record(frame: pd.DataFrame, title: str) -> Figure:
    f = _thin(frame)
    top = [c for c in ("r", "y") if c in f.columns]
    bottom = [c for c in ("u", "v") if c in f.columns]
    other = [c for c in f.columns if c not in ("t", "e", *top, *bottom)]
    fig = new_figure(2 if bottom else 1, size=(8.0, 5.0 if bottom else 3.2))
    for c in top + other[:4]:
        fig.axes[0].plot(f["t"], f[c], "k--" if c == "r" else "-", lw=1, label=c)
    for c in bottom:
        fig.axes[-1].plot(f["t"], f[c], lw=1, label=c)
    fig.axes[-1].set_xlabel("t [s]")
    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.axes[0].set_title(title, fontsize=10)
    return fig


def _statistics(results: pd.DataFrame) -> Figure:
    """The best cost of every run per optimizer (and cost, box): the spread the statistics test."""
    fig = new_figure(size=(8.0, 4.0))
    ax = fig.axes[0]
    keys = [k for k in ("bounds", "cost", "optimizer") if k in results.columns]
    groups = list(results.groupby(keys)) if keys else [("all", results)]
    data = [g["best_cost"].to_numpy(dtype=float) for _, g in groups]
    labels = [" ".join(map(str, k)) if isinstance(k, tuple) else str(k) for k, _ in groups]
    ax.boxplot(data, showmeans=True)
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right", fontsize=7)
    for i, d in enumerate(data, start=1):
        ax.plot(np.full(d.size, i), d, "k.", ms=3)
    ax.set_ylabel("best cost per run")
    ax.grid(True, alpha=0.3)
    ax.set_title("best cost over the repeats", fontsize=10)
    return fig


def _sweep(frame: pd.DataFrame, axes: list[str]) -> Figure | None:
    from pandas.api.types import is_numeric_dtype

    axis = next((a for a in axes if a in frame.columns and is_numeric_dtype(frame[a])), None)
    if axis is None or len(frame) < 2:
        return None
    cols = [c for c in frame.columns if c != axis and c not in axes and is_numeric_dtype(frame[c])]
    cols = [c for c in cols if frame[c].notna().any() and frame[c].nunique() > 1][:6]
    if not cols:
        return None
    fig = new_figure(len(cols), size=(8.0, 1.8 * len(cols) + 0.8))
    f = frame.sort_values(axis)
    for ax, c in zip(fig.axes, cols, strict=True):
        ax.plot(f[axis], f[c], "o-", ms=4)
        ax.set_ylabel(c, fontsize=7)
        ax.grid(True, alpha=0.3)
    fig.axes[-1].set_xlabel(axis)
    fig.axes[0].set_title("the sweep's overview along its first axis", fontsize=10)
    return fig


def _candidates(frame: pd.DataFrame, nominal: float | None) -> Figure:
    """A diagnosis's candidates: held-out fit of each extension (green: significant)."""
    import json

    def label(row: Any) -> str:
        try:
            ext = " + ".join(json.loads(row["extension"]))
        except (TypeError, ValueError):
            ext = str(row["extension"])
        return ext + (", re-fitted" if row.get("refit") is True else "")

    f = frame.head(30)
    fig = new_figure(size=(8.0, 0.22 * len(f) + 1.4))
    ax = fig.axes[0]
    sig = f["significant"] if "significant" in f.columns else [False] * len(f)
    colors = ["tab:green" if s is True or s == "True" else "tab:gray" for s in sig]
    ax.barh(range(len(f)), f["fit_heldout"].to_numpy(dtype=float), color=colors)
    ax.set_yticks(range(len(f)), [label(r) for _, r in f.iterrows()], fontsize=7)
    if nominal is not None:
        ax.axvline(nominal, color="k", ls="--", lw=1, label=f"nominal {nominal:.1f} %")
        ax.legend(loc="lower right", fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("held-out fit [%] (green: significant)")
    ax.grid(True, axis="x", alpha=0.3)
    return fig


def figures_of(run: RunFolder, prefix: str) -> list[tuple[str, str]]:
    """(caption, inline SVG) of every figure the report draws for ``run``."""
    t = run.tables
    figs: list[tuple[str, Any]] = []
    if run.kind == "tuning":
        if "convergence" in t and {"run_id", "iteration", "best_cost"} <= set(t["convergence"].columns):
            conv = convergence_figure(t["convergence"], t.get("results"))
            figs.append(("convergence: best cost per iteration", conv))
        if "results" in t and "best_cost" in t["results"].columns:
            figs.append(("statistics: best cost of every run", _statistics(t["results"])))
    if run.kind == "sweep" and "overview" in t:
        fig = _sweep(t["overview"], list((run.marker.get("axes") or {}).keys()))
        if fig is not None:
            figs.append(("sweep: the overview table along the first axis", fig))
    cand = t.get("candidates")
    if run.kind == "diagnose" and cand is not None and {"extension", "fit_heldout"} <= set(cand.columns):
        before = run.marker.get("fit_before")
        nominal = float(before) if isinstance(before, (int, float)) else None
        figs.append(("diagnosis: held-out fit of every candidate extension", _candidates(cand, nominal)))
    axes = [a for a in (run.marker.get("axes") or {}) if run.kind == "sweep"]
    for name, frame in t.items():
        if not is_record(frame):
            continue
        by = [a for a in axes if a in frame.columns]
        if by:
            caption = f"sweep: {name}.csv, one curve per point"
            figs.append((caption, _record_by_point(frame, f"{name} per point", by)))
        else:
            figs.append((f"{name}.csv ({len(frame)} samples)", _record(frame, name)))
    if run.kind in ("loop_shaping", "tables") and not figs:
        for name, frame in list(t.items())[:3]:
            figs.append((f"{name}.csv", table_figure(frame, title=name)))
    return [(caption, svg(fig, f"{prefix}f{i}")) for i, (caption, fig) in enumerate(figs)]


def comparison_figures(runs: list[RunFolder]) -> list[tuple[str, str]]:
    """Figures across runs: the convergence of every tuning run in one plot (each optimizer of each run)."""
    import pandas as pd

    parts, owners = [], []
    for i, r in enumerate(runs):
        conv, res = r.tables.get("convergence"), r.tables.get("results")
        if r.kind != "tuning" or conv is None or res is None or "optimizer" not in res.columns:
            continue
        label = f"{r.name} [{i + 1}]"
        parts.append(conv.assign(run_id=label + " " + conv["run_id"].astype(str)))
        owners.append(res.assign(run_id=label + " " + res["run_id"].astype(str),
                                 optimizer=label + " " + res["optimizer"].astype(str)))  # fmt: skip
    if len(parts) < 2:
        return []
    fig = convergence_figure(pd.concat(parts, ignore_index=True), pd.concat(owners, ignore_index=True))
    fig.axes[0].set_title("convergence of every tuning run (mean over repeats, min-max)", fontsize=10)
    return [("side by side: convergence of the tuning runs", svg(fig, "cmpf0"))]
