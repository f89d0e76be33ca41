"""Limit cycles by the describing function: analytical, graphical, simulated (Dakua & Pati 2024, sec. 2.4, 4).

A loop ``e = -y``, ``u = C e`` (or the PI-D form), ``v = NL(u)``, ``y = G v`` with the describing function
``N(X)`` of the nonlinearity (a function of the amplitude ``X`` of the sinusoid at its *input* only) has a
limit cycle of amplitude ``X0`` and frequency ``w0`` where the harmonic balance (eq. 15, 25-27) holds::

    1 + N(X0) L(j w0) = 0,     L(jw) = C(jw) G(jw)  (the loop gain, exact delay e^{-jwL}, no Pade)

i.e. the Nyquist curve ``L(jw)`` meets the critical locus ``C(X) = -1/N(X)``. Three independent methods:

:func:`find_limit_cycles` (analytical, eqs. 26-27)
    A global search, not one ``fsolve`` from one guess. The amplitude axis is cut into branches on which
    ``|N(X)|`` is strictly monotone; on each branch the gain condition ``|N(X)| = 1/|L(jw)|`` (eq. 26) has
    at most one solution ``X_b(w)``, found for every ``w`` of a dense logarithmic grid by a vectorised
    bisection to machine precision. The phase residual ``phi(w) = arg(-N(X_b(w)) L(jw))`` (eq. 27, wrapped
    to (-pi, pi]) is then scanned for sign changes (a jump of more than pi is a branch cut of the wrap, not a
    root); each bracket is refined by ``brentq``, so every solution in the searched ``X``/``w`` box is found.
    A candidate is kept only if the complex residual ``|1 + N L|`` is at round-off level, duplicates
    (relative distance < ``dedup_rtol``) are merged, and an empty list means "no limit cycle in the box".
:func:`graphical_limit_cycles` (eqs. 35-39)
    The sampled Nyquist curve and the sampled locus are intersected as polylines (both adaptively refined
    where they turn or stretch, half-open segments so that a shared vertex is not counted twice); the
    frequency is read off the Nyquist segment, and ``X`` follows from the gain condition
    ``|N(X)| = 1/|L(jw0)|`` (eqs. 38-39) by root finding, as the paper does.
:func:`simulated_limit_cycles` (sec. 4.3)
    The zero-input response from ``y(0) = 1`` (the plant at rest), measured on its settled part by
    :func:`fopidlab.sim.response.measure_oscillation` (first-harmonic amplitude of the nonlinearity's input,
    the
    describing function's ``X``; frequency from the mean period; a settled check between the two halves of
    the window, with a message when it fails).

Stability (Loeb's criterion; Atherton, *Nonlinear Control Engineering*, 1975, sec. 7; Gelb & Vander Velde,
*Multiple-Input Describing Functions*, 1968, ch. 2). Perturb the cycle to ``X0 + dX`` and let it grow at the
rate ``sigma``: ``L(sigma + j(w0 + dw)) = C(X0 + dX)``. With ``L = U + jV``, ``C = P + jQ`` and the
Cauchy-Riemann relation ``dL/ds = -j dL/dw`` this linearises to::

    sigma (U_w^2 + V_w^2) = -(U_w Q_X - V_w P_X) dX,     S := U_w Q_X - V_w P_X = Im(conj(L_w) C_X)

so the cycle is **stable** (a larger amplitude decays, a smaller one grows) iff ``S > 0``. Geometrically:
walking along the Nyquist curve in the direction of increasing ``w``, the locus, in its direction of
increasing ``X``, crosses from the right (the region the Nyquist curve encircles) to the left (not encircled)
-- Tsypkin's wording in Dakua & Pati sec. 2.4 (ii): the critical points beyond the cycle "lie to the left of
the polar plot". :attr:`LimitCycle.criterion` states the value; ``|S|`` is reported normalised, as the sine
of the crossing angle, so a tangential contact (``|sin| < 1e-6``) is reported as undetermined.

The library is silent: it returns data and never prints or plots.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.optimize

from fopidlab.models.controllers import Controller, NoController
from fopidlab.models.nonlinearities import Nonlinearity
from fopidlab.models.plants import Plant
from fopidlab.sim.engine import SimulationSettings, simulate
from fopidlab.sim.response import measure_oscillation

__all__ = [
    "LimitCycle",
    "SimulatedCycle",
    "find_limit_cycles",
    "graphical_limit_cycles",
    "loop_gain_for",
    "locus_clearance",
    "simulated_limit_cycles",
    "simulated_limit_cycle",
    "describing_function_of",
    "chain_describing_function",
    "tabulated_describing_function",
    "has_analytic_describing_function",
    "amplitude_box",
    "characteristic_amplitudes",
]

LoopGain = Callable[[np.ndarray], np.ndarray]

_TANGENT_TOL = 1e-6  # |sin(crossing angle)| below which Loeb's criterion is undetermined


# --------------------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LimitCycle:
    """One predicted limit cycle: amplitude ``X`` (at the nonlinearity's input), frequency ``w`` (rad/s)."""

    X: float
    w: float
    stable: bool
    criterion: str
    residual: float  # |1 + N(X) L(jw)|
    method: str = "analytical"
    loeb_sine: float = float("nan")  # sin of the angle from the Nyquist tangent to the locus tangent
    point: complex = complex("nan")  # L(jw0) = -1/N(X0), the intersection in the Nyquist plane

    @property
    def amplitude(self) -> float:
        return self.X

    @property
    def frequency(self) -> float:
        return self.w

    def as_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "amplitude": self.X,
            "frequency_rad_s": self.w,
            "stable": self.stable,
            "criterion": self.criterion,
            "residual": self.residual,
            "loeb_sine": self.loeb_sine,
            "re": self.point.real,
            "im": self.point.imag,
        }


@dataclass
class SimulatedCycle:
    """The steady oscillation of a simulated zero-input response (see :func:`simulated_limit_cycles`)."""

    amplitude: float  # first harmonic of the nonlinearity's input (the DF's X)
    frequency: float  # rad/s
    half_p2p: float  # half peak-to-peak of the nonlinearity's input over the integer-period window
    settled: bool
    message: str
    output_amplitude: float  # first harmonic of y
    residual_oscillation: float  # half peak-to-peak of y over the analysed part (0 when quenched)
    oscillating: bool  # a sustained oscillation was measured (False: quenched or not measurable)
    window: tuple[float, float] = (float("nan"), float("nan"))
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def X(self) -> float:
        return self.amplitude

    @property
    def w(self) -> float:
        return self.frequency


# --------------------------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------------------------


def describing_function_of(nonlinearity: Any) -> Callable[[np.ndarray], np.ndarray]:
    """``X -> N(X)`` (complex, vectorised) from a :class:`~fopidlab.models.nonlinearities.Nonlinearity`, any
    object
    with a ``describing_function`` method, or a plain callable."""
    if hasattr(nonlinearity, "describing_function"):
        f = nonlinearity.describing_function
    elif callable(nonlinearity):
        f = nonlinearity
    else:
        raise TypeError(
            f"expected a nonlinearity with a describing function or a callable, got {nonlinearity!r}"
        )

    def df(X: np.ndarray) -> np.ndarray:
        return np.asarray(f(np.asarray(X, dtype=float)), dtype=complex)

    return df


def chain_describing_function(
    nonlinearities: Sequence[Nonlinearity], n_samples: int = 8192
) -> Callable[[np.ndarray], np.ndarray]:
    """``X -> N(X)`` of a chain of nonlinearities applied in order: the chain's own operator (each element's
    :meth:`~fopidlab.models.nonlinearities.Nonlinearity.apply`, i.e. the simulator's :func:`nl_step`) runs on
    ``X sin(theta)`` for one warm-up period (the memories settle onto the periodic orbit) and one measured
    period of ``n_samples`` points, and ``N = (b1 + j a1) / X`` from the output's first harmonic (the same
    quadrature as ``describing_function_numeric``; a DC bias is ignored). A chain of one is that method."""
    chain = list(nonlinearities)
    if not chain:
        raise ValueError("chain_describing_function needs at least one nonlinearity")
    if len(chain) == 1:
        nl = chain[0]
        return lambda X: np.asarray(nl.describing_function_numeric(X, n_samples), dtype=complex)
    theta = 2.0 * np.pi * np.arange(2 * n_samples) / n_samples
    sin_t, cos_t = np.sin(theta[n_samples:]), np.cos(theta[n_samples:])
    sin2 = np.sin(theta)

    def df(X: np.ndarray) -> np.ndarray:
        arr = np.asarray(X, dtype=float)
        out = np.empty(arr.size, dtype=complex)
        for i, x in enumerate(arr.ravel()):
            v = x * sin2
            for nl in chain:
                v = nl.apply(v)
            v = v[n_samples:]
            out[i] = complex(2.0 / n_samples * (v @ sin_t), 2.0 / n_samples * (v @ cos_t)) / x
        return out.reshape(arr.shape)

    return df


def tabulated_describing_function(
    df: Callable[[np.ndarray], np.ndarray], X_grid: np.ndarray
) -> Callable[[np.ndarray], np.ndarray]:
    """``df`` tabulated once on the increasing ``X_grid`` and interpolated linearly in log X (real and
    imaginary parts; constant beyond the ends): a numeric DF costs one period of the operator per
    amplitude, and the global search evaluates N at ~10^5 amplitudes."""
    Xg = np.asarray(X_grid, dtype=float)
    lg = np.log(Xg)
    N = np.asarray(df(Xg), dtype=complex)

    def interp(X: np.ndarray) -> np.ndarray:
        lx = np.log(np.asarray(X, dtype=float))
        return np.interp(lx, lg, N.real) + 1j * np.interp(lx, lg, N.imag)

    return interp


def has_analytic_describing_function(nl: Nonlinearity) -> bool:
    """Whether ``nl`` has an analytic DF: its class overrides the base class's ``_df`` (the numeric fallback)
    and it is implemented for these parameters (asymmetric saturation's is not)."""
    if type(nl)._df is Nonlinearity._df:
        return False
    try:
        nl.describing_function(np.array([1.0]))
    except NotImplementedError:
        return False
    return True


def characteristic_amplitudes(nonlinearities: Sequence[Nonlinearity]) -> list[float]:
    """The chain's parameters other than the slopes ``k`` (play, limits, widths, hysteresis, relay level,
    quantizer step), sorted: the amplitudes where its describing function changes character."""
    return sorted(
        {
            abs(float(v))
            for nl in nonlinearities
            for k, v in nl.to_dict().items()
            if k not in ("type", "k") and isinstance(v, (int, float)) and not isinstance(v, bool) and v
        }
    )


def amplitude_box(
    nonlinearities: Sequence[Nonlinearity], decades: float = 4.0
) -> tuple[tuple[float, float], np.ndarray]:
    """A search box for ``X`` from the chain's :func:`characteristic_amplitudes`: from 1e-3 of the smallest
    to ``10**decades`` times the largest, and extra points just above each of them (a DF that starts at a
    threshold, like backlash's at X = H, has its branch start there)."""
    scales = characteristic_amplitudes(nonlinearities) or [1.0]
    extra = np.array([a * (1.0 + e) for a in scales for e in (1e-9, 1e-7, 1e-5, 1e-3, 1e-2)])
    return (1e-3 * scales[0], 10.0**decades * scales[-1]), extra


def loop_gain_for(
    plant: Plant, controller: Controller | None = None, exact_fractional: bool = True
) -> LoopGain:
    """``w -> C(jw) G(jw)``: the loop gain seen by the nonlinearity, with the exact delay.

    ``G(jw)`` is :meth:`Plant.freq_response` (exact ``e^{-jwL}``). ``C = C_e + C_y`` (with a zero reference
    the controller acts on ``e = -y`` through both of its inputs, so the derivative-on-measurement PI-D
    form has the same loop gain as the derivative-on-error one): the controller's own
    :meth:`~fopidlab.models.controllers.Controller.frequency_response`. With ``exact_fractional`` a FOPID's
    powers are exact, ``kp + ki (jw)^-lam + kd (jw)^mu N_F / ((jw)^mu + N_F)`` (eq. 85); otherwise (and for
    every rational controller) it is the realization (Oustaloup filters for a FOPID) through its modal
    frequency response; a sampled controller gives its z-domain response.
    """
    ctrl = NoController() if controller is None else controller

    def C(w: np.ndarray) -> np.ndarray:
        return ctrl.frequency_response(w, exact=exact_fractional)

    def L(w: Any) -> np.ndarray:
        arr = np.asarray(w, dtype=float)
        flat = np.atleast_1d(arr).ravel()
        with np.errstate(divide="ignore", invalid="ignore"):
            out = C(flat) * plant.freq_response(flat)
        out = out.reshape(arr.shape)
        return out[()] if arr.ndim == 0 else out

    return L


def _check_range(rng: Any, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in rng)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high), got {rng!r}") from None
    if not (0 < lo < hi and math.isfinite(hi)):
        raise ValueError(f"{name} must satisfy 0 < low < high < inf, got {rng!r}")
    return lo, hi


# --------------------------------------------------------------------------------------------------------
# analytical method
# --------------------------------------------------------------------------------------------------------


def _branches(Xg: np.ndarray, mag: np.ndarray) -> list[tuple[float, float, int]]:
    """Maximal runs of the grid on which |N| is strictly monotone and > 0: (X_low, X_high, direction)."""
    out = []
    pos = mag > 0
    d = np.diff(np.log(np.where(pos, mag, 1.0)))
    flat = np.abs(d) <= 1e-13 * 1.0
    sgn = np.where(~(pos[:-1] & pos[1:]) | flat, 0, np.sign(d)).astype(int)
    i = 0
    n = sgn.size
    while i < n:
        if sgn[i] == 0:
            i += 1
            continue
        j = i
        while j + 1 < n and sgn[j + 1] == sgn[i]:
            j += 1
        out.append((float(Xg[i]), float(Xg[j + 1]), int(sgn[i])))
        i = j + 1
    return out


def _invert_gain(df, lo: float, hi: float, direction: int, target: np.ndarray) -> np.ndarray:
    """X in [lo, hi] with |N(X)| = target for every target (NaN outside the branch's range), by a vectorised
    bisection in log X to machine precision (|N| strictly monotone on the branch)."""
    target = np.asarray(target, dtype=float)
    m_lo, m_hi = np.abs(df(np.array([lo, hi])))
    m_min, m_max = min(m_lo, m_hi), max(m_lo, m_hi)
    ok = (target >= m_min) & (target <= m_max) & np.isfinite(target)
    a = np.full(target.shape, math.log(lo))
    b = np.full(target.shape, math.log(hi))
    for _ in range(64):
        mid = 0.5 * (a + b)
        m = np.abs(df(np.exp(mid)))
        above = (m > target) if direction > 0 else (m < target)
        b = np.where(above, mid, b)
        a = np.where(above, a, mid)
        if np.all(b - a <= 1e-15 * np.maximum(1.0, np.abs(a))):
            break
    return np.where(ok, np.exp(0.5 * (a + b)), np.nan)


def _deriv(
    f: Callable[[np.ndarray], np.ndarray], x: float, rel: float, lo: float = 0.0, hi: float = math.inf
) -> complex:
    """Central difference of a complex function of one real variable, kept inside (lo, hi)."""
    h = rel * abs(x)
    a, b = max(x - h, lo + 0.5 * (x - lo)), min(x + h, hi - 0.5 * (hi - x)) if math.isfinite(hi) else x + h
    vals = f(np.array([a, b]))
    return complex((vals[1] - vals[0]) / (b - a))


def _loeb(Lw: complex, CX: complex) -> tuple[bool, str, float]:
    """Loeb's criterion from the tangents of the Nyquist curve (dL/dw) and the locus (dC/dX)."""
    S = (np.conj(Lw) * CX).imag
    scale = abs(Lw) * abs(CX)
    sine = float(S / scale) if scale > 0 else float("nan")
    if not math.isfinite(sine) or abs(sine) < _TANGENT_TOL:
        return False, f"Loeb: U_w Q_X - V_w P_X = {S:.3e} (tangential contact): stability undetermined", sine
    if sine > 0:
        return (
            True,
            f"Loeb: U_w Q_X - V_w P_X = {S:.3e} > 0: stable (locus leaves the encircled region)",
            sine,
        )
    return False, f"Loeb: U_w Q_X - V_w P_X = {S:.3e} < 0: unstable (locus enters the encircled region)", sine


def _dedup(cycles: list[LimitCycle], rtol: float) -> list[LimitCycle]:
    out: list[LimitCycle] = []
    for c in sorted(cycles, key=lambda c: (c.w, c.X)):
        dup = False
        for i, o in enumerate(out):
            if abs(c.X - o.X) <= rtol * max(c.X, o.X) and abs(c.w - o.w) <= rtol * max(c.w, o.w):
                if c.residual < o.residual:
                    out[i] = c
                dup = True
                break
        if not dup:
            out.append(c)
    return sorted(out, key=lambda c: (c.w, c.X))


def find_limit_cycles(
    loop_gain: LoopGain,
    nonlinearity: Any,
    *,
    X_range: tuple[float, float],
    w_range: tuple[float, float],
    n_X: int = 2000,
    n_w: int = 6000,
    residual_tol: float = 1e-7,
    dedup_rtol: float = 1e-6,
    X_points: np.ndarray | None = None,
) -> list[LimitCycle]:
    """Every solution of ``1 + N(X) L(jw) = 0`` with ``X`` in ``X_range`` and ``w`` in ``w_range``.

    ``loop_gain``: ``w -> L(jw)`` (vectorised, e.g. :func:`loop_gain_for`); ``nonlinearity``: see
    :func:`describing_function_of` (``N`` must depend on ``X`` only). ``n_X`` / ``n_w``: logarithmic grids for
    the branch detection of ``|N|`` and the phase scan; the phase residual may change by less than pi
    between neighbouring frequencies (6000 points on 8 decades resolve a 0.5 s delay up to ~2e3 rad/s).
    Returns the de-duplicated cycles sorted by frequency, each classified by Loeb's criterion; ``[]``
    when the Nyquist curve does not meet the locus inside the box. ``X_points``: extra amplitudes added to
    the branch grid (e.g. just above a threshold where ``N`` starts, :func:`amplitude_box`), so that a branch
    starting there is not cut at the first grid point.
    """
    X_lo, X_hi = _check_range(X_range, "X_range")
    w_lo, w_hi = _check_range(w_range, "w_range")
    df = describing_function_of(nonlinearity)
    Xg = np.geomspace(X_lo, X_hi, int(n_X))
    if X_points is not None:
        extra = np.asarray(X_points, dtype=float)
        Xg = np.unique(np.concatenate([Xg, extra[(extra > X_lo) & (extra < X_hi)]]))
    mag = np.abs(df(Xg))
    wg = np.geomspace(w_lo, w_hi, int(n_w))
    Lg = np.asarray(loop_gain(wg), dtype=complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        target = 1.0 / np.abs(Lg)
    found: list[LimitCycle] = []
    for lo, hi, direction in _branches(Xg, mag):

        def X_of(w: np.ndarray, lo=lo, hi=hi, direction=direction) -> np.ndarray:
            with np.errstate(divide="ignore", invalid="ignore"):
                return _invert_gain(
                    df, lo, hi, direction, 1.0 / np.abs(np.asarray(loop_gain(w), dtype=complex))
                )

        Xb = _invert_gain(df, lo, hi, direction, target)
        valid = np.isfinite(Xb)
        if not np.any(valid):
            continue
        phi = np.full(wg.shape, np.nan)
        phi[valid] = np.angle(-df(Xb[valid]) * Lg[valid])
        p0, p1 = phi[:-1], phi[1:]
        both = valid[:-1] & valid[1:]
        roots = np.nonzero(both & (np.sign(p0) != np.sign(p1)) & (np.abs(p1 - p0) < np.pi))[0]
        exact = np.nonzero(valid & (phi == 0.0))[0]

        def phase(w: float, X_of=X_of) -> float:
            X = X_of(np.array([w]))[0]
            return float(np.angle(-df(np.array([X]))[0] * complex(loop_gain(np.array([w]))[0])))

        ws = [float(wg[k]) for k in exact]
        for k in roots:
            try:
                ws.append(
                    scipy.optimize.brentq(phase, wg[k], wg[k + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps)
                )
            except ValueError:  # no sign change of the exact residual after all
                continue
        for w0 in ws:
            X0 = float(X_of(np.array([w0]))[0])
            if not math.isfinite(X0):
                continue
            L0 = complex(loop_gain(np.array([w0]))[0])
            N0 = complex(df(np.array([X0]))[0])
            res = abs(1.0 + N0 * L0)
            if not res <= residual_tol:
                continue  # a jump of the phase (a pole, a branch end), not a root
            Lw = _deriv(lambda w: np.asarray(loop_gain(w), dtype=complex), w0, 1e-6)
            CX = _deriv(lambda X: -1.0 / df(X), X0, 1e-7, lo, hi)
            stable, crit, sine = _loeb(Lw, CX)
            found.append(LimitCycle(X0, float(w0), stable, crit, res, "analytical", sine, L0))
    return _dedup(found, dedup_rtol)


# --------------------------------------------------------------------------------------------------------
# graphical method
# --------------------------------------------------------------------------------------------------------


def _adaptive_curve(
    f: Callable[[np.ndarray], np.ndarray],
    lo: float,
    hi: float,
    n: int,
    tol: float,
    max_points: int,
    min_modulus: float = 0.0,
):
    """Log-spaced samples of the complex curve f on [lo, hi], refined by geometric midpoints wherever two
    neighbours differ by more than ``tol`` relative to their size (so that the polyline follows the curve).
    Segments with both ends inside the disk ``|z| < min_modulus`` are left alone (the other curve cannot
    reach them)."""
    p = np.geomspace(lo, hi, n)
    z = np.asarray(f(p), dtype=complex)
    for _ in range(40):
        finite = np.isfinite(z)
        scale = np.maximum(np.abs(z[:-1]), np.abs(z[1:]))
        gap = np.abs(np.diff(z)) > tol * scale
        gap &= finite[:-1] & finite[1:] & (scale >= min_modulus)
        if not np.any(gap) or p.size >= max_points:
            break
        idx = np.nonzero(gap)[0][: max_points - p.size]
        mid = np.sqrt(p[idx] * p[idx + 1])
        zm = np.asarray(f(mid), dtype=complex)
        p = np.insert(p, idx + 1, mid)
        z = np.insert(z, idx + 1, zm)
    return p, z


def _segment_intersections(A: np.ndarray, B: np.ndarray, chunk: int = 512):
    """Intersections of polylines A and B (complex vertices): (i, s, j, t) with A[i] + s dA = B[j] + t dB and
    s, t in the half-open [0, 1) (a vertex shared by two segments counts once; the last vertex is closed).
    Segments of A inside the disk around the origin that no segment of B enters are skipped, and each chunk
    of A's segments is tested only against B's segments whose bounding boxes meet the chunk's (widened by
    :data:`_BOX_MARGIN` of the curves' scale): the same pairs' arithmetic, on the pairs that can meet."""
    dA = np.diff(A)
    dB = np.diff(B)
    out: list[tuple[int, float, int, float]] = []
    okB = np.isfinite(B[:-1]) & np.isfinite(B[1:])
    if not np.any(okB):
        return out
    # distance of B's segments to the origin: an A segment with both ends closer than that lies in a disk
    # (convex) that B never enters
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = np.clip(-(np.conj(dB) * B[:-1]).real / np.maximum(np.abs(dB) ** 2, 1e-300), 0.0, 1.0)
    rB = float(np.min(np.abs(B[:-1] + tau * dB)[okB]))
    candidates = np.nonzero(np.maximum(np.abs(A[:-1]), np.abs(A[1:])) >= rB)[0]
    # B's segment boxes (a non-finite segment has none: it meets nothing)
    re_lo, re_hi = np.minimum(B[:-1].real, B[1:].real), np.maximum(B[:-1].real, B[1:].real)
    im_lo, im_hi = np.minimum(B[:-1].imag, B[1:].imag), np.maximum(B[:-1].imag, B[1:].imag)
    for c0 in range(0, candidates.size, chunk):
        rows = candidates[c0 : c0 + chunk]
        ends = np.concatenate([A[rows], A[rows + 1]])
        ends = ends[np.isfinite(ends)]
        if ends.size == 0:
            continue
        pad = _BOX_MARGIN * max(1.0, float(np.max(np.abs(ends))), rB)
        cols = np.nonzero(
            okB
            & (re_hi >= ends.real.min() - pad)
            & (re_lo <= ends.real.max() + pad)
            & (im_hi >= ends.imag.min() - pad)
            & (im_lo <= ends.imag.max() + pad)
        )[0]
        if cols.size == 0:
            continue
        a0 = A[rows][:, None]
        da = dA[rows][:, None]
        b0 = B[cols][None, :]
        db = dB[cols][None, :]
        det = da.real * db.imag - da.imag * db.real
        r = b0 - a0
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (r.real * db.imag - r.imag * db.real) / det
            t = (r.real * da.imag - r.imag * da.real) / det
        last_a = (rows == dA.size - 1)[:, None]
        last_b = (cols == dB.size - 1)[None, :]
        hit = (
            (det != 0)
            & (s >= 0)
            & ((s < 1) | (last_a & (s <= 1)))
            & (t >= 0)
            & ((t < 1) | (last_b & (t <= 1)))
        )
        hit &= np.isfinite(a0) & np.isfinite(da)
        for ii, jj in zip(*np.nonzero(hit), strict=True):
            out.append((int(rows[ii]), float(s[ii, jj]), int(cols[jj]), float(t[ii, jj])))
    return out


#: how far past a chunk's bounding box (relative to the curves' scale) B's segments are still tested: pairs
#: farther apart cannot meet, and this margin keeps those a rounding error could call a hit
_BOX_MARGIN = 1e-6


def graphical_limit_cycles(
    loop_gain: LoopGain,
    nonlinearity: Any,
    *,
    X_range: tuple[float, float],
    w_range: tuple[float, float],
    n_X: int = 400,
    n_w: int = 1500,
    tol: float = 0.01,
    max_points: int = 40000,
    dedup_rtol: float = 1e-3,
) -> list[LimitCycle]:
    """Limit cycles as intersections of the sampled Nyquist curve and the sampled ``-1/N(X)`` locus (Fig. 4).

    Both curves are sampled on logarithmic grids (``n_w``, ``n_X`` points) and refined until neighbouring
    vertices differ by less than ``tol`` relative to their modulus. At each polyline intersection the
    frequency ``w0`` is interpolated along the Nyquist segment (geometrically), and ``X0`` solves the gain
    condition ``|N(X)| = 1/|L(jw0)|`` (eqs. 35-39) on the locus segment's monotone branch (``brentq``). The
    stability is the sign of the cross product of the two segments (Loeb's criterion in its geometric form).
    """
    X_lo, X_hi = _check_range(X_range, "X_range")
    w_lo, w_hi = _check_range(w_range, "w_range")
    df = describing_function_of(nonlinearity)

    def locus(X: np.ndarray) -> np.ndarray:
        N = df(X)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(N != 0, -1.0 / np.where(N != 0, N, 1.0), np.nan + 0j)

    Xp, Cz = _adaptive_curve(locus, X_lo, X_hi, n_X, tol, max_points)
    r_min = float(np.nanmin(np.abs(Cz))) if np.any(np.isfinite(Cz)) else 0.0
    wp, Lz = _adaptive_curve(
        lambda w: np.asarray(loop_gain(w), dtype=complex), w_lo, w_hi, n_w, tol, max_points, 0.5 * r_min
    )
    Xbr = np.geomspace(X_lo, X_hi, 2000)
    branches = _branches(Xbr, np.abs(df(Xbr)))
    found = []
    for i, s, j, t in _segment_intersections(Lz, Cz):
        w0 = float(wp[i] * (wp[i + 1] / wp[i]) ** s)
        Xl = float(Xp[j] * (Xp[j + 1] / Xp[j]) ** t)  # X read off the locus (for the branch only)
        L0 = complex(loop_gain(np.array([w0]))[0])
        target = 1.0 / abs(L0)
        X0 = float("nan")
        for lo, hi, _direction in branches:
            if lo <= Xl <= hi:
                try:
                    X0 = scipy.optimize.brentq(
                        lambda X, m=target: abs(complex(df(np.array([X]))[0])) - m,
                        lo,
                        hi,
                        xtol=1e-14,
                        rtol=1e-13,
                    )
                except ValueError:
                    X0 = Xl
                break
        if not math.isfinite(X0):
            X0 = Xl
        N0 = complex(df(np.array([X0]))[0])
        stable, crit, sine = _loeb(Lz[i + 1] - Lz[i], Cz[j + 1] - Cz[j])
        crit = crit.replace("U_w Q_X - V_w P_X", "dNyquist x dLocus (polyline)")
        found.append(LimitCycle(X0, w0, stable, crit, abs(1.0 + N0 * L0), "graphical", sine, L0))
    return _dedup(found, dedup_rtol)


def locus_clearance(
    loop_gain: LoopGain, nonlinearity: Any, *, X_range, w_range, n_X: int = 400, n_w: int = 1500
) -> tuple[float, float, float]:
    """Smallest distance between the sampled Nyquist curve and the locus: (distance, w, X) at the closest
    pair of (refined) samples; a margin for a loop that misses the locus (distance relative to |L(jw)|)."""
    X_lo, X_hi = _check_range(X_range, "X_range")
    w_lo, w_hi = _check_range(w_range, "w_range")
    df = describing_function_of(nonlinearity)

    def locus(X):
        N = df(X)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(N != 0, -1.0 / np.where(N != 0, N, 1.0), np.nan + 0j)

    wp, Lz = _adaptive_curve(lambda w: np.asarray(loop_gain(w), dtype=complex), w_lo, w_hi, n_w, 0.01, 20000)
    Xp, Cz = _adaptive_curve(locus, X_lo, X_hi, n_X, 0.01, 20000)
    ok = np.isfinite(Cz)
    Xp, Cz = Xp[ok], Cz[ok]
    from scipy.spatial import cKDTree

    tree = cKDTree(np.column_stack([Cz.real, Cz.imag]))
    okL = np.isfinite(Lz)
    d, idx = tree.query(np.column_stack([Lz.real[okL], Lz.imag[okL]]))
    k = int(np.argmin(d))
    return float(d[k]), float(wp[okL][k]), float(Xp[idx[k]])


# --------------------------------------------------------------------------------------------------------
# simulation
# --------------------------------------------------------------------------------------------------------


def _detrended_half_p2p(t: np.ndarray, y: np.ndarray) -> float:
    """Half peak-to-peak of y after removing a least-squares cubic (the slow creep of a quenched loop, e.g.
    Oustaloup modes with time constants up to 1/w_b = 1000 s, is not an oscillation)."""
    if not np.all(np.isfinite(y)):
        return float("inf")
    tau = (t - t[0]) / max(t[-1] - t[0], 1e-300) * 2.0 - 1.0
    coef = np.polynomial.legendre.legfit(tau, y, 3)
    return 0.5 * float(np.ptp(y - np.polynomial.legendre.legval(tau, coef)))


def simulated_limit_cycles(
    loop,
    *,
    t_final: float = 1500.0,
    dt: float = 1e-3,
    initial_output: float = 1.0,
    settle_fraction: float = 2.0 / 3.0,
    tol: float = 0.01,
    nl_params: np.ndarray | None = None,
    thetas: np.ndarray | None = None,
    quench_tol: float = 1e-6,
) -> tuple[list[SimulatedCycle], Any]:
    """Zero-input responses from ``y(0) = initial_output`` (plant at rest) and their steady oscillations.

    One kernel call for the whole population (``thetas`` rows for the controller, ``nl_params`` to vary the
    nonlinearity per candidate, as in :func:`fopidlab.sim.engine.simulate`). The first ``settle_fraction``
    of the record is discarded; on the rest :func:`fopidlab.sim.response.measure_oscillation` measures the
    nonlinearity's input ``u`` (the describing function's ``X``) and the output ``y``.

    Quench: ``residual_oscillation`` is the half peak-to-peak of ``y`` over the analysed part after removing a
    cubic trend (slow creep is not an oscillation); at most ``quench_tol * max(1, |y0|)`` counts as quenched
    (``oscillating = False``, amplitude 0); so does a residual motion below ``1e3 * quench_tol`` that does not
    complete the 4 periods a measurement needs (slow creep). Otherwise ``oscillating`` is True only for a
    settled oscillation; an unsettled one keeps measure_oscillation's message (grows / decays: lengthen
    t_final).

    For the Fig. 1 loop (backlash H = 0.05) the cycle needs ~500 s to settle from y(0) = 1, so t_final must
    be >= 1500 s with the default settle fraction. Returns (cycles, the
    :class:`~fopidlab.sim.engine.Outcome`).
    """
    settings = SimulationSettings(t_final=t_final, dt=dt, reference="zero", initial_output=initial_output)
    if thetas is None:
        thetas = loop.controller.theta()[None, :]
    P = np.atleast_2d(thetas).shape[0]
    if nl_params is not None:
        P = max(P, np.asarray(nl_params).shape[1])
        if np.atleast_2d(thetas).shape[0] != P:
            thetas = np.repeat(np.atleast_2d(thetas)[:1], P, axis=0)
    # block = P: a full record is (steps x padded population); padding to the default block would allocate
    # 256 records of every signal
    out = simulate(loop, thetas, settings, full=True, nl_params=nl_params, block=max(1, P))
    t = out.t_rec
    cut = t >= t[0] + settle_fraction * (t[-1] - t[0])
    cycles = []
    nan = math.nan
    for i in range(out.y_rec.shape[0]):
        y = out.y_rec[i]
        u = out.u_rec[i] if out.u_rec is not None else -y
        if int(out.status[i]) != 0:
            cycles.append(SimulatedCycle(nan, nan, nan, False, "the response diverged", nan, math.inf, False))
            continue
        resid = _detrended_half_p2p(t[cut], y[cut])
        if resid <= quench_tol * max(1.0, abs(initial_output)):
            msg = (
                f"quenched: over [{t[cut][0]:.6g}, {t[-1]:.6g}] s y moves by {resid:.2e} (half peak-to-peak, "
                f"quadratic trend removed; raw {0.5 * float(np.ptp(y[cut])):.2e})"
            )
            cycles.append(SimulatedCycle(0.0, nan, 0.0, True, msg, 0.0, resid, False))
            continue
        mu = measure_oscillation(t, u, settle_fraction=settle_fraction, tol=tol)
        my = measure_oscillation(t, y, settle_fraction=settle_fraction, tol=tol)
        osc = bool(math.isfinite(mu["amplitude"]) and mu["settled"])
        msg = str(mu["message"])
        if not osc and mu["n_periods"] < 4 and resid <= 1e3 * quench_tol * max(1.0, abs(initial_output)):
            msg = (
                f"quenched (no sustained oscillation; residual motion {resid:.2e} after a cubic detrend): "
                + msg
            )
            quenched = True
        else:
            quenched = False
        cycles.append(
            SimulatedCycle(
                amplitude=0.0 if quenched else float(mu["amplitude"]),
                frequency=float(mu["frequency"]),
                half_p2p=float(mu["half_p2p"]),
                settled=bool(mu["settled"]),
                message=msg,
                output_amplitude=0.0 if quenched else float(my["amplitude"]),
                residual_oscillation=resid,
                oscillating=osc,
                window=tuple(mu["window"]),
                details=mu,
            )
        )
    return cycles, out


def simulated_limit_cycle(loop, **kwargs: Any) -> SimulatedCycle:
    """:func:`simulated_limit_cycles` for one loop (the controller's own parameters): the cycle only."""
    return simulated_limit_cycles(loop, **kwargs)[0][0]
