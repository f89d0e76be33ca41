"""Re-fitting the nominal model's own parameters: a mis-estimated model or a missing mechanism?

Users bring models fitted under the wrong structure (an ARX model fitted with no input delay to a process
with a dead time). An extension added on top of such a model can only partly make up for it (a gain and a
fractional dead time standing in for the right delay), so the diagnosis also scores a *re-fit only* candidate:
the nominal model's structure searched and its coefficients re-estimated on the same fit blocks, scored on the
same held-out blocks. For an ARX model the search is MATLAB's ``delayest`` then ``arxstruc``: the input delay
nk over 0..10 (or twice the nominal's) at the nominal orders, then the orders na, nb over 1..4 at that delay;
each structure's coefficients by least squares on the fit blocks' equations, its score the one-step
prediction loss on the held-out blocks' equations (arxstruc's) penalised by ``selstruc``'s MDL criterion
``V (1 + d log N / N)``. The chosen structure is then compared with the nominal model and the extensions on
the held-out squared error of the free-run simulation from rest, as every candidate is.

The dead time a delay change means is reported the way ``delayest`` does: a first input coefficient at lag nk
is a dead time of ``(nk - 1) ts`` behind the zero-order hold's one sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.signal
import scipy.stats

from fopidlab.diagnosis.data import Data
from fopidlab.models.plants import ArxPlant
from fopidlab.sysid.arx import arx_regressors
from fopidlab.sysid.residuals import nrmse_fit, tau_int

MAX_ORDER = 4  # arxstruc's usual na, nb range 1..4


@dataclass
class Refit:
    """The best re-fitted structure and how it scores against the nominal model."""

    plant: ArxPlant
    na: int
    nb: int
    nk: int
    nominal: tuple[int, int, int]
    sse_hold: float
    sse_hold_nominal: float
    fit_hold: float
    y: np.ndarray
    p_value: float
    rel_improvement: float
    n_eff: float
    structures: list[dict[str, Any]]

    @property
    def dead_time_change(self) -> float:
        """Change of the dead time, ``(nk - 1) ts`` as delayest reads a delay (a feedthrough nk = 0 counts as
        no dead time)."""
        ts = self.plant.ts
        return (max(self.nk - 1, 0) - max(self.nominal[2] - 1, 0)) * ts

    def describe(self) -> str:
        na0, nb0, nk0 = self.nominal
        parts = [f"ARX({na0},{nb0}) nk={nk0} -> ARX({self.na},{self.nb}) nk={self.nk}"]
        if self.dead_time_change:
            parts.append(f"dead time {self.dead_time_change:+.4g} s")
        if self.na > na0:
            parts.append(f"{self.na - na0} more pole(s)")
        return ", ".join(parts)

    def to_dict(self) -> dict[str, Any]:
        return {
            "structure": {"na": self.na, "nb": self.nb, "nk": self.nk},
            "nominal_structure": dict(zip(("na", "nb", "nk"), self.nominal, strict=True)),
            "a": list(self.plant.a),
            "b": list(self.plant.b),
            "dead_time_change": self.dead_time_change,
            "fit_heldout": self.fit_hold,
            "sse_heldout": self.sse_hold,
            "sse_heldout_nominal": self.sse_hold_nominal,
            "relative_improvement": self.rel_improvement,
            "p_value": self.p_value,
            "n_eff": self.n_eff,
            "description": self.describe(),
            "structures": self.structures,
        }


def simulate_arx(a: np.ndarray, b: np.ndarray, nk: int, u: np.ndarray) -> np.ndarray:
    """Free-run ARX simulation from rest: ``A(z^-1) y = z^-nk B(z^-1) u``."""
    return scipy.signal.lfilter(np.concatenate([np.zeros(nk), b]), a, u)


def _fit_structure(
    u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, fit_mask: np.ndarray, hold_mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, int] | None:
    """Least squares on the fit blocks' equations: (a, b, held-out one-step prediction loss, its rows); None
    when too few equations or the fit is unstable."""
    X, k0 = arx_regressors(u, y, na, nb, nk)
    rows = fit_mask[k0:]
    if rows.sum() < 4 * (na + nb):
        return None
    theta, *_ = np.linalg.lstsq(X[rows], y[k0:][rows], rcond=None)
    b, a = theta[:nb], np.concatenate([[1.0], theta[nb:]])
    poles = np.roots(a)
    if np.any(np.abs(poles) >= 1.0):  # an unstable fit cannot be simulated on the record
        return None
    h = hold_mask[k0:]
    loss = float(np.mean((y[k0:][h] - X[h] @ theta) ** 2))
    return a, b, loss, int(h.sum())


def _loadable(a: np.ndarray) -> bool:
    """No pole on the negative real axis: the ARX has a continuous ZOH equivalent, which the simulator (and
    ``fopidlab simulate`` on the extended model) needs."""
    poles = np.roots(a)
    return not np.any((np.abs(poles.imag) < 1e-9) & (poles.real < 0))


def refit_arx(
    plant: ArxPlant, data: Data, fit_mask: np.ndarray, hold_mask: np.ndarray, max_lag: int
) -> Refit | None:
    """The delay and order search (module docstring) for an open-loop record sampled at the model's own
    ``ts``; None when it does not apply (another sampling time, closed loop)."""
    if data.kind != "open" or data.u is None or not math.isclose(data.dt, plant.ts, rel_tol=1e-6):
        return None
    u, y = data.u, data.y
    na0, nb0, nk0 = len(plant.a) - 1, len(plant.b), plant.delay_samples
    y_nom = simulate_arx(np.asarray(plant.a), np.asarray(plant.b), nk0, u)
    sse0 = float(np.sum((y - y_nom)[hold_mask] ** 2))
    rows: list[dict[str, Any]] = []
    fits: dict[tuple[int, int, int], tuple[float, np.ndarray, np.ndarray]] = {}

    def mdl(key: tuple[int, int, int]) -> float:
        """Selstruc's MDL criterion on the held-out prediction loss: V (1 + d log N / N)."""
        if key not in fits:
            got = _fit_structure(u, y, *key, fit_mask, hold_mask)
            if got is None:
                fits[key] = (math.inf, np.ones(1), np.zeros(1))
            else:
                a, b, loss, n = got
                d = key[0] + key[1]
                fits[key] = (loss * (1.0 + d * math.log(n) / n), a, b)
                rows.append({"na": key[0], "nb": key[1], "nk": key[2], "mdl_heldout": fits[key][0]})
        return fits[key][0]

    def fits_a(key: tuple[int, int, int]) -> np.ndarray:
        mdl(key)
        return fits[key][1]

    nk_max = max(10, 2 * nk0)
    nk = min(range(nk_max + 1), key=lambda k: mdl((na0, nb0, k)))  # delayest: the delay at the nominal orders
    orders = [(na, nb, nk) for na in range(1, MAX_ORDER + 1) for nb in range(1, MAX_ORDER + 1)]
    # arxstruc + selstruc('mdl') at that delay, among the structures the simulator can load
    key = min([*orders, (na0, nb0, nk)], key=lambda k: mdl(k) if _loadable(fits_a(k)) else math.inf)
    crit, a, b = fits[key]
    if not math.isfinite(crit):
        return None
    yh = simulate_arx(a, b, key[2], u)
    sse1 = float(np.sum((y - yh)[hold_mask] ** 2))
    e = (y - yh)[hold_mask]
    k = key[0] + key[1]
    n_eff = max(k + 2.0, e.size / tau_int(e, max_lag))
    rel = (sse0 - sse1) / sse0 if sse0 > 0 else 0.0
    f_stat = ((sse0 - sse1) / k) / (sse1 / (n_eff - k)) if sse1 > 0 and sse0 > sse1 else 0.0
    p = float(scipy.stats.f.sf(f_stat, k, n_eff - k)) if f_stat > 0 else 1.0
    return Refit(
        plant=ArxPlant(a=[float(x) for x in a], b=[float(x) for x in b], ts=plant.ts, delay_samples=key[2]),
        na=key[0],
        nb=key[1],
        nk=key[2],
        nominal=(na0, nb0, nk0),
        sse_hold=sse1,
        sse_hold_nominal=sse0,
        fit_hold=nrmse_fit(y[hold_mask], yh[hold_mask]),
        y=yh,
        p_value=p,
        rel_improvement=float(rel),
        n_eff=float(n_eff),
        structures=sorted(rows, key=lambda r: r["mdl_heldout"])[:10],
    )
