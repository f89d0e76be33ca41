"""Plug-in nonlinearities: one class each, holding its numba time-domain operator and its describing function.

The plug-in interface. A nonlinearity is ONE class, decorated with :func:`register_nonlinearity`::

    @register_nonlinearity
    @dataclass(frozen=True)
    class Coulomb(Nonlinearity):
        F: float                                   # config keys = the constructor's arguments
        type_name: ClassVar[str] = "coulomb"       # the config's ``type``
        param_names: ClassVar[tuple[str, ...]] = ("F",)       # packed as p0 (at most N_PARAMS = 4)
        param_rules: ClassVar[dict[str, str]] = {"F": "nonneg"}  # "real" | "nonneg" | "pos"

        @staticmethod
        @numba.njit(inline="always", cache=True)
        def operator(p0, p1, p2, p3, u, state):   # -> (output v, new state); all floats
            return p0 * np.sign(u), state

        def _df(self, X):                           # optional: analytic N(X); default: the numeric DF
            return 4 * self.F / (np.pi * X) + 0j

That is all: config parsing (:func:`nonlinearity_from_dict`, hence ``nonlinearity:`` in every config),
:meth:`~Nonlinearity.params`, :meth:`~Nonlinearity.initial_state` (0 unless overridden),
:meth:`~Nonlinearity.to_dict`, :meth:`~Nonlinearity.apply`, the numeric describing function and the
closed-loop kernels all follow from the class. ``code`` (the kernel's integer tag) is assigned by the
registry unless the class fixes one (the builtins do, 1..6); ``is_static = False`` marks an operator with
memory, and a class whose constructor is not its parameter list writes its own ``__init__`` (see
:class:`Saturation`).

Kernel dispatch. The compiled simulators call :func:`nl_step_scalar` ``(code, p0, p1, p2, p3, u, state)``,
an explicit, cached, inlined branch per *builtin* class that calls that class's operator. Its fall-through
returns NaN (the candidate is then flagged as diverged), never a silent identity; code 0 (:data:`NL_NONE`) is
the explicit "no nonlinearity" used to pad chains. Front ends call :func:`kernel_for` before a kernel: it
refuses unregistered codes with a clear error and, when a chain uses a plug-in, returns a variant of the
kernel compiled once per registry state with ``nl_step_scalar`` re-bound to :func:`make_dispatch`'s
generated dispatcher (builtins + plug-ins), cached on disk under a digest of the registered classes (a
process that finds it loads it in about a second instead of compiling). The Python-side
:meth:`Nonlinearity.apply` and :meth:`Nonlinearity.describing_function_numeric` run the same operator
through the same mechanism, so there is no second implementation of any operator.

Each builtin has an analytic (textbook) describing function :meth:`Nonlinearity.describing_function`,
vectorised over the amplitude ``X`` of the sinusoidal input ``X sin(theta)``, and every class has the numeric
Fourier fallback :meth:`Nonlinearity.describing_function_numeric` (first harmonic of the operator's output,
``N = (b1 + j a1) / X``).

Parameter packing (``prm`` is float64 of length :data:`N_PARAMS`; unused slots are 0):

==============  ======  ====================  ==================  =======
kind            code    prm[0]                prm[1]              state
==============  ======  ====================  ==================  =======
backlash        1       H (half-width)        k (slope)           play position z (before the slope)
saturation      2       lower                 upper               unused
dead_zone       3       width (half-width)    k (slope)           unused
relay           4       M (output level)      hysteresis h        last output (0 = not switched yet)
quantizer       5       step q                --                  unused
stribeck        6       Fc (Coulomb level)    Fs (static level)   unused; prm[2] vs, prm[3] b
==============  ======  ====================  ==================  =======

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
* Stribeck friction (Armstrong-Helouvry, Dupont & Canudas de Wit 1994, eq. 2.5; Olsson et al. 1998):
  ``v = sign(u) (Fc + (Fs - Fc) exp(-(u / vs)^2)) + b u``, the friction force of a sliding contact as a
  function of its velocity ``u``: the static level ``Fs`` at rest falls to the Coulomb level ``Fc`` over
  the Stribeck velocity ``vs``, plus viscous friction ``b u``. Static (memoryless) and odd; ``v = 0`` at
  ``u = 0`` exactly (the stick phase is the loop's business: a force-in, velocity-out loop chatters
  about zero by one sub-step, as the ideal relay does). With ``Fs = Fc`` and ``b = 0`` it is the ideal
  relay of level ``Fc`` except at ``u = 0``, where the relay holds its last output.
* Saturation: ``v = clip(u, lower, upper)``, slope 1. Only symmetric saturation (``lower == -upper``)
  has the analytic odd-symmetric DF; for asymmetric bounds :meth:`Saturation.describing_function`
  raises ``NotImplementedError`` and :meth:`describing_function_numeric` returns the first harmonic of
  the output, ignoring its bias (DC term).

References: Gelb & Vander Velde, *Multiple-Input Describing Functions and Nonlinear System Design*
(1968); Atherton, *Nonlinear Control Engineering* (1975); Slotine & Li, *Applied Nonlinear Control*
(1991), ch. 5; Dakua & Pati (2024) eqs. 17-19.
"""

from __future__ import annotations

import hashlib
import inspect
import marshal
import math
import types
from abc import ABC
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numba
import numpy as np
from numba.core.registry import CPUDispatcher

# the config validation and DF helpers (their own module; the private names kept)
from fopidlab.models.nl_validation import PREFIX as _PREFIX
from fopidlab.models.nl_validation import RULES
from fopidlab.models.nl_validation import amplitudes as _amplitudes
from fopidlab.models.nl_validation import asin_term as _asin_term
from fopidlab.models.nl_validation import pos as _pos
from fopidlab.models.nl_validation import real as _real

__all__ = [
    "NL_NONE",
    "NL_BACKLASH",
    "NL_SATURATION",
    "NL_DEAD_ZONE",
    "NL_RELAY",
    "NL_QUANTIZER",
    "N_PARAMS",
    "BUILTIN_CODES",
    "nl_step",
    "nl_step_scalar",
    "Nonlinearity",
    "Backlash",
    "Saturation",
    "DeadZone",
    "Relay",
    "Quantizer",
    "Stribeck",
    "NL_STRIBECK",
    "REGISTRY",
    "register_nonlinearity",
    "unregister_nonlinearity",
    "check_codes",
    "make_dispatch",
    "rebind_globals",
    "kernel_for",
    "nonlinearity_from_dict",
]

NL_NONE = 0
NL_BACKLASH, NL_SATURATION, NL_DEAD_ZONE, NL_RELAY, NL_QUANTIZER = 1, 2, 3, 4, 5
NL_STRIBECK = 6
N_PARAMS = 4
#: codes the registry hands out to plug-ins that do not fix their own (the builtins keep 1..15 free)
PLUGIN_CODE_START = 16

_NL_OPTIONS = {"inline": "always", "cache": True, "fastmath": False}

# --------------------------------------------------------------------------------------------------------
# the registry
# --------------------------------------------------------------------------------------------------------
REGISTRY: dict[str, type[Nonlinearity]] = {}
_BY_CODE: dict[int, type[Nonlinearity]] = {}


def register_nonlinearity(cls: type[Nonlinearity]) -> type[Nonlinearity]:
    """Class decorator: add ``cls`` to :data:`REGISTRY` (config ``type``) and to the kernels' codes.

    Checks the interface (``type_name``, at most :data:`N_PARAMS` ``param_names``, a numba ``operator``)
    and assigns ``cls.code`` from :data:`PLUGIN_CODE_START` on when the class does not fix one.
    """
    name = getattr(cls, "type_name", None)
    if not isinstance(name, str) or not name:
        raise TypeError(f"{cls.__name__}: a nonlinearity needs a type_name (its config 'type')")
    if name in REGISTRY and REGISTRY[name] is not cls:
        raise ValueError(f"nonlinearity type {name!r} is already registered by {REGISTRY[name].__name__}")
    names = tuple(cls.param_names)
    if len(names) > N_PARAMS:
        raise TypeError(f"{cls.__name__}: at most {N_PARAMS} param_names, got {names}")
    if not isinstance(inspect.getattr_static(cls, "operator", None), staticmethod) or not isinstance(
        cls.operator, CPUDispatcher
    ):
        raise TypeError(f"{cls.__name__}.operator must be a @staticmethod @numba.njit function")
    if "code" in cls.__dict__:
        code = int(cls.code)
        if code == NL_NONE or (code in _BY_CODE and _BY_CODE[code] is not cls):
            raise ValueError(f"{cls.__name__}: nonlinearity code {code} is reserved or taken")
    else:
        code = max(PLUGIN_CODE_START - 1, *_BY_CODE) + 1
        cls.code = code
    REGISTRY[name] = cls
    _BY_CODE[code] = cls
    return cls


def unregister_nonlinearity(cls: type[Nonlinearity]) -> None:
    """Remove a plug-in (tests register throw-away classes); builtins cannot be removed."""
    if cls.code in BUILTIN_CODES:
        raise ValueError(f"{cls.__name__} is a builtin nonlinearity")
    if REGISTRY.get(cls.type_name) is cls:
        del REGISTRY[cls.type_name]
        del _BY_CODE[cls.code]


def check_codes(codes: Iterable[int]) -> list[int]:
    """The codes as ints, after refusing any that no registered class (or :data:`NL_NONE`) owns."""
    out = [int(c) for c in np.asarray(list(codes), dtype=np.int64).ravel()]
    for c in out:
        if c != NL_NONE and c not in _BY_CODE:
            raise ValueError(
                f"nonlinearity code {c} is not registered (known: {sorted(_BY_CODE)}); decorate its class "
                "with @register_nonlinearity"
            )
    return out


# --------------------------------------------------------------------------------------------------------
# Python-side interface
# --------------------------------------------------------------------------------------------------------
class Nonlinearity(ABC):
    """One plug-in nonlinearity: its operator (a numba njit ``operator``) and its describing function.

    Subclasses are frozen dataclasses whose constructor arguments are the config keys; see the module
    docstring for what a class must define.
    """

    type_name: ClassVar[str]
    code: ClassVar[int]
    #: the parameters packed into p0..p3 of :attr:`operator`, in that order
    param_names: ClassVar[tuple[str, ...]] = ()
    #: validation rule of each parameter (a key of :data:`RULES`), applied by ``__post_init__``
    param_rules: ClassVar[dict[str, str]] = {}
    #: config key -> its one-line meaning, or (type, meaning): what ``fopidlab schema`` and the README print
    param_docs: ClassVar[dict[str, Any]] = {}
    #: ``op(p0, p1, p2, p3, u, state) -> (v, state)``, a ``@staticmethod @numba.njit`` function
    operator: ClassVar[Any]
    is_static: ClassVar[bool] = True  # memoryless (state unused)
    #: the analytic DF is costly per amplitude (e.g. a sum over the quantizer's steps): analyze tabulates it
    #: on its X grid first. A declared property, not a timing, so the cycles found do not depend on load.
    costly_describing_function: ClassVar[bool] = False

    def __post_init__(self) -> None:
        for name, rule in self.param_rules.items():
            object.__setattr__(self, name, RULES[rule](name, getattr(self, name)))

    def params(self) -> np.ndarray:
        """Packed float64 parameters of length :data:`N_PARAMS` for :attr:`operator` (unused slots 0)."""
        out = np.zeros(N_PARAMS)
        out[: len(self.param_names)] = [float(getattr(self, n)) for n in self.param_names]
        return out

    def initial_state(self) -> float:
        """Memory at rest (0 for every builtin: backlash at the centre, relay not yet switched)."""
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
        kernel = kernel_for(_apply_sequence, [self.code])
        out, s = kernel(self.code, self.params(), np.ascontiguousarray(arr.ravel()), s0)
        out = out.reshape(arr.shape)
        return (out, float(s)) if return_state else out

    def __call__(self, u, state: float | None = None):
        return self.apply(u, state)

    def _df(self, X: np.ndarray) -> np.ndarray:
        """Analytic DF on a float array of amplitudes > 0; without one, the numeric fallback."""
        return self.describing_function_numeric(X)

    def describing_function(self, X):
        """Describing function N(X) (complex), vectorised over amplitudes ``X > 0``: analytic where the
        class knows it, else :meth:`describing_function_numeric`.

        A scalar ``X`` gives a numpy complex scalar, an array gives a complex array of the same shape.
        """
        arr, scalar = _amplitudes(X)
        out = np.asarray(self._df(np.atleast_1d(arr)), dtype=np.complex128).reshape(arr.shape)
        return out[()] if scalar else out

    def describing_function_numeric(self, X, n_samples: int = 4096):
        """Numeric DF: first harmonic of the operator's response to ``X sin(theta)``.

        The operator starts from :meth:`initial_state`, runs one warm-up period so that any memory
        settles, then one period of ``n_samples`` points gives
        ``b1 = (1/pi) int v sin``, ``a1 = (1/pi) int v cos`` and ``N = (b1 + j a1) / X``. A DC bias of the
        output (asymmetric nonlinearities) is ignored. Discontinuous operators (relay, quantizer) carry
        an O(1/n_samples) quadrature error.
        """
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 8:
            raise ValueError(f"n_samples must be an integer >= 8, got {n_samples!r}")
        arr, scalar = _amplitudes(X)
        flat = np.ascontiguousarray(np.atleast_1d(arr).ravel())
        kernel = kernel_for(_df_first_harmonic, [self.code])
        out = kernel(self.code, self.params(), flat, int(n_samples), self.initial_state())
        out = out.reshape(arr.shape)
        return out[()] if scalar else out

    def to_dict(self) -> dict:
        """Inverse of :func:`nonlinearity_from_dict`."""
        d: dict[str, Any] = {"type": self.type_name}
        for f in fields(self):  # type: ignore[arg-type]
            if f.init:
                d[f.name] = getattr(self, f.name)
        return d


@register_nonlinearity
@dataclass(frozen=True)
class Backlash(Nonlinearity):
    """Backlash / gear play (play operator), Dakua & Pati (2024) sec. 2.5.

    ``H`` >= 0 is the half-width of the play, ``k`` > 0 the slope: the output follows ``k (u - H)`` while
    the input rises, ``k (u + H)`` while it falls, and holds in between.
    """

    H: float
    k: float = 1.0

    type_name: ClassVar[str] = "backlash"
    param_docs: ClassVar[dict[str, Any]] = {
        "H": "half-width of the play (>= 0)",
        "k": "slope (> 0)",
    }
    code: ClassVar[int] = NL_BACKLASH
    param_names: ClassVar[tuple[str, ...]] = ("H", "k")
    param_rules: ClassVar[dict[str, str]] = {"H": "nonneg", "k": "pos"}
    is_static: ClassVar[bool] = False

    @staticmethod
    @numba.njit(**_NL_OPTIONS)
    def operator(p0, p1, p2, p3, u, state):
        z = min(max(state, u - p0), u + p0)
        return p1 * z, z

    def _df(self, X):
        # eq. 17: N = (k/pi) [(pi/2 + b + 0.5 sin 2b) - j cos^2 b], b = asin(1 - 2H/X), N = 0 for X < H.
        # At X = H the formula is exactly 0 (b = -pi/2); the strict mask returns that 0 without round-off.
        out = np.zeros(X.shape, dtype=np.complex128)
        m = X > self.H
        b = np.arcsin(np.clip(1.0 - 2.0 * self.H / X[m], -1.0, 1.0))
        out[m] = (self.k / np.pi) * ((np.pi / 2 + b + 0.5 * np.sin(2 * b)) - 1j * np.cos(b) ** 2)
        return out


@register_nonlinearity
@dataclass(frozen=True, init=False)
class Saturation(Nonlinearity):
    """Saturation ``clip(u, lower, upper)`` (slope 1).

    Give either ``limit`` > 0 (symmetric, ``[-limit, limit]``) or both ``lower`` < ``upper``.
    """

    lower: float
    upper: float
    limit: float | None = field(default=None, compare=False)

    type_name: ClassVar[str] = "saturation"
    param_docs: ClassVar[dict[str, Any]] = {
        "lower": "lower output limit (with upper; or give limit)",
        "upper": "upper output limit (> lower)",
        "limit": "symmetric limit: clip to [-limit, limit] (> 0; instead of lower/upper)",
    }
    code: ClassVar[int] = NL_SATURATION
    param_names: ClassVar[tuple[str, ...]] = ("lower", "upper")

    @staticmethod
    @numba.njit(**_NL_OPTIONS)
    def operator(p0, p1, p2, p3, u, state):
        return min(max(u, p0), p1), state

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


@register_nonlinearity
@dataclass(frozen=True)
class DeadZone(Nonlinearity):
    """Dead zone of half-width ``width`` >= 0 and slope ``k`` > 0: ``k (u - clip(u, -width, width))``."""

    width: float
    k: float = 1.0

    type_name: ClassVar[str] = "dead_zone"
    param_docs: ClassVar[dict[str, Any]] = {
        "width": "half-width of the dead band (>= 0)",
        "k": "slope outside the band (> 0)",
    }
    code: ClassVar[int] = NL_DEAD_ZONE
    param_names: ClassVar[tuple[str, ...]] = ("width", "k")
    param_rules: ClassVar[dict[str, str]] = {"width": "nonneg", "k": "pos"}

    @staticmethod
    @numba.njit(**_NL_OPTIONS)
    def operator(p0, p1, p2, p3, u, state):
        return p1 * (u - min(max(u, -p0), p0)), state

    def _df(self, X):
        # Gelb & Vander Velde (1968): N = k (1 - f(d/X)) for X > d, 0 otherwise
        return (self.k * (1.0 - _asin_term(self.width / X))).astype(np.complex128)


@register_nonlinearity
@dataclass(frozen=True)
class Relay(Nonlinearity):
    """Relay with hysteresis: ``+M`` once ``u > h``, ``-M`` once ``u < -h``, else holds (state).

    The initial state 0 means "not switched yet" (output 0 until the first crossing, whose sign it then
    takes). ``hysteresis = 0`` gives the ideal relay (holding only at ``u == 0``).
    """

    M: float
    hysteresis: float = 0.0

    type_name: ClassVar[str] = "relay"
    param_docs: ClassVar[dict[str, Any]] = {
        "M": "output level: the relay outputs +M or -M",
        "hysteresis": "switching threshold h: +M once u > h, -M once u < -h (>= 0; 0 = ideal relay)",
    }
    code: ClassVar[int] = NL_RELAY
    param_names: ClassVar[tuple[str, ...]] = ("M", "hysteresis")
    param_rules: ClassVar[dict[str, str]] = {"M": "pos", "hysteresis": "nonneg"}
    is_static: ClassVar[bool] = False

    @staticmethod
    @numba.njit(**_NL_OPTIONS)
    def operator(p0, p1, p2, p3, u, state):
        v = p0 if u > p1 else (-p0 if u < -p1 else state)
        return v, v

    def _df(self, X):
        # Atherton (1975) / Slotine & Li (1991): N = (4M/(pi X)) (sqrt(1 - (h/X)^2) - j h/X) for X > h;
        # for X <= h the relay never switches, N := 0.
        h = self.hysteresis
        out = np.zeros(X.shape, dtype=np.complex128)
        m = X > h
        r = h / X[m]
        out[m] = (4.0 * self.M / (np.pi * X[m])) * (np.sqrt(1.0 - r * r) - 1j * r)
        return out


@register_nonlinearity
@dataclass(frozen=True)
class Quantizer(Nonlinearity):
    """Midtread quantizer ``q floor(u / q + 0.5)`` with step ``q`` > 0 (half steps round up)."""

    step: float

    type_name: ClassVar[str] = "quantizer"
    param_docs: ClassVar[dict[str, Any]] = {
        "step": "quantization step q (> 0; midtread, half steps round up)",
    }
    code: ClassVar[int] = NL_QUANTIZER
    costly_describing_function: ClassVar[bool] = True  # a sum over every step below X
    param_names: ClassVar[tuple[str, ...]] = ("step",)
    param_rules: ClassVar[dict[str, str]] = {"step": "pos"}

    @staticmethod
    @numba.njit(**_NL_OPTIONS)
    def operator(p0, p1, p2, p3, u, state):
        return p0 * np.floor(u / p0 + 0.5), state

    @property
    def is_odd_static(self) -> bool:
        return True  # odd up to the half-step tie points (measure zero)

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


@register_nonlinearity
@dataclass(frozen=True)
class Stribeck(Nonlinearity):
    """Stribeck friction ``sign(u) (Fc + (Fs - Fc) exp(-(u / vs)^2)) + b u`` of a velocity ``u``.

    A force that *falls* with speed from the static level ``Fs`` to the Coulomb level ``Fc`` (``Fs >= Fc``),
    plus viscous friction ``b`` (module docstring). Why a builtin: no serial chain of the monotone builtins
    (relay, dead zone, saturation, ...) decreases in |u|.
    """

    Fc: float
    Fs: float
    vs: float
    b: float = 0.0

    type_name: ClassVar[str] = "stribeck"
    param_docs: ClassVar[dict[str, Any]] = {
        "Fc": "Coulomb (sliding) friction level (>= 0)",
        "Fs": "static (breakaway) friction level at zero speed (>= Fc)",
        "vs": "Stribeck velocity: the speed over which the level falls from Fs to Fc (> 0)",
        "b": "viscous friction coefficient: adds b u (>= 0)",
    }
    code: ClassVar[int] = NL_STRIBECK
    param_names: ClassVar[tuple[str, ...]] = ("Fc", "Fs", "vs", "b")
    param_rules: ClassVar[dict[str, str]] = {"Fc": "nonneg", "Fs": "nonneg", "vs": "pos", "b": "nonneg"}

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.Fs < self.Fc:
            raise ValueError(f"{_PREFIX}.Fs must be >= Fc, got Fs={self.Fs!r}, Fc={self.Fc!r}")

    @staticmethod
    @numba.njit(**_NL_OPTIONS)
    def operator(p0, p1, p2, p3, u, state):
        # vs <= 0 (never from a config: rule "pos") is read as no Stribeck dip, without a division by zero
        r = u / p2 if p2 > 0.0 else 0.0
        rr = r * r
        # (past r^2 = 746 the dip is exp's exact 0: e^-746 < 2^-1075, half the least subnormal)
        dip = math.exp(-rr) if p2 > 0.0 and rr < 746.0 else 0.0
        return np.sign(u) * (p0 + (p1 - p0) * dip) + p3 * u, state

    def _df(self, X):
        # N = (4 / (pi X)) int_0^{pi/2} f(X sin t) sin t dt + b; the Stribeck term's integral
        # int_0^{pi/2} exp(-a^2 sin^2 t) sin t dt = int_0^1 exp(-a^2 (1 - c^2)) dc = D(a) / a (c = cos t,
        # D Dawson's integral, a = X / vs), so N = 4 Fc / (pi X) + 4 (Fs - Fc) D(a) / (pi X a) + b
        # (-> 4 Fs / (pi X) for X << vs, the relay of level Fs; -> the Coulomb relay + b for X >> vs)
        from scipy.special import dawsn

        a = X / self.vs
        return (
            4.0 * self.Fc / (np.pi * X) + 4.0 * (self.Fs - self.Fc) * dawsn(a) / (np.pi * X * a) + self.b
        ).astype(np.complex128)


#: the codes :func:`nl_step_scalar` dispatches explicitly (the classes registered with this module)
BUILTIN_CODES = frozenset(_BY_CODE)

# --------------------------------------------------------------------------------------------------------
# numba kernels: the builtin dispatcher, the generated one for plug-ins, and the Python side's loops
# --------------------------------------------------------------------------------------------------------
_backlash_op = Backlash.operator
_saturation_op = Saturation.operator
_dead_zone_op = DeadZone.operator
_relay_op = Relay.operator
_quantizer_op = Quantizer.operator
_stribeck_op = Stribeck.operator


@numba.njit(**_NL_OPTIONS)
def nl_step_scalar(
    code: int, p0: float, p1: float, p2: float, p3: float, u: float, state: float
) -> tuple[float, float]:
    """One sample of the builtin nonlinearity ``code`` with its packed parameters ``p0 .. p3``.

    Input ``u`` and memory ``state`` (one float; returned unchanged by the memoryless kinds) ->
    ``(output v, new state)``. Each branch calls its class's ``operator`` (inlined); the parameters arrive
    as scalars so that the simulator's per-candidate loop vectorizes. :data:`NL_NONE` passes ``u`` through;
    any other code is not a builtin and gives NaN (a plug-in's code reaches a kernel only through
    :func:`kernel_for`, which re-binds this name to the generated dispatcher).
    """
    if code == NL_BACKLASH:
        return _backlash_op(p0, p1, p2, p3, u, state)
    elif code == NL_SATURATION:
        return _saturation_op(p0, p1, p2, p3, u, state)
    elif code == NL_DEAD_ZONE:
        return _dead_zone_op(p0, p1, p2, p3, u, state)
    elif code == NL_RELAY:
        return _relay_op(p0, p1, p2, p3, u, state)
    elif code == NL_QUANTIZER:
        return _quantizer_op(p0, p1, p2, p3, u, state)
    elif code == NL_STRIBECK:
        return _stribeck_op(p0, p1, p2, p3, u, state)
    elif code == NL_NONE:
        return u, state
    return np.nan, state


@numba.njit(**_NL_OPTIONS)
def nl_step(code: int, prm: np.ndarray, u: float, state: float) -> tuple[float, float]:
    """:func:`nl_step_scalar` with the packed parameter array ``prm`` (length :data:`N_PARAMS`)."""
    return nl_step_scalar(code, prm[0], prm[1], prm[2], prm[3], u, state)


def make_dispatch(classes: Iterable[type[Nonlinearity]]) -> CPUDispatcher:
    """An njit ``(code, p0, p1, p2, p3, u, state) -> (v, state)`` over the builtins plus ``classes``.

    Generated source (one ``if code == c`` branch per class, calling its operator; NaN fall-through, like
    :func:`nl_step_scalar`), compiled per process: a generated function has no file for numba's cache.
    """
    by_code = {c: _BY_CODE[c] for c in sorted(BUILTIN_CODES)}
    for cls in classes:
        by_code[int(cls.code)] = cls
    lines = [
        "def dispatch(code, p0, p1, p2, p3, u, state):",
        f"    if code == {NL_NONE}:",
        "        return u, state",
    ]
    namespace: dict[str, Any] = {"nan": np.nan}
    for code, cls in by_code.items():
        namespace[f"op_{code}"] = cls.operator
        lines += [f"    elif code == {code}:", f"        return op_{code}(p0, p1, p2, p3, u, state)"]
    lines.append("    return nan, state")
    exec(compile("\n".join(lines), f"<nonlinearity dispatch {sorted(by_code)}>", "exec"), namespace)
    return numba.njit(inline="always", fastmath=False)(namespace["dispatch"])


def rebind_globals(
    kernel: CPUDispatcher, names: dict[str, Any], cache_tag: str | None = None
) -> CPUDispatcher:
    """A fresh njit of ``kernel``'s Python function with some of its globals replaced.

    Numba resolves a global call at compile time, so this is how a compiled kernel is pointed at another
    dispatcher without a second copy of its source. Numba's disk cache is keyed by the function's file,
    qualified name and bytecode, not by its globals: a variant is cached only under a ``cache_tag`` that
    identifies what its globals hold (appended to its qualified name), else it is compiled per process.
    """
    py = kernel.py_func
    fn = types.FunctionType(
        py.__code__, {**py.__globals__, **names}, py.__name__, py.__defaults__, py.__closure__
    )
    fn.__qualname__ = py.__qualname__ if cache_tag is None else f"{py.__qualname__}__{cache_tag}"
    fn.__module__ = py.__module__
    options = {k: v for k, v in kernel.targetoptions.items() if k != "nopython"}  # njit implies it
    return numba.njit(cache=cache_tag is not None, **options)(fn)


def _registry_digest() -> str:
    """A digest of the dispatch generator and of every registered class's code and operator bytecode: the
    cache tag of the variants compiled against :func:`registry_dispatch` (a changed or another plug-in gets
    another cache entry). As in numba's own cache, functions an operator calls and globals it reads are not
    part of it."""
    h = hashlib.sha256(marshal.dumps(make_dispatch.__code__))
    for code, cls in sorted(_BY_CODE.items()):
        h.update(f"{code}:{cls.__module__}.{cls.__qualname__}:".encode())
        h.update(marshal.dumps(cls.operator.py_func.__code__))
    return h.hexdigest()[:16]


_DISPATCH: dict[frozenset, CPUDispatcher] = {}
_VARIANTS: dict[tuple[int, frozenset], CPUDispatcher] = {}


def _registry_key() -> frozenset:
    """What a compiled dispatcher depends on: the registered (code, class) pairs. Re-registering the same
    classes (a test's fixture) finds the variants compiled before."""
    return frozenset(_BY_CODE.items())


def registry_dispatch() -> CPUDispatcher:
    """:func:`make_dispatch` of every registered class, compiled once per registry state."""
    key = _registry_key()
    if key not in _DISPATCH:
        _DISPATCH[key] = make_dispatch(_BY_CODE.values())
    return _DISPATCH[key]


def kernel_for(
    kernel: CPUDispatcher,
    codes: Iterable[int],
    extra: Callable[[CPUDispatcher], dict[str, Any]] | None = None,
) -> CPUDispatcher:
    """The kernel to run for a chain of nonlinearity ``codes``: ``kernel`` itself (cached, builtin dispatch)
    when every code is a builtin, else its variant with ``nl_step_scalar`` re-bound to
    :func:`registry_dispatch` (plus the globals ``extra(dispatch)`` returns, for helper functions that call
    ``nl_step_scalar`` themselves), compiled once per registry state. Unregistered codes raise
    ``ValueError`` before any kernel runs.
    """
    used = set(check_codes(codes))
    if used <= BUILTIN_CODES | {NL_NONE}:
        return kernel
    key = (id(kernel), _registry_key())
    if key not in _VARIANTS:
        disp = registry_dispatch()
        names = {"nl_step_scalar": disp, **(extra(disp) if extra else {})}
        _VARIANTS[key] = rebind_globals(kernel, names, cache_tag=f"nl{_registry_digest()}")
    return _VARIANTS[key]


@numba.njit(cache=True, fastmath=False)
def _apply_sequence(code, prm, u, state):
    out = np.empty(u.shape[0])
    s = state
    p0, p1, p2, p3 = prm[0], prm[1], prm[2], prm[3]
    for i in range(u.shape[0]):
        v, s = nl_step_scalar(code, p0, p1, p2, p3, u[i], s)
        out[i] = v
    return out, s


@numba.njit(cache=True, fastmath=False)
def _df_first_harmonic(code, prm, amplitudes, n_samples, state0):
    """First harmonic of the operator's response to X sin(theta), for every X.

    One warm-up period (memory settles onto the periodic orbit) then one period of n_samples points
    theta_j = 2 pi j / n (rectangle rule, exact for trigonometric polynomials of degree < n - 1).
    """
    nx = amplitudes.shape[0]
    out = np.empty(nx, dtype=np.complex128)
    dtheta = 2.0 * np.pi / n_samples
    sin_t = np.empty(n_samples)
    cos_t = np.empty(n_samples)
    p0, p1, p2, p3 = prm[0], prm[1], prm[2], prm[3]
    for j in range(n_samples):
        sin_t[j] = np.sin(j * dtheta)
        cos_t[j] = np.cos(j * dtheta)
    for i in range(nx):
        x = amplitudes[i]
        s = state0
        for j in range(n_samples):  # warm-up period
            _, s = nl_step_scalar(code, p0, p1, p2, p3, x * sin_t[j], s)
        b1 = 0.0
        a1 = 0.0
        for j in range(n_samples):
            v, s = nl_step_scalar(code, p0, p1, p2, p3, x * sin_t[j], s)
            b1 += v * sin_t[j]
            a1 += v * cos_t[j]
        b1 *= 2.0 / n_samples
        a1 *= 2.0 / n_samples
        out[i] = complex(b1, a1) / x
    return out


# --------------------------------------------------------------------------------------------------------
# config
# --------------------------------------------------------------------------------------------------------
def _config_keys(cls: type[Nonlinearity]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(allowed, required) config keys of a class: its constructor's arguments, required = no default."""
    sig = inspect.signature(cls.__init__)
    ps = [p for name, p in sig.parameters.items() if name != "self"]
    allowed = tuple(p.name for p in ps)
    required = tuple(p.name for p in ps if p.default is inspect.Parameter.empty)
    return allowed, required


def nonlinearity_from_dict(d: dict) -> Nonlinearity:
    """Build a registered nonlinearity from ``{"type": "backlash", "H": 0.05, "k": 1}``-style mappings.

    The keys are the class's constructor arguments. Unknown type, unknown key, missing key or wrongly typed
    value -> ``ValueError`` naming the field.
    """
    if not isinstance(d, dict):
        raise ValueError(f"{_PREFIX} must be a mapping with a 'type' key, got {d!r}")
    if "type" not in d:
        raise ValueError(f"{_PREFIX}.type is required (one of {sorted(REGISTRY)})")
    t = d["type"]
    if not isinstance(t, str) or t not in REGISTRY:
        raise ValueError(f"{_PREFIX}.type must be one of {sorted(REGISTRY)}, got {t!r}")
    allowed, required = _config_keys(REGISTRY[t])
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
