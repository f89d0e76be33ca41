"""Stability of a fractional-order loop by Matignon's theorem, and the loop's gain crossover.

Sousa & Barreto (S&B) section III-A, eqs. 13-15: the closed loop's characteristic function
Q(s) = sum_i delta_i s^beta_i becomes, with sigma = s^q for the commensurate order q, an integer-order
polynomial Q(sigma) (eq. 14); the system is stable if and only if every root satisfies
|arg(sigma_i)| > q pi / 2 (eq. 15, Matignon 1996). S&B sec. VII-A: q = 0.01, min |arg sigma| = 0.017794 >
0.015708, and the gain crossover w_c = 0.0022266 rad/s of the loop with the Table II controller.

Commensurate order: the controller's orders are rounded to the nearest multiple of q (0.97507 and 0.6848
become 0.98 and 0.68 for q = 0.01); the rounded orders are reported. With them, S&B's Table II gives
min |arg sigma| = 0.0177942 with the plant of eq. 30 converted exactly (as
:class:`~fopidlab.models.plants.ArxPlant` does): S&B's 0.017794 to the printed digits; eq. 31's rounded
coefficients give 0.0177953.

The controller, as the loop simulates it, in its continuous form:

* ``fopid``: kp + ki s^-lam + kd s^mu N_F / (s^mu + N_F) (Dakua & Pati eq. 85);
* ``pid``: the same with lam = mu = 1;
* ``discrete_fopid``: the continuous FOPID it approximates, kp + ki s^-lam + kd s^mu (S&B eq. 1), which is
  what S&B analyse; for it the *sampled* loop (plant ZOH-discretized at T with C(z) of eq. 22) is checked as
  well, by the spectral radius of its closed-loop poles in z.

The gain crossover is computed from the exact fractional frequency response (no Oustaloup filter), with the
plant's dead time as an exact phase lag; ``wc`` is the lowest frequency where |L(jw)| falls through 1 (all
crossings are listed: S&B's loop crosses again near 8e4 rad/s, where kd w^mu outgrows the plant's
high-frequency gain, far above the Nyquist frequency pi/T of its sampled controller). Matignon's test needs a
rational plant without dead time.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.models.controllers import Controller
from fopidlab.models.discretization import zoh_transfer_function
from fopidlab.models.plants import FractionalPlant, Plant

if TYPE_CHECKING:
    from fopidlab.models.discrete import DiscreteFOPID

__all__ = ["continuous_controller", "matignon", "gain_crossovers", "sampled_plant", "stability_report"]

#: Largest degree of Q(sigma) accepted (root finding of a companion matrix of that size takes ~1 s).
MAX_DEGREE = 3000


def continuous_controller(ctrl: Controller) -> dict[str, float]:
    """(kp, ki, kd, lam, mu, N_F) of the loop's controller in continuous form (its
    :meth:`~fopidlab.models.controllers.Controller.fopid_form`); N_F = inf: no filter."""
    form = ctrl.fopid_form()
    if form is not None:
        return form.gains()
    raise ConfigError(
        f"controller.type: stability needs a pid, fopid or discrete_fopid controller, got {ctrl.type_name!r}"
    )


def controller_response(c: dict[str, float], w: np.ndarray) -> np.ndarray:
    """C(jw) of :func:`continuous_controller`'s form, exact fractional powers (principal branch)."""
    s = 1j * np.asarray(w, dtype=float)
    der = s ** c["mu"] if math.isinf(c["N_F"]) else s ** c["mu"] * c["N_F"] / (s ** c["mu"] + c["N_F"])
    return c["kp"] + c["ki"] * s ** (-c["lam"]) + c["kd"] * der


def _poly_in_sigma(coef_desc: np.ndarray, n1: int) -> dict[int, float]:
    """An integer-order polynomial in s (descending coefficients) as {power of sigma: coefficient}."""
    c = np.trim_zeros(np.asarray(coef_desc, dtype=float), "f")[::-1]
    return {i * n1: float(v) for i, v in enumerate(c) if v != 0.0}


def _mul(a: dict[int, float], b: dict[int, float]) -> dict[int, float]:
    """Product of sparse pseudo-polynomials (a handful of terms each)."""
    out: dict[int, float] = {}
    for i, x in a.items():
        for j, y in b.items():
            out[i + j] = out.get(i + j, 0.0) + x * y
    return out


def _add(a: dict[int, float], b: dict[int, float]) -> dict[int, float]:
    out = dict(a)
    for k, v in b.items():
        out[k] = out.get(k, 0.0) + v
    return out


def _terms(*pairs: tuple[int, float]) -> dict[int, float]:
    out: dict[int, float] = {}
    for k, v in pairs:
        out[k] = out.get(k, 0.0) + v
    return {k: v for k, v in out.items() if v != 0.0}


def _sparse_roots(Q: np.ndarray) -> np.ndarray:
    """Roots of sum_k Q[k] sigma^k (Q[0] != 0). When the nonzero powers share a factor g (Table II: g = 2),
    they are the g-th roots of those of the polynomial in tau = sigma^g: a g-times smaller eigenproblem."""
    nz = np.flatnonzero(Q)
    g = int(np.gcd.reduce(nz[nz > 0])) if nz.size > 1 else 1
    tau = np.roots(Q[::g][::-1])
    if g == 1:
        return tau
    branches = np.exp(2j * np.pi * np.arange(g) / g)
    return (np.abs(tau)[:, None] ** (1.0 / g) * np.exp(1j * np.angle(tau)[:, None] / g) * branches).ravel()


def _check_q(q: float) -> None:
    if not (0.0 < q <= 1.0) or abs(1.0 / q - round(1.0 / q)) > 1e-9:
        raise ConfigError(f"--q: the commensurate order must be 1/n for an integer n >= 1, got {q!r}")


def _terms_in_sigma(terms: list[list[float]], q: float, what: str) -> dict[int, float]:
    """Fractional terms [[coef, order], ...] as {power of sigma: coefficient}; each order a multiple of q."""
    out: dict[int, float] = {}
    for c, o in terms:
        k = int(round(o / q))
        if abs(k * q - o) > 1e-9:
            raise ConfigError(f"--q: the plant's {what} order {o:g} is not a multiple of q = {q:g}")
        out[k] = out.get(k, 0.0) + float(c)
    return out


def matignon(num: np.ndarray, den: np.ndarray, c: dict[str, float], q: float = 0.01,
             terms: dict[str, list[list[float]]] | None = None) -> dict[str, Any]:  # fmt: skip
    """Matignon's test of the unity-feedback loop of plant num/den (descending powers of s) and controller
    ``c`` (:func:`continuous_controller`) in the plane sigma = s^q (S&B eqs. 13-15). ``terms``: a fractional
    plant's ``{"num": [[coef, order], ...], "den": ...}``, used instead of num/den."""
    _check_q(q)
    n1 = int(round(1.0 / q))
    nl, nm = int(round(c["lam"] / q)), int(round(c["mu"] / q))
    kp, ki, kd, NF = c["kp"], c["ki"], c["kd"], c["N_F"]
    # C = Cn / Cd in sigma
    if math.isinf(NF):  # kp + ki s^-lam + kd s^mu = (kp s^lam + ki + kd s^(lam+mu)) / s^lam
        Cn = _terms((nl, kp), (0, ki), (nl + nm, kd))
        Cd = _terms((nl, 1.0))
    else:  # [kp s^l (s^m + N) + ki (s^m + N) + kd N s^(l+m)] / [s^l (s^m + N)]
        Cn = _terms((nl + nm, kp + kd * NF), (nl, kp * NF), (nm, ki), (0, ki * NF))
        Cd = _terms((nl + nm, 1.0), (nl, NF))
    lo = min(min(Cn, default=0), min(Cd))  # cancel a common sigma^k (e.g. ki = 0)
    Cn = {k - lo: v for k, v in Cn.items()}
    Cd = {k - lo: v for k, v in Cd.items()}
    if terms is not None:
        Gn = _terms_in_sigma(terms["num"], q, "numerator")
        Gd = _terms_in_sigma(terms["den"], q, "denominator")
    else:
        Gn, Gd = _poly_in_sigma(num, n1), _poly_in_sigma(den, n1)
    Qs = {k: v for k, v in _add(_mul(Gd, Cd), _mul(Gn, Cn)).items() if v != 0.0}
    n_zero = min(Qs)  # roots at sigma = 0 (poles at s = 0)
    degree = max(Qs) - n_zero
    if degree > MAX_DEGREE:
        raise ConfigError(
            f"--q: Q(sigma) has degree {degree} for q = {q} (at most {MAX_DEGREE}); use a larger q"
        )
    Q = np.zeros(degree + 1)
    for k, v in Qs.items():
        Q[k - n_zero] = v
    roots = _sparse_roots(Q) if degree else np.zeros(0, complex)
    args = np.abs(np.angle(roots))
    threshold = q * math.pi / 2.0
    min_arg = float(args.min()) if roots.size else math.inf
    principal = roots[args < q * math.pi]  # the roots on the principal sheet are the poles in s
    poles = np.abs(principal) ** (1.0 / q) * np.exp(1j * np.angle(principal) / q)
    poles = poles[np.argsort(-poles.real)]
    return {
        "q": q,
        "orders_used": {"lam": nl * q, "mu": nm * q},
        "polynomial": [[int(k), float(v)] for k, v in sorted(Qs.items(), reverse=True)],  # [power, coef]
        "degree": degree,
        "roots_at_origin": n_zero,
        "min_abs_arg": min_arg,
        "threshold": threshold,
        "stable": bool(n_zero == 0 and min_arg > threshold),
        "n_unstable": int(np.sum(args <= threshold)) + n_zero,
        "poles": poles,
        "roots": roots,
    }


#: the most crossings of one kind refined (the lowest in frequency): a loop whose gain never rolls off
#: (a pure dead time) crosses once per 2 pi / L rad/s, millions of times on a wide band
MAX_CROSSINGS = 2000
#: |log|L|| below this on both ends of a grid interval: |L| = 1 to rounding, not an isolated crossing
FLAT_LOG_GAIN = 1e-12


def refine_roots(f, a: np.ndarray, b: np.ndarray, rtol: float = 1e-14) -> np.ndarray:
    """Roots of the vectorised ``f`` in each bracket [a_i, b_i] (``f`` changes sign over it, or is 0 at an
    end), by bisection on all brackets at once: one call of ``f`` per halving (~50 in all) instead of a
    scalar root finder per bracket, and a bracket whose exact ends show no sign change after all (the grid's
    vectorised evaluation rounded differently) keeps its better end instead of raising."""
    a, b = np.array(a, dtype=float), np.array(b, dtype=float)
    if a.size == 0:
        return a
    fa, fb = np.asarray(f(a), dtype=float), np.asarray(f(b), dtype=float)
    root = np.where(np.abs(fa) <= np.abs(fb), a, b)
    live = (fa != 0) & (fb != 0) & (np.sign(fa) != np.sign(fb)) & np.isfinite(fa) & np.isfinite(fb)
    for _ in range(200):
        if not np.any(live) or np.all((b - a)[live] <= rtol * a[live]):
            break
        m = 0.5 * (a + b)
        fm = np.asarray(f(m), dtype=float)
        left = live & (np.sign(fm) == np.sign(fa))
        right = live & ~left
        a, fa = np.where(left, m, a), np.where(left, fm, fa)
        b = np.where(right, m, b)
        live &= fm != 0
        root = np.where(live | (fm == 0), m, root)
    return np.where(live, 0.5 * (a + b), root)


def gain_crossovers(
    loop_response, w_min: float = 1e-10, w_max: float = 1e6, n: int = 3201
) -> list[tuple[float, bool]]:
    """All (w, downward) where |L(jw)| crosses 1 on [w_min, w_max] (log grid, then bisection to 1e-14,
    :func:`refine_roots`); ``downward``: |L| falls through 1 there. At most :data:`MAX_CROSSINGS` (the
    lowest); an interval where |L| = 1 to rounding at both ends (a pure dead time with unit gain) is not a
    crossing."""
    w = np.logspace(math.log10(w_min), math.log10(w_max), n)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        m = np.log(np.abs(loop_response(w)))

    def f(x: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return np.log(np.abs(np.asarray(loop_response(x), dtype=complex)))

    flat = (np.abs(m[:-1]) < FLAT_LOG_GAIN) & (np.abs(m[1:]) < FLAT_LOG_GAIN)
    idx = np.flatnonzero(
        (np.sign(m[:-1]) != np.sign(m[1:])) & np.isfinite(m[:-1]) & np.isfinite(m[1:]) & ~flat
    )[:MAX_CROSSINGS]
    roots = refine_roots(f, w[idx], w[idx + 1])
    return [(float(r), bool(m[i] > m[i + 1])) for r, i in zip(roots, idx, strict=True)]


def sampled_plant(plant: Plant, T: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(num, den) in descending powers of z of the plant as the sampled controller sees it (fed by y(kT^-)):
    the ZOH equivalent G(z) = Cd (zI - Ad)^-1 Bd + D with its feedthrough delayed by one sample,
    G(z) - D (1 - z^-1), and the dead time as z^-d; None when the dead time is not a multiple of T."""
    d = plant.delay / T
    if abs(d - round(d)) > 1e-9:
        return None
    A, B, C, D = plant.state_space()
    numd, dend = zoh_transfer_function(A, B, C, D, T)
    Dp = float(D.ravel()[0]) if D.size else 0.0
    gn = np.polysub(np.polymul([1.0, 0.0], numd), Dp * np.polymul([1.0, -1.0], dend))  # z (G - D) + D
    gd = np.concatenate([np.polymul([1.0, 0.0], dend), np.zeros(int(round(d)))])  # z dend z^d
    return gn, gd


def _discrete_check(plant: Plant, ctrl: Controller) -> dict[str, Any]:
    """Closed-loop poles of the sampled loop as :func:`fopidlab.sim.engine.simulate` simulates it:
    C(z) = W(z^-1) / (1 - z^-1) (eq. 22) times :func:`sampled_plant`."""
    ctrl = cast("DiscreteFOPID", ctrl)  # only a sampled controller reaches here
    T = ctrl.T
    gz = sampled_plant(plant, T)
    if gz is None:
        return {"checked": False, "reason": "the plant's dead time is not a multiple of T"}
    gn, gd = gz
    w = np.asarray(ctrl.coefficients(), dtype=float)
    cd = np.zeros(w.size)  # z^(M+1) - z^M
    cd[0], cd[1] = 1.0, -1.0
    char = np.polyadd(np.polymul(gd, cd), np.polymul(gn, w))
    poles = np.roots(np.trim_zeros(char, "f"))
    rho = float(np.abs(poles).max()) if poles.size else 0.0
    # |z| = 1 within rounding is a marginal mode, e.g. W(1) = 0 (no integral action left: a truncated
    # series can sum to zero, f_0..f_5 of 0.5 do) cancelling the incremental law's pole at z = 1
    return {"checked": True, "T": T, "spectral_radius": rho, "stable": rho < 1.0 - 1e-9,
            "marginal": abs(rho - 1.0) <= 1e-9, "n_poles": int(poles.size)}  # fmt: skip


def stability_report(plant: Plant, ctrl: Controller, q: float = 0.01) -> dict[str, Any]:
    """Matignon's test, the gain crossover(s) and the phase margin of the config's loop (plain data)."""
    _check_q(q)  # also when a dead time skips the test: a bad --q is never silently ignored
    c = continuous_controller(ctrl)
    terms = plant.terms() if isinstance(plant, FractionalPlant) else None
    num, den = (np.zeros(0), np.zeros(0)) if terms is not None else plant.transfer_function()
    L = float(plant.delay)

    def loop_response(w: np.ndarray) -> np.ndarray:
        return controller_response(c, w) * plant.freq_response(w)

    cross = gain_crossovers(loop_response)
    shown = {**c, "N_F": None if math.isinf(c["N_F"]) else c["N_F"]}  # null: no derivative filter
    shape = terms if terms is not None else {"num": list(num), "den": list(den)}
    report: dict[str, Any] = {"controller": shown, "plant": {**shape, "delay": L}}
    if L > 0:
        report["matignon"] = {"checked": False, "reason": "Matignon's test needs a plant without dead time"}
    else:
        m = matignon(num, den, c, q, terms=terms)
        dominant = m["poles"][:4]
        report["matignon"] = {
            "checked": True,
            **{k: v for k, v in m.items() if k not in ("poles", "roots")},
            "dominant_poles": [[float(p.real), float(p.imag)] for p in dominant],
            "roots": [[float(r.real), float(r.imag)] for r in m["roots"]],
        }
        if math.isinf(m["min_abs_arg"]):  # no roots at all (a static loop)
            report["matignon"]["min_abs_arg"] = None
    down = [w for w, falling in cross if falling]
    wc = min(down) if down else None  # the first downward crossing: S&B's w_c
    report["gain_crossovers"] = [w for w, _ in cross]
    report["wc"] = wc
    if wc is not None:
        phase = float(np.degrees(np.angle(loop_response(np.array([wc]))[0])))
        report["phase_margin_deg"] = 180.0 + phase if phase <= 0 else phase - 180.0
    if ctrl.sampled:
        report["sampled_loop"] = _discrete_check(plant, ctrl)
    return report
