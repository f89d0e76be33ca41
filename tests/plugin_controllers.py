"""A controller plugged in from outside the package, for the tests of the controller interface: it declares
only what :class:`fopidlab.models.controllers.Controller` asks for (type_name, param_names,
population_modes) and names its parameters unlike kp..mu."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from fopidlab.models.controllers import Controller, ModeSet


@dataclass
class IdealPI(Controller):
    """Kc (1 + 1 / (Ti s)), the ideal (ISA) PI."""

    Kc: float = 1.0
    Ti: float = 1.0
    type_name: ClassVar[str] = "ideal_pi"
    param_names: ClassVar[tuple[str, ...]] = ("Kc", "Ti")

    def population_modes(self, thetas: np.ndarray) -> ModeSet:
        th = np.atleast_2d(np.asarray(thetas, dtype=float))
        kc, ti = th[:, 0], th[:, 1]
        poles = np.zeros((th.shape[0], 1), complex)  # the integrator, weight Kc / Ti
        return ModeSet(poles, (kc / ti)[:, None].astype(complex), np.ones_like(poles, bool), kc, 0.0 * kc)
