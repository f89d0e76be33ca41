"""The small compiled pieces of the simulation kernel (:func:`fopidlab.sim.kernel._kernel`): the
nonlinearity stage, the exact plant steps (shared, per-candidate, shared A/B), the input history's ring
buffer (re-grid, delayed reads, stores), the controller modes' extra inputs and the sampled controller's
update, output and costs.

Each works on one block of candidates with lanes innermost (contiguous, vectorizable). They are module
globals of the kernel's module by import: :func:`fopidlab.sim.kernel.kernel_for_codes` re-binds
``_nl_stage`` in the kernel's globals for plug-in nonlinearities.
"""

from __future__ import annotations

import math

import llvmlite.binding as llvm
import numba
from numba import uint64

from fopidlab.models.nonlinearities import (
    NL_BACKLASH,
    NL_DEAD_ZONE,
    NL_QUANTIZER,
    NL_RELAY,
    NL_SATURATION,
    NL_STRIBECK,
    nl_step_scalar,
)
from fopidlab.sim.kernel_key import keyed
from fopidlab.sim.loop import _FASTMATH

#: LLVM's loop vectorizer proves lanes independent by runtime alias checks between the arrays a loop touches,
#: and gives up beyond 8 pointer pairs ("too many memory checks needed"): every fused pass over the block
#: (the step's costs and effort: 11 accumulator rows, the ring, y, u_last ... ) then ran scalar. The checks
#: run once per loop entry (per step, not per lane), so a higher bound costs a few compares per block-step.
#: Process-wide options, set before the first compilation of the kernel (they change no arithmetic: a
#: vectorized lane computes what the scalar loop computes, in the same order).
VECTORIZER_OPTIONS = ("-runtime-memory-check-threshold=1024", "-vectorize-memory-check-threshold=1024")
for _opt in VECTORIZER_OPTIONS:
    llvm.set_option("", _opt)

# --------------------------------------------------------------------------------------------------------
# The kernels
# --------------------------------------------------------------------------------------------------------


@numba.njit(cache=True, fastmath=False, _nrt=False)
@keyed
def _round(x, scale):
    """Round half away from zero at 1/scale (scale <= 0: no rounding), as C's round(x * s) / s."""
    if scale <= 0.0:
        return x
    a = math.floor(abs(x) * scale + 0.5) / scale
    return a if x >= 0.0 else -a


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _nl_stage(code, prm, s, v, state, nb):
    """Apply stage ``s`` of the chain (parameters ``prm[s]``, shape (N_PARAMS, nb), memory ``state[s]``) to a
    block in place (the stage by index, not as a view: a view costs two reference-count calls per step).
    The dispatch on a builtin ``code`` is hoisted out of the loop and each loop calls the single operator
    definition with a literal code, so every loop is branch-free and vectorizes; any other code goes
    through the per-sample dispatch (NaN for an unknown code, the plug-in's operator in
    :func:`kernel_for_codes`'s variant)."""
    if code == NL_BACKLASH:
        for j in range(nb):
            v[j], state[s, j] = nl_step_scalar(
                NL_BACKLASH, prm[s, 0, j], prm[s, 1, j], prm[s, 2, j], prm[s, 3, j], v[j], state[s, j]
            )
    elif code == NL_SATURATION:
        for j in range(nb):
            v[j], state[s, j] = nl_step_scalar(
                NL_SATURATION, prm[s, 0, j], prm[s, 1, j], prm[s, 2, j], prm[s, 3, j], v[j], state[s, j]
            )
    elif code == NL_DEAD_ZONE:
        for j in range(nb):
            v[j], state[s, j] = nl_step_scalar(
                NL_DEAD_ZONE, prm[s, 0, j], prm[s, 1, j], prm[s, 2, j], prm[s, 3, j], v[j], state[s, j]
            )
    elif code == NL_RELAY:
        for j in range(nb):
            v[j], state[s, j] = nl_step_scalar(
                NL_RELAY, prm[s, 0, j], prm[s, 1, j], prm[s, 2, j], prm[s, 3, j], v[j], state[s, j]
            )
    elif code == NL_QUANTIZER:
        for j in range(nb):
            v[j], state[s, j] = nl_step_scalar(
                NL_QUANTIZER, prm[s, 0, j], prm[s, 1, j], prm[s, 2, j], prm[s, 3, j], v[j], state[s, j]
            )
    elif code == NL_STRIBECK:
        for j in range(nb):
            v[j], state[s, j] = nl_step_scalar(
                NL_STRIBECK, prm[s, 0, j], prm[s, 1, j], prm[s, 2, j], prm[s, 3, j], v[j], state[s, j]
            )
    else:
        for j in range(nb):
            v[j], state[s, j] = nl_step_scalar(
                code, prm[s, 0, j], prm[s, 1, j], prm[s, 2, j], prm[s, 3, j], v[j], state[s, j]
            )


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _plant_step1(Phi, G0, G1, Cp, Dp, xp, w0, w1, ynew, nb):
    """:func:`plant_step` of a first-order plant."""
    p00, a0, b0, c0 = Phi[0, 0], G0[0], G1[0], Cp[0]
    for j in range(nb):
        wa = w0[j]
        wb = w1[j]
        x0 = xp[0, j]
        t0 = a0 * wa + b0 * wb
        t0 += p00 * x0
        xp[0, j] = t0
        yy = Dp * wb  # (0: FMA contraction may fold either product of D w1 + c0 t0, both give c0 t0)
        yy += c0 * t0
        ynew[j] = yy


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _plant_step2(Phi, G0, G1, Cp, Dp, xp, w0, w1, ynew, nb):
    """:func:`plant_step` of a second-order plant."""
    p00, p01, p10, p11 = Phi[0, 0], Phi[0, 1], Phi[1, 0], Phi[1, 1]
    a0, a1, b0, b1, c0, c1 = G0[0], G0[1], G1[0], G1[1], Cp[0], Cp[1]
    for j in range(nb):
        wa = w0[j]
        wb = w1[j]
        x0 = xp[0, j]
        x1 = xp[1, j]
        t0 = a0 * wa + b0 * wb
        t0 += p00 * x0
        t0 += p01 * x1
        t1 = a1 * wa + b1 * wb
        t1 += p10 * x0
        t1 += p11 * x1
        xp[0, j] = t0
        xp[1, j] = t1
        yy = Dp * wb  # (0: FMA contraction may fold either product of D w1 + c0 t0, both give c0 t0)
        yy += c0 * t0
        yy += c1 * t1
        ynew[j] = yy


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _plant_step3(Phi, G0, G1, Cp, Dp, xp, w0, w1, ynew, nb):
    """:func:`plant_step` of a third-order plant (the DC servo, eq. 21)."""
    p00, p01, p02 = Phi[0, 0], Phi[0, 1], Phi[0, 2]
    p10, p11, p12 = Phi[1, 0], Phi[1, 1], Phi[1, 2]
    p20, p21, p22 = Phi[2, 0], Phi[2, 1], Phi[2, 2]
    a0, a1, a2 = G0[0], G0[1], G0[2]
    b0, b1, b2 = G1[0], G1[1], G1[2]
    c0, c1, c2 = Cp[0], Cp[1], Cp[2]
    for j in range(nb):
        wa = w0[j]
        wb = w1[j]
        x0 = xp[0, j]
        x1 = xp[1, j]
        x2 = xp[2, j]
        t0 = a0 * wa + b0 * wb
        t0 += p00 * x0
        t0 += p01 * x1
        t0 += p02 * x2
        t1 = a1 * wa + b1 * wb
        t1 += p10 * x0
        t1 += p11 * x1
        t1 += p12 * x2
        t2 = a2 * wa + b2 * wb
        t2 += p20 * x0
        t2 += p21 * x1
        t2 += p22 * x2
        xp[0, j] = t0
        xp[1, j] = t1
        xp[2, j] = t2
        yy = Dp * wb  # (0: FMA contraction may fold either product of D w1 + c0 t0, both give c0 t0)
        yy += c0 * t0
        yy += c1 * t1
        yy += c2 * t2
        ynew[j] = yy


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def plant_step(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb):
    """One exact plant step for a block of candidates sharing the plant: ``x <- Phi x + G0 w0 + G1 w1``,
    ``ynew = C x + D w1`` (w0, w1 the plant input at the step's start and end for the FOH; the two held
    values of a split ZOH step). ``Phi`` (n, n), ``G0``, ``G1``, ``Cp`` (n,), ``Dp`` a float."""
    # strictly proper plants of order 1-3 (first- and second-order lags, the DC servo) in one pass over the
    # block, the generic loop nest (n + n^2 + 1 + n passes) otherwise: the same arithmetic in the same order,
    # so the same bits (a biproper plant's D w1 takes the nest: in the fused pass FMA contraction would fold
    # it differently, and reading it back from memory there costs the pass its speed)
    if Dp == 0.0 and 1 <= n <= 3:
        if n == 3:
            _plant_step3(Phi, G0, G1, Cp, Dp, xp, w0, w1, ynew, nb)
        elif n == 2:
            _plant_step2(Phi, G0, G1, Cp, Dp, xp, w0, w1, ynew, nb)
        else:
            _plant_step1(Phi, G0, G1, Cp, Dp, xp, w0, w1, ynew, nb)
        return
    for i in range(n):
        g0i = G0[i]
        g1i = G1[i]
        for j in range(nb):
            xtmp[i, j] = g0i * w0[j] + g1i * w1[j]
        for l in range(n):
            pil = Phi[i, l]
            for j in range(nb):
                xtmp[i, j] += pil * xp[l, j]
    _output_shared(Cp, Dp, xp, xtmp, w1, ynew, n, nb)


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _output_shared(Cp, Dp, xp, xtmp, w1, ynew, n, nb):
    """The nest's end for a shared plant (``Cp`` (n,), ``Dp`` a float): ``xp <- xtmp``, ``ynew = D w1 +
    sum C x`` in the states' order (:func:`plant_step`, :func:`_plant_step_band`)."""
    for j in range(nb):
        ynew[j] = Dp * w1[j]
    for i in range(n):
        ci = Cp[i]
        for j in range(nb):
            xp[i, j] = xtmp[i, j]
            ynew[j] += ci * xtmp[i, j]


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def plant_step_each(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb):
    """:func:`plant_step` for candidates with their own plants: the matrices carry the block's candidates on
    their last axis (``Phi`` (n, n, nb), ``G0``, ``G1``, ``Cp`` (n, nb), ``Dp`` (nb,))."""
    for i in range(n):
        for j in range(nb):
            xtmp[i, j] = G0[i, j] * w0[j] + G1[i, j] * w1[j]
        for l in range(n):
            for j in range(nb):
                xtmp[i, j] += Phi[i, l, j] * xp[l, j]
    for j in range(nb):
        ynew[j] = Dp[j] * w1[j]
    for i in range(n):
        for j in range(nb):
            xp[i, j] = xtmp[i, j]
            ynew[j] += Cp[i, j] * xtmp[i, j]


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _plant_each1(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0):
    """:func:`plant_step_each` of first-order strictly proper plants in one pass (the nest's arithmetic).
    Unsigned lane indices: see :func:`_plant_step_c`."""
    ub0 = uint64(b0)
    for j in range(uint64(nb)):
        c = ub0 + j
        wa = w0[j]
        wb = w1[j]
        t0 = G0[0, c] * wa + G1[0, c] * wb
        t0 += Phi[0, 0, c] * xp[0, j]
        xp[0, j] = t0
        yy = 0.0 * wb
        yy += Cp[0, c] * t0
        ynew[j] = yy


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _plant_each2(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0):
    """:func:`plant_step_each` of second-order strictly proper plants in one pass (the nest's arithmetic).
    Unsigned lane indices: see :func:`_plant_step_c`."""
    ub0 = uint64(b0)
    for j in range(uint64(nb)):
        c = ub0 + j
        wa = w0[j]
        wb = w1[j]
        x0 = xp[0, j]
        x1 = xp[1, j]
        t0 = G0[0, c] * wa + G1[0, c] * wb
        t0 += Phi[0, 0, c] * x0
        t0 += Phi[0, 1, c] * x1
        t1 = G0[1, c] * wa + G1[1, c] * wb
        t1 += Phi[1, 0, c] * x0
        t1 += Phi[1, 1, c] * x1
        xp[0, j] = t0
        xp[1, j] = t1
        yy = 0.0 * wb
        yy += Cp[0, c] * t0
        yy += Cp[1, c] * t1
        ynew[j] = yy


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _plant_each3(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0):
    """:func:`plant_step_each` of third-order strictly proper plants in one pass (the nest's arithmetic).
    Unsigned lane indices: see :func:`_plant_step_c`."""
    ub0 = uint64(b0)
    for j in range(uint64(nb)):
        c = ub0 + j
        wa = w0[j]
        wb = w1[j]
        x0 = xp[0, j]
        x1 = xp[1, j]
        x2 = xp[2, j]
        t0 = G0[0, c] * wa + G1[0, c] * wb
        t0 += Phi[0, 0, c] * x0
        t0 += Phi[0, 1, c] * x1
        t0 += Phi[0, 2, c] * x2
        t1 = G0[1, c] * wa + G1[1, c] * wb
        t1 += Phi[1, 0, c] * x0
        t1 += Phi[1, 1, c] * x1
        t1 += Phi[1, 2, c] * x2
        t2 = G0[2, c] * wa + G1[2, c] * wb
        t2 += Phi[2, 0, c] * x0
        t2 += Phi[2, 1, c] * x1
        t2 += Phi[2, 2, c] * x2
        xp[0, j] = t0
        xp[1, j] = t1
        xp[2, j] = t2
        yy = 0.0 * wb
        yy += Cp[0, c] * t0
        yy += Cp[1, c] * t1
        yy += Cp[2, c] * t2
        ynew[j] = yy


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _plant_c3(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0):
    """:func:`_plant_step_c`'s fused pass (third order, D = 0) with :func:`_plant_step3`'s arguments, for the
    kernel to call directly (a call increfs and decrefs each array argument: two arrays fewer)."""
    p00, p01, p02 = Phi[0, 0], Phi[0, 1], Phi[0, 2]
    p10, p11, p12 = Phi[1, 0], Phi[1, 1], Phi[1, 2]
    p20, p21, p22 = Phi[2, 0], Phi[2, 1], Phi[2, 2]
    a0, a1, a2 = G0[0], G0[1], G0[2]
    g0, g1, g2 = G1[0], G1[1], G1[2]
    ub0 = uint64(b0)
    for j in range(uint64(nb)):
        c = ub0 + j
        wa = w0[j]
        wb = w1[j]
        x0 = xp[0, j]
        x1 = xp[1, j]
        x2 = xp[2, j]
        t0 = a0 * wa + g0 * wb
        t0 += p00 * x0
        t0 += p01 * x1
        t0 += p02 * x2
        t1 = a1 * wa + g1 * wb
        t1 += p10 * x0
        t1 += p11 * x1
        t1 += p12 * x2
        t2 = a2 * wa + g2 * wb
        t2 += p20 * x0
        t2 += p21 * x1
        t2 += p22 * x2
        xp[0, j] = t0
        xp[1, j] = t1
        xp[2, j] = t2
        yy = 0.0 * wb
        yy += Cp[0, c] * t0
        yy += Cp[1, c] * t1
        yy += Cp[2, c] * t2
        ynew[j] = yy


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _plant_step_c(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, fused):
    """:func:`plant_step` for plants that share Phi, G0, G1 (the same A and B: plants that differ in their
    gain or zeros) with C and D per candidate (``Cp`` (n, P), ``Dp`` (P,), the block at ``b0``): the
    per-candidate nest's arithmetic in its order, so its bits, with the shared coefficients in registers.
    ``fused``: third order and D = 0, one pass.

    The lanes are indexed with unsigned integers: numba wraps a negative signed index (``c = b0 + j`` may
    be negative as far as LLVM knows), and that select per lane turned the loads of the per-candidate C into
    gathers (the pass 2.5x as long as the shared plant's); unsigned, they are plain vector loads. The same
    arithmetic in the same order (the same bits)."""
    if fused and n == 3:  # (the kernel calls the fused pass directly; here for the other callers)
        _plant_c3(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0)
        return
    for i in range(n):
        g0i = G0[i]
        g1i = G1[i]
        for j in range(nb):
            xtmp[i, j] = g0i * w0[j] + g1i * w1[j]
        for l in range(n):
            pil = Phi[i, l]
            for j in range(nb):
                xtmp[i, j] += pil * xp[l, j]
    _output_each_c(Cp, Dp, xp, xtmp, w1, ynew, n, nb, b0)


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _output_each_c(Cp, Dp, xp, xtmp, w1, ynew, n, nb, b0):
    """The nest's end with C and D per candidate (the block at ``b0``): ``xp <- xtmp``, ``ynew = D w1 +
    sum C x`` in the states' order (:func:`_plant_step_c`, :func:`_plant_step_band`)."""
    ub0 = uint64(b0)
    for j in range(uint64(nb)):
        ynew[j] = Dp[ub0 + j] * w1[j]
    for i in range(n):
        for j in range(uint64(nb)):
            xp[i, j] = xtmp[i, j]
            ynew[j] += Cp[i, ub0 + j] * xtmp[i, j]


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _tridiagonal(Phi_l):
    """Whether every level's Phi (levels, n, n, P) is zero off its three central diagonals: a fractional
    plant's modal realization (its real poles on the diagonal, a complex pair a 2 x 2 block), where
    :func:`_plant_step_band` does the dense nest's work of ~3n products instead of n^2."""
    L, n, _, P = Phi_l.shape
    for lv in range(L):
        for i in range(n):
            for l in range(n):
                if l + 1 < i or l > i + 1:
                    for c in range(P):
                        if Phi_l[lv, i, l, c] != 0.0:
                            return False
    return True


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _plant_step_band(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, each, each_c):
    """The plant step of a tridiagonal Phi (:func:`_tridiagonal`; ``Phi`` (n, n, P or 1), ``G0``, ``G1``
    (n, P or 1), ``Cp`` (n, P or 1), ``Dp`` (P or 1), the block at ``b0``; n >= 2): :func:`plant_step`'s,
    :func:`_plant_step_c`'s or :func:`plant_step_each`'s nest (``each``: the plant per candidate,
    ``each_c``: C and D per candidate), its operations in its order, less the products by Phi's exact zeros
    off the band. Those add +-0 to a finite sum, so the values are the nest's (the kernel's ``nsz`` leaves
    the sign of a zero unspecified in both); only a state already infinite, which the divergence check
    ends, would have spread a NaN through them. A shared plant's new states take one pass over the block
    each (the nest's n + 1), the output and the copy a second."""
    if each:
        _band_each(Phi, G0, G1, xp, xtmp, w0, w1, n, nb, b0)
        _output_each_c(Cp, Dp, xp, xtmp, w1, ynew, n, nb, b0)
        return
    for i in range(n):
        g0i = G0[i, 0]
        g1i = G1[i, 0]
        pm = Phi[i, i - 1, 0] if i > 0 else 0.0
        pd = Phi[i, i, 0]
        pu = Phi[i, i + 1, 0] if i + 1 < n else 0.0
        if i == 0:
            for j in range(nb):
                t = g0i * w0[j] + g1i * w1[j]
                t += pd * xp[i, j]
                t += pu * xp[i + 1, j]
                xtmp[i, j] = t
        elif i + 1 < n:
            for j in range(nb):
                t = g0i * w0[j] + g1i * w1[j]
                t += pm * xp[i - 1, j]
                t += pd * xp[i, j]
                t += pu * xp[i + 1, j]
                xtmp[i, j] = t
        else:
            for j in range(nb):
                t = g0i * w0[j] + g1i * w1[j]
                t += pm * xp[i - 1, j]
                t += pd * xp[i, j]
                xtmp[i, j] = t
    if each_c:
        _output_each_c(Cp, Dp, xp, xtmp, w1, ynew, n, nb, b0)
    else:
        _output_shared(Cp[:, 0], Dp[0], xp, xtmp, w1, ynew, n, nb)


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _band_each(Phi, G0, G1, xp, xtmp, w0, w1, n, nb, b0):
    """:func:`_plant_step_band`'s new states for a plant per candidate (candidate ``b0 + j`` in lane j) into
    ``xtmp``, each of the band's terms written out (a loop over them kept the lanes scalar)."""
    ub0 = uint64(b0)
    for i in range(n):
        if i == 0:
            for j in range(uint64(nb)):
                c = ub0 + j
                t = G0[0, c] * w0[j] + G1[0, c] * w1[j]
                t += Phi[0, 0, c] * xp[0, j]
                t += Phi[0, 1, c] * xp[1, j]
                xtmp[0, j] = t
        elif i + 1 < n:
            for j in range(uint64(nb)):
                c = ub0 + j
                t = G0[i, c] * w0[j] + G1[i, c] * w1[j]
                t += Phi[i, i - 1, c] * xp[i - 1, j]
                t += Phi[i, i, c] * xp[i, j]
                t += Phi[i, i + 1, c] * xp[i + 1, j]
                xtmp[i, j] = t
        else:
            for j in range(uint64(nb)):
                c = ub0 + j
                t = G0[i, c] * w0[j] + G1[i, c] * w1[j]
                t += Phi[i, i - 1, c] * xp[i - 1, j]
                t += Phi[i, i, c] * xp[i, j]
                xtmp[i, j] = t


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _plant_step_each(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, fused):
    """:func:`plant_step_each` on the block at offset ``b0`` of population-wide arrays (kept out of line: the
    rarer path must not bloat the kernel's hot loop). ``fused``: every plant strictly proper (D = 0) of
    order 1-3, one pass over the block with the nest's arithmetic in its order (the same bits, as the
    shared :func:`plant_step`'s fused passes)."""
    if fused and n == 3:
        _plant_each3(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0)
    elif fused and n == 2:
        _plant_each2(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0)
    elif fused and n == 1:
        _plant_each1(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0)
    else:
        plant_step_each(
            Phi[:, :, b0 : b0 + nb], G0[:, b0 : b0 + nb], G1[:, b0 : b0 + nb], Cp[:, b0 : b0 + nb],
            Dp[b0 : b0 + nb], xp, xtmp, w0, w1, ynew, n, nb,
        )  # fmt: skip


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _record(rec_y, rec_u, rec_v, kidx, per, cand, y, u, v, nb, full):
    """Store the block's y (and u, v for full records) when sample ``kidx`` of the active grid is record
    sample ``kidx / per`` (lane j holds candidate ``cand[j]``)."""
    if kidx % per == 0:
        rec_index = kidx // per
        if rec_index < rec_y.shape[0]:
            c0 = cand[0]
            if cand[nb - 1] - c0 == nb - 1:  # the lanes in order (no early stop's compaction): a plain store
                for j in range(nb):
                    rec_y[rec_index, c0 + j] = y[j]
            else:  # (a scatter: slow, a fifth of the kernel's time when it was the only path)
                for j in range(nb):
                    rec_y[rec_index, cand[j]] = y[j]
            if full:
                for j in range(nb):
                    rec_u[rec_index, cand[j]] = u[j]
                    rec_v[rec_index, cand[j]] = v[j]


@numba.njit(cache=True, _nrt=False)
@keyed
def _gather_modes(real_l, cplx_l, lv, bi, cand, b0, nb, rl, cl):
    """Level ``lv``'s mode coefficients of the block's lanes into ``rl`` (6, Mr, block), ``cl`` (6, 2, Mc,
    block): lane j holds candidate ``cand[j]`` (a copy, so that early stop can compact the lanes)."""
    for k in range(rl.shape[0]):
        for m in range(rl.shape[1]):
            for j in range(nb):
                rl[k, m, j] = real_l[lv, k, bi, m, cand[j] - b0]
        for c in range(2):
            for m in range(cl.shape[2]):
                for j in range(nb):
                    cl[k, c, m, j] = cplx_l[lv, k, bi, c, m, cand[j] - b0]


@numba.njit(cache=True, _nrt=False)
@keyed
def _compact(alive, frozen, cand, nb, R, lanes2, lanes1, prm_b, ring, jring):
    """Early stop: move the block's live lanes to the front, in order, dropping the frozen ones (already
    written out); returns the new lane count. ``lanes2``: the (rows, block) lane arrays, ``lanes1`` the
    (block,) ones; only the R ring rows the active level uses are live."""
    k = 0
    for j in range(nb):
        if not alive[j]:
            continue
        if k != j:
            for arr in lanes2:
                for i in range(arr.shape[0]):
                    arr[i, k] = arr[i, j]
            for arr in lanes1:
                arr[k] = arr[j]
            for sidx in range(prm_b.shape[0]):
                for i in range(prm_b.shape[1]):
                    prm_b[sidx, i, k] = prm_b[sidx, i, j]
            for i in range(R):
                ring[i, k] = ring[i, j]
                jring[i, k] = jring[i, j]
            cand[k] = cand[j]
            alive[k] = True
            frozen[k] = False
        k += 1
    return k


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _zero_lane(j, xp, xr, xcr, xci, ring, jring, R, y, u, v, hist, sampled, c_y0):
    """Lane ``j`` frozen (diverged or stopped) at rest: its plant, modes and input history zeroed (rows >= R
    are read by no level before rewritten); a sampled controller's lane at rest at the offset ``c_y0``, its
    memory cleared."""
    for i in range(xp.shape[0]):
        xp[i, j] = 0.0
    for m in range(xr.shape[0]):
        xr[m, j] = 0.0
    for m in range(xcr.shape[0]):
        xcr[m, j] = 0.0
        xci[m, j] = 0.0
    for a in range(R):
        ring[a, j] = 0.0
        jring[a, j] = 0.0
    y[j] = 0.0
    if sampled:
        for m in range(hist.shape[0]):
            hist[m, j] = 0.0
        u[j] = 0.0
        v[j] = 0.0
        y[j] = c_y0


@numba.njit(cache=True, _nrt=False)
@keyed
def _write_lane(j, cand, acc, y, alive, stopped, out_acc, out_yfin, out_status):
    """A lane's outputs into its candidate's column (status 0 live, 1 diverged, -1 stopped early)."""
    for a in range(acc.shape[0]):
        out_acc[a, cand[j]] = acc[a, j]
    out_yfin[cand[j]] = y[j]
    out_status[cand[j]] = 0 if alive[j] else (-1 if stopped[j] else 1)


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def noise_at(noise, k_c, kk, Mq):
    """The noise at sub-step ``kk`` of a segment starting at sample ``k_c`` (``Mq`` sub-steps per sample),
    linear between the samples."""
    i = k_c + kk // Mq
    fr = (kk % Mq) / Mq
    return noise[i] if fr == 0.0 else noise[i] + fr * (noise[i + 1] - noise[i])


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _drive(xr, xcr, xci, u, br, bcr, bci, x, Mr, Mc, nb):
    """Add the scalar input ``x`` through the gains ``br`` (real modes), ``bcr + i bci`` (complex modes) to
    the mode states and to u (which takes the real parts)."""
    for m in range(Mr):
        for j in range(nb):
            d = br[m, j] * x
            xr[m, j] += d
            u[j] += d
    for m in range(Mc):
        for j in range(nb):
            xcr[m, j] += bcr[m, j] * x
            xci[m, j] += bci[m, j] * x
            u[j] += bcr[m, j] * x


@numba.njit(cache=True, fastmath=_FASTMATH, _nrt=False)
@keyed
def _mode_inputs(
    xr, xcr, xci, u, y, ynew, d_rk, rbs, cbsr, cbsi, ra, rg, rb1, cgr, cgi, dy_eff,
    noise, k_c, kk, Mq, has_noise, aw_mode, aw_c, raw, xr_held, Mr, Mc, nb,
):  # fmt: skip
    """What the plain mode step of :func:`_kernel` leaves out, added to the new states and to u (kept out of
    line: a loop without ramp, noise or anti-windup never runs it):

    * a ramp: ``d_rk = r[k+1] - r[k]`` through the error-driven modes' FOH gain ``b_s = c g1``;
    * noise: the modes see ``y + n`` (``g n[k]`` into the state, ``-(d_y - sum b1) n[k+1]`` into u);
    * back-calculation (``aw_mode`` 1): ``aw_c = v_sat - u`` of the step's start through each integrating
      mode's gain ``raw = kb w (g0 + g1)`` (held over the step);
    * clamping (``aw_mode`` 2): where ``aw_c`` is 1 the integrating modes (``raw != 0``) take no input this
      step, ``x[k+1] = a x[k]`` (``xr_held`` = x[k] with the true y; the measured one adds b1 n[k])."""
    if d_rk != 0.0:
        _drive(xr, xcr, xci, u, rbs, cbsr, cbsi, d_rk, Mr, Mc, nb)
    n0 = 0.0
    n1 = 0.0
    if has_noise:
        n0 = noise_at(noise, k_c, kk, Mq)
        n1 = noise_at(noise, k_c, kk + 1, Mq)
        for j in range(nb):
            u[j] -= dy_eff[j] * n1
        _drive(xr, xcr, xci, u, rg, cgr, cgi, n0, Mr, Mc, nb)
    if aw_mode == 1:
        for m in range(Mr):
            for j in range(nb):
                d = raw[m, j] * aw_c[j]
                xr[m, j] += d
                u[j] += d
    elif aw_mode == 2:
        for m in range(Mr):
            for j in range(nb):
                if raw[m, j] != 0.0 and aw_c[j] != 0.0:
                    # z[k+1] = a x[k] - b1 y_meas[k+1], x[k] = z[k] + b1 y_meas[k]
                    z_new = ra[m, j] * (xr_held[m, j] + rb1[m, j] * n0) - rb1[m, j] * (ynew[j] + n1)
                    u[j] += z_new - xr[m, j]
                    xr[m, j] = z_new


# The sampled controller's arithmetic: fastmath=False said explicitly (a callee without it inherits the
# kernel's, numba's flag inheritance), so without FMA contraction. The MCU's rounding and A/D step are
# discontinuous: an FMA's last bit flips a rounding, and the loop then differs by 1e-7 from a step-by-step
# reference (tests/test_sampled.py). LLVM inlines them into the kernel with their own flags.


@numba.njit(cache=True, fastmath=False, _nrt=False)
@keyed
def _sampled_update(
    hist, cwb, y, u, v, u_last, clip, acc, r_k, n_m, has_noise, adc, scale, lo, hi, nw, nb
):  # fmt: skip
    """The controller's update at t = kT from y(kT^-) (+ the noise ``n_m``, through the A/D step ``adc``):
    the error history shifts, u += w . e (rounded at ``scale``, clamped to [lo, hi]), v = u for the chain;
    u's total variation (``acc`` row 9) takes the update's jump."""
    for m in range(nw - 1, 0, -1):
        for j in range(nb):
            hist[m, j] = hist[m - 1, j]
    for j in range(nb):
        ym = y[j]
        if has_noise:
            ym += n_m
        if adc > 0.0:
            ym = adc * math.floor(ym / adc + 0.5)
        hist[0, j] = _round(r_k - ym, scale)
    for j in range(nb):
        du = 0.0
        for m in range(nw):
            du += cwb[m, j] * hist[m, j]
        uu = _round(u[j] + du, scale)
        u[j] = min(max(uu, lo), hi)
        v[j] = u[j]
        acc[9, j] += abs(u[j] - u_last[j])
        u_last[j] = u[j]
        clip[j] = 0.0


@numba.njit(cache=True, fastmath=False, _nrt=False)
@keyed
def _sampled_output(ys, w0, w1, Hs, Cp, xp, y0, dyo, each, b0, n, nb):
    """The output at the step's start, its right limit: y0 + C x + the held inputs' feed-through (+ d_y)."""
    for j in range(nb):
        jj = b0 + j if each else 0
        yy = y0 + Hs[0, jj] * w0[j] + Hs[1, jj] * w1[j]
        for i in range(n):
            yy += Cp[i, jj] * xp[i, j]
        if dyo != 0.0:
            yy += dyo
        ys[j] = yy


@numba.njit(cache=True, fastmath=False, _nrt=False)
@keyed
def _sampled_costs(acc, ys, ye, y, r_k, r_k1, h, tk, t_c0, u, uss, clip, nb):
    """One step's trapezoids, from y's right limit ``ys`` at its start ``tk`` to the left limit ``ye`` at
    its end (the errors on the costs' clock, from ``t_c0``), the peak, and the held command's exact
    integrals; then y = ye."""
    t1 = tk + h
    costed = tk >= t_c0 - 1e-9 * h
    tk_c = tk - t_c0
    t1_c = t1 - t_c0
    for j in range(nb):
        es = r_k - ys[j]
        ee = r_k1 - ye[j]
        if costed:
            acc[0, j] += 0.5 * h * (es * es + ee * ee)
            acc[1, j] += 0.5 * h * (abs(es) + abs(ee))
            acc[2, j] += 0.5 * h * (tk_c * es * es + t1_c * ee * ee)
            acc[3, j] += 0.5 * h * (tk_c * abs(es) + t1_c * abs(ee))
            acc[6, j] += 0.5 * h * (es + ee)
        if ys[j] > acc[4, j]:
            acc[4, j] = ys[j]
            acc[5, j] = tk
        if ye[j] > acc[4, j]:
            acc[4, j] = ye[j]
            acc[5, j] = t1
        uj = u[j]  # held over the step: its integrals are exact
        acc[7, j] += h * (uj * uj)
        acc[8, j] += h * abs(uj - uss[j])
        acc[10, j] += h * clip[j]
        y[j] = ye[j]


@numba.njit(cache=True, _nrt=False)
@keyed
def _backlash(H, k, u, state):
    """The backlash operator (:class:`~fopidlab.models.nonlinearities.Backlash`) for the lane tiles
    (:mod:`fopidlab.sim.kernel_tile_steps`), compiled as :func:`_nl_stage` compiles it: without fast-math
    flags."""
    z = min(max(state, u - H), u + H)
    return k * z, z


@numba.njit(cache=True, _nrt=False)
@keyed
def _pick(c, a, b):
    """``a if c else b`` as a select, not a branch (for the lane tiles: a branch splits the lanes'
    straight-line code, and the SLP vectorizer leaves it scalar)."""
    return a if c else b
