"""Fitting the extensions, scoring them on held-out data, and selecting the cause (:func:`diagnose`).

Fit / held-out split (``split: blocks``, default): the record is cut into ``blocks`` contiguous blocks (16)
and alternate blocks are fitted and held out. Why not "first part / rest": a single-step record carries its
information in the transient at its start, so a time split would hold out only the steady state, where dead
time, lag and gain errors leave almost no trace. The simulation always runs over the whole record (it is a
simulation-error model); only the squared errors are counted on one part or the other. ``split: time`` fits
the first ``fit_fraction`` and holds out the rest (for long multi-step records).

Significance (why this test): under the null hypothesis (nominal model right, white noise) a 1-parameter
extension fitted elsewhere lowers the held-out SSE by O(1/N) only, so ``F = (SSE0 - SSE1) / (SSE1 / (N_eff -
1))`` is F(1, N_eff - 1)-distributed at most; ``N_eff = N_heldout / (1 + 2 sum rho_k)`` (the integrated
autocorrelation time of the candidate's residuals, summed while significant) keeps the test honest on
coloured residuals. A cause is named only when the test passes *and* the held-out SSE drops by a minimum
relative amount *and* the size is one the record resolves (:func:`fopidlab.diagnosis.extensions.resolvable`).

Selection: ties within 2 % go to the more parsimonious explanation (:data:`PARSIMONY`); static input
nonlinearities are not tried on a two-level input, where each is a gain error. A second effect is added by
forward selection with a beam (every extension on top of each of the 3 best single effects, the best pairs
refined jointly by Nelder-Mead) and the same test; when no single effect is significant, pairs are still
tried (two effects that only show together).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
import scipy.optimize
import scipy.signal
import scipy.stats

from fopidlab.diagnosis.data import Data, validate_record
from fopidlab.diagnosis.export import finite_or_none
from fopidlab.diagnosis.extensions import EXTENSIONS, default_catalogue, extended_loop, resolvable
from fopidlab.diagnosis.identifiability import identifiability, tried_extensions
from fopidlab.diagnosis.noise import NoiseModel, fit_noise_model, prewhiten
from fopidlab.diagnosis.refit import (
    ARX_AROUND,
    Refit,
    TfParameters,
    check_refit_names,
    describe_arx_change,
    fit_parameters,
    joint_arx,
    negative_real_poles,
    refit_arx,
    simulate_arx,
)
from fopidlab.diagnosis.settings import DiagnosisSettings
from fopidlab.diagnosis.simulate import ModelSimulator
from fopidlab.diagnosis.staticmap import static_map_report
from fopidlab.errors import ConfigError
from fopidlab.models.plants import ArxPlant, Plant
from fopidlab.sim.engine import Loop
from fopidlab.sim.response import measure_oscillation
from fopidlab.sim.specs import step_info
from fopidlab.sysid.residuals import level_correlations, nrmse_fit, residual_tests
from fopidlab.threads import one_blas_thread


def _step_metrics(t: np.ndarray, y: np.ndarray, amplitude: float, t0: float, y_final: float | None) -> dict:
    sel = t >= t0
    specs = step_info(t[sel] - t0, y[sel], reference=amplitude, y_final=y_final)
    row = specs.row(0)
    keys = ("overshoot_pct", "rise_time", "settling_time", "peak", "peak_time", "y_final")
    return {k: (float(row[k]) if math.isfinite(row[k]) else None) for k in keys}


def _oscillation_metrics(t: np.ndarray, y: np.ndarray) -> dict | None:

    osc = measure_oscillation(t, y, settle_fraction=0.5)
    if not math.isfinite(osc["frequency"]):
        return None
    return {
        "amplitude": float(osc["amplitude"]),
        "frequency": float(osc["frequency"]),
        "period": float(osc["period"]),
        "mean": float(osc["mean"]),
    }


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

    def sse(self, yhat: np.ndarray, mask: np.ndarray) -> np.ndarray:
        e = (self.y[None, :] - yhat)[:, mask]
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
        ext = EXTENSIONS[name]
        grid = np.sort(np.unique(ext.grid(self.sim.ctx, self.s.grid)))
        best = self._search(base, name, grid)
        best = self._zoom(base, name, grid, best, rounds)
        _, hi_b = ext.bounds(self.sim.ctx)
        if name == "saturation" and best >= 0.999 * hi_b:
            best = math.inf
        if name == "sensor_clip" and best >= hi_b - 1e-3 * (hi_b - float(grid[0])):
            best = math.inf  # at the top of its range: no limit
        if name == "rate_limit" and best >= 0.999 * hi_b:
            best = math.inf  # as fast as a step in one sample: no limit
        return {**base, name: float(best)}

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

        def make(x: np.ndarray) -> dict[str, float]:
            c = dict(effects)
            for k, xi in zip(names, x, strict=True):
                c[k] = max(floor[k], float(xi) * scale[k])
            return self._offset_closed_form([c])[0]

        def f(x: np.ndarray) -> float:
            sse = float(self.evaluate([make(x)])[0][0])
            return sse if math.isfinite(sse) else 1e300

        x0 = np.array([effects[k] / scale[k] for k in names])
        simplex = [x0] + [x0 + 0.1 * np.eye(len(names))[i] for i in range(len(names))]
        res = scipy.optimize.minimize(
            f,
            x0,
            method="Nelder-Mead",
            options={"initial_simplex": np.array(simplex), "xatol": 1e-4, "fatol": 0.0, "maxfev": max_evals},
        )
        best = make(res.x) if res.fun <= f(x0) else make(x0)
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
            c.significant = c.significant and c.resolvable
        elif math.isfinite(s1) and s1 == 0.0:
            c.rel_improvement, c.p_value, c.significant = 1.0, 0.0, True
        return c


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


def _segments(mask: np.ndarray) -> list[slice]:
    """The contiguous runs of ``mask`` (the fit blocks), as slices."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _lagged(x: np.ndarray, lags: range | list[int]) -> np.ndarray:
    """Columns ``x(t - k)`` for each k of ``lags`` (zeros before the start)."""
    n = x.size
    return np.column_stack([np.concatenate([np.zeros(k), x[: n - k]]) for k in lags])


def _heldout_test(
    e: np.ndarray,
    pred: np.ndarray,
    cols: np.ndarray,
    fit: np.ndarray,
    hold: np.ndarray,
    k: int,
    settings: DiagnosisSettings,
    corrected_noise: bool = False,
) -> dict[str, Any]:
    """A correction of the residual ``e`` (``k`` parameters fitted on ``fit``) scored on ``hold``: relevant
    when its output-error fit ``pred`` lowers the held-out SSE (against the fit blocks' mean) by
    ``min_improvement``; significant when the same regressors ``cols`` (n, m) predict the *prewhitened*
    residual on the held-out blocks, F test at ``alpha``. Prewhitened (generalised least squares) with a
    noise model fitted on the fit blocks: the residual's own, or (``corrected_noise``) the *corrected*
    residual's ``e - pred``. Under the null (the residual is noise the input does not drive) the correction
    is ~0, either noise model the residual's own, its prewhitened errors white and the F test exact. Under
    the alternative the corrected residual's noise model is the one left once the input-driven misfit is
    removed, where the residual's own has absorbed the misfit's poles (a resonance) and whitened much of it
    away: the dynamic correction (one composite regressor simulated from the input) uses it; the static one
    (16 free regressors, which can follow part of a slow disturbance on a short record and so whiten the
    corrected residual beyond the noise) the residual's own. Why not each with its own noise model: an
    output-error correction of a near-unit-root residual can raise the one-step error while it removes most
    of the simulation error."""
    e_hold = e[hold]
    base = e - np.mean(e[fit])
    sse0 = float(np.sum(base[hold] ** 2))
    sse1 = float(np.sum((e_hold - pred[hold]) ** 2))
    nm = fit_noise_model(e - pred - np.mean((e - pred)[fit]) if corrected_noise else base, fit)
    we = nm.whiten(e)
    one = nm.whiten(np.ones(e.size))[:, None]
    wx = np.column_stack([one, nm.whiten(cols.T).T])
    t0, *_ = np.linalg.lstsq(one[fit], we[fit], rcond=None)
    t1, *_ = np.linalg.lstsq(wx[fit], we[fit], rcond=None)
    w0 = float(np.sum((we - one @ t0)[hold] ** 2))
    w1 = float(np.sum((we - wx @ t1)[hold] ** 2))
    n_eff = float(hold.sum())
    rel = (sse0 - sse1) / sse0 if sse0 > 0 else 0.0
    f_stat = ((w0 - w1) / k) / (w1 / (n_eff - k)) if w1 > 0 and w0 > w1 else 0.0
    p = float(scipy.stats.f.sf(f_stat, k, n_eff - k)) if f_stat > 0 else 1.0
    return {
        "relative_improvement": float(rel),
        "p_value": p,
        "n_eff": float(n_eff),
        "predictable": bool(p < settings.alpha and rel >= settings.min_improvement),
    }


def _stable(a: np.ndarray) -> np.ndarray:
    """A denominator with its poles outside the unit circle reflected inside (same magnitude response)."""
    r = np.roots(a)
    if r.size == 0 or np.all(np.abs(r) < 0.999):
        return a
    r = np.where(np.abs(r) >= 1.0, 1.0 / np.conj(r), r)
    r = np.where(np.abs(r) > 0.999, 0.999 * r / np.abs(r), r)
    return np.real(np.poly(r))


#: the generic output-error correction of :func:`remaining_structure`: poles, input terms (lags 0 .. nb-1)
#: and Steiglitz-McBride iterations
OE_POLES, OE_ZEROS, OE_ITERATIONS = 3, 3, 5


def _output_error_correction(e: np.ndarray, u: np.ndarray, fit: np.ndarray) -> tuple[np.ndarray, int]:
    """``(B(q) u + c) / A(q)`` fitted to the residual ``e`` on the fit blocks by the Steiglitz-McBride
    iteration (MATLAB's ``stmcb``: the ARX equation ``A e = B u + c`` solved by least squares with its terms
    prefiltered by the last ``1 / A``, which converges towards the output-error fit). Each fit block gives
    the rows whose lags lie inside it, filtered on their own, so that no held-out sample enters the fit; the
    correction is then simulated from the input alone over the whole record. Returns it and the first row it
    is scored from (the longest lag)."""
    na, nb = OE_POLES, OE_ZEROS
    lag = max(na, nb)
    blocks = []
    for s in _segments(fit):
        if s.stop - s.start > 2 * lag:
            es, us = e[s], u[s]
            terms = [-_lagged(es, range(1, na + 1)), _lagged(us, range(nb)), np.ones((es.size, 1))]
            blocks.append((np.column_stack(terms)[lag:], es[lag:]))
    if not blocks:
        return np.zeros_like(e), lag
    a = np.ones(1)
    theta = np.zeros(na + nb + 1)
    for _ in range(OE_ITERATIONS + 1):
        rows = np.vstack([scipy.signal.lfilter([1.0], a, X, axis=0) for X, _ in blocks])
        target = np.concatenate([scipy.signal.lfilter([1.0], a, t) for _, t in blocks])
        theta, *_ = np.linalg.lstsq(rows, target, rcond=None)
        a = _stable(np.concatenate([[1.0], theta[:na]]))
    b, c = theta[na : na + nb], theta[-1]
    ones = np.ones(e.size)

    def simulate(x: np.ndarray) -> np.ndarray:
        aa = _stable(np.concatenate([[1.0], x[:na]]))
        return scipy.signal.lfilter(x[na : na + nb], aa, u) + scipy.signal.lfilter([x[-1]], aa, ones)

    # then the output-error fit itself (the correction simulated over the whole record from the input, its
    # error counted on the fit blocks): the Steiglitz-McBride start restarts its filters in every short
    # block and leaves much of a lightly damped mode unfitted
    x0 = np.concatenate([a[1:], b, [c]])
    mask = fit & (np.arange(e.size) >= lag)
    try:
        sol = scipy.optimize.least_squares(lambda x: (simulate(x) - e)[mask], x0, max_nfev=60)
        x = (
            sol.x
            if np.all(np.isfinite(sol.fun)) and sol.cost <= 0.5 * np.sum((simulate(x0) - e)[mask] ** 2)
            else x0
        )
    except (ValueError, np.linalg.LinAlgError):
        x = x0
    return simulate(x), lag


def remaining_structure(
    fitter: Fitter, yhat: np.ndarray, u: np.ndarray, settings: DiagnosisSettings
) -> dict[str, Any]:
    """Is the residual of a model still predictable from the input? Two generic corrections are fitted to
    the residual on the fit blocks and scored on the held-out blocks with the diagnosis' own F test
    (:func:`_heldout_test`: effective sample size, ``alpha``, ``min_improvement``):

    * ``static``: least squares on the input at lags 0, 1, 2, 4, ... up to ``max_lag``, the model output, and
      piecewise-linear maps of the input's and the output's levels (level-dependent gains of either side);
    * ``dynamic``: a third-order output-error correction ``B(q) / A(q) u`` (:func:`_output_error_correction`),
      simulated from the input alone. It reaches what the sparse lags miss: a lightly damped mode that rings
      for tens of samples (an unmodelled resonance that a dead time has half absorbed by its phase lag). A
      third order holds a resonant pair and a real pole; the order is not critical: orders 2 to 4 give the
      same verdicts on the seeded sweep and the real records of docs/case-studies.md (the resonance flagged
      at p <= 5e-11, every other case with a cause at p >= 0.004 against ``alpha`` = 1e-3).

    Why: an extension can be significant against the nominal model and still leave the input-output
    relation wrong (an offset standing in for a static output nonlinearity's mean, a dead time for a
    resonance's phase); then the catalogue has not explained the record, and the verdict is
    ``unexplained``. Neither correction uses time or the past residual: a drift or a slow load is a
    disturbance, which the input does not drive (it is :func:`noise_model_check`'s business)."""
    y = fitter.y
    e = y - yhat
    lags = [0] + [k for k in (1, 2, 4, 8, 16, 32) if k <= settings.max_lag]
    n = e.size
    L = max(lags)
    cols = [np.concatenate([np.zeros(k), u[: n - k]]) for k in lags]
    cols.append(yhat)
    for x in (
        u,
        yhat,
    ):  # piecewise-linear level maps (hinges at the quartiles): they do not extrapolate wildly
        cols += [np.maximum(x - q, 0.0) for q in np.percentile(x, (25, 50, 75))]
    cols.append(np.ones(n))
    X = np.column_stack(cols)
    valid = np.arange(n) >= L
    fit = fitter.fit_mask & valid
    hold = fitter.hold_mask & valid
    if min(fit.sum(), hold.sum()) < 4 * X.shape[1]:  # too short a record to test the corrections on
        return {"relative_improvement": 0.0, "p_value": 1.0, "n_eff": float(hold.sum()), "predictable": False}
    scale = np.maximum(np.max(np.abs(X[fit]), axis=0), 1e-300)
    theta, *_ = np.linalg.lstsq(X[fit] / scale, e[fit], rcond=None)
    static = _heldout_test(
        e, (X / scale) @ theta, X[:, :-1] / scale[:-1], fit, hold, X.shape[1] - 1, settings
    )
    pred, lag = _output_error_correction(e, u, fitter.fit_mask)
    after = np.arange(n) >= lag
    dynamic = _heldout_test(
        e,
        pred,
        pred[:, None],
        fitter.fit_mask & after,
        fitter.hold_mask & after,
        OE_POLES + OE_ZEROS,
        settings,
        corrected_noise=True,
    )
    flagged = [t for t in (static, dynamic) if t["predictable"]]
    lead = min(flagged or [static], key=lambda t: t["p_value"])
    return {
        **lead,
        "predictable": bool(flagged),
        "by": ("static" if lead is static else "dynamic") if flagged else None,
        "static": static,
        "dynamic": dynamic,
    }


def noise_model_check(
    fitter: Fitter, y_nominal: np.ndarray, y_extended: np.ndarray, settings: DiagnosisSettings
) -> dict[str, Any]:
    """Does the extended model contradict a noise model? The held-out simulation error cannot tell a real
    effect from one that bends the model's response towards a slow disturbance: with the disturbance's
    correlation time longer than a block, the fit and held-out blocks share it, and a one-parameter effect
    with a rugged fit (a coarse quantizer re-placing every input level) can follow it on both. The
    prediction-error view can: each residual gets its noise model (:mod:`fopidlab.diagnosis.noise`, fitted on
    the fit blocks), and their one-step
    prediction errors are compared on the held-out blocks, as a Box-Jenkins model with the deterministic part
    fixed would be scored. If the effect is real the extended residual is the disturbance alone, while the
    nominal residual is the same disturbance plus an input-driven misfit independent of it, which no
    predictor from its past predicts better than the disturbance alone is predicted: the extended model's
    one-step error is not larger than the nominal's. If it is significantly larger (the diagnosis' F test,
    one-sided, ``alpha`` and ``min_improvement``), the effect has added an input-driven error the
    disturbance model cannot predict: it fitted the disturbance, not the plant. The test only vetoes: on a
    slow single-step record a smooth misfit is predictable from its own past, so a real effect may gain
    nothing here (the TCLab 1 s gain error gains 2 %), and a gain is not asked for."""
    fit, hold = fitter.fit_mask, fitter.hold_mask
    rows = hold & (np.arange(fitter.y.size) >= 3)
    if min(int(fit.sum()), int(rows.sum())) < 30:
        return {"relative_increase": 0.0, "p_value": 1.0, "n_eff": float(rows.sum()), "contradicted": False}
    s_nom = prewhiten(fitter.y - y_nominal, fit, rows).sse_white
    s_ext = prewhiten(fitter.y - y_extended, fit, rows).sse_white
    n_eff = float(rows.sum())
    rel = (s_ext - s_nom) / s_nom if s_nom > 0 else 0.0
    f_stat = (s_ext - s_nom) / (s_nom / (n_eff - 1)) if s_nom > 0 and s_ext > s_nom else 0.0
    p = float(scipy.stats.f.sf(f_stat, 1, n_eff - 1)) if f_stat > 0 else 1.0
    return {
        "relative_increase": float(rel),
        "p_value": p,
        "n_eff": float(n_eff),
        "contradicted": bool(p < settings.alpha and rel >= settings.min_improvement),
    }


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
    """Diagnose the discrepancy between ``nominal`` and ``data`` (see the module docstring)."""
    return _diagnose(nominal, data, settings or DiagnosisSettings())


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
    stage1 = []
    for name in names:
        eff = fitter.fit_one({}, name)
        c = fitter.score(eff, ref0)
        candidates.append(c)
        stage1.append(c)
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
    # backlash -- is not a trap), and the best pair is tested against the best single effect.
    if chosen is not None and s.max_effects >= 2 and len(chosen.effects) == 1:
        first = next(iter(chosen.effects))
        stage2 = []
        heads = [c for c in sorted(sig, key=lambda c: c.sse_hold) if c.sse_hold <= 5.0 * chosen.sse_hold]
        # the pairs that fit best are refined jointly (the others keep their one-dimensional fit)
        prelim = _grow_pairs(fitter, heads[: s.beam], names)
        for rank, (sse_fit, eff, head) in enumerate(prelim):
            # a pair whose one-dimensional fit is not even half-way to a significant reduction is left as is
            if rank < 3 and sse_fit < chosen.sse_fit * (1.0 - 0.5 * s.min_improvement):
                eff = fitter.refine(eff)
            c = fitter.score(eff, chosen.ref, base=(first,) if head == first else (head,))
            candidates.append(c)
            stage2.append(c)
        sig2 = [c for c in stage2 if c.significant]
        if sig2:
            pair = _pick(sig2)
            names2 = list(pair.effects)
            steps.append(
                f"second effect: {' + '.join(names2)} together "
                f"(held-out SSE -{100 * pair.rel_improvement:.1f} % "
                f"below {first} alone, p = {pair.p_value:.2g})"
            )
            chosen = pair
        else:
            steps.append(f"no second effect improves on {first} significantly")
    final, arx, explanation = _parametric_vs_structural(
        nominal, data, fitter, s, ref0, stage1, chosen, steps, arx_start
    )
    candidates.extend(explanation.pop("joint", []))
    applied = dict(final.effects) if final is not None else {}  # the effects simulated on final's plant
    effects = dict(applied)  # the effects reported
    if final is not None and final.plant is not None and not applied:
        shift = _delay_change(nominal.plant, final, arx)
        effects = {"dead_time": shift} if shift else {}
    elif final is not None and final.refit_detail.get("dead_time_change"):
        # an ARX re-fitted jointly with an effect and its delay changed: both are named
        effects["dead_time"] = float(final.refit_detail["dead_time_change"])
    f_final = final.fitter if final is not None and final.fitter is not None else fitter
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
            (next(iter(c.effects)), c.sse_hold)
            for c in candidates
            if len(c.effects) == 1 and c.plant is None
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


def _refit_effects(fitter: Fitter, effects: dict[str, float]) -> dict[str, float]:
    """A candidate's effects fitted again on ``fitter``'s (re-fitted) plant: one effect over its whole range
    (the same grid and zoom as on the model as given), two jointly from their values."""
    if not effects:
        return {}
    if len(effects) == 1:
        return fitter.fit_one({}, next(iter(effects)))
    return fitter.refine(dict(effects))


def _run_on(sim: ModelSimulator, batch: list[tuple[Plant, dict[str, float]]]) -> np.ndarray:
    """The outputs of each (plant, effects) of ``batch`` (one batched simulation)."""
    return sim.run([e for _, e in batch], plants=[p for p, _ in batch])[0]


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
    run = partial(_run_on, fitter.sim)
    best: tuple[float, np.ndarray, dict[str, float]] | None = None
    for v in sizes:
        trial = {**eff, name: float(v)}
        xi, _ = fit_parameters(
            partial(_run_held, fitter.sim, trial), p, fitter.y, fitter.fit_mask, x, max_nfev=6
        )
        sse = float(fitter.sse(run([(p.plant(xi), trial)]), fitter.fit_mask)[0])
        if best is None or sse < best[0]:
            best = (sse, xi, trial)
    assert best is not None
    return best[1], best[2]


def _run_held(sim: ModelSimulator, effects: dict[str, float], batch: list[tuple[Plant, Any]]) -> np.ndarray:
    """Each plant of ``batch`` with the same ``effects`` held (a plant-only fit at a given effect size)."""
    return sim.run([effects] * len(batch), plants=[p for p, _ in batch])[0]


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
        "kind": "transfer_function",
        "free": list(p.free),
        "fixed": list(p.fixed),
        "nominal_parameters": p.nominal_values(),
        "parameters": p.values(x),
    }
    return c


def _joint_arx(
    sub: Fitter, arx: Refit, effects: dict[str, float], ref0: Ref, s: DiagnosisSettings
) -> Candidate | None:
    """One candidate with the ARX's coefficients re-estimated jointly with ``effects`` (effects around the
    difference equation only, :data:`ARX_AROUND`): the effects first fitted over their whole range on the
    re-fitted ARX as it is (``sub``, the sequential fit: the same grid and zoom as on the model as given),
    then the delay, the coefficients and the effects together from there (:func:`joint_arx`); scored by the
    engine like every candidate. Open loop at the model's ``ts`` with a held input only (where the
    difference equation is the extended model at the samples); elsewhere the sequential fit is the
    candidate. None when the effect vanishes in the sequential fit (a limit never reached)."""
    seq = _refit_effects(sub, effects)
    if not all(math.isfinite(v) for v in seq.values()):
        return None
    data = sub.sim.data
    joint = None
    if s.hold == "zoh":
        ctrl = sub.sim.nominal.controller
        joint = joint_arx(arx, data, sub.fit_mask, sub.sim.ctx, seq, ctrl, s.refit.fix, s.min_improvement)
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
        if arx is None:
            return [], None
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
            c = _joint_arx(sub, arx, {k: v for k, v in eff.items() if k in around}, ref0, s)
            if c is not None:
                out.append(c)
        return out, arx
    params = TfParameters(plant, s.refit.fix, delay_unit=data.dt)
    joint = [_joint_tf(fitter, params, eff, ref0, s) for eff in effect_sets]
    return [c for c in joint if c is not None], None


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
            steps.append(
                f"the re-fitted model ({final.label()}) explains the record only in part ({reason}): not "
                "accepted, the model as given is kept"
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


def _resid(
    e: np.ndarray, u: np.ndarray, masks: tuple[np.ndarray, np.ndarray], s: DiagnosisSettings, kind: str
) -> dict[str, Any]:
    """MATLAB-resid-style tests of one fit's output error with its own noise model (chosen on the fit
    blocks): the cross-correlation of the prewhitened error with past inputs tests the input-output model,
    the output error's colour is reported with the noise model that carries it."""
    wt = prewhiten(e, *masks)
    out = residual_tests(e, u, s.max_lag, kind, w=wt.w if np.all(np.isfinite(wt.w)) else None)
    out["noise_model"] = wt.noise.to_dict()
    return out


def residual_pointers(data: Data, y_model: np.ndarray, rt: dict[str, Any], max_lag: int) -> list[str]:
    """What a residual points at, in words (the report's list when the verdict is ``unexplained``): lags
    outside the 99 % band, and correlation with the input level, the model output's level and time (each
    prewhitened by the residual's noise model, :func:`level_correlations`)."""
    e = data.y - y_model
    out: list[str] = []
    acf = rt.get("prewhitened_autocorrelation_outside", rt["autocorrelation_outside"])
    if len(acf) > rt["allowed_outside"]:
        out.append(
            f"autocorrelation outside the 99 % band (+-{rt['bound_99']:.3g}) at {len(acf)} of "
            f"{rt['max_lag']} lags of the prewhitened error (first {acf[0]}): the low-order noise model "
            "does not whiten it (a disturbance of higher order, or a dynamic the model lacks)"
        )
    past = [k for k in rt["cross_correlation_outside"] if k >= 0]
    if past:
        out.append(
            f"cross-correlation with past inputs outside the band at lags {_lag_ranges(past)}: the model's "
            "response to the input is wrong there"
        )
    signals = {
        "the input level": data.u if data.u is not None else data.input,
        "the output level (the model's)": y_model,
        "time": data.t,
    }
    nm = rt.get("noise_model")
    whiten = NoiseModel(tuple(nm["a"]), tuple(nm["c"])).whiten if nm else None
    for c in level_correlations(e, signals, whiten):
        if c["significant"]:
            sign = "grows" if c["r"] > 0 else "falls"
            out.append(
                f"the residual {sign} with {c['name']} (r = {c['r']:+.2f}, 99 % band +-{c['bound']:.2f} with "
                f"{c['n_eff']:.0f} effective samples)"
            )
    return out


def _lag_ranges(lags: list[int]) -> str:
    """[1, 2, 3, 7] -> '1-3, 7'."""
    parts: list[str] = []
    start = prev = lags[0]
    for k in [*lags[1:], None]:
        if k is not None and k == prev + 1:
            prev = k
            continue
        parts.append(f"{start}" if start == prev else f"{start}-{prev}")
        if k is not None:
            start = prev = k
    return ", ".join(parts)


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
    dimension on top of the head's fit: (fit-part SSE, effects, head), best fit first."""
    prelim: list[tuple[float, dict[str, float], str]] = []
    seen: set[frozenset[str]] = set()
    for single in heads:
        head = next(iter(single.effects))
        for name in names:
            if name == head or frozenset((head, name)) in seen:
                continue
            seen.add(frozenset((head, name)))
            eff = fitter.fit_one(dict(single.effects), name)
            prelim.append((float(fitter.evaluate([eff])[0][0]), eff, head))
    prelim.sort(key=lambda t: t[0])
    return prelim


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
    Pairs are grown from the ``beam`` singles that improved most, fitted and refined like stage 2, and
    tested against the nominal model with 2 parameters."""
    heads = [c for c in sorted(stage1, key=lambda c: c.sse_hold) if c.rel_improvement > 0][: s.beam]
    prelim = _grow_pairs(fitter, heads, names)
    if not prelim:
        return None
    sse_fit0 = float(fitter.evaluate([{}])[0][0])
    pairs = []
    for rank, (sse_fit, eff, _head) in enumerate(prelim):
        if sse_fit >= sse_fit0 * (1.0 - s.min_improvement):
            break  # sorted: the rest improve the fit even less
        if rank < 3:
            eff = fitter.refine(eff)
        c = fitter.score(eff, ref0, base=(), k=2)
        candidates.append(c)
        pairs.append(c)
    sig = [c for c in pairs if c.significant]
    return _pick(sig) if sig else None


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
    """The best significant candidate; among those within 2 % of the best held-out SSE, the most parsimonious
    (a gain error before an input quantizer that mimics it on a two-level input, ...)."""
    best = min(c.sse_hold for c in cands)
    close = [c for c in cands if c.sse_hold <= best * (1.0 + TIE_TOLERANCE)]

    def rank(c: Candidate) -> int:
        new = [k for k in c.effects if k not in c.base]
        return PARSIMONY.index(new[0]) if new and new[0] in PARSIMONY else len(PARSIMONY)

    return min(close, key=rank)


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


def _is_step_like(data: Data) -> bool:
    if data.kind == "closed":
        return True
    assert data.u is not None
    changes = np.flatnonzero(np.abs(np.diff(data.u)) > 0)
    return changes.size == 1 or (changes.size == 0 and data.u[0] != 0)


def _metrics(
    data: Data,
    sim: ModelSimulator,
    y_nom: np.ndarray,
    y_ext: np.ndarray,
    fitter: Fitter,
    u_nom: Any,
    u_ext: Any,
) -> dict[str, Any]:
    y = data.y
    out: dict[str, Any] = {}
    for label, mask in (
        ("all", np.ones(y.size, bool)),
        ("heldout", fitter.hold_mask),
        ("fit", fitter.fit_mask),
    ):
        out[label] = {
            "fit_nominal": finite_or_none(nrmse_fit(y[mask], y_nom[mask])),
            "fit_extended": finite_or_none(nrmse_fit(y[mask], y_ext[mask])),
            "rmse_nominal": float(np.sqrt(np.mean((y - y_nom)[mask] ** 2))),
            "rmse_extended": float(np.sqrt(np.mean((y - y_ext)[mask] ** 2))),
        }
    if _is_step_like(data):
        if data.kind == "closed":
            i0, amp = sim.step.index, sim.step.amplitude
        else:
            assert data.u is not None
            ch = np.flatnonzero(np.abs(np.diff(data.u)) > 0)
            i0 = int(ch[0]) + 1 if ch.size else 0
            amp = float(np.mean(y[-max(1, y.size // 20) :]))
        t0 = float(data.t[i0])
        tail = max(1, y.size // 20)
        yf_meas = float(np.mean(y[-tail:]))
        step = {
            "measured": _step_metrics(data.t, y, amp, t0, yf_meas),
            "nominal": _step_metrics(data.t, y_nom, amp, t0, None),
            "extended": _step_metrics(data.t, y_ext, amp, t0, None),
            "step_time": t0,
            "amplitude": amp,
        }
        out["step"] = step
    osc = _oscillation_metrics(data.t, y)
    if osc is not None:
        resid_rms = float(np.sqrt(np.mean((y - y_ext) ** 2)))
        if osc["amplitude"] > 3.0 * resid_rms or data.kind == "closed":
            out["oscillation"] = {
                "measured": osc,
                "nominal": _oscillation_metrics(data.t, y_nom),
                "extended": _oscillation_metrics(data.t, y_ext),
            }
    if data.kind == "closed" and data.u is not None and u_nom is not None and u_ext is not None:
        out["u"] = {
            "rmse_nominal": float(np.sqrt(np.mean((data.u - u_nom[0]) ** 2))),
            "rmse_extended": float(np.sqrt(np.mean((data.u - u_ext[0]) ** 2))),
        }
    return out
