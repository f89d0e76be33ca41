"""Batched closed-loop simulation: one compiled kernel call simulates a whole population of controllers.

The loop (Dakua & Pati Fig. 13)::

    r --(+)--> e --> C(s) --> u --> [nonlinearities] --> v --> e^{-Ls} --> G(s) --> y
        -^                                                                         |
         '-------------------------------------------------------------------------'

Discretization, and why it is converged at the default step dt = 1e-3 s:

* Every linear block is discretized *exactly* for a piecewise-linear input (first-order hold, ramp
  invariant): ``x[k+1] = Phi x[k] + G0 in[k] + G1 in[k+1]``. The plant and the controller modes keep their
  exact poles, so stiffness (the N_F = 1000 rad/s derivative filter, Oustaloup poles up to ~1e3 rad/s) costs
  no stability and no accuracy in the modes themselves.
* The reference is piecewise constant, so the controller sees it through the exact zero-order-hold gain
  ``G0 + G1``; only the smooth measurement ``y`` goes through the ramp interpolation.
* What a fixed step cannot resolve is the *plant's input* right after a discontinuity (the step at t = 0, or
  an initial output): a derivative on the error answers it with a kick that decays in 1/N_F = 1 ms, and the
  plant would see that kick through a ramp interpolation of two samples. So the kernel starts with a fine
  phase of ``substeps`` sub-steps per step, lasting until every fast controller mode has decayed by e^-10
  *after* the dead time has carried the kick to the plant; then it continues at ``dt``. The fine phase costs
  a few percent of the run.
* The dead time is a ring buffer of the nonlinearity's output, read with linear interpolation (exact for the
  first-order-hold signal model), so L need not be a multiple of dt.

Streaming: with ``record="costs"`` only the integral costs (ISE, IAE, ITSE, ITAE by the trapezoidal rule at
the full resolution), the peak, its time and a decimated output record (at most ~2000 samples, for step
specifications) are kept; no P x steps array is ever allocated. A candidate whose output leaves
``divergence_limit`` or turns non-finite is frozen and flagged (status 1); its costs become a finite penalty
in :mod:`fopidlab.tuning.costs`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.models.controllers import Controller, ModeSet, NoController
from fopidlab.models.nonlinearities import (
    N_PARAMS,
    NL_BACKLASH,
    NL_DEAD_ZONE,
    NL_QUANTIZER,
    NL_RELAY,
    NL_SATURATION,
    Nonlinearity,
    nl_step_scalar,
)
from fopidlab.models.plants import Plant
from fopidlab.sim.discretization import delayed_input_weights, foh_matrices, mode_coefficients, phi12

# foh_matrices, mode_coefficients and phi12 live in fopidlab.sim.discretization; re-exported for old imports
__all__ = [
    "DEFAULT_AMPLITUDE",
    "DEFAULT_DT",
    "DEFAULT_T_FINAL",
    "FINE_RATE_STEP",
    "STATUS_DIVERGED",
    "STATUS_OK",
    "Loop",
    "Outcome",
    "SimulationSettings",
    "foh_matrices",
    "mode_coefficients",
    "phi12",
    "record_stride",
    "simulate",
    "stage_schedule",
    "start_level",
]

#: Paper defaults that neither paper states (Dakua & Pati give no horizon, solver or step). Chosen here, used
#: everywhere a config leaves them out: unit step, 20 s horizon (every Table 7 / Table 10 response has settled
#: by then), 1 ms step (converged, see the module docstring and tests/test_simulation.py).
DEFAULT_T_FINAL = 20.0
DEFAULT_DT = 1e-3
DEFAULT_AMPLITUDE = 1.0

#: During the start transient every non-decayed controller mode has rate * sub-step <= FINE_RATE_STEP: the
#: plant then sees the derivative kick through a trapezoid whose relative area error is ~FINE_RATE_STEP^2/12.
FINE_RATE_STEP = 0.04

STATUS_OK = 0
STATUS_DIVERGED = 1

_FASTMATH = {"contract", "arcp", "nsz"}  # FMA contraction; no 'nnan'/'ninf' so divergence checks stay valid


@dataclass
class SimulationSettings:
    t_final: float = DEFAULT_T_FINAL
    dt: float = DEFAULT_DT
    reference: str = "step"  # "step" | "zero"
    amplitude: float = DEFAULT_AMPLITUDE
    initial_output: float = 0.0
    substeps: int = 0  # fine-phase sub-steps per dt; 0 = automatic
    record_points: int = 2000  # decimated record length when only costs are asked for
    divergence_limit: float = 1e6

    @property
    def r(self) -> float:
        return self.amplitude if self.reference == "step" else 0.0


@dataclass
class Loop:
    plant: Plant
    controller: Controller = field(default_factory=NoController)
    nonlinearities: list[Nonlinearity] = field(default_factory=list)


@dataclass
class Outcome:
    """Costs and summaries of a population's responses (arrays of shape (P,) unless stated)."""

    ise: np.ndarray
    iae: np.ndarray
    itse: np.ndarray
    itae: np.ndarray
    y_peak: np.ndarray
    t_peak: np.ndarray
    y_final: np.ndarray
    status: np.ndarray
    t_rec: np.ndarray  # (n,)
    y_rec: np.ndarray  # (P, n)
    reference: float
    u_rec: np.ndarray | None = None  # (P, n), full records only
    v_rec: np.ndarray | None = None

    @property
    def e_rec(self) -> np.ndarray:
        return self.reference - self.y_rec


# --------------------------------------------------------------------------------------------------------
# The kernel
# --------------------------------------------------------------------------------------------------------


@numba.njit(cache=True, fastmath=_FASTMATH, inline="always")
def _nl_stage(code, p0, p1, v, state, nb):
    """Apply one nonlinearity to a block in place. The dispatch on ``code`` is hoisted out of the loop and
    each loop calls the single operator definition with a literal code, so every loop is branch-free and
    vectorizes."""
    if code == NL_BACKLASH:
        for j in range(nb):
            v[j], state[j] = nl_step_scalar(NL_BACKLASH, p0[j], p1[j], v[j], state[j])
    elif code == NL_SATURATION:
        for j in range(nb):
            v[j], state[j] = nl_step_scalar(NL_SATURATION, p0[j], p1[j], v[j], state[j])
    elif code == NL_DEAD_ZONE:
        for j in range(nb):
            v[j], state[j] = nl_step_scalar(NL_DEAD_ZONE, p0[j], p1[j], v[j], state[j])
    elif code == NL_RELAY:
        for j in range(nb):
            v[j], state[j] = nl_step_scalar(NL_RELAY, p0[j], p1[j], v[j], state[j])
    elif code == NL_QUANTIZER:
        for j in range(nb):
            v[j], state[j] = nl_step_scalar(NL_QUANTIZER, p0[j], p1[j], v[j], state[j])


@numba.njit(cache=True, fastmath=_FASTMATH)
def _kernel(
    block, r, dt, stage_M, stage_n,
    Phi_s, G0_s, G1_s, Cp, Dp, xp0, real_s, cplx_s,
    dr, dy, codes, prm, nls0, L, rec_stride, div_limit,
    out_acc, out_yfin, out_status, rec_y, rec_u, rec_v, full,
):  # fmt: skip
    """Simulate all candidates, ``block`` at a time: a block's state stays in cache and every inner loop runs
    over the block's candidates (contiguous, vectorizable). Stage ``q`` advances ``stage_n[q]`` steps of dt
    in ``stage_M[q]`` sub-steps each, with its own exact coefficients (index q of the ``*_s`` arrays)."""
    P = dr.shape[0]
    n = Phi_s.shape[1]
    Mr = real_s.shape[3]
    Mc = cplx_s.shape[4]
    S = codes.shape[0]
    nst = stage_M.shape[0]
    n_total = 0
    Rmax = 2
    for q in range(nst):
        n_total += stage_n[q] * stage_M[q]
        ratio = stage_M[q] // stage_M[q + 1] if q + 1 < nst else 1
        Rq = int(math.floor(L / (dt / stage_M[q]) + 1e-9)) + 2 * ratio + 2
        Rmax = max(Rmax, Rq)
    for bi in range((P + block - 1) // block):
        b0 = bi * block
        nb = block  # arrays are padded to whole blocks; padding candidates are inert
        b1 = b0 + nb
        xp = np.empty((n, nb))
        xtmp = np.empty((n, nb))
        for i in range(n):
            for j in range(nb):
                xp[i, j] = xp0[i]
        xr = np.zeros((Mr, nb))
        xcr = np.zeros((Mc, nb))
        xci = np.zeros((Mc, nb))
        b1_prev_r = np.zeros((Mr, nb))
        b1_prev_cr = np.zeros((Mc, nb))
        b1_prev_ci = np.zeros((Mc, nb))
        dy_eff = np.empty(nb)
        nls = np.ascontiguousarray(nls0[:, b0:b1])
        prm_b = np.ascontiguousarray(prm[:, :, b0:b1])  # (S, N_PARAMS, block)
        drb = np.ascontiguousarray(dr[b0:b1])
        dyb = np.ascontiguousarray(dy[b0:b1])
        ring = np.zeros((Rmax, nb))
        tmp = np.zeros((Rmax, nb))
        y = np.empty(nb)
        u = np.empty(nb)
        v = np.empty(nb)
        w0 = np.empty(nb)
        w1 = np.empty(nb)
        ynew = np.empty(nb)
        acc = np.zeros((6, nb))
        alive = np.ones(nb, dtype=np.bool_)
        # t = 0: modes at rest, plant at its initial state, plant input history zero
        h_first = dt / stage_M[0]
        for j in range(nb):
            yy = 0.0
            for i in range(n):
                yy += Cp[i] * xp[i, j]
            y[j] = yy
            uu = drb[j] * r - dyb[j] * yy
            u[j] = uu
            for s in range(S):
                uu, st = nl_step_scalar(codes[s], prm_b[s, 0, j], prm_b[s, 1, j], uu, nls[s, j])
                nls[s, j] = st
            v[j] = uu
            ring[0, j] = uu
            e = r - yy
            acc[0, j] = 0.5 * h_first * e * e
            acc[1, j] = 0.5 * h_first * abs(e)
            acc[4, j] = yy
            acc[5, j] = 0.0
            rec_y[0, b0 + j] = yy
            if full:
                rec_u[0, b0 + j] = u[j]
                rec_v[0, b0 + j] = uu
        step = 0  # global step counter (for the divergence check)
        kidx = 0  # index of the current sample on the active stage's grid
        t_base = 0.0  # time at the start of the stage
        R = 2
        for q in range(nst):
            Mq = stage_M[q]
            h = dt / Mq
            Di = int(math.floor(L / h + 1e-9))
            f = max(L / h - Di, 0.0)
            ratio = stage_M[q] // stage_M[q + 1] if q + 1 < nst else 1
            R_new = Di + 2 * ratio + 2
            if q > 0:  # re-grid the input history from the previous (finer) stage's ring
                up = stage_M[q - 1] // Mq
                kidx = kidx // up
                for a in range(R_new):
                    for j in range(nb):
                        tmp[a, j] = 0.0
                for jj in range(kidx - Di - 1, kidx + 1):
                    if jj >= 0:
                        for j in range(nb):
                            tmp[jj % R_new, j] = ring[(jj * up) % R, j]
                for a in range(R_new):
                    for j in range(nb):
                        ring[a, j] = tmp[a, j]
            R = R_new
            Phi = Phi_s[q]
            G0 = G0_s[q]
            G1 = G1_s[q]
            ra, rg, rbr, rb1 = real_s[q, 0, bi], real_s[q, 1, bi], real_s[q, 2, bi], real_s[q, 3, bi]
            car, cai = cplx_s[q, 0, bi, 0], cplx_s[q, 0, bi, 1]
            cgr, cgi = cplx_s[q, 1, bi, 0], cplx_s[q, 1, bi, 1]
            cbrr, cbri = cplx_s[q, 2, bi, 0], cplx_s[q, 2, bi, 1]
            cb1r, cb1i = cplx_s[q, 3, bi, 0], cplx_s[q, 3, bi, 1]
            # the carried state is z = x - b1 y with this stage's b1: shift it from the previous stage's
            for m in range(Mr):
                for j in range(nb):
                    xr[m, j] -= (rb1[m, j] - b1_prev_r[m, j]) * y[j]
                    b1_prev_r[m, j] = rb1[m, j]
            for m in range(Mc):
                for j in range(nb):
                    xcr[m, j] -= (cb1r[m, j] - b1_prev_cr[m, j]) * y[j]
                    xci[m, j] -= (cb1i[m, j] - b1_prev_ci[m, j]) * y[j]
                    b1_prev_cr[m, j] = cb1r[m, j]
                    b1_prev_ci[m, j] = cb1i[m, j]
            for j in range(nb):
                sb1 = 0.0
                for m in range(Mr):
                    sb1 += rb1[m, j]
                for m in range(Mc):
                    sb1 += cb1r[m, j]
                dy_eff[j] = dyb[j] - sb1
            nsteps = stage_n[q] * Mq
            if q + 1 < nst:
                h_after = dt / stage_M[q + 1]
            else:
                h_after = 0.0
            for kk in range(nsteps):
                step += 1
                t_new = t_base + (kk + 1) * h
                wgt = 0.5 * (h + (h if kk + 1 < nsteps else h_after))
                # -- delayed plant inputs w(t_k), w(t_k+1) from the ring buffer (linear interpolation). The
                # history is zero before t = 0 and may jump at t = 0 (a step through a proportional or
                # derivative gain): a step *ending* at the jump uses the left limit (0), a step *starting*
                # there the right limit, so the jump is not smeared into a ramp over the preceding step.
                i0 = kidx - Di
                c0 = 1.0 if i0 - f >= 0.0 else 0.0
                c1 = 1.0 if i0 + 1 - f > 0.0 else 0.0
                s0 = i0 % R
                s0m = (i0 - 1) % R
                if Di >= 1:
                    s1 = (i0 + 1) % R
                    for j in range(nb):
                        w0[j] = c0 * ((1.0 - f) * ring[s0, j] + f * ring[s0m, j])
                        w1[j] = c1 * ((1.0 - f) * ring[s1, j] + f * ring[s0, j])
                else:  # dead time shorter than one step: hold the latest sample (first-order accurate)
                    sk = kidx % R
                    for j in range(nb):
                        w0[j] = c0 * ((1.0 - f) * ring[s0, j] + f * ring[s0m, j])
                        w1[j] = ring[sk, j]
                # -- plant
                for i in range(n):
                    g0i = G0[i, 0]
                    g1i = G1[i, 0]
                    for j in range(nb):
                        xtmp[i, j] = g0i * w0[j] + g1i * w1[j]
                    for l in range(n):
                        pil = Phi[i, l]
                        for j in range(nb):
                            xtmp[i, j] += pil * xp[l, j]
                for j in range(nb):
                    ynew[j] = Dp * w1[j]
                for i in range(n):
                    ci = Cp[i]
                    for j in range(nb):
                        xp[i, j] = xtmp[i, j]
                        ynew[j] += ci * xtmp[i, j]
                # -- controller modes: z[k+1] = a z[k] + g y[k] + b_r r; u = sum Re z + sum(b1) y[k+1] + ...
                for j in range(nb):
                    u[j] = drb[j] * r - dy_eff[j] * ynew[j]
                for m in range(Mr):
                    for j in range(nb):
                        x = ra[m, j] * xr[m, j] + rg[m, j] * y[j] + rbr[m, j] * r
                        xr[m, j] = x
                        u[j] += x
                for m in range(Mc):
                    for j in range(nb):
                        xre = xcr[m, j]
                        xim = xci[m, j]
                        nre = car[m, j] * xre - cai[m, j] * xim + cgr[m, j] * y[j] + cbrr[m, j] * r
                        nim = car[m, j] * xim + cai[m, j] * xre + cgi[m, j] * y[j] + cbri[m, j] * r
                        xcr[m, j] = nre
                        xci[m, j] = nim
                        u[j] += nre
                # -- nonlinearities in order
                for j in range(nb):
                    v[j] = u[j]
                for s in range(S):
                    _nl_stage(codes[s], prm_b[s, 0], prm_b[s, 1], v, nls[s], nb)
                kidx += 1
                slot = kidx % R
                for j in range(nb):
                    ring[slot, j] = v[j]
                    yj = ynew[j]
                    y[j] = yj
                    e = r - yj
                    e2 = e * e
                    ea = abs(e)
                    acc[0, j] += wgt * e2
                    acc[1, j] += wgt * ea
                    acc[2, j] += wgt * t_new * e2
                    acc[3, j] += wgt * t_new * ea
                    if yj > acc[4, j]:
                        acc[4, j] = yj
                        acc[5, j] = t_new
                # -- decimated record (on the coarse grid)
                if kidx % (Mq * rec_stride) == 0:
                    rec_index = kidx // (Mq * rec_stride)
                    if rec_index < rec_y.shape[0]:
                        for j in range(nb):
                            rec_y[rec_index, b0 + j] = y[j]
                        if full:
                            for j in range(nb):
                                rec_u[rec_index, b0 + j] = u[j]
                                rec_v[rec_index, b0 + j] = v[j]
                # -- divergence: freeze a candidate whose output left the limit (or is NaN)
                if (step & 127) == 0 or step == n_total:
                    for j in range(nb):
                        if alive[j] and not (abs(y[j]) < div_limit):
                            alive[j] = False
                        if not alive[j]:
                            for i in range(n):
                                xp[i, j] = 0.0
                            for m in range(Mr):
                                xr[m, j] = 0.0
                            for m in range(Mc):
                                xcr[m, j] = 0.0
                                xci[m, j] = 0.0
                            for a in range(Rmax):
                                ring[a, j] = 0.0
                            y[j] = 0.0
            t_base += nsteps * h
        for j in range(nb):
            for a in range(6):
                out_acc[a, b0 + j] = acc[a, j]
            out_yfin[b0 + j] = y[j]
            out_status[b0 + j] = 0 if alive[j] else 1


# --------------------------------------------------------------------------------------------------------
# Python front end
# --------------------------------------------------------------------------------------------------------


def _pack_modes(modes: ModeSet, h: float, block: int) -> tuple[np.ndarray, np.ndarray]:
    """Block-major coefficient arrays, real and complex modes apart.

    Shapes: real (4, n_blocks, Mr, block), complex (4, n_blocks, 2 [re, im], Mc, block); the population is
    padded to whole blocks, and candidates with fewer modes of a kind get inert modes (all coefficients 0).
    """
    P = len(modes)
    nblk = (P + block - 1) // block
    coeffs = np.stack(mode_coefficients(modes, h))  # (4, P, M)
    tol = 1e-12 * np.maximum(1.0, np.abs(modes.poles))
    is_cplx = (np.abs(modes.poles.imag) > tol) & (modes.c != 0)
    is_real = ~is_cplx & (modes.c != 0)

    def gather(mask: np.ndarray) -> np.ndarray:
        count = mask.sum(axis=1)
        width = int(count.max()) if P else 0
        order = np.argsort(~mask, axis=1, kind="stable")[:, :width]  # selected modes first, in order
        picked = np.take_along_axis(coeffs, np.broadcast_to(order, (4,) + order.shape), axis=2)
        valid = np.arange(width)[None, :] < count[:, None]
        picked = np.where(valid[None], picked, 0.0)
        out = np.zeros((4, nblk * block, width), complex)
        out[:, :P] = picked
        return out.reshape(4, nblk, block, width).transpose(0, 1, 3, 2)  # (4, nblk, width, block)

    real = gather(is_real).real
    cplx = gather(is_cplx)
    cplx = np.stack([cplx.real, cplx.imag], axis=2)  # (4, nblk, 2, Mc, block)
    return np.ascontiguousarray(real), np.ascontiguousarray(cplx)


def start_level(modes: ModeSet, s: SimulationSettings) -> np.ndarray:
    """Per candidate, the sub-step count M0 (a power of two, 1 = none) its fastest mode needs at the start.

    A controller mode of rate lam is resolved at sub-step h when lam * h <= FINE_RATE_STEP.
    """
    rates = np.where(modes.c != 0, np.abs(modes.poles.real), 0.0)
    need = (rates.max(axis=1) if rates.shape[1] else np.zeros(len(modes))) * s.dt / FINE_RATE_STEP
    k = np.ceil(np.log2(np.maximum(need, 1.0))).astype(int)
    return 2 ** np.minimum(k, 8)


def stage_schedule(level: int | ModeSet, delay: float, s: SimulationSettings) -> list[tuple[int, int]]:
    """Sub-stepping schedule [(sub-steps per dt, steps of dt), ...] resolving the start transient.

    Right after t = 0 all modes are excited; a mode that needs more than M sub-steps has decayed by e^-10
    after 10/lam, so the schedule halves M (``level``, level/2, ..., 1) as the fast modes die out, each stage
    starting when the modes it no longer resolves have decayed *at the plant*, i.e. after the dead time as
    well. ``level`` may be a ModeSet (then its most demanding candidate's level). ``substeps`` > 0 forces
    one start stage of that many sub-steps.
    """
    total = int(round(s.t_final / s.dt))
    if isinstance(level, ModeSet):  # the schedule that resolves every candidate of this population
        level = int(start_level(level, s).max(initial=1))
    if s.substeps > 0:
        levels = [int(s.substeps)] if s.substeps > 1 else []
    else:
        if level <= 1:
            return [(1, total)]
        levels = [2**k for k in range(int(round(math.log2(level))), 0, -1)]
    stages: list[tuple[int, int]] = []
    done = 0
    for i, M in enumerate(levels):
        nxt = levels[i + 1] if i + 1 < len(levels) else 1
        # stage M lasts until the modes that the next level cannot resolve (lam > rho*nxt/dt) have decayed
        t_end = delay + 10.0 * s.dt / (FINE_RATE_STEP * nxt)
        n_end = min(total, int(math.ceil(t_end / s.dt)) + 1)
        if n_end > done:
            stages.append((M, n_end - done))
            done = n_end
    if done < total:
        stages.append((1, total - done))
    return stages


def simulate(
    loop: Loop,
    thetas: np.ndarray | None = None,
    settings: SimulationSettings | None = None,
    *,
    full: bool = False,
    nl_params: np.ndarray | None = None,
    block: int = 256,
) -> Outcome:
    """Simulate the loop for every parameter vector in ``thetas`` (P x n_params) in one kernel call.

    ``full=True`` records u, v, y at every step (for plots and response files); otherwise only the costs,
    the peak and a decimated output record are kept. ``nl_params`` (n_nonlinearities x P x 4) overrides the
    nonlinearities' parameters per candidate (model fitting).
    """
    s = settings or SimulationSettings()
    if thetas is None:
        thetas = loop.controller.theta()[None, :]
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    if loop.controller.sampled:  # a discrete-time controller: the sampled-data variant below
        return _simulate_sampled(loop, thetas, s, full=full, nl_params=nl_params)
    P = thetas.shape[0]
    if not (s.dt > 0 and s.t_final > 0):
        raise ConfigError("simulation.dt and simulation.t_final must be > 0")
    n_coarse_total = int(round(s.t_final / s.dt))
    if n_coarse_total < 2:
        raise ConfigError("simulation.t_final must be at least two steps of simulation.dt")
    modes = loop.controller.population_modes(thetas)
    A, B, C, D = loop.plant.state_space()
    Dp = float(D.ravel()[0]) if D.size else 0.0
    L = float(loop.plant.delay)
    if Dp != 0.0 and L < s.dt:
        raise ConfigError(
            "plant: a biproper plant without dead time closes an algebraic loop; add plant.delay"
        )
    # The start schedule depends on a candidate's own fastest mode. Candidates needing different schedules are
    # simulated in separate kernel calls, so that every candidate's result depends on nothing but itself
    # (not on which other candidates share the call).
    levels = start_level(modes, s) if s.substeps <= 0 else np.ones(P, dtype=int)
    groups = [np.flatnonzero(levels == lv) for lv in np.unique(levels)]
    parts = []
    for rows in groups:
        sub_nl = None if nl_params is None else np.asarray(nl_params, dtype=float)[:, rows]
        stages = stage_schedule(int(levels[rows[0]]), L, s)
        parts.append(
            _simulate_group(loop, modes.take(rows), stages, s, full, sub_nl, block, (A, B, C, Dp, L))
        )
    if len(parts) == 1:
        return parts[0]
    return _merge(parts, groups, P)


def _merge(parts: list[Outcome], groups: list[np.ndarray], P: int) -> Outcome:
    """Reassemble the outcomes of candidate groups in the population's order."""
    out = {}
    for name in (
        "ise",
        "iae",
        "itse",
        "itae",
        "y_peak",
        "t_peak",
        "y_final",
        "status",
        "y_rec",
        "u_rec",
        "v_rec",
    ):
        first = getattr(parts[0], name)
        if first is None:
            out[name] = None
            continue
        arr = np.empty((P,) + first.shape[1:], dtype=first.dtype)
        for part, rows in zip(parts, groups, strict=True):
            arr[rows] = getattr(part, name)
        out[name] = arr
    return Outcome(t_rec=parts[0].t_rec, reference=parts[0].reference, **out)


def _simulate_group(
    loop: Loop,
    modes: ModeSet,
    stages: list[tuple[int, int]],
    s: SimulationSettings,
    full: bool,
    nl_params: np.ndarray | None,
    block: int,
    plant_ss: tuple,
) -> Outcome:
    """One kernel call for candidates sharing a sub-stepping schedule."""
    A, B, C, Dp, L = plant_ss
    P = len(modes)
    n_coarse_total = int(round(s.t_final / s.dt))
    # Blocks of at most ``block`` candidates, balanced so that padding stays below one candidate per block
    # (full records are P x steps, and padded candidates cost as much as real ones).
    n_blocks = -(-P // max(1, int(block)))
    block = -(-P // n_blocks)
    P_pad = -(-P // block) * block
    Phi_s, G0_s, G1_s, real_s, cplx_s = [], [], [], [], []
    for M, _n in stages:
        Phi, G0, G1 = foh_matrices(A, B, s.dt / M)
        real, cplx = _pack_modes(modes, s.dt / M, block)
        Phi_s.append(Phi), G0_s.append(G0), G1_s.append(G1), real_s.append(real), cplx_s.append(cplx)
    dr = np.zeros(P_pad)
    dy = np.zeros(P_pad)
    dr[:P] = modes.d_e
    dy[:P] = modes.d_e + modes.d_y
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
    xp0 = loop.plant.initial_state(s.initial_output) if s.initial_output else np.zeros(A.shape[0])
    stride = 1 if full else max(1, int(math.ceil(n_coarse_total / s.record_points)))
    n_rec = n_coarse_total // stride + 1
    rec_y = np.zeros((n_rec, P_pad))
    rec_u = np.zeros((n_rec, P_pad) if full else (1, 1))
    rec_v = np.zeros((n_rec, P_pad) if full else (1, 1))
    out_acc = np.zeros((6, P_pad))
    out_yfin = np.zeros(P_pad)
    out_status = np.zeros(P_pad, dtype=np.int8)

    def c(x) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(x), dtype=float)

    _kernel(
        block, float(s.r), float(s.dt),
        np.array([m for m, _ in stages], dtype=np.int64), np.array([k for _, k in stages], dtype=np.int64),
        c(Phi_s), c(G0_s), c(G1_s), c(C.ravel()), Dp, c(xp0), c(real_s), c(cplx_s),
        c(dr), c(dy), codes, c(prm), c(nls0), L, int(stride), float(s.divergence_limit),
        out_acc, out_yfin, out_status, rec_y, rec_u, rec_v, bool(full),
    )  # fmt: skip
    t_rec = np.arange(n_rec) * stride * s.dt
    out_acc = out_acc[:, :P]
    status = out_status[:P].copy()
    status[~np.isfinite(out_acc).all(axis=0)] = STATUS_DIVERGED
    return Outcome(
        ise=out_acc[0], iae=out_acc[1], itse=out_acc[2], itae=out_acc[3],
        y_peak=out_acc[4], t_peak=out_acc[5], y_final=out_yfin[:P].copy(), status=status,
        t_rec=t_rec, y_rec=rec_y[:, :P].T.copy(), reference=float(s.r),
        u_rec=rec_u[:, :P].T.copy() if full else None, v_rec=rec_v[:, :P].T.copy() if full else None,
    )  # fmt: skip


# --------------------------------------------------------------------------------------------------------
# Sampled-data variant: a discrete-time controller (``Controller.sampled``) in the continuous loop
# --------------------------------------------------------------------------------------------------------
#
# The loop of Sousa & Barreto (S&B) Fig. 3, every candidate of a population in one compiled call::
#
#     r --(+)--> e[k] --> [round] --> C(z) --> u[k] --> [round, clamp] --> ZOH --> [nonlinearities] --> v(t)
#         -^                                                                                            |
#          '-- [A/D quantizer] <-- y(kT^-) <-- sample <-- y0 + G(s) e^{-Ls} <---------------------------'
#
# * The controller runs every ``T`` seconds (:class:`fopidlab.models.discrete.DiscreteFOPID`, S&B eq. 29): it
#   samples the output just before the instant (``y(kT^-)``: a biproper plant's output jumps with its input,
#   and the MCU reads the A/D converter before it writes the new command), quantizes it, updates u, holds it.
# * The loop's nonlinearities act on the held command; their input is constant between updates, so they are
#   applied once per update.
# * The plant is discretized exactly for its held input (ZOH, :mod:`fopidlab.sim.discretization`) at the step
#   ``h = T / n_sub``, ``n_sub = ceil(T / simulation.dt)``; a dead time L that is not a multiple of h splits
#   a step into two exact ZOH pieces (:func:`~fopidlab.sim.discretization.delayed_input_weights`). Between
#   samples nothing is approximated, and the plant step is the continuous kernel's (:func:`_plant_step`).
# * Absolute outputs: ``simulation.initial_output`` is an *output offset* y0, ``y = y0 + G u``, with the plant
#   at rest and zero input history before t = 0 (for an incremental model around ambient, S&B eq. 31, y0 is
#   the ambient temperature). For a plant with an integrator this is the continuous kernel's "at rest at
#   y0"; for other plants the continuous kernel starts from a state with output y0 instead
#   (:meth:`fopidlab.models.plants.Plant.initial_state`).
# * Costs stream as in the continuous kernel, by the trapezoidal rule on the fine grid with the right limit
#   at a step's start and the left limit at its end (the output's jumps at the hold instants are exact); the
#   record holds y(t^-), the value the controller samples, at a spacing that divides T or is a multiple of
#   it (:func:`record_stride`), so the instants kT are in it (:class:`fopidlab.tuning.costs.JITSE` reads
#   y(kT) there).


@numba.njit(cache=True, inline="always")
def _plant_step(Phi, G0, G1, Cp, Dp, y_offset, xp, xtmp, w0, w1, ynew, nb):
    """One exact plant step for a block of candidates, in place: x <- Phi x + G0 w0 + G1 w1 and
    ynew = y_offset + Dp w1 + C x (the output at the step's end, input w1)."""
    n = Phi.shape[0]
    for i in range(n):
        g0i = G0[i]
        g1i = G1[i]
        for j in range(nb):
            xtmp[i, j] = g0i * w0[j] + g1i * w1[j]
        for l in range(n):
            pil = Phi[i, l]
            for j in range(nb):
                xtmp[i, j] += pil * xp[l, j]
    for j in range(nb):
        ynew[j] = y_offset + Dp * w1[j]
    for i in range(n):
        ci = Cp[i]
        for j in range(nb):
            xp[i, j] = xtmp[i, j]
            ynew[j] += ci * xtmp[i, j]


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
def _sampled_kernel(
    block, r, y0, n_total, n_sub, Phi, Ga, Gb, Cp, Dp, Di, Hs,
    w, round_scale, adc, u_lo, u_hi, codes, prm, nls0, rec_stride, div_limit, h,
    out_acc, out_yfin, out_status, rec_y, rec_u, rec_v, full,
):  # fmt: skip
    """All candidates, ``block`` at a time (state arrays (n, block), candidate index innermost). The delayed
    held input is ``ua = v[k - Di - 1]`` on the first part of step k, ``ub = v[k - Di]`` on the rest (weights
    Ga, Gb); the output at the step's start is C x + Hs[0] ua + Hs[1] ub (the right limit)."""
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
                        vv, st = nl_step_scalar(codes[s], prm[s, 0, b0 + j], prm[s, 1, b0 + j], vv, nls[s, j])
                        nls[s, j] = st
                    v[j] = vv
            slot = k % R
            for j in range(nb):
                ring[slot, j] = v[j]
            ia = k - Di - 1
            ib = k - Di
            for j in range(nb):
                ua[j] = ring[ia % R, j] if ia >= 0 else 0.0
                ub[j] = ring[ib % R, j] if ib >= 0 else 0.0
            for j in range(nb):
                yy = y0 + Hs[0] * ua[j] + Hs[1] * ub[j]
                for i in range(n):
                    yy += Cp[i] * xp[i, j]
                ys[j] = yy
            _plant_step(Phi, Ga, Gb, Cp, Dp, y0, xp, xt, ua, ub, ye, nb)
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


def _simulate_sampled(
    loop: Loop,
    thetas: np.ndarray,
    settings: SimulationSettings,
    *,
    full: bool = False,
    nl_params: np.ndarray | None = None,
    block: int = 64,
) -> Outcome:
    """:func:`simulate` for a sampled controller (see the section comment above), every row of ``thetas``.

    Same contract and :class:`Outcome` as the continuous loop, so the costs work unchanged; the record is
    y(t^-) at a spacing that divides T or is a multiple of it.
    """
    s = settings
    ctrl = loop.controller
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
    Phi, G, H, Di = delayed_input_weights(A, B, Dp, float(loop.plant.delay), h, "zoh")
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

    _sampled_kernel(
        block, float(s.r), float(s.initial_output), n_total, n_sub, c(Phi), c(G[0]), c(G[1]), c(C.ravel()),
        Dp, Di, c(H), c(w_pad), scale, float(ctrl.adc_step or 0.0),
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
