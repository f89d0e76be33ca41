"""Figures for ``plot()`` methods: matplotlib figures made outside pyplot's global state (nothing to close,
safe in threads and headless), and a generic picture of a table.

matplotlib is imported when a figure is made (it is slow to import; ``import fopidlab`` needs none).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = ["convergence_figure", "new_figure", "table_figure"]


def new_figure(rows: int = 1, cols: int = 1, size: tuple[float, float] = (8.0, 6.0)) -> Figure:
    """A figure with ``rows x cols`` axes (x shared down a column), in ``fig.axes`` row by row."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, constrained_layout=True)
    fig.subplots(rows, cols, sharex="col" if rows > 1 else False, squeeze=False)
    return fig


def table_figure(frame: pd.DataFrame, title: str = "", max_series: int = 8) -> Figure:
    """The numeric columns of ``frame`` against its first numeric column (a bar chart for a one-row or
    text-indexed table): the default ``plot()`` of a result without a picture of its own."""
    import numpy as np
    from pandas.api.types import is_bool_dtype, is_numeric_dtype

    fig = new_figure(size=(8.0, 4.5))
    ax = fig.axes[0]
    numeric = [c for c in frame.columns if is_numeric_dtype(frame[c]) and not is_bool_dtype(frame[c])]
    if not numeric:
        ax.text(0.5, 0.5, "no numeric column", ha="center", va="center", transform=ax.transAxes)
    elif len(frame) > 1 and len(numeric) > 1 and frame[numeric[0]].is_monotonic_increasing:
        x = frame[numeric[0]]
        for c in numeric[1 : 1 + max_series]:
            ax.plot(x, frame[c], label=str(c))
        ax.set_xlabel(str(numeric[0]))
        ax.legend(loc="best", fontsize=8)
    else:
        cols = numeric[:max_series]
        labels = [str(i) for i in range(len(frame))]
        text = [c for c in frame.columns if c not in numeric]
        if text:
            labels = [" ".join(str(v) for v in row) for row in frame[text[:2]].itertuples(index=False)]
        width = 0.8 / len(cols)
        pos = np.arange(len(frame))
        for i, c in enumerate(cols):
            ax.bar(pos + i * width, frame[c].to_numpy(dtype=float), width, label=str(c))
        ax.set_xticks(pos + 0.4 - width / 2, labels, rotation=30, ha="right", fontsize=7)
        ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def convergence_figure(frame: pd.DataFrame, results: pd.DataFrame | None = None) -> Figure:
    """A tuning study's convergence (columns run_id, iteration, best_cost): the mean best cost per
    iteration of each optimizer over its runs (``results`` maps run_id to optimizer), a min-max band."""
    fig = new_figure(size=(8.0, 4.0))
    ax = fig.axes[0]
    opt = None
    if results is not None and {"run_id", "optimizer"} <= set(results.columns):
        opt = dict(zip(results["run_id"], results["optimizer"], strict=False))
    frame = frame.assign(group=frame["run_id"].map(opt) if opt else frame["run_id"])
    for name, g in frame.groupby("group"):
        stats = g.groupby("iteration")["best_cost"].agg(["mean", "min", "max"])
        ax.plot(stats.index, stats["mean"], label=str(name))
        ax.fill_between(stats.index, stats["min"], stats["max"], alpha=0.2)
    positive = bool((frame["best_cost"] > 0).all())
    if positive:
        ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("best cost (mean, min-max)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("convergence", fontsize=10)
    return fig
