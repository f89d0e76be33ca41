"""The kernel's lane tiles (the plain continuous step of :func:`fopidlab.sim.kernel._kernel`, a tile of lanes
at a time with the steps inner, each lane's state in vector registers): where the kernel takes them
(:func:`tile_run`, its one call), what every lane of a tile shares (:func:`_tile_shared`) and the scratch.
The tiles' step itself is generated: :mod:`fopidlab.sim.kernel_tile_steps` (tools/gen_kernel_tile.py;
docs/performance.md, round 12).
"""

from __future__ import annotations

import numba
import numpy as np

from fopidlab.sim.kernel_chunk import _chunk_clocks
from fopidlab.sim.kernel_key import keyed
from fopidlab.sim.kernel_ring import _delay_bounds
from fopidlab.sim.kernel_tile_steps import TILE_W, TL_FIXED, _tile_steps
from fopidlab.sim.loop import _FASTMATH

#: the longest call (steps): the plain step checks divergence every 128 steps, which a call never crosses
TILE_MAX = 128


#: doubles per cache line (64 bytes): the tile's 8 lanes of one value are one AVX-512 vector, one line
LINE = 8


@numba.njit(cache=True)
@keyed
def aligned1(n):
    """``np.empty(n)`` starting on a cache line. An allocation is aligned to less, so a call's scratch
    started on a line or not by chance, and where it did not, every 8-lane load of it spanned two lines:
    the bench's FOPID call took 160-221 ms against 158-167 ms aligned, in six pinned pairs
    (docs/performance.md, round 17)."""
    raw = np.empty(n + LINE)
    off = (-(raw.ctypes.data // 8)) % LINE
    return raw[off : off + n]


@numba.njit(cache=True)
@keyed
def tile_scratch(Mr, Mc, R):
    """The scratch of :func:`_tile_shared` and :func:`_tile_steps` (once per kernel call; ``Mr`` real and
    ``Mc`` complex modes; ``tl`` ends with a tile's y and u of each step, read by the costs' pass)."""
    ti = np.empty((5, TILE_MAX), dtype=np.uint64)
    tl = aligned1(TL_FIXED + 4 * TILE_W * Mr + 8 * TILE_W * Mc + 2 * TILE_W * TILE_MAX)
    return ti, np.empty((4, TILE_MAX)), tl, np.empty(R, dtype=np.bool_)


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _tile_shared(nc, kk0, kidx, Di, R, jflag, jf, held, t_base, h, t_c0, dt, per, n_rec, ti, tf):
    """What every lane of the ``nc`` steps shares, step by step in the plain step's order: the
    history's slots of samples k - Di, k - Di + 1 and k + 1 and the jump flag of k - Di + 1 read before
    the step writes its own (``ti`` rows 0-3; a dead time of whole steps reads no left limit at k - Di),
    the record row + 1 after the step (row 4, 0: none), and the steps' weights and clocks (``tf``:
    :func:`~fopidlab.sim.kernel_chunk._chunk_clocks`).
    The jump flags evolve in ``jf`` from ``jflag`` as the steps write them (each run of lanes of its
    own dead time reads them as they stood: :func:`tile_run` writes ``jf`` back after the runs)."""
    for a in range(R):
        jf[a] = jflag[a]
    sk = kidx % R
    s0 = sk - Di if sk >= Di else sk - Di + R
    _chunk_clocks(kk0, nc, t_base, h, dt, t_c0, tf)
    for c in range(nc):
        s1 = s0 + 1 if s0 + 1 < R else 0
        slot = sk + 1 if sk + 1 < R else 0
        ti[0, c] = s0
        ti[1, c] = s1
        ti[2, c] = slot
        ti[3, c] = 1 if jf[s1] else 0
        jf[slot] = held
        k1 = kidx + c + 1
        ti[4, c] = k1 // per + 1 if k1 % per == 0 and k1 // per < n_rec else 0
        sk = slot
        s0 = s1


@numba.njit(cache=True, _nrt=False)
@keyed
def tile_run(
    kk, nsteps, step, check_mask, n_total, kidx, Di, f, R, jflag, held, t_base, h, t_c0, dt, per, each_delay,
    runs, mst, Di_b, f_b, ti, tf, tl, jf, ring, jring, Phi, G0, G1, Cp, Dp, xp, xr, rl, Mr, xcr, xci, cl, Mc,
    y, u, v, u_last, clip, acc, nls, prm, drb, dy_eff, ussb, r, rec_y, rec_u, rec_v, cand, full, nb, b0,
    each_c,
):  # fmt: skip
    """The kernel's plain steps from sub-step ``kk`` on, tiled, up to the next step that checks divergence
    or ends the segment or the horizon: their count (0: none taken -- no step left before it, or a dead
    time under one step or between samples). A shared dead time is one run of lanes; dead times per
    candidate (whole steps, the block's lanes in runs of equal ones, :func:`~fopidlab.sim.kernel_ring.
    _delay_bounds`) are a run each."""
    nc = min(nsteps - kk - 1, n_total - step - 1, check_mask - (step & check_mask))
    if each_delay:
        if mst[2] == 0:
            _delay_bounds(Di_b, f_b, nb, R, runs, mst)
        if mst[6] == 0 or mst[3] < 1:
            return 0
    elif Di < 1 or f != 0.0:
        return 0
    if nc < 1:
        return 0
    for q in range(mst[6] if each_delay else 1):
        d, lo, hi = (runs[2, q], runs[0, q], runs[1, q]) if each_delay else (Di, 0, nb)
        _tile_shared(nc, kk, kidx, d, R, jflag, jf, held, t_base, h, t_c0, dt, per, rec_y.shape[0], ti, tf)
        _tile_steps(
            nc, ti, tf, tl, ring, jring, Phi, G0, G1, Cp, Dp, xp, xr, rl, Mr, xcr, xci, cl, Mc, y, u, v,
            u_last, clip, acc, nls, prm, drb, dy_eff, ussb, r, rec_y, rec_u, rec_v, cand, full, nb, lo, hi,
            b0, each_c,
        )  # fmt: skip
    for a in range(R):
        jflag[a] = jf[a]
    return nc
