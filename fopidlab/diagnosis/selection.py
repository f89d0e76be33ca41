"""Selecting the cause (:func:`diagnose`): the nominal fit, the single effects, pairs, the
parametric-vs-structural comparison with the re-fitted model, and the verdict.

Selection: ties within 2 % go to the more parsimonious explanation (:data:`PARSIMONY`); static input
nonlinearities are not tried on a two-level input, where each is a gain error. A second effect is added by
forward selection with a beam (every extension on top of each of the 3 best single effects, the best pairs
refined jointly by Nelder-Mead) and the same test; when no single effect is significant, pairs are still
tried (two effects that only show together).


The fitting is :mod:`fopidlab.diagnosis.fit`, the statistics :mod:`fopidlab.diagnosis.significance`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from fopidlab.diagnosis.choice import (
    TIE_TOLERANCE,
    _beats,
    _pairs_without_single,
    _pick,
    _ranked_on_head,
    _second_effect,
    _stage2_heads,
)
from fopidlab.diagnosis.data import Data, validate_record
from fopidlab.diagnosis.direct import as_direct, plant_record
from fopidlab.diagnosis.export import finite_or_none
from fopidlab.diagnosis.extensions import default_catalogue, extended_loop
from fopidlab.diagnosis.fit import (
    TRADING,
    Candidate,
    Fitter,
    Ref,
    _grow_pairs,
    _joint_candidates,
    _parameter_count,
    fit_and_score,
    fit_blocks,
    prediction_error_estimate,
    refine_and_score,
)
from fopidlab.diagnosis.identifiability import identifiability, tried_extensions
from fopidlab.diagnosis.lockstep import in_lockstep
from fopidlab.diagnosis.refit import (
    Refit,
    check_refit_names,
    negative_real_poles,
    refit_arx,
    simulate_arx,
)
from fopidlab.diagnosis.replay import ModelSimulator
from fopidlab.diagnosis.settings import DiagnosisSettings
from fopidlab.diagnosis.significance import (
    _metrics,
    _resid,
    noise_model_check,
    remaining_structure,
    residual_pointers,
)
from fopidlab.diagnosis.staticmap import static_map_report
from fopidlab.errors import ConfigError
from fopidlab.models.plants import ArxPlant, Plant
from fopidlab.sim.engine import Loop
from fopidlab.sysid.residuals import nrmse_fit
from fopidlab.threads import one_blas_thread


@dataclass
class Diagnosis:
    """The result of :func:`diagnose` (plain data plus the predictions for figures)."""

    cause: str | list[str]
    parameters: dict[str, float]
    fit_before: float
    fit_after: float
    candidates: list[Candidate]
    residual_nominal: dict[str, Any]
    residual_extended: dict[str, Any]
    metrics: dict[str, Any]
    y_nominal: np.ndarray
    y_extended: np.ndarray
    u_nominal: np.ndarray | None
    u_extended: np.ndarray | None
    extended: Loop
    offset: float
    hold_mask: np.ndarray
    data: Data
    nominal: Loop
    settings: DiagnosisSettings
    steps: list[str] = field(default_factory=list)
    retune: dict[str, Any] | None = None
    #: ``none`` (residuals pass MATLAB resid's 99 % tests, nothing to add), ``cause`` (an extension explains
    #: the record significantly) or ``unexplained`` (the residual tests fail and no extension helps enough, or
    #: the extension found explains the record only in part: :func:`_partial_explanation`)
    verdict: str = "none"
    refit: dict[str, Any] | None = None  # the re-fitted nominal model when chosen (:func:`_refit_summary`)
    #: parametric vs structural: the best effect on the model as given, the re-fit only and the best effect
    #: with the model re-fitted, and which was chosen (:func:`_parametric_vs_structural`)
    explanation: dict[str, Any] = field(default_factory=dict)
    #: 95 % profile-likelihood interval of each effect's parameter (:meth:`Fitter.profile_interval`)
    intervals: dict[str, dict[str, Any]] = field(default_factory=dict)
    pointers: list[str] = field(default_factory=list)  # what the final residual points at, in words
    remaining: dict[str, Any] = field(default_factory=dict)  # :func:`remaining_structure` of the final model
    noise_model: dict[str, Any] = field(default_factory=dict)  # :func:`noise_model_check` of the final model
    partial: str = ""  # why the effect found explains the record only in part (:func:`_partial_explanation`)
    #: what the record cannot pin down (:func:`fopidlab.diagnosis.identifiability.identifiability`)
    identifiability: list[dict[str, Any]] = field(default_factory=list)
    #: the piecewise-linear Hammerstein / Wiener maps and how much of their gain a named static effect
    #: reaches (:func:`fopidlab.diagnosis.staticmap.static_map_report`; open-loop records)
    static_map: dict[str, Any] = field(default_factory=dict)

    @property
    def gain(self) -> float:
        return self.fit_after - self.fit_before

    @property
    def effects(self) -> dict[str, float]:
        return dict(self.parameters)


@one_blas_thread
def diagnose(nominal: Loop, data: Data, settings: DiagnosisSettings | None = None) -> Diagnosis:
    """Diagnose the discrepancy between ``nominal`` and ``data`` (see the module docstring); a closed-loop
    record with ``closed_loop: direct`` as an open-loop record of the plant (:mod:`.direct`)."""
    s = settings or DiagnosisSettings()
    if data.kind == "closed" and s.closed_loop == "direct":
        return as_direct(_diagnose(*plant_record(nominal, data), s))
    return _diagnose(nominal, data, s)


def _diagnose(nominal: Loop, data: Data, s: DiagnosisSettings, arx_start: Refit | None = None) -> Diagnosis:
    """:func:`diagnose`; ``arx_start``: an ARX structure search already done, whose result is ``nominal``
    (the discrete path, :func:`_diagnose_discrete_arx`): the joint candidates start from it."""
    validate_record(data, _parameter_count(nominal.plant) + 2)
    check_refit_names(s.refit.fix, nominal.plant)
    if isinstance(nominal.plant, ArxPlant) and negative_real_poles(nominal.plant.a).size:
        return _diagnose_discrete_arx(nominal, data, s)
    sim = ModelSimulator(nominal, data, s)
    fitter = Fitter(sim, s)
    names = list(s.extensions or default_catalogue())
    steps: list[str] = []
    names, skipped_notes = tried_extensions(names, data.kind)
    steps.extend(skipped_notes)
    skipped = _unidentifiable(data, names)
    if skipped:
        names = [n for n in names if n not in skipped]
        steps.append(
            f"not tried: {', '.join(skipped)} -- the input takes at most two levels, on which every static "
            "input nonlinearity acts as a gain error (not identifiable from this record)"
        )
    _, _, yh0 = fitter.evaluate([{}])
    if not np.all(np.isfinite(yh0[0])):
        raise ConfigError(
            "the nominal model's simulation of the record diverged; check the model and the data"
        )
    nominal_c = fitter.score({}, (math.inf, math.inf, None))
    ref0 = nominal_c.ref
    candidates: list[Candidate] = []
    # stage 1: every extension alone
    stage1 = in_lockstep([partial(fit_and_score, fitter, {}, name, ref0) for name in names], sim)
    candidates.extend(stage1)
    chosen: Candidate | None = None
    sig = [c for c in stage1 if c.significant]
    if sig and s.max_effects >= 1:
        chosen = _pick(sig)
        steps.append(
            f"best single extension: {next(iter(chosen.effects))} "
            f"(held-out SSE -{100 * chosen.rel_improvement:.1f} %,"
            f" p = {chosen.p_value:.2g})"
        )
    else:
        steps.append("no single extension improves the held-out fit significantly")
        if s.max_effects >= 2:
            pair = _pairs_without_single(fitter, stage1, names, ref0, s, candidates)
            if pair is not None:
                steps.append(
                    f"but a pair does: {' + '.join(pair.effects)} "
                    f"(held-out SSE -{100 * pair.rel_improvement:.1f} %, "
                    f"p = {pair.p_value:.2g}, 2 parameters): effects that only show together"
                )
                chosen = pair
    # stage 2: forward selection of a second effect with a beam: every extension is added to each of the
    # ``beam`` best significant single effects (a wrong first pick -- a lag standing in for dead time plus
    # backlash -- is not a trap); each pair is tested against its own single effect (:func:`_second_effect`)
    if chosen is not None and s.max_effects >= 2 and len(chosen.effects) == 1:
        first = next(iter(chosen.effects))
        stage2 = []
        heads = _stage2_heads(stage1, chosen, s)
        by_head = {next(iter(c.effects)): c for c in heads}
        # the pairs that fit best are refined jointly (the others keep their one-dimensional fit)
        prelim = _grow_pairs(fitter, heads, names)
        jobs, pair_heads = [], []
        for sse_fit, eff, head, rank in _ranked_on_head(prelim):
            # a pair whose one-dimensional fit is not even half-way to a significant reduction is left as is;
            # refined: the 3 best overall, the chosen head's 3 best and every other head's best
            top = rank[0] < 3 or rank[1] < (3 if head == first else 1)
            refine = top and sse_fit < chosen.sse_fit * (1.0 - 0.5 * s.min_improvement)
            h = by_head[head]  # each pair scored against its own single effect (:func:`_second_effect`)
            jobs.append(partial(refine_and_score, fitter, eff, refine, h.ref, tuple(h.effects)))
            pair_heads.append(h)
        stage2 = in_lockstep(jobs, sim)  # independent fits: their simulations merged (fit.py)
        # each pair's p against its own head and, on another head, against the chosen effect too
        p_pair = [_second_effect(c, h, chosen, s) for c, h in zip(stage2, pair_heads, strict=True)]
        candidates.extend(stage2)
        # Bonferroni over the second effects tried (the catalogue less the first): the pairs of several
        # heads ask the same question, "which effect is missing beside the first", once per head
        m = len({k for c in stage2 for k in c.effects if k not in c.base})
        alpha2 = s.alpha / max(1, m)
        sig2 = [c for c, p in zip(stage2, p_pair, strict=True) if c.significant and p < alpha2]
        if sig2:
            pair = _pick(sig2)
            names2 = list(pair.effects)
            steps.append(
                f"second effect: {' + '.join(names2)} together "
                f"(held-out SSE -{100 * pair.rel_improvement:.1f} % "
                f"below {pair.base[0]} alone, p = {pair.p_value:.2g}, below alpha / {m} = {alpha2:.2g} for "
                f"the best of {m} second effects tried)"
            )
            chosen = pair
        else:
            best2 = min((c.p_value for c in stage2 if c.significant), default=math.nan)
            extra = (
                f" (the best pair reaches p = {best2:.2g}, not below alpha / {m} = {alpha2:.2g} for the "
                f"best of {m} second effects tried)"
                if math.isfinite(best2)
                else ""
            )
            steps.append(f"no second effect improves on {first} significantly{extra}")
    final, arx, explanation = _parametric_vs_structural(
        nominal, data, fitter, s, ref0, stage1, chosen, steps, arx_start
    )
    candidates.extend(explanation.pop("joint", []))
    f_final = final.fitter if final is not None and final.fitter is not None else fitter
    applied = dict(final.effects) if final is not None else {}  # the effects simulated on final's plant
    if final is not None:  # under a coloured noise model, the sizes by prediction error (fit.py)
        applied, pe_note = prediction_error_estimate(f_final, final)
        steps.extend([pe_note] if pe_note else [])
    effects = dict(applied)  # the effects reported
    if final is not None and final.plant is not None and not applied:
        shift = _delay_change(nominal.plant, final, arx)
        effects = {"dead_time": shift} if shift else {}
    elif final is not None and final.refit_detail.get("dead_time_change"):
        # an ARX re-fitted jointly with an effect and its delay changed: both are named
        effects["dead_time"] = float(final.refit_detail["dead_time_change"])
    y_ext, u_ext = f_final.sim.run([applied], want_u=True)
    y_nom, u_nom = sim.run([{}], want_u=True)
    y_ext, y_nom = y_ext[0], y_nom[0]
    hold = fitter.hold_mask
    fit_before = nrmse_fit(data.y[hold], y_nom[hold])
    fit_after = nrmse_fit(data.y[hold], y_ext[hold]) if final is not None else fit_before
    cause: str | list[str]
    if final is not None and not effects:
        cause = "refit"
    elif not effects:
        cause = "none"
    elif len(effects) == 1:
        cause = next(iter(effects))
    else:
        cause = list(effects)
    inp = data.input
    masks = (fitter.fit_mask, fitter.hold_mask)
    res_nom = _resid(data.y - y_nom, inp, masks, s, data.kind)
    res_ext = _resid(data.y - y_ext, inp, masks, s, data.kind)
    # MATLAB resid's rule: the model as given stands ("none") when its prewhitened output error is
    # uncorrelated with past inputs and no generic input correction predicts it (held-out, prewhitened:
    # :func:`remaining_structure`, which sees a resonance that a noise model of the same poles half
    # whitens); the error's colour is the noise model's (reported, not a verdict)
    remaining = remaining_structure(fitter, y_ext, inp, s)
    io_free = bool(res_nom["passes"]) and not (final is None and remaining["predictable"])
    verdict = "cause" if final is not None else ("none" if io_free else "unexplained")
    noise_model = noise_model_check(fitter, y_nom, y_ext, s)
    partial_reason = _partial_explanation(remaining, noise_model) if final is not None else None
    if partial_reason is not None:
        verdict = "unexplained"
        steps.append(
            f"but {' + '.join(effects) or 'the re-fit'} explains the record only in part: {partial_reason}: "
            "unexplained, the effect found is a partial explanation (the lead)"
        )
    elif verdict == "unexplained":
        cause = "unexplained"
        past = [k for k in res_nom["cross_correlation_outside"] if k >= 0]
        why = (
            f"correlates with past inputs (MATLAB resid's 99 % band exceeded at {len(past)} of "
            f"{res_nom['max_lag'] + 1} lags)"
            if not res_nom["passes"]
            else f"is predictable from the input ({remaining['by']} correction, held-out SSE "
            f"-{100 * remaining['relative_improvement']:.0f} %, p = {remaining['p_value']:.2g})"
        )
        steps.append(
            "the nominal model's prewhitened output error (noise model "
            f"{res_nom['noise_model']['description']}) {why} and no extension of the "
            "catalogue explains it significantly: unexplained"
        )
    elif verdict == "none":
        steps.append(
            "the nominal model's prewhitened output error is uncorrelated with past inputs (MATLAB resid's "
            "99 % band): nothing input-driven is missing; the error's colour is the noise model's, "
            f"{res_nom['noise_model']['description']}"
        )
    pointers = residual_pointers(
        data, y_ext if final is not None else y_nom, res_ext if final is not None else res_nom, s.max_lag
    )
    metrics = _metrics(data, sim, y_nom, y_ext, fitter, u_nom, u_ext)
    intervals = {
        k: f_final.profile_interval(applied, k)
        for k, v in applied.items()
        if k != "offset" and math.isfinite(v)
    }
    base_loop = (
        nominal
        if final is None or final.plant is None
        else Loop(final.plant, nominal.controller, list(nominal.nonlinearities))
    )
    ext_loop, offset = extended_loop(base_loop, applied, gain_in_plant=True)
    notes = identifiability(
        f_final,
        applied,
        intervals,
        [c for c in candidates if c.plant is None] if final is None or final.plant is None else [],
        s.alpha,
        s.max_lag,
    )
    static: dict[str, Any] = {}
    if data.kind == "open" and data.u is not None:
        singles = [
            (next(iter(c.effects)), c.sse_hold) for c in candidates if len(c.effects) == 1 and c.plant is None
        ]
        static = static_map_report(
            sim.nominal, data.u, data.y, y_nom, data.dt, s.hold, fitter.fit_mask, hold, singles,
            segments=data.segments,
        )  # fmt: skip
    return Diagnosis(
        static_map=static,
        cause=cause,
        parameters={k: float(v) for k, v in effects.items()},
        fit_before=fit_before,
        fit_after=fit_after,
        candidates=candidates,
        residual_nominal=res_nom,
        residual_extended=res_ext,
        metrics=metrics,
        y_nominal=y_nom,
        y_extended=y_ext,
        u_nominal=None if u_nom is None else u_nom[0],
        u_extended=None if u_ext is None else u_ext[0],
        extended=ext_loop,
        offset=offset,
        hold_mask=hold,
        data=data,
        nominal=nominal,
        settings=s,
        steps=steps,
        verdict=verdict,
        pointers=pointers,
        remaining=remaining,
        noise_model=noise_model,
        partial=partial_reason or "",
        refit=_refit_summary(final, arx, ref0),
        intervals=intervals,
        explanation=explanation,
        identifiability=notes,
    )


def _partial_explanation(remaining: dict[str, Any], noise_model: dict[str, Any]) -> str | None:
    """Why a significant extension still does not explain the record, in words, or None when it does: its
    residual stays predictable from the input (:func:`remaining_structure`: the catalogue lacks part of the
    input-output relation), or its one-step prediction error is significantly above the nominal model's
    under a noise model (:func:`noise_model_check`: it stands in for a disturbance). Either way the record
    holds something outside the catalogue, and the verdict is ``unexplained`` with the effect as its lead,
    as the issue asks of out-of-catalogue effects (never a confident cause)."""
    if remaining["predictable"]:
        kind = (
            "a generic output-error correction B(q)/A(q) u"
            if remaining["by"] == "dynamic"
            else "a generic input correction (input lags and level maps)"
        )
        return (
            f"its residual is still predictable from the input ({kind} lowers its held-out SSE by "
            f"{100 * remaining['relative_improvement']:.0f} %, p = {remaining['p_value']:.2g})"
        )
    if noise_model["contradicted"]:
        return (
            "with a noise model on each residual its held-out one-step prediction error is "
            f"{100 * noise_model['relative_increase']:.0f} % above the nominal model's "
            f"(p = {noise_model['p_value']:.2g}): it follows a disturbance the input does not drive"
        )
    return None


def _diagnose_discrete_arx(nominal: Loop, data: Data, s: DiagnosisSettings) -> Diagnosis:
    """An ARX model with a pole on the negative real axis (an equation-error fit's artefact, common on noisy
    records) has no continuous equivalent, so the engine cannot run it, nor an extension on it. It is kept
    discrete: scored by its own difference equation on an open-loop record at its sampling time, and the
    catalogue is tried on the re-fitted ARX (:func:`refit_arx`, which only returns structures without such a
    pole), as it is and with its coefficients re-estimated jointly with each effect (:func:`_joint_arx`).
    The diagnosis of the re-fitted model is then reported against the model as given."""
    plant = nominal.plant
    assert isinstance(plant, ArxPlant)
    poles = ", ".join(f"{p:.4g}" for p in negative_real_poles(plant.a))
    what = (
        f"plant: the ARX model has a pole at z = {poles} on the negative real axis, which no continuous "
        "system has as its zero-order-hold equivalent"
    )
    if data.kind != "open" or data.u is None or nominal.nonlinearities or not math.isclose(data.dt, plant.ts):
        got = "a closed-loop record" if data.kind != "open" else f"a record sampled every {data.dt:g} s"
        if nominal.nonlinearities:
            got = "a model with a nonlinearity"
        raise ConfigError(
            f"{what}: it can be diagnosed only as its own difference equation, on an open-loop record "
            f"sampled at its ts = {plant.ts:g} s without a nonlinearity (got {got}); re-identify the model "
            "(fopidlab identify) or give it as a transfer function"
        )
    fit = fit_blocks(data.n, s)
    hold = ~fit
    refit = refit_arx(plant, data, fit, hold, s.max_lag, s.refit.fix) if s.refit.enabled else None
    if refit is None:
        raise ConfigError(
            f"{what}, and no re-fitted ARX structure without such a pole simulates the record "
            "(diagnose.refit is off or finds none); re-identify the model or give it as a transfer function"
        )
    d = _diagnose(Loop(refit.plant, nominal.controller, []), data, s, arx_start=refit)
    y_nom = simulate_arx(np.asarray(plant.a), np.asarray(plant.b), plant.delay_samples, data.u)
    d.nominal, d.y_nominal = nominal, y_nom
    d.fit_before = nrmse_fit(data.y[hold], y_nom[hold])
    d.residual_nominal = _resid(data.y - y_nom, data.input, (fit, hold), s, data.kind)
    for label, mask in (("all", np.ones(data.n, bool)), ("heldout", hold), ("fit", fit)):
        d.metrics[label]["fit_nominal"] = finite_or_none(nrmse_fit(data.y[mask], y_nom[mask]))
        d.metrics[label]["rmse_nominal"] = float(np.sqrt(np.mean((data.y - y_nom)[mask] ** 2)))
    significant = refit.p_value < s.alpha and refit.rel_improvement >= s.min_improvement
    if d.refit is None:  # the catalogue on the re-fitted ARX as it is (else: re-fitted with an effect)
        d.refit = {"kind": "arx", **refit.to_dict(), "with_effects": list(d.parameters)}
    kind = "both" if d.parameters else "parametric"
    if not d.parameters and significant:
        shift = refit.dead_time_change
        d.parameters = {"dead_time": shift} if shift else {}
        d.cause = "dead_time" if shift else "refit"
        d.verdict = "cause" if d.verdict == "none" else d.verdict
    elif not d.parameters:
        kind = "none"
        d.verdict = "none" if d.residual_nominal["passes"] else "unexplained"
        d.cause = d.verdict
    words = (
        f"{what}: the model is kept discrete -- scored by its own difference equation (held-out fit "
        f"{d.fit_before:.1f} %), the catalogue tried on the re-fitted ARX ({refit.describe()}, held-out fit "
        f"{refit.fit_hold:.1f} %, p = {refit.p_value:.2g} against the model as given), which has one, as it "
        "is and with its coefficients re-estimated with each effect"
    )
    d.steps.insert(0, words)
    d.explanation = {"chosen": kind, "summary": words, "discrete_nominal": True}
    return d


def _as_given_is_no_cause(
    better: Candidate, chosen: Candidate, fitter: Fitter, data: Data, s: DiagnosisSettings
) -> float:
    """The p value by which a re-fitted model ``better``, rejected as a partial explanation, beats the model
    as given's ``chosen`` effect (:func:`_beats`), when ``chosen`` would otherwise be named as the cause (it
    passes the partial-explanation checks itself); 0.0 when it is not beaten or is partial anyway. Why: the
    generic corrections of those checks see an input-driven residual that is *linear* in the input's lags
    and levels, so a poor model can pass them where a much better one fails -- a linear model of a
    sign-blind speed measurement with an offset added (fit -0.6 %) leaves a folded residual no linear
    correction predicts, while the fold with the model re-fitted (fit 66 %) leaves a small linear part that
    one does (tests/test_diagnosis_public_records.py, the CE8 drives). A cause is not named when a model
    it lacks explains the held-out data significantly better; the better model is the lead."""
    ok, p = _beats(better, chosen, s)
    if not ok or chosen.plant is not None:
        return 0.0
    y_c = fitter.sim.run([chosen.effects])[0][0]
    y_nom = fitter.sim.run([{}])[0][0]
    partial = _partial_explanation(
        remaining_structure(fitter, y_c, data.input, s), noise_model_check(fitter, y_nom, y_c, s)
    )
    return 0.0 if partial is not None else max(p, 1e-300)


def _parametric_vs_structural(
    nominal: Loop,
    data: Data,
    fitter: Fitter,
    s: DiagnosisSettings,
    ref0: Ref,
    singles: list[Candidate],
    chosen: Candidate | None,
    steps: list[str],
    arx_start: Refit | None = None,
) -> tuple[Candidate | None, Refit | None, dict[str, Any]]:
    """Every candidate fitted a second time with the nominal model re-estimated (:func:`_joint_candidates`),
    then the choice between the three explanations: *structural* (the best effect on the model as given,
    ``chosen``), *parametric* (the re-fit only, no new effect: a mis-estimated model) and *both* (an effect
    with the model re-fitted). The re-fit only replaces the structural choice when it is significant against
    the nominal model and its held-out SSE is lower by more than the tie tolerance (it has more
    parameters); an effect with the re-fit replaces either when it beats it by the F test (:func:`_beats`).
    Returns (the final candidate or None, the ARX structure search when it was used, the comparison)."""
    if not s.refit.enabled or (nominal.nonlinearities and isinstance(nominal.plant, ArxPlant)):
        return chosen, None, {}
    tried = singles
    if data.kind == "closed":  # each closed-loop simulation costs ~10 open-loop ones: the chosen effect and
        # the effects that trade off against the plant's dynamics only
        tried = [c for c in singles if c is chosen or set(c.effects) & set(TRADING)]
        steps.append(
            "closed loop: the model is re-fitted with the chosen effect and with "
            f"{' / '.join(TRADING)} only (the other candidates on the model as given)"
        )
    sets: list[dict[str, float]] = [{}] + [dict(c.effects) for c in tried]
    if chosen is not None and chosen not in tried:
        sets.append(dict(chosen.effects))
    joint, arx = _joint_candidates(nominal, data, fitter, s, ref0, sets, arx_start)
    only = next((c for c in joint if not c.effects), None)
    if only is None:
        return chosen, None, {"joint": joint}
    with_effect = [c for c in joint if c.effects and c.significant]
    both = _pick(with_effect) if with_effect else None
    base = chosen
    if only.significant and (base is None or only.sse_hold < base.sse_hold * (1.0 - TIE_TOLERANCE)):
        base = only
    final, p_both = base, math.nan
    if both is not None:
        better, p_both = _beats(both, base, s) if base is not None else (True, both.p_value)
        final = both if better else base
    if final is not None and final.plant is not None and final.fitter is not None:
        y_re = final.fitter.sim.run([final.effects])[0][0]
        y_nom = fitter.sim.run([{}])[0][0]
        reason = _partial_explanation(
            remaining_structure(fitter, y_re, data.input, s), noise_model_check(fitter, y_nom, y_re, s)
        )
        if reason is not None:
            # a re-fitted model can bend its own dynamics around an unmodelled one (a resonance fitted as a
            # faster pole and a dead time): it is accepted only when it leaves nothing input-driven in its
            # residual (the partial-explanation checks). The residual's colour is no reason to reject it:
            # that is the noise model's business (a re-fit found the documented delay of a heater record
            # and was thrown away for the colour of its noise). Not resid's cross-correlation test: at low
            # noise a right re-fit leaves the trace of the data's own sampling, correlated with the input
            # but far below the noise.
            beaten = 0.0
            if chosen is not None and final is not chosen:
                beaten = _as_given_is_no_cause(final, chosen, fitter, data, s)
            if beaten > 0.0 and chosen is not None:
                steps.append(
                    f"the re-fitted model ({final.label()}) explains the record only in part ({reason}), but "
                    f"significantly better than {chosen.label()} (p = {beaten:.2g}): the model as given's "
                    "effect is not the cause, the re-fitted model is the lead"
                )
            else:
                steps.append(
                    f"the re-fitted model ({final.label()}) explains the record only in part ({reason}): "
                    "not accepted, the model as given is kept"
                )
                final = chosen
    kind = None if final is None else "structural" if final.plant is None else "parametric"
    if final is not None and final.plant is not None and final.effects:
        kind = "both"

    def row(c: Candidate | None) -> dict[str, Any] | None:
        if c is None:
            return None
        return {
            "label": c.label(),
            "fit_heldout": finite_or_none(c.fit_hold),
            "sse_heldout": finite_or_none(c.sse_hold),
            "relative_improvement": finite_or_none(c.rel_improvement),
            "p_value": finite_or_none(c.p_value),
            "parameters": c.n_parameters,
            "significant": c.significant,
            "refit_change": c.plant_change or None,
        }

    best_given = chosen or (min(singles, key=lambda c: c.sse_hold) if singles else None)
    best_joint = min([c for c in joint if c.effects], key=lambda c: c.sse_hold, default=None)
    words = _explain(kind, best_given, only, both or best_joint, ref0, final)
    steps.append(words)
    explanation = {
        "chosen": kind,
        "as_given": row(best_given),
        "refit_only": row(only),
        "effect_with_refit": row(both or best_joint),
        "p_effect_with_refit_vs_chosen": finite_or_none(p_both),
        "summary": words,
        "joint": joint,
    }
    return final, arx if final is not None and final.plant is not None else None, explanation


def _explain(
    kind: str | None,
    given: Candidate | None,
    only: Candidate,
    both: Candidate | None,
    ref0: Ref,
    final: Candidate | None,
) -> str:
    """The parametric-vs-structural comparison in one sentence (the report's and the steps')."""

    def part(c: Candidate | None, what: str) -> str:
        if c is None:
            return f"{what}: none"
        sse = 100 * (c.sse_hold / ref0[0] - 1)
        return f"{what} ({c.label()}): held-out fit {c.fit_hold:.1f} %, SSE {sse:+.1f} %"

    head = {
        None: "neither explains the record significantly",
        "structural": "a missing mechanism explains the record (structural)",
        "parametric": "mis-estimated parameters explain the record (parametric: re-fit only, no new effect)",
        "both": "a missing mechanism with the model's parameters re-estimated explains the record (both)",
    }[kind]
    refitted = final if final is not None and final.plant is not None else only
    change = f"; the re-fit ({refitted.label()}): {refitted.plant_change}" if refitted.plant_change else ""
    return (
        f"parametric vs structural: {head} -- "
        f"{part(given, 'best effect on the model as given')}; {part(only, 're-fit only')}; "
        f"{part(both, 'best effect with the model re-fitted')}{change}"
    )


def _delay_change(plant: Plant, final: Candidate, arx: Refit | None) -> float:
    """The dead time a re-fit alone changed (a delay search on an ARX, a transfer function's own dead time),
    when it is at least half a sample: what the re-fit names as the cause."""
    if arx is not None:
        return arx.dead_time_change
    assert final.plant is not None
    shift = float(final.plant.delay - plant.delay)
    dt = final.fitter.sim.data.dt if final.fitter is not None else math.inf
    return shift if abs(shift) >= 0.5 * dt else 0.0


def _refit_summary(final: Candidate | None, arx: Refit | None, ref0: Ref) -> dict[str, Any] | None:
    """diagnosis.json's ``refit``: the re-fitted nominal model of the final candidate (None: none)."""
    if final is None or final.plant is None:
        return None
    out = dict(final.refit_detail)
    if arx is None:
        num, den = final.plant.transfer_function()
        out.update(num=[float(c) for c in num], den=[float(c) for c in den], delay=float(final.plant.delay))
        out["description"] = final.plant_change
    out.update(
        fit_heldout=finite_or_none(final.fit_hold),
        sse_heldout=finite_or_none(final.sse_hold),
        sse_heldout_nominal=finite_or_none(ref0[0]),
        relative_improvement=finite_or_none(final.rel_improvement),
        p_value=finite_or_none(final.p_value),
        with_effects=list(final.effects),
    )
    return out


def _unidentifiable(data: Data, names: list[str]) -> list[str]:
    """Static input nonlinearities cannot be told from a gain error when an open-loop input takes at most two
    distinct levels (a single step, or a PRBS): then each maps every level to a scaled copy of itself."""
    if data.kind != "open" or data.u is None:
        return []
    levels = np.unique(np.round(data.u, 12))
    if levels.size > 2:
        return []
    # Coulomb friction too: on a step from rest the output keeps one sign, so u - Fc sign(y) is a scaled step
    static = ("backlash", "dead_zone", "saturation", "quantization", "input_map", "friction")
    return [n for n in static if n in names]
