"""Residual statistics shared by the ARX identification and the model-discrepancy diagnosis.

One implementation of what MATLAB's ``compare`` and ``resid`` report: the NRMSE fit
``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` %, the normalised residual autocorrelation and input-residual
cross-correlation (means removed) against the 99 % band ``2.58 / sqrt(N)``, and the integrated
autocorrelation time (kept for ``fopidlab identify``'s summaries). The two callers differ in what they
conclude, not in what they compute: :func:`residual_tests` (diagnosis) names any lag outside the band and
reads the pattern as a hint; given the prewhitened error of a fit with a noise model (the diagnosis' own,
:mod:`fopidlab.diagnosis.noise`) it tests the input-output model on that, as ``resid`` does for a
Box-Jenkins model, and leaves the colour of the output error to the noise model;
:func:`residual_checks` (``fopidlab identify``) tolerates the ~1 % of lags a white sequence leaves outside
the 99 % band (5 %, at least one).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.stats

BOUND_99 = 2.58  # 99 % two-sided normal quantile, as MATLAB's resid draws its confidence band


def nrmse_fit(y: np.ndarray, yhat: np.ndarray) -> float:
    """MATLAB ``compare`` fit in percent: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``."""
    den = float(np.linalg.norm(y - np.mean(y)))
    if not np.all(np.isfinite(yhat)):
        return -math.inf
    if den == 0.0:
        return math.nan
    return 100.0 * (1.0 - float(np.linalg.norm(y - yhat)) / den)


def cross_correlation(e: np.ndarray, u: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised cross-correlation ``R_eu(k) = sum_t e(t) u(t-k) / sqrt(sum e^2 sum u^2)``, k = -K..K
    (means removed): positive k relates the residual to *past* inputs (unmodelled input dynamics), negative
    k to *future* inputs (feedback from the output to the input, as in closed loop)."""
    e = e - e.mean()
    u = u - u.mean()
    N = e.size
    den = math.sqrt(float(np.dot(e, e)) * float(np.dot(u, u)))
    out = np.zeros(2 * max_lag + 1)
    if den == 0.0:
        return out
    for i, k in enumerate(range(-max_lag, max_lag + 1)):
        if abs(k) >= N:  # no overlap left (a short record: 50 samples and 25 lags of a sub-sampled fit)
            continue
        if k >= 0:
            out[i] = float(np.dot(e[k:], u[: N - k])) / den
        else:
            out[i] = float(np.dot(e[: N + k], u[-k:])) / den
    return out


def autocorrelation(e: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised autocorrelation of ``e`` at lags 0..K (mean removed), as MATLAB's ``resid``."""
    e = e - e.mean()
    den = float(np.dot(e, e))
    if den == 0.0:
        return np.zeros(max_lag + 1)
    n = e.size  # lags at or beyond the record's length have no overlap: 0
    return np.array([float(np.dot(e[k:], e[: n - k])) / den if k < n else 0.0 for k in range(max_lag + 1)])


def tau_int(e: np.ndarray, max_lag: int) -> float:
    """Integrated autocorrelation time 1 + 2 sum rho_k, summed while rho_k stays above the 99 % bound."""
    rho = autocorrelation(e, max_lag)
    bound = BOUND_99 / math.sqrt(max(e.size, 1))
    tot = 1.0
    for k in range(1, rho.size):
        if rho[k] <= bound:
            break
        tot += 2.0 * rho[k]
    return tot


def chance_exceedances(n_lags: int, level: float = 0.01, confidence: float = 0.99) -> int:
    """How many of ``n_lags`` correlation lags a white residual leaves outside the 99 % band with probability
    ``confidence``: the binomial(n_lags, 0.01) quantile (2 of MATLAB resid's 25 lags). More than this and the
    residual test fails at the 1 % level."""
    return int(scipy.stats.binom.ppf(confidence, n_lags, level))


def level_correlations(
    e: np.ndarray, signals: dict[str, np.ndarray], whiten: Callable[[np.ndarray], np.ndarray] | None = None
) -> list[dict[str, Any]]:
    """Correlation of the residual with each signal's level (input, model output, time, ...), tested against
    the 99 % band ``2.58 / sqrt(N)``: a residual that grows with the output level points at a sensor range
    or an output nonlinearity, one that grows with time at a drift. ``whiten``: the residual's noise-model
    inverse, applied to the residual and to each signal alike (Box & Jenkins' prewhitening: two coloured
    series correlate by chance far beyond ``1 / sqrt(N)``, their prewhitened versions do not). Each entry:
    name, r, bound, significant."""
    f = whiten if whiten is not None else (lambda x: x)
    n_eff = float(e.size)
    bound = BOUND_99 / math.sqrt(n_eff)
    ew = f(np.asarray(e, dtype=float) - float(np.mean(e)))
    ec = ew - ew.mean()
    out = []
    for name, x in signals.items():
        xw = f(np.asarray(x, dtype=float) - float(np.mean(x)))
        xc = xw - float(np.mean(xw))
        den = math.sqrt(float(np.dot(ec, ec)) * float(np.dot(xc, xc)))
        r = float(np.dot(ec, xc)) / den if den > 0 else 0.0
        out.append({"name": name, "r": r, "bound": bound, "n_eff": n_eff, "significant": abs(r) > bound})
    return out


def residual_tests(
    e: np.ndarray, u: np.ndarray, max_lag: int, kind: str, w: np.ndarray | None = None
) -> dict[str, Any]:
    """MATLAB-``resid``-style tests: residual autocorrelation (lags 1..K) and input-residual
    cross-correlation (lags -K..K) against the 99 % band ``2.58 / sqrt(N)``, and what the pattern suggests.

    ``w``: the prewhitened error of the same fit (its noise model's one-step prediction errors). Then the
    cross-correlation is ``w``'s (valid against ``1 / sqrt(N)`` whatever the input's colour, when ``w`` is
    white), ``passes`` asks only that it be uncorrelated with past inputs (resid's test of the input-output
    model), and ``w``'s own autocorrelation says whether the noise model is adequate
    (``noise_model_adequate``). Without ``w`` the output error must be white too (an output-error model
    with white noise)."""
    N = e.size
    K = int(min(max_lag, max(1, N // 4)))
    acf = autocorrelation(e, K)
    ccf = cross_correlation(e if w is None else w, u, K)
    bound = BOUND_99 / math.sqrt(N)
    lags = np.arange(-K, K + 1)
    acf_out = [int(k) for k in range(1, K + 1) if abs(acf[k]) > bound]
    ccf_out = [int(k) for k, c in zip(lags, ccf, strict=True) if abs(c) > bound]
    pos = ccf[lags > 0]
    uabs = np.abs(u - np.median(u))
    ccf_abs = cross_correlation(e, uabs, K)
    level_dep = bool(np.max(np.abs(ccf_abs)) > bound and np.max(np.abs(ccf_abs)) > np.max(np.abs(ccf)))
    hints: list[str] = []
    white = not acf_out
    independent = not [k for k in ccf_out if k >= 0]
    if white and independent:
        hints.append(
            "residuals are white and uncorrelated with past inputs: the model explains the data up to noise"
        )
    if not independent:
        kpk = int(lags[np.argmax(np.abs(ccf))])
        sign = "negative" if ccf[np.argmax(np.abs(ccf))] < 0 else "positive"
        short = pos[: max(1, K // 5)]
        if np.max(np.abs(short)) > bound and np.max(np.abs(pos[K // 2 :])) < 0.5 * np.max(np.abs(short)):
            hints.append(
                f"the residual correlates with recent inputs only (peak at lag {kpk}, {sign}): the timing of "
                "the response is wrong - a missing dead time or an extra lag"
            )
        else:
            hints.append(
                f"the residual correlates with inputs over many lags "
                f"(peak at lag {kpk}, {sign}): the model's "
                "gain or slow dynamics are wrong (gain error, extra lag, or an input nonlinearity)"
            )
    if level_dep:
        hints.append(
            "the residual depends on the input's level more than on its value (correlation with |u|): a "
            "level-dependent actuator effect - dead zone, saturation or quantization"
        )
    if not white and independent:
        hints.append(
            "the residual is coloured but not explained by the input: an output offset, a disturbance or "
            "coloured measurement noise"
        )
    if [k for k in ccf_out if k < 0]:
        hints.append(
            "correlation with future inputs (negative lags)"
            + (
                ": expected in closed loop (the controller reacts to the output)"
                if kind == "closed"
                else ": feedback in the data, or an input so autocorrelated (long steps) that the "
                "correlation spreads to both sides (MATLAB's resid has the same caveat)"
            )
        )
    allowed = chance_exceedances(K)
    past = [k for k in ccf_out if k >= 0]
    io_ok = len(past) <= chance_exceedances(K + 1)
    extra: dict[str, Any] = {}
    if w is not None:
        acf_w = autocorrelation(w, K)
        w_out = [int(k) for k in range(1, K + 1) if abs(acf_w[k]) > bound]
        extra = {
            "prewhitened_autocorrelation_outside": w_out,
            "noise_model_adequate": bool(len(w_out) <= allowed),
            "cross_correlation_of": "prewhitened error",
        }
    return {
        **extra,
        "n": int(N),
        "max_lag": K,
        "bound_99": float(bound),
        "allowed_outside": allowed,
        "passes": bool(io_ok if w is not None else len(acf_out) <= allowed and io_ok),
        "autocorrelation": [float(v) for v in acf],
        "cross_correlation": [float(v) for v in ccf],
        "cross_correlation_lags": [int(k) for k in lags],
        "autocorrelation_outside": acf_out,
        "cross_correlation_outside": ccf_out,
        "white": bool(white),
        "independent_of_past_input": bool(independent),
        "level_dependent": level_dep,
        "suggestions": hints,
    }


def residual_checks(residuals: np.ndarray, u: np.ndarray, max_lag: int = 25) -> dict[str, Any]:
    """Whiteness of the residuals (autocorrelation, lags 1..L) and their independence from the input
    (cross-correlation with u at lags 0..L, u leading), against the 99 % band 2.58 / sqrt(N): the summary
    ``fopidlab identify`` reports. Same correlations as :func:`residual_tests`; the verdicts tolerate the
    lags a white sequence leaves outside the band by chance."""
    e = np.asarray(residuals, dtype=float)
    u = np.asarray(u, dtype=float)[-e.size :]
    L = int(min(max_lag, e.size // 4))
    band = BOUND_99 / math.sqrt(e.size)
    r_ee = autocorrelation(e, L)[1:]
    r_eu = cross_correlation(e, u, L)[L:]  # lags 0..L
    return {
        "n": int(e.size),
        "max_lag": L,
        "band_99": band,
        "autocorr_max": float(np.abs(r_ee).max()) if L else 0.0,
        "autocorr_outside": int(np.sum(np.abs(r_ee) > band)),
        "crosscorr_max": float(np.abs(r_eu).max()),
        "crosscorr_outside": int(np.sum(np.abs(r_eu) > band)),
        # a white sequence leaves ~1 % of the lags outside the 99 % band: allow 5 %, at least one
        "white": bool(np.sum(np.abs(r_ee) > band) <= max(1, int(0.05 * L))),
        "independent": bool(np.sum(np.abs(r_eu) > band) <= max(1, int(0.05 * (L + 1)))),
    }
