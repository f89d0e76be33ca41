"""Study runners: what ``fopidlab run CONFIG`` does for each ``study:`` of a config, and their registry.

One module per study (``fopidlab/studies/<name>.py``), each defining a :class:`~fopidlab.studies.base.Study`
subclass, which registers itself when its module is imported (``Study.__init_subclass__``); a run returns a
:class:`~fopidlab.results.Result` (see :mod:`fopidlab.studies.base`). The registry is the explicit import
list below: adding a study is its module and one name there. :mod:`fopidlab.config` imports this package, so
a config loaded through it knows every study (the configuration package itself knows none).
"""

from __future__ import annotations

# the registry: each module defines its Study subclass (or, backends, the runner section) on import
from fopidlab.studies import (  # noqa: F401
    analyze,
    backends,
    commands,
    diagnose,
    incubator,
    loop_shaping,
    simulate,
    sweep,
    tuning_study,
)
from fopidlab.studies.base import STUDIES, Outputs, Progress, Result, Study, get_study, run_study

__all__ = ["STUDIES", "Outputs", "Progress", "Result", "Study", "get_study", "run_study"]
