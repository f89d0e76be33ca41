"""Controllers, reduced to the modal form the batched simulator runs.

A continuous controller is a sum of branches, each a proper SISO transfer function driven either by the error
``e = r - y`` or by the negated measurement ``-y`` (``derivative_on: measurement``, the PI-D structure):

* PID (Dakua & Pati eq. 83): ``u = kp e + ki/s e + kd N s/(s + N) d``;
* FOPID (eq. 85): ``u = kp e + ki s^-lam e + kd s^mu N/(s^mu + N) d``, with ``s^gamma`` realized by
  Oustaloup's filter (:mod:`fopidlab.models.fractional`);

where ``d`` is ``e`` or ``-y``. Each branch is decomposed into first-order modes ``z' = p z + in`` with output
``sum(c z) + d_direct in`` (complex poles come in conjugate pairs, kept once with their weight doubled). Modes
are computed in factored (zero/pole/gain) form, never from expanded polynomials: Oustaloup's poles span six
decades and the expanded polynomials (eq. 87-88) lose all precision.

The filtered fractional derivative ``s^mu N/(s^mu + N) = N / (1 + F)`` with ``F = N s^-mu``: its zeros are the
poles of F (known exactly) and its poles are the roots of ``1 + F = 0``, found as the eigenvalues of F's
diagonal-plus-rank-one closed-loop matrix and polished by Newton steps on the factored form.

Adding a controller kind touches its own module only: a :class:`Controller` subclass registered in
:data:`REGISTRY` that declares

* ``type_name`` (the config's ``type``) and ``param_names`` (the tuned parameters, in ``theta`` order: the
  tuning study's result columns and bounds use these names);
* ``sampled`` (ClassVar bool): False for a continuous controller, simulated through its modes
  (:meth:`Controller.population_modes`); True for a sampled one, which the engine's sampled-data variant
  (:func:`fopidlab.sim.engine.simulate`) runs from
  its ``T`` and ``coefficients()`` (the incremental law, see :class:`fopidlab.models.discrete.DiscreteFOPID`);
* :meth:`Controller.frequency_response` ``(w, exact=...)``: C(jw) as the loop sees it; the default is the
  realized (modal) response, a fractional controller also gives its exact s^alpha response, a sampled one its
  z-domain response at z = e^{jwT};
* ``approximated`` (ClassVar bool): its realization only approximates the exact response (Oustaloup), so
  analyses report both variants;
* :meth:`Controller.fopid_form` (kp + ki s^-lam + kd s^mu [N_F/(s^mu + N_F)], what Matignon's stability test
  and the continuous realization need; None where the controller has no such form) and ``realize_kind``
  (which realization :mod:`fopidlab.models.realize` writes: ``"continuous"``, the modal form of a (F)OPID
  with fields ``kp``, ``ki``, ``derivative_on``; ``"incremental"``, a sampled controller's law; None: none);
* optionally an ``anti_windup`` field (:class:`AntiWindup`) and :meth:`Controller.integrating_weights`, the
  modes its integral branch is realized by (PID and FOPID have both).

Anti-windup (when a saturation follows the controller, ``controller.anti_windup``): the engine computes
``v_sat = sat(u)`` with the saturation's limits and either

* **back-calculation** with gain kb: the integral branch's input becomes ``e + (kb / ki) (v_sat - u)``, i.e.
  ``ki/s e`` -> ``1/s (ki e + kb (v_sat - u))`` (Astrom & Hagglund, *Advanced PID Control*, 2006, sec. 3.5).
  For the FOPID's fractional integral ``ki s^-lam`` the same correction enters the fractional operator:
  ``s^-lam (ki e + kb (v_sat - u))``. In the modal form ``ki s^-lam`` is ``sum_i c_i / (s - p_i)`` (+ the
  Oustaloup filter's direct term when lam < 1) with ``c_i = ki w_i`` and ``w_i`` the residues of the
  realized ``s^-lam`` alone; so mode i receives ``kb w_i (v_sat - u)``. For a PID ``w = 1`` on its integrator
  (the textbook law). The direct term (a fraction of ``s^-lam``'s high-frequency gain) gets no correction: it
  would close an algebraic loop through the saturation, and it holds no state that could wind up. The
  correction is held over each step from its start (one step of delay, 1 ms by default).
* **clamping** (conditional integration): while saturated (``u != v_sat``) with the error driving further
  into saturation (``e (u - v_sat) > 0``), the integrating modes take no input for the step
  (``x[k+1] = e^{p h} x[k]``: an exact integrator holds, an Oustaloup mode relaxes as it would with e = 0).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.models.fractional import exact_power_response


@dataclass
class Modes:
    """Modal form of one controller: ``u = sum(Re(c_i z_i)) + d_e * e + d_y * (-y)``.

    ``drive_e[i]`` is True for modes driven by the error, False for modes driven by ``-y``.
    """

    poles: np.ndarray  # complex (n,)
    c: np.ndarray  # complex (n,) output weights; conjugate pairs kept once with weight doubled
    drive_e: np.ndarray  # bool (n,)
    d_e: float = 0.0
    d_y: float = 0.0

    def freq_response(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(C_e(jw), C_y(jw)): the transfer functions from e and from -y to u (for tests)."""
        s = 1j * np.asarray(w, dtype=float)[:, None]
        # A mode contributes Re(c z); for a complex pole that stands for its conjugate pair,
        # (c/(s-p) + conj(c)/(s-conj(p)))/2, which reduces to c/(s-p) for a real pole.
        c, p = self.c[None, :], self.poles[None, :]
        terms = (c / (s - p) + np.conj(c) / (s - np.conj(p))) / 2
        ce = self.d_e + terms[:, self.drive_e].sum(axis=1)
        cy = self.d_y + terms[:, ~self.drive_e].sum(axis=1)
        return ce, cy


@dataclass
class ModeSet:
    """Modes of a whole population, padded to a common count (padding modes have c = 0).

    poles, c: complex (P, M); drive_e: bool (P, M); d_e, d_y: (P,). Complex poles appear once per conjugate
    pair (Im > 0) with the weight doubled.
    """

    poles: np.ndarray
    c: np.ndarray
    drive_e: np.ndarray
    d_e: np.ndarray
    d_y: np.ndarray

    def __len__(self) -> int:
        return self.d_e.shape[0]

    def take(self, rows: np.ndarray) -> ModeSet:
        """The sub-population ``rows`` (an index array)."""
        return ModeSet(self.poles[rows], self.c[rows], self.drive_e[rows], self.d_e[rows], self.d_y[rows])

    def row(self, i: int) -> Modes:
        keep = self.c[i] != 0
        return Modes(
            self.poles[i, keep],
            self.c[i, keep],
            self.drive_e[i, keep],
            float(self.d_e[i]),
            float(self.d_y[i]),
        )


def stack_modes(
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]], d_e: np.ndarray, d_y: np.ndarray
) -> ModeSet:
    """Concatenate per-branch (poles (P,m), c (P,m), drive (P,m)) blocks into one ModeSet."""
    P = d_e.shape[0]
    if not parts:
        z = np.zeros((P, 0), complex)
        return ModeSet(z, z.copy(), np.zeros((P, 0), bool), d_e, d_y)
    return ModeSet(
        np.concatenate([p[0] for p in parts], axis=1),
        np.concatenate([p[1] for p in parts], axis=1),
        np.concatenate([p[2] for p in parts], axis=1),
        d_e,
        d_y,
    )


def residues_batch(gain: np.ndarray, zeros: np.ndarray, poles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorized partial fractions of proper gain*prod(s-z)/prod(s-p) with distinct poles, product form.

    gain (G,), zeros (G, nz), poles (G, np) -> (direct (G,), residues (G, np)), complex. Real arrays (the
    Oustaloup filters' zeros and poles) are computed in real arithmetic (:data:`_REAL_OPS`, numpy's complex
    arithmetic on them operation for operation): the same numbers, ~3.5x faster (tests/test_fopid_setup.py).
    """
    real = np.isrealobj(gain) and np.isrealobj(zeros) and np.isrealobj(poles)
    dtype = float if real else complex
    zeros = np.asarray(zeros, dtype=dtype)
    poles = np.asarray(poles, dtype=dtype)
    prod, _, quot = _REAL_OPS if real else _COMPLEX_OPS
    G, n = poles.shape
    num = prod(poles[:, :, None] - zeros[:, None, :])
    diff = poles[:, :, None] - poles[:, None, :]
    diff[:, np.arange(n), np.arange(n)] = 1.0
    res = quot(gain[:, None] * num, prod(diff))
    direct = gain if zeros.shape[1] == n else np.zeros(G)
    return np.asarray(direct, dtype=float), np.asarray(res, dtype=complex)


def fold_conjugates(poles: np.ndarray, res: np.ndarray) -> np.ndarray:
    """Weights for the modal form that keeps each complex pair once: 2*res for Im p > 0, 0 for Im p < 0."""
    tol = 1e-12 * np.maximum(1.0, np.abs(poles))
    upper = poles.imag > tol
    lower = poles.imag < -tol
    return np.where(upper, 2.0 * res, np.where(lower, 0.0, res))


def _power_structure(order: float) -> tuple[int, float]:
    """s^-order = s^-n * Oustaloup(-f): (n, f) with an exact integrator for orders >= 1 and no repeated pole
    at 0 (order 2 keeps one exact integrator and approximates the other by Oustaloup's band-limited 1/s)."""
    n = 1 if order >= 1.0 else 0
    return n, order - n


def negative_power_zpk(
    orders: np.ndarray, N: int, band: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorized zero/pole/gain of s^-order for orders sharing one structure (see :func:`_power_structure`).

    Uses the same formulas as :func:`fopidlab.models.fractional.oustaloup` (eqs. 12-14) on an array of orders.
    """
    orders = np.asarray(orders, dtype=float)
    n, f0 = _power_structure(float(orders[0]))
    f = orders - n
    G = orders.shape[0]
    if f0 == 0.0:
        zeros, poles, gain = np.zeros((G, 0)), np.zeros((G, 0)), np.ones(G)
    else:
        wb, wh = band
        i = np.arange(-N, N + 1, dtype=float)[None, :]
        alpha = -f[:, None]
        zeros = -wb * (wh / wb) ** ((i + N + 0.5 * (1.0 - alpha)) / (2 * N + 1))
        poles = -wb * (wh / wb) ** ((i + N + 0.5 * (1.0 + alpha)) / (2 * N + 1))
        gain = wh ** (-f)
    if n:
        poles = np.concatenate([poles, np.zeros((G, n))], axis=1)
    return gain, zeros, poles


def _structure_groups(orders: np.ndarray) -> dict[tuple[int, bool], np.ndarray]:
    """The rows of each realization structure (:func:`_power_structure`'s integer part, and whether a
    fraction remains), in order of first appearance (vectorized: a loop per row cost ~1 ms at P 300)."""
    orders = np.asarray(orders, dtype=float)
    n = np.where(orders >= 1.0, 1, 0)
    frac = (orders - n) != 0.0
    code = 2 * n + frac
    groups: dict[tuple[int, bool], np.ndarray] = {}
    for c in code[np.sort(np.unique(code, return_index=True)[1])]:
        groups[(int(c) // 2, bool(c % 2))] = np.flatnonzero(code == c)
    return groups


def _polish_roots(roots: np.ndarray, Fk: np.ndarray, zc: np.ndarray, pc: np.ndarray) -> np.ndarray:
    """Three Newton steps on 1 + F(s) = 0 in factored form (F = Fk prod(s - z) / prod(s - p)), row by row.

    A row whose roots a step left bit for bit unchanged would repeat that step exactly, so it drops out of
    the later steps (the same numbers as stepping every row three times, at a fraction of the work: most
    rows settle after one or two steps). Each row's arithmetic is elementwise along it, so a row's result
    does not depend on which other rows are stepped with it (checked in tests/test_controllers.py): the rows
    of real roots (orders mu <= 1) step in real arithmetic (:data:`_REAL_OPS`, numpy's complex arithmetic
    operation for operation: tests/test_fopid_setup.py), the others in complex."""
    roots = roots.copy()
    real = ~(roots.imag != 0).any(axis=1)
    rows = np.flatnonzero(real)
    if rows.size:
        roots[rows] = _newton_steps(roots.real[rows], Fk[rows], zc.real[rows], pc.real[rows], _REAL_OPS)
    rows = np.flatnonzero(~real)
    if rows.size:
        roots[rows] = _newton_steps(roots[rows], Fk[rows], zc[rows], pc[rows], _COMPLEX_OPS)
    return roots


def _newton_steps(
    roots: np.ndarray, Fk: np.ndarray, zc: np.ndarray, pc: np.ndarray, ops: tuple
) -> np.ndarray:
    """:func:`_polish_roots`' steps with ``ops`` = (product over the last axis, sum over it, quotient)."""
    prod, total, quot = ops
    roots = roots.copy()
    active = np.arange(roots.shape[0])
    for _ in range(3):
        if active.size == 0:
            break
        r = roots[active]
        with np.errstate(all="ignore"):
            dz = r[:, :, None] - zc[active][:, None, :]
            dq = r[:, :, None] - pc[active][:, None, :]
            Fs = Fk[active][:, None] * prod(dz)
            Fs = quot(Fs, prod(dq))
            dlog = total(quot(1.0, dz))
            dlog = dlog - total(quot(1.0, dq))
            step = quot(1.0 + Fs, Fs * dlog)
        ok = np.isfinite(step) & (np.abs(step) < 1e-3 * np.abs(r))
        new = np.where(ok, r - step, r)
        moved = (new.view(np.int64) != r.view(np.int64)).any(axis=1)
        roots[active] = new
        active = active[moved]
    return roots


def _prod_in_order(a: np.ndarray) -> np.ndarray:
    """Product over the last axis, left to right (numpy's complex product over an axis; 1 if empty)."""
    if a.shape[-1] == 0:
        return np.ones(a.shape[:-1])
    out = a[..., 0].copy()
    for k in range(1, a.shape[-1]):
        out *= a[..., k]
    return out


def _sum_as_complex(a: np.ndarray) -> np.ndarray:
    """Sum over the last axis in the order of numpy's pairwise sum of complex values: under
    4 terms left to right; else four partial sums over blocks of 4, ((s0 + s1) + (s2 + s3)), then the rest
    left to right."""
    n = a.shape[-1]
    if n == 0:
        return np.zeros(a.shape[:-1])
    if n < 4:
        return _sum_in_order(a, 0, n)
    parts = [a[..., k].copy() for k in range(4)]
    i = 4
    while i + 4 <= n:
        for k in range(4):
            parts[k] += a[..., i + k]
        i += 4
    out = (parts[0] + parts[1]) + (parts[2] + parts[3])
    for k in range(i, n):
        out += a[..., k]
    return out


def _sum_in_order(a: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Sum of ``a[..., lo:hi]`` left to right."""
    out = a[..., lo].copy()
    for k in range(lo + 1, hi):
        out += a[..., k]
    return out


#: :func:`_newton_steps`' operations on real rows (a complex product of real operands is the real product,
#: Smith's quotient of them a (1/c)) and on complex ones
_REAL_OPS = (_prod_in_order, _sum_as_complex, lambda a, b: a * (1.0 / b))
_COMPLEX_OPS = (lambda a: np.prod(a, axis=-1), lambda a: np.sum(a, axis=-1), np.divide)


def _derivative_group(
    mu: np.ndarray, N: int, band: tuple[float, float], N_F: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roots (G, n), folded residues (G, n) and direct terms (G,) of s^mu N_F / (s^mu + N_F) = N_F / (1 + F),
    F = N_F s^-mu, for orders of one structure: the poles are the roots of 1 + F (eigenvalues of F's
    closed-loop matrix, Newton-polished), the residues those of N_F / (1 + F) on them."""
    gain, z, p = negative_power_zpk(mu, N, band)
    Fk = gain * N_F
    n = p.shape[1]
    dF, rF = residues_batch(Fk, z, p)
    Acl = np.zeros((len(mu), n, n))
    Acl[:, np.arange(n), np.arange(n)] = p
    Acl -= (rF.real / (1.0 + dF)[:, None])[:, None, :]
    roots = np.linalg.eigvals(Acl).astype(complex)
    pc = p.astype(complex)
    roots = _polish_roots(roots, Fk, z.astype(complex), pc)
    lead = 1.0 + Fk if z.shape[1] == n else np.ones(len(mu))
    direct, res = residues_batch(N_F / lead, pc, roots)
    return roots, fold_conjugates(roots, res), direct


def _derivative_rows(
    mu: np.ndarray, N: int, band: tuple[float, float], N_F: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_derivative_group` for the orders ``mu`` of one structure, each distinct order computed once (a
    tuning population keeps many candidates at the bounds of mu): a row's result does not depend on the
    other rows, so this is the batched computation's, bit for bit. (A memo across calls was tried: its
    per-row bookkeeping cost more than the ~15 % of a study's orders it found again.)"""
    uniq, inv = np.unique(mu, return_inverse=True)
    if uniq.size == mu.size:
        return _derivative_group(mu, N, band, N_F)
    roots, folded, direct = _derivative_group(uniq, N, band, N_F)
    return roots[inv], folded[inv], direct[inv]


ANTI_WINDUP_METHODS = ("back_calculation", "clamping")


@dataclass
class AntiWindup:
    """``controller.anti_windup``: ``{method: back_calculation, gain: kb}`` or ``{method: clamping}`` (see
    the module docstring). The saturation must be the loop's first nonlinearity."""

    param_docs: ClassVar[dict[str, Any]] = {
        "method": (
            "back_calculation | clamping",
            "feed kb (sat(u) - u) into the integral, or stop integrating",
        ),
        "gain": "kb, back-calculation only (> 0)",
    }
    method: str = "back_calculation"
    gain: float | None = None

    def __post_init__(self) -> None:
        if self.method not in ANTI_WINDUP_METHODS:
            raise ConfigError(
                f"controller.anti_windup.method must be one of {', '.join(ANTI_WINDUP_METHODS)}, got "
                f"{self.method!r}"
            )
        if self.method == "back_calculation":
            g = self.gain
            if isinstance(g, bool) or not isinstance(g, (int, float)) or not (math.isfinite(g) and g > 0):
                raise ConfigError(f"controller.anti_windup.gain must be a number > 0 (kb), got {g!r}")
            self.gain = float(g)
        elif self.gain is not None:
            raise ConfigError("controller.anti_windup.gain: only for method back_calculation")


@dataclass(frozen=True)
class FopidForm:
    """kp + ki s^-lam + kd s^mu D(s), D = N_F / (s^mu + N_F), or D = 1 for N_F = inf (no filter); with the
    Oustaloup approximation (N, band) its realization uses."""

    kp: float
    ki: float
    kd: float
    lam: float
    mu: float
    N_F: float = math.inf
    derivative_on: str = "error"
    N: int = 5
    band: tuple[float, float] = (1e-3, 1e3)

    def gains(self) -> dict[str, float]:
        """(kp, ki, kd, lam, mu, N_F) as a mapping (the stability report's ``controller``)."""
        return dict(kp=self.kp, ki=self.ki, kd=self.kd, lam=self.lam, mu=self.mu, N_F=self.N_F)


@dataclass
class Controller(ABC):
    """A controller form with named parameters; ``modal(theta)`` gives the simulator's form for one vector.

    See the module docstring for what a subclass declares."""

    type_name: ClassVar[str]
    param_names: ClassVar[tuple[str, ...]]
    sampled: ClassVar[bool] = False
    approximated: ClassVar[bool] = False
    realize_kind: ClassVar[str | None] = None
    #: config key -> its one-line meaning, or (type, meaning): what ``fopidlab schema`` and the README print
    param_docs: ClassVar[dict[str, Any]] = {}

    def modal(self, theta: np.ndarray) -> Modes:
        """Modes of one parameter vector (the population path with one row: one implementation)."""
        return self.population_modes(np.asarray(theta, dtype=float)[None, :]).row(0)

    def theta(self) -> np.ndarray:
        return np.array([float(getattr(self, n)) for n in self.param_names])

    @abstractmethod
    def population_modes(self, thetas: np.ndarray) -> ModeSet:
        """Modes of every row of ``thetas`` (P x n_params), vectorized over the population."""

    def frequency_response(self, w: np.ndarray, *, exact: bool = False) -> np.ndarray:
        """C(jw) = C_e + C_y, the controller's gain around the loop (zero reference: it acts on e = -y through
        both inputs). This default is the realized (modal) response, exact for rational controllers;
        ``exact`` matters only to controllers whose realization approximates (see ``approximated``)."""
        ce, cy = self.modal(self.theta()).freq_response(np.asarray(w, dtype=float))
        return ce + cy

    def fopid_form(self) -> FopidForm | None:
        """The controller as a (filtered) FOPID, for analyses built on that structure; None: not one."""
        return None

    def integrating_weights(self, thetas: np.ndarray) -> np.ndarray:
        """(P, M) real: the weight w_i with which mode i of :meth:`population_modes` receives the integral
        branch's input (anti-windup feeds kb w_i (v_sat - u) into it), 0 for every other mode."""
        raise ConfigError(f"controller.anti_windup: not available for type {self.type_name!r}")


def _integral_only(controller: Controller, thetas: np.ndarray, ki_index: int) -> np.ndarray:
    """The integrating weights of a (F)OPID: the mode weights of the same parameters with ki = 1 and every
    other gain 0 (kp is a direct term, kd = 0 empties the derivative modes), so c_i = w_i."""
    th = np.array(np.atleast_2d(thetas), dtype=float)
    names = controller.param_names
    for i, name in enumerate(names):
        if name in ("kp", "ki", "kd"):
            th[:, i] = 1.0 if i == ki_index else 0.0
    return controller.population_modes(th).c.real.copy()


def _check_derivative_on(value: Any, name: str) -> str:
    if value not in ("error", "measurement"):
        raise ConfigError(f"{name} must be 'error' or 'measurement', got {value!r}")
    return value


@dataclass
class NoController(Controller):
    """Unity feedback, u = e (the Fig. 1 loop)."""

    type_name: ClassVar[str] = "none"
    param_names: ClassVar[tuple[str, ...]] = ()

    def population_modes(self, thetas: np.ndarray) -> ModeSet:
        P = np.atleast_2d(thetas).shape[0]
        return stack_modes([], np.ones(P), np.zeros(P))


@dataclass
class PID(Controller):
    """kp + ki/s + kd N_F s/(s + N_F) (eq. 83); derivative on the error or on the measurement."""

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    N_F: float = 1000.0
    derivative_on: str = "error"
    anti_windup: AntiWindup | None = None
    type_name: ClassVar[str] = "pid"
    param_docs: ClassVar[dict[str, Any]] = {
        "kp": "proportional gain",
        "ki": "integral gain (ki/s)",
        "kd": "derivative gain (kd N_F s/(s + N_F))",
        "N_F": "derivative filter bandwidth N_F, rad/s (> 0)",
        "derivative_on": ("error | measurement", "the derivative acts on e = r - y, or on -y (PI-D)"),
        "anti_windup": "{method: back_calculation, gain: kb} or {method: clamping}; a saturation first",
    }
    param_names: ClassVar[tuple[str, ...]] = ("kp", "ki", "kd")
    realize_kind: ClassVar[str | None] = "continuous"

    def integrating_weights(self, thetas: np.ndarray) -> np.ndarray:
        """1 on the integrator (the textbook back-calculation ``1/s (ki e + kb (v - u))``)."""
        return _integral_only(self, thetas, 1)

    def fopid_form(self) -> FopidForm:
        """Lam = mu = 1 (the realization's Oustaloup defaults are then unused: integer powers are exact)."""
        return FopidForm(self.kp, self.ki, self.kd, 1.0, 1.0, self.N_F, self.derivative_on)

    def __post_init__(self) -> None:
        _check_numbers(self, ("kp", "ki", "kd", "N_F"))
        if self.N_F <= 0:
            raise ConfigError(f"controller.N_F must be > 0, got {self.N_F!r}")
        _check_derivative_on(self.derivative_on, "controller.derivative_on")
        if isinstance(self.anti_windup, dict):
            self.anti_windup = AntiWindup(**self.anti_windup)

    def population_modes(self, thetas: np.ndarray) -> ModeSet:
        th = np.atleast_2d(np.asarray(thetas, dtype=float))
        kp, ki, kd = th[:, 0], th[:, 1], th[:, 2]
        P, N = th.shape[0], self.N_F
        on_error = self.derivative_on == "error"
        poles = np.tile(np.array([0.0, -N], complex), (P, 1))
        c = np.stack([ki, -kd * N * N], axis=1).astype(complex)
        drive = np.tile(np.array([True, on_error]), (P, 1))
        d_e = kp + (kd * N if on_error else 0.0)
        d_y = np.zeros(P) if on_error else kd * N
        return ModeSet(poles, c, drive, d_e, d_y)


@dataclass
class Approximation:
    """The realization of ``s^alpha`` in a simulated FOPID: Oustaloup's filter of ``2N + 1`` pole-zero pairs
    on ``band``."""

    param_docs: ClassVar[dict[str, Any]] = {
        "method": ("oustaloup", "the approximation (Oustaloup's recursive filter)"),
        "N": "order: 2N + 1 pole-zero pairs (>= 1)",
        "band": "[w_low, w_high], rad/s: where the filter follows s^alpha (0 < w_low < w_high)",
    }
    method: str = "oustaloup"
    N: int = 5
    band: tuple[float, float] = (1e-3, 1e3)

    def __post_init__(self) -> None:
        if self.method != "oustaloup":
            raise ConfigError(f"controller.approximation.method must be 'oustaloup', got {self.method!r}")
        if isinstance(self.N, bool) or not isinstance(self.N, int) or self.N < 1:
            raise ConfigError(f"controller.approximation.N must be an integer >= 1, got {self.N!r}")
        band = self.band
        if (
            not isinstance(band, (list, tuple))
            or len(band) != 2
            or not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in band)
        ):
            raise ConfigError(f"controller.approximation.band must be [w_low, w_high], got {band!r}")
        if not (0 < band[0] < band[1]):
            raise ConfigError(
                f"controller.approximation.band must satisfy 0 < w_low < w_high, got {list(band)}"
            )
        self.band = (float(band[0]), float(band[1]))


@dataclass
class FOPID(Controller):
    """kp + ki s^-lam + kd s^mu N_F/(s^mu + N_F) (eq. 85), fractional powers by Oustaloup (eqs. 11-14)."""

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    lam: float = 1.0
    mu: float = 1.0
    N_F: float = 1000.0
    derivative_on: str = "error"
    approximation: Approximation = field(default_factory=Approximation)
    anti_windup: AntiWindup | None = None
    type_name: ClassVar[str] = "fopid"
    param_docs: ClassVar[dict[str, Any]] = {
        "kp": "proportional gain",
        "ki": "integral gain (ki s^-lam)",
        "kd": "derivative gain (kd s^mu N_F/(s^mu + N_F))",
        "lam": "integral order lambda, in [0, 2]",
        "mu": "derivative order mu, in [0, 2]",
        "N_F": "derivative filter N_F/(s^mu + N_F) (eqs. 83, 85; > 0)",
        "derivative_on": ("error | measurement", "the derivative acts on e = r - y, or on -y (PI-D)"),
        "approximation": "how s^alpha is realized in simulation (the analyses also use the exact s^alpha)",
        "anti_windup": "{method: back_calculation, gain: kb} (into s^-lam's modes) or {method: clamping}",
    }
    param_names: ClassVar[tuple[str, ...]] = ("kp", "ki", "kd", "lam", "mu")
    approximated: ClassVar[bool] = True
    realize_kind: ClassVar[str | None] = "continuous"

    def integrating_weights(self, thetas: np.ndarray) -> np.ndarray:
        """The residues of the realized ``s^-lam`` on its modes (see the module docstring)."""
        return _integral_only(self, thetas, 1)

    def fopid_form(self) -> FopidForm:
        ap = self.approximation
        return FopidForm(
            self.kp, self.ki, self.kd, self.lam, self.mu, self.N_F, self.derivative_on, ap.N, ap.band
        )

    def frequency_response(self, w: np.ndarray, *, exact: bool = False) -> np.ndarray:
        """``exact``: kp + ki (jw)^-lam + kd (jw)^mu N_F / ((jw)^mu + N_F) (eq. 85, exact powers); else the
        Oustaloup realization the simulator runs."""
        if not exact:
            return super().frequency_response(w)
        w = np.asarray(w, dtype=float)
        smu = exact_power_response(self.mu, w)
        return (
            self.kp
            + self.ki * exact_power_response(-self.lam, w)
            + self.kd * smu * self.N_F / (smu + self.N_F)
        )

    def __post_init__(self) -> None:
        _check_numbers(self, ("kp", "ki", "kd", "lam", "mu", "N_F"))
        if self.N_F <= 0:
            raise ConfigError(f"controller.N_F must be > 0, got {self.N_F!r}")
        for name in ("lam", "mu"):
            if not 0.0 <= getattr(self, name) <= 2.0:
                raise ConfigError(f"controller.{name} must be in [0, 2], got {getattr(self, name)!r}")
        _check_derivative_on(self.derivative_on, "controller.derivative_on")
        if isinstance(self.approximation, dict):
            self.approximation = Approximation(**self.approximation)
        if isinstance(self.anti_windup, dict):
            self.anti_windup = AntiWindup(**self.anti_windup)

    def population_modes(self, thetas: np.ndarray) -> ModeSet:
        """Vectorized over candidates sharing a realization structure (same integer parts of lam, mu)."""
        th = np.atleast_2d(np.asarray(thetas, dtype=float))
        kp, ki, kd, lam, mu = (th[:, i] for i in range(5))
        if np.any((lam < 0) | (lam > 2) | (mu < 0) | (mu > 2)):
            raise ConfigError("controller orders lam and mu must lie in [0, 2]")
        P = th.shape[0]
        ap, N_F = self.approximation, self.N_F
        width = 2 * ap.N + 2
        ip, ic = np.full((P, width), -1.0 + 0j), np.zeros((P, width), complex)
        dp, dc = np.full((P, width), -1.0 + 0j), np.zeros((P, width), complex)
        d_e = kp.copy()
        d_der = np.zeros(P)
        for rows in _structure_groups(lam).values():  # ki s^-lam
            gain, z, p = negative_power_zpk(lam[rows], ap.N, ap.band)
            if p.shape[1] == 0:
                d_e[rows] += ki[rows] * gain
                continue
            direct, res = residues_batch(ki[rows] * gain, z, p)
            d_e[rows] += direct
            ip[rows, : p.shape[1]], ic[rows, : p.shape[1]] = p, res
        for rows in _structure_groups(mu).values():  # s^mu N/(s^mu + N) = N / (1 + F), F = N s^-mu
            if float(mu[rows[0]]) == 0.0:  # s^0: F = N_F, no modes
                gain = negative_power_zpk(mu[rows], ap.N, ap.band)[0]
                d_der[rows] = N_F / (1.0 + gain * N_F)
                continue
            roots, folded, direct = _derivative_rows(mu[rows], ap.N, ap.band, N_F)
            n = roots.shape[1]
            d_der[rows] = direct
            dp[rows, :n], dc[rows, :n] = roots, folded
        dc *= kd[:, None]
        d_der *= kd
        on_error = self.derivative_on == "error"
        d_y = np.zeros(P)
        if on_error:
            d_e += d_der
        else:
            d_y += d_der
        drive = np.concatenate([np.ones((P, width), bool), np.full((P, width), on_error)], axis=1)
        return ModeSet(np.concatenate([ip, dp], axis=1), np.concatenate([ic, dc], axis=1), drive, d_e, d_y)


def _check_numbers(obj: Any, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise ConfigError(f"controller.{name} must be a finite number, got {value!r}")
        setattr(obj, name, float(value))


REGISTRY: dict[str, type[Controller]] = {
    NoController.type_name: NoController,
    PID.type_name: PID,
    FOPID.type_name: FOPID,
}
