"""Plants: the linear part of the loop, with an input dead time.

Every plant reduces to a delay-free continuous state space (A, B, C, D) plus a delay ``L`` in seconds,
which is
what the batched simulator discretizes exactly; the frequency response keeps the delay exact,
``G(jw) = G0(jw) exp(-jwL)``, with no Pade approximation (the describing-function and loop-shaping analyses
depend on that).

Adding a plant kind touches this file only: subclass :class:`Plant`, implement :meth:`transfer_function`,
register it in :data:`REGISTRY`.
"""

from __future__ import annotations

import functools
import itertools
import math
import operator
import struct
import warnings
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.models.discretization import discrete_to_continuous_zoh


def _as_float_list(value: Any, name: str) -> list[float]:
    if not isinstance(value, (list, tuple)) or not value:
        raise ConfigError(f"{name} must be a non-empty list of numbers")
    out = []
    for i, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            raise ConfigError(f"{name}[{i}] must be a number, got {item!r}")
        # math.isfinite for floats (numpy's scalar call costs ~1 us: the diagnosis builds ~10^4 plants per
        # case); ints keep numpy's check (the same verdict, the same error for one too large for a float)
        if not (math.isfinite(item) if isinstance(item, float) else np.isfinite(item)):
            raise ConfigError(f"{name}[{i}] must be finite, got {item!r}")
        out.append(float(item))
    return out


def _trimmed(values: list[float]) -> np.ndarray:
    """``np.trim_zeros(np.asarray(values, float), "f")`` for a list of floats, without numpy's per-call
    overhead (~10 us; a diagnosis asks ~5 x 10^4 times): the leading exact zeros dropped."""
    k = 0
    while k < len(values) and values[k] == 0:
        k += 1
    return np.array(values[k:], dtype=float)


@functools.lru_cache(maxsize=2048)
def _balanced_ss(num_shape: tuple[int, ...], num: bytes, den_shape: tuple[int, ...], den: bytes
                 ) -> tuple[tuple[np.ndarray, ...], tuple[tuple[str, type[Warning]], ...]]:  # fmt: skip
    """The balanced controllable-form (A, B, C, D) of num/den and the warnings computing it raised,
    memoized on the coefficients' bytes: the diagnosis rebuilds the same candidate plants thousands of
    times (callers get copies, and the warnings again)."""
    import scipy.linalg

    n_arr = np.frombuffer(num).reshape(num_shape)
    d_arr = np.frombuffer(den).reshape(den_shape)
    fast = _controllable_form(n_arr, d_arr)
    caught: tuple[tuple[str, type[Warning]], ...] = ()
    if fast is not None:
        A, B, C, D = fast
        # LAPACK's xGEBAL as scipy.linalg.matrix_balance(A, permute=False) calls it, without its checks
        # (A is finite here), and its scaling as that function separates it
        _, lo, hi, ps, _info = scipy.linalg.lapack.dgebal(A, scale=1, permute=0)
        scale = np.ones_like(ps, dtype=float)
        scale[lo : hi + 1] = ps[lo : hi + 1]
    else:
        import scipy.signal  # (here only: importing it costs a fresh process ~0.8 s, scipy.stats with it)

        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            A, B, C, D = scipy.signal.tf2ss(n_arr, d_arr)
        caught = tuple((str(w.message), w.category) for w in rec)
        if A.size:
            _, (scale, _perm) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    if A.size:
        # Similarity scaling (diagonal balancing) keeps the companion form's entries within a few decades.
        A = A * scale[None, :] / scale[:, None]
        B = B / scale[:, None]
        C = C * scale[None, :]
    return (A, B, C, D), caught


def _controllable_form(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, ...] | None:
    """``scipy.signal.tf2ss(num, den)`` by its own arithmetic, for the common case where it warns of nothing
    and trims nothing (1-D coefficients, ``den[0] != 0``, the normalized numerator's leading coefficient
    above 1e-14 in size, a proper transfer function of order >= 1, every result finite); None otherwise
    (scipy's call then, with its checks and warnings). Why: tf2ss's generality costs ~35 us a call, and a
    diagnosis' Jacobians build ~10^5 new plants over the test suite (tests/test_plants.py compares the two
    bit for bit)."""
    if num.ndim != 1 or den.ndim != 1 or not 0 < num.size <= den.size or den.size < 2 or den[0] == 0:
        return None
    d0 = den[0]
    with np.errstate(all="ignore"):  # (an overflow is left to scipy's call, which warns of it)
        nn, dd = num / d0, den / d0  # (normalize's division)
        if not abs(nn[0]) > 1e-14:
            return None
        K = dd.size
        padded = np.zeros(K)
        padded[K - nn.size :] = nn
        A = np.zeros((K - 1, K - 1))
        A[0] = -dd[1:]
        A[np.arange(1, K - 1), np.arange(K - 2)] = 1.0
        B = np.zeros((K - 1, 1))
        B[0, 0] = 1.0
        C = (padded[1:] - padded[0] * dd[1:])[None, :]
    D = np.array([[padded[0]]])
    if not (np.isfinite(A).all() and np.isfinite(C).all() and math.isfinite(D[0, 0])):
        return None
    return A, B, C, D


def tf2ss(num: Any, den: Any) -> tuple[np.ndarray, ...]:
    """``scipy.signal.tf2ss(num, den)``, bit for bit: by :func:`_controllable_form` where that applies, so a
    process that only simulates and analyses loops never imports scipy.signal (~0.8 s, scipy.stats with
    it); scipy's own call (its checks, trimming and warnings) otherwise."""
    fast = _controllable_form(np.asarray(num, dtype=float), np.asarray(den, dtype=float))
    if fast is not None:
        return fast
    import scipy.signal

    return tuple(scipy.signal.tf2ss(num, den))


class Plant(ABC):
    """A SISO linear plant with an input delay."""

    type_name: ClassVar[str]
    delay: float
    #: config key -> its one-line meaning, or (type, meaning): what ``fopidlab schema`` and the README print
    param_docs: ClassVar[dict[str, Any]] = {}

    @abstractmethod
    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        """Delay-free (num, den), descending powers of s."""

    @classmethod
    def value_keys(cls, plants: Sequence[Plant]) -> list[bytes | None] | None:
        """Each plant's field values as bytes, for a class whose every input to the engine -- the state space,
        1/G(0), the initial state at any y0, the dead time -- is a function of them alone (the engine memoizes
        a plant's setup by them: :func:`fopidlab.sim.plan.plants_facts`); an entry None where that plant's
        values are not plain floats this call (a field set after construction). None: no value keys (the
        default; the engine keys such a plant by its state space's bytes)."""
        return None

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Delay-free continuous state space, balanced so the exact discretization is well conditioned."""
        num, den = self.transfer_function()
        num = np.ascontiguousarray(num, dtype=float)
        den = np.ascontiguousarray(den, dtype=float)
        mats, caught = _balanced_ss(num.shape, num.tobytes(), den.shape, den.tobytes())
        for message, category in caught:  # tf2ss's warnings (badly conditioned coefficients), on every call
            warnings.warn(message, category, stacklevel=2)
        A, B, C, D = (m.copy() for m in mats)
        return A, B, C, D

    def freq_response(self, w: np.ndarray | float) -> np.ndarray:
        """G(jw) with the exact delay factor exp(-jwL)."""
        w = np.asarray(w, dtype=float)
        num, den = self.transfer_function()
        s = 1j * w
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * self.delay)

    def initial_state(self, y0: float) -> np.ndarray:
        """State giving output ``y0`` at rest when that is possible.

        For a plant with an integrator (the DC servo) the state lies in the null space of A, so the plant is
        at rest at ``y0`` (the paper's "initial output 1" zero-input experiment). Otherwise the minimum-norm
        state with C x = y0 (not at rest) is used.
        """
        A, _B, C, _D = self.state_space()
        n = A.shape[0]
        if y0 == 0.0 or n == 0:
            return np.zeros(n)
        import scipy.linalg

        null = scipy.linalg.null_space(A)
        for k in range(null.shape[1]):
            v = null[:, k]
            cv = float((C @ v)[0])
            if abs(cv) > 1e-12:
                return v * (y0 / cv)
        return np.linalg.pinv(C).ravel() * y0

    def describe(self) -> str:
        num, den = self.transfer_function()
        num_s, den_s = np.array2string(num, precision=6), np.array2string(den, precision=6)
        return f"{self.type_name}: num={num_s}, den={den_s}, delay={self.delay}"


@dataclass
class TransferFunctionPlant(Plant):
    """G(s) = num(s)/den(s) e^{-sL}; proper (deg num <= deg den)."""

    num: list[float]
    den: list[float]
    delay: float = 0.0
    type_name: ClassVar[str] = "transfer_function"
    param_docs: ClassVar[dict[str, Any]] = {
        "num": "numerator coefficients, descending powers of s",
        "den": "denominator coefficients, descending powers of s (deg num <= deg den)",
        "delay": "input dead time L, s (>= 0; exact e^{-sL})",
    }

    def __post_init__(self) -> None:
        self.num = _as_float_list(self.num, "plant.num")
        self.den = _as_float_list(self.den, "plant.den")
        num = _trimmed(self.num)
        den = _trimmed(self.den)
        if den.size == 0:
            raise ConfigError("plant.den must not be all zeros")
        if num.size == 0:
            raise ConfigError("plant.num must not be all zeros")
        if num.size > den.size:
            raise ConfigError("plant.num has a higher degree than plant.den: the plant must be proper")
        _check_delay(self.delay, "plant.delay")

    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        num = _trimmed(self.num)
        den = _trimmed(self.den)
        return num / den[0], den / den[0]

    @classmethod
    def value_keys(cls, plants: Sequence[Plant]) -> list[bytes | None] | None:
        """The coefficient lists' lengths, the coefficients and the dead time (:meth:`Plant.value_keys`; this
        class only: a subclass may compute its model otherwise)."""
        if cls is not TransferFunctionPlant:
            return None
        return [_tf_values(p) for p in plants]


def _float_delay(d: Any) -> float | None:
    """A dead time as the engine reads it (``float(p.delay)``) where that is exact and cannot fail."""
    if type(d) is float:
        return d
    if type(d) is int and -(2**53) <= d <= 2**53:
        return float(d)
    return None


def _tf_values(p: Any) -> bytes | None:
    """A :class:`TransferFunctionPlant`'s coefficient lists (of floats) and dead time as bytes, the lists'
    lengths first, or None (a field set after construction to something else)."""
    num, den = p.num, p.den
    if type(num) is not list or type(den) is not list:
        return None
    for v in itertools.chain(num, den):
        if type(v) is not float:
            return None
    d = _float_delay(p.delay)
    if d is None:
        return None
    return struct.pack(f"2q{len(num) + len(den) + 1}d", len(num), len(den), *num, *den, d)


def _check_delay(value: Any, name: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
        raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")


@dataclass
class DcMotorPlant(Plant):
    """Armature-controlled DC servo, Dakua & Pati eq. 20.

    G(s) = n K_A K_PO K_T e^{-Ls} / (s [J L_A s^2 + (B L_A + J R_A) s + (B R_A + K_T K_B)]).

    Table 1 prints B = 0.0025, but eq. 21 (0.2025 s^3 + 20.2522 s^2 + 1.025 s) follows from B = 0.0225 in
    both coefficients (B L_A + J R_A = 20.25225, B R_A + K_T K_B = 1.025): Table 1's B is a misprint, and the
    default here is the value eq. 21 used.
    """

    R_A: float = 10.0
    L_A: float = 0.1
    K_A: float = 1.0
    K_B: float = 1.0
    K_T: float = 0.8
    K_PO: float = 1.5
    J: float = 2.025
    B: float = 0.0225
    n: float = 0.5
    delay: float = 0.01
    type_name: ClassVar[str] = "dc_motor"
    param_docs: ClassVar[dict[str, Any]] = {
        "R_A": "armature resistance, ohm (Table 1)",
        "L_A": "armature inductance, H (Table 1)",
        "K_A": "amplifier gain (Table 1)",
        "K_B": "back-emf constant, V s/rad (Table 1)",
        "K_T": "torque constant, N m/A (Table 1)",
        "K_PO": "potentiometer gain, V/rad (Table 1)",
        "J": "load inertia, kg m^2 (Table 1)",
        "B": "viscous friction, N m s/rad (eq. 21's value; Table 1's 0.0025 is a misprint)",
        "n": "gear ratio (Table 1)",
        "delay": "input dead time L, s (>= 0)",
    }

    def __post_init__(self) -> None:
        for name in ("R_A", "L_A", "K_A", "K_B", "K_T", "K_PO", "J", "B", "n"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ConfigError(f"plant.{name} must be a finite number, got {value!r}")
            setattr(self, name, float(value))
        for name in ("L_A", "J", "R_A"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"plant.{name} must be > 0, got {getattr(self, name)!r}")
        _check_delay(self.delay, "plant.delay")

    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        gain = self.n * self.K_A * self.K_PO * self.K_T
        den = np.array(
            [
                self.J * self.L_A,
                self.B * self.L_A + self.J * self.R_A,
                self.B * self.R_A + self.K_T * self.K_B,
                0.0,
            ]
        )
        return np.array([gain]) / den[0], den / den[0]

    @classmethod
    def value_keys(cls, plants: Sequence[Plant]) -> list[bytes | None] | None:
        """The nine physical parameters and the dead time (:meth:`Plant.value_keys`; this class only), in C
        loops where every field is a float (the constructor makes them floats: the usual case)."""
        if cls is not DcMotorPlant:
            return None
        rows = list(map(_DC_MOTOR_FIELDS, plants))
        if set(map(type, itertools.chain.from_iterable(rows))) == {float}:
            return list(itertools.starmap(_DC_MOTOR_PACK, rows))
        return [_dc_motor_values(p) for p in plants]

    def raw_transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) with the paper's normalisation (not monic), to compare with eq. 21."""
        num, den = self.transfer_function()
        lead = self.J * self.L_A
        return num * lead, den * lead



_DC_MOTOR_FIELDS = operator.attrgetter("R_A", "L_A", "K_A", "K_B", "K_T", "K_PO", "J", "B", "n", "delay")
_DC_MOTOR_PACK = struct.Struct("10d").pack


def _dc_motor_values(p: Any) -> bytes | None:
    """The float fields of a :class:`DcMotorPlant` as bytes (its transfer function reads nothing else), or
    None where one is not a float (a field set after construction: the values' arithmetic could differ)."""
    vals = _DC_MOTOR_FIELDS(p)
    for v in vals[:9]:
        if type(v) is not float:
            return None
    d = _float_delay(vals[9])
    if d is None:
        return None
    return _DC_MOTOR_PACK(*vals[:9], d)

@dataclass
class ArxPlant(Plant):
    """Discrete ARX model A(z^-1) y = B(z^-1) u (Sousa & Barreto eqs. 2, 30), sampled at ``ts`` seconds.

    The simulator runs continuous plants, so the model is converted to the continuous system whose
    zero-order-hold discretization is exactly this ARX (S&B eq. 30 -> eq. 31, via the matrix logarithm); a
    loop whose input is held over each sample of length ``ts`` then reproduces the ARX exactly at the
    sampling instants. ``delay_samples`` becomes a dead time of ``delay_samples * ts``.
    """

    a: list[float]
    b: list[float]
    ts: float
    delay_samples: int = 0
    type_name: ClassVar[str] = "arx"
    param_docs: ClassVar[dict[str, Any]] = {
        "a": "A(z^-1) coefficients [1, a1, a2, ...] (a0 must be 1)",
        "b": "B(z^-1) coefficients [b0, b1, ...]",
        "ts": "sampling period, s (> 0)",
        "delay_samples": "input delay in samples (a dead time of delay_samples * ts)",
    }
    delay: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        self.a = _as_float_list(self.a, "plant.a")
        self.b = _as_float_list(self.b, "plant.b")
        if self.a[0] != 1.0:
            raise ConfigError(f"plant.a[0] must be 1 (monic A(z^-1)), got {self.a[0]!r}")
        if isinstance(self.ts, bool) or not isinstance(self.ts, (int, float)) or not self.ts > 0:
            raise ConfigError(f"plant.ts must be a number > 0, got {self.ts!r}")
        if (
            isinstance(self.delay_samples, bool)
            or not isinstance(self.delay_samples, int)
            or self.delay_samples < 0
        ):
            raise ConfigError(f"plant.delay_samples must be an integer >= 0, got {self.delay_samples!r}")
        self.ts = float(self.ts)
        self.delay = self.delay_samples * self.ts

    def discrete_transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) in powers of z (same length), from the z^-1 polynomials."""
        n = max(len(self.a), len(self.b))
        num = np.zeros(n)
        den = np.zeros(n)
        num[: len(self.b)] = self.b
        den[: len(self.a)] = self.a
        return num, den

    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        return discrete_to_continuous_zoh(*self.discrete_transfer_function(), self.ts)


@dataclass
class FractionalApproximation:
    """How a fractional plant's realization is built (:meth:`fopidlab.models.fotf.FractionalTF.realize`)."""

    band: tuple[float, float] | None = None
    tol: float = 1e-4
    modes_per_decade: float | None = None
    param_docs: ClassVar[dict[str, Any]] = {
        "band": "[wb, wh] rad/s where the realization meets tol (null: 4 decades past the plant's corners)",
        "tol": "max |G_r(jw) - G(jw)| / max |G| on the band (1e-4 gives step errors below 1e-4 of the step)",
        "modes_per_decade": "branch-cut modes per decade (null: the fewest of 2, 3, 4.5, ... that meet tol)",
    }

    def __post_init__(self) -> None:
        if self.band is not None:
            wb, wh = (float(v) for v in self.band)
            self.band = (wb, wh)
            if not (np.isfinite(wb) and np.isfinite(wh) and 0 < wb < wh):
                raise ConfigError(f"plant.approximation.band must satisfy 0 < wb < wh, got {list(self.band)}")
        if isinstance(self.tol, bool) or not isinstance(self.tol, (int, float)) or not 0 < self.tol < 1:
            raise ConfigError(f"plant.approximation.tol must be a number in (0, 1), got {self.tol!r}")
        m = self.modes_per_decade
        if m is not None and (isinstance(m, bool) or not isinstance(m, (int, float)) or not 0.5 <= m <= 100):
            raise ConfigError(f"plant.approximation.modes_per_decade must be in [0.5, 100], got {m!r}")


#: the node density of :meth:`FractionalPlant.realizable`'s fallback: a moderate one, its error accepted
#: (the densest the automatic search tries, 51 per decade, gives hundreds of states: minutes per search)
DENSEST_MODES_PER_DECADE = 4.5

_APPROX_DOC = (
    "mapping",
    "realization the engine steps: band [wb, wh] rad/s (default: 4 decades beyond the plant's corners), "
    "tol (relative frequency-response error on the band, default 1e-4), "
    "modes_per_decade (default: automatic)",
)


class FractionalPlant(Plant):
    """A plant with fractional orders: exact G(jw) for analysis, a rational realization for simulation.

    The engine steps :meth:`state_space`, the realization of :meth:`fotf` on ``approximation.band`` to
    ``approximation.tol`` (module :mod:`fopidlab.models.fotf`); every frequency-domain analysis uses the exact
    :meth:`freq_response`. :meth:`transfer_function` is the realization's expanded (num, den), for display
    and for code that needs polynomials; prefer the other two."""

    approximation: FractionalApproximation

    @abstractmethod
    def fotf(self) -> Any:
        """The delay-free :class:`~fopidlab.models.fotf.FractionalTF`."""

    def realization(self) -> Any:
        from fopidlab.models.fotf import FractionalTF

        g: FractionalTF = self.fotf()
        a = self.approximation
        try:
            return g.realize(a.band, a.tol, a.modes_per_decade)
        except ValueError as exc:
            raise ConfigError(f"plant.approximation: {exc}") from None

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        r = self.realization()
        return r.A.copy(), r.B.copy(), r.C.copy(), r.D.copy()

    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        g = self.fotf()
        if g.is_integer_order:
            num, den = g.polynomials()
            num, den = np.trim_zeros(num, "f"), np.trim_zeros(den, "f")
            return num / den[0], den / den[0]
        return self.realization().tf()

    def freq_response(self, w: np.ndarray | float) -> np.ndarray:
        """G(jw) by the fractional formula, exact delay."""
        w = np.asarray(w, dtype=float)
        return self.fotf().freq_response(w) * np.exp(-1j * w * self.delay)

    def realization_summary(self) -> dict[str, Any]:
        """The rational approximation the engine steps, as plain data (``fopidlab realize``'s ``plant``):
        its (A, B, C, D), size, band, error, and its poles; the expanded (num, den) only up to 30 states
        (beyond, the coefficients are meaningless in floating point)."""
        r = self.realization()
        out: dict[str, Any] = {
            "type": self.type_name, **self.terms(), "delay": self.delay, "states": r.order,
            "band": list(r.band), "error": r.error, "modes_per_decade": r.modes_per_decade,
            "cut_modes": r.modes, "principal_poles": r.poles, "integrators": r.integrators,
            "ss": {k: np.asarray(v).tolist() for k, v in zip("ABCD", (r.A, r.B, r.C, r.D), strict=True)},
        }  # fmt: skip
        if r.order <= 30:
            num, den = r.tf()
            out["tf"] = {"num": num.tolist(), "den": den.tolist()}
        return out

    def realizable(self) -> FractionalPlant:
        """This plant, or where its automatic realization misses its tolerance (an order next to an integer
        puts a pole by the branch cut) a copy at a fixed moderate node density, whatever its error: what a
        search over orders (the diagnosis' ``fractional_order``, a free-order fit) simulates instead of
        stopping."""
        import dataclasses

        try:
            self.realization()
            return self
        except ConfigError:
            a = dataclasses.replace(self.approximation, modes_per_decade=DENSEST_MODES_PER_DECADE)
            return dataclasses.replace(self, approximation=a)  # type: ignore[type-var]

    def with_gain(self, g: float) -> FractionalTransferFunctionPlant:
        """G G(s), still fractional (the diagnosis' gain extension: no expanded polynomials)."""
        t = self.terms()
        return FractionalTransferFunctionPlant(
            [g * c for c, _ in t["num"]], [o for _, o in t["num"]], [c for c, _ in t["den"]],
            [o for _, o in t["den"]], delay=self.delay, approximation=self.approximation,
        )

    def with_delay(self, extra: float) -> FractionalPlant:
        """G(s) e^{-s extra}."""
        import dataclasses

        return dataclasses.replace(self, delay=self.delay + extra)  # type: ignore[type-var]

    def with_lag(self, tau: float) -> FractionalTransferFunctionPlant:
        """G(s) / (tau s + 1): the denominator's terms times (tau s + 1), orders shifted by one."""
        t = self.terms()
        den = [(tau * c, o + 1.0) for c, o in t["den"]] + [(c, o) for c, o in t["den"]]
        return FractionalTransferFunctionPlant(
            [c for c, _ in t["num"]], [o for _, o in t["num"]], [c for c, _ in den], [o for _, o in den],
            delay=self.delay, approximation=self.approximation,
        )

    def dlog_dw(self, w: np.ndarray) -> np.ndarray:
        """D ln G(jw) / dw, exact: j (N'/N - D'/D - L) at s = jw (loop shaping's phase slope)."""
        return 1j * (self.fotf().dlog_ds(1j * np.asarray(w, dtype=float)) - self.delay)

    def terms(self) -> dict[str, list[list[float]]]:
        """{"num": [[coef, order], ...], "den": [...]} (descending orders): what reports print."""
        g = self.fotf()
        return {"num": [[c, o] for c, o in g.num], "den": [[c, o] for c, o in g.den]}

    def describe(self) -> str:
        def side(terms: list[list[float]]) -> str:
            return " + ".join(f"{c:.6g} s^{o:g}" if o else f"{c:.6g}" for c, o in terms).replace("+ -", "- ")

        t = self.terms()
        r = self.realization()
        band = f"[{r.band[0]:.3g}, {r.band[1]:.3g}]"
        return (f"{self.type_name}: ({side(t['num'])}) / ({side(t['den'])}), delay={self.delay}; realized "
                f"with {r.order} states on {band} rad/s, error {r.error:.2g}")  # fmt: skip


def _orders_doc(what: str) -> str:
    return f"{what} orders (real, >= 0), one per coefficient"


@dataclass
class FractionalTransferFunctionPlant(FractionalPlant):
    """G(s) = sum_i num[i] s^num_orders[i] / sum_j den[j] s^den_orders[j] e^{-sL}, proper, stable or not.

    Proper in the fractional sense: the highest numerator order is at most the highest denominator order."""

    num: list[float]
    num_orders: list[float]
    den: list[float]
    den_orders: list[float]
    delay: float = 0.0
    approximation: FractionalApproximation = field(default_factory=FractionalApproximation)
    type_name: ClassVar[str] = "fractional_transfer_function"
    param_docs: ClassVar[dict[str, Any]] = {
        "num": "numerator coefficients b_i",
        "num_orders": _orders_doc("numerator"),
        "den": "denominator coefficients a_j",
        "den_orders": _orders_doc("denominator") + " (max num order <= max den order)",
        "delay": "input dead time L, s (>= 0; exact e^{-sL})",
        "approximation": _APPROX_DOC,
    }

    def __post_init__(self) -> None:
        from fopidlab.models.fotf import FractionalTF

        for name in ("num", "num_orders", "den", "den_orders"):
            setattr(self, name, _as_float_list(getattr(self, name), f"plant.{name}"))
        _check_delay(self.delay, "plant.delay")
        try:
            self._g = FractionalTF.from_lists(self.num, self.num_orders, self.den, self.den_orders)
        except ValueError as exc:
            raise ConfigError(f"plant: {exc}") from None

    def fotf(self) -> Any:
        return self._g


@dataclass
class FopdtAlphaPlant(FractionalPlant):
    """FOPDT-alpha process model K e^{-Ls} / (T s^alpha + 1): a step test's fractional first-order lag."""

    K: float
    T: float
    alpha: float
    delay: float = 0.0
    approximation: FractionalApproximation = field(default_factory=FractionalApproximation)
    type_name: ClassVar[str] = "fopdt_alpha"
    param_docs: ClassVar[dict[str, Any]] = {
        "K": "static gain (!= 0)",
        "T": "time constant T > 0 (s^alpha)",
        "alpha": "order, 0 < alpha < 2 (alpha = 1: the FOPDT)",
        "delay": "input dead time L, s (>= 0; exact e^{-sL})",
        "approximation": _APPROX_DOC,
    }

    def __post_init__(self) -> None:
        from fopidlab.models.fotf import FractionalTF

        for name in ("K", "T", "alpha"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ConfigError(f"plant.{name} must be a finite number, got {v!r}")
            setattr(self, name, float(v))
        if self.K == 0:
            raise ConfigError("plant.K must be != 0")
        if self.T <= 0:
            raise ConfigError(f"plant.T must be > 0, got {self.T!r}")
        if not 0 < self.alpha < 2:
            raise ConfigError(f"plant.alpha must be in (0, 2) (stable), got {self.alpha!r}")
        _check_delay(self.delay, "plant.delay")
        self._g = FractionalTF.from_lists([self.K], [0.0], [self.T, 1.0], [self.alpha, 0.0])

    def fotf(self) -> Any:
        return self._g


REGISTRY: dict[str, type[Plant]] = {
    TransferFunctionPlant.type_name: TransferFunctionPlant,
    DcMotorPlant.type_name: DcMotorPlant,
    ArxPlant.type_name: ArxPlant,
    FractionalTransferFunctionPlant.type_name: FractionalTransferFunctionPlant,
    FopdtAlphaPlant.type_name: FopdtAlphaPlant,
}
