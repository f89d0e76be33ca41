"""An independent converged reference for the linear loop: scipy's Radau at tight tolerance, dead time by the
method of steps, controller realized from :mod:`fopidlab.models.fractional`'s cascade form (not the
simulator's modal form). Used by tests/test_simulation.py to prove the kernel's discretization converged.

:func:`reference_response` drives the loop with piecewise-constant reference and disturbance sequences (the
integration restarts at every event and at every event delayed by the dead time, where the plant input
jumps); :func:`reference_open_loop` drives the plant alone with a sampled input under either hold."""

from __future__ import annotations

import bisect

import numpy as np
import scipy.integrate

from fopidlab.models.fractional import RationalApprox, fractional_power, oustaloup
from fopidlab.sim.excitation import Signal

#: converged far below the tests' 1e-3 .. 5e-3: the PID step response of test_simulation (Table 7 ISE gains,
#: derivative on the error, 10 s) at rtol 1e-8 / atol 1e-10 differs from rtol 1e-10 / atol 1e-12 by at most
#: 2.4e-11 (of y ~ 1), at 1.2 instead of 2.0 s CPU (measured 2026-12-24)
_TOL = {"method": "Radau", "rtol": 1e-8, "atol": 1e-10, "dense_output": True}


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


class _History:
    """The piecewise dense solution, looked up by time (the method of steps reads it a dead time back)."""

    def __init__(self) -> None:
        self.pieces: list[tuple[float, float, object]] = []
        self.starts: list[float] = []

    def add(self, a: float, b: float, sol: object) -> None:
        self.pieces.append((a, b, sol))
        self.starts.append(a)

    def __call__(self, t: float) -> np.ndarray:
        i = max(0, bisect.bisect_right(self.starts, t + 1e-15) - 1)
        a, b, sol = self.pieces[i]
        return sol(min(t, b))

    def many(self, t: np.ndarray) -> np.ndarray:
        """``self(tk)`` for every tk, as columns: the same piece per point, each piece's dense output
        evaluated once on all its points (a point-by-point loop cost seconds per reference)."""
        idx = np.maximum(0, np.searchsorted(np.asarray(self.starts), t + 1e-15, side="right") - 1)
        out = None
        for i in np.unique(idx):
            at = np.flatnonzero(idx == i)
            a, b, sol = self.pieces[i]
            z = sol(np.minimum(t[at], b))
            if out is None:
                out = np.empty((z.shape[0], len(t)))
            out[:, at] = z
        return out


def _breakpoints(t_final: float, L: float, events: list[float]) -> np.ndarray:
    """Where the integration restarts: the events, the events a dead time later (the delayed input jumps) and
    the multiples of L (method of steps)."""
    pts = set(np.arange(0.0, t_final, L).tolist()) if L > 0 else {0.0}
    for e in events:
        pts.update([e, e + L])
    pts = np.array(sorted(p for p in pts if 0 <= p < t_final - 1e-12))
    return np.append(pts[np.concatenate([[True], np.diff(pts) > 1e-12])], t_final)


def reference_response(
    plant, kind, theta, *, N_F=1000.0, derivative_on="error", t_final=10.0,
    r: Signal | None = None, d_u: Signal | None = None, d_y: Signal | None = None, grid=1e-4,
):  # fmt: skip
    """(t, y, u) of the linear loop on ``grid`` under the reference r (default a unit step at 0), an input
    disturbance d_u added at the plant (after the dead time) and an output disturbance d_y added to y.
    Right limits at the grid points."""
    r = r if r is not None else Signal.step(1.0)
    d_u = d_u if d_u is not None else Signal()
    d_y = d_y if d_y is not None else Signal()
    A, B, C, D = plant.state_space()
    L = float(plant.delay)
    kp, (AI, BI, CI, DI, ki), (AD, BD, CD, DD, kd) = controller_ss(kind, theta, N_F)
    n, nI = A.shape[0], AI.shape[0]
    on_err = derivative_on == "error"

    def scalar(sig: Signal):
        times, values, initial = sig.times.tolist(), sig.values.tolist(), sig.initial

        def value(t: float) -> float:
            i = bisect.bisect_right(times, t)
            return values[i - 1] if i else initial

        return value

    r_at, dy_at, du_at = scalar(r), scalar(d_y), scalar(d_u)

    def many(sig: Signal, t: np.ndarray) -> np.ndarray:
        """``scalar(sig)`` at every t."""
        i = np.searchsorted(sig.times, t, side="right")
        values = np.append(float(sig.initial), np.asarray(sig.values, float))
        return values[i]  # i = 0: before the first event, the initial value

    def at(sig, t: float, eps: float) -> float:
        return sig(t + eps)  # inside an interval: the value on it (eps off the left end)

    def parts(z, t, eps):
        xp, xI, xD = z[:n], z[n : n + nI], z[n + nI :]
        ym = (C @ xp)[0] + at(dy_at, t, eps)
        e = at(r_at, t, eps) - ym
        return xp, xI, xD, ym, e, (e if on_err else -ym)

    def u_of(z, t, eps=0.0):
        _, xI, xD, _, e, d = parts(z, t, eps)
        return kp * e + ki * ((CI @ xI)[0] + DI[0, 0] * e) + kd * ((CD @ xD)[0] + DD[0, 0] * d)

    hist = _History()
    t_bp = _breakpoints(t_final, L, [float(x) for x in (*r.times, *d_y.times, *d_u.times) if 0 < x < t_final])
    z = np.zeros(n + nI + AD.shape[0])
    # rhs's exact Jacobian: constant (the delayed input w reads the history, not z; e and d are -C x_p plus
    # terms without z); given to Radau instead of its finite differences of rhs
    nD = AD.shape[0]
    jac = np.zeros((z.size, z.size))
    jac[:n, :n] = A
    jac[n : n + nI, :n] = -np.outer(BI[:, 0], C[0])
    jac[n : n + nI, n : n + nI] = AI
    jac[n + nI :, :n] = -np.outer(BD[:, 0], C[0])
    jac[n + nI :, n + nI :] = AD
    assert jac.shape == (n + nI + nD, n + nI + nD)
    for t0, t1 in zip(t_bp[:-1], t_bp[1:], strict=True):
        mid = 0.5 * (t0 + t1)  # the constant signal values on this interval

        seen: dict[float, float] = {}  # this interval's delayed inputs by time

        def w_of(t, mid=mid, seen=seen):
            """The delayed plant input u(t - L), read off the history: a function of t alone, so each
            collocation time's value is computed once for Radau's Newton iterations (~8 calls a step)."""
            w = seen.get(t)
            if w is None:
                ts = t - L
                if ts < 0 or (ts <= 0 and mid - L < 0):
                    w = 0.0
                else:
                    w = u_of(hist(ts), ts, 1e-12 if mid - L > ts else -1e-12)
                seen[t] = w
            return w

        def rhs(t, z, mid=mid, w_of=w_of, t0=t0, t1=t1):
            xp, xI, xD, _, e, d = parts(z, mid, 0.0)
            w = w_of(min(max(t, t0), t1)) + du_at(mid)
            return np.concatenate([A @ xp + B[:, 0] * w, AI @ xI + BI[:, 0] * e, AD @ xD + BD[:, 0] * d])

        sol = scipy.integrate.solve_ivp(rhs, (t0, t1), z, jac=jac, **_TOL)
        z = sol.y[:, -1]
        hist.add(t0, t1, sol.sol)
    t = np.minimum(np.arange(0.0, t_final + grid / 2, grid), t_final)
    # y and u_of at every grid point, vectorized over the points (same formulas as parts and u_of)
    Z = hist.many(t)
    xp, xI, xD = Z[:n], Z[n : n + nI], Z[n + nI :]
    y = (C @ xp)[0] + many(d_y, t)
    e = many(r, t) - y
    d = e if on_err else -y
    u = kp * e + ki * ((CI @ xI)[0] + DI[0, 0] * e) + kd * ((CD @ xD)[0] + DD[0, 0] * d)
    return t, y, u


def reference_step(plant, kind, theta, *, N_F=1000.0, derivative_on="error", t_final=10.0, r=1.0, grid=1e-4):
    """(t, y) of the loop's step response of height r (see :func:`reference_response`)."""
    t, y, _ = reference_response(
        plant, kind, theta, N_F=N_F, derivative_on=derivative_on, t_final=t_final, r=Signal.step(r), grid=grid
    )
    return t, y


def reference_open_loop(plant, u: np.ndarray, T: float, hold: str) -> np.ndarray:
    """y at the samples k T of the plant behind its dead time, driven by the samples u (zero before the
    record; 'foh': linear between samples, 'zoh': held), integrated piecewise between the input's breakpoints
    a dead time later."""
    A, B, C, D = plant.state_space()
    L = float(plant.delay)
    N = len(u)
    tk = np.arange(N) * T

    def inp(t: float, right: bool) -> float:
        s = t - L
        if hold == "zoh":
            k = int(np.floor(s / T + (1e-9 if right else -1e-9)))
            return float(u[min(k, N - 1)]) if k >= 0 else 0.0
        x = s / T
        k = int(np.floor(x))
        if k < -1:
            return 0.0
        lo = float(u[k]) if 0 <= k < N else (0.0 if k < 0 else float(u[-1]))
        hi = float(u[k + 1]) if k + 1 < N else float(u[-1])
        return lo + (x - k) * (hi - lo)

    bps = np.union1d(tk, tk + L)
    bps = bps[bps <= tk[-1]]
    x = np.zeros(A.shape[0])
    Dd = float(D.ravel()[0]) if D.size else 0.0
    y = np.zeros(N)
    for a, b in zip(bps[:-1], bps[1:], strict=True):
        mid = 0.5 * (a + b)
        if hold == "zoh":
            w = inp(mid, True)
            rhs = lambda t, x, w=w: A @ x + B[:, 0] * w  # noqa: E731
        else:
            rhs = lambda t, x: A @ x + B[:, 0] * inp(t, True)  # noqa: E731
        # jac: rhs's exact Jacobian A, instead of Radau's finite differences; rtol 1e-9 differs from 1e-11
        # by 3.5e-15 (ZOH) and 1.3e-11 (FOH) of the output's range on test_simulation's record, at 45 % of
        # the CPU
        x = scipy.integrate.solve_ivp(rhs, (a, b), x, method="Radau", jac=A, rtol=1e-9, atol=1e-11).y[:, -1]
        k = np.flatnonzero(np.abs(tk - b) < 1e-12)
        if k.size:
            y[k[0]] = (C @ x)[0] + Dd * inp(b, True)
    return y
