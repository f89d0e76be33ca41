"""Studies and their results: what ``fopidlab run CONFIG`` does, as a library.

A study is a :class:`Study` subclass in a module ``fopidlab/studies/<name>.py``: its ``name`` (the config's
``study:``), its config ``sections`` (top-level section name -> parser) and :meth:`Study.compute`. Defining
the subclass registers it, here (:data:`STUDIES`) and with the config loader
(:func:`fopidlab.config.register_study`); the config loader imports ``fopidlab.studies.<name>`` itself the
first time it meets ``study: <name>`` (:func:`fopidlab.config.study_sections`), so a config loads whatever
was imported before. Adding a study is one module here; nothing else changes.

A run returns a :class:`Result`: everything it computed, in memory -- ``tables`` (name -> DataFrame),
``summary`` (the plain-data headline ``fopidlab run`` prints) and its files, held as rendered text or as
figures still to draw (:class:`Outputs`) until :meth:`Result.write` puts them in a folder. So
``study.run(config, out_dir)`` is the CLI (compute, then write the files of today), ``study.run(config)``
the Python API (nothing written). The library never prints.
"""

from __future__ import annotations

import importlib
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from fopidlab.config import (
    STUDY_PACKAGE,
    STUDY_SECTIONS,
    Config,
    LoopBuilder,
    SectionParser,
    register_study,
    study_sections,
)
from fopidlab.errors import ConfigError
from fopidlab.io import atomic_write, note_provenance
from fopidlab.text import plain_lines

if TYPE_CHECKING:  # pandas is imported by the studies only when a table is built
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = [
    "RESULT",
    "STUDIES",
    "Outputs",
    "Progress",
    "Result",
    "RowsResult",
    "Study",
    "get_study",
    "run_study",
]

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


# --------------------------------------------------------------------------------------------------------
# studies
# --------------------------------------------------------------------------------------------------------

#: study name -> its Study class (filled as the study modules are imported)
STUDIES: dict[str, type[Study]] = {}
#: top-level section -> the Study class that runs a config's study under it (``sweep``)
WRAPPERS: dict[str, type[Study]] = {}


class Study(ABC):
    """One ``study:`` of a config. A subclass sets ``name`` and ``sections`` and implements :meth:`compute`
    (or :meth:`run`, when its computation itself needs the output folder, e.g. to resume)."""

    name: ClassVar[str]
    sections: ClassVar[dict[str, SectionParser]] = {}
    #: a study that runs another one (``sweep``: the config's own study at every point of its ``sweep:``
    #: section): registered in :data:`WRAPPERS`, not as a ``study:`` of its own
    wraps: ClassVar[bool] = False

    #: the study's own loop builder (:func:`fopidlab.config.register_study`'s ``loop``); None: the config's
    build_loop: ClassVar[LoopBuilder | None] = None

    #: the names of the tables the study's result holds (:attr:`Result.tables`; a sweep stacks them into its
    #: long tables): a sweep's ``sweep.tables`` is checked against them when the config is loaded (a typo
    #: found with its file:line before any point runs). None: not declared (the names depend on the
    #: config), checked on the sweep's first point instead.
    table_names: ClassVar[tuple[str, ...] | None] = None

    @staticmethod
    def check(config: Config) -> None:
        """Check the whole loaded config (its sections against the loop) at load time; raise ConfigError
        messages that start with the field (see :func:`fopidlab.config.register_study`). Default: none."""
        return None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__ and cls.wraps:
            WRAPPERS[cls.name] = cls
        elif "name" in cls.__dict__:
            register_study(cls.name, cls.sections, _with_sweep_check(cls), cls.build_loop)
            STUDIES[cls.name] = cls

    @classmethod
    def check_config(cls, config: Config, study: type[Study]) -> None:
        """A wrapper's load-time check of a config of ``study`` it runs (default: none)."""
        return None

    @abstractmethod
    def compute(self, config: Config, *, jobs: int, quick: bool, progress: Progress | None) -> Result:
        """Compute the study (silently, writing nothing)."""

    def run(
        self,
        config: Config,
        out_dir: str | Path | None = None,
        jobs: int = 1,
        quick: bool = False,
        progress: Progress | None = None,
    ) -> Result:
        """Compute and, given ``out_dir``, write the result's files there."""
        result = self.compute(config, jobs=jobs, quick=quick, progress=progress)
        if out_dir is not None:
            result.write(out_dir)
        return result


def _note(result: Result, out_dir: str | Path | None, t0: float) -> None:
    """The run's seeds and wall time for the folder's ``provenance.json``
    (:func:`fopidlab.io.note_provenance`)."""
    if out_dir is not None:
        note_provenance(out_dir, seeds=result.seeds(), wall_s=time.perf_counter() - t0)


def _with_sweep_check(cls: type[Study]) -> Callable[[Config], None]:
    """The load-time check of ``cls``'s configs: the study's own :meth:`Study.check`, then, for a config
    with a ``sweep`` section, its ``sweep.tables`` against the tables the study declares
    (:attr:`Study.table_names`; the sweep's module does it, imported on first use like the runner)."""

    def check(config: Config) -> None:
        cls.check(config)
        if config.sweep is not None and config.sweep.tables:
            _wrapper("sweep").check_config(config, cls)

    return check


def get_study(name: str) -> Study:
    """The study ``name`` (its module imported if needed)."""
    study_sections(name)
    cls = STUDIES.get(name)
    if cls is None:
        known = ", ".join(sorted(set(STUDIES) & set(STUDY_SECTIONS)))
        raise ConfigError(f"study: {name!r} has no runner (runnable: {known})")
    return cls()


def run_study(config: Config, out_dir: str | Path | None = None, **options: Any) -> Result:
    """Run the study ``config.study`` names; ``options`` (``jobs``, ``quick``, ``progress``) as
    :meth:`Study.run`."""
    jobs = options.get("jobs", 1)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"--jobs: must be an integer >= 1, got {jobs!r}")
    study = get_study(config.study)
    if config.sweep is not None:
        study = _wrapper("sweep")(study)  # type: ignore[call-arg]  # a wrapper takes the study it runs
    t0 = time.perf_counter()
    result = study.run(config, out_dir, **options)
    _note(result, out_dir, t0)
    return result


def _wrapper(section: str) -> type[Study]:
    """The Study class that runs a config's study under ``section`` (its module ``fopidlab.studies.<section>``
    imported on first use, the way the config loader imports a study's module)."""
    if section not in WRAPPERS:
        importlib.import_module(f"{STUDY_PACKAGE}.{section}")
    return WRAPPERS[section]
