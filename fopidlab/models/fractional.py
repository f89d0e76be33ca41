"""Rational approximations of the fractional operator s^alpha (Oustaloup's recursive filter).

Dakua & Pati (2024), section 2.3, eqs. 11-14, realise every fractional element of their PI^lambda D^mu
controller with FOMCON's ``oustafod(alpha, N, wb, wh)``::

    s^alpha ~= K * prod_{i=-N..N} (s + w'_i) / (s + w_i)
    w'_i = wb * (wh/wb)^((i + N + 0.5(1 - alpha)) / (2N + 1))      (zeros, eq. 12)
    w_i  = wb * (wh/wb)^((i + N + 0.5(1 + alpha)) / (2N + 1))      (poles, eq. 13)
    K    = wh^alpha                                                (eq. 14)

so ``N = 5`` means 2N + 1 = 11 zero/pole pairs (an 11th-order filter), as in eqs. 87-89.

The result is kept in factored form (:class:`RationalApprox`): the roots are what eqs. 12-13 define, so
they are exact by construction, products, inverses and integer powers are exact root bookkeeping, and
nothing has to be recovered by root finding. The expanded coefficients span ~10 orders of magnitude
already for N = 5 on six decades (eq. 88 runs from 1 to 1e10) and that range grows with N and the band, so
the expanded form is offered only for printing and comparison with published coefficients
(:meth:`RationalApprox.tf`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["RationalApprox", "oustaloup", "fractional_power", "exact_power_response"]


def _real_roots(values: ArrayLike, what: str) -> np.ndarray:
    arr = np.asarray(values)
    if np.iscomplexobj(arr):
        raise ValueError(f"{what} must be real (RationalApprox keeps real first-order factors only)")
    arr = np.array(arr, dtype=float).reshape(-1)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite, got {arr}")
    arr.setflags(write=False)
    return arr


def _ratio_product(num_terms: np.ndarray, den_terms: np.ndarray) -> np.ndarray:
    """prod(num_terms) / prod(den_terms) along the last axis, taken as a product of ratios.

    Pairing numerator and denominator factors keeps every partial product near 1 for an Oustaloup filter
    (each zero sits next to its pole), so nothing overflows however large N is.
    """
    k = min(num_terms.shape[-1], den_terms.shape[-1])
    out = np.prod(num_terms[..., :k] / den_terms[..., :k], axis=-1)
    out = out * np.prod(num_terms[..., k:], axis=-1)
    return out / np.prod(den_terms[..., k:], axis=-1)


@dataclass(frozen=True, eq=False)
class RationalApprox:
    """A real-coefficient rational function gain * prod(s - z) / prod(s - p), kept in factored form.

    Roots are real (Oustaloup filters have only real, negative zeros and poles; exact integer-order factors
    add roots at 0.0), so every factor is a first-order section. ``eq=False`` because the fields are arrays:
    compare ``freq_response`` values instead of objects.
    """

    gain: float
    zeros: np.ndarray = field(default_factory=lambda: np.zeros(0))
    poles: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        gain = float(self.gain)
        if not math.isfinite(gain):
            raise ValueError(f"gain must be finite, got {self.gain}")
        object.__setattr__(self, "gain", gain)
        object.__setattr__(self, "zeros", _real_roots(self.zeros, "zeros"))
        object.__setattr__(self, "poles", _real_roots(self.poles, "poles"))

    @property
    def is_proper(self) -> bool:
        """True when deg(num) <= deg(den), i.e. a state-space realisation (A, B, C, D) exists."""
        return len(self.zeros) <= len(self.poles)

    def freq_response(self, w: ArrayLike) -> np.ndarray:
        """H(j w), evaluated factor by factor (never through the expanded polynomials).

        Negative w gives the complex conjugate, as for any real-coefficient system.
        """
        w_arr = np.asarray(w, dtype=float)
        s = 1j * w_arr[..., None]
        with np.errstate(divide="ignore", invalid="ignore"):
            h = self.gain * _ratio_product(s - self.zeros, s - self.poles)
        return np.asarray(h, dtype=complex).reshape(w_arr.shape)

    def tf(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) in descending powers of s with den monic: the form printed in eqs. 87-89.

        For display and comparison with published coefficients only; do not compute with it (see module doc).
        """
        num = self.gain * np.poly(self.zeros) if len(self.zeros) else np.array([self.gain])
        den = np.poly(self.poles) if len(self.poles) else np.array([1.0])
        return np.real(np.asarray(num, dtype=float)), np.real(np.asarray(den, dtype=float))

    def cascade_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D): continuous state space of the cascade of first-order sections.

        Section k (state x_k, input e_{k-1}, output e_k; e_{-1} = gain * u, y = e_{n-1}) is
        ``x_k' = p_k x_k + e_{k-1}`` and ``e_k = (p_k - z_k) x_k + e_{k-1}``, i.e. (s - z_k)/(s - p_k),
        pairing ``zeros[k]`` with ``poles[k]``; the poles left over (k >= len(zeros)) become ``e_k = x_k``,
        i.e. 1/(s - p_k). All entries are roots or root differences, so the realisation is as well conditioned
        as the roots themselves, and eig(A) = poles exactly (A is triangular with the poles on its diagonal).

        Shape of A: a biproper section passes its input straight through, so each state of a biproper section
        drives every later state: A is lower *triangular* with A[k, j] = p_j - z_j (j < k, both among the
        biproper sections), and lower *bidiagonal* only where sections are strictly proper (the trailing
        1/(s - p) ones). No first-order cascade of biproper sections has a bidiagonal A; the section equations
        are bidiagonal in descriptor form E x' = F x + G u, which is what this A = E^-1 F expands.

        Accuracy limit shared by every (A, B, C, D): where |H(jw)| << |D| the output C x + D u is a cancelling
        sum. s^0.9998 has D = wh^0.9998 ~ 1e3 but |H| ~ 1e-3 near w = wb, and C (jwI - A)^-1 B + D then
        carries ~3e-10 relative error there (tf2ss of the polynomials does no better); s^0.5 gives ~4e-13,
        and negative orders (|D| <= |H|) ~1e-15. Measured for N = 5, band (1e-3, 1e3), w in [1e-5, 1e5].

        Raises ValueError for an improper function (more zeros than poles), which has no (A, B, C, D).
        """
        if not self.is_proper:
            raise ValueError(
                f"cascade_ss needs a proper function (len(zeros) <= len(poles)); got {len(self.zeros)} zeros "
                f"and {len(self.poles)} poles. Add far poles (e.g. a derivative filter) first."
            )
        n, m = len(self.poles), len(self.zeros)
        c = np.ones(n)
        c[:m] = self.poles[:m] - self.zeros
        d = np.zeros(n)
        d[:m] = 1.0
        A = np.diag(self.poles.astype(float))
        B = np.zeros((n, 1))
        C = np.zeros((1, n))
        # Propagate "e_{k-1} as a combination of states and u" through the chain.
        e_states = np.zeros(n)  # coefficients of x_j in the current section input
        e_input = self.gain  # coefficient of u in the current section input
        for k in range(n):
            A[k, :k] = e_states[:k]
            B[k, 0] = e_input
            e_states = d[k] * e_states
            e_states[k] = c[k]
            e_input = d[k] * e_input
        C[0, :] = e_states
        D = np.array([[e_input]])
        return A, B, C, D

    def modal(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(d, residues, poles) with H(s) = d + sum_i residues[i] / (s - poles[i]).

        Residues are r_i = gain * prod(p_i - z) / prod_{j != i}(p_i - p_j), taken in product form (no
        polynomial division), so they are accurate even when the coefficients span many decades. Requires a
        proper function with distinct poles (a repeated pole has no simple partial fraction); ValueError
        otherwise.
        """
        if not self.is_proper:
            raise ValueError(
                f"modal form needs a proper function; got {len(self.zeros)} zeros and {len(self.poles)} poles"
            )
        p = self.poles
        n = len(p)
        if n > 1:
            sp = np.sort(p)
            gaps = np.diff(sp)
            scale = np.maximum(np.abs(sp[1:]), np.abs(sp[:-1]))
            if np.any(gaps <= 1e-12 * scale) or np.any(gaps == 0.0):
                raise ValueError("modal form needs distinct poles; this function has a repeated pole")
        residues = np.empty(n)
        for i in range(n):
            others = np.delete(p, i)
            residues[i] = self.gain * _ratio_product(p[i] - self.zeros, p[i] - others)
        d = self.gain if len(self.zeros) == n else 0.0
        return float(d), residues, p.copy()

    def __mul__(self, other: RationalApprox) -> RationalApprox:
        """Series connection. Exactly equal zero/pole pairs cancel (so s * s^-1 is exactly 1).

        Only bit-identical roots cancel: this is bookkeeping of exact integer-order factors, not a minimal
        realisation, so nearly-cancelling Oustaloup pairs are kept.
        """
        if not isinstance(other, RationalApprox):
            return NotImplemented
        zeros = list(self.zeros) + list(other.zeros)
        poles = list(self.poles) + list(other.poles)
        kept_zeros = []
        for z in zeros:
            if z in poles:
                poles.remove(z)
            else:
                kept_zeros.append(z)
        return RationalApprox(self.gain * other.gain, np.array(kept_zeros), np.array(poles))

    def inverse(self) -> RationalApprox:
        """1 / H(s): zeros and poles swap. An improper result (e.g. from a strictly proper H) is allowed."""
        if self.gain == 0.0:
            raise ValueError("cannot invert a rational function with zero gain")
        return RationalApprox(1.0 / self.gain, self.poles.copy(), self.zeros.copy())


def _check_band(band: tuple[float, float]) -> tuple[float, float]:
    try:
        wb, wh = (float(x) for x in band)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"band must be a pair (wb, wh) of numbers, got {band!r}") from exc
    if not (math.isfinite(wb) and math.isfinite(wh) and 0.0 < wb < wh):
        raise ValueError(f"band must satisfy 0 < wb < wh (rad/s), got wb={wb}, wh={wh}")
    return wb, wh


def _check_order(N: int) -> int:
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
        raise ValueError(f"N must be an integer >= 1 (2N+1 zero/pole pairs), got {N!r}")
    return int(N)


def oustaloup(alpha: float, N: int = 5, band: tuple[float, float] = (1e-3, 1e3)) -> RationalApprox:
    """Oustaloup's recursive approximation of s^alpha on band = (wb, wh), eqs. 11-14 of Dakua & Pati.

    Uses 2N + 1 zero/pole pairs, i = -N..N, as FOMCON's ``oustafod`` does (the paper's N = 5 gives 11 pairs,
    an 11th-order filter); note that Xue's ``ousta_fod`` uses N pairs for the same N, so "N" is not portable
    between toolboxes. Gain K = wh^alpha. The fit is good inside the band and degrades within about a decade
    of its edges; outside it the filter flattens to gains wb^alpha (w -> 0) and wh^alpha (w -> inf).

    Requires -1 <= alpha <= 1 (larger orders: use :func:`fractional_power`), N >= 1 and 0 < wb < wh.
    alpha == 0 returns exactly 1 (no zeros or poles), rather than 11 coincident zero/pole pairs.
    """
    alpha = float(alpha)
    if not (math.isfinite(alpha) and -1.0 <= alpha <= 1.0):
        raise ValueError(
            f"oustaloup needs -1 <= alpha <= 1, got alpha={alpha}; use fractional_power for others"
        )
    N = _check_order(N)
    wb, wh = _check_band(band)
    if alpha == 0.0:
        return RationalApprox(1.0, np.zeros(0), np.zeros(0))
    i = np.arange(-N, N + 1, dtype=float)
    ratio = wh / wb
    w_zero = wb * ratio ** ((i + N + 0.5 * (1.0 - alpha)) / (2 * N + 1))  # eq. 12
    w_pole = wb * ratio ** ((i + N + 0.5 * (1.0 + alpha)) / (2 * N + 1))  # eq. 13
    return RationalApprox(wh**alpha, -w_zero, -w_pole)  # eq. 14: K = wh^alpha


def fractional_power(gamma: float, N: int = 5, band: tuple[float, float] = (1e-3, 1e3)) -> RationalApprox:
    """s^gamma for any real gamma: the integer part exact, only the fractional part approximated.

    n = trunc(gamma) (toward zero) and f = gamma - n in (-1, 1); s^gamma = oustaloup(f) * s^n, with s^n as n
    roots at exactly 0.0 (zeros for n > 0, an n-fold integrator for n < 0). Integer gamma gives exactly s^n
    and gamma == 0 gives exactly 1. This is FOMCON's convention (exact integer part): it keeps a true
    integrator in 1/s^1.3, which matters for zero steady-state error, and spends the filter only on the
    fractional part. Oustaloup factors come first in ``zeros``/``poles``, so ``cascade_ss`` pairs them.
    """
    gamma = float(gamma)
    if not math.isfinite(gamma):
        raise ValueError(f"gamma must be finite, got {gamma}")
    N = _check_order(N)
    _check_band(band)
    n = math.trunc(gamma)
    f = gamma - n
    integer_part = RationalApprox(
        1.0, np.zeros(max(n, 0)), np.zeros(max(-n, 0))
    )  # s^n, exact: roots at s = 0
    if f == 0.0:
        return integer_part
    return oustaloup(f, N, band) * integer_part


def exact_power_response(gamma: float, w: ArrayLike) -> np.ndarray:
    """(j w)^gamma exactly (principal branch): |w|^gamma * exp(j * sign(w) * gamma * pi / 2).

    The reference the approximations are judged against; for w < 0 it is the conjugate of the w > 0 value.
    """
    w_arr = np.asarray(w, dtype=float)
    with np.errstate(divide="ignore"):
        mag = np.abs(w_arr) ** float(gamma)
    return mag * np.exp(1j * np.sign(w_arr) * float(gamma) * np.pi / 2.0)
