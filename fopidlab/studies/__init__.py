"""Study runners: what ``fopidlab run CONFIG`` does for each ``study:`` of a config.

:data:`RUNNERS` maps a study name to ``runner(config, out_dir, jobs, quick) -> summary dict``. A runner is
silent (no printing): it writes its files under ``out_dir`` and returns a JSON-serialisable summary, which the
CLI prints. A new study is one module in this package that registers its config sections
(:func:`fopidlab.config.register_study`) and its runner (:func:`register_runner`), plus one import line at
the bottom of this file.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fopidlab.config import STUDY_SECTIONS, Config
from fopidlab.errors import ConfigError

__all__ = ["RUNNERS", "Runner", "register_runner", "run_study"]

Runner = Callable[[Config, Path, int, bool], dict[str, Any]]

RUNNERS: dict[str, Runner] = {}


def register_runner(name: str, runner: Runner) -> None:
    """Register the runner of ``study: <name>`` (its config sections go to ``config.register_study``)."""
    RUNNERS[name] = runner


def run_study(
    config: Config,
    out_dir: Path,
    jobs: int = 2,
    quick: bool = False,
    progress: Callable[[int, int, str], None] | None = None,
) -> dict[str, Any]:
    """Dispatch on ``config.study``. ``progress(done, total, label)`` reaches the runners that report
    progress (they take a ``progress`` keyword); the library never prints."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"--jobs: must be an integer >= 1, got {jobs!r}")
    runner = RUNNERS.get(config.study)
    if runner is None:
        known = ", ".join(sorted(set(RUNNERS) & set(STUDY_SECTIONS)))
        raise ConfigError(f"study: {config.study!r} has no runner (runnable: {known})")
    if progress is not None and "progress" in inspect.signature(runner).parameters:
        return runner(config, Path(out_dir), jobs, quick, progress=progress)
    return runner(config, Path(out_dir), jobs, quick)


# Study modules register themselves on import.
from fopidlab.studies import diagnose as _diagnose  # noqa: E402, F401
from fopidlab.studies import incubator as _incubator  # noqa: E402, F401
from fopidlab.studies import limit_cycle as _limit_cycle  # noqa: E402, F401
from fopidlab.studies import loop_shaping as _loop_shaping  # noqa: E402, F401
from fopidlab.studies import simulate as _simulate  # noqa: E402, F401
from fopidlab.studies import tuning as _tuning  # noqa: E402, F401
