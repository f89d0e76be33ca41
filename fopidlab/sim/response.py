"""Summaries of one simulated response: step characteristics, or the steady oscillation of a limit cycle.

Silent library code (no printing): the CLI formats what these functions return.

Steady-oscillation measurement (:func:`measure_oscillation`), used to compare a simulated limit cycle with
the describing-function prediction (Dakua & Pati sec. 3, Tables 2-4):

* the first ``settle_fraction`` of the record is discarded as transient; the rest is the analysed window;
* the signal's mean over the window is removed and the *upward* zero crossings of ``x - mean`` are located by
  linear interpolation (a hysteresis of 10 % of the half peak-to-peak keeps numerical chatter around zero
  from counting as a crossing); frequency ``w = 2 pi / T`` with ``T`` the mean period between crossings;
* amplitude = the first-harmonic (Fourier fundamental) amplitude ``sqrt(a1^2 + b1^2)`` over the integer number
  of periods between the first and the last crossing: that is what a describing function's ``X`` is (the
  amplitude of the sinusoid assumed at the nonlinearity's input). Half the peak-to-peak excursion is reported
  as well; for a distorted cycle the two differ by the harmonics' share;
* settled check: the integer-period stretch is split into two halves of (nearly) equal numbers of periods;
  the amplitude and the period are measured on each, and the cycle counts as settled when both change by
  less than ``tol`` (1 %) between them. A cycle that still grows or decays, or a signal that stops
  oscillating, gives ``settled = False`` and a message saying why (lengthen ``simulation.t_final``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fopidlab.sim.engine import Outcome, SimulationSettings
from fopidlab.sim.specs import change_info

__all__ = [
    "SETTLE_BAND",
    "SETTLE_TAIL",
    "measure_oscillation",
    "response_summary",
    "response_table",
    "settled",
]

#: a step response is settled when, over the last :data:`SETTLE_TAIL` of the horizon after the change, it
#: stays within :data:`SETTLE_BAND` of the step size around its final value (stepinfo's 2 % band)
SETTLE_BAND = 0.02
SETTLE_TAIL = 0.2

_MIN_PERIODS = 4  # two per half for the settled check


def _trapz(y: np.ndarray, x: np.ndarray) -> float:
    """Trapezoidal rule (numpy < 2 has no ``np.trapezoid``, numpy 2 deprecates ``np.trapz``)."""
    return float(0.5 * np.sum((y[1:] + y[:-1]) * np.diff(x)))


def _upward_crossings(t: np.ndarray, x: np.ndarray, hyst: float) -> np.ndarray:
    """Times of the upward zero crossings of ``x`` (linear interpolation), with hysteresis ``hyst`` >= 0:
    a crossing counts only if the signal has been below ``-hyst`` since the previous counted crossing."""
    below = x < 0.0
    idx = np.nonzero(below[:-1] & ~below[1:])[0]  # x[k] < 0 <= x[k+1]
    if idx.size == 0:
        return np.zeros(0)
    if hyst > 0.0:
        # last index at which x < -hyst, up to each candidate crossing
        deep = np.where(x < -hyst, np.arange(x.size), -1)
        last_deep = np.maximum.accumulate(deep)
        keep = []
        prev = -1
        for k in idx:
            if last_deep[k] > prev:
                keep.append(k)
                prev = int(k)
        idx = np.asarray(keep, dtype=int)
    x0, x1 = x[idx], x[idx + 1]
    frac = np.where(x1 != x0, -x0 / (x1 - x0), 0.0)
    return t[idx] + frac * (t[idx + 1] - t[idx])


def _segment(t: np.ndarray, x: np.ndarray, ta: float, tb: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples of x on [ta, tb] with the two end points interpolated in."""
    inner = (t > ta) & (t < tb)
    ts = np.concatenate([[ta], t[inner], [tb]])
    xs = np.concatenate([[np.interp(ta, t, x)], x[inner], [np.interp(tb, t, x)]])
    return ts, xs


def _harmonic(t: np.ndarray, x: np.ndarray, ta: float, tb: float, w: float) -> tuple[float, float, float]:
    """(fundamental amplitude, mean, half peak-to-peak) of x over [ta, tb] at frequency w (trapezoid rule)."""
    ts, xs = _segment(t, x, ta, tb)
    T = tb - ta
    mean = float(_trapz(xs, ts) / T)
    a1 = float(2.0 / T * _trapz(xs * np.cos(w * ts), ts))
    b1 = float(2.0 / T * _trapz(xs * np.sin(w * ts), ts))
    return math.hypot(a1, b1), mean, 0.5 * float(xs.max() - xs.min())


def measure_oscillation(
    t,
    x,
    *,
    settle_fraction: float = 0.5,
    tol: float = 0.01,
) -> dict[str, Any]:
    """Amplitude and frequency of the steady oscillation at the end of the record ``x(t)``.

    Parameters
    ----------
    t, x : 1-D sample times (increasing) and values.
    settle_fraction : fraction of the record (from its start) discarded as transient, in [0, 1).
    tol : relative change of amplitude and period between the two halves of the analysed stretch below which
        the oscillation counts as settled.

    Returns a dict: ``amplitude`` (first-harmonic amplitude), ``half_p2p``, ``frequency`` (rad/s), ``period``
    (s), ``mean`` (offset), ``n_periods``, ``window`` ([start, end] of the integer-period stretch, s),
    ``settled`` (bool), ``amplitude_change`` and ``period_change`` (relative, second half vs first), and
    ``message`` (empty when settled). Values that cannot be measured are NaN. Never raises on a signal that
    does not oscillate.
    """
    t = np.asarray(t, dtype=float).ravel()
    x = np.asarray(x, dtype=float).ravel()
    if t.shape != x.shape or t.size < 8:
        raise ValueError("t and x must be 1-D arrays of the same length (at least 8 samples)")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    if not 0.0 <= settle_fraction < 1.0:
        raise ValueError(f"settle_fraction must lie in [0, 1), got {settle_fraction!r}")
    nan = float("nan")
    out: dict[str, Any] = {
        "amplitude": nan,
        "half_p2p": nan,
        "frequency": nan,
        "period": nan,
        "mean": nan,
        "n_periods": 0,
        "window": [nan, nan],
        "settled": False,
        "amplitude_change": nan,
        "period_change": nan,
        "message": "",
    }
    t_start = t[0] + settle_fraction * (t[-1] - t[0])
    sel = t >= t_start
    tw, xw = t[sel], x[sel]
    if not np.all(np.isfinite(xw)):
        out["message"] = "the signal is not finite in the analysed window"
        return out
    span = 0.5 * float(xw.max() - xw.min())
    scale = max(1.0, float(np.max(np.abs(xw))))
    if span <= 1e-12 * scale:
        out["message"] = f"no oscillation: the signal is constant over [{tw[0]:.6g}, {tw[-1]:.6g}] s"
        out["mean"] = float(xw.mean())
        return out
    # Centre on the window mean, then refine the mean over the integer-period stretch (one iteration).
    centre = float(xw.mean())
    for _ in range(2):
        tc = _upward_crossings(tw, xw - centre, 0.1 * span)
        if tc.size < 2:
            break
        ts, xs = _segment(tw, xw, tc[0], tc[-1])
        centre = float(_trapz(xs, ts) / (tc[-1] - tc[0]))
    n_per = int(tc.size - 1)
    if n_per < _MIN_PERIODS:
        out["message"] = (
            f"no steady oscillation: {max(n_per, 0)} full period(s) in [{tw[0]:.6g}, {tw[-1]:.6g}] s, "
            f"at least {_MIN_PERIODS} are needed (lengthen simulation.t_final)"
        )
        out["half_p2p"] = span
        return out
    T = (tc[-1] - tc[0]) / n_per
    w = 2.0 * math.pi / T
    amp, mean, hp2p = _harmonic(tw, xw, tc[0], tc[-1], w)
    # settled check: two halves of the integer-period stretch
    k = n_per // 2
    halves = []
    for a, b in ((0, k), (n_per - k, n_per)):
        Th = (tc[b] - tc[a]) / (b - a)
        ah = _harmonic(tw, xw, tc[a], tc[b], 2.0 * math.pi / Th)[0]
        halves.append((ah, Th))
    (a1, T1), (a2, T2) = halves
    da = (a2 - a1) / a2 if a2 > 0 else nan
    dT = (T2 - T1) / T2
    settled = bool(abs(da) < tol and abs(dT) < tol)
    out.update(
        amplitude=amp,
        half_p2p=hp2p,
        frequency=float(w),
        period=float(T),
        mean=mean,
        n_periods=n_per,
        window=[float(tc[0]), float(tc[-1])],
        settled=settled,
        amplitude_change=float(da),
        period_change=float(dT),
    )
    if not settled:
        if abs(da) >= tol:
            trend = "the oscillation still grows" if da > 0 else "the oscillation still decays"
        else:
            trend = "its period still drifts"
        out["message"] = (
            f"not settled: between the two halves of [{tc[0]:.6g}, {tc[-1]:.6g}] s the amplitude changes by "
            f"{100 * da:+.2f}% and the period by {100 * dT:+.2f}% (limit {100 * tol:g}%); {trend}: "
            "lengthen simulation.t_final"
        )
    return out


def settled(t, y, *, t_change: float = 0.0, y0=0.0, band: float = SETTLE_BAND, tail: float = SETTLE_TAIL):
    """Per row of ``y`` (P x n, or one row): True when the response has settled within the horizon.

    Why: an overshoot or a settling time measured against a final value the response has not reached yet
    (a slow plant, a short horizon) is a number about the horizon, not the loop. Settled: over the last
    ``tail`` of the horizon after ``t_change`` the response stays within ``band`` of the step size
    ``|y_final - y(t_change)|`` (``|y_final - y0|`` for a change at 0; at least 1e-12) around ``y_final``
    and is finite throughout."""
    t = np.asarray(t, dtype=float)
    Y = np.atleast_2d(np.asarray(y, dtype=float))
    k0 = int(np.searchsorted(t, t_change - 1e-9 * max(1.0, abs(t_change)))) if t_change > 0 else 0
    start = Y[:, k0] if t_change > 0 else np.broadcast_to(np.asarray(y0, dtype=float), (Y.shape[0],))
    yf = Y[:, -1]
    size = np.maximum(np.abs(yf - start), 1e-12)
    window = t >= t[-1] - tail * (t[-1] - t[min(k0, t.size - 1)])
    with np.errstate(invalid="ignore"):
        dev = np.max(np.abs(Y[:, window] - yf[:, None]), axis=1)
        ok = np.all(np.isfinite(Y), axis=1) & (dev <= band * size)
    return ok


def response_table(outcome: Outcome, index: int = 0) -> dict[str, np.ndarray]:
    """Columns t, r, e, u, v, y of one candidate's full record (``simulate(..., full=True)``)."""
    if outcome.u_rec is None or outcome.v_rec is None:
        raise ValueError("response_table needs a full record: simulate(..., full=True)")
    t = outcome.t_rec
    y = outcome.y_rec[index]
    r = np.full_like(t, outcome.reference) if outcome.r_rec is None else outcome.r_rec
    return {"t": t, "r": r, "e": r - y, "u": outcome.u_rec[index], "v": outcome.v_rec[index], "y": y}


def _f(value: Any) -> float | None:
    """JSON-friendly float: NaN -> None."""
    v = float(value)
    return v if math.isfinite(v) else None


def response_summary(outcome: Outcome, settings: SimulationSettings, index: int = 0) -> dict[str, Any]:
    """Summary of one candidate's response, as a plain dict.

    Always: ``reference`` ('step', 'zero', 'ramp' or 'csv'), ``status`` ('ok' or 'diverged'),
    ``y_final``, ``y_peak``, ``t_peak``, ``ise``, ``iae``, ``itse``, ``itae``. For a step reference also the
    MATLAB ``stepinfo`` characteristics (``rise_time``, ``settling_time``, ``overshoot_pct``,
    ``steady_state_error``, ...) of the response to the reference change (from t0 for a step at t0,
    :func:`fopidlab.sim.specs.change_info`); for a ramp or a recorded reference the final tracking error
    under ``tracking``; for a zero reference the steady oscillation of the error
    (:func:`measure_oscillation`) under ``oscillation``.
    NaN values become None.
    """
    i = index
    out: dict[str, Any] = {
        "reference": settings.reference,
        "status": "ok" if int(outcome.status[i]) == 0 else "diverged",
        "y_final": _f(outcome.y_final[i]),
        "y_peak": _f(outcome.y_peak[i]),
        "t_peak": _f(outcome.t_peak[i]),
        "ise": _f(outcome.ise[i]),
        "iae": _f(outcome.iae[i]),
        "itse": _f(outcome.itse[i]),
        "itae": _f(outcome.itae[i]),
    }
    t = outcome.t_rec
    y = outcome.y_rec[i]
    if out["status"] != "ok":
        return out
    if settings.reference == "step":
        specs = change_info(
            t, y, t_change=outcome.t_change, y0=settings.initial_output, reference=outcome.reference,
            peak=outcome.y_peak[i : i + 1], peak_time=outcome.t_peak[i : i + 1],
        )  # fmt: skip
        out["step"] = {k: _f(v) for k, v in specs.row(0).items()}
        if outcome.t_change > 0.0:
            out["step"]["t_change"] = float(outcome.t_change)
        ok = bool(settled(t, y, t_change=outcome.t_change, y0=settings.initial_output)[0])
        out["settled"] = ok
        if not ok:
            out["warnings"] = [
                "not settled within the horizon: the overshoot and the settling time are measured against an "
                "unsettled final value (lengthen simulation.t_final)"
            ]
    elif settings.reference in ("ramp", "csv"):
        # tracking: the error at the end of the horizon (a type-1 loop's steady ramp error)
        out["tracking"] = {
            "final_error": _f(outcome.e_rec[i, -1]),
            "max_abs_error_last_10pct": _f(
                np.max(np.abs(outcome.e_rec[i, t >= t[0] + 0.9 * (t[-1] - t[0])]))
            ),
        }
    else:
        osc = measure_oscillation(t, outcome.reference - y)
        osc = {k: (_f(v) if isinstance(v, float) else v) for k, v in osc.items()}
        osc["window"] = [_f(v) for v in osc["window"]]
        out["oscillation"] = osc
    return out
