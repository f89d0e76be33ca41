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
seven velocities stopped at 14 times the truth's SSE on a seeded record), the starts in lockstep
(:func:`fopidlab.diagnosis.lockstep.in_lockstep`: each a sequence of one-lane friction runs, merged into
one engine call per round). This module only calls the fitter it is given (no import of
:mod:`fopidlab.diagnosis.fit`, which imports the catalogue).

The size: the held-out blocks decide *whether* the curve is there (the test above, on the fit blocks'
estimate); its three parameters are then estimated again on *every* sample (:meth:`Fitter.on_whole_record`,
Nelder-Mead from the fit blocks' optima and from the grid's best points by the whole record's SSE), as a
model chosen by cross-validation is re-fitted on all the data (by the one-step prediction errors under the
curve's noise model where that is coloured: :meth:`Fitter.prediction_error`). Why: along the dF-vs ridge
half a record does not pin the shape down. On the mechanism sweep's stage record of seed 32 at 3 % noise
(white; the engine's loop within 0.0009 rms of the independent integration at the truth, against a noise of
0.05) the fit blocks' least-squares optimum is Fs 22 % and vs 35 % off, its fit-block SSE below the truth's
(0.325 against 0.356), and the held-out blocks' own optimum has vs 31 % off; the whole record's optimum (the
maximum-likelihood estimate under that white noise) is Fs 5 % and vs 1.4 % off. On the closed-loop record of
seed 30 at 3 % the fit blocks hold two minima of nearly equal SSE (0.0519 at Fc 13 % and vs 26 % off, 0.0522
within 1 % of the truth), and the whole record tells them apart (0.0919 against 0.0905); a start from the
fit blocks' optimum alone stops in the far one's basin (the SSE of a stick-slip record is not smooth enough
for a Gauss-Newton step to help), hence the grid's starts. What it costs: the held-out SSE the rest of the
selection reads for this candidate has seen its held-out blocks (its three parameters: about 3 noise
variances of some 150), and so have the checks of what its residual keeps; the curve has passed its own test
on the fit blocks' estimate before.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any

import numpy as np

from fopidlab.diagnosis.lockstep import in_lockstep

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
    sse_fit, sse_hold, _ = fitter.evaluate(cands)
    promise = coulomb.sse_fit * (1.0 - PROMISE * fitter.s.min_improvement)
    if not np.any(np.isfinite(sse_fit)) or float(np.min(sse_fit)) >= promise:
        return effects
    n_starts = STARTS if fitter.y.size <= MULTI_START_SAMPLES else 1
    # the starts are independent: in lockstep, their simulations merged (one engine call per round)
    refine = partial(fitter.refine, max_evals=REFINE_EVALS)
    found = in_lockstep([partial(refine, cands[i]) for i in _starts(cands, sse_fit, n_starts)], fitter.sim)
    sse_found, _, _ = fitter.evaluate(found)
    best = found[int(np.argmin(sse_found))]
    if not 0.0 < best.get("stribeck", 0.0) <= MAX_EXCESS * best["friction"]:
        return effects
    c = fitter.score(best, coulomb.ref, base=("friction",), k=2)
    if not c.significant:
        return effects
    # decided on the held-out blocks: the curve is then estimated on every sample (module docstring, "the
    # size"), from the fit blocks' optima and the grid's best points on the whole record (its SSE is the
    # grid's two parts added: no new simulation)
    whole = fitter.on_whole_record()
    if c.noise is not None and not c.noise.white:  # the likelihood under a coloured noise: one-step errors
        whole = whole.prediction_error(c.noise)
    starts = found + [cands[i] for i in _starts(cands, sse_fit + sse_hold, n_starts)]
    again = in_lockstep([partial(whole.refine, e, max_evals=REFINE_EVALS) for e in starts], whole.sim)
    sse_all, _, _ = whole.evaluate(again)
    final = again[int(np.argmin(sse_all))]
    return final if 0.0 < final.get("stribeck", 0.0) <= MAX_EXCESS * final["friction"] else best


def _starts(cands: list[dict[str, float]], sse: np.ndarray, n: int) -> list[int]:
    """The best grid point of each Stribeck velocity by ``sse``, the ``n`` best of those (a start per
    distinct velocity: the local minima lie along the dF-vs ridge)."""
    per_vs: dict[float, int] = {}
    for i in np.argsort(np.where(np.isfinite(sse), sse, np.inf)):
        per_vs.setdefault(cands[int(i)]["stribeck_velocity"], int(i))
    return sorted(per_vs.values(), key=lambda i: float(sse[i]))[:n]
