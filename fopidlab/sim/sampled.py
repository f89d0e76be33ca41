"""Batched simulation of a sampled (discrete-time) controller in a continuous loop.

The loop of Sousa & Barreto (S&B) Fig. 3, every candidate of a population in one compiled call::

    r --(+)--> e[k] --> [round] --> C(z) --> u[k] --> [round, clamp] --> ZOH --> [nonlinearities] --> v(t)
        -^                                                                                            |
         '-- [A/D quantizer] <-- y(kT^-) <-- sample <-- y0 + G(s) e^{-Ls} <---------------------------'

* The controller runs every ``T`` seconds (:class:`fopidlab.models.discrete.DiscreteFOPID`, S&B eq. 29): it
samples
  the output just before the instant (``y(kT^-)``: a biproper plant's output jumps with its input, and the
  MCU reads the A/D converter before it writes the new command), quantizes it, updates u and holds it.
* The loop's nonlinearities (``nonlinearity:`` in the config, e.g. the actuator's saturation) act on the held
  command; their input is constant between updates, so they are applied once per update.
* The plant is the loop's continuous state space (``plant.state_space()``), discretized *exactly* for a
  piecewise-constant input (zero-order hold, ``scipy.linalg.expm`` of the augmented matrix) at the simulation
  step ``h = T / n_sub`` with ``n_sub = ceil(T / simulation.dt)``; between samples nothing is approximated.
  A dead time L that is not a multiple of h splits a step into two exact ZOH pieces.
* Absolute outputs: ``simulation.initial_output`` is an *output offset* y0, ``y = y0 + G u``, with the plant
  at rest and zero input history before t = 0. For an incremental model around ambient (S&B eq. 31 relates
  the heater command to the temperature) y0 is the initial (ambient) temperature. (For a plant with an
  integrator this is the continuous kernel's "at rest at y0"; for other plants the continuous kernel starts
  from a state with output y0 instead, see :meth:`fopidlab.models.plants.Plant.initial_state`.)

Costs stream like :mod:`fopidlab.sim.engine`: ISE/IAE/ITSE/ITAE by the trapezoidal rule on the fine grid
(right limit at a step's start, left limit at its end, so the output's jumps at the hold instants are exact),
the peak and its time, and a decimated record whose spacing divides T or is a multiple of it, so that the
sampling instants kT are always in it (:class:`fopidlab.tuning.costs.JITSE` reads y(kT) there). The record
holds
y(t^-), the value the controller samples. A candidate whose output leaves ``divergence_limit`` or turns
non-finite is frozen and flagged (status 1).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import scipy.linalg

from fopidlab.errors import ConfigError
from fopidlab.models.nonlinearities import N_PARAMS, kernel_for, nl_step_scalar
from fopidlab.sim.engine import STATUS_DIVERGED, Loop, Outcome, SimulationSettings

__all__ = ["simulate_sampled", "zoh_matrices", "record_stride"]


def zoh_matrices(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi = e^{Ah}, Gam = int_0^h e^{As} ds B: x[k+1] = Phi x[k] + Gam u exact for u constant over h."""
    n, m = A.shape[0], B.shape[1]
    Mx = np.zeros((n + m, n + m))
    Mx[:n, :n] = A * h
    Mx[:n, n:] = B * h
    E = scipy.linalg.expm(Mx)
    return E[:n, :n], E[:n, n:]


def record_stride(n_total: int, n_sub: int, points: int) -> int:
    """The smallest record stride (in fine steps) that keeps at most ``points`` samples and either divides
    ``n_sub`` or is a multiple of it, so that every recorded grid contains the sampling instants kT."""
    need = max(1, math.ceil(n_total / max(1, points - 1)))
    if need <= n_sub:
        return next(d for d in range(need, n_sub + 1) if n_sub % d == 0)
    return n_sub * math.ceil(need / n_sub)


@numba.njit(cache=True, inline="always")
def _round(x, scale):
    """Round half away from zero at 1/scale (scale <= 0: no rounding), as C's round(x * s) / s."""
    if scale <= 0.0:
        return x
    a = math.floor(abs(x) * scale + 0.5) / scale
    return a if x >= 0.0 else -a


@numba.njit(cache=True)
def _kernel(
    block, r, y0, n_total, n_sub, Phi, Ga, Gb, Cp, Dp, Di, split,
    w, round_scale, adc, u_lo, u_hi, codes, prm, nls0, rec_stride, div_limit, h,
    out_acc, out_yfin, out_status, rec_y, rec_u, rec_v, full,
):  # fmt: skip
    """All candidates, ``block`` at a time (state arrays (n, block), candidate index innermost)."""
    P = w.shape[1]
    n = Phi.shape[0]
    nw = w.shape[0]
    S = codes.shape[0]
    R = Di + 2
    for bi in range(P // block):
        b0 = bi * block
        nb = block
        xp = np.zeros((n, nb))
        xt = np.zeros((n, nb))
        hist = np.zeros((nw, nb))
        ring = np.zeros((R, nb))
        u = np.zeros(nb)
        v = np.zeros(nb)
        ua = np.zeros(nb)
        ub = np.zeros(nb)
        ys = np.empty(nb)
        ye = np.full(nb, y0)  # y(t^-) at the current grid point: the plant at rest at y0
        acc = np.zeros((6, nb))
        alive = np.ones(nb, dtype=np.bool_)
        nls = nls0[:, b0 : b0 + nb].copy()
        for j in range(nb):
            acc[4, j] = y0
            rec_y[0, b0 + j] = y0
        for k in range(n_total):
            tk = k * h
            if k % n_sub == 0:  # controller update at t = kT from y(kT^-)
                for m in range(nw - 1, 0, -1):
                    for j in range(nb):
                        hist[m, j] = hist[m - 1, j]
                for j in range(nb):
                    ym = ye[j]
                    if adc > 0.0:
                        ym = adc * math.floor(ym / adc + 0.5)
                    hist[0, j] = _round(r - ym, round_scale)
                for j in range(nb):
                    du = 0.0
                    for m in range(nw):
                        du += w[m, b0 + j] * hist[m, j]
                    uu = _round(u[j] + du, round_scale)
                    u[j] = min(max(uu, u_lo), u_hi)
                for j in range(nb):
                    vv = u[j]
                    for s in range(S):
                        c = b0 + j
                        vv, st = nl_step_scalar(
                            codes[s], prm[s, 0, c], prm[s, 1, c], prm[s, 2, c], prm[s, 3, c], vv, nls[s, j]
                        )
                        nls[s, j] = st
                    v[j] = vv
            slot = k % R
            for j in range(nb):
                ring[slot, j] = v[j]
            # delayed plant input: ring[k - Di - 1] on [t_k, t_k + f h), ring[k - Di] on [t_k + f h, t_k+1)
            ia = k - Di - 1
            ib = k - Di
            for j in range(nb):
                ua[j] = ring[ia % R, j] if ia >= 0 else 0.0
                ub[j] = ring[ib % R, j] if ib >= 0 else 0.0
            for j in range(nb):
                yy = y0 + Dp * (ua[j] if split else ub[j])
                for i in range(n):
                    yy += Cp[i] * xp[i, j]
                ys[j] = yy
            for i in range(n):
                gai = Ga[i]
                gbi = Gb[i]
                for j in range(nb):
                    xt[i, j] = gai * ua[j] + gbi * ub[j]
                for l in range(n):
                    pil = Phi[i, l]
                    for j in range(nb):
                        xt[i, j] += pil * xp[l, j]
            for j in range(nb):
                yy = y0 + Dp * ub[j]
                for i in range(n):
                    xp[i, j] = xt[i, j]
                    yy += Cp[i] * xt[i, j]
                ye[j] = yy
            t1 = tk + h
            for j in range(nb):
                es = r - ys[j]
                ee = r - ye[j]
                acc[0, j] += 0.5 * h * (es * es + ee * ee)
                acc[1, j] += 0.5 * h * (abs(es) + abs(ee))
                acc[2, j] += 0.5 * h * (tk * es * es + t1 * ee * ee)
                acc[3, j] += 0.5 * h * (tk * abs(es) + t1 * abs(ee))
                if ys[j] > acc[4, j]:
                    acc[4, j] = ys[j]
                    acc[5, j] = tk
                if ye[j] > acc[4, j]:
                    acc[4, j] = ye[j]
                    acc[5, j] = t1
            if (k + 1) % rec_stride == 0:
                ri = (k + 1) // rec_stride
                if ri < rec_y.shape[0]:
                    for j in range(nb):
                        rec_y[ri, b0 + j] = ye[j]
                    if full:
                        for j in range(nb):
                            rec_u[ri, b0 + j] = u[j]
                            rec_v[ri, b0 + j] = v[j]
            if (k & 63) == 63 or k == n_total - 1:
                for j in range(nb):
                    if alive[j] and not (abs(ye[j]) < div_limit):
                        alive[j] = False
                    if not alive[j]:
                        for i in range(n):
                            xp[i, j] = 0.0
                        for m in range(nw):
                            hist[m, j] = 0.0
                        for a in range(R):
                            ring[a, j] = 0.0
                        u[j] = 0.0
                        v[j] = 0.0
                        ye[j] = y0
        for j in range(nb):
            for a in range(6):
                out_acc[a, b0 + j] = acc[a, j]
            out_yfin[b0 + j] = ye[j]
            out_status[b0 + j] = 0 if alive[j] else 1


def simulate_sampled(
    loop: Loop,
    thetas: np.ndarray,
    settings: SimulationSettings,
    *,
    full: bool = False,
    nl_params: np.ndarray | None = None,
    block: int = 64,
) -> Outcome:
    """Simulate a sampled controller (``loop.controller.sampled``) for every row of ``thetas`` (P x 5).

    Same contract as :func:`fopidlab.sim.engine.simulate` (same :class:`~fopidlab.sim.engine.Outcome`, so the
    costs work unchanged); the record is y(t^-) at a spacing that divides T or is a multiple of it.
    """
    s = settings
    ctrl = loop.controller
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    if not (s.dt > 0 and s.t_final > 0):
        raise ConfigError("simulation.dt and simulation.t_final must be > 0")
    T = float(ctrl.T)
    n_sub = max(1, math.ceil(T / s.dt - 1e-9))
    h = T / n_sub
    n_total = int(round(s.t_final / h))
    if n_total < 2:
        raise ConfigError("simulation.t_final must be at least two simulation steps")
    P = thetas.shape[0]
    w = np.asarray(ctrl.coefficients(ctrl._check_theta(thetas)), dtype=float)  # (P, M + 2), rounded
    A, B, C, D = loop.plant.state_space()
    Dp = float(D.ravel()[0]) if D.size else 0.0
    L = float(loop.plant.delay)
    Di = int(math.floor(L / h + 1e-9))
    f = L / h - Di
    split = f > 1e-9
    if split:
        Phi_b, Gam_b = zoh_matrices(A, B, (1.0 - f) * h)
        _, Gam_a = zoh_matrices(A, B, f * h)
        Ga, Gb = (Phi_b @ Gam_a).ravel(), Gam_b.ravel()
    else:
        Ga = np.zeros(A.shape[0])
        Gb = zoh_matrices(A, B, h)[1].ravel()
    Phi = zoh_matrices(A, B, h)[0]
    n_blocks = -(-P // max(1, int(block)))
    block = -(-P // n_blocks)
    P_pad = n_blocks * block
    w_pad = np.zeros((w.shape[1], P_pad))
    w_pad[:, :P] = w.T
    S = len(loop.nonlinearities)
    codes = np.array([nl.code for nl in loop.nonlinearities], dtype=np.int64)
    prm = np.zeros((S, N_PARAMS, P_pad))
    for i, nl in enumerate(loop.nonlinearities):
        prm[i, :, :] = nl.params()[:, None]
    if nl_params is not None:
        prm[:, :, :P] = np.asarray(nl_params, dtype=float).reshape(S, P, N_PARAMS).transpose(0, 2, 1)
    nls0 = np.array([[nl.initial_state()] * P_pad for nl in loop.nonlinearities], dtype=float).reshape(
        S, P_pad
    )
    stride = 1 if full else record_stride(n_total, n_sub, s.record_points)
    n_rec = n_total // stride + 1
    rec_y = np.zeros((n_rec, P_pad))
    rec_u = np.zeros((n_rec, P_pad) if full else (1, 1))
    rec_v = np.zeros((n_rec, P_pad) if full else (1, 1))
    out_acc = np.zeros((6, P_pad))
    out_yfin = np.zeros(P_pad)
    out_status = np.zeros(P_pad, dtype=np.int8)
    scale = 10.0**ctrl.decimals if ctrl.decimals is not None else 0.0

    def c(x) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(x), dtype=float)

    kernel_for(_kernel, codes)(
        block, float(s.r), float(s.initial_output), n_total, n_sub, c(Phi), c(Ga), c(Gb), c(C.ravel()), Dp,
        Di, bool(split), c(w_pad), scale, float(ctrl.adc_step or 0.0),
        -np.inf if ctrl.u_min is None else float(ctrl.u_min),
        np.inf if ctrl.u_max is None else float(ctrl.u_max),
        codes, c(prm), c(nls0), int(stride), float(s.divergence_limit), h,
        out_acc, out_yfin, out_status, rec_y, rec_u, rec_v, bool(full),
    )  # fmt: skip
    if full:  # the command held from t = 0 on: the first update happens at t = 0
        rec_u[0, :] = rec_u[1, :] if n_rec > 1 else 0.0
        rec_v[0, :] = rec_v[1, :] if n_rec > 1 else 0.0
    out_acc = out_acc[:, :P]
    status = out_status[:P].copy()
    status[~np.isfinite(out_acc).all(axis=0)] = STATUS_DIVERGED
    return Outcome(
        ise=out_acc[0], iae=out_acc[1], itse=out_acc[2], itae=out_acc[3],
        y_peak=out_acc[4], t_peak=out_acc[5], y_final=out_yfin[:P].copy(), status=status,
        t_rec=np.arange(n_rec) * stride * h, y_rec=rec_y[:, :P].T.copy(), reference=float(s.r),
        u_rec=rec_u[:, :P].T.copy() if full else None, v_rec=rec_v[:, :P].T.copy() if full else None,
    )  # fmt: skip
