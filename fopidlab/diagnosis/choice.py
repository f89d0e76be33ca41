"""Choosing among the diagnosis' candidates: the pick among significant ones (the prewhitened loss, then
parsimony), the nested F test of one candidate against another, and forward selection's second step --
which single effects a second effect is grown on, which grown pairs are refined, how a pair is tested,
and the look-ahead for two effects neither of which is significant alone.

Split from :mod:`fopidlab.diagnosis.selection` (the verdict's flow) so that each stays readable; the
selection calls these, they call the fit (:mod:`fopidlab.diagnosis.fit`) and nothing above it.
"""

from __future__ import annotations

import math
from functools import partial

import scipy.stats

from fopidlab.diagnosis.fit import Candidate, Fitter, Ref, _grow_pairs, refine_and_score
from fopidlab.diagnosis.lockstep import in_lockstep
from fopidlab.diagnosis.settings import DiagnosisSettings


def _beats(c: Candidate, base: Candidate, s: DiagnosisSettings) -> tuple[bool, float]:
    """Does ``c`` (more parameters) explain the held-out data significantly better than ``base``? The same
    F test (on the prewhitened held-out errors) and minimum relative improvement (of the output-error SSE)
    as an extension against the nominal model; (verdict, p)."""
    if not (math.isfinite(c.sse_hold) and c.sse_hold > 0 and c.sse_hold < base.sse_hold):
        return False, 1.0
    if not (math.isfinite(c.sse_white) and 0 < c.sse_white < base.sse_white):
        return False, 1.0
    dk = max(1, c.n_parameters - base.n_parameters)
    dof = max(1.0, c.n_eff - c.n_parameters)
    f_stat = ((base.sse_white - c.sse_white) / dk) / (c.sse_white / dof)
    p = float(scipy.stats.f.sf(f_stat, dk, dof))
    rel = (base.sse_hold - c.sse_hold) / base.sse_hold
    return bool(p < s.alpha and rel >= s.min_improvement), p


#: Tie-break among candidates that explain the held-out data equally well (held-out SSE within
#: :data:`TIE_TOLERANCE` of the best): the simpler, more common explanation first.
PARSIMONY = (
    "gain",
    "offset",
    "dead_time",
    "lag",
    "dead_zone",
    "saturation",
    "backlash",
    "quantization",
    "sensor_clip",
    "sensor_lag",
    "output_map",
    "input_map",
    "sensor_quant",
    "sensor_drift",
    "rate_limit",
    "sensor_hysteresis",
    "sensor_fold",
    "friction",
)

TIE_TOLERANCE = 0.02


def _pick(cands: list[Candidate]) -> Candidate:
    """The best significant candidate by the likelihood of its prewhitened held-out errors (the loss the
    significance test reads; :attr:`Candidate.sse_white`); among those within 2 % of the best, the most
    parsimonious (a gain error before an input quantizer that mimics it on a two-level input, ...). Why not
    the output-error SSE: under coloured noise the two disagree, and the output-error SSE prefers the
    candidate that follows one realisation of the disturbance (a lag of 1.52 s for a dead time of 1.47 s,
    held-out SSE 12 % below the dead time's but its one-step errors 2.3 % above them, AR(1) 0.8 noise of
    10 %: docs/diagnosis.md); under white noise they agree (the noise model is white)."""

    def loss(c: Candidate) -> float:
        return c.sse_white if math.isfinite(c.sse_white) else c.sse_hold

    best = min(loss(c) for c in cands)
    close = [c for c in cands if loss(c) <= best * (1.0 + TIE_TOLERANCE)]

    def rank(c: Candidate) -> int:
        new = [k for k in c.effects if k not in c.base]
        return PARSIMONY.index(new[0]) if new and new[0] in PARSIMONY else len(PARSIMONY)

    return min(close, key=rank)


def _second_effect(c: Candidate, head: Candidate, chosen: Candidate, s: DiagnosisSettings) -> float:
    """A pair ``c`` scored as a second effect on top of its own single effect ``head`` (the caller scores it
    against ``head.ref``: a nested model, one more parameter, the F test of the prewhitened held-out errors,
    :meth:`Fitter.score`) must, when ``head`` is not the ``chosen`` single effect, be significantly better
    than that one too (:func:`_beats`). Why nested: a pair grown on another head tested against the chosen
    effect credits the second effect with what its own head explains beyond the chosen one (a dead time + a
    quantizer "p = 3e-8 below a rate limiter", where the quantizer added nothing to the dead time). The
    caller tests the best pair at ``alpha / m`` for the ``m`` second effects tried (Bonferroni: forward
    selection reports the best of m tests; at ``alpha`` each, 4 of 56 dead-time records with AR(1) 0.8-0.95
    noise took a spurious second effect at p = 3e-4-9e-4, docs/diagnosis.md). Returns the p value the
    caller holds against ``alpha / m``: the larger of the two tests' (a pair on another head has to be the
    best of m second effects beside the chosen effect as well as beside its own head -- with heads that are
    not significant alone, :func:`_stage2_heads`, the test against the head is often no test at all)."""
    p = c.p_value if math.isfinite(c.p_value) else 1.0
    if c.significant and head is not chosen:
        c.significant, p_chosen = _beats(c, chosen, s)
        p = max(p, p_chosen)
    return p


def _ranked_on_head(
    prelim: list[tuple[float, dict[str, float], str]],
) -> list[tuple[float, dict[str, float], str, tuple[int, int]]]:
    """Each grown pair (:func:`_grow_pairs`, best one-dimensional fit first) with its rank overall and among
    the pairs of its own head. Why per head: a pair's one-dimensional fit sits on its head's size fitted
    alone, which a missing second effect biases by a different amount on each head, so the overall ranking
    of those fits compares unlike things. Forward selection from the chosen head alone refined its 3 best
    pairs; with more heads (:func:`_stage2_heads`) the pairs of a head that fits the record's rough shape
    (a dead zone for a Coulomb level) took those places: friction + offset (seed 30, 3 %), 4th overall and
    2nd on the chosen friction head, was left at its one-dimensional fit (offset -0.34 for -0.66) and
    friction alone was named."""
    seen: dict[str, int] = {}
    out = []
    for i, (sse, eff, head) in enumerate(prelim):
        out.append((sse, eff, head, (i, seen.get(head, 0))))
        seen[head] = seen.get(head, 0) + 1
    return out


def _stage2_heads(stage1: list[Candidate], chosen: Candidate, s: DiagnosisSettings) -> list[Candidate]:
    """The single effects a second effect is grown on (forward selection's beam): the ``chosen`` one; the
    ``beam`` significant singles of lowest held-out output-error SSE (within 5 x the chosen one's); and the
    ``beam`` singles of lowest held-out output-error SSE *below the chosen one's* that lower the nominal's
    by ``min_improvement``, significant alone or not (where the output error prefers them to the chosen
    effect; with one effect missing the chosen one is the best or near it, and this adds few heads).

    Why the chosen one: it is picked by the prewhitened loss (:func:`_pick`), the other heads by the output
    error, and the two rankings differ when much is missing -- a dead time chosen by its one-step errors
    (its noise model, a pole at 0.994, predicts most of its slow misfit) ranked 13th of 17 singles by
    output error, was no head, and the pair dead time + saturation was never grown (docs/diagnosis.md).
    Why heads that are not significant alone: with two effects missing, the right one alone can leave a
    misfit that its noise model predicts *worse* than the nominal's noise model predicts the nominal's
    misfit (a Coulomb level fitted without the sensor offset beside it: held-out output-error SSE -94 %,
    the best single, but p = 1 by the prewhitened test), while a wrong single that passes leads to a wrong
    pair. The search is wider, the test is not: a pair on a head other than the chosen one is tested against
    its own head *and* the chosen single, both at ``alpha / m`` (:func:`_second_effect`)."""
    within = [c for c in sorted(stage1, key=lambda c: c.sse_hold) if c.sse_hold <= 5.0 * chosen.sse_hold]
    sig = [c for c in within if c.significant][: s.beam]
    better = [c for c in within if c.sse_hold < chosen.sse_hold and c.rel_improvement >= s.min_improvement]
    heads: list[Candidate] = []
    for c in [chosen, *sig, *better[: s.beam]]:
        if all(next(iter(c.effects)) != next(iter(h.effects)) for h in heads):
            heads.append(c)
    return heads


def _pairs_without_single(
    fitter: Fitter,
    stage1: list[Candidate],
    names: list[str],
    ref0: Ref,
    s: DiagnosisSettings,
    candidates: list[Candidate],
) -> Candidate | None:
    """Look-ahead for two effects neither of which is significant alone (a dead zone plus a dead time in a
    loop: each alone explains part of the error but leaves a coloured residual, together they explain it).
    Pairs are grown from the ``2 beam`` singles that improved most, fitted like stage 2, the 3 best and the
    best of each head refined jointly, and tested against the nominal model with 2 parameters. Why wider
    than stage 2: with no single effect significant the singles' ranking says little (a friction of
    1.29 N fitted alone at 0.63 N, fifth of the singles, behind a sensor offset of one output standard
    deviation), and a pair's one-dimensional fit on a badly fitted head is far from its joint optimum
    (friction + offset: held-out SSE -70 % one-dimensional, -100 % refined; docs/diagnosis.md)."""
    heads = [c for c in sorted(stage1, key=lambda c: c.sse_hold) if c.rel_improvement > 0][: 2 * s.beam]
    prelim = _grow_pairs(fitter, heads, names)
    if not prelim:
        return None
    sse_fit0 = float(fitter.evaluate([{}])[0][0])
    jobs = []
    refined_heads: set[str] = set()
    for rank, (sse_fit, eff, head) in enumerate(prelim):
        if sse_fit >= sse_fit0 * (1.0 - s.min_improvement):
            break  # sorted: the rest improve the fit even less
        refine = rank < 3 or head not in refined_heads
        jobs.append(partial(refine_and_score, fitter, eff, refine, ref0, (), 2))
        refined_heads.add(head)
    pairs = in_lockstep(jobs, fitter.sim)
    candidates.extend(pairs)
    sig = [c for c in pairs if c.significant]
    return _pick(sig) if sig else None
