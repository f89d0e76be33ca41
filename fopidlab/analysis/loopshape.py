"""Frequency-domain loop shaping of PID / FOPID controllers, Dakua & Pati (2024) section 5.2 (eqs. 60-81).

The loop is T(jw) = G(jw) C(jw) N(X): the plant with its exact delay (eq. 21, ``DcMotorPlant.freq_response``),
the ideal controller C(jw) = K_P + K_I (jw)^-lambda + K_D (jw)^mu with the exact s^alpha (no Oustaloup, no
derivative filter: the paper's eqs. 65-80 use exactly this form), and the backlash describing function at a
*design amplitude* X (eq. 17). The paper never says which X its N(X) uses; we take X as a parameter (the
studies default to the Fig. 1 limit cycle, X = 0.1794, Table 2) because N(X) is then a constant complex gain:
it scales |T| by |N(X)| and rotates Arg T by Arg N(X). It therefore changes the phase-margin and crossover
constraints, never the flat-phase objective (d Arg N / dw = 0, eq. 77).

Specifications (evaluated at the single frequencies the paper uses, eqs. 63-64 second lines, but as
inequalities, which is what the first lines of eqs. 63-64 ask):

* eq. 60: Arg T(jw_c) = -pi + phi_m (residual wrapped to (-180, 180] degrees);
* eq. 61: |T(jw_c)| = 1 (residual |T| - 1);
* eq. 62: d Arg T / dw at w_c, computed analytically as Im(d ln T / dw);
* eq. 63: 20 log10 |T/(1+T)| (w_t) <= A_N;  eq. 64: 20 log10 |1/(1+T)| (w_s) <= B_D.

Two objective forms. ``flat``: (d Arg T/dw)^2, the flat-phase condition eq. 62 as the issue states it.
``paper``: the signed expression of eqs. 70/78, which equals -d Arg T/dw; the paper's printed objective values
(Tables 11-16, all negative but one) are values of this expression, so fmincon evidently *minimized*
it (pushed the phase slope as positive as the bounds allow) rather than driving it to zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fopidlab.models.fractional import exact_power_response
from fopidlab.models.nonlinearities import Backlash
from fopidlab.models.plants import DcMotorPlant, FractionalPlant

__all__ = [
    "LoopSpec",
    "PARAMS",
    "controller_response",
    "loop_response",
    "phase_slope",
    "evaluate",
    "design",
    "multistart",
    "loop_margins",
]

#: parameter names of the two controller kinds
PARAMS: dict[str, tuple[str, ...]] = {"pid": ("kp", "ki", "kd"), "fopid": ("kp", "ki", "kd", "lam", "mu")}


@dataclass(frozen=True)
class LoopSpec:
    """The design problem: plant, backlash and design amplitude, and the specifications of eqs. 60-64.

    ``A_N_dB`` / ``B_D_dB`` set to None drop eqs. 63 / 64 (the paper's PID design, Tables 11-13, uses only
    eqs. 60-62).
    """

    plant: DcMotorPlant = field(default_factory=lambda: DcMotorPlant(delay=0.01))
    backlash: Backlash = field(default_factory=lambda: Backlash(0.05, 1.0))
    design_X: float = 0.1794  # Table 2 / Fig. 1 limit-cycle amplitude
    wc: float = 1.0
    phase_margin_deg: float = 60.0
    A_N_dB: float | None = None
    w_t: float = 10.0
    B_D_dB: float | None = None
    w_s: float = 1e-3

    @property
    def N(self) -> complex:
        return complex(self.backlash.describing_function(float(self.design_X)))


def _params(kind: str, p) -> tuple[float, float, float, float, float]:
    p = [float(v) for v in p]
    if kind == "pid":
        return p[0], p[1], p[2], 1.0, 1.0
    if kind == "fopid":
        return p[0], p[1], p[2], p[3], p[4]
    raise ValueError(f"kind must be 'pid' or 'fopid', got {kind!r}")


def controller_response(kind: str, p, w) -> tuple[np.ndarray, np.ndarray]:
    """C(jw) and dC/dw of the ideal controller (exact fractional powers)."""
    kp, ki, kd, lam, mu = _params(kind, p)
    w = np.atleast_1d(np.asarray(w, dtype=float))
    s = 1j * w
    s_lam = exact_power_response(-lam, w)
    s_mu = exact_power_response(mu, w)
    C = kp + ki * s_lam + kd * s_mu
    dC_ds = -lam * ki * s_lam / s + mu * kd * s_mu / s
    return C, 1j * dC_ds


def _plant_dlog(plant: DcMotorPlant, w: np.ndarray) -> np.ndarray:
    """D ln G(jw) / dw of the rational part times exp(-jwL) (a fractional plant: of its exact formula)."""
    if isinstance(plant, FractionalPlant):
        return plant.dlog_dw(w)
    num, den = plant.transfer_function()
    s = 1j * w
    dlog_ds = (
        np.polyval(np.polyder(num), s) / np.polyval(num, s)
        - np.polyval(np.polyder(den), s) / np.polyval(den, s)
        - plant.delay
    )
    return 1j * dlog_ds


def loop_response(spec: LoopSpec, kind: str, p, w) -> np.ndarray:
    """T(jw) = G(jw) C(jw) N(X)."""
    w = np.atleast_1d(np.asarray(w, dtype=float))
    C, _ = controller_response(kind, p, w)
    return spec.plant.freq_response(w) * C * spec.N


def phase_slope(spec: LoopSpec, kind: str, p, w) -> np.ndarray:
    """D Arg T / dw [rad per rad/s] = Im(d ln T/dw); N(X) is constant in w (eq. 77)."""
    w = np.atleast_1d(np.asarray(w, dtype=float))
    C, dC = controller_response(kind, p, w)
    return np.imag(_plant_dlog(spec.plant, w) + dC / C)


def evaluate(spec: LoopSpec, kind: str, p) -> dict[str, float]:
    """Every specification's value and residual for one controller (what the tables report)."""
    wc = spec.wc
    T = complex(loop_response(spec, kind, p, wc)[0])
    target = -math.pi + math.radians(spec.phase_margin_deg)
    phase_res = math.degrees(float(np.angle(T * np.exp(-1j * target))))
    slope = float(phase_slope(spec, kind, p, wc)[0])
    out = {
        "phase_at_wc_deg": math.degrees(target) + phase_res,
        "phase_margin_deg": 180.0 + math.degrees(target) + phase_res,
        "phase_residual_deg": phase_res,
        "gain_at_wc": abs(T),
        "gain_residual": abs(T) - 1.0,
        "phase_slope": slope,
        "objective_flat": slope**2,
        "objective_paper": -slope,
    }
    if spec.A_N_dB is not None:
        Tt = complex(loop_response(spec, kind, p, spec.w_t)[0])
        out["noise_dB"] = 20 * math.log10(abs(Tt / (1 + Tt)))
        out["noise_residual_dB"] = out["noise_dB"] - spec.A_N_dB
    if spec.B_D_dB is not None:
        Ts = complex(loop_response(spec, kind, p, spec.w_s)[0])
        out["sensitivity_dB"] = 20 * math.log10(abs(1 / (1 + Ts)))
        out["sensitivity_residual_dB"] = out["sensitivity_dB"] - spec.B_D_dB
    return out


#: convergence tolerances on the residuals (well inside the acceptance test's 0.5 deg / 1 %)
TOL = {"phase_deg": 1e-3, "gain_rel": 1e-4, "ineq_dB": 1e-4}


#: the issue's acceptance tolerances (0.5 deg, 1 %, 0.01 dB), used to say which printed rows meet their specs
ACCEPT = {"phase_deg": 0.5, "gain_rel": 0.01, "ineq_dB": 0.01}


def is_feasible(ev: dict[str, float], tol: dict[str, float] | None = None) -> bool:
    """All constraints met within ``tol`` (default :data:`TOL`)."""
    tol = TOL if tol is None else tol
    ok = abs(ev["phase_residual_deg"]) <= tol["phase_deg"] and abs(ev["gain_residual"]) <= tol["gain_rel"]
    for key in ("noise_residual_dB", "sensitivity_residual_dB"):
        if key in ev:
            ok = ok and ev[key] <= tol["ineq_dB"]
    return bool(ok)


def design(
    spec: LoopSpec,
    kind: str,
    x0,
    bounds,
    objective: str = "flat",
    maxiter: int = 500,
) -> dict[str, Any]:
    """Solve eqs. 60-64 with SLSQP from ``x0`` inside ``bounds`` (variables scaled to [0, 1]).

    Equality constraints are the wrapped phase residual [rad] and ln|T(jw_c)| (better scaled than |T| - 1,
    same root); eqs. 63-64 are inequalities in dB. ``converged`` requires SLSQP's success *and* every residual
    within :data:`TOL`, so a row reported converged is feasible whatever the optimizer's message.
    """
    lo = np.array([b[0] for b in bounds], dtype=float)
    hi = np.array([b[1] for b in bounds], dtype=float)
    span = hi - lo
    x0 = np.clip(np.asarray(x0, dtype=float), lo, hi)
    target = -math.pi + math.radians(spec.phase_margin_deg)
    rot = np.exp(-1j * target)

    def unscale(z):
        return lo + span * np.clip(z, 0.0, 1.0)

    seen: dict[tuple[bytes, float], complex] = {}  # T at the points just asked: both equalities read T(jw_c)

    def T_at(z, w):
        key = (np.asarray(z, dtype=float).tobytes(), float(w))
        T = seen.get(key)
        if T is None:
            if len(seen) >= 16:
                seen.clear()
            T = seen[key] = complex(loop_response(spec, kind, unscale(z), w)[0])
        return T

    def obj(z):
        sl = float(phase_slope(spec, kind, unscale(z), spec.wc)[0])
        return sl**2 if objective == "flat" else -sl

    cons = [
        {"type": "eq", "fun": lambda z: float(np.angle(T_at(z, spec.wc) * rot))},
        {"type": "eq", "fun": lambda z: math.log(max(abs(T_at(z, spec.wc)), 1e-300))},
    ]
    if spec.A_N_dB is not None:

        def noise(z):
            T = T_at(z, spec.w_t)
            return spec.A_N_dB - 20 * math.log10(max(abs(T / (1 + T)), 1e-300))

        cons.append({"type": "ineq", "fun": noise})
    if spec.B_D_dB is not None:

        def sens(z):
            T = T_at(z, spec.w_s)
            return spec.B_D_dB - 20 * math.log10(max(abs(1 / (1 + T)), 1e-300))

        cons.append({"type": "ineq", "fun": sens})
    if objective not in ("flat", "paper"):
        raise ValueError(f"objective must be 'flat' or 'paper', got {objective!r}")
    z0 = np.where(span > 0, (x0 - lo) / np.where(span > 0, span, 1.0), 0.0)
    with np.errstate(all="ignore"):
        from scipy.optimize import minimize  # lazy: a config load imports this module

        res = minimize(
            obj,
            z0,
            method="SLSQP",
            bounds=[(0.0, 1.0)] * len(z0),
            constraints=cons,
            options={"maxiter": maxiter, "ftol": 1e-12},
        )
    p = unscale(res.x)
    ev = evaluate(spec, kind, p)
    return {
        "x0": [float(v) for v in x0],
        "params": [float(v) for v in p],
        "objective": ev["objective_flat"] if objective == "flat" else ev["objective_paper"],
        "evaluation": ev,
        "optimizer_success": bool(res.success),
        "message": str(res.message),
        # the flat objective's minimum 0 is attained on a manifold, where SLSQP may stop on its iteration
        # limit although the point is exact: accept a feasible point whose slope is zero to 1e-6
        "converged": is_feasible(ev)
        and (bool(res.success) or (objective == "flat" and abs(ev["phase_slope"]) < 1e-6)),
    }


def multistart(
    spec: LoopSpec, kind: str, bounds, n: int, seed: int, objective: str = "flat"
) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
    """``n`` uniform random starts in ``bounds``; returns (best converged result or None, all results)."""
    rng = np.random.default_rng(seed)
    lo = np.array([b[0] for b in bounds], dtype=float)
    hi = np.array([b[1] for b in bounds], dtype=float)
    results = [design(spec, kind, lo + (hi - lo) * rng.random(len(lo)), bounds, objective) for _ in range(n)]
    ok = [r for r in results if r["converged"]]
    return (min(ok, key=lambda r: r["objective"]) if ok else None), results


def loop_margins(L, w_range=(1e-4, 1e4), n=20000) -> dict[str, float]:
    """Gain, phase and delay margins and the peak sensitivity M_s of the linear loop ``L(jw)`` (vectorised,
    exact delay), from a dense log grid with the crossings refined by Brent's method. Why a grid: with the
    exact delay the phase crosses -180 deg infinitely often; the grid finds every crossing in ``w_range``
    and the margins are the smallest ones (the binding ones)."""
    from scipy.optimize import brentq

    w = np.geomspace(w_range[0], w_range[1], n)
    Lw = L(w)
    mag = np.abs(Lw)
    out = {
        "gain_margin_dB": math.inf,
        "phase_margin_deg": math.inf,
        "wc": math.nan,
        "delay_margin_s": math.inf,
    }
    # gain crossovers |L| = 1: phase margin and delay margin
    g = np.log(mag)
    for i in np.nonzero(np.sign(g[:-1]) != np.sign(g[1:]))[0]:
        wc = brentq(lambda x: math.log(abs(complex(L(np.array([x]))[0]))), w[i], w[i + 1])
        pm = 180.0 + math.degrees(float(np.angle(complex(L(np.array([wc]))[0]))))
        pm = (pm + 180.0) % 360.0 - 180.0
        if abs(pm) < abs(out["phase_margin_deg"]):
            out["phase_margin_deg"], out["wc"] = pm, wc
        dm = math.radians(pm) / wc if pm > 0 else 0.0
        out["delay_margin_s"] = min(out["delay_margin_s"], dm)
    # phase crossovers Im L = 0 with Re L < 0
    im = np.imag(Lw)
    for i in np.nonzero((np.sign(im[:-1]) != np.sign(im[1:])) & (np.real(Lw[:-1]) < 0))[0]:
        wp = brentq(lambda x: float(np.imag(L(np.array([x]))[0])), w[i], w[i + 1])
        gm = -20 * math.log10(abs(complex(L(np.array([wp]))[0])))
        if abs(gm) < abs(out["gain_margin_dB"]):
            out["gain_margin_dB"] = gm
    out["Ms"] = float(np.max(1.0 / np.abs(1.0 + Lw)))
    return out
