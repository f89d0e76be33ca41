"""MIGO reproduced by the constrained tuning (issue 20 acceptance).

Astrom & Hagglund's MIGO design (Advanced PID Control, 2006, sec. 7.2; "Revisiting the Ziegler-Nichols step
response method", J. Process Control 14, 2004): the PI controller that rejects a unit load step at the plant
input best -- minimises IE = |integral of e|, which for a PI loop is 1/ki, i.e. maximises ki -- subject to the
robustness constraint Ms <= 1.4. For FOPDT plants e^{-Ls}/(Ts + 1) at three L/T ratios, the study
(``costs: [IE]``, ``constraints: {Ms: {max: 1.4}}``, PSO with Deb's feasibility rule) must agree within 2 % in
ki with an optimum computed here independently: the exact frequency response on its own grid (no fopidlab
code), a bounded scalar search over kp, and for each kp the largest ki with Ms <= 1.4 found by continuation
from ki = 0+ (the loop is stable there and Ms is continuous, so the first crossing of 1.4 bounds the stable
feasible set) and bisection. The tuned controller's Ms is then checked with the same independent function.

The AMIGO rules (Astrom & Hagglund 2004, eq. (13); 2006 eq. (7.5)), their published fit to MIGO for the PI
case, are printed beside it: kp = 0.15/K + (0.35 - LT/(L+T)^2) T/(K L),
Ti = 0.35 L + 13 L T^2/(T^2 + 12 L T + 7 L^2), ki = kp/Ti. They are a fit (conservative where the delay is
short: at L/T = 0.2 and 1 AMIGO's ki is about 62 % and 67 % of MIGO's with Ms 1.26 and 1.25, at L/T = 3 it
is 8 % above with Ms 1.445, all computed here), so they are asserted only to lie near the design: Ms in
[1.2, 1.47], ki within 0.55 .. 1.15 of MIGO's.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

from fopidlab.config import config_from_dict
from fopidlab.studies.tuning_study import run_tuning

T = 1.0


def _ms(kp: float, ki: float, L: float) -> float:
    """max |1/(1 + C G)| of the PI loop on the FOPDT plant, on a dense grid polished by a bounded search."""
    w = np.geomspace(1e-4, 1e2 / L, 30000)

    def S(lw: np.ndarray) -> np.ndarray:
        s = 1j * np.exp(lw)
        return np.abs(1.0 / (1.0 + (kp + ki / s) * np.exp(-s * L) / (T * s + 1.0)))

    lw = np.log(w)
    v = S(lw)
    k = int(np.argmax(v))
    res = scipy.optimize.minimize_scalar(
        lambda x: -float(S(np.array([x]))[0]), bounds=(lw[max(k - 1, 0)], lw[min(k + 1, lw.size - 1)]),
        method="bounded", options={"xatol": 1e-12},
    )  # fmt: skip
    return max(float(v[k]), -float(res.fun))


def _ki_max(kp: float, L: float) -> float:
    """The largest ki with Ms <= 1.4 reached continuously from ki = 0+ (module docstring)."""
    lo = 1e-9
    if _ms(kp, lo, L) > 1.4:
        return 0.0
    step = 0.1 / L
    hi = lo + step
    while _ms(kp, hi, L) <= 1.4:
        lo, hi = hi, hi + step
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _ms(kp, mid, L) <= 1.4 else (lo, mid)
    return lo


def _migo(L: float, kp_hi: float) -> tuple[float, float]:
    kps = np.linspace(0.02, kp_hi, 12)
    k = int(np.argmax([_ki_max(kp, L) for kp in kps]))
    res = scipy.optimize.minimize_scalar(
        lambda kp: -_ki_max(kp, L), bounds=(kps[max(k - 1, 0)], kps[min(k + 1, kps.size - 1)]),
        method="bounded", options={"xatol": 1e-5},
    )  # fmt: skip
    return float(res.x), float(-res.fun)


def _amigo(L: float, K: float = 1.0) -> tuple[float, float]:
    kp = 0.15 / K + (0.35 - L * T / (L + T) ** 2) * T / (K * L)
    Ti = 0.35 * L + 13 * L * T**2 / (T**2 + 12 * L * T + 7 * L**2)
    return kp, kp / Ti


@pytest.mark.parametrize("L, kp_hi, ki_hi", [(0.2, 4.0, 5.0), (1.0, 1.5, 1.5), (3.0, 0.8, 0.5)])
def test_constrained_tuning_reproduces_migo(L, kp_hi, ki_hi):
    tau = L + T
    doc = {
        "name": f"migo_L{L}", "study": "tuning",
        "plant": {"type": "transfer_function", "num": [1.0], "den": [T, 1.0], "delay": L},
        "controller": {"type": "pid", "kd": 0.0},
        "simulation": {"t_final": 30 * tau, "dt": 0.02 * tau, "reference": "zero",
                       "disturbances": [{"at": "input", "time": 0.0, "amplitude": 1.0}]},
        "tuning": {"optimizers": ["PSO"], "costs": ["IE"], "repeats": 1, "agents": 20, "iterations": 40,
                   "bounds": {"pi": {"kp": [0.01, kp_hi], "ki": [0.01, ki_hi]}},
                   "constraints": {"Ms": {"max": 1.4}}},
    }  # fmt: skip
    res = run_tuning(config_from_dict(doc), None, jobs=1, figures=False)
    row = res.results.iloc[0]
    assert row["status"] == "ok"
    kp, ki = float(row["kp"]), float(row["ki"])
    assert row["best_cost"] == pytest.approx(
        1.0 / ki, rel=2e-3
    )  # IE of a load step = 1/ki (the horizon is long)
    kp_ref, ki_ref = _migo(L, kp_hi)
    kp_am, ki_am = _amigo(L)
    print(f"L/T = {L:g}: tuned kp {kp:.4f} ki {ki:.4f} | independent MIGO kp {kp_ref:.4f} ki {ki_ref:.4f} | "
          f"AMIGO kp {kp_am:.4f} ki {ki_am:.4f}")  # fmt: skip
    assert ki == pytest.approx(ki_ref, rel=0.02)
    assert _ms(kp, ki, L) <= 1.4 * (1 + 1e-6)  # the constraint, checked independently
    assert 1.2 <= _ms(kp_am, ki_am, L) <= 1.47  # AMIGO: near the design
    assert 0.55 < ki_am / ki_ref < 1.15
    assert res.tables["constraints"]["holds"].all()  # the study's own independent check agrees
