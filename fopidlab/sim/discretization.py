"""Exact discretization of the loop's linear blocks: one module for every simulator of the project.

The batched engine (:mod:`fopidlab.sim.engine`), the sampled-controller kernel, the diagnosis' record
simulations, the realizations and the system identification all step linear time-invariant blocks over a
step ``h`` under an assumed input signal model. Everything here is exact for that model:

* first-order hold (FOH, ramp invariant; the input is linear between samples):
  ``x[k+1] = Phi x[k] + G0 u[k] + G1 u[k+1]`` (:func:`foh_matrices`, modally :func:`foh_modal`);
* zero-order hold (ZOH; the input is held): ``x[k+1] = Phi x[k] + Gamma(h) u[k]`` (:func:`zoh_matrices`,
  :func:`gamma_tau` for a part ``tau`` of the step);
* a dead time ``L = (D + f) h`` that is not a multiple of the step, for either hold
  (:func:`delayed_input_weights`): the ZOH input switches ``f h`` into the sample, the FOH input is the
  linear interpolation of the delayed samples;
* a controller reduced to first-order modes (:func:`mode_coefficients`): each mode's exact step for a
  piecewise-linear measurement and a piecewise-constant reference, through ``phi1``, ``phi2``
  (:func:`phi12`), which stay accurate for the slow and the complex modes of the Oustaloup filters.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from fopidlab.models.controllers import ModeSet

__all__ = [
    "Modal",
    "delayed_input_weights",
    "foh_matrices",
    "foh_modal",
    "gamma_tau",
    "modal_basis",
    "mode_coefficients",
    "phi12",
    "split_delay",
    "zoh_matrices",
]

#: (eigenvalues, V, V^-1 B) of a diagonalizable A with a well-conditioned eigenbasis, else None
Modal = tuple[np.ndarray, np.ndarray, np.ndarray] | None


def foh_matrices(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi, G0, G1 with x[k+1] = Phi x[k] + G0 u[k] + G1 u[k+1] exact for u linear over the step."""
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * h
    M[:n, n : n + m] = B * h
    M[n : n + m, n + m :] = np.eye(m)
    E = scipy.linalg.expm(M)
    Phi, Gam, Lam = E[:n, :n], E[:n, n : n + m], E[:n, n + m :]
    return Phi, Gam - Lam, Lam


def zoh_matrices(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi = e^{Ah}, Gamma = int_0^h e^{As} ds B: x[k+1] = Phi x[k] + Gamma u exact for u held over h."""
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * h
    M[:n, n:] = B * h
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]


def phi12(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """phi1 = (e^z - 1)/z and phi2 = (e^z - 1 - z)/z^2, accurate for small |z| (series) and complex z."""
    z = np.asarray(z, dtype=complex)
    small = np.abs(z) < 1e-2
    zs = np.where(small, 0.0, z)
    zs_safe = np.where(small, 1.0, zs)
    ez = np.exp(zs)
    phi1 = np.where(small, 1 + z / 2 + z**2 / 6 + z**3 / 24 + z**4 / 120, (ez - 1) / zs_safe)
    phi2 = np.where(small, 0.5 + z / 6 + z**2 / 24 + z**3 / 120 + z**4 / 720, (ez - 1 - zs) / zs_safe**2)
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
    V diag(tau phi1(lambda tau)) V^-1 B (phi1's series near 0, so an integrator's lambda = 0 is exact)."""
    if modal is None:
        return zoh_matrices(A, B, tau)[1][:, 0]
    lam, V, W = modal
    z = lam * tau
    small = np.abs(z) < 1e-3
    zs = np.where(small, 1.0, z)
    phi1 = np.where(small, 1.0 + z / 2.0 + z * z / 6.0 + z**3 / 24.0, np.expm1(zs) / zs)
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


def mode_coefficients(modes: ModeSet, h: float) -> tuple[np.ndarray, ...]:
    """Per-mode (a, g, b_r, b1), arrays (P, M), of the shifted mode state the engine carries.

    A mode (its state scaled by its output weight, u = sum Re x) steps exactly for a piecewise-linear y as
    x[k+1] = a x[k] + b_r r + b0 y[k] + b1 y[k+1]: the reference enters through the exact ZOH gain (it is
    piecewise constant), the measurement through the FOH gains b0, b1. The engine carries z = x - b1 y
    instead, which steps as z[k+1] = a z[k] + g y[k] + b_r r with g = a b1 + b0: one coefficient less per
    mode and no wait for y[k+1] (u then adds sum(b1) y[k+1]).
    """
    p = modes.poles
    phi1, phi2 = phi12(p * h)
    a = np.exp(p * h)
    g1 = h * phi2
    g0 = h * phi1 - g1
    c = modes.c
    b_r = np.where(modes.drive_e, c * (g0 + g1), 0.0)
    inert = c == 0
    a = np.where(inert, 0.0, a)
    b0, b1 = -c * g0, -c * g1
    return a, a * b1 + b0, b_r, b1
