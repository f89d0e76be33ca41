"""Nelder-Mead with each iteration's trial points simulated in one batch: scipy's iterates, exactly.

A diagnosis refines effects jointly by Nelder-Mead (:meth:`fopidlab.diagnosis.fit.Fitter.refine`), each
evaluation one simulation of the record. An iteration of the simplex evaluates its reflection, then,
depending on that value, an expansion or a contraction (and, rarely, shrinks the whole simplex): one to
three sequential simulations of one candidate each, where the engine's cost of a call is nearly flat in its
number of candidates (a one-lane step is ~5 times a lane's step in a block of four: docs/performance.md).
Every trial point of an iteration is known before any of them is evaluated (they are functions of the
centroid and the worst vertex only), so :func:`nelder_mead` simulates all four in one call and then follows
scipy's decisions with their values; a shrink's vertices are one call too. With an objective whose batch
rows equal the same points evaluated one at a time (the engine's rows on one plant), the iterates, the
function-call count and the result are those of ``scipy.optimize.minimize(method="Nelder-Mead")`` with the
same ``initial_simplex``, ``xatol``, ``fatol`` and ``maxfev`` (Lagarias et al. 1998's standard coefficients,
no bounds, no adaptive coefficients): the budget is counted as scipy counts its calls, a point scipy would
not have evaluated is never used (tests/test_diagnosis_simplex.py compares the two on seeded objectives).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

#: scipy's coefficients (not adaptive): reflection, expansion, contraction, shrink
RHO, CHI, PSI, SIGMA = 1, 2, 0.5, 0.5


class _Budget(Exception):
    """scipy's ``_MaxFuncCallError``: the call that would pass ``maxfev``."""


def nelder_mead(
    f_batch: Callable[[Sequence[np.ndarray]], Sequence[float]],
    initial_simplex: np.ndarray,
    xatol: float,
    fatol: float,
    maxfev: int,
) -> tuple[np.ndarray, float]:
    """(x, f(x)) of scipy's Nelder-Mead from ``initial_simplex`` ((N + 1) x N) with these options, each
    iteration's trial points evaluated by one call of ``f_batch`` (a list of points -> their values, as
    floats; module docstring)."""
    sim = np.asarray(initial_simplex, dtype=float).copy()
    N = sim.shape[1]
    fsim = np.full((N + 1,), np.inf, dtype=float)
    calls = [0]

    def take(value: float) -> float:  # scipy's wrapper: refuse the call past the budget, else count it
        if calls[0] >= maxfev:
            raise _Budget
        calls[0] += 1
        return value

    n0 = min(N + 1, maxfev)  # (the vertices past the budget keep f = inf, as scipy's)
    fsim[:n0] = list(f_batch(list(sim[:n0])))
    calls[0] = n0
    for _ in range(2):  # (scipy sorts the first simplex twice)
        ind = np.argsort(fsim)
        sim = np.take(sim, ind, 0)
        fsim = np.take(fsim, ind, 0)
    while calls[0] < maxfev:
        try:
            spread = np.max(np.ravel(np.abs(sim[1:] - sim[0])))
            if spread <= xatol and np.max(np.abs(fsim[0] - fsim[1:])) <= fatol:
                break
            xbar = np.add.reduce(sim[:-1], 0) / N
            xr = (1 + RHO) * xbar - RHO * sim[-1]
            xe = (1 + RHO * CHI) * xbar - RHO * CHI * sim[-1]
            xc = (1 + PSI * RHO) * xbar - PSI * RHO * sim[-1]
            xcc = (1 - PSI) * xbar + PSI * sim[-1]
            fr, fe, fc, fcc = f_batch([xr, xe, xc, xcc])
            fxr = take(fr)
            if fxr < fsim[0]:
                fxe = take(fe)
                if fxe < fxr:
                    sim[-1], fsim[-1] = xe, fxe
                else:
                    sim[-1], fsim[-1] = xr, fxr
            elif fxr < fsim[-2]:
                sim[-1], fsim[-1] = xr, fxr
            else:
                doshrink = False
                if fxr < fsim[-1]:
                    fxc = take(fc)
                    if fxc <= fxr:
                        sim[-1], fsim[-1] = xc, fxc
                    else:
                        doshrink = True
                else:
                    fxcc = take(fcc)
                    if fxcc < fsim[-1]:
                        sim[-1], fsim[-1] = xcc, fxcc
                    else:
                        doshrink = True
                if doshrink:
                    shrunk = [sim[0] + SIGMA * (sim[j] - sim[0]) for j in range(1, N + 1)]
                    values = list(f_batch(shrunk[: max(0, maxfev - calls[0])])) if calls[0] < maxfev else []
                    for j in range(1, N + 1):
                        sim[j] = shrunk[j - 1]  # (scipy moves the vertex before it evaluates it)
                        fsim[j] = take(values[j - 1] if j - 1 < len(values) else np.nan)
        except _Budget:
            pass
        ind = np.argsort(fsim)
        sim = np.take(sim, ind, 0)
        fsim = np.take(fsim, ind, 0)
    return sim[0], float(np.min(fsim))
