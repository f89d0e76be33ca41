"""Study runners: what ``fopidlab run CONFIG`` does for each ``study:`` of a config.

One module per study (``fopidlab/studies/<name>.py``), each defining a :class:`~fopidlab.studies.base.Study`
subclass; a run returns a :class:`~fopidlab.studies.base.Result` (see :mod:`fopidlab.studies.base`). The
config loader imports a study's module the first time a config names it, so nothing here has to be imported
first.
"""

from __future__ import annotations

from fopidlab.studies.base import STUDIES, Outputs, Progress, Result, Study, get_study, run_study

__all__ = ["STUDIES", "Outputs", "Progress", "Result", "Study", "get_study", "run_study"]
