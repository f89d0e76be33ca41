"""The tuning study's runner as seen from below the study layer: a registry of one function.

:mod:`fopidlab.diagnosis.retune` re-tunes a controller with the tuning study (``study: tuning``: its
results.csv and resumable parts under ``DIR/retune/``), but the diagnosis sits below the studies and must
not import them (that was the import circle diagnosis -> studies.tuning_study -> ... -> diagnosis). So the
runner is passed in: :func:`fopidlab.diagnosis.retune.retune_on` takes ``tune=``, and when none is given
uses the one the tuning study registered here when it was imported (:func:`register_tuner`) -- which it
always is by then, since the retune config (``study: tuning``) is loaded through the study registry.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

    from fopidlab.configuration.document import Config

__all__ = ["Tuner", "register_tuner", "registered_tuner"]

#: ``tune(config, out_dir)`` -> the tuning study's results table (one row per run: status, best_cost, gains)
Tuner = Callable[["Config", "Path | None"], "pd.DataFrame"]

_TUNERS: dict[str, Tuner] = {}


def register_tuner(tune: Tuner) -> None:
    """Make ``tune`` the runner a re-tune uses when it is given none (the tuning study calls this)."""
    _TUNERS["tuning"] = tune


def registered_tuner() -> Tuner | None:
    """The registered runner (None: the tuning study was never imported)."""
    return _TUNERS.get("tuning")
