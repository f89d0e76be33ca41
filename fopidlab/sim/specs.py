"""Step-response characteristics of sampled responses, defined as MATLAB's ``stepinfo``.

Definitions (MATLAB Control System Toolbox documentation, ``stepinfo`` reference page, "Algorithms"
section, R2021b and later, and ``lsiminfo``): for a step response y(t) with initial offset ``yinit`` and
steady-state value ``yfinal``,

* ``yinit`` defaults to 0 and ``yfinal`` to the last sample of y (the ``stepinfo(y, t)`` array syntax; for an
  LTI model MATLAB uses the DC gain instead, which a caller can pass as ``y_final``). Note that MATLAB does
  *not* use ``y[0]`` as ``yinit``.
* **RiseTime**: the time the response takes to go from ``RT(1)`` = 10 % to ``RT(2)`` = 90 % of the way from
  ``yinit`` to ``yfinal`` (first crossing of each level, as MATLAB and python-control do).
* **SettlingTime**: the first time T such that ``|y(t) - yfinal| <= ST * |yfinal - yinit|`` for all t >= T,
  ST = 0.02 by default. (The pre-R2021b pages said "2 % of the peak error"; that definition is MATLAB's
  **TransientTime** now: the first T with ``|y(t) - yfinal| <= ST * max_t |y(t) - yfinal|`` for t >= T. It is
  returned as well; both coincide when y starts at yinit and overshoots by less than 100 %.)
  A response whose last sample is outside the band (possible only when ``y_final`` is given) never settles:
  NaN, as in MATLAB.
* **SettlingMin / SettlingMax**: minimum / maximum of y(t) once the response has risen, i.e. for t at or after
  the first crossing of the upper rise-time level.
* **Overshoot / Undershoot** (percent): with the normalised response ``yn = (y - yinit) / (yfinal - yinit)``,
  ``Overshoot = 100 * max(0, max(yn) - 1)`` and ``Undershoot = 100 * max(0, max(-yn))``. For a positive step
  from 0 this is ``100 * (max(y) - yfinal) / |yfinal - yinit|``.
* **Peak**: the peak value of ``|y(t) - yinit|`` (``max |y|`` for yinit = 0); **PeakTime**: the time at which
  it occurs (first occurrence).

Sampled data: crossing times (the two rise levels, the exit from the settling band) are interpolated linearly
between the bracketing samples, so a coarse (decimated) record of a smooth response gives nearly the same
times as a fine one; MATLAB's array syntax and python-control's ``step_info`` take the sample times instead.
Extremes (peak, overshoot, settling min/max) come from the samples; a caller that tracked the peak at a
finer resolution than the record passes it as ``peak`` / ``peak_time`` (the value of y at its extreme
excursion from ``yinit`` and its time), and it is merged with the record.

Additionally ``steady_state_error = reference - yfinal`` (signed, as Dakua & Pati's Table 7 reports E_ss,
e.g. -0.00067).

A reference change at t0 > 0 (:func:`change_info`): the same characteristics of the response from t0 on,
with time measured from t0 and ``yinit`` the output at t0 (per row), so that the overshoot is relative to the
change the output makes (``yfinal - y(t0)``) and the rise and settling times count from the change.

Degenerate responses: a row containing NaN or inf, or one that never moves away from ``yinit``
(``|yfinal - yinit|`` below ``degenerate_tol`` times the response's scale) gets NaN for every characteristic;
no exception is raised, callers map NaN to penalties. A response that never reaches the upper rise level has
NaN rise time and settling min/max, the other characteristics being defined.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

__all__ = ["StepSpecs", "change_info", "step_info"]


@dataclass
class StepSpecs:
    """Step-response characteristics, each an array of shape (P,) (NaN where undefined).

    ``overshoot_pct`` and ``undershoot_pct`` are in percent; times are in the units of ``t``.
    """

    rise_time: np.ndarray
    settling_time: np.ndarray
    overshoot_pct: np.ndarray
    undershoot_pct: np.ndarray
    peak: np.ndarray
    peak_time: np.ndarray
    steady_state_error: np.ndarray
    settling_min: np.ndarray
    settling_max: np.ndarray
    transient_time: np.ndarray
    y_final: np.ndarray

    def __len__(self) -> int:
        return int(self.rise_time.shape[0])

    def row(self, i: int) -> dict[str, float]:
        """Characteristics of population member ``i`` as a plain dict of floats."""
        return {f.name: float(getattr(self, f.name)[i]) for f in fields(self)}


def _as_population(y, n: int) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[None, :]
    if y.ndim != 2 or y.shape[1] != n:
        raise ValueError(f"y must have shape (n,) or (P, n) with n = len(t) = {n}; got {y.shape}")
    return y


def _per_row(value, P: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(P, float(arr))
    if arr.shape != (P,):
        raise ValueError(f"{name} must be a scalar or an array of shape ({P},); got {arr.shape}")
    return arr.copy()


def _first_crossing(t: np.ndarray, yn: np.ndarray, level: float) -> np.ndarray:
    """Linearly interpolated time at which each row of ``yn`` first reaches ``level`` (NaN if never)."""
    above = yn >= level
    hit = above.any(axis=1)
    k = np.argmax(above, axis=1)
    km1 = np.maximum(k - 1, 0)
    rows = np.arange(yn.shape[0])
    y_a, y_b = yn[rows, km1], yn[rows, k]
    t_a, t_b = t[km1], t[k]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(y_b > y_a, (level - y_a) / (y_b - y_a), 1.0)
    tc = np.where(k == 0, t[0], t_a + np.clip(frac, 0.0, 1.0) * (t_b - t_a))
    return np.where(hit, tc, np.nan)


def _band_exit(t: np.ndarray, e: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Time after which |e| <= tol for good (linear interpolation at the last exit); NaN if never."""
    outside = np.abs(e) > tol[:, None]
    n = e.shape[1]
    rows = np.arange(e.shape[0])
    any_out = outside.any(axis=1)
    k = n - 1 - np.argmax(outside[:, ::-1], axis=1)  # last sample outside the band
    kp1 = np.minimum(k + 1, n - 1)
    e_k, e_n = e[rows, k], e[rows, kp1]
    edge = np.sign(e_k) * tol
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(e_k != e_n, (e_k - edge) / (e_k - e_n), 1.0)
    tc = t[k] + np.clip(frac, 0.0, 1.0) * (t[kp1] - t[k])
    out = np.where(any_out, tc, t[0])
    return np.where(any_out & (k == n - 1), np.nan, out)


def step_info(
    t,
    y,
    *,
    y_final=None,
    y0=0.0,
    reference=1.0,
    settling_threshold: float = 0.02,
    rise_limits: tuple[float, float] = (0.1, 0.9),
    peak=None,
    peak_time=None,
    degenerate_tol: float = 1e-9,
) -> StepSpecs:
    """Step-response characteristics of sampled responses, as MATLAB's ``stepinfo(y, t, yfinal, yinit)``.

    Parameters
    ----------
    t : (n,) increasing sample times.
    y : (n,) or (P, n) responses (one row per population member).
    y_final : steady-state value(s), scalar or (P,); default the last sample of each row (MATLAB's array
        syntax). Pass the DC gain to reproduce ``stepinfo(sys)`` for an LTI model.
    y0 : initial offset ``yinit``, scalar or (P,); default 0 as in MATLAB (not ``y[:, 0]``).
    reference : step amplitude, scalar or (P,); only used for ``steady_state_error = reference - y_final``.
    settling_threshold : MATLAB's ``SettlingTimeThreshold`` (fraction of ``|yfinal - yinit|``).
    rise_limits : MATLAB's ``RiseTimeLimits`` (fractions of the way from ``yinit`` to ``yfinal``).
    peak, peak_time : optional (P,) value of y at its extreme excursion from ``y0`` and its time, tracked by
        the caller at a finer resolution than the record; merged with the record's own extremes.
    degenerate_tol : rows with ``|yfinal - y0| <= degenerate_tol * max(1, max|y - y0|)`` never rose: all NaN.

    See the module docstring for the definitions. Never raises on bad responses: undefined values are NaN.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError("t must be a 1-D array with at least two samples")
    if np.any(np.diff(t) < 0):
        raise ValueError("t must be non-decreasing")
    lo, hi = (float(v) for v in rise_limits)
    if not 0.0 <= lo < hi <= 1.0:
        raise ValueError(f"rise_limits must satisfy 0 <= lo < hi <= 1; got {rise_limits}")
    if not 0.0 < settling_threshold < 1.0:
        raise ValueError(f"settling_threshold must lie in (0, 1); got {settling_threshold}")

    Y = _as_population(y, t.size)
    P = Y.shape[0]
    yinit = _per_row(y0, P, "y0")
    yfin = Y[:, -1].copy() if y_final is None else _per_row(y_final, P, "y_final")
    ref = _per_row(reference, P, "reference")

    finite = np.isfinite(Y).all(axis=1) & np.isfinite(yfin) & np.isfinite(yinit)
    with np.errstate(invalid="ignore"):
        scale = np.maximum(1.0, np.nanmax(np.abs(np.where(np.isfinite(Y), Y, 0.0) - yinit[:, None]), axis=1))
        span = yfin - yinit
        valid = finite & (np.abs(span) > degenerate_tol * scale)
    # Work on a sanitised copy so the vectorised arithmetic below never sees NaN/inf or a zero span.
    Ys = np.where(valid[:, None], Y, 0.0)
    span_s = np.where(valid, span, 1.0)
    yinit_s = np.where(valid, yinit, 0.0)
    yfin_s = np.where(valid, yfin, 1.0)
    rows = np.arange(P)

    yn = (Ys - yinit_s[:, None]) / span_s[:, None]
    t_lo = _first_crossing(t, yn, lo)
    t_hi = _first_crossing(t, yn, hi)
    rise_time = t_hi - t_lo

    e = Ys - yfin_s[:, None]
    settling_time = _band_exit(t, e, settling_threshold * np.abs(span_s))
    transient_time = _band_exit(t, e, settling_threshold * np.max(np.abs(e), axis=1))

    yn_max = yn.max(axis=1)
    yn_min = yn.min(axis=1)
    dev = np.abs(Ys - yinit_s[:, None])
    k_pk = np.argmax(dev, axis=1)
    pk = dev[rows, k_pk]
    pk_t = t[k_pk]

    # Settling min/max over samples at or after the first crossing of the upper rise level.
    risen = t[None, :] >= np.where(np.isnan(t_hi), np.inf, t_hi)[:, None]
    has_risen = risen.any(axis=1)
    s_min = np.where(has_risen, np.min(np.where(risen, Ys, np.inf), axis=1), np.nan)
    s_max = np.where(has_risen, np.max(np.where(risen, Ys, -np.inf), axis=1), np.nan)

    if peak is not None:
        pv = _per_row(peak, P, "peak")
        pt = _per_row(peak_time, P, "peak_time") if peak_time is not None else np.full(P, np.nan)
        ok = np.isfinite(pv)
        pv_s = np.where(ok, pv, yinit_s)
        pn = (pv_s - yinit_s) / span_s
        yn_max = np.where(ok, np.maximum(yn_max, pn), yn_max)
        yn_min = np.where(ok, np.minimum(yn_min, pn), yn_min)
        pdev = np.abs(pv_s - yinit_s)
        better = ok & (pdev >= pk)
        pk = np.where(better, pdev, pk)
        pk_t = np.where(better & np.isfinite(pt), pt, pk_t)
        after = ok & np.isfinite(pt) & has_risen & (pt >= np.where(np.isnan(t_hi), np.inf, t_hi))
        s_min = np.where(after, np.minimum(s_min, pv_s), s_min)
        s_max = np.where(after, np.maximum(s_max, pv_s), s_max)

    overshoot = 100.0 * np.maximum(0.0, yn_max - 1.0) + 0.0  # "+ 0.0" turns -0.0 into 0.0
    undershoot = 100.0 * np.maximum(0.0, -yn_min) + 0.0
    sse = ref - yfin

    def _mask(a: np.ndarray) -> np.ndarray:
        return np.where(valid, a, np.nan)

    return StepSpecs(
        rise_time=_mask(rise_time),
        settling_time=_mask(settling_time),
        overshoot_pct=_mask(overshoot),
        undershoot_pct=_mask(undershoot),
        peak=_mask(pk),
        peak_time=_mask(pk_t),
        steady_state_error=_mask(sse),
        settling_min=_mask(s_min),
        settling_max=_mask(s_max),
        transient_time=_mask(transient_time),
        y_final=_mask(yfin_s),
    )


def change_info(
    t,
    y,
    *,
    t_change: float = 0.0,
    y0=0.0,
    reference=1.0,
    peak=None,
    peak_time=None,
    **options,
) -> StepSpecs:
    """:func:`step_info` of the response to a reference change at ``t_change``: for ``t_change <= 0`` exactly
    :func:`step_info` (``y0`` the initial offset); later, the record from ``t_change`` on, time counted from
    there and ``yinit`` = y(t_change) per row (``y0`` unused), a ``peak`` merged only where it lies after the
    change. ``options``: :func:`step_info`'s thresholds."""
    if t_change <= 0.0:
        return step_info(t, y, y0=y0, reference=reference, peak=peak, peak_time=peak_time, **options)
    t = np.asarray(t, dtype=float)
    Y = _as_population(y, t.size)
    k0 = int(np.searchsorted(t, t_change - 1e-9 * max(1.0, abs(t_change))))
    if t.size - k0 < 2:
        raise ValueError(f"the reference changes at t = {t_change}, too late for a response in the record")
    if peak is not None and peak_time is not None:
        late = np.asarray(peak_time, dtype=float) >= t_change
        peak = np.where(late, peak, np.nan)
        peak_time = np.where(late, np.asarray(peak_time, dtype=float) - t_change, np.nan)
    return step_info(
        t[k0:] - t_change, Y[:, k0:], y0=Y[:, k0], reference=reference, peak=peak, peak_time=peak_time,
        **options,
    )  # fmt: skip
