"""The one simulation kernel (:func:`_kernel`): every loop the engine runs -- continuous controller modes,
a sampled controller, the feedback path open -- one population at a time, a block of candidates at a time.

See :mod:`fopidlab.sim.engine` for what is exact and why; the per-step pieces are in
:mod:`fopidlab.sim.kernel_steps`, the arrays it takes are built in :mod:`fopidlab.sim.packing`.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from fopidlab.models.nonlinearities import (
    NL_BACKLASH,
    NL_SATURATION,
    kernel_for,
    nl_step_scalar,
    rebind_globals,
)
from fopidlab.sim import kernel_chunk as kc
from fopidlab.sim import kernel_tile as kt
from fopidlab.sim.kernel_key import keyed
from fopidlab.sim.kernel_ring import (
    _read_delayed,
    _read_delayed_each,
    _read_delayed_hold,
    _read_held,
    _read_runs,
    _regrid,
    _ring_sizes,
    _runs_to_copy,
    _state_pair,
    _store_input,
    _store_sample,
)
from fopidlab.sim.kernel_steps import (
    _compact,
    _gather_modes,
    _mode_inputs,
    _nl_stage,
    _plant_c3,
    _plant_each3,
    _plant_step3,
    _plant_step_band,
    _plant_step_c,
    _plant_step_each,
    _record,
    _sampled_costs,
    _sampled_output,
    _sampled_update,
    _tridiagonal,
    _write_lane,
    _zero_lane,
    noise_at,
    plant_step,
)
from fopidlab.sim.loop import _FASTMATH, N_ACC


@numba.njit(cache=True, fastmath=_FASTMATH)
@keyed
def _kernel(
    block, dt, seg_lv, seg_n, seg_r, seg_du, seg_dy, lv_M,
    Phi_l, G0_l, G1_l, Cp, Dp, xp0, Lp, real_l, cplx_l,
    dr, dy, codes, prm, nls0, rec_stride, div_limit, stop_w, stop_at,
    out_acc, out_yfin, out_status, rec_y, rec_u, rec_v, full,
    seg_rs, seg_rj, noise, t_c0, aw_mode, u_in, u_held, uss, cw, c_sub, c_prm, Hs, costs,
):  # fmt: skip
    """Simulate all candidates, ``block`` at a time: a block's state stays in cache and every inner loop runs
    over the block's candidates (contiguous, vectorizable).

    Segment ``q`` advances ``seg_n[q]`` steps of dt in ``lv_M[seg_lv[q]]`` sub-steps each, with that level's
    exact coefficients (index ``seg_lv[q]`` of the ``*_l`` arrays), under the constant signal values
    ``seg_r[q]``, ``seg_du[q]``, ``seg_dy[q]``; a change of r or d_y at a segment's start is an event.
    Plant arrays carry the candidates on their last axis (length 1 = shared: :func:`plant_step`, else
    :func:`plant_step_each`). ``stop_w`` (4,) all zero: no early stop; else see :class:`EarlyStop`
    (``stop_at`` per candidate, -inf for the padding).

    Inputs (:func:`_input_arrays`): within segment ``q`` the reference is ``seg_r[q] + seg_rs[q] (t - t_q)``
    (a ramp enters the modes through their FOH gain, row 4 of the mode coefficients) and ``seg_rj[q]`` is its
    jump at the segment's start (an event); ``noise`` (empty: none) holds n(k dt), linear between samples,
    added to the fed-back y only; the costs weight the samples from ``t_c0`` on, with time ``t - t_c0``;
    ``aw_mode`` 1 (back-calculation: row 5 of the real modes' coefficients is the gain of v_sat - u into
    each integrating mode) or 2 (clamping: row 5 != 0 marks the integrating modes), the saturation being the
    chain's first stage.

    The feedback path open (:func:`simulate_open_loop`, one level, M = 1): ``u_in`` (one value per step of
    dt, empty for a closed loop) replaces the controller in front of the nonlinearity chain, each sample
    entering the input history before the step that reads it (a dead time under one step reads the sample
    at the step's end); ``u_held``: each sample is held (a jump at every sample), else linear between
    samples (the ramp from the zero history to the first sample included).

    Accumulators (rows of ``out_acc``, :data:`N_ACC`): 0-3 ISE, IAE, ITSE, ITAE and 6 IE (the signed
    integral of e) on the costs' clock (from ``t_c0``), 4-5 the peak and its time; the effort rows over
    the whole horizon, by the same trapezoidal rule with both limits at a jump: 7 the integral of u^2, 8 of
    |u - uss| (``uss`` per candidate, the loop's steady-state control), 9 the total variation of u (the
    jump from rest at t = 0 and every jump at an event included), 10 the time during which a saturation
    stage of the chain clips its input (the trapezoid of the clipping indicator).

    A sampled controller (``cw`` (nw, P) its difference equation's weights w_0 .. w_(nw-1) per candidate,
    none: nw = 0): no modes, one level, the kernel's step ``dt`` is h = T / ``c_sub``; every ``c_sub`` steps
    it updates u from the error history (``c_prm``: rounding scale, A/D step, u_min, u_max, the output offset
    y0), the chain acts on the held command and the plant sees it behind the dead time through the split
    ZOH pair (``G0``, ``G1`` per :func:`~fopidlab.models.discretization.delayed_input_weights`, ``Hs`` (2, K)
    its feed-through); the costs are each step's trapezoid from y's right limit at its start to the left
    limit at its end, the record holds y(t^-) (see the sampled-data section below).

    ``costs`` False: a continuous loop's plain steps leave the accumulators alone (a caller that reads the
    record only: the open loop, the diagnosis' replays), ~a fifth of a small block's step."""
    P = dr.shape[0]
    nw = cw.shape[0]
    sampled = nw > 0
    # divergence (and early stop) checked every 128 steps, every 64 for a sampled controller (its steps are
    # samples: a loop of gains 50 on the S&B incubator overflows within 128 of them)
    check_mask = 63 if sampled else 127
    fused_each = 1 <= Phi_l.shape[1] <= 3  # per-candidate plants: one fused pass if all strictly proper
    # a shared third-order strictly proper plant (the DC servo): plant_step's fused pass, without plant_step's
    # call around it (numba passes every array as its fields: a call costs ~100 cycles a step)
    fused3 = Phi_l.shape[1] == 3 and Phi_l.shape[3] == 1 and Cp.shape[1] == 1 and Dp[0] == 0.0
    for j in range(Dp.shape[0]):
        if Dp[j] != 0.0:
            fused_each = False
    c_scale, c_adc, c_lo, c_hi, c_y0 = c_prm[0], c_prm[1], c_prm[2], c_prm[3], c_prm[4]
    n_in = u_in.shape[0]
    held = n_in > 0 and u_held  # (a closed loop's history is continuous but at its events)
    n = Phi_l.shape[1]
    each = Phi_l.shape[3] > 1
    each_c = Cp.shape[1] > 1  # C, D (and the initial state) per candidate; Phi, G0, G1 too where ``each``
    each_delay = Lp.shape[0] > 1
    band = n > 3 and _tridiagonal(Phi_l)  # a modal plant (a fractional one's): ~3n products a step, not n^2
    Mr = real_l.shape[3]
    Mc = cplx_l.shape[4]
    S = codes.shape[0]
    nseg = seg_lv.shape[0]
    R_l, F_l, Rmax = _ring_sizes(dt, lv_M, Lp)  # the plant-input history per level
    n_total = 0
    for q in range(nseg):
        n_total += seg_n[q] * lv_M[seg_lv[q]]
    nb = block  # arrays are padded to whole blocks; padding candidates are inert
    xp, xtmp = _state_pair(n, nb)  # placed apart in memory: loads of xp not matched to stores of xtmp
    xr = np.zeros((Mr, nb))
    xcr = np.zeros((Mc, nb))
    xci = np.zeros((Mc, nb))
    b1_prev_r = np.zeros((Mr, nb))
    b1_prev_cr = np.zeros((Mc, nb))
    b1_prev_ci = np.zeros((Mc, nb))
    dy_eff = np.empty(nb)
    # (uninitialized: a block zeroes the rows it reads before writing them, a jump is read only where flagged)
    ring = np.empty((Rmax, nb))
    jring = np.empty((Rmax, nb))
    jflag = np.zeros(Rmax, dtype=np.bool_)
    ring2 = np.empty((Rmax, nb))
    jring2 = np.empty((Rmax, nb))
    jflag2 = np.zeros(Rmax, dtype=np.bool_)
    mst = np.zeros(8, dtype=np.int64)
    runs = np.zeros((3, nb), dtype=np.int64)  # lanes of equal per-candidate dead time (_read_delayed_each)
    y = np.empty(nb)
    u = np.empty(nb)
    v = np.empty(nb)
    w0 = np.empty(nb)
    w1 = np.empty(nb)
    ynew = np.empty(nb)
    acc = np.zeros((N_ACC, nb))
    alive = np.ones(nb, dtype=np.bool_)
    u_last = np.empty(nb)  # u at the previous sample (total variation)
    clip = np.zeros(nb)  # 1.0 where a saturation stage clipped its input at the last sample
    v_in = np.empty(nb)
    clip_m = np.empty(nb)
    hist = np.zeros((nw, nb))  # a sampled controller's error history e[k], e[k-1], ...
    ys = np.empty(nb)
    has_sat = False
    for s in range(S):
        if codes[s] == NL_SATURATION:
            has_sat = True
    # early stop: only from the segment after the last jump of r or d_y on (the integrals then only grow)
    stopping = stop_w[0] + stop_w[1] + stop_w[2] + stop_w[3] > 0.0
    q_free = 0
    for q in range(1, nseg):
        if seg_r[q] != seg_r[q - 1] or seg_dy[q] != seg_dy[q - 1]:
            q_free = q
    stopped = np.zeros(nb, dtype=np.bool_)
    frozen = np.zeros(nb, dtype=np.bool_)  # written out when frozen (early stop), so its values are its own
    # lanes can be compacted (early stop) where nothing but the lane arrays is per candidate
    compacting = stopping and not each_c and not each_delay
    cand = np.empty(nb, dtype=np.int64)  # lane j simulates candidate cand[j]
    rl = np.empty((6, Mr, nb))
    cl = np.empty((6, 2, Mc, nb))
    ra, rg, rbr, rb1 = rl[0], rl[1], rl[2], rl[3]
    rbs, raw = rl[4], rl[5]  # the ramp gain and the anti-windup row (inputs)
    cbsr, cbsi = cl[4, 0], cl[4, 1]
    car, cai, cgr, cgi = cl[0, 0], cl[0, 1], cl[1, 0], cl[1, 1]
    cbrr, cbri, cb1r, cb1i = cl[2, 0], cl[2, 1], cl[3, 0], cl[3, 1]
    block_nb = nb
    Di_b = np.zeros(nb, dtype=np.int64)
    f_b = np.zeros(nb)
    has_noise = noise.shape[0] > 0
    # anti-windup: v_sat - u of the step's start (or 1.0 where integration stops) and the states it holds;
    # both rewritten at every step's start, so early stop's compaction need not carry them
    aw_c = np.zeros(nb)
    xr_held = np.zeros((Mr, nb))
    # many real modes: the plain continuous step runs in chunks of steps (kernel_chunk), y and u of a chunk's
    # steps in these
    chunking = not sampled and n_in == 0 and not each_delay and not has_noise and aw_mode == 0
    chunking = chunking and Mc == 0 and Mr >= kc.CHUNK_MIN_MODES
    Yb = np.empty((kc.CHUNK_MAX + 1, nb) if chunking else (1, 1))
    Ub = np.empty((kc.CHUNK_MAX, nb) if chunking else (1, 1))
    rv8 = np.empty(8)
    Cb = np.empty((kc.CHUNK_MAX, nb) if chunking else (1, 1))  # a chunk's clipping flags, step by step
    Wc = np.empty((4, kc.CHUNK_MAX))  # a chunk's step weights (_chunk_clocks)
    Vb = np.empty((kc.CHUNK_MAX, nb) if chunking else (1, 1))  # a chunk's chain outputs (_chunk_chain8)
    sl8 = np.empty(kc.CHUNK_MAX, dtype=np.int64)
    chain8 = kc.chain8_codes(codes)
    # the plain step on the DC servo's kind of loop (modes, one backlash stage), a tile of lanes at a time
    tiling = n == 3 and not each and fused_each and Mr >= 2 and S == 1 and codes[0] == NL_BACKLASH
    tiling = tiling and costs and not sampled and n_in == 0 and not has_noise and aw_mode == 0
    ti, tf, tl, jf = kt.tile_scratch(Mr, Mc, Rmax)
    for bi in range((P + block - 1) // block):
        b0 = bi * block
        nb = block_nb
        b1 = b0 + nb
        for j in range(nb):
            cand[j] = b0 + j
        for i in range(n):
            for j in range(nb):
                xp[i, j] = xp0[i, b0 + j] if each_c else xp0[i, 0]
        xr[:, :] = 0.0
        xcr[:, :] = 0.0
        xci[:, :] = 0.0
        b1_prev_r[:, :] = 0.0
        b1_prev_cr[:, :] = 0.0
        b1_prev_ci[:, :] = 0.0
        acc[:, :] = 0.0
        alive[:] = True
        stopped[:] = False
        frozen[:] = False
        done = False
        nls = np.ascontiguousarray(nls0[:, b0:b1])
        prm_b = np.ascontiguousarray(prm[:, :, b0:b1])  # (S, N_PARAMS, block)
        drb = np.ascontiguousarray(dr[b0:b1])
        dyb = np.ascontiguousarray(dy[b0:b1])
        ussb = np.ascontiguousarray(uss[b0:b1])
        cwb = np.ascontiguousarray(cw[:, b0:b1])
        hist[:, :] = 0.0
        mst[7] = 0
        lv0 = seg_lv[0]
        R = R_l[lv0]
        for a in range(R):  # the history before t = 0 is zero
            jflag[a] = False
            for j in range(nb):
                ring[a, j] = 0.0
        # t = 0: modes at rest, plant at its initial state; the plant input jumps from its zero history
        h_first = dt / lv_M[lv0]
        r = seg_r[0]
        dyo = seg_dy[0]
        n_now = noise[0] if has_noise else 0.0
        w_first = 0.5 * h_first if t_c0 <= 0.0 else 0.0
        for j in range(nb):
            if sampled:  # the plant at rest at the output offset, no command before the first update
                yy = c_y0 + dyo if dyo != 0.0 else c_y0
                y[j] = yy
                u[j] = 0.0
                v[j] = 0.0
                u_last[j] = 0.0
                clip[j] = 0.0
                acc[4, j] = yy
                rec_y[0, b0 + j] = yy
                continue
            yy = 0.0
            for i in range(n):
                yy += (Cp[i, b0 + j] if each_c else Cp[i, 0]) * xp[i, j]
            if dyo != 0.0:
                yy += dyo
            y[j] = yy
            uu = drb[j] * r - dyb[j] * (yy + n_now)
            if n_in > 0:
                uu = u_in[0]
            u[j] = uu
            clipped = 0.0
            for s in range(S):
                u_s = uu
                uu, st = nl_step_scalar(
                    codes[s], prm_b[s, 0, j], prm_b[s, 1, j], prm_b[s, 2, j], prm_b[s, 3, j], uu, nls[s, j]
                )
                nls[s, j] = st
                if codes[s] == NL_SATURATION and uu != u_s:
                    clipped = 1.0
            v[j] = uu
            ring[0, j] = uu
            jring[0, j] = uu
            e = r - yy
            acc[0, j] = w_first * e * e
            acc[1, j] = w_first * abs(e)
            acc[4, j] = yy
            acc[5, j] = 0.0
            acc[6, j] = w_first * e
            u0 = u[j]
            acc[7, j] = 0.5 * h_first * u0 * u0
            acc[8, j] = 0.5 * h_first * abs(u0 - ussb[j])
            acc[9, j] = abs(u0)  # the jump from rest
            acc[10, j] = 0.5 * h_first * clipped
            u_last[j] = u0
            clip[j] = clipped
            rec_y[0, b0 + j] = yy
            if full:
                rec_u[0, b0 + j] = u[j]
                rec_v[0, b0 + j] = uu
        jflag[0] = (n_in == 0 or held) and not sampled
        step = 0  # global step counter (for the divergence check)
        kidx = 0  # index of the current sample on the active level's grid
        t_base = 0.0  # time at the start of the segment
        lv_prev = -1
        M_prev = lv_M[lv0]
        Di = 0
        f = 0.0
        _gather_modes(real_l, cplx_l, lv0, bi, cand, b0, nb, rl, cl)
        Phi, G0, G1 = Phi_l[lv0], G0_l[lv0], G1_l[lv0]
        Phi1, G01, G11 = Phi[:, :, 0], G0[:, 0], G1[:, 0]
        Cp1 = Cp[:, 0]
        Dp1 = Dp[0]
        r_end = seg_r[0]  # the reference at the end of the previous step
        k_c = 0  # index of the segment's first sample on the dt grid (the noise's grid)
        for q in range(nseg):
            # a new block, level or grid: the skewed history copy (in ring2, the re-grid's scratch, free
            # between re-grids) is rebuilt at its first read, the block's dead-time bounds recomputed. (A
            # frozen lane's column of the copy keeps its last samples: its results are written, nothing
            # reads its state.)
            mst[0] = 0
            mst[2] = 0
            lv = seg_lv[q]
            Mq = lv_M[lv]
            h = dt / Mq
            if Mq != M_prev:  # re-grid the input history onto this level's grid
                k_new = (kidx * Mq) // M_prev
                _regrid(ring, jring, jflag, R, M_prev, ring2, jring2, jflag2, R_l[lv], Mq, k_new, F_l[lv], nb)
                ring, ring2 = ring2, ring
                jring, jring2 = jring2, jring
                jflag, jflag2 = jflag2, jflag
                kidx = k_new
            R = R_l[lv]
            if lv != lv_prev:
                # a fraction below 1e-9 is 0 (as discretization.split_delay): fastmath's reciprocal turns
                # L / h of a whole multiple into Di + 2e-16 in the vectorized loop, which would read the
                # jump's left limit
                if each_delay:
                    for j in range(nb):
                        Di_b[j] = int(math.floor(Lp[b0 + j] / h + 1e-9))
                        fr = Lp[b0 + j] / h - Di_b[j]
                        f_b[j] = fr if fr >= 1e-9 else 0.0
                else:
                    Di = int(math.floor(Lp[0] / h + 1e-9))
                    fr = Lp[0] / h - Di
                    f = fr if fr >= 1e-9 else 0.0
                Phi, G0, G1 = Phi_l[lv], G0_l[lv], G1_l[lv]
                Phi1, G01, G11 = Phi[:, :, 0], G0[:, 0], G1[:, 0]
                _gather_modes(real_l, cplx_l, lv, bi, cand, b0, nb, rl, cl)
                # the carried state is z = x - b1 y (y as measured) with this level's b1: shift it from the
                # previous level's
                n_now = noise[k_c] if has_noise else 0.0
                for m in range(Mr):
                    for j in range(nb):
                        xr[m, j] -= (rb1[m, j] - b1_prev_r[m, j]) * (y[j] + n_now)
                        b1_prev_r[m, j] = rb1[m, j]
                for m in range(Mc):
                    for j in range(nb):
                        xcr[m, j] -= (cb1r[m, j] - b1_prev_cr[m, j]) * (y[j] + n_now)
                        xci[m, j] -= (cb1i[m, j] - b1_prev_ci[m, j]) * (y[j] + n_now)
                        b1_prev_cr[m, j] = cb1r[m, j]
                        b1_prev_ci[m, j] = cb1i[m, j]
                for j in range(nb):
                    sb1 = 0.0
                    for m in range(Mr):
                        sb1 += rb1[m, j]
                    for m in range(Mc):
                        sb1 += cb1r[m, j]
                    dy_eff[j] = dyb[j] - sb1
                lv_prev = lv
            r = seg_r[q]
            rs = seg_rs[q]
            du = seg_du[q]
            dyo = seg_dy[q]
            if q > 0 and not sampled and (seg_rj[q] != 0.0 or dyo != seg_dy[q - 1]):
                # -- an event: r and/or d_y jump. y jumps with d_y (so does the carried z = x - b1 y), u
                # through the direct terms; the history keeps the jump of v to be read with the right limits.
                d_r = seg_rj[q]
                d_y = dyo - seg_dy[q - 1]
                if d_y != 0.0:
                    for m in range(Mr):
                        for j in range(nb):
                            xr[m, j] -= rb1[m, j] * d_y
                    for m in range(Mc):
                        for j in range(nb):
                            xcr[m, j] -= cb1r[m, j] * d_y
                            xci[m, j] -= cb1i[m, j] * d_y
                slot = kidx % R
                w_ev = 0.5 * h if t_base >= t_c0 - 1e-9 * dt else 0.0  # no cost before the reference change
                t_ev = t_base - t_c0 if t_base > t_c0 else 0.0
                for j in range(nb):
                    e_m = r_end - y[j]
                    y[j] += d_y
                    e_p = r - y[j]
                    # the trapezoid at the jump: the previous step ended on e_m, this one starts on e_p
                    acc[0, j] += w_ev * (e_p * e_p - e_m * e_m)
                    acc[1, j] += w_ev * (abs(e_p) - abs(e_m))
                    acc[2, j] += w_ev * t_ev * (e_p * e_p - e_m * e_m)
                    acc[3, j] += w_ev * t_ev * (abs(e_p) - abs(e_m))
                    if y[j] > acc[4, j]:
                        acc[4, j] = y[j]
                        acc[5, j] = t_base
                    acc[6, j] += w_ev * (e_p - e_m)
                    u_m = u[j]
                    u[j] += drb[j] * d_r - dyb[j] * d_y
                    u_p = u[j]
                    acc[7, j] += 0.5 * h * (u_p * u_p - u_m * u_m)
                    acc[8, j] += 0.5 * h * (abs(u_p - ussb[j]) - abs(u_m - ussb[j]))
                    acc[9, j] += abs(u_p - u_m)
                    u_last[j] = u_p
                    v[j] = u[j]
                    clip_m[j] = clip[j]  # (the clipping indicator before the jump)
                    clip[j] = 0.0
                for s in range(S):
                    if has_sat and codes[s] == NL_SATURATION:
                        for j in range(nb):
                            v_in[j] = v[j]
                        _nl_stage(NL_SATURATION, prm_b, s, v, nls, nb)
                        for j in range(nb):
                            if v[j] != v_in[j]:
                                clip[j] = 1.0
                    else:
                        _nl_stage(codes[s], prm_b, s, v, nls, nb)
                for j in range(nb):
                    acc[10, j] += 0.5 * h * (clip[j] - clip_m[j])
                    jring[slot, j] = v[j] - ring[slot, j]
                    ring[slot, j] = v[j]
                jflag[slot] = True
                # the right limits
                _record(rec_y, rec_u, rec_v, kidx, Mq * rec_stride, cand, y, u, v, nb, full)
            nsteps = seg_n[q] * Mq
            if q + 1 < nseg:
                h_after = dt / lv_M[seg_lv[q + 1]]
            else:
                h_after = 0.0
            r_k1 = r
            chunky = chunking and rs == 0.0 and Di >= 2
            kk_next = 0
            for kk in range(nsteps):
                if kk < kk_next:  # (taken by the chunk before)
                    continue
                if tiling and nb >= 8 and rs == 0.0 and du == 0.0 and dyo == 0.0:  # (the checks stay plain)
                    nc = kt.tile_run(
                        kk, nsteps, step, check_mask, n_total, kidx, Di, f, R, jflag, held, t_base, h, t_c0,
                        dt, Mq * rec_stride, each_delay, runs, mst, Di_b, f_b, ti, tf, tl, jf, ring, jring,
                        Phi, G0, G1, Cp, Dp1, xp, xr, rl, Mr, xcr, xci, cl, Mc, y, u, v, u_last, clip, acc,
                        nls, prm_b, drb, dy_eff, ussb, r, rec_y, rec_u, rec_v, cand, full, nb, b0, each_c,
                    )  # fmt: skip
                    if nc > 0:
                        step, kidx, kk_next = step + nc, kidx + nc, kk + nc
                        continue
                if chunky and nb >= kc.CHUNK_MIN_LANES:  # the plain step of many modes, nc steps at once
                    nc = kc._chunk_len(kk, nsteps, step, check_mask, n_total, Di)
                    if nc >= 2:
                        kc._chunk_plant(
                            nc, kidx, Di, f, R, ring, jring, jflag, du, dyo, each, each_c, fused_each,
                            Phi, G0, G1, Phi1, G01, G11, Cp, Dp, Cp1, Dp1, xp, xtmp, w0, w1, y, Yb, n, nb, b0,
                            band,
                        )  # fmt: skip
                        if nc == 8:  # (unrolled: the states and coefficients in registers over the chunk)
                            for c in range(8):
                                rv8[c] = r
                            kc._chunk_modes8(Yb, Ub, ra, rg, rbr, xr, rv8, drb, dy_eff, Mr, nb)
                            if chain8:  # the chain stage by stage over the 8 steps, then the history
                                kc._chunk_chain8(codes, prm_b, nls, Ub, Vb, Cb, has_sat, clip, nb)
                                k0 = kidx
                                for c in range(8):
                                    kidx += 1
                                    slot = kidx % R
                                    jflag[slot] = held
                                    sl8[c] = slot
                                kc._chunk_ring8(ring, sl8, Vb, Ub, Cb, u, v, clip, nb)
                                per = Mq * rec_stride
                                for c in range(8):
                                    if (k0 + c + 1) % per == 0:
                                        _record(rec_y, rec_u, rec_v, k0 + c + 1, per, cand, Yb[c + 1], Ub[c],
                                                Vb[c], nb, full)  # fmt: skip
                        else:
                            kc._chunk_modes(nc, Yb, Ub, ra, rg, rbr, xr, r, drb, dy_eff, Mr, nb)
                        # (else step by step the chain and the history; a chunk of 8: its costs in one pass)
                        for c in range(nc if not (nc == 8 and chain8) else 0):
                            kc._chunk_take(Ub, c, u, v, clip, has_sat, nb)
                            for s in range(S):  # (the chain as in the plain step)
                                if has_sat and codes[s] == NL_SATURATION:
                                    for j in range(nb):
                                        v_in[j] = v[j]
                                    _nl_stage(NL_SATURATION, prm_b, s, v, nls, nb)
                                    for j in range(nb):
                                        if v[j] != v_in[j]:
                                            clip[j] = 1.0
                                else:
                                    _nl_stage(codes[s], prm_b, s, v, nls, nb)
                            if nc == 8:
                                kidx += 1
                                slot = kidx % R
                                jflag[slot] = held
                                kc._chunk_store(ring, slot, v, clip, Cb, c, nb)
                            else:
                                step, kidx = kc._chunk_end(
                                    kk + c, kidx, step, t_base, h, dt, t_c0, r, held, ring, jflag, R, v, y,
                                    Yb[c + 1], acc, u, ussb, u_last, clip, nb,
                                )  # fmt: skip
                            if kidx % (Mq * rec_stride) == 0:  # (y is Yb[c + 1] after _chunk_end)
                                _record(rec_y, rec_u, rec_v, kidx, Mq * rec_stride, cand, Yb[c + 1], u, v,
                                        nb, full)  # fmt: skip
                        if nc == 8:
                            kc._chunk_clocks(kk, 8, t_base, h, dt, t_c0, Wc)
                            kc._chunk_costs8(Wc, r, Yb, Ub, Cb, acc, ussb, u_last, y, nb)
                            step += 8
                        kk_next = kk + nc
                        continue
                step += 1
                t_new = t_base + (kk + 1) * h
                h_right = h if kk + 1 < nsteps else h_after
                wgt = 0.5 * (h + h_right)
                w_all = wgt  # the effort integrals' weight (the whole horizon)
                t_w = t_new - t_c0  # the costs' clock starts at the reference change
                if t_w <= 1e-9 * dt:
                    wgt = 0.5 * h_right if t_w > -1e-9 * dt else 0.0
                    t_w = 0.0
                r_k = r  # the reference at the step's start and end (a ramp moves within the segment)
                r_k1 = r
                if rs != 0.0:
                    r_k = r + rs * (kk * h)  # (not (kk + 1) * h: t_new's product must keep its FMA)
                    r_k1 = r_k + rs * h
                if sampled:
                    # -- a sampled controller (S&B eq. 29): at t = kT it reads y(kT^-) (with the noise,
                    # through the A/D step), updates u from the error history, rounds and clamps it; the
                    # chain acts on the held command once per update
                    if kidx % c_sub == 0:
                        n_m = noise_at(noise, k_c, kk, Mq) if has_noise else 0.0
                        _sampled_update(
                            hist, cwb, y, u, v, u_last, clip, acc, r_k, n_m, has_noise, c_adc, c_scale, c_lo,
                            c_hi, nw, nb,
                        )  # fmt: skip
                        for s in range(S):
                            if has_sat and codes[s] == NL_SATURATION:
                                for j in range(nb):
                                    v_in[j] = v[j]
                                _nl_stage(NL_SATURATION, prm_b, s, v, nls, nb)
                                for j in range(nb):
                                    if v[j] != v_in[j]:
                                        clip[j] = 1.0
                            else:
                                _nl_stage(codes[s], prm_b, s, v, nls, nb)
                        if kidx == 0 and full:  # the command held from t = 0 on
                            for j in range(nb):
                                rec_u[0, cand[j]] = u[j]
                                rec_v[0, cand[j]] = v[j]
                    # -- the held input behind the dead time: v[k - Di - 1] on the step's first part,
                    # v[k - Di] on the rest (the split ZOH pair G0, G1 of delayed_input_weights)
                    _read_held(ring, R, kidx, v, Di, Di_b, each_delay, w0, w1, nb)
                    # the output at the step's start, its right limit (a biproper plant's jumps with u)
                    _sampled_output(ys, w0, w1, Hs, Cp, xp, c_y0, dyo, each, b0, n, nb)
                    if du != 0.0:
                        for j in range(nb):
                            w0[j] += du
                            w1[j] += du
                    if band:
                        _plant_step_band(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, each, each_c)
                    elif each:
                        _plant_step_each(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, fused_each)
                    else:
                        plant_step(Phi1, G01, G11, Cp1, Dp1, xp, xtmp, w0, w1, ynew, n, nb)
                    for j in range(nb):
                        ynew[j] += c_y0
                        if dyo != 0.0:
                            ynew[j] += dyo
                    kidx += 1
                    # -- the costs: each step's trapezoid, from the right limit at its start to the left one
                    # at its end
                    tk = t_base + kk * h
                    _sampled_costs(acc, ys, ynew, y, r_k, r_k1, h, tk, t_c0, u, ussb, clip, nb)
                else:
                    if aw_mode == 1:  # back-calculation: kb (v_sat - u) of the step's start, held over it
                        for j in range(nb):
                            aw_c[j] = min(max(u[j], prm_b[0, 0, j]), prm_b[0, 1, j]) - u[j]
                    elif aw_mode == 2:  # clamping: saturated and the error drives further into saturation
                        for j in range(nb):
                            over = u[j] - min(max(u[j], prm_b[0, 0, j]), prm_b[0, 1, j])
                            e_meas = r_k - y[j] - (noise_at(noise, k_c, kk, Mq) if has_noise else 0.0)
                            aw_c[j] = 1.0 if over * e_meas > 0.0 else 0.0
                        for m in range(Mr):
                            for j in range(nb):
                                # x = z + b1 y (the true y: the noise below)
                                xr_held[m, j] = xr[m, j] + rb1[m, j] * y[j]
                    if n_in > 0:  # open loop: the next input sample through the chain, into the history
                        uk = u_in[kidx + 1]
                        for j in range(nb):
                            v[j] = uk
                        for s in range(S):
                            _nl_stage(codes[s], prm_b, s, v, nls, nb)
                        _store_input(ring, jring, jflag, R, kidx + 1, v, held, nb)
                    # -- delayed plant inputs w(t_k - L), w(t_k+1 - L) from the ring buffer (linear
                    # interpolation)
                    # At a jump (flagged sample) a step *ending* there uses the left limit, a step *starting*
                    # there the right limit, so the jump is not smeared into a ramp over the preceding step.
                    sk = kidx % R  # (the step's one integer division: the slots below wrap from it)
                    if each_delay and mst[2] == 1 and mst[6] > 0:  # (runs of equal dead time, fewer arrays)
                        _read_runs(ring, jring, jflag, R, kidx, runs, n_in > 0, w0, w1, mst)
                    elif each_delay:
                        _read_delayed_each(
                            ring, jring, jflag, R, kidx, Di_b, f_b, w0, w1, nb, n_in > 0, ring2, mst, runs
                        )
                    else:
                        # the slots of samples kidx - Di, one before and one after (0 <= Di < R - 2,
                        # _ring_sizes)
                        s0 = sk - Di if sk >= Di else sk - Di + R
                        s0m = s0 - 1 if s0 > 0 else R - 1
                        jump0 = jflag[s0] and f > 0.0
                        if Di >= 1 or n_in > 0:  # both reads in one pass (the jump tests are per step)
                            s1 = s0 + 1 if s0 + 1 < R else 0
                            jump1 = jflag[s1]
                            _read_delayed(ring, jring, s0, s0m, s1, jump0, jump1, f, w0, w1, nb)
                        else:  # dead time under one step: hold the latest sample (first-order accurate)
                            _read_delayed_hold(ring, jring, s0, s0m, sk, jump0, f, w0, w1, nb)
                    if du != 0.0:  # input disturbance at the plant: held over the step, exact through G0 + G1
                        for j in range(nb):
                            w0[j] += du
                            w1[j] += du
                    # -- plant
                    if band:
                        _plant_step_band(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, each, each_c)
                    elif each and fused_each and n == 3:  # (_plant_step_each's fused pass, one call less)
                        _plant_each3(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0)
                    elif each:
                        _plant_step_each(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, fused_each)
                    elif each_c and fused_each and n == 3:  # (_plant_step_c's fused pass, fewer arrays)
                        _plant_c3(Phi1, G01, G11, Cp, xp, w0, w1, ynew, nb, b0)
                    elif each_c:
                        _plant_step_c(Phi1, G01, G11, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, fused_each)
                    elif fused3:  # (plant_step's own fused pass, called directly: one call less per step)
                        _plant_step3(Phi1, G01, G11, Cp1, Dp1, xp, w0, w1, ynew, nb)
                    else:
                        plant_step(Phi1, G01, G11, Cp1, Dp1, xp, xtmp, w0, w1, ynew, n, nb)
                    if dyo != 0.0:
                        for j in range(nb):
                            ynew[j] += dyo
                    # -- controller modes: z[k+1] = a z[k] + g y[k] + b_r r; u = sum Re z + sum(b1) y[k+1]
                    # + ...
                    # (two modes per pass over the block, u and y moving once for both; the first pass also
                    # starts u from its direct terms. Four per pass measured slower on the FOPID case: more
                    # streams through L2 than its prefetchers follow)
                    m = 0
                    while m + 1 < Mr:
                        for j in range(nb):
                            yj = y[j]
                            x = ra[m, j] * xr[m, j] + rg[m, j] * yj + rbr[m, j] * r_k
                            x2 = ra[m + 1, j] * xr[m + 1, j] + rg[m + 1, j] * yj + rbr[m + 1, j] * r_k
                            xr[m, j] = x
                            xr[m + 1, j] = x2
                            u0 = u[j] if m > 0 else drb[j] * r_k1 - dy_eff[j] * ynew[j]
                            u[j] = (u0 + x) + x2
                        m += 2
                    if Mr < 2:
                        for j in range(nb):
                            u[j] = drb[j] * r_k1 - dy_eff[j] * ynew[j]
                    if m < Mr:
                        for j in range(nb):
                            x = ra[m, j] * xr[m, j] + rg[m, j] * y[j] + rbr[m, j] * r_k
                            xr[m, j] = x
                            u[j] += x
                    for m in range(Mc):
                        for j in range(nb):
                            xre = xcr[m, j]
                            xim = xci[m, j]
                            nre = car[m, j] * xre - cai[m, j] * xim + cgr[m, j] * y[j] + cbrr[m, j] * r_k
                            nim = car[m, j] * xim + cai[m, j] * xre + cgi[m, j] * y[j] + cbri[m, j] * r_k
                            xcr[m, j] = nre
                            xci[m, j] = nim
                            u[j] += nre
                    if rs != 0.0 or has_noise or aw_mode != 0:
                        _mode_inputs(
                            xr, xcr, xci, u, y, ynew, r_k1 - r_k, rbs, cbsr, cbsi, ra, rg, rb1, cgr, cgi,
                            dy_eff, noise, k_c, kk, Mq, has_noise, aw_mode, aw_c, raw, xr_held, Mr, Mc, nb,
                        )  # fmt: skip
                    # -- nonlinearities in order (the open loop's input went through them before the step)
                    if n_in == 0:
                        for j in range(nb):
                            v[j] = u[j]
                        if has_sat:
                            for j in range(nb):
                                clip[j] = 0.0
                        for s in range(S):
                            if has_sat and codes[s] == NL_SATURATION:
                                for j in range(nb):
                                    v_in[j] = v[j]
                                _nl_stage(NL_SATURATION, prm_b, s, v, nls, nb)
                                for j in range(nb):
                                    if v[j] != v_in[j]:
                                        clip[j] = 1.0
                            else:
                                _nl_stage(codes[s], prm_b, s, v, nls, nb)
                    kidx += 1
                    slot = sk + 1 if sk + 1 < R else 0
                    jflag[slot] = held
                    # -- the step's end in four short passes over the block (the history's new sample and y;
                    # the costs; the peak; the effort), each on few arrays: LLVM vectorizes a pass only where
                    # it can check its arrays for overlap at run time, and one fused pass over all 15 of them
                    # ran scalar (half the PID case's time). The arithmetic per lane is the fused pass's.
                    _store_sample(ring, slot, v, y, ynew, nb)
                    if costs:  # (else the outcome is the record: no costs, no peak, no effort)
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
                # -- record (on the coarse grid; tested here, not by a call per step)
                if kidx % (Mq * rec_stride) == 0:
                    _record(rec_y, rec_u, rec_v, kidx, Mq * rec_stride, cand, y, u, v, nb, full)
                # -- divergence: freeze a candidate whose output left the limit (or is NaN)
                if (step & check_mask) == 0 or step == n_total:
                    if stopping and q >= q_free:  # early stop: freeze a candidate past its bound
                        for j in range(nb):
                            run = stop_w[0] * acc[0, j] + stop_w[1] * acc[1, j]
                            run += stop_w[2] * acc[2, j] + stop_w[3] * acc[3, j]
                            if alive[j] and run > stop_at[cand[j]]:
                                alive[j] = False
                                stopped[j] = True
                    for j in range(nb):
                        if alive[j] and not (abs(y[j]) < div_limit):
                            alive[j] = False
                        if not alive[j]:
                            if each_delay and mst[6] > 0:  # (before the first lane's history is zeroed)
                                _runs_to_copy(ring, R, kidx, Di_b, nb, ring2, mst)
                            _zero_lane(j, xp, xr, xcr, xci, ring, jring, R, y, u, v, hist, sampled, c_y0)
                    if stopping:  # a block whose candidates all stopped or diverged ends here; else the
                        n_live = 0  # live lanes move to the front once an eighth of them is frozen
                        for j in range(nb):
                            if alive[j]:
                                n_live += 1
                            elif not frozen[j]:
                                _write_lane(j, cand, acc, y, alive, stopped, out_acc, out_yfin, out_status)
                                frozen[j] = True
                        if n_live == 0:
                            done = True
                            break
                        if compacting and n_live <= nb - max(1, nb // 8):
                            nb = _compact(
                                alive, frozen, cand, nb, R,
                                (acc, xp, xr, xcr, xci, b1_prev_r, b1_prev_cr, b1_prev_ci, nls, hist, cwb),
                                (y, u, v, dy_eff, drb, dyb, ussb, u_last, clip), prm_b, ring, jring,
                            )  # fmt: skip
                            _gather_modes(real_l, cplx_l, lv, bi, cand, b0, nb, rl, cl)
            if done:
                break
            t_base += nsteps * h
            M_prev = Mq
            k_c += seg_n[q]
            r_end = r_k1
        for j in range(nb):
            if not frozen[j]:
                _write_lane(j, cand, acc, y, alive, stopped, out_acc, out_yfin, out_status)


def kernel_for_codes(codes: np.ndarray, kernel: Any = None) -> Any:
    """The kernel (:func:`_kernel`, or ``kernel``) for a nonlinearity chain: the cached kernel when every
    code is a builtin, else its variant (compiled once per registry state) whose ``nl_step_scalar`` and
    ``_nl_stage`` dispatch the registered plug-ins too. Unregistered codes raise ``ValueError`` here, before
    any kernel runs."""
    return kernel_for(
        _kernel if kernel is None else kernel,
        codes,
        lambda disp: {"_nl_stage": rebind_globals(_nl_stage, {"nl_step_scalar": disp})},
    )
