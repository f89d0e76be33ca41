"""The plant input's history ring of the simulation kernel (:func:`fopidlab.sim.kernel._kernel`): its
re-grid at a change of sub-step, the delayed reads of the dead time (shared, held, per candidate, and run
by run for lanes of equal dead time) and the stores of each step's sample; and where the plant's state and its
next-state scratch lie in memory (:func:`_state_pair`).

Split from :mod:`fopidlab.sim.kernel_steps` (the other per-step pieces) to keep each module readable; like
them, each works on one block of candidates with lanes innermost; the kernel's cache key digests this file.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import uint64

from fopidlab.sim.kernel_key import keyed
from fopidlab.sim.loop import _FASTMATH
from fopidlab.sim.slp import fma


@numba.njit(cache=True, fastmath=_FASTMATH)
@keyed
def _ring_sizes(dt, lv_M, Lp):
    """Rows of the plant-input history per level: it always holds the last L + 3 dt (``F_l``: what any level
    reads and any re-grid needs; L the longest dead time of ``Lp``), with room to spare for the samples
    written since (``R_l``); ``Rmax`` the rows allocated."""
    Lmax = 0.0
    for j in range(Lp.shape[0]):
        Lmax = max(Lmax, Lp[j])
    nlv = lv_M.shape[0]
    R_l = np.empty(nlv, dtype=np.int64)
    F_l = np.empty(nlv, dtype=np.int64)
    Rmax = 2
    for a in range(nlv):
        hl = dt / lv_M[a]
        F_l[a] = int(math.ceil((Lmax + 3.0 * dt) / hl)) + 2
        R_l[a] = int(math.ceil((Lmax + 5.0 * dt) / hl)) + 4
        Rmax = max(Rmax, R_l[a])
    return R_l, F_l, Rmax


#: 4 KiB in doubles: the period, in addresses, of the band step's slow placements (:func:`_state_pair`)
PAGE_DOUBLES = 512


@numba.njit(cache=True, fastmath=_FASTMATH)
@keyed
def _state_pair(n, nb):
    """The plant's states ``xp`` and the next states ``xtmp`` of a block, (n, nb) each, in one allocation,
    ``xtmp`` starting about (s + 4 KiB) / 2 after ``xp``'s end (s = a row, nb doubles; a whole number of
    cache lines, so within [s, 4 KiB) for the engine's blocks of up to 256 lanes).
    Why: a step reads xp's rows while it writes xtmp's, and (likely) the core holds a load back behind an
    earlier store whose address agrees with it modulo 4 KiB. With xtmp within a row past xp's end modulo
    4 KiB -- where two arrays allocated one after the other land -- the band step (a fractional plant's,
    30 states x 250 lanes) ran at 2.4-3.0x its time for blocks of 32-256 lanes, at every such gap
    (``python -m benchmarks.state_alias``, gaps in 128-byte steps; docs/performance.md, round 22)."""
    gap = (nb + PAGE_DOUBLES) // 16 * 8  # (a row of 4 KiB or more has no fast gap: any one is as good)
    size = n * nb
    buf = np.empty(2 * size + gap)
    return buf[:size].reshape((n, nb)), buf[size + gap : 2 * size + gap].reshape((n, nb))


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _read_held(ring, R, kidx, v, Di, Di_b, each_delay, w0, w1, nb):
    """A sampled controller's held input behind the dead time: v into the history's sample ``kidx``, then
    v[k - Di - 1] on the step's first part (``w0``) and v[k - Di] on the rest (``w1``: the split ZOH pair
    G0, G1 of delayed_input_weights); ``Di_b`` per candidate where ``each_delay``."""
    slot = kidx % R
    for j in range(nb):
        ring[slot, j] = v[j]
    if each_delay:
        for j in range(nb):
            ia = kidx - Di_b[j] - 1
            w0[j] = ring[ia % R, j] if ia >= 0 else 0.0
            w1[j] = ring[(ia + 1) % R, j] if ia >= -1 else 0.0
    else:
        ia = kidx - Di - 1
        ib = kidx - Di
        for j in range(nb):
            w0[j] = ring[ia % R, j] if ia >= 0 else 0.0
            w1[j] = ring[ib % R, j] if ib >= 0 else 0.0


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _regrid(ring, jring, jflag, R_old, M_old, ring2, jring2, jflag2, R_new, M_new, k_new, n_fill, nb):
    """Re-sample the plant-input history (samples, jumps and jump flags) from the grid of ``M_old`` sub-steps
    per dt onto that of ``M_new``, the ``n_fill`` samples before the current one (index ``k_new``) included.
    Coarser: the samples are picked. Finer: linear interpolation, exact for the FOH signal model, with the
    left limit at a jump. Before t = 0 the history is zero."""
    for ib in range(k_new - n_fill, k_new + 1):
        sb = ib % R_new
        jflag2[sb] = False
        if ib < 0:
            for j in range(nb):
                ring2[sb, j] = 0.0
            continue
        x = ib * M_old
        ia = x // M_new
        rem = x - ia * M_new
        sa = ia % R_old
        if rem == 0:
            for j in range(nb):
                ring2[sb, j] = ring[sa, j]
            if jflag[sa]:
                jflag2[sb] = True
                for j in range(nb):
                    jring2[sb, j] = jring[sa, j]
        else:
            fr = rem / M_new
            sa1 = (ia + 1) % R_old
            if jflag[sa1]:
                for j in range(nb):
                    ring2[sb, j] = (1.0 - fr) * ring[sa, j] + fr * (ring[sa1, j] - jring[sa1, j])
            else:
                for j in range(nb):
                    ring2[sb, j] = (1.0 - fr) * ring[sa, j] + fr * ring[sa1, j]


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _read_delayed(ring, jring, s0, s0m, s1, jump0, jump1, f, w0, w1, nb):
    """The shared dead time's plant inputs w0 = w(t_k - L), w1 = w(t_k+1 - L): the history's samples
    ``s0``, ``s0m`` (the one before), ``s1`` (after) interpolated at the fraction ``f``; at a jump (flagged
    sample: ``jump0`` at s0, only read when f > 0; ``jump1`` at s1) the left limit. The common step has no
    jump to read: a pass of its own. Its own function (compiled, vectorized, then inlined): written in the
    kernel, LLVM vectorized these passes with gathers (a fifth of the FOPID case). Each interpolation is one
    written FMA, fma(1 - f, a, f b) (:func:`~fopidlab.sim.slp.fma`), here and in the reads below: left to
    LLVM's contraction, a process that compiled the kernel and one that loaded numba's cached code rounded it
    differently (docs/performance.md, round 13). A dead time of whole steps (f = 0) reads the samples
    themselves: fma(1, a, 0 b) is a but for a = -0 or b not finite (round 14)."""
    if f == 0.0 and not jump1:  # (jump0 is only set for f > 0)
        for j in range(nb):
            w0[j] = ring[s0, j]
            w1[j] = ring[s1, j]
    elif f == 0.0:
        for j in range(nb):
            w0[j] = ring[s0, j]
            w1[j] = ring[s1, j] - jring[s1, j]
    elif not (jump0 or jump1):
        for j in range(nb):
            w0[j] = fma(1.0 - f, ring[s0, j], f * ring[s0m, j])
            w1[j] = fma(1.0 - f, ring[s1, j], f * ring[s0, j])
    else:
        for j in range(nb):
            a0 = ring[s0, j]
            if jump0:
                a0 = a0 - jring[s0, j]
            a1 = ring[s1, j]
            if jump1:
                a1 = a1 - jring[s1, j]
            w0[j] = fma(1.0 - f, a0, f * ring[s0m, j])
            w1[j] = fma(1.0 - f, a1, f * ring[s0, j])


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _read_delayed_hold(ring, jring, s0, s0m, sk, jump0, f, w0, w1, nb):
    """:func:`_read_delayed` for a dead time under one step: w1 holds the latest sample ``sk``
    (first-order accurate)."""
    if f == 0.0:
        for j in range(nb):
            w0[j] = ring[s0, j]
            w1[j] = ring[sk, j]
    elif not jump0:
        for j in range(nb):
            w0[j] = fma(1.0 - f, ring[s0, j], f * ring[s0m, j])
            w1[j] = ring[sk, j]
    else:
        for j in range(nb):
            a0 = ring[s0, j] - jring[s0, j]
            w0[j] = fma(1.0 - f, a0, f * ring[s0m, j])
            w1[j] = ring[sk, j]


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _store_sample(ring, slot, v, y, ynew, nb):
    """The step's end: v into the history's new sample ``slot``, y <- ynew (own function, as
    :func:`_read_delayed`)."""
    for j in range(nb):
        ring[slot, j] = v[j]
        y[j] = ynew[j]


#: the run-by-run read of per-candidate dead times (:func:`_read_delayed_each`) is taken where the block's
#: lanes form runs of equal dead time at least this long on average (fewer: the skewed copy)
RUN_MIN = 8


@numba.njit(cache=True, _nrt=False)
@keyed
def _delay_bounds(Di_b, f_b, nb, R, runs, mst):
    """The block's bounds of Di (``mst[3]``, ``mst[4]``), whether every fraction is 0 (``mst[5]``) and its
    runs of lanes of equal Di (``runs``, their count ``mst[6]``: 0 where the run-by-run read is not taken);
    once per segment (``mst[2]`` 0: unknown)."""
    dmin = R
    dmax = 0
    fmax = 0.0
    nr = 0
    for j in range(nb):
        dmin = min(dmin, Di_b[j])
        dmax = max(dmax, Di_b[j])
        fmax = max(fmax, f_b[j])
        if j == 0 or Di_b[j] != Di_b[j - 1]:
            runs[0, nr] = j
            runs[2, nr] = Di_b[j]
            if nr > 0:
                runs[1, nr - 1] = j
            nr += 1
    if nr > 0:
        runs[1, nr - 1] = nb
    mst[2] = 1
    mst[3] = dmin
    mst[4] = dmax
    mst[5] = 1 if fmax == 0.0 else 0
    mst[6] = nr if fmax == 0.0 and nr * RUN_MIN <= nb and mst[7] == 0 else 0


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _read_runs(ring, jring, jflag, R, kidx, runs, ahead, w0, w1, mst):
    """:func:`_read_delayed_each` for lanes in runs of equal whole-step dead times (the engine orders a
    block's candidates by dead time, :func:`fopidlab.sim.engine._delay_order`; ``runs``, ``mst[6]`` of
    :func:`_delay_bounds`): run q is the lanes ``runs[0, q]`` .. ``runs[1, q] - 1``, all ``runs[2, q]``
    steps behind, so each run reads three rows of the history with plain vector loads, as the shared dead
    time's read (:func:`_read_delayed`), its jump flags tested once per run, and no skewed copy is kept
    (the runs in order of their lanes: each may run past its end into the next one's lanes).
    Every fraction is 0: w is the sample itself, as in the lane-by-lane loop. Unsigned lane indices (see
    :func:`_plant_step_c`). Called by the kernel directly (a call increfs and decrefs each array argument:
    ~10 ns each)."""
    sk = kidx % R
    # (the copy's bookkeeping as the copy's path keeps it, nothing copied: :func:`_runs_to_copy`)
    if mst[3] >= 2 and mst[4] + 2 <= R:
        plain = True
        for off in range(mst[3] - 1, mst[4] + 2):
            a = sk - off
            if a < 0:
                a += R
            if jflag[a]:
                plain = False
                break
        if plain:
            mst[0] = 1
            mst[1] = kidx - 1
    unb = uint64(runs[1, mst[6] - 1])
    for q in range(mst[6]):
        t0 = uint64(runs[0, q])
        # on past the run's end to a multiple of 32 lanes (clipped at the block's): the vectorized loop then
        # has no scalar remainder, and the lanes past the end are rewritten by the runs after this one
        e = t0 + ((uint64(runs[1, q] - runs[0, q]) + uint64(31)) & ~uint64(31))
        m = (e if e < unb else unb) - t0
        d = runs[2, q]
        s0 = sk - d
        if s0 < 0:
            s0 += R
        u0 = uint64(s0)
        if d >= 1 or ahead:
            s1 = uint64(s0 + 1 if s0 + 1 < R else 0)
            if jflag[s1]:
                for jj in range(m):
                    j = t0 + jj
                    a0 = ring[u0, j]
                    w0[j] = a0
                    w1[j] = ring[s1, j] - jring[s1, j]
            else:
                for jj in range(m):
                    j = t0 + jj
                    a0 = ring[u0, j]
                    w0[j] = a0
                    w1[j] = ring[s1, j]
        else:  # dead time shorter than one step: hold the latest sample (first-order)
            uk = uint64(sk)
            for jj in range(m):
                j = t0 + jj
                w0[j] = ring[u0, j]
                w1[j] = ring[uk, j]


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _read_delayed_each(ring, jring, jflag, R, kidx, Di_b, f_b, w0, w1, nb, ahead, mring, mst, runs):
    """The delayed plant inputs w0 = w(t_k - L_j), w1 = w(t_k+1 - L_j) for candidates with their own dead
    times (the shared-delay read of :func:`_kernel`, candidate by candidate; left limit before a jump).
    ``ahead``: the sample at t_k+1 is in the history already (the open loop). The slots are offsets from the
    current one (no integer division per candidate: 0 <= Di < R). A step whose lanes read no flagged sample
    (the slots sk - Dmax - 1 .. sk - Dmin + 1), only final ones (Dmin >= 2), at whole steps (no fraction)
    reads the skewed copy ``mring``: the same values, the same arithmetic. The copy holds sample i of lane j
    in row (i + Di_j) mod R, so the samples a step reads lie in rows k - 1 .. k + 1 of every lane: three rows
    shared by all lanes, read with plain vectorized loads, and one scattered store per lane and sample
    instead of three gathered loads per lane and step. ``mst``: the copy's state (valid flag, the last sample
    copied) and the block's Di bounds (reset, ``mst[0] = mst[2] = 0``, where Di may change).

    Lanes in runs of equal whole-step dead times: :func:`_read_runs` (``runs`` (3, block) the runs,
    ``mst[6]`` their count, 0: not taken; ``mst[7]`` 1 once the block has left them, :func:`_runs_to_copy`,
    0 at a block's start)."""
    sk = kidx % R
    if mst[2] == 0:
        _delay_bounds(Di_b, f_b, nb, R, runs, mst)
    if mst[6] > 0:
        _read_runs(ring, jring, jflag, R, kidx, runs, ahead, w0, w1, mst)
        return
    dmin = mst[3]
    dmax = mst[4]
    # (whole-step dead times only: the path this copy serves, measured and checked for them)
    plain = dmin >= 2 and dmax + 2 <= R and mst[5] == 1
    if plain:
        for off in range(dmin - 1, dmax + 2):
            a = sk - off
            if a < 0:
                a += R
            if jflag[a]:
                plain = False
                break
    if plain:  # the copy's sync, then its read, written out here: two calls fewer a step (numba inlines
        # neither, and a call passes every array argument as its fields)
        lo = mst[1] + 1
        if mst[0] == 0 or lo < kidx - R + 1:
            lo = kidx - R + 1
        for i in range(lo, kidx):
            si = i % R
            for j in range(nb):
                r = si + Di_b[j]
                r -= R * (r >= R)
                mring[r, j] = ring[si, j]
        mst[0] = 1
        mst[1] = kidx - 1
        rm = sk - 1 if sk > 0 else R - 1
        r1 = sk + 1 if sk + 1 < R else 0
        for j in range(nb):
            fj = f_b[j]
            a0 = mring[sk, j]
            w0[j] = a0 if fj == 0.0 else fma(1.0 - fj, a0, fj * mring[rm, j])
            w1[j] = mring[r1, j] if fj == 0.0 else fma(1.0 - fj, mring[r1, j], fj * a0)
        return
    for j in range(nb):
        Dj = Di_b[j]
        fj = f_b[j]
        s0 = sk - Dj
        if s0 < 0:
            s0 += R
        sm = s0 - 1 if s0 > 0 else R - 1
        a0 = ring[s0, j]
        if fj > 0.0 and jflag[s0]:
            a0 -= jring[s0, j]
        w0[j] = a0 if fj == 0.0 else fma(1.0 - fj, a0, fj * ring[sm, j])
        if Dj >= 1 or ahead:
            s1 = s0 + 1 if s0 + 1 < R else 0
            a1 = ring[s1, j]
            if jflag[s1]:
                a1 -= jring[s1, j]
            w1[j] = a1 if fj == 0.0 else fma(1.0 - fj, a1, fj * ring[s0, j])
        else:  # dead time shorter than one step: hold the latest sample (first-order)
            w1[j] = ring[sk, j]


@numba.njit(cache=True, _nrt=False)
@keyed
def _runs_to_copy(ring, R, kidx, Di_b, nb, mring, mst):
    """Leave the run-by-run read (:func:`_read_delayed_each`) for the rest of the block, the skewed copy
    as the copy's path would hold it now. Called where a lane's history is about to be zeroed (it diverged or
    stopped): the copy's path reads a zeroed lane's older samples from the copy, which is not zeroed, and a
    frozen lane's results are what it computes from them, so the block goes on with that path and its
    copy. The copy holds the samples synced up to ``mst[1]`` (none if ``mst[0]`` is 0); those a later read
    can reach (from kidx - R + 1 on) are still in the history, unchanged."""
    if mst[0] == 1:
        for i in range(max(mst[1] - R + 1, kidx - R + 1), mst[1] + 1):
            si = i % R
            for j in range(nb):
                r = si + Di_b[j]
                r -= R * (r >= R)
                mring[r, j] = ring[si, j]
    mst[6] = 0
    mst[7] = 1


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _store_input(ring, jring, jflag, R, k, v, held, nb):
    """Sample ``k`` of the plant-input history: ``v``; ``held`` (a zero-order hold) makes it a jump from the
    sample before (the left limit, the value held up to it)."""
    slot = k % R
    if held:
        prev = (k - 1) % R
        for j in range(nb):
            jring[slot, j] = v[j] - ring[prev, j]
    for j in range(nb):
        ring[slot, j] = v[j]
    jflag[slot] = held
