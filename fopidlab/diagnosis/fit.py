"""Fitting the extensions: the candidates, the fitter (grids, zoom, joint refinement, profile intervals,
held-out scores) and the joint re-fit of an effect with the model's own parameters.

Fit / held-out split (``split: blocks``, default): the record is cut into ``blocks`` contiguous blocks (16)
and alternate blocks are fitted and held out. Why not "first part / rest": a single-step record carries its
information in the transient at its start, so a time split would hold out only the steady state, where dead
time, lag and gain errors leave almost no trace. The simulation always runs over the whole record (it is a
simulation-error model); only the squared errors are counted on one part or the other. ``split: time`` fits
the first ``fit_fraction`` and holds out the rest (for long multi-step records).

The statistics that judge a fit are in :mod:`fopidlab.diagnosis.significance`, the verdict in
:mod:`fopidlab.diagnosis.selection` (:func:`~fopidlab.diagnosis.selection.diagnose`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any, cast

import numpy as np
import scipy.signal
import scipy.stats

from fopidlab.diagnosis.arx_params import ARX_ENGINE_CARRIED, ArxParameters, loadable
from fopidlab.diagnosis.data import Data
from fopidlab.diagnosis.export import finite_or_none
from fopidlab.diagnosis.extensions import EXTENSIONS, resolvable
from fopidlab.diagnosis.lockstep import in_lockstep
from fopidlab.diagnosis.noise import NoiseModel, fit_noise_model, prewhiten
from fopidlab.diagnosis.refit import (
    ARX_AROUND,
    Refit,
    TfParameters,
    describe_arx_change,
    fit_parameters,
    joint_arx,
    refit_arx,
)
from fopidlab.diagnosis.replay import ModelSimulator
from fopidlab.diagnosis.settings import DiagnosisSettings
from fopidlab.diagnosis.significance import (  # noqa: F401  (importable from here, as before the split)
    _output_error_correction,
    noise_model_check,
    remaining_structure,
)
from fopidlab.diagnosis.simplex import nelder_mead
from fopidlab.models.plants import ArxPlant, Plant
from fopidlab.sim.engine import Loop
from fopidlab.sysid.residuals import nrmse_fit

#: what a candidate is tested against (:attr:`Candidate.ref`): held-out output-error SSE, held-out prewhitened
#: SSE and the noise model of the model it extends (None: the nominal model's own score, no test)
Ref = tuple[float, float, NoiseModel | None]


@dataclass
class Candidate:
    effects: dict[str, float]
    sse_fit: float
    sse_hold: float
    fit_hold: float
    f_stat: float = math.nan
    p_value: float = math.nan
    rel_improvement: float = math.nan
    n_eff: float = math.nan  # held-out samples the test counts (no discount: the errors are prewhitened)
    bic: float = math.nan
    #: held-out sum of squares of the one-step prediction errors under the candidate's own noise model
    sse_white: float = math.nan
    noise: NoiseModel | None = field(default=None, repr=False)
    significant: bool = False
    base: tuple[str, ...] = ()
    resolvable: bool = True
    #: the re-fitted nominal plant this candidate's effects sit on (None: the model as given), its change in
    #: words, the number of its re-estimated parameters, and the fitter that simulates it
    plant: Plant | None = None
    plant_change: str = ""
    n_plant: int = 0
    fitter: Fitter | None = field(default=None, repr=False)
    refit_detail: dict[str, Any] = field(default_factory=dict)

    @property
    def ref(self) -> Ref:
        """What another candidate is tested against: (held-out output-error SSE, prewhitened SSE, the noise
        model that whitened it)."""
        return self.sse_hold, self.sse_white, self.noise

    @property
    def n_parameters(self) -> int:
        return len(self.effects) + self.n_plant

    def label(self) -> str:
        """The candidate in words: its effects, and whether the nominal model was re-fitted with them."""
        eff = " + ".join(self.effects) if self.effects else "no new effect"
        return f"{eff}, model re-fitted" if self.plant is not None else f"{eff} on the model as given"

    def to_dict(self) -> dict[str, Any]:
        def f(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {
            "extension": [k for k in self.effects if k not in self.base],
            "refit": self.plant is not None,
            "refit_change": self.plant_change or None,
            "on_top_of": list(self.base),
            "parameters": {k: f(v) for k, v in self.effects.items()},
            "fit_heldout": f(self.fit_hold),
            "sse_fit": f(self.sse_fit),
            "sse_heldout": f(self.sse_hold),
            "relative_improvement": f(self.rel_improvement),
            "f_statistic": f(self.f_stat),
            "p_value": f(self.p_value),
            "n_eff": f(self.n_eff),
            "bic_heldout": f(self.bic),
            "sse_heldout_prewhitened": f(self.sse_white),
            "noise_model": self.noise.describe() if self.noise is not None else None,
            "resolvable": bool(self.resolvable),
            "significant": bool(self.significant),
        }


def fit_blocks(n: int, settings: DiagnosisSettings, starts: tuple[int, ...] = ()) -> np.ndarray:
    """The fit part of an ``n``-sample record (the module docstring's split); the rest is held out. Given
    several records (``starts``, :func:`fopidlab.diagnosis.data.combine_records`), the fit is the first
    record (the estimation record) and every other record is held out: scored on data the fit did not see."""
    if len(starts) > 1:
        return np.arange(n) < starts[1]
    if settings.split == "time":
        return np.arange(n) < int(round(settings.fit_fraction * n))
    block = np.minimum((np.arange(n) * settings.blocks) // n, settings.blocks - 1)
    return block % 2 == 0


class Fitter:
    """Fits extension parameters on the fit mask and scores models on the held-out mask."""

    def __init__(self, sim: ModelSimulator, settings: DiagnosisSettings) -> None:
        self.sim = sim
        self.s = settings
        self.y = sim.data.y
        self.fit_mask = fit_blocks(self.y.size, settings, sim.data.starts)
        self.hold_mask = ~self.fit_mask
        #: the noise model whose one-step prediction errors the SSEs sum (None: the output error;
        #: :meth:`prediction_error`)
        self.noise_filter: NoiseModel | None = None

    def on_whole_record(self) -> Fitter:
        """This fitter with every sample in its fit part: for a size estimated again on all the data once
        the held-out test has decided that the effect is there (:func:`fopidlab.diagnosis.stribeck.
        fit_stribeck`). Its held-out part is empty: it fits, it does not score."""
        whole = copy.copy(self)
        whole.fit_mask = np.ones_like(self.fit_mask)
        whole.hold_mask = ~whole.fit_mask
        return whole

    def prediction_error(self, noise: NoiseModel) -> Fitter:
        """This fitter with its loss the one-step prediction errors ``(A / C) (y - yhat)`` under ``noise``
        (the prediction-error criterion of a Box-Jenkins model with its noise model held; Ljung 1999,
        sec. 7.2): for an estimate under coloured noise (:func:`prediction_error_estimate`). It fits, it
        does not score (:meth:`score` reads the output error through :meth:`evaluate`)."""
        pe = copy.copy(self)
        pe.noise_filter = noise
        return pe

    def sse(self, yhat: np.ndarray, mask: np.ndarray) -> np.ndarray:
        e = self.y[None, :] - yhat
        if self.noise_filter is not None:
            e = self.noise_filter.whiten(e)
        e = e[:, mask]
        out = np.sum(e * e, axis=1)
        return np.where(np.isfinite(out), out, np.inf)

    def _offset_closed_form(self, effects_list: list[dict[str, float]]) -> list[dict[str, float]]:
        """Offset is linear: its least-squares value on the fit mask given the other effects."""
        if not any("offset" in e for e in effects_list):
            return effects_list
        base = [{k: v for k, v in e.items() if k != "offset"} for e in effects_list]
        yh, _ = self.sim.run(base)
        out = []
        for e, b, row in zip(effects_list, base, yh, strict=True):
            if "offset" in e:
                c = float(np.mean((self.y - row)[self.fit_mask])) if np.all(np.isfinite(row)) else 0.0
                b = {**b, "offset": c}
            out.append(b if "offset" in e else e)
        return out

    def evaluate(self, effects_list: list[dict[str, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        yh, _ = self.sim.run(effects_list)
        return self.sse(yh, self.fit_mask), self.sse(yh, self.hold_mask), yh

    def fit_one(self, base: dict[str, float], name: str, rounds: int = 3) -> dict[str, float]:
        """Best value of extension ``name`` on top of ``base``: a grid over its whole range, then zooming into
        the bracket around the best grid point (each round one batched simulation)."""
        if name == "offset":
            return self._offset_closed_form([{**base, "offset": 0.0}])[0]
        best = self.fit_range(base, name, rounds)
        return EXTENSIONS[name].after_fit(self, {**base, name: best})  # a companion's refinement (Stribeck)

    def fit_range(
        self, base: dict[str, float], name: str, rounds: int = 3, incumbent: float | None = None
    ) -> float:
        """:meth:`fit_one`'s value of ``name`` (the grid, the zoom; ``inf`` for a limit at the top of its
        range), without the companion's refinement; ``incumbent`` a value the grid must beat."""
        ext = EXTENSIONS[name]
        grid = np.sort(np.unique(ext.grid(self.sim.ctx, self.s.grid)))
        best = self._search(base, name, grid, incumbent=incumbent)
        best = self._zoom(base, name, grid, best, rounds)
        _, hi_b = ext.bounds(self.sim.ctx)
        if name == "saturation" and best >= 0.999 * hi_b:
            best = math.inf
        if name == "sensor_clip" and best >= hi_b - 1e-3 * (hi_b - float(grid[0])):
            best = math.inf  # at the top of its range: no limit
        if name == "rate_limit" and best >= 0.999 * hi_b:
            best = math.inf  # as fast as a step in one sample: no limit
        return float(best)

    def _zoom(self, base: dict[str, float], name: str, grid: np.ndarray, best: float, rounds: int) -> float:
        for _ in range(rounds):
            g = np.sort(np.unique(grid))
            g = g[np.isfinite(g)]
            if g.size == 0:
                break
            i = int(np.argmin(np.abs(g - best)))
            a = g[max(i - 1, 0)]
            b = g[min(i + 1, g.size - 1)]
            if not b > a:
                break
            grid = np.linspace(a, b, 9)
            best = self._search(base, name, grid, incumbent=best)
            grid = np.concatenate([grid, [best]])
        return best

    def _search(
        self, base: dict[str, float], name: str, grid: np.ndarray, incumbent: float | None = None
    ) -> float:
        vals = list(grid) + ([incumbent] if incumbent is not None else [])
        cands = self._offset_closed_form([{**base, name: float(v)} for v in vals])
        sse_fit, _, _ = self.evaluate(cands)
        return float(vals[int(np.argmin(sse_fit))]) if np.any(np.isfinite(sse_fit)) else float(vals[0])

    def refine(self, effects: dict[str, float], max_evals: int = 150) -> dict[str, float]:
        """Joint local refinement of several effects' parameters: Nelder-Mead on the parameters scaled by
        their magnitude (each evaluation one simulation). Why not coordinate descent: two effects can trade
        off along a narrow curved valley (a dead zone against a dead time on an integrating plant), where
        one-at-a-time searches stall; the simplex follows the valley."""
        names = [k for k, v in effects.items() if k != "offset" and math.isfinite(v)]
        if not names:
            return self._offset_closed_form([dict(effects)])[0] if "offset" in effects else dict(effects)
        scale = {}
        for k in names:
            g = np.sort(np.unique(EXTENSIONS[k].grid(self.sim.ctx, self.s.grid)))
            first = float(g[g > 0][0]) if np.any(g > 0) else 1.0
            scale[k] = abs(effects[k]) if effects[k] != 0 else first
        floor = {k: _FLOORS.get(k, 0.0) for k in names}

        def raw(x: np.ndarray) -> dict[str, float]:
            c = dict(effects)
            for k, xi in zip(names, x, strict=True):
                c[k] = max(floor[k], float(xi) * scale[k])
            return c

        def make(x: np.ndarray) -> dict[str, float]:
            return self._offset_closed_form([raw(x)])[0]

        def f(points: Sequence[np.ndarray]) -> list[float]:  # one batched simulation of the points
            sse = self.evaluate(self._offset_closed_form([raw(x) for x in points]))[0]
            return [float(v) if math.isfinite(float(v)) else 1e300 for v in sse]

        x0 = np.array([effects[k] / scale[k] for k in names])
        simplex = [x0] + [x0 + 0.1 * np.eye(len(names))[i] for i in range(len(names))]
        # scipy's Nelder-Mead, each iteration's trial points in one engine call (diagnosis/simplex.py)
        x_best, f_best = nelder_mead(f, np.array(simplex), xatol=1e-4, fatol=0.0, maxfev=max_evals)
        best = make(x_best) if f_best <= f([x0])[0] else make(x0)
        return {k: best[k] for k in effects}

    def profile_interval(self, effects: dict[str, float], name: str, level: float = 0.95) -> dict[str, Any]:
        """Profile interval of one effect's parameter, the others held at their estimates: the values whose
        fit-block output-error SSE stays below ``SSE_min + F_level(1, N - 1) v``, where ``v`` is the noise
        variance the estimate's noise model ``H`` puts along the parameter's sensitivity ``s`` (the
        likelihood-ratio bound of a linearised output-error fit in coloured noise: the estimate's variance
        is ``s' Sigma s / (s' s)^2`` with ``Sigma = sigma^2 H H'``, so ``v = sigma^2 |H' s|^2 / |s|^2``;
        white noise gives ``v = sigma^2``, the former ``SSE_min / N``; no effective-sample guess). One batched
        simulation over the extension's whole search range plus a fine grid around the estimate. An interval
        that reaches an end of the range is flagged: the parameter is only bounded by the data on that side
        (a dead zone as wide as the largest input step that does not move the plant is a lower bound)."""
        ext = EXTENSIONS[name]
        est = effects[name]
        lo, hi = ext.bounds(self.sim.ctx)
        coarse = np.sort(np.unique(ext.grid(self.sim.ctx, self.s.grid)))
        coarse = coarse[np.isfinite(coarse)]
        span = max(abs(est) * 0.2, float(np.median(np.diff(coarse))) if coarse.size > 1 else 1.0)
        fine = np.linspace(est - span, est + span, 41) if math.isfinite(est) else np.array([])
        vals = np.unique(np.concatenate([coarse, fine]))
        vals = vals[(vals >= lo) & (vals <= hi)] if math.isfinite(lo) and math.isfinite(hi) else vals
        limit = math.nan
        n_eff = float(self.fit_mask.sum())
        for _ in range(3):  # the range, then twice the bracket of the interval's ends (41 points each)
            cands = self._offset_closed_form([{**effects, name: float(v)} for v in vals])
            sse_fit, _, yh = self.evaluate(cands)
            i_best = int(np.argmin(sse_fit))
            if not math.isfinite(limit):
                f_q = float(scipy.stats.f.ppf(level, 1, n_eff - 1))
                limit = float(sse_fit[i_best]) + f_q * self._variance_along(yh, vals, i_best)
            idx = np.flatnonzero(sse_fit <= limit)
            if idx.size == 0:
                idx = np.array([i_best])
            low, high = float(vals[idx.min()]), float(vals[idx.max()])
            a = float(vals[max(idx.min() - 1, 0)])
            b = float(vals[min(idx.max() + 1, vals.size - 1)])
            vals = np.unique(np.concatenate([np.linspace(a, low, 21), np.linspace(high, b, 21), [low, high]]))
        return {
            "low": low,
            "high": high,
            "level": level,
            "n_eff": float(n_eff),
            "at_lower_bound": bool(math.isfinite(lo) and low <= lo + 1e-12 * max(1.0, abs(lo))),
            "at_upper_bound": bool(math.isfinite(hi) and high >= hi - 1e-12 * max(1.0, abs(hi))),
        }

    def _variance_along(self, yh: np.ndarray, vals: np.ndarray, i_best: int) -> float:
        """The noise variance along a parameter's sensitivity at the best of a profile's points (see
        :meth:`profile_interval`): ``sigma^2 |H' s|^2 / |s|^2`` on the fit blocks, ``s`` by the difference
        to the nearest other point, ``H`` the best point's noise model."""
        m = self.fit_mask
        e = self.y - yh[i_best]
        noise = fit_noise_model(e, m)
        sigma2 = float(np.mean(noise.whiten(e)[m] ** 2))
        others = [j for j in range(vals.size) if j != i_best and np.all(np.isfinite(yh[j]))]
        if not others:
            return sigma2
        j = min(others, key=lambda j: abs(float(vals[j]) - float(vals[i_best])))
        sens = np.where(m, yh[j] - yh[i_best], 0.0)
        n2 = float(np.dot(sens, sens))
        if n2 <= 0.0 or noise.white:
            return sigma2
        # H' s: the noise filter C / A run backwards in time over the sensitivity
        hs = scipy.signal.lfilter(np.asarray(noise.c), np.asarray(noise.a), sens[::-1])[::-1]
        return sigma2 * float(np.dot(hs, hs)) / n2

    def score(
        self,
        effects: dict[str, float],
        ref: Ref,
        base: tuple[str, ...] = (),
        k: int = 1,
    ) -> Candidate:
        """The candidate ``effects`` scored on the held-out blocks against ``ref`` (the output-error and the
        prewhitened SSE of the model it extends, :attr:`Candidate.ref`): each fit carries its own noise
        model (:func:`fopidlab.diagnosis.noise.prewhiten`, chosen by BIC on the fit blocks), and the test is
        the F test of the prewhitened held-out errors, ``F = ((W0 - W1) / k) / (W1 / (N_h - k))``, each
        model with its own noise model (the likelihood ratio of two prediction-error models). Relevant only
        when the held-out output-error SSE drops by ``min_improvement`` too. An effect of time alone
        (:attr:`Extension.disturbance_like`: a drift) is resolvable only when it moves the output over the
        record by :data:`DISTURBANCE_SPREAD` standard deviations of the candidate's own residual: a slow
        disturbance's realisation has a trend of its own (an AR(1) 0.95 record of 300 samples gave a drift
        of one standard deviation, "significant" beside a dead time). Why not the reference's noise model
        for the test: fitted to an error that holds the misfit, it whitens a slow misfit away (a saturation
        explaining 97 % of a staircase loop's held-out error gains 0.03 % under it; a drift nothing)."""
        ref_sse, ref_white, _ = ref
        sse_fit, sse_hold, yh = self.evaluate([effects])
        s1 = float(sse_hold[0])
        yhat = yh[0]
        fit = (
            nrmse_fit(self.y[self.hold_mask], yhat[self.hold_mask])
            if np.all(np.isfinite(yhat))
            else -math.inf
        )
        c = Candidate(effects=dict(effects), sse_fit=float(sse_fit[0]), sse_hold=s1, fit_hold=fit, base=base)
        n_h = int(self.hold_mask.sum())
        c.n_eff = float(n_h)
        wt = prewhiten(self.y - yhat, self.fit_mask, self.hold_mask)
        c.sse_white, c.noise = wt.sse_white, wt.noise
        w1 = wt.sse_white
        if math.isfinite(s1) and s1 > 0 and math.isfinite(ref_sse) and w1 > 0 and math.isfinite(w1):
            c.rel_improvement = (ref_sse - s1) / ref_sse
            if math.isfinite(ref_white):
                c.f_stat = ((ref_white - w1) / k) / (w1 / (n_h - k))
                c.p_value = float(scipy.stats.f.sf(c.f_stat, k, n_h - k)) if c.f_stat > 0 else 1.0
            n_noise = sum(wt.noise.order)
            c.bic = n_h * math.log(w1 / n_h) + (len(effects) + n_noise) * math.log(n_h)
            c.significant = bool(c.p_value < self.s.alpha and c.rel_improvement >= self.s.min_improvement)
            c.resolvable = all(resolvable(n, v, self.sim.ctx) for n, v in effects.items())
            e_fit = (self.y - yhat)[self.fit_mask]
            spread = DISTURBANCE_SPREAD * float(np.std(e_fit))
            c.resolvable = c.resolvable and all(
                abs(v) * self.sim.ctx.T >= spread
                for n, v in effects.items()
                if n in EXTENSIONS and EXTENSIONS[n].disturbance_like
            )
            if "friction" in effects and "sensor_hysteresis" in effects:  # the stick phase's chatter
                chatter = friction_chatter(self.sim, effects["friction"])
                c.resolvable = c.resolvable and effects["sensor_hysteresis"] >= chatter
            c.significant = c.significant and c.resolvable
        elif math.isfinite(s1) and s1 == 0.0:
            c.rel_improvement, c.p_value, c.significant = 1.0, 0.0, True
        return c


def prediction_error_estimate(fitter: Fitter, c: Candidate) -> tuple[dict[str, float], str]:
    """The chosen candidate's effect sizes estimated by prediction error under its coloured noise model,
    and a line for the report (empty where the output-error sizes stand).

    Why: every fit of the diagnosis is an output-error fit, consistent under coloured noise but not
    efficient (Ljung 1999, sec. 8.3 and 9.3): under slow noise it follows the realisation of the
    disturbance on the fit blocks. A dead time of 1.995 s under AR(1) 0.95 noise of 10 % (300 samples,
    the coloured calibration's record of seed 23) was fitted 1.650 s, 0.69 sample short, and the static
    input correction of :func:`remaining_structure` still predicted that misfit (held-out SSE -6 %, p =
    1.7e-5): `unexplained`. The prediction-error criterion, the one-step errors ``(A / C) (y - yhat)``
    summed on the fit blocks with the candidate's own noise model held (one step of the Box-Jenkins
    iteration; :meth:`Fitter.prediction_error`), weighs the record by what the noise does not predict: 1.95 s
    (0.09 sample), and the residual keeps no input-driven structure. The fit blocks only, so that the
    checks on the held-out blocks stay out of sample; one effect by the same grid and zoom as its
    output-error fit (its after-fit refinements aside), several jointly from their output-error values
    (:meth:`Fitter.refine`), an offset by its closed form, a re-fitted plant held. Kept only where it
    does not raise the held-out prewhitened SSE (the likelihood the selection compares candidates by):
    an estimate from a noise model that holds some of the misfit is not taken on trust. White noise model:
    the two criteria are the same, nothing to do. A companion's sizes (a Stribeck curve) are left as its
    refinement estimated them: on the whole record, by this criterion where the noise is coloured
    (:func:`fopidlab.diagnosis.stribeck.fit_stribeck`)."""
    eff = dict(c.effects)
    names = [k for k, v in eff.items() if k != "offset" and k in EXTENSIONS and math.isfinite(v)]
    companion = any(EXTENSIONS[k].companion_of for k in names)
    if c.noise is None or c.noise.white or not names or companion:
        return eff, ""
    pe = fitter.prediction_error(c.noise)
    if len(names) == 1:
        name = names[0]
        base = {k: v for k, v in eff.items() if k != name}
        new = pe._offset_closed_form([{**eff, name: pe.fit_range(base, name, incumbent=eff[name])}])[0]
    else:
        new = pe.refine(eff)
    _, _, yh = fitter.evaluate([new])
    if not (np.all(np.isfinite(yh[0])) and all(math.isfinite(new[k]) for k in names)):
        return eff, ""
    w = prewhiten(fitter.y - yh[0], fitter.fit_mask, fitter.hold_mask)
    if not w.sse_white <= c.sse_white or new == eff:
        return eff, ""
    sizes = ", ".join(f"{k} {eff[k]:.4g} -> {new[k]:.4g}" for k in names)
    return new, (
        f"sizes estimated by prediction error under the noise model {c.noise.describe()} (the one-step "
        f"errors on the fit blocks, not the output error): {sizes}; held-out prewhitened SSE "
        f"{c.sse_white:.4g} -> {w.sse_white:.4g}"
    )


def friction_chatter(sim: ModelSimulator, fc: float) -> float:
    """The amplitude by which the engine's friction loop chatters while the stage sticks: its relay of
    level ``fc`` switches every sub-step ``h`` (:attr:`ModelSimulator.friction_substeps` per sample),
    moving the output by about ``fc h |g|`` (``g = lim s G(s)``, the plant's high-frequency gain;
    relative degree one, a force into a mass). A sensor play narrower than that only smooths the
    simulator's chatter (a spurious pair friction + sensor_hysteresis of 1.2 % of the output's standard
    deviation in the mechanism sweep), so it is not a resolvable second effect beside friction. 0 for a
    plant of higher relative degree (no visible chatter)."""
    num, den = sim.nominal.plant.transfer_function()
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")
    den = np.trim_zeros(np.asarray(den, dtype=float), "f")
    if num.size == 0 or den.size - num.size != 1:
        return 0.0
    return abs(fc) * sim.data.dt / sim.friction_substeps * abs(float(num[0] / den[0]))


#: how many standard deviations of a candidate's residual an effect of time alone must move the output by
#: over the record to be told from a slow disturbance (:meth:`Fitter.score`)
DISTURBANCE_SPREAD = 4.0

#: lowest value the joint refinement may give a parameter (default 0: sizes)
_FLOORS = {
    "gain": 1e-9,
    "saturation": 1e-9,
    "sensor_clip": -math.inf,
    "output_map": -0.5,
    "input_map": -0.5,
    "sensor_fold": -math.inf,
    "sensor_drift": -math.inf,
    "rate_limit": 1e-9,
}


def _refit_effects(fitter: Fitter, effects: dict[str, float]) -> dict[str, float]:
    """A candidate's effects fitted again on ``fitter``'s (re-fitted) plant: one effect over its whole range
    (the same grid and zoom as on the model as given), two jointly from their values."""
    if not effects:
        return {}
    if len(effects) == 1:
        return fitter.fit_one({}, next(iter(effects)))
    return fitter.refine(dict(effects))


def _run_on(sim: ModelSimulator, batch: list[tuple[Plant, dict[str, float]]]) -> np.ndarray:
    """The outputs of each (plant, effects) of ``batch`` (one batched simulation); NaN for a plant the
    engine cannot load (an ARX whose re-fitted coefficients went unstable or onto the negative real axis)."""
    ok = [i for i, (p, _) in enumerate(batch) if loadable(p)]
    out = np.full((len(batch), sim.data.n), np.nan)
    if ok:
        out[ok] = sim.run([batch[i][1] for i in ok], plants=[batch[i][0] for i in ok])[0]
    return out


#: Effects that trade off against the plant's own dynamics (a lag against a time constant and a dead time,
#: a dead time against a time constant): their joint fit starts from a profile over their range.
TRADING = ("dead_time", "lag", "fractional_order")
PROFILE_POINTS = 3


def _profile_start(
    fitter: Fitter, p: TfParameters, name: str, x: np.ndarray, eff: dict[str, float]
) -> tuple[np.ndarray, dict[str, float]]:
    """A start for the joint fit of an effect that trades off against the plant's dynamics: the plant
    re-fitted (a few Gauss-Newton steps) at a few sizes of the effect spread geometrically over its range,
    and at its current size; the best on the fit blocks. Why: on a model fitted under the wrong structure
    the best size of the effect *with the model as given* is often the neutral one (a first-order-plus-dead-
    time model already bends its delay and time constant around a missing pole), while the joint optimum
    lies across a ridge -- the missing pole at its true size with the stand-in delay gone."""
    lo, hi = EXTENSIONS[name].bounds(fitter.sim.ctx)
    own = EXTENSIONS[name].profile_sizes(fitter.sim.ctx)
    sizes = [eff[name], *(own or np.geomspace(max(lo, 0.5 * fitter.sim.ctx.dt), 0.5 * hi, PROFILE_POINTS))]
    # the sizes' fits are independent: in lockstep, their simulations merged (the same rows as one by one)
    tasks = [partial(_profile_point, fitter, p, x, {**eff, name: float(v)}) for v in sizes]
    _, x_best, eff_best = min(in_lockstep(tasks, fitter.sim), key=lambda f: f[0])  # (the first of equals)
    return x_best, eff_best


def _profile_point(
    fitter: Fitter, p: TfParameters, x: np.ndarray, trial: dict[str, float]
) -> tuple[float, np.ndarray, dict[str, float]]:
    """One size of :func:`_profile_start`: the plant re-fitted with the effects ``trial`` held, its SSE."""
    xi, _ = fit_parameters(partial(_run_held, fitter.sim, trial), p, fitter.y, fitter.fit_mask, x, max_nfev=6)
    sse = float(fitter.sse(_run_on(fitter.sim, [(p.plant(xi), trial)]), fitter.fit_mask)[0])
    return sse, xi, trial


def _run_held(sim: ModelSimulator, effects: dict[str, float], batch: list[tuple[Plant, Any]]) -> np.ndarray:
    """Each plant of ``batch`` with the same ``effects`` held (a plant-only fit at a given effect size)."""
    return _run_on(sim, [(p, effects) for p, _ in batch])


def _joint_tf(
    fitter: Fitter,
    params: TfParameters,
    effects: dict[str, float],
    ref0: Ref,
    s: DiagnosisSettings,
) -> Candidate | None:
    """One candidate with the transfer function's parameters re-estimated jointly: the plant's parameters by
    least squares with the effects held, the effects over their whole range on that plant (the same grid
    search as on the model as given: a global start, the effects may be non-smooth in their parameters),
    then plant and effects together by least squares from there (a time constant and a dead time trade off
    along a narrow valley that alternating fits crawl along). None when every plant parameter is fixed or
    carried by the effect."""
    carried = [n for n, e in (("gain", "gain"), ("delay", "dead_time")) if e in effects]
    p = params.without(carried)
    if not p.free:
        return None
    run = partial(_run_on, fitter.sim)
    x, eff = fit_parameters(run, p, fitter.y, fitter.fit_mask, effects=effects)
    if len(effects) == 1 and next(iter(effects)) in TRADING:
        x, eff = _profile_start(fitter, p, next(iter(effects)), x, eff)
    elif effects:
        eff = _refit_effects(Fitter(fitter.sim.with_plant(p.plant(x)), s), eff)
    if effects:
        x, eff = fit_parameters(run, p, fitter.y, fitter.fit_mask, x, effects=eff, max_nfev=25)
    sub = Fitter(fitter.sim.with_plant(p.plant(x)), s)
    if "offset" in eff:
        eff = sub._offset_closed_form([eff])[0]
    c = sub.score(eff, ref0, k=len(eff) + len(p.free))
    c.plant, c.plant_change, c.n_plant, c.fitter = p.plant(x), p.describe(x), len(p.free), sub
    c.refit_detail = {
        "kind": getattr(p, "kind", "transfer_function"),
        "free": list(p.free),
        "fixed": list(p.fixed),
        "nominal_parameters": p.nominal_values(),
        "parameters": p.values(x),
    }
    if isinstance(c.plant, ArxPlant):  # the engine's ARX re-fit (closed loop, FOH): the report's fields
        a, b = list(c.plant.a), list(c.plant.b)
        nk = c.plant.delay_samples
        c.refit_detail.update(a=a, b=b, structure={"na": len(a) - 1, "nb": len(b), "nk": nk}, engine=True)
    return c


def _joint_arx(
    sub: Fitter,
    arx: Refit,
    effects: dict[str, float],
    ref0: Ref,
    s: DiagnosisSettings,
    nominal: ArxPlant | None = None,
) -> Candidate | None:
    """One candidate with the ARX's coefficients re-estimated jointly with ``effects`` (effects around the
    difference equation only, :data:`ARX_AROUND`): the effects first fitted over their whole range on the
    re-fitted ARX as it is (``sub``, the sequential fit: the same grid and zoom as on the model as given),
    then the delay, the coefficients and the effects together from there and from the ``nominal`` ARX
    (:func:`joint_arx`); scored by the
    engine like every candidate. Open loop at the model's ``ts`` with a held input only (where the
    difference equation is the extended model at the samples); with a first-order-hold input the
    coefficients and effects through the engine (:func:`_joint_arx_engine`), the sequential fit where that
    fails. None when the effect vanishes in the sequential fit (a limit never reached)."""
    seq = _refit_effects(sub, effects)
    if not all(math.isfinite(v) for v in seq.values()):
        return None
    data = sub.sim.data
    joint = None
    if s.hold != "zoh":  # the difference equation is not the extended model: the engine's joint re-fit
        engine = _joint_arx_engine(sub, arx, seq, ref0, s)
        if engine is not None:
            return engine
    else:
        ctrl = sub.sim.nominal.controller
        joint = joint_arx(
            arx, data, sub.fit_mask, sub.sim.ctx, seq, ctrl, s.refit.fix, s.min_improvement, nominal=nominal
        )
    plant, eff = (joint.plant, joint.effects) if joint is not None else (arx.plant, seq)
    fitter = Fitter(sub.sim.with_plant(plant), s) if joint is not None else sub
    if "offset" in eff:
        eff = fitter._offset_closed_form([eff])[0]
    n = joint.n_parameters if joint is not None else arx.n_parameters
    c = fitter.score(eff, ref0, k=len(eff) + n)
    shift = (
        joint.dead_time_change(arx.nominal[2]) if joint is not None else arx.dead_time_change
    )  # the delay the joint fit chose, read as delayest reads it
    how = "coefficients re-estimated with the effect"
    change = arx.describe() if joint is None else describe_arx_change(arx.nominal, plant, shift, how)
    c.plant, c.plant_change, c.n_plant, c.fitter = plant, change, n, fitter
    c.refit_detail = {
        "kind": "arx",
        **arx.to_dict(),
        "structure": {"na": len(plant.a) - 1, "nb": len(plant.b), "nk": plant.delay_samples},
        "a": list(plant.a),
        "b": list(plant.b),
        "dead_time_change": shift,
        "description": change,
        "joint": joint is not None,
        "sequential": {
            "parameters": dict(seq),
            "sse_fit": finite_or_none(joint.sequential_sse_fit) if joint is not None else None,
        },
        "delays_tried": joint.delays if joint is not None else [arx.nk],
    }
    return c


def _joint_candidates(
    nominal: Loop,
    data: Data,
    fitter: Fitter,
    s: DiagnosisSettings,
    ref0: Ref,
    effect_sets: list[dict[str, float]],
    arx_start: Refit | None = None,
) -> tuple[list[Candidate], Refit | None]:
    """Every effect set (the first one empty: the re-fit only) fitted with the nominal model's parameters
    re-estimated. ARX models: the structure search (:func:`refit_arx`) once (the re-fit only), then each
    set's effects around the difference equation with the coefficients, delay and orders re-estimated
    (:func:`_joint_arx`); the effects that are an ARX's own structure (gain, dead time, lag:
    :data:`fopidlab.diagnosis.refit.ARX_STRUCTURE`) are dropped from a set -- the re-fit estimates them --
    so a set of only those is the re-fit only. Transfer functions: :func:`_joint_tf` per effect set."""
    plant = nominal.plant
    if isinstance(plant, ArxPlant):
        arx = arx_start or refit_arx(plant, data, fitter.fit_mask, fitter.hold_mask, s.max_lag, s.refit.fix)
        if arx is None:  # closed loop (or another sampling time): the coefficients through the engine
            return _joint_arx_closed(plant, fitter, s, ref0, effect_sets), None
        sub = Fitter(fitter.sim.with_plant(arx.plant), s)
        only = sub.score({}, ref0, k=arx.n_parameters)
        only.plant, only.plant_change, only.n_plant = arx.plant, arx.describe(), arx.n_parameters
        only.fitter = sub
        only.refit_detail = {"kind": "arx", **arx.to_dict()}
        out = [only]
        seen: set[frozenset[str]] = {frozenset()}
        for eff in effect_sets:
            around = frozenset(k for k in eff if k in ARX_AROUND)
            if around in seen:  # with the structure effects dropped: a set already fitted
                continue
            seen.add(around)
            c = _joint_arx(sub, arx, {k: v for k, v in eff.items() if k in around}, ref0, s, nominal=plant)
            if c is not None:
                out.append(c)
        return out, arx
    params = TfParameters(plant, s.refit.fix, delay_unit=data.dt)
    # independent fits: in lockstep, their simulations merged (one engine call per round)
    joint = in_lockstep([partial(_joint_tf, fitter, params, eff, ref0, s) for eff in effect_sets], fitter.sim)
    return [c for c in joint if c is not None], None


def _joint_arx_closed(
    plant: ArxPlant, fitter: Fitter, s: DiagnosisSettings, ref0: Ref, effect_sets: list[dict[str, float]]
) -> list[Candidate]:
    """The ARX re-fit where the structure search does not apply (a closed-loop record, another sampling
    time): the coefficients re-estimated through the engine with each effect set (:class:`ArxParameters`,
    :func:`_joint_tf`), the orders and ``nk`` kept -- an added delay is the ``dead_time`` effect, fitted
    with them. The gain error is the coefficients' own (:data:`ARX_ENGINE_CARRIED`, dropped)."""
    # duck-typed: ArxParameters has the TfParameters interface that _joint_tf and fit_parameters use
    params = cast(TfParameters, ArxParameters(plant, s.refit.fix))
    if not params.free:
        return []
    seen: list[dict[str, float]] = []
    for eff in effect_sets:
        kept = {k: v for k, v in eff.items() if k not in ARX_ENGINE_CARRIED}
        if kept not in seen:
            seen.append(kept)
    joint = in_lockstep([partial(_joint_tf, fitter, params, kept, ref0, s) for kept in seen], fitter.sim)
    return [c for c in joint if c is not None]


def _joint_arx_engine(
    sub: Fitter, arx: Refit, effects: dict[str, float], ref0: Ref, s: DiagnosisSettings
) -> Candidate | None:
    """:func:`_joint_arx` with a first-order-hold input: the structure search's ARX (``sub``'s plant) and
    ``effects`` re-fitted together through the engine (:class:`ArxParameters`), which simulates the held
    input as the record has it; the structure the search found is kept."""
    c = _joint_tf(sub, cast(TfParameters, ArxParameters(arx.plant, s.refit.fix)), effects, ref0, s)
    if c is None or c.plant is None:
        return None
    assert isinstance(c.plant, ArxPlant)
    how = "coefficients re-estimated with the effect through the engine (FOH input)"
    c.plant_change = describe_arx_change(arx.nominal, c.plant, arx.dead_time_change, how)
    c.refit_detail = {
        **arx.to_dict(),
        **c.refit_detail,
        "kind": "arx",
        "description": c.plant_change,
        "joint": True,
        "delays_tried": [arx.nk],
    }
    return c


def _parameter_count(plant: Plant) -> int:
    """Coefficients of the nominal plant (what a re-fit would estimate): ARX a[1:] and b, else the transfer
    function's numerator and monic denominator."""
    if isinstance(plant, ArxPlant):
        return len(plant.a) - 1 + len(plant.b)
    num, den = plant.transfer_function()
    return int(np.trim_zeros(np.atleast_1d(num), "f").size + np.atleast_1d(den).size - 1)


def _grow_pairs(
    fitter: Fitter, heads: list[Candidate], names: list[str]
) -> list[tuple[float, dict[str, float], str]]:
    """Every extension in ``names`` added to each single effect in ``heads`` (each pair once), fitted in one
    dimension on top of the head's fit: (fit-part SSE, effects, head), best fit first. The pairs' fits are
    independent: in lockstep (:func:`~fopidlab.diagnosis.lockstep.in_lockstep`)."""
    jobs: list[tuple[dict[str, float], str, str]] = []
    seen: set[frozenset[str]] = set()
    for single in heads:
        head = next(iter(single.effects))
        for name in names:
            if name == head or frozenset((head, name)) in seen:
                continue
            seen.add(frozenset((head, name)))
            jobs.append((dict(single.effects), name, head))
    fitted = in_lockstep([partial(_grow_one, fitter, base, name) for base, name, _ in jobs], fitter.sim)
    prelim = [(sse, eff, head) for (sse, eff), (_, _, head) in zip(fitted, jobs, strict=True)]
    prelim.sort(key=lambda t: t[0])
    return prelim


def _grow_one(fitter: Fitter, base: dict[str, float], name: str) -> tuple[float, dict[str, float]]:
    eff = fitter.fit_one(base, name)
    return float(fitter.evaluate([eff])[0][0]), eff


def fit_and_score(fitter: Fitter, base: dict[str, float], name: str, ref: Ref) -> Candidate:
    """Extension ``name`` fitted on top of ``base`` (:meth:`Fitter.fit_one`) and scored against ``ref``: one
    candidate of the single-effect stage (a task for :func:`~fopidlab.diagnosis.lockstep.in_lockstep`)."""
    eff = fitter.fit_one(base, name)
    return fitter.score(eff, ref, k=len(eff))  # friction refined by a Stribeck curve: 3 parameters


def refine_and_score(
    fitter: Fitter, effects: dict[str, float], refine: bool, ref: Ref, base: tuple[str, ...], k: int = 1
) -> Candidate:
    """A pair refined jointly (:meth:`Fitter.refine`, when ``refine``) and scored against ``ref``: one
    candidate of the pair stages (a task for :func:`~fopidlab.diagnosis.lockstep.in_lockstep`)."""
    return fitter.score(fitter.refine(effects) if refine else effects, ref, base=base, k=k)
