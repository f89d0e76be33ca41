"""fopidlab.io.save_figure lays a figure out once: the same file as matplotlib's own ``savefig`` (which lays
it out in a draw with rendering disabled and again while drawing), with one draw instead of two."""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from matplotlib.layout_engine import ConstrainedLayoutEngine

from fopidlab.io import save_figure
from fopidlab.plotting import convergence_figure, new_figure, table_figure


def _record_figure() -> Figure:
    """Two stacked axes of records (shared x, legends at 'best', a log axis, a suptitle): the
    layout-sensitive parts of the diagnosis' and the loop analysis' figures."""
    fig = new_figure(2, 1, size=(9.0, 6.5))
    t = np.linspace(0.0, 20.0, 2_001)
    a1, a2 = fig.axes
    a1.plot(t, np.sin(t), label="measured")
    a1.plot(t, 1e3 * np.cos(t), label="model")
    a1.set_ylabel("y (rad)")
    a1.legend()
    a2.semilogy(t, 1.0 + np.exp(-t), label="|e|")
    a2.set_xlabel("t (s)")
    a2.legend(loc="best")
    fig.suptitle("a record and its model")
    return fig


def _table() -> Figure:
    frame = pd.DataFrame({"w": np.geomspace(0.1, 100.0, 50), "gain_db": np.linspace(20.0, -40.0, 50)})
    return table_figure(frame, title="a table's columns")


def _bars() -> Figure:
    rows = pd.DataFrame(
        {"optimizer": ["PSO", "GWO", "ALO"], "mean": [0.1, 0.2, 0.15], "std": [0.01, 0.0, 0.2]}
    )
    return table_figure(rows, title="text-indexed rows")


def _convergence() -> Figure:
    conv = pd.DataFrame(
        {"run_id": np.repeat(["a", "b"], 30), "iteration": np.tile(np.arange(30), 2),
         "best_cost": np.concatenate([np.geomspace(1.0, 0.01, 30), np.geomspace(2.0, 0.02, 30)])}
    )  # fmt: skip
    return convergence_figure(conv)


FIGURES = {"record": _record_figure, "table": _table, "bars": _bars, "convergence": _convergence}


@pytest.mark.parametrize("name", list(FIGURES))
@pytest.mark.parametrize("dpi", [110, 60])
def test_save_figure_writes_the_bytes_savefig_writes(tmp_path, name, dpi):
    mine, theirs = FIGURES[name](), FIGURES[name]()
    save_figure(mine, tmp_path / "f.png", dpi=dpi)
    buf = io.BytesIO()
    theirs.savefig(buf, format="png", dpi=dpi)
    assert (tmp_path / "f.png").read_bytes() == buf.getvalue()
    # the engine is back: a later save of the same figure lays it out again as before
    assert isinstance(mine.get_layout_engine(), ConstrainedLayoutEngine)


def _draws(fig: Figure, save) -> int:
    calls = []
    draw = fig.draw

    def counting(renderer):
        calls.append(renderer)
        return draw(renderer)

    fig.draw = counting  # type: ignore[method-assign]
    save(fig)
    return len(calls)


def test_save_figure_draws_once_where_savefig_draws_twice(tmp_path):
    assert _draws(_record_figure(), lambda f: f.savefig(io.BytesIO(), format="png", dpi=80)) == 2
    assert _draws(_record_figure(), lambda f: save_figure(f, tmp_path / "f.png", dpi=80)) == 1
    # a vector format, measured by its own renderer, is left to matplotlib (two draws, the same file)
    assert _draws(_record_figure(), lambda f: save_figure(f, tmp_path / "f.svg")) == 2


def test_rcparams_that_give_an_engine_back_leave_the_save_to_matplotlib(tmp_path):
    """With ``figure.constrained_layout.use`` set, switching the engine off would give the figure a new
    one: save_figure then saves as savefig does (two draws, the same bytes)."""
    import matplotlib

    with matplotlib.rc_context({"figure.constrained_layout.use": True}):
        assert _draws(_record_figure(), lambda f: save_figure(f, tmp_path / "f.png", dpi=80)) == 2
        buf = io.BytesIO()
        _record_figure().savefig(buf, format="png", dpi=80)
    assert (tmp_path / "f.png").read_bytes() == buf.getvalue()
