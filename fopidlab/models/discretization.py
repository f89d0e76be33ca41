"""Exact discretization of the loop's linear blocks: one module for every simulator of the project.

The batched engine (:mod:`fopidlab.sim.engine`, its continuous and its sampled-controller kernels), the
diagnosis' record simulations, the controller realizations (:mod:`fopidlab.models.realize`) and the system
identification (:mod:`fopidlab.sysid.arx`, :class:`fopidlab.models.plants.ArxPlant`) all step linear
time-invariant blocks over a step ``h`` under an assumed input signal model. Everything here is exact for
that model:

* first-order hold (FOH, ramp invariant; the input is linear between samples):
  ``x[k+1] = Phi x[k] + G0 u[k] + G1 u[k+1]`` (:func:`foh_matrices`, modally :func:`foh_modal`);
* zero-order hold (ZOH; the input is held): ``x[k+1] = Phi x[k] + Gamma(h) u[k]`` (:func:`zoh_matrices`,
  :func:`gamma_tau` for a part ``tau`` of the step, :func:`zoh_modes` per first-order mode, and the
  transfer-function conversions :func:`continuous_to_discrete_zoh` / :func:`discrete_to_continuous_zoh`);
* a dead time ``L = (D + f) h`` that is not a multiple of the step, for either hold
  (:func:`delayed_input_weights`): the ZOH input switches ``f h`` into the sample, the FOH input is the
  linear interpolation of the delayed samples;
* a controller reduced to first-order modes (:func:`mode_coefficients`): each mode's exact step for a
  piecewise-linear measurement and a piecewise-constant reference.

Where the matrix exponential of an augmented matrix is the general method, a diagonal (modal) form
replaces it with the scalar functions phi1(z) = (e^z - 1)/z and phi2(z) = (e^z - 1 - z)/z^2 of the
eigenvalues (:func:`phi12`, the one implementation: its series near z = 0 keeps an integrator, the slow
Oustaloup poles and the complex fractional-oscillator modes exact, where e^z - 1 would cancel). The modal
path is used where it is faster: a controller's modes (already diagonal), a realization's modes, and a
dead-time grid on one plant (one eigendecomposition, then a few flops per delay). tests/test_discretization.py
checks every function against scipy.signal.cont2discrete, scipy.linalg.expm or a fine-step integration.
"""

from __future__ import annotations

import functools
import math
import warnings

import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.models.controllers import ModeSet

__all__ = [
    "Modal",
    "continuous_to_discrete_zoh",
    "delayed_input_weights",
    "discrete_to_continuous_zoh",
    "foh_matrices",
    "foh_modal",
    "gamma_tau",
    "modal_basis",
    "mode_coefficients",
    "phi12",
    "split_delay",
    "zoh_matrices",
    "zoh_modes",
    "zoh_transfer_function",
]

#: (eigenvalues, V, V^-1 B) of a diagonalizable A with a well-conditioned eigenbasis, else None
Modal = tuple[np.ndarray, np.ndarray, np.ndarray] | None

#: |z| below which phi1, phi2 use their Taylor series (5 terms: truncation error < |z|^5 / 120 ~ 1e-12)
_SERIES_RADIUS = 1e-2


# --------------------------------------------------------------------------------------------------------
# Matrix exponential of the augmented matrix (general A)
# --------------------------------------------------------------------------------------------------------


def foh_matrices(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi, G0, G1 with x[k+1] = Phi x[k] + G0 u[k] + G1 u[k+1] exact for u linear over the step.

    Memoized (read-only results): a model fit simulates the same few plants at the same steps in every
    call (the diagnosis' candidates, the engine's sub-stepping levels), and the exponential dominated."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    return _foh_cached(A.shape, B.shape, A.tobytes(), B.tobytes(), float(h))


@functools.lru_cache(maxsize=4096)
def _foh_cached(
    a_shape: tuple[int, ...], b_shape: tuple[int, ...], a: bytes, b: bytes, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import scipy.linalg

    A: np.ndarray = np.frombuffer(a).reshape(a_shape)
    B: np.ndarray = np.frombuffer(b).reshape(b_shape)
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * h
    M[:n, n : n + m] = B * h
    M[n : n + m, n + m :] = np.eye(m)
    E = scipy.linalg.expm(M)
    out = (E[:n, :n].copy(), E[:n, n : n + m] - E[:n, n + m :], E[:n, n + m :].copy())
    for x in out:
        x.setflags(write=False)
    return out


def zoh_matrices(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi = e^{Ah}, Gamma = int_0^h e^{As} ds B: x[k+1] = Phi x[k] + Gamma u exact for u held over h."""
    import scipy.linalg

    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * h
    M[:n, n:] = B * h
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]


# --------------------------------------------------------------------------------------------------------
# Modal form: phi functions of the eigenvalues
# --------------------------------------------------------------------------------------------------------


def phi12(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """phi1 = (e^z - 1)/z and phi2 = (e^z - 1 - z)/z^2, accurate for small |z| (series) and complex z."""
    z = np.asarray(z, dtype=complex)
    small = np.abs(z) < _SERIES_RADIUS
    if z.ndim == 0:  # (a scalar: both branches, as the arrays' elements)
        z = z[None]
        small = small[None]
        phi1, phi2 = _phi12_parts(z, small)
        return phi1[0], phi2[0]
    return _phi12_parts(z, small)


def _phi12_parts(z: np.ndarray, small: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`phi12`'s series on the ``small`` elements and its closed form on the others, each formula
    evaluated only where it is used (elementwise: the same numbers as evaluating both everywhere and
    selecting, at half the work; checked in tests/test_discretization.py)."""
    phi1 = np.empty_like(z)
    phi2 = np.empty_like(z)
    if small.all():
        zs = z
        phi1[...] = 1 + zs / 2 + zs**2 / 6 + zs**3 / 24 + zs**4 / 120
        phi2[...] = 0.5 + zs / 6 + zs**2 / 24 + zs**3 / 120 + zs**4 / 720
        return phi1, phi2
    zs = z[small]
    phi1[small] = 1 + zs / 2 + zs**2 / 6 + zs**3 / 24 + zs**4 / 120
    phi2[small] = 0.5 + zs / 6 + zs**2 / 24 + zs**3 / 120 + zs**4 / 720
    big = ~small
    zb = z[big]
    ez = np.exp(zb)
    phi1[big] = (ez - 1) / zb
    phi2[big] = (ez - 1 - zb) / zb**2
    return phi1, phi2


def modal_basis(A: np.ndarray, B: np.ndarray, max_cond: float = 1e6) -> Modal:
    """(eigenvalues, V, V^-1 B) when A is diagonalizable with cond(V) < ``max_cond``, else None: then
    Gamma(tau) or the FOH pair for any step cost a few flops instead of a matrix exponential."""
    if not A.size:
        return None
    lam, V = np.linalg.eig(A)
    if not np.linalg.cond(V) < max_cond:
        return None
    return lam, V, np.linalg.solve(V, B[:, 0].astype(complex))


def gamma_tau(A: np.ndarray, B: np.ndarray, tau: float, modal: Modal = None) -> np.ndarray:
    """Gamma(tau) = int_0^tau e^{A s} ds B (single input, shape (n,)), modally when ``modal`` is given:
    V diag(tau phi1(lambda tau)) V^-1 B (an integrator's lambda = 0 is exact through phi1's series)."""
    if modal is None:
        return zoh_matrices(A, B, tau)[1][:, 0]
    lam, V, W = modal
    phi1, _ = phi12(lam * tau)
    return np.real(V @ (tau * phi1 * W))


def foh_modal(A: np.ndarray, B: np.ndarray, h: float, modal: Modal = None) -> tuple[np.ndarray, ...]:
    """:func:`foh_matrices` for a single input, (Phi, g0, g1) with g0, g1 of shape (n,), modally when the
    eigenbasis is given: G1 = V diag(h phi2(lambda h)) V^-1 B, G0 = V diag(h phi1(lambda h)) V^-1 B - G1."""
    if modal is None:
        Phi, G0, G1 = foh_matrices(A, B, h)
        return Phi, G0[:, 0], G1[:, 0]
    lam, V, W = modal
    phi1, phi2 = phi12(lam * h)
    Phi = np.real((V * np.exp(lam * h)[None, :]) @ np.linalg.inv(V))
    g1 = np.real(V @ (h * phi2 * W))
    g0 = np.real(V @ (h * phi1 * W)) - g1
    return Phi, g0, g1


def zoh_modes(poles: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Per first-order mode x' = p x + in, the exact ZOH step x[k+1] = x[k] + (a - 1) x[k] + b in[k] as
    (a - 1, b) = (z phi1(z), h phi1(z)), z = p h: ``a - 1`` without the cancellation of e^z - 1, which a
    single-precision realization of a slow pole needs (a itself rounds to 1)."""
    z = np.asarray(poles, dtype=complex) * h
    phi1, _ = phi12(z)
    return z * phi1, h * phi1


def mode_coefficients(modes: ModeSet, h: float) -> tuple[np.ndarray, ...]:
    """Per-mode (a, g, b_r, b1), arrays (P, M), of the shifted mode state the engine carries.

    A mode (its state scaled by its output weight, u = sum Re x) steps exactly for a piecewise-linear y as
    x[k+1] = a x[k] + b_r r + b0 y[k] + b1 y[k+1]: the reference enters through the exact ZOH gain (it is
    piecewise constant), the measurement through the FOH gains b0, b1. The engine carries z = x - b1 y
    instead, which steps as z[k+1] = a z[k] + g y[k] + b_r r with g = a b1 + b0: one coefficient less per
    mode and no wait for y[k+1] (u then adds sum(b1) y[k+1]).

    Real poles and weights (a PID's, a FOPID's with mu <= 1) take :func:`_mode_coefficients_real`: the same
    numbers, real arrays.
    """
    if not modes.poles.imag.any() and not modes.c.imag.any():
        return _mode_coefficients_real(modes.poles.real, modes.c.real, modes.drive_e, h)
    return _mode_coefficients_complex(modes, h)


def _mode_coefficients_complex(modes: ModeSet, h: float) -> tuple[np.ndarray, ...]:
    """:func:`mode_coefficients` in complex arithmetic (any poles)."""
    p = modes.poles
    phi1, phi2 = phi12(p * h)
    return _coefficients(np.exp(p * h), phi1, phi2, modes.c, modes.drive_e, h)


def _coefficients(
    e: np.ndarray, phi1: np.ndarray, phi2: np.ndarray, c: np.ndarray, drive_e: np.ndarray, h: float
) -> tuple[np.ndarray, ...]:
    """(a, g, b_r, b1) of :func:`mode_coefficients` from e^(p h), phi1 and phi2 of p h (either path)."""
    g1 = h * phi2
    g0 = h * phi1 - g1
    b_r = np.where(drive_e, c * (g0 + g1), 0.0)
    a = np.where(c == 0, 0.0, e)
    b0, b1 = -c * g0, -c * g1
    return a, a * b1 + b0, b_r, b1


def _mode_coefficients_real(
    p: np.ndarray, c: np.ndarray, drive_e: np.ndarray, h: float
) -> tuple[np.ndarray, ...]:
    """:func:`_mode_coefficients_complex` of real poles ``p`` and weights ``c``, operation for operation
    numpy's complex arithmetic on them (tests/test_fopid_setup.py compares the two bit for bit): a complex
    product of real operands is their real product, z**2, z**3, z**4 are z z, (z z) z, (z z)(z z), a
    quotient is Smith's, a (1/b), not a / b, and the exponential is the complex one's (glibc's exp; numpy's
    own real exp rounds 6 % of arguments otherwise)."""
    z = p * h
    e = np.exp(z.astype(complex)).real
    small = np.abs(z) < _SERIES_RADIUS
    phi1 = np.empty_like(z)
    phi2 = np.empty_like(z)
    zs = z[small]
    z2 = zs * zs
    z3, z4 = z2 * zs, z2 * z2
    phi1[small] = 1 + zs * (1 / 2) + z2 * (1 / 6) + z3 * (1 / 24) + z4 * (1 / 120)
    phi2[small] = 0.5 + zs * (1 / 6) + z2 * (1 / 24) + z3 * (1 / 120) + z4 * (1 / 720)
    big = ~small
    zb, eb = z[big], e[big]
    phi1[big] = (eb - 1) * (1 / zb)
    phi2[big] = (eb - 1 - zb) * (1 / (zb * zb))
    return _coefficients(e, phi1, phi2, c, drive_e, h)


# --------------------------------------------------------------------------------------------------------
# Dead time that is not a multiple of the step
# --------------------------------------------------------------------------------------------------------


def split_delay(L: float, h: float) -> tuple[int, float]:
    """A dead time as ``L = (Di + f) h`` with the integer ``Di`` and the fraction ``0 <= f < 1`` (a fraction
    below 1e-9 is rounded to 0, so that a dead time that is a multiple of the step stays one)."""
    Di = int(math.floor(L / h + 1e-9))
    f = L / h - Di
    return Di, (0.0 if f < 1e-9 else f)


def delayed_input_weights(
    A: np.ndarray, B: np.ndarray, D: float, L: float, h: float, hold: str, modal: Modal = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Exact step of a single-input plant behind the dead time ``L = (Di + f) h``, for a sampled input v.

    Returns ``Phi (n, n), G (3, n), H (3,), Di`` with ``x[k+1] = Phi x[k] + sum_j G[j] v[k-Di-1+j]`` and the
    direct feed-through ``sum_j H[j] v[k-Di-1+j]`` at sample k (D the plant's D). ZOH: the delayed held input
    switches from ``v[k-Di-1]`` to ``v[k-Di]`` at ``f h`` into the sample (``G[0] = e^{A(1-f)h} Gamma(f h)``,
    ``G[1] = Gamma((1-f) h)``). FOH: the delayed input is the linear interpolation of the samples, and the
    ramp-invariant pair (G0, G1) is spread over three samples. ``modal`` (:func:`modal_basis`) speeds up the
    fractional part Gamma((1-f) h) of a dead-time grid; the full-step matrices are matrix exponentials.
    """
    if hold not in ("zoh", "foh"):
        raise ValueError(f"hold must be 'zoh' or 'foh', not {hold!r}")
    if modal is None:
        A = np.ascontiguousarray(A, dtype=float)
        B = np.ascontiguousarray(B, dtype=float)
        return _delayed_cached(A.shape, B.shape, A.tobytes(), B.tobytes(), float(D), float(L), float(h), hold)
    return _delayed_input_weights(A, B, D, L, h, hold, modal)


@functools.lru_cache(maxsize=4096)
def _delayed_cached(
    a_shape: tuple[int, ...],
    b_shape: tuple[int, ...],
    a: bytes,
    b: bytes,
    D: float,
    L: float,
    h: float,
    hold: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """:func:`delayed_input_weights` memoized on its (immutable) arguments, results read-only: a fit or a
    diagnosis simulates the same few plants at the same step thousands of times (one exponential each)."""
    A: np.ndarray = np.frombuffer(a).reshape(a_shape)
    B: np.ndarray = np.frombuffer(b).reshape(b_shape)
    out = _delayed_input_weights(A, B, D, L, h, hold, None)
    for x in out[:3]:
        x.setflags(write=False)
    return out


def _delayed_input_weights(
    A: np.ndarray, B: np.ndarray, D: float, L: float, h: float, hold: str, modal: Modal
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    n = A.shape[0]
    Di, f = split_delay(L, h)
    G = np.zeros((3, n))
    H = np.zeros(3)
    if n == 0:
        Phi = np.zeros((0, 0))
    elif hold == "zoh":
        Phi, Gh = zoh_matrices(A, B, h)
        Gh = Gh[:, 0]
        # Gamma(h) = Gamma((1-f) h) + e^{A(1-f)h} Gamma(f h): the first-part matrix is the difference
        G[1] = gamma_tau(A, B, (1.0 - f) * h, modal) if f > 0 else Gh
        G[0] = Gh - G[1]
    else:
        Phi, g0, g1 = foh_modal(A, B, h)
        G[0] = f * g0
        G[1] = (1.0 - f) * g0 + f * g1
        G[2] = (1.0 - f) * g1
    if hold == "zoh":
        H[0 if f > 0 else 1] = D
    else:
        H[0], H[1] = f * D, (1.0 - f) * D
    return Phi, G, H, Di


# --------------------------------------------------------------------------------------------------------
# Transfer functions: ZOH equivalent and its inverse
# --------------------------------------------------------------------------------------------------------


def zoh_transfer_function(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, ts: float
) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) in powers of z of the state space's ZOH equivalent at ``ts`` (den monic)."""
    import scipy.signal

    Ad, Bd = zoh_matrices(np.atleast_2d(A), np.atleast_2d(B), ts)
    num, den = scipy.signal.ss2tf(Ad, Bd, C, D)
    return np.atleast_1d(np.squeeze(num)), den


def continuous_to_discrete_zoh(num: np.ndarray, den: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH equivalent at ``ts`` of num/den (descending powers of s) as (b, a) in powers of z^-1, a[0] = 1
    (S&B eq. 31 -> eq. 30); the inverse is :func:`discrete_to_continuous_zoh`."""
    import scipy.signal

    A, B, C, D = scipy.signal.tf2ss(np.asarray(num, float), np.asarray(den, float))
    numd, dend = zoh_transfer_function(A, B, C, D, ts)
    b = np.zeros(dend.size)
    b[-numd.size :] = numd  # same length as the denominator: powers z^n .. z^0 = z^-0 .. z^-n after z^-n
    return b / dend[0], dend / dend[0]


def discrete_to_continuous_zoh(
    numz: np.ndarray, denz: np.ndarray, ts: float
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse zero-order hold: the continuous (num, den) whose ZOH equivalent at ``ts`` is numz/denz.

    Uses the matrix logarithm of the augmented discrete system [[Ad, Bd], [0, 1]] (the inverse of
    :func:`zoh_matrices`' exponential); requires no discrete pole on the negative real axis (then no real
    continuous equivalent exists). Memoized on the coefficients' bytes (copies handed out; a refusal is
    raised again every time): ``ArxPlant.transfer_function`` is this, and a diagnosis of an ARX model asks
    for the same few plants' transfer functions thousands of times (a matrix logarithm each was ~80 % of
    an open-loop ARX diagnosis).
    """
    numz = np.ascontiguousarray(numz, dtype=float)
    denz = np.ascontiguousarray(denz, dtype=float)
    (num, den), caught = _d2c_cached(numz.shape, numz.tobytes(), denz.shape, denz.tobytes(), float(ts))
    for message, category in caught:  # scipy's warnings (badly conditioned coefficients), on every call
        warnings.warn(message, category, stacklevel=2)
    return num.copy(), den.copy()


@functools.lru_cache(maxsize=256)
def _d2c_cached(
    num_shape: tuple[int, ...], num: bytes, den_shape: tuple[int, ...], den: bytes, ts: float
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[tuple[str, type[Warning]], ...]]:
    """:func:`discrete_to_continuous_zoh` memoized on the coefficients' bytes, with the warnings computing it
    raised: an ARX plant's transfer function is this matrix logarithm, and a stability or margin sweep asks
    for it at every frequency it evaluates (~100 times per command). A refusal is not memoized (it raises
    before the logarithm, cheaply, with the warnings raised before it)."""
    rec: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            out = _discrete_to_continuous_zoh(
                np.frombuffer(num).reshape(num_shape), np.frombuffer(den).reshape(den_shape), ts
            )
    except ConfigError:
        for w in rec:
            warnings.warn(str(w.message), w.category, stacklevel=3)
        raise
    for x in out:
        x.setflags(write=False)
    return out, tuple((str(w.message), w.category) for w in rec)


#: the spectral logarithm is taken where the eigenvalues are at least this far apart (relative to the
#: largest) and the eigenvector matrix is at most this ill-conditioned; else scipy's logm
_LOG_SEPARATION = 1e-6
_LOG_CONDITION = 1e8


def _real_log(M: np.ndarray) -> np.ndarray:
    """The principal logarithm of a real matrix without eigenvalues on the closed negative real axis: by
    its eigendecomposition, ``V diag(log w) V^-1``, where the eigenvalues are distinct and the eigenvectors
    well conditioned (an ARX model's augmented ZOH matrix, almost always), else by ``scipy.linalg.logm``
    (a repeated eigenvalue: an integrator beside the augmented 1). Why: logm's inverse scaling and squaring
    is ~3 ms of Python on a 3 x 3 matrix, the eigendecomposition ~30 us, and a joint ARX refit converts
    every Jacobian column's plant (4 of 5 of an open-loop ARX diagnosis's time went to logm). The two agree
    to ~1e-14 relative on such matrices (tests/test_discretization.py)."""
    import scipy.linalg

    w, V = np.linalg.eig(M)
    scale = max(1.0, float(np.max(np.abs(w))))
    gaps = np.abs(w[:, None] - w[None, :]) + np.eye(w.size) * scale
    if float(np.min(gaps)) > _LOG_SEPARATION * scale and np.linalg.cond(V) < _LOG_CONDITION:
        return (V * np.log(w)) @ np.linalg.inv(V)
    return scipy.linalg.logm(M)


def _discrete_to_continuous_zoh(
    numz: np.ndarray, denz: np.ndarray, ts: float
) -> tuple[np.ndarray, np.ndarray]:
    import scipy.linalg
    import scipy.signal

    numz = np.trim_zeros(numz, "f")  # b0 = 0 is the usual ARX: a lower degree
    Ad, Bd, Cd, Dd = scipy.signal.tf2ss(numz if numz.size else [0.0], denz)
    n = Ad.shape[0]
    poles = np.linalg.eigvals(Ad)
    if np.any((np.abs(poles.imag) < 1e-12) & (poles.real <= 0)):
        raise ConfigError("plant: an ARX pole on the negative real axis has no continuous ZOH equivalent")
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = Ad
    M[:n, n:] = Bd
    M[n, n] = 1.0
    Lg = _real_log(M)
    Lg = np.real_if_close(Lg, tol=1e6).real / ts
    A, B = Lg[:n, :n], Lg[:n, n:]
    num, den = scipy.signal.ss2tf(A, B, Cd, Dd)
    num = num.ravel()
    lead = np.flatnonzero(np.abs(num) > 1e-12 * np.abs(num).max())
    return num[lead[0] :] if lead.size else num[-1:], den.ravel()
