"""The kernel's input arrays, built in Python: the controller modes' coefficients per sub-stepping level
(block-major, real and complex modes apart), the sub-stepping schedule and the segment plan of an
excitation, the anti-windup rows, the plant matrices per level (shared or per candidate, memoized) and the
steady-state control.

Everything here runs once per :func:`fopidlab.sim.engine.simulate` call (per-call setup), nothing per step.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from fopidlab.models.controllers import Controller, ModeSet
from fopidlab.models.discretization import (
    foh_matrices,
    foh_modal,
    modal_basis,
    mode_coefficients,
    phi12,
)
from fopidlab.models.plants import Plant
from fopidlab.sim.excitation import Excitation, Signal
from fopidlab.sim.loop import FINE_RATE_STEP

if TYPE_CHECKING:
    from fopidlab.sim.loop import SimulationSettings


# --------------------------------------------------------------------------------------------------------
# Python front end
# --------------------------------------------------------------------------------------------------------


def _pack_levels(
    modes: ModeSet, hs: Sequence[float], block: int, windup: Windup | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's mode coefficients at every level's step ``hs``: real (nlv, 6, n_blocks, Mr, block),
    complex (nlv, 6, n_blocks, 2, Mc, block) (see :func:`_pack_rows`). A population of one controller without
    anti-windup (the record fits of the diagnosis: many plants, one controller, many small calls) is
    memoized per level."""
    P = len(modes)
    if windup is None and P > 1 and all(np.all(x == x[:1]) for x in (modes.poles, modes.c, modes.drive_e)):
        row = tuple((x.dtype.str, x[0].tobytes()) for x in (modes.poles, modes.c, modes.drive_e))
        packs = [_pack_one_controller(row, P, float(h), int(block)) for h in hs]
        return np.stack([p[0] for p in packs]), np.stack([p[1] for p in packs])
    return _pack_rows(modes, hs, block, None if windup is None else [windup.row(modes, h) for h in hs])


@functools.lru_cache(maxsize=256)
def _pack_one_controller(
    row: tuple[tuple[str, bytes], ...], P: int, h: float, block: int
) -> tuple[np.ndarray, np.ndarray]:
    """The packed modes (one level) of ``P`` copies of one controller's modes ``row`` ((dtype, bytes) of its
    poles, weights and reference flags), read-only."""
    poles, c, drive_e = (np.repeat(np.frombuffer(b, dtype=t)[None, :], P, axis=0) for t, b in row)
    real, cplx = _pack_rows(ModeSet(poles, c, drive_e, np.zeros(P), np.zeros(P)), [h], block)
    packed = (real[0], cplx[0])
    for x in packed:
        x.setflags(write=False)
    return packed


def _pack_rows(
    modes: ModeSet, hs: Sequence[float], block: int, windup: Sequence[np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Block-major coefficient arrays per level, real and complex modes apart: a, g, b_r, b1 (see
    :func:`mode_coefficients`), the ramp gain b_s = c g1 of the error-driven modes (a reference linear
    over the step: the FOH's c (g0 r[k] + g1 r[k+1]) = b_r r[k] + b_s (r[k+1] - r[k])), and the
    anti-windup row ``windup[level]`` (P, M) (0 where none).

    Shapes: real (nlv, 6, n_blocks, Mr, block), complex (nlv, 6, n_blocks, 2 [re, im], Mc, block); the
    population is padded to whole blocks, and candidates with fewer modes of a kind get inert modes (all
    coefficients 0). Which modes are real or complex, and their order, is found once for all levels.
    """
    P = len(modes)
    nblk = (P + block - 1) // block
    nlv = len(hs)
    levels = [mode_coefficients(modes, h) for h in hs]
    # real arrays where every coefficient is real (a PID's, a FOPID's with mu <= 1: the same values, half the
    # bytes to fill and gather: the bench's P 1000 FOPID packing 9.2 ms, 12.0 ms complex)
    rows = [*(x for lv in levels for x in lv), *(windup or ())]
    dtype = complex if any(np.iscomplexobj(x) for x in rows) else float
    coeffs = np.empty((nlv, 6, *modes.poles.shape), dtype)  # (nlv, 6, P, M)
    for i, (a, g, b_r, b1) in enumerate(levels):
        coeffs[i, :4] = a, g, b_r, b1
        coeffs[i, 4] = np.where(modes.drive_e & (modes.c != 0), -b1, 0.0)
        coeffs[i, 5] = 0.0 if windup is None else windup[i]
    tol = 1e-12 * np.maximum(1.0, np.abs(modes.poles))
    is_cplx = (np.abs(modes.poles.imag) > tol) & (modes.c != 0)
    is_real = ~is_cplx & (modes.c != 0)

    def gather(mask: np.ndarray, parts: tuple[Any, ...]) -> np.ndarray:
        """The selected modes first, in order, as (nlv, 6, nblk, len(parts), width, block) of the parts
        (real and/or imaginary) of their coefficients. Where every candidate selects the same modes (one
        controller structure: a tuning population) they are a column selection, written straight into
        the block-major layout (a gather per candidate and a padded copy cost ~20 ms at P 200)."""
        count = mask.sum(axis=1)
        width = int(count.max()) if P else 0
        out = np.zeros((nlv, 6, nblk, len(parts), width, block))
        if not width:
            return out
        if np.all(mask == mask[:1]):
            cols = np.flatnonzero(mask[0])
            order = None
        else:  # (each part gathered from its real view: half the bytes of gathering the complex values; by
            # a (P, width) index pair, ~6x faster than take_along_axis with the order broadcast over levels)
            order = np.argsort(~mask, axis=1, kind="stable")[:, :width]
            rows_of = np.arange(P)[:, None]
            valid = np.arange(width)[None, :] < count[:, None]
        for k, part in enumerate(parts):
            if order is None:
                vals = part(coeffs[:, :, :, cols])  # (nlv, 6, P, width)
            else:
                vals = np.where(valid, part(coeffs)[:, :, rows_of, order], 0.0)
            for b in range(nblk):
                rows = vals[:, :, b * block : min(P, (b + 1) * block)]
                out[:, :, b, k, :, : rows.shape[2]] = rows.transpose(0, 1, 3, 2)
        return out

    real = gather(is_real, (np.real,))[:, :, :, 0]
    cplx = gather(is_cplx, (np.real, np.imag))
    return np.ascontiguousarray(real), cplx


def start_level(modes: ModeSet, s: SimulationSettings) -> np.ndarray:
    """Per candidate, the sub-step count M0 (a power of two, 1 = none) its fastest mode needs at an event.

    A controller mode of rate lam is resolved at sub-step h when lam * h <= FINE_RATE_STEP.
    """
    rates = np.where(modes.c != 0, np.abs(modes.poles.real), 0.0)
    need = (rates.max(axis=1) if rates.shape[1] else np.zeros(len(modes))) * s.dt / FINE_RATE_STEP
    k = np.ceil(np.log2(np.maximum(need, 1.0))).astype(int)
    return 2 ** np.minimum(k, 8)


def _restart_stages(level: int, delay: float, s: SimulationSettings, n_avail: int) -> list[tuple[int, int]]:
    """The sub-stepping stages [(M, steps of dt)] after one event, cut to the ``n_avail`` steps up to the
    next event (see :func:`stage_schedule`)."""
    if s.substeps > 0:
        levels = [int(s.substeps)] if s.substeps > 1 else []
    else:
        if level <= 1:
            return [(1, n_avail)]
        levels = [2**k for k in range(int(round(math.log2(level))), 0, -1)]
    stages: list[tuple[int, int]] = []
    done = 0
    for i, M in enumerate(levels):
        nxt = levels[i + 1] if i + 1 < len(levels) else 1
        # stage M lasts until the modes that the next level cannot resolve (lam > rho*nxt/dt) have decayed
        t_end = delay + 10.0 * s.dt / (FINE_RATE_STEP * nxt)
        n_end = min(n_avail, int(math.ceil(t_end / s.dt)) + 1)
        if n_end > done:
            stages.append((M, n_end - done))
            done = n_end
    if done < n_avail:
        stages.append((1, n_avail - done))
    return stages


def stage_schedule(level: int | ModeSet, delay: float, s: SimulationSettings) -> list[tuple[int, int]]:
    """Sub-stepping schedule [(sub-steps per dt, steps of dt), ...] resolving the transient after t = 0.

    Right after an event all modes are excited; a mode that needs more than M sub-steps has decayed by e^-10
    after 10/lam, so the schedule halves M (``level``, level/2, ..., 1) as the fast modes die out, each stage
    starting when the modes it no longer resolves have decayed *at the plant*, i.e. after the dead time as
    well. ``level`` may be a ModeSet (then its most demanding candidate's level). ``substeps`` > 0 forces
    one start stage of that many sub-steps. The engine restarts this schedule at every event
    (:func:`segment_plan`).
    """
    total = int(round(s.t_final / s.dt))
    if isinstance(level, ModeSet):  # the schedule that resolves every candidate of this population
        level = int(start_level(level, s).max(initial=1))
    return _restart_stages(int(level), delay, s, total)


def _grid_values(sig: Signal, dt: float, total: int) -> tuple[np.ndarray, np.ndarray]:
    """A signal's changes on the grid: (indices, values), index 0 always present (the value at t = 0)."""
    ki, vals = sig.on_grid(dt, total)
    v0 = vals[ki == 0][-1] if np.any(ki == 0) else sig.initial
    later = ki > 0
    ki = np.concatenate([[0], ki[later]])
    vals = np.concatenate([[v0], vals[later]])
    keep = np.concatenate([[True], vals[1:] != vals[:-1]])
    return ki[keep], vals[keep]


def _value_at(grid: tuple[np.ndarray, np.ndarray], k: np.ndarray) -> np.ndarray:
    ki, vals = grid
    return vals[np.searchsorted(ki, k, side="right") - 1]


def _reference_at(pieces: tuple[np.ndarray, ...], k: np.ndarray, dt: float) -> np.ndarray:
    """The reference at the grid indices ``k`` from its pieces (:meth:`Signal.pieces_on_grid`)."""
    rk, rv, rsl, _ = pieces
    i = np.searchsorted(rk, k, side="right") - 1
    return np.where(rsl[i] != 0.0, rv[i] + rsl[i] * ((k - rk[i]) * dt), rv[i])


@dataclass(frozen=True)
class Windup:
    """A population's anti-windup (:class:`fopidlab.models.controllers.AntiWindup`) in the kernel's terms:
    ``code`` 1 back-calculation, 2 clamping; ``weights`` (P, M), the share of the integral branch's input
    each mode receives (:meth:`Controller.integrating_weights`), 0 for the other modes; ``gain`` kb."""

    code: int
    weights: np.ndarray
    gain: float = 0.0

    @classmethod
    def of(cls, controller: Controller, thetas: np.ndarray) -> Windup | None:
        aw = getattr(controller, "anti_windup", None)
        if aw is None:
            return None
        weights = controller.integrating_weights(thetas)
        return cls(1 if aw.method == "back_calculation" else 2, weights, float(aw.gain or 0.0))

    def take(self, rows: np.ndarray) -> Windup:
        return Windup(self.code, self.weights[rows], self.gain)

    def row(self, modes: ModeSet, h: float) -> np.ndarray:
        """The kernel's anti-windup row at the step h: back-calculation, kb w (g0 + g1) (the exact gain of a
        correction held over the step into the mode z' = p z + w kb (v - u), g0 + g1 = h phi1(p h));
        clamping, 1 on the integrating modes."""
        if self.code == 2:
            return (self.weights != 0).astype(float)
        phi1, _ = phi12(modes.poles * h)
        return np.where(self.weights != 0, self.gain * self.weights * h * phi1, 0.0)


#: the plans of the last excitations and schedules (a tuning study asks for the same few in every call)
_PLANS: dict[tuple, list[tuple[int, int, float, float, float, float, float]]] = {}


def _signal_key(sig: Signal) -> tuple:
    slopes = None if sig.slopes is None else np.asarray(sig.slopes, dtype=float).tobytes()
    times, values = np.asarray(sig.times, dtype=float), np.asarray(sig.values, dtype=float)
    return times.tobytes(), values.tobytes(), float(sig.initial), slopes


def segment_plan(
    excitation: Excitation, level: int, delay: float, s: SimulationSettings
) -> list[tuple[int, int, float, float, float, float, float]]:
    """:func:`_segment_plan`, memoized by what it reads (the excitation's r, d_u and d_y, the level, the
    dead time, dt, t_final and substeps): a tuning call spends ~0.25 ms on it per kernel call otherwise."""
    key = (
        *(_signal_key(sig) for sig in (excitation.r, excitation.d_u, excitation.d_y)),
        int(level), float(delay), float(s.dt), float(s.t_final), int(s.substeps),
    )  # fmt: skip
    plan = _PLANS.get(key)
    if plan is None:
        if len(_PLANS) >= 256:
            _PLANS.clear()
        plan = _PLANS[key] = _segment_plan(excitation, level, delay, s)
    return list(plan)


def _segment_plan(
    excitation: Excitation, level: int, delay: float, s: SimulationSettings
) -> list[tuple[int, int, float, float, float, float, float]]:
    """The kernel's segments [(M sub-steps per dt, steps of dt, r, d_u, d_y, r's slope, r's jump), ...] over
    the horizon (r: its value at the segment's start; jump: at the start, 0 if none).

    The sub-stepping schedule (:func:`stage_schedule`) restarts at t = 0 and at every jump of r or change of
    d_y (they kick the controller's direct terms); a change of d_u or of r's slope only starts a new segment
    (d_u enters the plant through the exact ZOH gain, a ramp is continuous). For a single step at t = 0 this
    is the start schedule alone."""
    total = int(round(s.t_final / s.dt))
    rk, rv, rsl, rjp = excitation.r.pieces_on_grid(s.dt, total)
    grids = [_grid_values(sig, s.dt, total) for sig in (excitation.d_u, excitation.d_y)]
    restarts = np.union1d(rk[(rjp != 0.0) | (rk == 0)], grids[1][0])
    breaks = set(grids[0][0].tolist()) | set(rk.tolist())
    pieces: list[tuple[int, int, int]] = []  # (start index, M, steps)
    for i, k0 in enumerate(restarts):
        k1 = int(restarts[i + 1]) if i + 1 < len(restarts) else total
        start = int(k0)
        for M, n in _restart_stages(level, delay, s, k1 - start):
            cuts = sorted(b for b in breaks if start < b < start + n)
            for a, b in zip([start, *cuts], [*cuts, start + n], strict=True):
                pieces.append((a, M, b - a))
            start += n
    ks = np.array([p[0] for p in pieces], dtype=np.int64)
    vals = [_value_at(g, ks) for g in grids]
    ir = np.searchsorted(rk, ks, side="right") - 1  # the reference's piece of each segment
    r_start = np.where(rsl[ir] != 0.0, rv[ir] + rsl[ir] * ((ks - rk[ir]) * s.dt), rv[ir])
    r_jump = np.where(rk[ir] == ks, rjp[ir], 0.0)
    r_jump[0] = 0.0
    return [
        (M, n, float(r_start[i]), float(vals[0][i]), float(vals[1][i]), float(rsl[ir[i]]), float(r_jump[i]))
        for i, (_, M, n) in enumerate(pieces)
    ]


def plant_state_space(plant: Plant) -> tuple[np.ndarray, ...]:
    """``plant.state_space()``, memoized by transfer function for the plants that do not override it: a
    population of per-candidate plants (robust tuning's family, the bench's ``plants`` case) recurs across
    calls, and tf2ss with the balancing costs ~0.3 ms a plant, which was a third of the plants case's call.
    The arrays are the method's own (read-only)."""
    if type(plant).state_space is not Plant.state_space:
        return plant.state_space()
    num, den = plant.transfer_function()
    num, den = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    return _tf_state_space(num.shape, num.tobytes(), den.shape, den.tobytes())


@functools.lru_cache(maxsize=4096)
def _tf_state_space(
    num_shape: tuple[int, ...], num: bytes, den_shape: tuple[int, ...], den: bytes
) -> tuple[np.ndarray, ...]:
    """:meth:`Plant.state_space` of the transfer function (num, den) (read-only arrays)."""
    tf = (np.frombuffer(num).reshape(num_shape).copy(), np.frombuffer(den).reshape(den_shape).copy())
    out = Plant.state_space(cast(Plant, _TransferFunctionOnly(tf)))
    for x in out:
        x.setflags(write=False)
    return out


@dataclass(frozen=True)
class _TransferFunctionOnly:
    """What :meth:`Plant.state_space` reads of a plant: its transfer function."""

    tf: tuple[np.ndarray, np.ndarray]

    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        return self.tf


def _contig(x) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x), dtype=float)


def _plant_arrays(
    plants: list[Plant], hs: list[float], y0: float, P_pad: int, spaces: dict[int, tuple] | None = None
) -> tuple[np.ndarray, ...]:
    """Per level h: Phi (nlv, n, n, K'), G0, G1 (nlv, n, K'); C (n, K), D (K,), x0 (n, K); L (1,) or (P_pad,).

    K = 1 when all candidates have the same plant matrices (the shared path, broadcast by the kernel; matrix
    exponentials), their dead times may differ (L per candidate then), else K = P_pad, padded to the
    largest order (zeros are inert), each distinct plant discretized once, modally where its eigenbasis is
    well conditioned (a population of thousands of plants must not cost thousands of matrix exponentials
    per level; the modal matrices are memoized across calls, as the exponentials are). Plants that differ
    only in C and D (the same A and B: a gain, the zeros) share one Phi, G0, G1 (K = 1 there, the same modal
    matrices each would get) with C, D, x0 per candidate. ``spaces``: the plants' state spaces by ``id``,
    where the caller has them already."""
    spaces = {} if spaces is None else spaces
    keyed: dict[tuple, tuple] = {}
    by_id: dict[int, tuple] = {}
    keys = []
    for p in plants:
        if id(p) not in by_id:
            A, B, Cm, Dm = spaces[id(p)] if id(p) in spaces else plant_state_space(p)
            by_id[id(p)] = (A.tobytes(), B.tobytes(), Cm.tobytes(), Dm.tobytes(), A.shape)
            keyed.setdefault(by_id[id(p)], (p, (A, B, Cm, Dm)))
        keys.append(by_id[id(p)])
    shared = len(keyed) == 1
    # plants with the same A and B (they differ in C, D: gain, zeros) share their (modal) Phi, G0, G1
    shared_ab = not shared and len({(k[0], k[1], k[4]) for k in keyed}) == 1
    K = 1 if shared else P_pad  # C, D, x0
    KA = 1 if shared or shared_ab else P_pad  # Phi, G0, G1
    n = max(1, max(v[1][0].shape[0] for v in keyed.values()))
    nlv = len(hs)
    Phi = np.zeros((nlv, n, n, KA))
    G0 = np.zeros((nlv, n, KA))
    G1 = np.zeros((nlv, n, KA))
    C = np.zeros((n, K))
    D = np.zeros(K)
    x0 = np.zeros((n, K))
    delays = np.array([float(p.delay) for p in plants])
    L = delays[:1].copy() if np.all(delays == delays[0]) else np.pad(delays, (0, P_pad - delays.size))
    cache: dict[tuple, tuple] = {}
    for j, key in enumerate(keys[:1] if shared else keys):
        if key not in cache:
            p, (A, B, Cm, Dm) = keyed[key]
            m = A.shape[0]
            mats: list[tuple[np.ndarray, ...]]
            if not m:
                mats = []
            elif shared:
                mats = [(Ph, g0[:, 0], g1[:, 0]) for Ph, g0, g1 in (foh_matrices(A, B, h) for h in hs)]
            else:
                mats = _foh_modal_levels(A.shape, A.tobytes(), B.shape, B.tobytes(), tuple(hs))
            init = p.initial_state(y0) if y0 else np.zeros(m)
            cache[key] = (m, mats, Cm.ravel(), float(Dm.ravel()[0]) if Dm.size else 0.0, init)
        m, mats, Cv, Dv, init = cache[key]
        if j < KA:
            for a, (Ph, g0, g1) in enumerate(mats):
                Phi[a, :m, :m, j] = Ph
                G0[a, :m, j] = g0
                G1[a, :m, j] = g1
        C[:m, j] = Cv
        D[j] = Dv
        x0[:m, j] = init
    return Phi, G0, G1, C, D, x0, L


@functools.lru_cache(maxsize=1024)
def _foh_modal_levels(
    a_shape: tuple[int, ...], a: bytes, b_shape: tuple[int, ...], b: bytes, hs: tuple[float, ...]
) -> list[tuple[np.ndarray, ...]]:
    """The modal FOH matrices of one plant at every level (read-only): a record's candidates recur across the
    calls of a fit, and each call would otherwise repeat an eigendecomposition and a matrix inverse per
    level and plant."""
    A: np.ndarray = np.frombuffer(a).reshape(a_shape)
    B: np.ndarray = np.frombuffer(b).reshape(b_shape)
    modal = modal_basis(A, B)
    mats = [foh_modal(A, B, h, modal) for h in hs]
    for level in mats:
        for x in level:
            x.setflags(write=False)
    return mats


def plant_dc_inverse(plant: Plant) -> float:
    """1 / G(0) of a plant: 0 for an integrating plant (its DC gain is infinite) and for one with G(0) = 0
    (it has no steady-state control; :data:`EFFORT_FIELDS` takes u_ss = 0 there)."""
    num, den = plant.transfer_function()
    n0 = float(num[-1]) if len(num) else 0.0
    d0 = float(den[-1]) if len(den) else 0.0
    if n0 == 0.0 or d0 == 0.0:
        return 0.0
    return d0 / n0


def steady_control(
    plants: Sequence[Plant], r_final: float, exc: Excitation, t_final: float, P: int
) -> np.ndarray:
    """The loop's steady-state control u_ss per candidate (see :data:`EFFORT_FIELDS`): (P,) from one plant
    or P plants."""
    du = float(exc.d_u.at(t_final))
    dy = float(exc.d_y.at(t_final))
    inv = {id(p): plant_dc_inverse(p) for p in plants}
    g = np.array([inv[id(p)] for p in plants])
    out = (r_final - dy) * g - du
    return np.broadcast_to(out, (P,)).copy() if out.size == 1 else out
