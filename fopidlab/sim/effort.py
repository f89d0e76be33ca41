"""Control effort and noise metrics of simulated responses, as the tables report them.

From the kernel's accumulators (:class:`fopidlab.sim.engine.Outcome`, full resolution, over [0, t_final]):

* ``IE`` = |integral of e| (for a unit load step at the plant input of a PI loop it is 1/ki: the quantity
  Astrom & Hagglund's MIGO minimises);
* ``ISU`` = integral of u^2; ``IAU`` = integral of |u - u_ss| (u_ss the linear loop's steady-state control);
  ``TV_u`` = the total variation of u (sum of |u_k - u_(k-1)|);
* ``sat_share`` = the time a saturation stage clips, over the horizon ``t_final`` (0 without a saturation);

and from the record of u (``simulate(..., full=True)``):

* ``u_std`` = the standard deviation of u after the response has settled: over [t_s, t_final], t_s the
  settling instant of the step response (stepinfo's 2 % band, from the reference change), but at least
  the last 10 % of the horizon (all of it for a response that does not settle or a non-step reference).
  Under the config's measurement noise this is the noise the controller passes to the actuator (a FOPID
  with a large derivative gain amplifies it); without noise it is the residual motion of u.

u is the controller's output before the nonlinearities. A field the outcome lacks is None.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fopidlab.sim.engine import Outcome, SimulationSettings
from fopidlab.sim.specs import change_info

__all__ = ["EFFORT_COLUMNS", "effort_metrics"]

#: the columns :func:`effort_metrics` returns, in order
EFFORT_COLUMNS = ("IE", "ISU", "IAU", "TV_u", "sat_share", "u_std")

#: the least part of the horizon (its end) the u_std window covers
MIN_WINDOW = 0.1


def _field(outcome: Outcome, name: str, n: int) -> np.ndarray:
    v = getattr(outcome, name, None)
    arr = np.asarray(v, dtype=float) if v is not None else np.zeros(0)
    return arr if arr.size == n else np.full(n, np.nan)


def _u_std(outcome: Outcome, settings: SimulationSettings) -> np.ndarray:
    """u_std per candidate (module docstring); NaN without a record of u."""
    P = outcome.y_rec.shape[0]
    if outcome.u_rec is None or outcome.u_rec.shape[1] != outcome.t_rec.size:
        return np.full(P, np.nan)
    t, U = outcome.t_rec, outcome.u_rec
    t0, t1 = float(outcome.t_change), float(t[-1])
    latest = t1 - MIN_WINDOW * (t1 - t0)
    start = np.full(P, t0)
    if settings.reference == "step":
        try:
            ts = change_info(
                t, outcome.y_rec, t_change=outcome.t_change, y0=settings.initial_output,
                reference=outcome.reference,
            ).settling_time  # fmt: skip
            start = np.where(np.isfinite(ts), t0 + np.asarray(ts, dtype=float), latest)
        except ValueError:
            start = np.full(P, latest)
    start = np.minimum(start, latest)
    out = np.full(P, np.nan)
    for i in range(P):
        w = U[i, t >= start[i]]
        if w.size >= 2 and np.all(np.isfinite(w)):
            out[i] = float(np.std(w))
    return out


def effort_metrics(outcome: Outcome, settings: SimulationSettings) -> list[dict[str, Any]]:
    """One dict of :data:`EFFORT_COLUMNS` per candidate of ``outcome`` (None where not available)."""
    P = outcome.y_rec.shape[0]
    ie, isu, iau, tvu, sat = (_field(outcome, k, P) for k in ("ie", "isu", "iau", "tvu", "sat_time"))
    ustd = _u_std(outcome, settings)
    horizon = float(settings.t_final)
    rows = []
    for i in range(P):
        vals = (abs(ie[i]), isu[i], iau[i], tvu[i], sat[i] / horizon if horizon > 0 else math.nan, ustd[i])
        rows.append(
            {k: (float(v) if math.isfinite(v) else None) for k, v in zip(EFFORT_COLUMNS, vals, strict=True)}
        )
    return rows
