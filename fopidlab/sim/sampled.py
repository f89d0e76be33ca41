"""Sampled data: a discrete-time controller (``Controller.sampled``) in the continuous loop, run by the
one kernel with the controller's difference equation in place of the modes (see the section comment).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, cast

import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.models.discretization import (
    delayed_input_weights,
)
from fopidlab.models.nonlinearities import (
    N_PARAMS,
    Nonlinearity,
)
from fopidlab.models.plants import Plant
from fopidlab.sim.excitation import Excitation
from fopidlab.sim.kernel import kernel_for_codes
from fopidlab.sim.loop import (
    _NO_INPUT,
    N_ACC,
    STATUS_DIVERGED,
    Outcome,
    _merge,
    divergence_bound,
    group_inputs,
    rows_by_key,
)
from fopidlab.sim.packing import _contig, _reference_at, plant_state_space, segment_plan, steady_control

if TYPE_CHECKING:
    from fopidlab.models.discrete import DiscreteFOPID
    from fopidlab.sim.loop import EarlyStop, Loop, SimulationSettings


# --------------------------------------------------------------------------------------------------------
# Sampled data: a discrete-time controller (``Controller.sampled``) in the continuous loop
# --------------------------------------------------------------------------------------------------------
#
# The loop of Sousa & Barreto (S&B) Fig. 3, every candidate of a population in one call of the one kernel
# (:func:`_kernel` with the controller's weights ``cw``: no modes, one level), with the continuous loop's
# excitation (r, d_u at the plant, d_y, noise on the sampled y), early stop and per-candidate plants::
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
# * The plant is discretized exactly for its held input (ZOH, :mod:`fopidlab.models.discretization`) at the
#   step ``h = T / n_sub``, ``n_sub = ceil(T / simulation.dt)``; a dead time L that is not a multiple of h
#   splits a step into two exact ZOH pieces (:func:`~fopidlab.models.discretization.delayed_input_weights`).
#   Between samples nothing is approximated, and the plant step is the continuous kernel's
#   (:func:`plant_step`).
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


def record_stride(n_total: int, n_sub: int, points: int) -> int:
    """The smallest record stride (in fine steps) that keeps at most ``points`` samples and either divides
    ``n_sub`` or is a multiple of it, so that every recorded grid contains the sampling instants kT."""
    need = max(1, math.ceil(n_total / max(1, points - 1)))
    if need <= n_sub:
        return next(d for d in range(need, n_sub + 1) if n_sub % d == 0)
    return n_sub * math.ceil(need / n_sub)


def _simulate_sampled(
    loop: Loop,
    thetas: np.ndarray,
    s: SimulationSettings,
    exc: Excitation,
    full: bool,
    nl_params: np.ndarray | None,
    block: int,
    plants: Sequence[Plant] | None,
    chains: Sequence[Sequence[Nonlinearity]] | None,
    early_stop: EarlyStop | None,
) -> Outcome:
    """A sampled controller's population: one kernel call per chain of operators (as :func:`simulate`)."""
    P = thetas.shape[0]
    groups = [np.arange(P)] if chains is None else rows_by_key([tuple(nl.code for nl in ch) for ch in chains])
    parts = []
    for rows in groups:
        sub = group_inputs(rows, loop, nl_params, plants, chains, early_stop)
        sub_nl, sub_plants, sub_chains, sub_stop = sub
        parts.append(
            _simulate_sampled_group(
                loop, thetas[rows], s, exc, full, sub_nl, block, sub_plants, sub_chains, sub_stop
            )
        )
    return parts[0] if len(parts) == 1 else _merge(parts, groups, P)


def _simulate_sampled_group(
    loop: Loop,
    thetas: np.ndarray,
    s: SimulationSettings,
    exc: Excitation,
    full: bool,
    nl_params: np.ndarray | None,
    block: int,
    plants: list[Plant] | None,
    chains: list[list[Nonlinearity]],
    early_stop: EarlyStop | None = None,
) -> Outcome:
    """:func:`simulate` for a sampled controller (see the section comment above): one kernel call for
    candidates sharing a chain of operators (``chains``: one for the group or one per candidate).

    Same contract and :class:`Outcome` as the continuous loop, so the costs work unchanged; the record is
    y(t^-) at a spacing that divides T or is a multiple of it. Divergence: the engine's relative rule
    (:func:`divergence_bound`), the output offset y0 counted in the loop's scale (the output is absolute).
    """
    ctrl = cast("DiscreteFOPID", loop.controller)  # the sampled path runs only sampled controllers
    T = float(ctrl.T)
    n_sub = max(1, math.ceil(T / s.dt - 1e-9))
    h = T / n_sub
    n_total = int(round(s.t_final / h))
    if n_total < 2:
        raise ConfigError("simulation.t_final must be at least two simulation steps")
    P = thetas.shape[0]
    w = np.asarray(ctrl.coefficients(ctrl._check_theta(thetas)), dtype=float)  # (P, M + 2), rounded
    n_blocks = -(-P // max(1, int(block)))
    block = -(-P // n_blocks)
    P_pad = n_blocks * block
    cw = np.zeros((w.shape[1], P_pad))
    cw[:, :P] = w.T
    plant_list = [loop.plant] if plants is None else list(plants)
    mats: dict[tuple, tuple] = {}
    keys = []
    for plant in plant_list:
        A, B, C, D = plant_state_space(plant)
        key = (A.tobytes(), B.tobytes(), C.tobytes(), D.tobytes(), A.shape, float(plant.delay))
        if key not in mats:
            Dv = float(D.ravel()[0]) if D.size else 0.0
            Phi1, G, H, _ = delayed_input_weights(A, B, Dv, float(plant.delay), h, "zoh")
            mats[key] = (Phi1, G[0], G[1], C.ravel(), Dv, H[:2])
        keys.append(key)
    K = 1 if len(mats) == 1 else P_pad
    n = max(1, max(m[0].shape[0] for m in mats.values()))
    Phi, G0, G1 = np.zeros((1, n, n, K)), np.zeros((1, n, K)), np.zeros((1, n, K))
    Cp, Dp, Hs = np.zeros((n, K)), np.zeros(K), np.zeros((2, K))
    for j, key in enumerate(keys[:1] if K == 1 else keys):
        Ph, ga, gb, Cv, Dv, Hv = mats[key]
        m = Ph.shape[0]
        Phi[0, :m, :m, j], G0[0, :m, j], G1[0, :m, j], Cp[:m, j] = Ph, ga, gb, Cv
        Dp[j], Hs[:, j] = Dv, Hv
    delays = np.array([float(p.delay) for p in plant_list])
    Lp = delays[:1].copy() if np.all(delays == delays[0]) else np.pad(delays, (0, P_pad - delays.size))
    S = len(chains[0])
    codes = np.array([nl.code for nl in chains[0]], dtype=np.int64)
    prm = np.zeros((S, N_PARAMS, P_pad))
    nls0 = np.zeros((S, P_pad))
    pick = np.minimum(np.arange(P_pad), len(chains) - 1)
    for i in range(S):
        prm[i] = np.array([ch[i].params() for ch in chains]).T[:, pick]
        nls0[i] = np.array([ch[i].initial_state() for ch in chains])[pick]
    if nl_params is not None:
        prm[:, :, :P] = np.asarray(nl_params, dtype=float).reshape(S, P, N_PARAMS).transpose(0, 2, 1)
    if s.record_dt is not None:
        stride = int(round(s.record_dt / h))
        if stride < 1 or abs(stride * h - s.record_dt) > 1e-9 * s.record_dt:
            raise ConfigError(f"simulation.record_dt must be a multiple of the sampled step {h!r}")
        full = True
    else:
        stride = 1 if full else record_stride(n_total, n_sub, s.record_points)
    n_rec = n_total // stride + 1
    rec_y = np.zeros((n_rec, P_pad))
    rec_u = np.zeros((n_rec, P_pad) if full else (1, 1))
    rec_v = np.zeros((n_rec, P_pad) if full else (1, 1))
    out_acc = np.zeros((N_ACC, P_pad))
    out_yfin = np.zeros(P_pad)
    out_status = np.zeros(P_pad, dtype=np.int8)
    y0 = float(s.initial_output)
    r_pieces = exc.r.pieces_on_grid(h, n_total)
    r_final = float(_reference_at(r_pieces, np.array([n_total]), h)[0])
    uss = np.zeros(P_pad)
    uss[:P] = steady_control(plant_list, r_final - y0, exc, s.t_final, P)  # (the output is y0 + G u)
    stop_w = np.zeros(4) if early_stop is None else np.array(early_stop.weights, dtype=float)
    stop_at = np.full(P_pad, -np.inf)
    stop_at[:P] = np.inf if early_stop is None else early_stop.at
    try:
        segments = segment_plan(exc, 1, float(delays.max()), replace(s, dt=h, substeps=0))
    except ValueError as exc_err:
        raise ConfigError(f"simulation: {exc_err}") from None
    seg_n = np.array([sg[1] for sg in segments], dtype=np.int64)
    vals = np.array([sg[2:] for sg in segments], dtype=float)  # r, d_u, d_y, r's slope, r's jump
    noise = exc.noise.samples(n_total + 2) if exc.noise is not None else np.zeros(0)
    t_change, r_before = exc.reference_change()
    scale = 10.0**ctrl.decimals if ctrl.decimals is not None else 0.0
    c_prm = np.array([
        scale, float(ctrl.adc_step or 0.0), -np.inf if ctrl.u_min is None else float(ctrl.u_min),
        np.inf if ctrl.u_max is None else float(ctrl.u_max), y0,
    ])  # fmt: skip
    c = _contig
    kernel_for_codes(codes)(
        block, h, np.zeros(seg_n.size, dtype=np.int64), seg_n, c(vals[:, 0]), c(vals[:, 1]), c(vals[:, 2]),
        np.ones(1, dtype=np.int64), c(Phi), c(G0), c(G1), c(Cp), c(Dp), np.zeros((n, K)), c(Lp),
        np.zeros((1, 6, n_blocks, 0, block)), np.zeros((1, 6, n_blocks, 2, 0, block)),
        np.zeros(P_pad), np.zeros(P_pad), codes, c(prm), c(nls0), int(stride),
        divergence_bound(s, exc, y0), stop_w, stop_at, out_acc, out_yfin, out_status, rec_y, rec_u, rec_v,
        bool(full), c(vals[:, 3]), c(vals[:, 4]), c(noise), float(t_change), 0, _NO_INPUT, False, uss,
        c(cw), int(n_sub), c_prm, c(Hs), True,
    )  # fmt: skip
    out_acc = out_acc[:, :P]
    status = out_status[:P].copy()
    status[~np.isfinite(out_acc[:6]).all(axis=0)] = STATUS_DIVERGED
    return Outcome(
        ise=out_acc[0], iae=out_acc[1], itse=out_acc[2], itae=out_acc[3],
        y_peak=out_acc[4], t_peak=out_acc[5], y_final=out_yfin[:P].copy(), status=status,
        t_rec=np.arange(n_rec) * stride * h, y_rec=rec_y[:, :P].T.copy(), reference=r_final,
        u_rec=rec_u[:, :P].T.copy() if full else None, v_rec=rec_v[:, :P].T.copy() if full else None,
        r_rec=None if exc.is_single_step else _reference_at(r_pieces, np.arange(n_rec) * stride, h),
        t_change=t_change, r_before=r_before,
        ie=out_acc[6], isu=out_acc[7], iau=out_acc[8], tvu=out_acc[9], sat_time=out_acc[10],
        u_ss=uss[:P].copy(),
    )  # fmt: skip
