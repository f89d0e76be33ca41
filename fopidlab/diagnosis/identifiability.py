"""What a record cannot pin down: parameters on a bound or only bounded by the data, pairs it cannot separate.

A diagnosis names the effect that explains the record best; this module says where that answer is weaker
than its numbers look, so that the report names the alternatives instead of guessing between them:

* **on a bound** -- the estimate sits at an end of the extension's search range (a gain of x4, a dead time of
  a fifth of the record): the truth may lie beyond it;
* **open interval** -- the profile-likelihood interval reaches an end of the range: the data bound the
  parameter on that side only;
* **bounded by the data** -- a dead zone, backlash, saturation or quantization step equal to one of the
  record's held input levels (a dead zone as wide as the largest input step that does not move the output):
  the estimate is set by where the input happens to sit, not by the output's response; it is a bound, not a
  measurement;
* **same record** -- two extensions that are one operator on the record (a sensor lag and a plant lag,
  :mod:`fopidlab.diagnosis.extensions`): only one is simulated, both are named;
* **confounded** -- two effects whose estimates would correlate at ``|rho| >= 0.95`` (variance inflation
  ``1 / (1 - rho^2) >= 10``, the usual collinearity threshold) *and* which the record does not separate: one
  of the two, with the other free, not resolved from its neutral value (95 % marginal interval), or the
  second one not significant on top of the chosen one (the selection's own test): ``rho`` and the standard
  errors from the
  linearised simulation (finite-difference sensitivities of the simulated output on the fit blocks),
  evaluated where both effects are active (both in the chosen cause, or the chosen effect and a second one
  whose fitted size in the pair stage the record resolves). Offset and gain on a single input level are the
  textbook case: once the response has settled the record determines ``offset + gain x level``, not each,
  and only the transient (from rest, the output before the response is the offset) separates them -- how
  well depends on the noise, which is why the test is on the standard errors and not on ``rho`` alone;
* **indistinguishable** -- another single extension explains the held-out blocks as well (its held-out SSE
  not significantly above the chosen one's: the diagnosis' F test at ``alpha`` on the difference).
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
import scipy.stats

from fopidlab.diagnosis.extensions import EXTENSIONS, Context, resolvable
from fopidlab.diagnosis.noise import fit_noise_model

#: estimate correlation from which two effects count as confounded (variance inflation >= 10)
CONFOUNDED = 0.95

#: effects whose size a held input level can bound (static input nonlinearities)
LEVEL_BOUNDED = ("dead_zone", "backlash", "saturation", "quantization")

#: effects with no useful local sensitivity (discontinuous in their parameter, or inactive at the neutral)
_NOT_SMOOTH = ("sensor_clip", "sensor_quant", "quantization")


class _Simulator(Protocol):
    @property
    def ctx(self) -> Context: ...

    @property
    def data(self) -> Any: ...

    def run(self, effect_sets: Any, want_u: bool = False) -> tuple[np.ndarray, Any]: ...


class _Fitter(Protocol):
    """What the notes need of :class:`fopidlab.diagnosis.fit.Fitter` (the selection,
    :mod:`fopidlab.diagnosis.selection`, imports this module)."""

    @property
    def sim(self) -> _Simulator: ...

    @property
    def y(self) -> np.ndarray: ...

    @property
    def fit_mask(self) -> np.ndarray: ...

    @property
    def hold_mask(self) -> np.ndarray: ...


def tried_extensions(names: list[str], kind: str) -> tuple[list[str], list[str]]:
    """The extensions a diagnosis simulates on a record of ``kind`` and a line for each one left out: an
    open-loop-only effect on a closed loop, an extension that makes the same record as another tried one.
    A companion (:attr:`Extension.companion_of`: Stribeck on top of friction) is left out silently: its
    partner's fit tries it."""
    out, notes = [], []
    for n in names:
        ext = EXTENSIONS[n]
        if ext.companion_of is not None:
            continue  # fitted on top of its partner where that is found (Extension.after_fit), never alone
        elif kind == "closed" and ext.open_loop_only:
            notes.append(
                f"not tried: {n} -- on a closed loop it sits in the feedback path (the controller would act "
                "on the changed measurement), which the engine's loop has no element for (with the measured "
                "controller output u in the record, diagnose.closed_loop: direct tries it)"
            )
        elif ext.same_record_as is not None and ext.same_record_as in names:
            notes.append(
                f"not tried separately: {n} -- the same record as {ext.same_record_as} (one operator on the "
                "record for a linear plant, in open and closed loop: the controller sees the measured output "
                "either way); a finding of either names both"
            )
        else:
            out.append(n)
    return out, notes


def held_levels(u: np.ndarray) -> np.ndarray:
    """The distinct magnitudes the input is held at (for at least two consecutive samples), ascending."""
    held = np.flatnonzero(np.diff(u) == 0.0)
    return np.unique(np.round(np.abs(u[held]), 12)) if held.size else np.zeros(0)


def _step(name: str, value: float, ctx: Context) -> float:
    """Finite-difference step of a parameter: 1e-3 of its scale."""
    if name == "gain":
        return 1e-3 * value
    if name == "offset":
        return 1e-3 * ctx.y_scale
    if name in ("output_map", "input_map"):
        return 1e-3
    lo, hi = EXTENSIONS[name].bounds(ctx)
    return 1e-3 * (hi - lo)


def _pair_statistics(
    fitter: _Fitter, points: list[tuple[dict[str, float], str, str]], max_lag: int
) -> list[dict[str, float]]:
    """For each (effects, a, b): the linearised least-squares statistics of a and b at ``effects`` (one
    batched simulation for all): forward-difference sensitivities ``s_a, s_b`` of the simulated output on the
    fit blocks, the estimate correlation ``rho = -cos(s_a, s_b)`` and each parameter's marginal standard error
    with the other free, ``sigma / (|s| sqrt(1 - rho^2))``; residual and sensitivities prewhitened by the
    residual's noise model (:mod:`fopidlab.diagnosis.noise`: the statistics of a prediction-error fit, where
    coloured errors need no effective-sample discount)."""
    ctx = fitter.sim.ctx
    sets: list[dict[str, float]] = []
    for eff, a, b in points:
        sets.append(dict(eff))
        for k in (a, b):
            sets.append({**eff, k: eff[k] + _step(k, eff[k], ctx)})
    yh, _ = fitter.sim.run(sets)
    m = fitter.fit_mask
    out = []
    for i, (eff, a, b) in enumerate(points):
        y0, ya, yb = yh[3 * i], yh[3 * i + 1], yh[3 * i + 2]
        if not np.all(np.isfinite(yh[3 * i : 3 * i + 3])):
            out.append({"rho": math.nan, "se_a": math.nan, "se_b": math.nan})
            continue
        nm = fit_noise_model(fitter.y - y0, m)
        sa = nm.whiten((ya - y0) / _step(a, eff[a], ctx))[m]
        sb = nm.whiten((yb - y0) / _step(b, eff[b], ctx))[m]
        na, nb = float(np.linalg.norm(sa)), float(np.linalg.norm(sb))
        e = nm.whiten(fitter.y - y0)[m]
        if not (math.isfinite(na) and math.isfinite(nb) and np.all(np.isfinite(e))) or na == 0.0 or nb == 0.0:
            out.append({"rho": math.nan, "se_a": math.nan, "se_b": math.nan})
            continue
        rho = -float(sa @ sb) / (na * nb)
        sigma = float(np.sqrt(np.mean(e * e)))
        shrink = math.sqrt(max(1.0 - rho * rho, 1e-300))
        out.append({"rho": rho, "se_a": sigma / (na * shrink), "se_b": sigma / (nb * shrink)})
    return out


def _active(name: str, value: float, ctx: Context) -> bool:
    return name not in _NOT_SMOOTH and math.isfinite(value) and resolvable(name, value, ctx)


def identifiability(
    fitter: _Fitter,
    effects: dict[str, float],
    intervals: dict[str, dict[str, Any]],
    candidates: list[Any],
    alpha: float,
    max_lag: int,
) -> list[dict[str, Any]]:
    """The notes of the module docstring for the chosen ``effects`` (each a dict: ``kind``, ``parameters``,
    ``text``, and the numbers behind it)."""
    if not effects:
        return []
    ctx, data = fitter.sim.ctx, fitter.sim.data
    notes: list[dict[str, Any]] = []
    for k, v in effects.items():
        ext = EXTENSIONS[k]
        lo, hi = ext.bounds(ctx)
        if math.isfinite(lo) and math.isfinite(hi) and math.isfinite(v):
            tol = 1e-6 * (hi - lo)
            if (v <= lo + tol and v != ext.neutral) or v >= hi - tol:
                end = "lower" if v <= lo + tol else "upper"
                text = f"{k} = {v:.4g} sits on the {end} end of its search range [{lo:.4g}, {hi:.4g}]"
                notes.append(_note("on_bound", [k], text + ": the truth may lie beyond it"))
        iv = intervals.get(k)
        if iv and (iv["at_lower_bound"] or iv["at_upper_bound"]):
            side = " and ".join(
                w for w, f in (("lower", iv["at_lower_bound"]), ("upper", iv["at_upper_bound"])) if f
            )
            text = f"{k}: the 95 % interval [{iv['low']:.4g}, {iv['high']:.4g}] reaches the {side} end"
            text += " of the search range: only bounded by the data there"
            notes.append(_note("open_interval", [k], text))
        if k in LEVEL_BOUNDED and data.kind == "open" and data.u is not None and math.isfinite(v) and v > 0:
            levels = held_levels(data.u)
            near = levels[np.abs(levels - v) <= 1e-3 * ctx.u_scale] if levels.size else levels
            if near.size:
                level = float(near[0])
                below = levels[levels < level - 1e-3 * ctx.u_scale]
                above = levels[levels > level + 1e-3 * ctx.u_scale]
                gap = (
                    f" (the neighbouring input levels are {float(below[-1]) if below.size else 0.0:.4g} and "
                    + (f"{float(above[0]):.4g})" if above.size else "none above)")
                )
                text = (
                    f"{k} = {v:.6g} equals the record's input level |u| = {level:.6g}: bounded, not "
                    f"measured -- set by where the input sits, not by the output's response{gap}"
                )
                notes.append(_note("bounded_by_data", [k], text, level=level))
        partners = [o.name for o in EXTENSIONS.values() if o.same_record_as == k]
        partners += [ext.same_record_as] if ext.same_record_as else []
        for partner in partners:
            if partner not in effects:
                text = (
                    f"{k} or {partner}: the record cannot separate them (one operator on the record: "
                    f"{k} = {_fmt(v)} is also {partner} = {_fmt(v)})"
                )
                notes.append(_note("same_record", [k, partner], text))
    notes += _confounded(fitter, effects, candidates, max_lag)
    notes += _indistinguishable(fitter, effects, candidates, alpha, max_lag)
    return notes


def _note(kind: str, parameters: list[str], text: str, **numbers: float) -> dict[str, Any]:
    return {"kind": kind, "parameters": parameters, "text": text, **numbers}


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _confounded(
    fitter: _Fitter, effects: dict[str, float], candidates: list[Any], max_lag: int
) -> list[dict[str, Any]]:
    """Pairs of active effects whose estimates correlate at ``|rho| >= CONFOUNDED`` where the record does not
    separate them: both in the chosen model, one of them not resolved with the other free (its 95 % marginal
    interval contains its neutral value); or the chosen effect and a second one that the selection fitted on
    top of it and found not significant -- then the chosen estimate may carry the other's share."""
    ctx = fitter.sim.ctx
    points: list[tuple[dict[str, float], str, str]] = []
    names = [k for k, v in effects.items() if _active(k, v, ctx)]
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            points.append((dict(effects), a, b))
    if len(effects) == 1 and names:
        a = names[0]
        for c in candidates:
            if a in c.effects and len(c.effects) == 2:
                b = next(k for k in c.effects if k != a)
                if _active(b, c.effects[b], ctx):
                    points.append((dict(c.effects), a, b))
    if not points:
        return []
    out = []
    for (eff, a, b), st in zip(points, _pair_statistics(fitter, points, max_lag), strict=True):
        rho = st["rho"]
        if not (math.isfinite(rho) and abs(rho) >= CONFOUNDED):
            continue
        vif = 1.0 / max(1.0 - rho * rho, 1e-12)
        if set(eff) == set(effects):
            unresolved = [
                k
                for k, se in ((a, st["se_a"]), (b, st["se_b"]))
                if abs(eff[k] - EXTENSIONS[k].neutral) < 1.96 * se
            ]
            if not unresolved:
                continue
            why = (
                f"their estimates correlate at {rho:+.3f} in the chosen model (variance inflation "
                f"{vif:.0f}), and with the other free {' and '.join(unresolved)} is not resolved from none "
                f"(standard errors {a} {_fmt(st['se_a'])}, {b} {_fmt(st['se_b'])})"
            )
        else:
            why = (
                f"fitted together ({a} = {_fmt(eff[a])}, {b} = {_fmt(eff[b])}) their estimates correlate at "
                f"{rho:+.3f} (variance inflation {vif:.0f}) and {b} on top of {a} is not significant"
            )
        text = (
            f"{a} and {b} cannot be separated on this record: {why}; the value of {a} may carry a share of "
            f"{b} -- a record with more input levels or a known operating point separates them"
        )
        out.append(_note("confounded", [a, b], text, correlation=rho, se_a=st["se_a"], se_b=st["se_b"]))
    return out


def _indistinguishable(
    fitter: _Fitter, effects: dict[str, float], candidates: list[Any], alpha: float, max_lag: int
) -> list[dict[str, Any]]:
    """Single extensions significant against the nominal whose held-out SSE is not significantly above the
    chosen single one's (F(1, N - 1) on the difference of their prewhitened held-out SSEs at ``alpha``)."""
    if len(effects) != 1:
        return []
    a = next(iter(effects))
    singles = [c for c in candidates if not c.base and len(c.effects) == 1]
    chosen = next((c for c in singles if a in c.effects), None)
    if chosen is None or not math.isfinite(chosen.sse_white) or chosen.sse_white <= 0:
        return []
    n_eff = float(fitter.hold_mask.sum())
    f_crit = float(scipy.stats.f.ppf(1.0 - alpha, 1, n_eff - 1))
    out = []
    for c in singles:
        b = next(iter(c.effects))
        if b == a or not c.significant:
            continue
        f = (c.sse_white - chosen.sse_white) / (chosen.sse_white / (n_eff - 1))
        if f < f_crit:
            text = (
                f"{a} or {b}: {b} alone ({b} = {_fmt(c.effects[b])}) explains the held-out blocks as well "
                f"(held-out SSE {100 * (c.sse_hold / chosen.sse_hold - 1):+.1f} %, F = {f:.3g} below "
                f"F(1, {n_eff:.0f}) at {alpha:g}); {a} is named by parsimony, the record does not decide"
            )
            out.append(_note("indistinguishable", [a, b], text, f_statistic=float(f)))
    return out
