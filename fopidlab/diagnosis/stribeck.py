"""The Stribeck curve tried on top of Coulomb friction (issue 18, item 2: "and Stribeck, where the data
support it").

A Stribeck curve ``F(v) = sign(v) (Fc + (Fs - Fc) exp(-(v / vs)^2))`` (Armstrong-Helouvry, Dupont &
Canudas de Wit 1994, eq. 2.5) has three parameters where Coulomb friction has one, and on a record that
never slides slowly the two extra ones are not seen at all. So it is not a catalogue entry of its own
that competes with every other effect: it is a refinement of a Coulomb friction the fit has found
(:meth:`fopidlab.diagnosis.extensions.FrictionExt.after_fit`), kept only when

* the Coulomb friction (alone: not as the second effect of a pair, which is scored with one parameter)
  lowers the nominal model's held-out SSE by the minimum improvement, and
* the Stribeck curve beats the Coulomb level by the same F test on the prewhitened held-out errors that
  judges every effect, with its **two** extra parameters (``dF = Fs - Fc`` and ``vs``), the same minimum
  relative improvement, and a resolvable ``dF`` (2 % of the actuator's typical level), at most twice the
  Coulomb level (:data:`MAX_EXCESS`).

Otherwise plain Coulomb friction is reported. The effects the rest of the diagnosis sees are then three:
``friction`` (Fc), ``stribeck`` (Fs - Fc) and ``stribeck_velocity`` (vs); the engine simulates them by
the Stribeck operator in the friction loop's relay place (:mod:`fopidlab.diagnosis.friction`).

The fit: a batched grid (Fc below the Coulomb-only level, which averages the falling curve; dF and vs
over their ranges), then the fitter's joint Nelder-Mead refinement from the best points of a few distinct
Stribeck velocities (the fit-block SSE has local minima along the dF-vs ridge: one start from a grid of
seven velocities stopped at 14 times the truth's SSE on a seeded record). This module only calls the
fitter it is given (no import of :mod:`fopidlab.diagnosis.fit`, which imports the catalogue).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: the grid of the joint start: Fc and dF as fractions of the Coulomb-only level, vs geometric points over
#: its range (dF and vs trade off along a ridge -- a deeper, narrower dip -- so the grid is dense in both)
FC_FRACTIONS = (0.6, 0.8, 1.0)
DF_FRACTIONS = (0.2, 0.45, 0.8, 1.3)
VS_POINTS = 10
#: the joint refinement starts from the best grid point of this many distinct Stribeck velocities, on
#: records of up to :data:`MULTI_START_SAMPLES` samples; one start on longer ones (each evaluation simulates
#: the record at 40 sub-steps: three starts on a 2,000-sample backlash record, where the curve is tried and
#: rejected, cost 8 s of CPU; a long record also pins the curve down better)
STARTS = 3
MULTI_START_SAMPLES = 1000
#: the Nelder-Mead budget of each start (each evaluation one engine run of the friction loop)
REFINE_EVALS = 100
#: the grid's best must lower the Coulomb fit's fit-block SSE by this share of ``min_improvement`` for the
#: refinement to run: a curve that cannot come near the held-out test's threshold is not refined (a
#: backlash record, where Coulomb friction is a significant stand-in, paid 10 s of CPU for nothing)
PROMISE = 0.5
#: the largest static excess ``Fs - Fc`` as a multiple of the Coulomb level (Fs <= 3 Fc): the curve refines a
#: Coulomb friction, it does not replace it -- a tiny Coulomb level under a large narrow dip is another
#: shape (on a backlash record of tests/test_diagnosis.py, Fc 0.04 under Fs - Fc 0.25 "beat" Coulomb
#: friction alone); wide of the seeded records' 1.4-1.8
MAX_EXCESS = 2.0


def fit_stribeck(
    fitter: Any, effects: dict[str, float], vs_bounds: tuple[float, float]
) -> dict[str, float]:
    """``effects`` (a Coulomb level ``friction`` > 0 alone) refined by a Stribeck curve where the record
    supports it (module docstring), else ``effects`` unchanged. ``fitter`` is a
    :class:`fopidlab.diagnosis.fit.Fitter`; ``vs_bounds`` the Stribeck velocity's search range."""
    fc0 = float(effects["friction"])
    nominal = fitter.score({}, (math.inf, math.inf, None))
    coulomb = fitter.score(effects, nominal.ref, k=1)
    # no Coulomb friction to refine: its held-out SSE not lower by the minimum improvement. Not its F test
    # against the nominal: on a slow, step-shaped misfit (a PI loop's record diagnosed directly) the
    # nominal's own noise model predicts most of it and a Coulomb level removing 99 % of the held-out SSE
    # had p = 1 -- the known weakness of that test (docs/diagnosis.md); the curve's own test is below
    if not (math.isfinite(coulomb.rel_improvement) and coulomb.rel_improvement >= fitter.s.min_improvement):
        return effects
    lo, hi = vs_bounds
    vs_grid = np.geomspace(lo, hi, VS_POINTS)
    cands = [
        {**effects, "friction": a * fc0, "stribeck": b * fc0, "stribeck_velocity": float(v)}
        for a in FC_FRACTIONS
        for b in DF_FRACTIONS
        for v in vs_grid
    ]
    cands = [c for c in cands if c["stribeck"] <= MAX_EXCESS * c["friction"]]
    sse_fit, _, _ = fitter.evaluate(cands)
    promise = coulomb.sse_fit * (1.0 - PROMISE * fitter.s.min_improvement)
    if not np.any(np.isfinite(sse_fit)) or float(np.min(sse_fit)) >= promise:
        return effects
    # the best grid point of each Stribeck velocity, the STARTS best of those refined jointly
    per_vs: dict[float, int] = {}
    for i in np.argsort(np.where(np.isfinite(sse_fit), sse_fit, np.inf)):
        per_vs.setdefault(cands[int(i)]["stribeck_velocity"], int(i))
    n_starts = STARTS if fitter.y.size <= MULTI_START_SAMPLES else 1
    starts = sorted(per_vs.values(), key=lambda i: float(sse_fit[i]))[:n_starts]
    found = [fitter.refine(cands[i], max_evals=REFINE_EVALS) for i in starts]
    sse_found, _, _ = fitter.evaluate(found)
    best = found[int(np.argmin(sse_found))]
    if not 0.0 < best.get("stribeck", 0.0) <= MAX_EXCESS * best["friction"]:
        return effects
    c = fitter.score(best, coulomb.ref, base=("friction",), k=2)
    return best if c.significant else effects
