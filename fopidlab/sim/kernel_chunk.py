"""The chunked step of :func:`fopidlab.sim.kernel._kernel` for controllers with many modes (the FOPID's
Oustaloup modes): ``nc`` consecutive steps at a time, the modes of all of them in one pass per mode pair.

Why: a step of the plain loop streams every mode's coefficients (a, g, b_r) and state of the whole block
through L1 (22 modes x 4 rows x 2 KiB per block-step for the FOPID: L2 bandwidth bound, ~0.35 ns per
mode and candidate-step). The plant sees the controller only through the dead time of ``Di`` >= 2 steps,
so the plant's outputs of the next ``nc <= Di`` steps are known before any of their controller outputs:

1. the plant steps ``nc`` times ahead (:func:`_chunk_plant`), each from the input history as it stands
   (every sample it reads is older than the chunk), its outputs into ``Yb`` rows 1 .. nc (row 0: y);
2. the modes take the ``nc`` steps mode pair by mode pair (:func:`_chunk_modes`): a pair's coefficient
   rows are loaded once from L2 and stay in L1 over the chunk, u of every step gathered in ``Ub``;
3. step by step, the kernel runs the nonlinearity chain on u (its own ``_nl_stage``: a plug-in variant of
   the kernel rebinds it) and :func:`_chunk_end` stores the history's new sample and adds the costs.

Every lane computes what the plain loop computes, in the same order (the mode sum u = ((u0 + x_0) + x_1)
+ ...), so the results are bit-identical to it; the kernel takes a chunk only for the plain continuous
step (no ramp, noise, anti-windup, open loop, sampled controller, per-candidate dead time or complex
mode) and never across a step that checks divergence or ends its segment.
"""

from __future__ import annotations

import numba

from fopidlab.models.nonlinearities import NL_BACKLASH, NL_SATURATION, nl_step_scalar
from fopidlab.sim.kernel_key import keyed
from fopidlab.sim.kernel_ring import _read_delayed, _store_sample
from fopidlab.sim.kernel_steps import _plant_step_band, _plant_step_c, _plant_step_each, plant_step
from fopidlab.sim.loop import _FASTMATH

#: the longest chunk (steps; a chunk of this length takes the unrolled :func:`_chunk_modes8`): ``Yb``
#: (CHUNK_MAX + 1, block) and ``Ub`` (CHUNK_MAX, block) stay in L1/L2
CHUNK_MAX = 8
#: the fewest real modes for which the kernel chunks (a PID's 2 modes gain nothing from it)
CHUNK_MIN_MODES = 6
#: the fewest lanes (live candidates of a block) for which it chunks: a small block's modes stay in L1 over
#: the plain steps anyway, and the chunk's extra passes cost more than they save (FOPID, 30 and 60
#: candidates: 4-7 % slower chunked, 100 and more: 8-14 % faster; CPU time, interleaved)
CHUNK_MIN_LANES = 48


@numba.njit(cache=True, _nrt=False)
@keyed
def _chunk_len(kk, nsteps, step, check_mask, n_total, Di):
    """How many steps from sub-step ``kk`` on one chunk may take: none of them the segment's last, a
    divergence check or the horizon's last step (the kernel records within a chunk); at most ``Di`` (the
    plant reads only samples older than the chunk) and :data:`CHUNK_MAX`."""
    nc = min(Di, CHUNK_MAX, nsteps - kk - 1, n_total - step - 1)
    return min(nc, check_mask - (step & check_mask))


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _chunk_plant(
    nc, kidx, Di, f, R, ring, jring, jflag, du, dyo, each, each_c, fused_each,
    Phi, G0, G1, Phi1, G01, G11, Cp, Dp, Cp1, Dp1, xp, xtmp, w0, w1, y, Yb, n, nb, b0, band,
):  # fmt: skip
    """The plant's ``nc`` steps of a chunk (the kernel's shared-delay read, d_u, the plant, d_y): ``Yb[0]``
    y, step c's output into ``Yb[c + 1]`` (``band``: Phi tridiagonal, the kernel's ``_plant_step_band``)."""
    for j in range(nb):
        Yb[0, j] = y[j]
    sk = kidx % R
    s0 = sk - Di if sk >= Di else sk - Di + R  # (sample kidx - Di's slot, then by wraps: 0 <= Di < R - 2)
    for c in range(nc):
        s0m = s0 - 1 if s0 > 0 else R - 1
        jump0 = jflag[s0] and f > 0.0
        s1 = s0 + 1 if s0 + 1 < R else 0
        jump1 = jflag[s1]
        _read_delayed(ring, jring, s0, s0m, s1, jump0, jump1, f, w0, w1, nb)
        if du != 0.0:
            for j in range(nb):
                w0[j] += du
                w1[j] += du
        ynew = Yb[c + 1]
        if band:
            _plant_step_band(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, each, each_c)
        elif each:
            _plant_step_each(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, fused_each)
        elif each_c:
            _plant_step_c(Phi1, G01, G11, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, fused_each)
        else:
            plant_step(Phi1, G01, G11, Cp1, Dp1, xp, xtmp, w0, w1, ynew, n, nb)
        if dyo != 0.0:
            for j in range(nb):
                ynew[j] += dyo
        s0 = s1


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _chunk_modes(nc, Yb, Ub, ra, rg, rbr, xr, r, drb, dy_eff, Mr, nb):
    """The real modes' ``nc`` steps of a chunk under the constant reference ``r``: z[k+1] = a z[k] + g y[k]
    + b_r r and u[k+1] = (drb r - dy_eff y[k+1]) + the sum of the modes in order, two modes per pass (the
    plain step's arithmetic), a pair's rows reused from L1 over the chunk."""
    for c in range(nc):
        for j in range(nb):
            Ub[c, j] = drb[j] * r - dy_eff[j] * Yb[c + 1, j]
    m = 0
    while m + 1 < Mr:
        for c in range(nc):
            for j in range(nb):
                yj = Yb[c, j]
                x = ra[m, j] * xr[m, j] + rg[m, j] * yj + rbr[m, j] * r
                x2 = ra[m + 1, j] * xr[m + 1, j] + rg[m + 1, j] * yj + rbr[m + 1, j] * r
                xr[m, j] = x
                xr[m + 1, j] = x2
                Ub[c, j] = (Ub[c, j] + x) + x2
        m += 2
    if m < Mr:
        for c in range(nc):
            for j in range(nb):
                x = ra[m, j] * xr[m, j] + rg[m, j] * Yb[c, j] + rbr[m, j] * r
                xr[m, j] = x
                Ub[c, j] += x


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _chunk_modes8(Yb, Ub, ra, rg, rbr, xr, rv, drb, dy_eff, Mr, nb):
    """:func:`_chunk_modes` of a chunk of exactly 8 steps, unrolled: a mode pair's states and coefficients
    stay in registers over the 8 steps and each pair is one vectorized pass over the block (one entry of
    LLVM's overlap checks instead of eight). The same arithmetic per lane and step, in the same order. The
    reference comes as ``rv`` (8 copies of r): with r itself the eight products b_r r are one common
    subexpression, which then no longer contracts into each step's FMA (not the plain step's bits)."""
    for c in range(8):
        for j in range(nb):
            Ub[c, j] = drb[j] * rv[c] - dy_eff[j] * Yb[c + 1, j]
    m = 0
    while m + 1 < Mr:
        for j in range(nb):
            a1 = ra[m, j]
            g1 = rg[m, j]
            c1 = rbr[m, j]
            a2 = ra[m + 1, j]
            g2 = rg[m + 1, j]
            c2 = rbr[m + 1, j]
            x = xr[m, j]
            x2 = xr[m + 1, j]
            yj = Yb[0, j]
            x = a1 * x + g1 * yj + c1 * rv[0]
            x2 = a2 * x2 + g2 * yj + c2 * rv[0]
            Ub[0, j] = (Ub[0, j] + x) + x2
            yj = Yb[1, j]
            x = a1 * x + g1 * yj + c1 * rv[1]
            x2 = a2 * x2 + g2 * yj + c2 * rv[1]
            Ub[1, j] = (Ub[1, j] + x) + x2
            yj = Yb[2, j]
            x = a1 * x + g1 * yj + c1 * rv[2]
            x2 = a2 * x2 + g2 * yj + c2 * rv[2]
            Ub[2, j] = (Ub[2, j] + x) + x2
            yj = Yb[3, j]
            x = a1 * x + g1 * yj + c1 * rv[3]
            x2 = a2 * x2 + g2 * yj + c2 * rv[3]
            Ub[3, j] = (Ub[3, j] + x) + x2
            yj = Yb[4, j]
            x = a1 * x + g1 * yj + c1 * rv[4]
            x2 = a2 * x2 + g2 * yj + c2 * rv[4]
            Ub[4, j] = (Ub[4, j] + x) + x2
            yj = Yb[5, j]
            x = a1 * x + g1 * yj + c1 * rv[5]
            x2 = a2 * x2 + g2 * yj + c2 * rv[5]
            Ub[5, j] = (Ub[5, j] + x) + x2
            yj = Yb[6, j]
            x = a1 * x + g1 * yj + c1 * rv[6]
            x2 = a2 * x2 + g2 * yj + c2 * rv[6]
            Ub[6, j] = (Ub[6, j] + x) + x2
            yj = Yb[7, j]
            x = a1 * x + g1 * yj + c1 * rv[7]
            x2 = a2 * x2 + g2 * yj + c2 * rv[7]
            Ub[7, j] = (Ub[7, j] + x) + x2
            xr[m, j] = x
            xr[m + 1, j] = x2
        m += 2
    if m < Mr:
        for j in range(nb):
            a1 = ra[m, j]
            g1 = rg[m, j]
            c1 = rbr[m, j]
            x = xr[m, j]
            x = a1 * x + g1 * Yb[0, j] + c1 * rv[0]
            Ub[0, j] += x
            x = a1 * x + g1 * Yb[1, j] + c1 * rv[1]
            Ub[1, j] += x
            x = a1 * x + g1 * Yb[2, j] + c1 * rv[2]
            Ub[2, j] += x
            x = a1 * x + g1 * Yb[3, j] + c1 * rv[3]
            Ub[3, j] += x
            x = a1 * x + g1 * Yb[4, j] + c1 * rv[4]
            Ub[4, j] += x
            x = a1 * x + g1 * Yb[5, j] + c1 * rv[5]
            Ub[5, j] += x
            x = a1 * x + g1 * Yb[6, j] + c1 * rv[6]
            Ub[6, j] += x
            x = a1 * x + g1 * Yb[7, j] + c1 * rv[7]
            Ub[7, j] += x
            xr[m, j] = x


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _chunk_take(Ub, c, u, v, clip, has_sat, nb):
    """Step c's controller output into u and the chain's input v (a saturation's clipping flag reset)."""
    for j in range(nb):
        u[j] = Ub[c, j]
        v[j] = u[j]
    if has_sat:
        for j in range(nb):
            clip[j] = 0.0


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _chunk_end(
    kc, kidx, step, t_base, h, dt, t_c0, r, held, ring, jflag, R, v, y, ynew, acc, u, ussb, u_last, clip, nb
):  # fmt: skip
    """The end of sub-step ``kc`` (not its segment's last) of a chunk: the history's new sample, y, the
    costs, the peak and the effort (the plain step's passes and weights); returns the step count and the
    sample index after it."""
    step += 1
    t_new = t_base + (kc + 1) * h
    h_right = h
    wgt = 0.5 * (h + h_right)
    w_all = wgt
    t_w = t_new - t_c0
    if t_w <= 1e-9 * dt:
        wgt = 0.5 * h_right if t_w > -1e-9 * dt else 0.0
        t_w = 0.0
    r_k1 = r
    kidx += 1
    slot = kidx % R
    jflag[slot] = held
    _store_sample(ring, slot, v, y, ynew, nb)
    for j in range(nb):
        e = r_k1 - y[j]
        e2 = e * e
        ea = abs(e)
        acc[0, j] += wgt * e2
        acc[1, j] += wgt * ea
        acc[2, j] += wgt * t_w * e2
        acc[3, j] += wgt * t_w * ea
        acc[6, j] += wgt * e
    for j in range(nb):
        yj = y[j]
        pk = acc[4, j]
        up = yj > pk
        acc[4, j] = yj if up else pk
        acc[5, j] = t_new if up else acc[5, j]
    for j in range(nb):
        uj = u[j]
        acc[7, j] += w_all * (uj * uj)
        acc[8, j] += w_all * abs(uj - ussb[j])
        acc[9, j] += abs(uj - u_last[j])
        u_last[j] = uj
        acc[10, j] += w_all * clip[j]
    return step, kidx


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _chunk_clocks(kk, n, t_base, h, dt, t_c0, W):
    """The weights of ``n`` sub-steps kk .. kk + n - 1 (none its segment's last: a chunk's 8, a lane tile's
    call) into ``W`` (4, n or more): the costs' weight, the costs' time, the step's end time and the effort's
    weight, as the kernel's plain step computes them."""
    for c in range(n):
        t_new = t_base + (kk + c + 1) * h
        h_right = h
        wgt = 0.5 * (h + h_right)
        w_all = wgt
        t_w = t_new - t_c0
        if t_w <= 1e-9 * dt:
            wgt = 0.5 * h_right if t_w > -1e-9 * dt else 0.0
            t_w = 0.0
        W[0, c] = wgt
        W[1, c] = t_w
        W[2, c] = t_new
        W[3, c] = w_all


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _chunk_store(ring, slot, v, clip, Cb, c, nb):
    """Step c of a chunk of 8: v into the history's new sample ``slot``, the clipping flag into ``Cb[c]``
    (the costs follow for the whole chunk in :func:`_chunk_costs8`)."""
    for j in range(nb):
        ring[slot, j] = v[j]
        Cb[c, j] = clip[j]


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _chunk_costs8(W, r, Yb, Ub, Cb, acc, ussb, u_last, y, nb):
    """The costs, the peak and the effort of a chunk's 8 steps in one pass over the block, each lane's
    accumulators in registers over the 8 steps (instead of three passes per step through ``acc``): step c's
    output ``Yb[c + 1]``, controller output ``Ub[c]``, clipping flag ``Cb[c]``, its weights ``W[:, c]``
    (:func:`_chunk_clocks`). Each accumulator adds the same terms in the same order as the plain step's
    passes (:func:`_chunk_end`), so the sums are its bits; y ends on the chunk's last output."""
    wg0 = W[0, 0]
    wt0 = W[0, 0] * W[1, 0]
    tn0 = W[2, 0]
    wa0 = W[3, 0]
    wg1 = W[0, 1]
    wt1 = W[0, 1] * W[1, 1]
    tn1 = W[2, 1]
    wa1 = W[3, 1]
    wg2 = W[0, 2]
    wt2 = W[0, 2] * W[1, 2]
    tn2 = W[2, 2]
    wa2 = W[3, 2]
    wg3 = W[0, 3]
    wt3 = W[0, 3] * W[1, 3]
    tn3 = W[2, 3]
    wa3 = W[3, 3]
    wg4 = W[0, 4]
    wt4 = W[0, 4] * W[1, 4]
    tn4 = W[2, 4]
    wa4 = W[3, 4]
    wg5 = W[0, 5]
    wt5 = W[0, 5] * W[1, 5]
    tn5 = W[2, 5]
    wa5 = W[3, 5]
    wg6 = W[0, 6]
    wt6 = W[0, 6] * W[1, 6]
    tn6 = W[2, 6]
    wa6 = W[3, 6]
    wg7 = W[0, 7]
    wt7 = W[0, 7] * W[1, 7]
    tn7 = W[2, 7]
    wa7 = W[3, 7]
    for j in range(nb):
        a0 = acc[0, j]
        a1 = acc[1, j]
        a2 = acc[2, j]
        a3 = acc[3, j]
        a6 = acc[6, j]
        a4 = acc[4, j]
        a5 = acc[5, j]
        a7 = acc[7, j]
        a8 = acc[8, j]
        a9 = acc[9, j]
        a10 = acc[10, j]
        ul = u_last[j]
        us = ussb[j]
        yj = Yb[1, j]
        e = r - yj
        e2 = e * e
        ea = abs(e)
        a0 += wg0 * e2
        a1 += wg0 * ea
        a2 += wt0 * e2
        a3 += wt0 * ea
        a6 += wg0 * e
        up = yj > a4
        a4 = yj if up else a4
        a5 = tn0 if up else a5
        uj = Ub[0, j]
        a7 += wa0 * (uj * uj)
        a8 += wa0 * abs(uj - us)
        a9 += abs(uj - ul)
        ul = uj
        a10 += wa0 * Cb[0, j]
        yj = Yb[2, j]
        e = r - yj
        e2 = e * e
        ea = abs(e)
        a0 += wg1 * e2
        a1 += wg1 * ea
        a2 += wt1 * e2
        a3 += wt1 * ea
        a6 += wg1 * e
        up = yj > a4
        a4 = yj if up else a4
        a5 = tn1 if up else a5
        uj = Ub[1, j]
        a7 += wa1 * (uj * uj)
        a8 += wa1 * abs(uj - us)
        a9 += abs(uj - ul)
        ul = uj
        a10 += wa1 * Cb[1, j]
        yj = Yb[3, j]
        e = r - yj
        e2 = e * e
        ea = abs(e)
        a0 += wg2 * e2
        a1 += wg2 * ea
        a2 += wt2 * e2
        a3 += wt2 * ea
        a6 += wg2 * e
        up = yj > a4
        a4 = yj if up else a4
        a5 = tn2 if up else a5
        uj = Ub[2, j]
        a7 += wa2 * (uj * uj)
        a8 += wa2 * abs(uj - us)
        a9 += abs(uj - ul)
        ul = uj
        a10 += wa2 * Cb[2, j]
        yj = Yb[4, j]
        e = r - yj
        e2 = e * e
        ea = abs(e)
        a0 += wg3 * e2
        a1 += wg3 * ea
        a2 += wt3 * e2
        a3 += wt3 * ea
        a6 += wg3 * e
        up = yj > a4
        a4 = yj if up else a4
        a5 = tn3 if up else a5
        uj = Ub[3, j]
        a7 += wa3 * (uj * uj)
        a8 += wa3 * abs(uj - us)
        a9 += abs(uj - ul)
        ul = uj
        a10 += wa3 * Cb[3, j]
        yj = Yb[5, j]
        e = r - yj
        e2 = e * e
        ea = abs(e)
        a0 += wg4 * e2
        a1 += wg4 * ea
        a2 += wt4 * e2
        a3 += wt4 * ea
        a6 += wg4 * e
        up = yj > a4
        a4 = yj if up else a4
        a5 = tn4 if up else a5
        uj = Ub[4, j]
        a7 += wa4 * (uj * uj)
        a8 += wa4 * abs(uj - us)
        a9 += abs(uj - ul)
        ul = uj
        a10 += wa4 * Cb[4, j]
        yj = Yb[6, j]
        e = r - yj
        e2 = e * e
        ea = abs(e)
        a0 += wg5 * e2
        a1 += wg5 * ea
        a2 += wt5 * e2
        a3 += wt5 * ea
        a6 += wg5 * e
        up = yj > a4
        a4 = yj if up else a4
        a5 = tn5 if up else a5
        uj = Ub[5, j]
        a7 += wa5 * (uj * uj)
        a8 += wa5 * abs(uj - us)
        a9 += abs(uj - ul)
        ul = uj
        a10 += wa5 * Cb[5, j]
        yj = Yb[7, j]
        e = r - yj
        e2 = e * e
        ea = abs(e)
        a0 += wg6 * e2
        a1 += wg6 * ea
        a2 += wt6 * e2
        a3 += wt6 * ea
        a6 += wg6 * e
        up = yj > a4
        a4 = yj if up else a4
        a5 = tn6 if up else a5
        uj = Ub[6, j]
        a7 += wa6 * (uj * uj)
        a8 += wa6 * abs(uj - us)
        a9 += abs(uj - ul)
        ul = uj
        a10 += wa6 * Cb[6, j]
        yj = Yb[8, j]
        e = r - yj
        e2 = e * e
        ea = abs(e)
        a0 += wg7 * e2
        a1 += wg7 * ea
        a2 += wt7 * e2
        a3 += wt7 * ea
        a6 += wg7 * e
        up = yj > a4
        a4 = yj if up else a4
        a5 = tn7 if up else a5
        uj = Ub[7, j]
        a7 += wa7 * (uj * uj)
        a8 += wa7 * abs(uj - us)
        a9 += abs(uj - ul)
        ul = uj
        a10 += wa7 * Cb[7, j]
        acc[0, j] = a0
        acc[1, j] = a1
        acc[2, j] = a2
        acc[3, j] = a3
        acc[6, j] = a6
        acc[4, j] = a4
        acc[5, j] = a5
        acc[7, j] = a7
        acc[8, j] = a8
        acc[9, j] = a9
        acc[10, j] = a10
        u_last[j] = ul
        y[j] = yj


@numba.njit(cache=True, _nrt=False)
@keyed
def chain8_codes(codes):
    """Whether :func:`_chunk_chain8` runs this chain: backlash and saturation stages only (any other stage,
    a plug-in's included, takes the per-step chain of the kernel's own ``_nl_stage``)."""
    for s in range(codes.shape[0]):
        if codes[s] != NL_BACKLASH and codes[s] != NL_SATURATION:
            return False
    return True


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _chunk_chain8(codes, prm, nls, Ub, Vb, Cb, has_sat, clip, nb):
    """The nonlinearity chain over a chunk's 8 steps, stage by stage (:func:`chain8_codes`): ``Vb[c]`` the
    chain's output of step c's controller output ``Ub[c]``, ``Cb[c]`` its clipping flag. A stage's memory
    stays in a register over the 8 steps of a lane; every sample goes through the same operator as in the
    per-step chain, in the same order, so the outputs and memories are its bits."""
    for j in range(nb):
        cj = 0.0 if has_sat else clip[j]
        for c in range(8):
            Vb[c, j] = Ub[c, j]
            Cb[c, j] = cj
    for s in range(codes.shape[0]):
        if codes[s] == NL_BACKLASH:
            _stage8_backlash(prm, s, nls, Vb, nb)
        else:
            _stage8_saturation(prm, s, nls, Vb, Cb, nb)


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _stage8_backlash(prm, s, nls, Vb, nb):
    """Stage ``s`` (backlash) of :func:`_chunk_chain8`."""
    for j in range(nb):
        p0 = prm[s, 0, j]
        p1 = prm[s, 1, j]
        p2 = prm[s, 2, j]
        p3 = prm[s, 3, j]
        st = nls[s, j]
        x0 = Vb[0, j]
        x, st = nl_step_scalar(NL_BACKLASH, p0, p1, p2, p3, x0, st)
        Vb[0, j] = x
        x0 = Vb[1, j]
        x, st = nl_step_scalar(NL_BACKLASH, p0, p1, p2, p3, x0, st)
        Vb[1, j] = x
        x0 = Vb[2, j]
        x, st = nl_step_scalar(NL_BACKLASH, p0, p1, p2, p3, x0, st)
        Vb[2, j] = x
        x0 = Vb[3, j]
        x, st = nl_step_scalar(NL_BACKLASH, p0, p1, p2, p3, x0, st)
        Vb[3, j] = x
        x0 = Vb[4, j]
        x, st = nl_step_scalar(NL_BACKLASH, p0, p1, p2, p3, x0, st)
        Vb[4, j] = x
        x0 = Vb[5, j]
        x, st = nl_step_scalar(NL_BACKLASH, p0, p1, p2, p3, x0, st)
        Vb[5, j] = x
        x0 = Vb[6, j]
        x, st = nl_step_scalar(NL_BACKLASH, p0, p1, p2, p3, x0, st)
        Vb[6, j] = x
        x0 = Vb[7, j]
        x, st = nl_step_scalar(NL_BACKLASH, p0, p1, p2, p3, x0, st)
        Vb[7, j] = x
        nls[s, j] = st


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _stage8_saturation(prm, s, nls, Vb, Cb, nb):
    """Stage ``s`` (saturation) of :func:`_chunk_chain8`, its clipping flags into ``Cb``."""
    for j in range(nb):
        p0 = prm[s, 0, j]
        p1 = prm[s, 1, j]
        p2 = prm[s, 2, j]
        p3 = prm[s, 3, j]
        st = nls[s, j]
        x0 = Vb[0, j]
        x, st = nl_step_scalar(NL_SATURATION, p0, p1, p2, p3, x0, st)
        Vb[0, j] = x
        Cb[0, j] = 1.0 if x != x0 else Cb[0, j]
        x0 = Vb[1, j]
        x, st = nl_step_scalar(NL_SATURATION, p0, p1, p2, p3, x0, st)
        Vb[1, j] = x
        Cb[1, j] = 1.0 if x != x0 else Cb[1, j]
        x0 = Vb[2, j]
        x, st = nl_step_scalar(NL_SATURATION, p0, p1, p2, p3, x0, st)
        Vb[2, j] = x
        Cb[2, j] = 1.0 if x != x0 else Cb[2, j]
        x0 = Vb[3, j]
        x, st = nl_step_scalar(NL_SATURATION, p0, p1, p2, p3, x0, st)
        Vb[3, j] = x
        Cb[3, j] = 1.0 if x != x0 else Cb[3, j]
        x0 = Vb[4, j]
        x, st = nl_step_scalar(NL_SATURATION, p0, p1, p2, p3, x0, st)
        Vb[4, j] = x
        Cb[4, j] = 1.0 if x != x0 else Cb[4, j]
        x0 = Vb[5, j]
        x, st = nl_step_scalar(NL_SATURATION, p0, p1, p2, p3, x0, st)
        Vb[5, j] = x
        Cb[5, j] = 1.0 if x != x0 else Cb[5, j]
        x0 = Vb[6, j]
        x, st = nl_step_scalar(NL_SATURATION, p0, p1, p2, p3, x0, st)
        Vb[6, j] = x
        Cb[6, j] = 1.0 if x != x0 else Cb[6, j]
        x0 = Vb[7, j]
        x, st = nl_step_scalar(NL_SATURATION, p0, p1, p2, p3, x0, st)
        Vb[7, j] = x
        Cb[7, j] = 1.0 if x != x0 else Cb[7, j]
        nls[s, j] = st


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _chunk_ring8(ring, sl, Vb, Ub, Cb, u, v, clip, nb):
    """A chunk's 8 chain outputs into the history's samples ``sl[c]``; u, v and the clipping flag end on the
    chunk's last step."""
    for c in range(8):
        slot = sl[c]
        for j in range(nb):
            ring[slot, j] = Vb[c, j]
    for j in range(nb):
        u[j] = Ub[7, j]
        v[j] = Vb[7, j]
        clip[j] = Cb[7, j]
