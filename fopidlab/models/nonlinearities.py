"""Plug-in nonlinearities: a numba time-domain operator plus a describing function for each.

Every nonlinearity has

* one time-domain operator, whose single source of truth is the numba scalar step function
  :func:`nl_step` (``code``, packed parameters ``prm``, input ``u``, memory ``state``) -> ``(v, state)``.
  The closed-loop population kernels call it directly (it is ``inline="always"``); the Python classes
  below call it through a numba loop (:meth:`Nonlinearity.apply`), so there is no second implementation;
* an analytic (textbook) describing function :meth:`Nonlinearity.describing_function`, vectorised over
  the amplitude ``X`` of the sinusoidal input ``X sin(theta)``;
* a numeric Fourier fallback :meth:`Nonlinearity.describing_function_numeric` that runs the operator
  itself and extracts the first harmonic, ``N = (b1 + j a1) / X``.

Parameter packing (``prm`` is float64 of length :data:`N_PARAMS`; unused slots are 0):

==============  ======  ====================  ==================  =======
kind            code    prm[0]                prm[1]              state
==============  ======  ====================  ==================  =======
backlash        1       H (half-width)        k (slope)           play position z (before the slope)
saturation      2       lower                 upper               unused
dead_zone       3       width (half-width)    k (slope)           unused
relay           4       M (output level)      hysteresis h        last output (0 = not switched yet)
quantizer       5       step q                --                  unused
==============  ======  ====================  ==================  =======

Code 0 (:data:`NL_NONE`) and any other unknown code pass the input through unchanged.

Conventions (they matter when comparing with other tools):

* Backlash (Dakua & Pati 2024, sec. 2.5, eq. 17): ``H`` is the HALF-width of the play; output
  ``k z`` with ``z <- min(max(z, u - H), u + H)``. python-control's ``friction_backlash_nonlinearity(b)``
  uses the TOTAL width, ``b = 2 H`` (and ``k = 1``). Initial state ``z = 0``.
* Relay with hysteresis: switches to ``+M`` when ``u > h`` and to ``-M`` when ``u < -h`` (strict), else
  holds. The initial state 0 means "not switched yet": the output is 0 until the input first leaves
  ``[-h, h]``, then takes the sign of that first crossing. (python-control's
  ``relay_hysteresis_nonlinearity(b, c)`` starts on the lower branch ``-b``; ``b = M``, ``c = h``.)
  For ``X <= h`` a sinusoid never switches the relay, so the (first-harmonic) DF is defined as 0
  (python-control returns NaN for ``A < c`` and the limit value ``-4 j b / (pi c)`` at ``A == c``).
* Quantizer: midtread, ``v = q floor(u / q + 0.5)`` (half steps round up, towards +inf). The thresholds
  are at ``(i - 1/2) q``; at exact half steps this differs from ``np.round`` (half to even), a set of
  measure zero that does not change the DF.
* Saturation: ``v = clip(u, lower, upper)``, slope 1. Only symmetric saturation (``lower == -upper``)
  has the analytic odd-symmetric DF; for asymmetric bounds :meth:`Saturation.describing_function`
  raises ``NotImplementedError`` and :meth:`describing_function_numeric` returns the first harmonic of
  the output, ignoring its bias (DC term).

References: Gelb & Vander Velde, *Multiple-Input Describing Functions and Nonlinear System Design*
(1968); Atherton, *Nonlinear Control Engineering* (1975); Slotine & Li, *Applied Nonlinear Control*
(1991), ch. 5; Dakua & Pati (2024) eqs. 17-19.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numba
import numpy as np

__all__ = [
    "NL_NONE",
    "NL_BACKLASH",
    "NL_SATURATION",
    "NL_DEAD_ZONE",
    "NL_RELAY",
    "NL_QUANTIZER",
    "N_PARAMS",
    "nl_step",
    "Nonlinearity",
    "Backlash",
    "Saturation",
    "DeadZone",
    "Relay",
    "Quantizer",
    "REGISTRY",
    "nonlinearity_from_dict",
]

NL_NONE = 0
NL_BACKLASH, NL_SATURATION, NL_DEAD_ZONE, NL_RELAY, NL_QUANTIZER = 1, 2, 3, 4, 5
N_PARAMS = 4


# --------------------------------------------------------------------------------------------------------
# numba kernels: the single source of truth of every time-domain operator
# --------------------------------------------------------------------------------------------------------
@numba.njit(inline="always", cache=True, fastmath=False)
def nl_step_scalar(code: int, p0: float, p1: float, u: float, state: float) -> tuple[float, float]:
    """One sample of the nonlinearity ``code`` with its first two packed parameters ``p0``, ``p1``.

    Input ``u`` and memory ``state`` (one float; returned unchanged by the memoryless kinds) ->
    ``(output v, new state)``. The selected branch is branchless (min/max/select) where cheap, and the
    parameters arrive as scalars so that the simulator's per-candidate loop vectorizes.
    Unknown codes (including :data:`NL_NONE`) pass ``u`` through.
    """
    if code == NL_BACKLASH:
        z = min(max(state, u - p0), u + p0)
        return p1 * z, z
    elif code == NL_SATURATION:
        return min(max(u, p0), p1), state
    elif code == NL_DEAD_ZONE:
        return p1 * (u - min(max(u, -p0), p0)), state
    elif code == NL_RELAY:
        v = p0 if u > p1 else (-p0 if u < -p1 else state)
        return v, v
    elif code == NL_QUANTIZER:
        return p0 * np.floor(u / p0 + 0.5), state
    return u, state


@numba.njit(inline="always", cache=True, fastmath=False)
def nl_step(code: int, prm: np.ndarray, u: float, state: float) -> tuple[float, float]:
    """:func:`nl_step_scalar` with the packed parameter array ``prm`` (length :data:`N_PARAMS`)."""
    return nl_step_scalar(code, prm[0], prm[1], u, state)


@numba.njit(cache=True, fastmath=False)
def _apply_kernel(code, prm, u, state):
    out = np.empty(u.shape[0])
    s = state
    for i in range(u.shape[0]):
        v, s = nl_step(code, prm, u[i], s)
        out[i] = v
    return out, s


@numba.njit(cache=True, fastmath=False)
def _df_numeric_kernel(code, prm, amplitudes, n_samples, state0):
    """First harmonic of the operator's response to X sin(theta), for every X.

    One warm-up period (memory settles onto the periodic orbit) then one period of n_samples points
    theta_j = 2 pi j / n (rectangle rule, exact for trigonometric polynomials of degree < n - 1).
    """
    nx = amplitudes.shape[0]
    out = np.empty(nx, dtype=np.complex128)
    dtheta = 2.0 * np.pi / n_samples
    sin_t = np.empty(n_samples)
    cos_t = np.empty(n_samples)
    for j in range(n_samples):
        sin_t[j] = np.sin(j * dtheta)
        cos_t[j] = np.cos(j * dtheta)
    for i in range(nx):
        x = amplitudes[i]
        s = state0
        for j in range(n_samples):  # warm-up period
            _, s = nl_step(code, prm, x * sin_t[j], s)
        b1 = 0.0
        a1 = 0.0
        for j in range(n_samples):
            v, s = nl_step(code, prm, x * sin_t[j], s)
            b1 += v * sin_t[j]
            a1 += v * cos_t[j]
        b1 *= 2.0 / n_samples
        a1 *= 2.0 / n_samples
        out[i] = complex(b1, a1) / x
    return out


# --------------------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------------------
_PREFIX = "nonlinearity"


def _real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{_PREFIX}.{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{_PREFIX}.{name} must be finite, got {value!r}")
    return v


def _nonneg(name: str, value: Any) -> float:
    v = _real(name, value)
    if v < 0:
        raise ValueError(f"{_PREFIX}.{name} must be >= 0, got {value!r}")
    return v


def _pos(name: str, value: Any) -> float:
    v = _real(name, value)
    if v <= 0:
        raise ValueError(f"{_PREFIX}.{name} must be > 0, got {value!r}")
    return v


def _amplitudes(X) -> tuple[np.ndarray, bool]:
    arr = np.asarray(X, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"describing function amplitudes X must be finite and > 0, got {X!r}")
    return arr, arr.ndim == 0


def _asin_term(r: np.ndarray) -> np.ndarray:
    """f(r) = (2/pi) (asin r + r sqrt(1 - r^2)) for 0 <= r <= 1 (Gelb & Vander Velde 1968)."""
    r = np.clip(r, 0.0, 1.0)
    return (2.0 / np.pi) * (np.arcsin(r) + r * np.sqrt(1.0 - r * r))


# --------------------------------------------------------------------------------------------------------
# Python-side interface
# --------------------------------------------------------------------------------------------------------
class Nonlinearity(ABC):
    """One plug-in nonlinearity: time-domain operator (via :func:`nl_step`) and describing function."""

    type_name: ClassVar[str]
    code: ClassVar[int]
    is_static: ClassVar[bool] = True  # memoryless (state unused)

    @abstractmethod
    def params(self) -> np.ndarray:
        """Packed float64 parameters of length :data:`N_PARAMS` for :func:`nl_step`."""

    def initial_state(self) -> float:
        """Memory at rest (0 for every kind: backlash at the centre, relay not yet switched)."""
        return 0.0

    @property
    def is_odd_static(self) -> bool:
        """Memoryless and odd (then the DF is real and depends on |X| only)."""
        return self.is_static

    def apply(self, u, state: float | None = None, *, return_state: bool = False):
        """Run the operator over the sequence ``u`` (1-D), starting from ``state`` (default at rest).

        Returns the output array (same shape as ``u``), or ``(output, final_state)`` if ``return_state``.
        """
        arr = np.asarray(u, dtype=np.float64)
        s0 = self.initial_state() if state is None else float(state)
        out, s = _apply_kernel(self.code, self.params(), np.ascontiguousarray(arr.ravel()), s0)
        out = out.reshape(arr.shape)
        return (out, float(s)) if return_state else out

    def __call__(self, u, state: float | None = None):
        return self.apply(u, state)

    @abstractmethod
    def _df(self, X: np.ndarray) -> np.ndarray:
        """Analytic DF on a float array of amplitudes > 0."""

    def describing_function(self, X):
        """Analytic describing function N(X) (complex), vectorised over amplitudes ``X > 0``.

        A scalar ``X`` gives a numpy complex scalar, an array gives a complex array of the same shape.
        """
        arr, scalar = _amplitudes(X)
        out = np.asarray(self._df(np.atleast_1d(arr)), dtype=np.complex128).reshape(arr.shape)
        return out[()] if scalar else out

    def describing_function_numeric(self, X, n_samples: int = 4096):
        """Numeric DF: first harmonic of the operator's response to ``X sin(theta)``.

        The operator (i.e. :func:`nl_step`) starts from :meth:`initial_state`, runs one warm-up period so
        that any memory settles, then one period of ``n_samples`` points gives
        ``b1 = (1/pi) int v sin``, ``a1 = (1/pi) int v cos`` and ``N = (b1 + j a1) / X``. A DC bias of the
        output (asymmetric nonlinearities) is ignored. Discontinuous operators (relay, quantizer) carry
        an O(1/n_samples) quadrature error.
        """
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 8:
            raise ValueError(f"n_samples must be an integer >= 8, got {n_samples!r}")
        arr, scalar = _amplitudes(X)
        flat = np.ascontiguousarray(np.atleast_1d(arr).ravel())
        out = _df_numeric_kernel(self.code, self.params(), flat, int(n_samples), self.initial_state())
        out = out.reshape(arr.shape)
        return out[()] if scalar else out

    def to_dict(self) -> dict:
        """Inverse of :func:`nonlinearity_from_dict`."""
        d: dict[str, Any] = {"type": self.type_name}
        for f in fields(self):  # type: ignore[arg-type]
            if f.init:
                d[f.name] = getattr(self, f.name)
        return d


@dataclass(frozen=True)
class Backlash(Nonlinearity):
    """Backlash / gear play (play operator), Dakua & Pati (2024) sec. 2.5.

    ``H`` >= 0 is the half-width of the play, ``k`` > 0 the slope: the output follows ``k (u - H)`` while
    the input rises, ``k (u + H)`` while it falls, and holds in between.
    """

    H: float
    k: float = 1.0

    type_name: ClassVar[str] = "backlash"
    code: ClassVar[int] = NL_BACKLASH
    is_static: ClassVar[bool] = False

    def __post_init__(self):
        object.__setattr__(self, "H", _nonneg("H", self.H))
        object.__setattr__(self, "k", _pos("k", self.k))

    def params(self) -> np.ndarray:
        return np.array([self.H, self.k, 0.0, 0.0])

    def _df(self, X):
        # eq. 17: N = (k/pi) [(pi/2 + b + 0.5 sin 2b) - j cos^2 b], b = asin(1 - 2H/X), N = 0 for X < H.
        # At X = H the formula is exactly 0 (b = -pi/2); the strict mask returns that 0 without round-off.
        out = np.zeros(X.shape, dtype=np.complex128)
        m = X > self.H
        b = np.arcsin(np.clip(1.0 - 2.0 * self.H / X[m], -1.0, 1.0))
        out[m] = (self.k / np.pi) * ((np.pi / 2 + b + 0.5 * np.sin(2 * b)) - 1j * np.cos(b) ** 2)
        return out


@dataclass(frozen=True, init=False)
class Saturation(Nonlinearity):
    """Saturation ``clip(u, lower, upper)`` (slope 1).

    Give either ``limit`` > 0 (symmetric, ``[-limit, limit]``) or both ``lower`` < ``upper``.
    """

    lower: float
    upper: float
    limit: float | None = field(default=None, compare=False)

    type_name: ClassVar[str] = "saturation"
    code: ClassVar[int] = NL_SATURATION

    def __init__(self, lower: float | None = None, upper: float | None = None, limit: float | None = None):
        if limit is not None:
            if lower is not None or upper is not None:
                raise ValueError(f"{_PREFIX}.limit cannot be combined with lower/upper")
            a = _pos("limit", limit)
            lo, hi = -a, a
        else:
            if lower is None:
                raise ValueError(f"{_PREFIX}.lower is required (or give a symmetric limit)")
            if upper is None:
                raise ValueError(f"{_PREFIX}.upper is required (or give a symmetric limit)")
            lo, hi = _real("lower", lower), _real("upper", upper)
            if not lo < hi:
                raise ValueError(f"{_PREFIX}.upper must be > lower, got lower={lower!r}, upper={upper!r}")
            a = None
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        object.__setattr__(self, "limit", a)

    @property
    def is_symmetric(self) -> bool:
        return self.lower == -self.upper

    @property
    def is_odd_static(self) -> bool:
        return self.is_symmetric

    def params(self) -> np.ndarray:
        return np.array([self.lower, self.upper, 0.0, 0.0])

    def _df(self, X):
        if not self.is_symmetric:
            raise NotImplementedError(
                "asymmetric saturation has no odd-symmetric analytic describing function; use "
                "describing_function_numeric() (first harmonic, bias ignored)"
            )
        # Gelb & Vander Velde (1968): N = f(a/X) for X > a, 1 otherwise
        return _asin_term(self.upper / X).astype(np.complex128)

    def to_dict(self) -> dict:
        if self.limit is not None:
            return {"type": self.type_name, "limit": self.limit}
        return {"type": self.type_name, "lower": self.lower, "upper": self.upper}


@dataclass(frozen=True)
class DeadZone(Nonlinearity):
    """Dead zone of half-width ``width`` >= 0 and slope ``k`` > 0: ``k (u - clip(u, -width, width))``."""

    width: float
    k: float = 1.0

    type_name: ClassVar[str] = "dead_zone"
    code: ClassVar[int] = NL_DEAD_ZONE

    def __post_init__(self):
        object.__setattr__(self, "width", _nonneg("width", self.width))
        object.__setattr__(self, "k", _pos("k", self.k))

    def params(self) -> np.ndarray:
        return np.array([self.width, self.k, 0.0, 0.0])

    def _df(self, X):
        # Gelb & Vander Velde (1968): N = k (1 - f(d/X)) for X > d, 0 otherwise
        return (self.k * (1.0 - _asin_term(self.width / X))).astype(np.complex128)


@dataclass(frozen=True)
class Relay(Nonlinearity):
    """Relay with hysteresis: ``+M`` once ``u > h``, ``-M`` once ``u < -h``, else holds (state).

    The initial state 0 means "not switched yet" (output 0 until the first crossing, whose sign it then
    takes). ``hysteresis = 0`` gives the ideal relay (holding only at ``u == 0``).
    """

    M: float
    hysteresis: float = 0.0

    type_name: ClassVar[str] = "relay"
    code: ClassVar[int] = NL_RELAY
    is_static: ClassVar[bool] = False

    def __post_init__(self):
        object.__setattr__(self, "M", _pos("M", self.M))
        object.__setattr__(self, "hysteresis", _nonneg("hysteresis", self.hysteresis))

    def params(self) -> np.ndarray:
        return np.array([self.M, self.hysteresis, 0.0, 0.0])

    def _df(self, X):
        # Atherton (1975) / Slotine & Li (1991): N = (4M/(pi X)) (sqrt(1 - (h/X)^2) - j h/X) for X > h;
        # for X <= h the relay never switches, N := 0.
        h = self.hysteresis
        out = np.zeros(X.shape, dtype=np.complex128)
        m = X > h
        r = h / X[m]
        out[m] = (4.0 * self.M / (np.pi * X[m])) * (np.sqrt(1.0 - r * r) - 1j * r)
        return out


@dataclass(frozen=True)
class Quantizer(Nonlinearity):
    """Midtread quantizer ``q floor(u / q + 0.5)`` with step ``q`` > 0 (half steps round up)."""

    step: float

    type_name: ClassVar[str] = "quantizer"
    code: ClassVar[int] = NL_QUANTIZER

    def __post_init__(self):
        object.__setattr__(self, "step", _pos("step", self.step))

    @property
    def is_odd_static(self) -> bool:
        return True  # odd up to the half-step tie points (measure zero)

    def params(self) -> np.ndarray:
        return np.array([self.step, 0.0, 0.0, 0.0])

    def _df(self, X):
        # Sum of ideal relays with dead zone (Gelb & Vander Velde 1968): thresholds d_i = (2i-1) q/2 < X,
        # N = (4q/(pi X)) sum_i sqrt(1 - (d_i/X)^2); a threshold equal to X contributes 0.
        q = self.step
        out = np.empty(X.shape, dtype=np.complex128)
        for idx, x in enumerate(X):
            n = int(np.floor(x / q + 0.5))
            if n == 0:
                out[idx] = 0.0
                continue
            d = (2.0 * np.arange(1, n + 1) - 1.0) * (q / 2.0)
            r = np.minimum(d / x, 1.0)
            out[idx] = (4.0 * q / (np.pi * x)) * np.sum(np.sqrt(1.0 - r * r))
        return out


REGISTRY: dict[str, type[Nonlinearity]] = {
    "backlash": Backlash,
    "saturation": Saturation,
    "dead_zone": DeadZone,
    "relay": Relay,
    "quantizer": Quantizer,
}

# keys accepted by nonlinearity_from_dict, and which are required (saturation is checked by its __init__)
_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "backlash": (("H", "k"), ("H",)),
    "saturation": (("lower", "upper", "limit"), ()),
    "dead_zone": (("width", "k"), ("width",)),
    "relay": (("M", "hysteresis"), ("M",)),
    "quantizer": (("step",), ("step",)),
}


def nonlinearity_from_dict(d: dict) -> Nonlinearity:
    """Build a nonlinearity from ``{"type": "backlash", "H": 0.05, "k": 1}``-style mappings.

    Unknown type, unknown key, missing key or wrongly typed value -> ``ValueError`` naming the field.
    """
    if not isinstance(d, dict):
        raise ValueError(f"{_PREFIX} must be a mapping with a 'type' key, got {d!r}")
    if "type" not in d:
        raise ValueError(f"{_PREFIX}.type is required (one of {sorted(REGISTRY)})")
    t = d["type"]
    if not isinstance(t, str) or t not in REGISTRY:
        raise ValueError(f"{_PREFIX}.type must be one of {sorted(REGISTRY)}, got {t!r}")
    allowed, required = _KEYS[t]
    kwargs = {k: v for k, v in d.items() if k != "type"}
    for key in kwargs:
        if key not in allowed:
            raise ValueError(f"{_PREFIX}.{key}: unknown key for type {t!r} (allowed: {', '.join(allowed)})")
    for key in required:
        if key not in kwargs:
            raise ValueError(f"{_PREFIX}.{key} is required for type {t!r}")
    for key, value in kwargs.items():
        if value is not None:
            _real(key, value)
    return REGISTRY[t](**kwargs)
