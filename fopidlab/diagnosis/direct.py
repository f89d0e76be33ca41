"""A closed-loop record diagnosed *directly*: the plant driven by the measured controller output
(``diagnose.closed_loop: direct``).

By default a closed-loop record is replayed as the loop it is (the model's controller on the measured
reference, :mod:`fopidlab.diagnosis.replay`), and the effects that sit in the feedback path without an
engine element -- Coulomb / Stribeck friction (a second feedback from the velocity), the sensor's maps and
the nonparametric static maps -- are not tried there. But where the record holds the controller's output
``u`` (the plant's input, before the model's actuator chain), the plant's own input-output relation
``u -> y`` holds whatever closed the loop: the *direct approach* of closed-loop identification (Ljung,
*System Identification*, 2nd ed., sec. 13.4; Forssell & Ljung 1999). The record is then diagnosed as an
open-loop record of the plant (its chain kept in front), so every plant-side and sensor-side effect of the
catalogue is tried, the static maps are fitted, and several records combine as open-loop ones.

What the direct approach costs (the same references): with feedback the measured input is correlated with
past noise, so an output-error fit is consistent only where the noise model is right or the noise small;
the diagnosis fits a noise model to every residual (:mod:`fopidlab.diagnosis.noise`), and the seeded test
(tests/test_diagnosis_closed_direct.py) has a noise of 1-3 % of the output's spread. The controller is not
re-tuned from a direct diagnosis (the effects it finds have no place in the engine's loop).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from fopidlab.diagnosis.data import Data
from fopidlab.errors import ConfigError
from fopidlab.sim.engine import Loop


def plant_record(nominal: Loop, data: Data) -> tuple[Loop, Data]:
    """The plant of ``nominal`` (its actuator chain in front, no controller) and the closed-loop record
    ``data`` as an open-loop record of it: input the measured controller output ``u``. A record without
    ``u`` is refused (one line naming the column)."""
    if data.u is None:
        raise ConfigError(
            f"{data.source}: diagnose.closed_loop: direct needs the measured controller output (column u), "
            "which the record does not have"
        )
    return Loop(nominal.plant, nonlinearities=list(nominal.nonlinearities)), dataclasses.replace(
        data, kind="open", r=None
    )


def as_direct(diag: Any) -> Any:
    """The diagnosis of :func:`plant_record`'s record, its first step saying how it was made."""
    diag.steps.insert(
        0,
        "closed-loop record diagnosed directly (diagnose.closed_loop: direct): the plant driven by the "
        "measured controller output u, as an open-loop record (the direct approach of closed-loop "
        "identification); the controller is not re-tuned",
    )
    return diag
