"""Result objects: what every study and command returns, below the layers that compute them.

A run returns a :class:`Result`: everything it computed, in memory -- ``tables`` (name -> DataFrame),
``summary`` (the plain-data headline ``fopidlab run`` prints) and its files, held as rendered text or as
figures still to draw (:class:`Outputs`) until :meth:`Result.write` puts them in a folder. They live here,
not in :mod:`fopidlab.studies.base` (which re-exports them), so that data objects such as
:mod:`fopidlab.frequency` and :mod:`fopidlab.loopdata` can be results without importing the study layer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fopidlab.io import atomic_write
from fopidlab.text import plain_lines

if TYPE_CHECKING:  # pandas is imported by the studies only when a table is built
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = ["RESULT", "Draw", "Outputs", "Progress", "Result", "RowsResult"]

Progress = Callable[[int, int, str], None]
"""``progress(done, total, label)``: what a long study reports as it goes (the CLI draws a bar with it)."""

Draw = Callable[[Path], None]
"""A figure still to draw: ``draw(path)`` renders it into ``path``."""


# --------------------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------------------


class Outputs:
    """A result's files before they are written: relative name -> text, or a figure to draw at write time
    (figures cost a simulation or a plot each: nothing is drawn for a result that is never written)."""

    def __init__(self) -> None:
        self._files: dict[str, str | Draw] = {}

    def add_text(self, name: str, text: str) -> None:
        self._files[name] = text

    def add_figure(self, name: str, draw: Draw) -> None:
        self._files[name] = draw

    def names(self) -> list[str]:
        return list(self._files)

    def text(self, name: str) -> str:
        """The content of a text file (KeyError for a figure or an unknown name)."""
        item = self._files[name]
        if not isinstance(item, str):
            raise KeyError(f"{name} is a figure, not a text file")
        return item

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write every file under ``out_dir`` (text atomically), in the order they were added."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        written = []
        for name, item in self._files.items():
            path = out / name
            path.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(item, str):
                atomic_write(path, item)
            else:
                item(path)
            written.append(path)
        return written


RESULT = {"kw_only": True, "repr": False, "eq": False}
"""The flags every result dataclass spells out literally in ``@dataclass(...)`` (a type checker reads only
literal flags, not ``**RESULT``): keyword fields (a subclass adds its own after the defaults
here), the short :meth:`Result.__repr__`, identity equality (the fields hold DataFrames and arrays)."""


@dataclass(kw_only=True, repr=False, eq=False)
class Result:
    """What a study or a command computed. ``summary`` is plain data (JSON-able); ``write(out_dir)`` writes
    the files and records them in ``files`` (and the folder in ``out_dir``); ``summary_lines()`` is what the
    CLI prints."""

    summary: dict[str, Any]
    outputs: Outputs = field(default_factory=Outputs)
    files: list[str] = field(default_factory=list)
    out_dir: Path | None = None

    @property
    def tables(self) -> dict[str, pd.DataFrame]:
        """Name -> DataFrame of the result's tables (the CSV files it writes, as data)."""
        return {}

    def to_frame(self) -> pd.DataFrame:
        """The result's main table (the first of :attr:`tables`)."""
        tables = self.tables
        if not tables:
            raise ValueError(f"{type(self).__name__} has no tables")
        return next(iter(tables.values()))

    def plot(self) -> Figure:
        """A matplotlib figure of the result (not shown; made outside pyplot). This default draws the main
        table's numeric columns (:func:`fopidlab.plotting.table_figure`); a result with a picture of its
        own (a response, a convergence, a Bode plot) overrides it."""
        from fopidlab.plotting import table_figure

        return table_figure(self.to_frame(), title=str(self.summary.get("name", "")))

    def write(self, out_dir: str | Path) -> list[str]:
        """Write the result's files under ``out_dir``; return (and remember in ``files``) their paths."""
        self.out_dir = Path(out_dir)
        self.files = [str(p) for p in self.outputs.write(self.out_dir)]
        return self.files

    def summary_lines(self) -> list[str]:
        """Human-readable lines (``fopidlab run`` prints them)."""
        return plain_lines(self.summary)

    def seeds(self) -> Any:
        """The seeds the run used, plain data for its ``provenance.json`` (None: deterministic); a result
        of a stochastic study overrides it."""
        return None

    def failures(self) -> dict[str, int]:
        """Failed runs of a study, reason -> count (empty: none failed); ``fopidlab run`` exits with code 3
        and prints them when there are any."""
        return {}

    def __repr__(self) -> str:
        keys = ", ".join(self.tables) if type(self).tables is not Result.tables else ""
        return f"<{type(self).__name__} {self.summary.get('name', '')!s} tables: {keys or '-'}>"


@dataclass(kw_only=True, repr=False, eq=False)
class RowsResult(Result):
    """A result whose tables are lists of row dicts (a study's long-format CSV files, by name)."""

    rows: dict[str, list[dict[str, Any]]]

    @property
    def tables(self) -> dict[str, pd.DataFrame]:
        import pandas as pd

        return {name: pd.DataFrame(rows) for name, rows in self.rows.items()}
