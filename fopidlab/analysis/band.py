"""The frequency band of a loop (:func:`frequency_band`): from its corner frequencies (the plant's poles,
zeros and delay, the controller's corners), widened while the loop gain is still above 0.3, or up to the
Nyquist frequency of a sampled controller. Used by the loop analysis (:mod:`fopidlab.analysis.loop_analysis`,
which re-exports it) and by :mod:`fopidlab.frequency` for a default grid.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, cast

import numpy as np

from fopidlab.analysis.margins import LoopGain, resolved_band_top
from fopidlab.models.plants import FractionalPlant
from fopidlab.sim.engine import Loop

if TYPE_CHECKING:
    from fopidlab.models.discrete import DiscreteFOPID

__all__ = ["frequency_band"]


def _corner_frequencies(loop: Loop) -> list[float]:
    """Frequencies where the loop's behaviour changes: the plant's poles and zeros, 1/L, and the controller's
    corners (ki/kp)^(1/lam) and (kp/kd)^(1/mu), these clipped to two decades around the plant's (an order
    like lam = 0.0058 puts its corner at 1e-130 rad/s, where nothing happens). The derivative filter N_F is
    left out: far above the crossovers it only bends a |L| that is already small."""
    if isinstance(loop.plant, FractionalPlant):  # its term corners and poles, not the realization's
        out = list(loop.plant.fotf().corner_frequencies())
    else:
        num, den = loop.plant.transfer_function()
        roots = np.concatenate([np.roots(num) if len(num) > 1 else [], np.roots(den) if len(den) > 1 else []])
        out = [float(abs(r)) for r in roots if abs(r) > 1e-12]
    if loop.plant.delay > 0:
        out.append(1.0 / loop.plant.delay)
    out = out or [1.0]
    lo, hi = 1e-2 * min(out), 1e2 * max(out)
    form = loop.controller.fopid_form()
    g = form.gains() if form is not None else {}
    kp, ki, kd = (abs(float(g.get(k, 0.0))) for k in ("kp", "ki", "kd"))
    lam, mu = float(g.get("lam", 1.0)), float(g.get("mu", 1.0))
    with np.errstate(over="ignore", divide="ignore"):
        if kp > 0 and ki > 0 and lam > 0:
            out.append(min(max((ki / kp) ** (1.0 / lam), lo), hi))
        if kp > 0 and kd > 0 and mu > 0:
            out.append(min(max((kp / kd) ** (1.0 / mu), lo), hi))
    return out


def frequency_band(loop: Loop, L: LoopGain | None = None) -> tuple[float, float]:
    """``(w_low, w_high)``: 1e-3 of the lowest corner frequency to 1e2 of the highest, widened by decades
    (up to 1e8 rad/s) while ``|L(j w_high)|`` is still above 0.3 (no gain crossover may lie beyond); for a
    sampled controller the top is just below the Nyquist frequency pi/T."""
    corners = _corner_frequencies(loop)
    lo, hi = 1e-3 * min(corners), 1e2 * max(corners)
    if loop.controller.sampled:
        nyq = math.pi / float(cast("DiscreteFOPID", loop.controller).T)
        return min(lo, 1e-3 * nyq), nyq * (1.0 - 1e-6)
    if L is not None:  # widened no further than the densest grid resolves the dead time's phase
        top = resolved_band_top(lo, float(loop.plant.delay))
        while hi < 1e8 and 10.0 * hi <= top and abs(complex(L(np.array([hi]))[0])) > 0.3:
            hi *= 10.0
    return lo, hi
