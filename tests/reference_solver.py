"""An independent converged reference for the linear loop: scipy's Radau at tight tolerance, dead time by the
method of steps, controller realized from :mod:`fopidlab.models.fractional`'s cascade form (not the
simulator's
modal form). Used by tests/test_simulation.py to prove the kernel's discretization converged."""

from __future__ import annotations

import numpy as np
import scipy.integrate

from fopidlab.models.fractional import RationalApprox, fractional_power, oustaloup


def _power(order: float) -> RationalApprox:
    """s^-order realized as the simulator's convention (exact integrator, band-limited second one at 2)."""
    if order >= 2.0:
        return fractional_power(-1.0) * oustaloup(-(order - 1.0))
    return fractional_power(-order)


def _ss(ra: RationalApprox):
    if len(ra.poles) == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[ra.gain]])
    return ra.cascade_ss()


def controller_ss(kind: str, theta, N_F: float):
    """(branches) list of (A, B, C, D, gain, on_error_or_measurement) realizing kp + ki I + kd D."""
    if kind == "pid":
        kp, ki, kd = theta
        lam, mu = 1.0, 1.0
    else:
        kp, ki, kd, lam, mu = theta
    AI, BI, CI, DI = _ss(_power(lam))
    AF, BF, CF, DF = _ss(_power(mu))
    CF, DF = CF * N_F, DF * N_F  # F = N_F s^-mu
    # N_F/(1+F): x' = (AF - BF CF/(1+DF)) x + BF/(1+DF) in, out = N_F (-CF x + in)/(1+DF)
    s = 1.0 / (1.0 + DF[0, 0])
    AD = AF - BF @ CF * s
    BD = BF * s
    CD = -CF * s * N_F
    DD = np.array([[s * N_F]])
    return kp, (AI, BI, CI, DI, ki), (AD, BD, CD, DD, kd)


def _zero(t: float) -> float:
    return 0.0


def _delayed(u_of, sol, L):
    return lambda t: u_of(sol(t - L))


def reference_step(plant, kind, theta, *, N_F=1000.0, derivative_on="error", t_final=10.0, r=1.0, grid=1e-4):
    A, B, C, D = plant.state_space()
    L = float(plant.delay)
    kp, (AI, BI, CI, DI, ki), (AD, BD, CD, DD, kd) = controller_ss(kind, theta, N_F)
    n, nI, nD = A.shape[0], AI.shape[0], AD.shape[0]
    on_err = derivative_on == "error"

    def u_of(z):
        xp, xI, xD = z[:n], z[n : n + nI], z[n + nI :]
        y = (C @ xp)[0]
        e = r - y
        d = e if on_err else -y
        return kp * e + ki * ((CI @ xI)[0] + DI[0, 0] * e) + kd * ((CD @ xD)[0] + DD[0, 0] * d)

    def rhs_factory(w_fun):
        def rhs(t, z):
            xp, xI, xD = z[:n], z[n : n + nI], z[n + nI :]
            y = (C @ xp)[0]
            e = r - y
            d = e if on_err else -y
            return np.concatenate(
                [A @ xp + B[:, 0] * w_fun(t), AI @ xI + BI[:, 0] * e, AD @ xD + BD[:, 0] * d]
            )

        return rhs

    z = np.zeros(n + nI + nD)
    prev = None
    sols = []
    t0 = 0.0
    while t0 < t_final - 1e-12:
        t1 = min(t0 + L, t_final)
        w_fun = _zero if prev is None else _delayed(u_of, prev, L)
        sol = scipy.integrate.solve_ivp(
            rhs_factory(w_fun), (t0, t1), z, method="Radau", rtol=1e-10, atol=1e-12, dense_output=True
        )
        z = sol.y[:, -1]
        sols.append((t0, t1, sol.sol))
        prev = sol.sol
        t0 = t1
    t = np.minimum(np.arange(0.0, t_final + grid / 2, grid), t_final)
    y = np.empty_like(t)
    for a, b, s in sols:
        m = (t >= a) & (t <= b + 1e-12)
        y[m] = (C @ s(t[m])[:n])[0]
    return t, y
