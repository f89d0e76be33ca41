"""The study registry of the config loader: :data:`STUDY_SECTIONS` maps a study name to the extra top-level
sections it accepts (section name -> parser ``(value, path) -> parsed``; the parsed sections end up in
:attr:`Config.sections`), with its whole-config check and its own loop builder.

The studies (``fopidlab/studies/<name>.py``) register themselves with :func:`register_study` when imported,
and :mod:`fopidlab.studies` imports every one of them (the explicit list there): this package knows no
study, the studies depend on it, never the reverse. :mod:`fopidlab.config` (the public entry) imports
:mod:`fopidlab.studies`, so a config loaded through it knows every study.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from fopidlab.sim.engine import Loop

if TYPE_CHECKING:
    from fopidlab.configuration.document import Config




# --------------------------------------------------------------------------------------------------------
# studies and the top level
# --------------------------------------------------------------------------------------------------------

SectionParser = Callable[[Any, str], Any]
ConfigCheck = Callable[["Config"], None]

#: study name -> {extra top-level section name -> parser(value, path) -> parsed value}
STUDY_SECTIONS: dict[str, dict[str, SectionParser]] = {}
#: study name -> a check of the whole loaded config (its sections against the loop), run at load time
STUDY_CHECKS: dict[str, ConfigCheck] = {}
#: study name -> its own way to build the loop, given the config's (``study: diagnose`` keeps an ARX plant
#: that has no continuous equivalent, which it runs as a difference equation)
LoopBuilder = Callable[[dict, Callable[[dict], Loop]], Loop]
STUDY_LOOPS: dict[str, LoopBuilder] = {}
DEFAULT_STUDY = "simulate"

COMMON_KEYS = ("name", "description", "study", "plant", "nonlinearity", "controller", "simulation", "sweep")


def register_study(
    name: str,
    sections: dict[str, SectionParser] | None = None,
    check: ConfigCheck | None = None,
    loop: LoopBuilder | None = None,
) -> None:
    """Make ``study: <name>`` valid, with its extra top-level sections and their parsers.

    A parser receives the section's value (a :class:`LineDict` for a mapping) and its path, returns the
    parsed value (stored in :attr:`Config.sections`) and raises :class:`ConfigError` messages that start
    with the offending field (``tuning.iterations: must be ...``); the line is added for it. ``check``
    (optional) receives the built :class:`Config`, for what a section alone cannot tell (a bound against
    the controller's parameters, a horizon against ``simulation.dt``): its errors get their line too, so
    they surface when the config is loaded, not inside a worker. ``loop`` (optional) builds the study's
    loop from the document and the config's own builder (which it may call).
    """
    clash = set(sections or {}) & set(COMMON_KEYS)
    if clash:
        raise ValueError(f"study {name!r}: sections {sorted(clash)} are common keys")
    STUDY_SECTIONS[name] = dict(sections or {})
    if check is None:
        STUDY_CHECKS.pop(name, None)
    else:
        STUDY_CHECKS[name] = check
    if loop is None:
        STUDY_LOOPS.pop(name, None)
    else:
        STUDY_LOOPS[name] = loop


def study_sections(name: str) -> dict[str, SectionParser] | None:
    """The sections of ``study: <name>``, None for an unknown study (or one whose module was not imported:
    :mod:`fopidlab.studies` imports them all)."""
    return STUDY_SECTIONS.get(name)


def known_studies() -> list[str]:
    """Every registered study name."""
    return sorted(STUDY_SECTIONS)
