"""fopidlab.diagnosis.simplex.nelder_mead (each iteration's trial points in one batch) against the code it
replaced in Fitter.refine, scipy.optimize.minimize(method="Nelder-Mead") with the same initial simplex,
xatol, fatol and maxfev: the same result bit for bit, from the same number of counted calls."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

from fopidlab.diagnosis.simplex import nelder_mead


def _objectives():
    rng = np.random.default_rng(7)
    shift = rng.normal(size=4)

    def rosen(x):
        return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2)) if x.size > 1 else float(
            (x[0] - 1.0) ** 2
        )

    def rough(x):  # a stick-slip-like staircase on a bowl: ties and flat steps
        return float(np.sum(np.floor(8.0 * (x - shift[: x.size])) ** 2) + 0.01 * np.sum(x**2))

    def walls(x):  # non-finite regions, as the refine's 1e300 for a diverged simulation
        return 1e300 if np.any(np.abs(x) > 1.5) else float(np.sum((x - 0.3) ** 2))

    return {"rosen": rosen, "rough": rough, "walls": walls}


@pytest.mark.parametrize("name", ["rosen", "rough", "walls"])
@pytest.mark.parametrize("dim", [1, 2, 3, 4])
@pytest.mark.parametrize("maxfev", [3, 7, 40, 150])
def test_batched_simplex_is_scipys(name, dim, maxfev):
    f = _objectives()[name]
    x0 = np.linspace(0.2, 0.9, dim)
    simplex = np.array([x0] + [x0 + 0.1 * np.eye(dim)[i] for i in range(dim)])
    calls = []

    def batch(points):
        calls.append(len(points))
        return [f(np.array(p)) for p in points]

    want = scipy.optimize.minimize(
        f, x0, method="Nelder-Mead",
        options={"initial_simplex": simplex, "xatol": 1e-4, "fatol": 0.0, "maxfev": maxfev},
    )  # fmt: skip
    x, fun = nelder_mead(batch, simplex, 1e-4, 0.0, maxfev)
    assert x.tobytes() == np.asarray(want.x).tobytes() and fun == want.fun
    if maxfev >= 40 and name != "walls":
        assert len(calls) < want.nfev  # batched: fewer calls than scipy's evaluations
