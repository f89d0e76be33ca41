"""Batched loop simulation: one compiled kernel call simulates a whole population of loops.

The closed loop (Dakua & Pati Fig. 13), with the external signals of :mod:`fopidlab.sim.excitation`::

                                                                       d_u                 d_y
    r --(+)--> e --> C(s) --> u --> [nonlinearities] --> v --> e^{-Ls} --(+)--> G(s) --(+)--> y
        -^                                                                                     |
         '-------------------------------------------------------------------------------------'

API::

    out = simulate(loop, thetas, settings)                       # unit step at t = 0 (the paper's case)
    exc = Excitation(r=Signal.staircase([0, 3.7, 8.2], [1, -0.5, 2]), d_u=Signal.step(0.2, at=12))
    out = simulate(loop, thetas, SimulationSettings(record_dt=0.01), excitation=exc)
    out.y_rec, out.u_rec, out.r_rec                              # per-sample records every 10 ms
    out = simulate(loop, thetas, settings, plants=[...], chains=[...])   # a plant, a chain per candidate
    ol = simulate_open_loop(loops, u_measured, dt, hold="zoh")   # the feedback path open

What is exact, and why the closed loop is converged at the default step dt = 1e-3 s
(the matrices come from :mod:`fopidlab.models.discretization`):

* Every linear block is discretized *exactly* for a piecewise-linear input (first-order hold, ramp
  invariant): ``x[k+1] = Phi x[k] + G0 in[k] + G1 in[k+1]``. The plant and the controller modes keep their
  exact poles, so stiffness (the N_F = 1000 rad/s derivative filter, Oustaloup poles up to ~1e3 rad/s) costs
  no stability and no accuracy in the modes themselves.
* The reference and the disturbances are piecewise constant: r enters the controller modes through the
  exact zero-order-hold gain ``G0 + G1``, d_u the plant the same way (it is added at the plant, after the
  dead time), d_y the measurement, which the modes see through the FOH (exact for a constant); only the
  smooth output ``y`` goes through the ramp interpolation.
* The jumps: at an event (t = 0, a reference step, an output-disturbance step) the controller output jumps
  through its direct terms. The plant-input history keeps both limits there (the value after the jump and
  the jump itself), so the delayed input is read with the left limit up to the jump and the right limit
  after it: nothing is smeared over a step, for any dead time that is a multiple of the sub-step, and over
  at most one fine sub-step otherwise.
* What a fixed step cannot resolve is the plant's input right after such a jump: a derivative on the error
  answers it with a kick of height ``kd N_F`` that decays in 1/N_F = 1 ms, and the plant would see it through
  a ramp between two samples. So at *every* event the kernel restarts a sub-stepping schedule
  (:func:`stage_schedule`): M0 = 2^k sub-steps per dt with ``rate * dt / M0 <= FINE_RATE_STEP`` for every
  controller mode, then M0/2, ..., 1 as the fast modes decay by e^-10 *after* the dead time has carried the
  kick to the plant. A reference step at t = 30 s is resolved like the one at t = 0 (~1800 sub-steps each for
  the paper's loops). Between stages the input history is re-sampled onto the new grid: picked samples
  going coarser, linear interpolation going finer (exact for the FOH signal model).
* The dead time is a ring buffer of the nonlinearity's output read with linear interpolation, so L need not
  be a multiple of dt.

The open loop (:func:`simulate_open_loop`: a measured plant input through the nonlinearity chain, the dead
time and the plant) is the same kernel with the feedback path open: no controller, the measured input in
front of the chain, each sample entering the plant-input history before the step that reads it. It needs
no sub-steps (nothing reacts to a jump: one level, M = 1), and the record's hold is exact at the record
step -- ``hold="foh"`` (input linear between samples: the history's linear interpolation) or ``hold="zoh"``
(input held: every sample is a jump, read with its left and right limits; a dead time L = (D + f) h
switches the held input f h into the sample, the split ZOH pair of the plant step).

Streaming: with ``full=False`` only the integral costs (ISE, IAE, ITSE, ITAE by the trapezoidal rule at
the full resolution, both limits at a jump), the effort integrals (IE, the integrals of u^2 and
|u - u_ss|, u's total variation, the time in saturation: :data:`EFFORT_FIELDS`, the same rule), the peak,
its time and a decimated output record (at most ~2000 samples, for step specifications) are kept; no
P x steps array is ever allocated. ``record_dt`` asks for per-sample records of y, u, v (and r) at that
spacing instead. A candidate whose output leaves
``divergence_limit`` times the loop's excitation scale (:func:`divergence_bound`) or turns non-finite is
frozen and flagged (status 1); its costs become a finite penalty in :mod:`fopidlab.tuning.costs`.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.limits import check_simulation
from fopidlab.limits import current as current_limits
from fopidlab.models.controllers import ModeSet
from fopidlab.models.discretization import (
    foh_matrices,
    mode_coefficients,
    phi12,
)
from fopidlab.models.nonlinearities import (
    N_PARAMS,
    NL_SATURATION,
    Nonlinearity,
)
from fopidlab.models.plants import Plant
from fopidlab.sim.excitation import Excitation, Signal
from fopidlab.sim.kernel import kernel_for_codes
from fopidlab.sim.kernel_ring import RUN_MIN
from fopidlab.sim.kernel_steps import plant_step, plant_step_each
from fopidlab.sim.loop import (
    _NO_INPUT,
    _NO_SAMPLER,
    DEFAULT_AMPLITUDE,
    DEFAULT_DT,
    DEFAULT_T_FINAL,
    EFFORT_FIELDS,
    FINE_RATE_STEP,
    N_ACC,
    STATUS_DIVERGED,
    STATUS_OK,
    STATUS_STOPPED,
    EarlyStop,
    Loop,
    OpenLoopOutcome,
    Outcome,
    SimulationSettings,
    _merge,
    divergence_bound,
    group_inputs,
    rows_by_key,
)
from fopidlab.sim.open_loop import simulate_open_loop
from fopidlab.sim.packing import (
    Windup,
    _contig,
    _pack_levels,
    plant_state_space,
    segment_plan,
    stage_schedule,
    start_level,
)
from fopidlab.sim.plan import chain_plan, plant_plan, plants_facts, settings_excitation, signal_plan
from fopidlab.sim.sampled import _simulate_sampled, record_stride

# The engine's public names, wherever their code lives (loop, kernel_steps, packing, open_loop, sampled:
# the split of issue 22; foh_matrices, mode_coefficients and phi12 live in fopidlab.models.discretization),
# re-exported so that every ``from fopidlab.sim.engine import ...`` keeps working
__all__ = [
    "DEFAULT_AMPLITUDE",
    "DEFAULT_DT",
    "DEFAULT_T_FINAL",
    "EFFORT_FIELDS",
    "FINE_RATE_STEP",
    "STATUS_DIVERGED",
    "STATUS_OK",
    "STATUS_STOPPED",
    "EarlyStop",
    "Excitation",
    "Loop",
    "OpenLoopOutcome",
    "Outcome",
    "Signal",
    "SimulationSettings",
    "divergence_bound",
    "foh_matrices",
    "mode_coefficients",
    "phi12",
    "plant_step",
    "plant_step_each",
    "record_stride",
    "segment_plan",
    "simulate",
    "simulate_loops",
    "simulate_open_loop",
    "stage_schedule",
    "start_level",
]


def simulate(
    loop: Loop,
    thetas: np.ndarray | None = None,
    settings: SimulationSettings | None = None,
    *,
    full: bool = False,
    nl_params: np.ndarray | None = None,
    block: int = 256,
    excitation: Excitation | None = None,
    plants: Sequence[Plant] | None = None,
    chains: Sequence[Sequence[Nonlinearity]] | None = None,
    early_stop: EarlyStop | None = None,
    costs: bool = True,
) -> Outcome:
    """Simulate the loop for every parameter vector in ``thetas`` (P x n_params) in one kernel call.

    ``excitation`` (default: the settings' step or zero reference) gives r, d_u and d_y as piecewise-constant
    sequences. ``full=True`` records u, v, y at every step (for plots and response files),
    ``settings.record_dt`` at that spacing; otherwise only the costs, the peak and a decimated output record
    are kept.
    Per candidate: ``plants`` (P plants: matrices, order, dead time may differ), ``chains`` (P nonlinearity
    chains; candidates with different chains of operators run in separate kernel calls), ``nl_params``
    (n_nonlinearities x P x N_PARAMS, overriding the chain's parameters; model fitting). ``early_stop``:
    stop a candidate once its weighted integrals pass its bound (:class:`EarlyStop`). ``costs=False``: the
    record is all the caller reads (the diagnosis' replays): a continuous controller's costs, peak and effort
    are not integrated (NaN in the outcome; the status from the divergence check alone), ~a fifth of a small
    block's step saved; a sampled controller integrates them anyway.
    """
    s = settings or SimulationSettings()
    exc = excitation if excitation is not None else settings_excitation(s)
    if thetas is None:
        thetas = loop.controller.theta()[None, :]
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    limits = current_limits()
    check_simulation(s.t_final, s.dt, delay=float(loop.plant.delay), substeps=max(1, s.substeps),
                     candidates=thetas.shape[0], full=full, limits=limits)  # fmt: skip
    P = thetas.shape[0]
    if not (s.dt > 0 and s.t_final > 0):
        raise ConfigError("simulation.dt and simulation.t_final must be > 0")
    if plants is not None and len(plants) != P:
        raise ValueError(f"simulate: {len(plants)} plants for {P} candidates")
    if chains is not None and len(chains) != P:
        raise ValueError(f"simulate: {len(chains)} nonlinearity chains for {P} candidates")
    if not costs and early_stop is not None:
        raise ValueError("simulate: early_stop needs the costs (costs=True)")
    if loop.controller.sampled:  # a discrete-time controller: the sampled-data section below
        return _simulate_sampled(loop, thetas, s, exc, full, nl_params, block, plants, chains, early_stop)
    if int(round(s.t_final / s.dt)) < 2:
        raise ConfigError("simulation.t_final must be at least two steps of simulation.dt")
    distinct = {id(p): p for p in ([loop.plant] if plants is None else plants)}
    # once per plant object and call, or per plant value (memoized, :func:`plants_facts`)
    spaces, dc_inverses, value_keys, biproper = plants_facts(list(distinct.values()))
    for pid in biproper:
        plant = distinct[pid]
        if float(plant.delay) < s.dt:
            key = "plant.delay_samples" if hasattr(plant, "delay_samples") else "plant.delay"
            raise ConfigError(
                f"plant: a biproper plant without dead time closes an algebraic loop; add {key}"
            )
    modes = loop.controller.population_modes(thetas)
    # The schedule depends on a candidate's own fastest mode. Candidates needing different schedules (or
    # different chains of operators) are simulated in separate kernel calls, so that every candidate's result
    # depends on nothing but itself (not on which other candidates share the call).
    levels = start_level(modes, s) if s.substeps <= 0 else np.ones(P, dtype=int)
    delays = [float(loop.plant.delay)] if plants is None else [float(p.delay) for p in plants]
    check_simulation(s.t_final, s.dt, delay=max(delays), substeps=max(int(levels.max()), s.substeps),
                     candidates=P, full=full, limits=limits)  # fmt: skip
    windup = Windup.of(loop.controller, thetas)
    if chains is None:
        groups = [np.flatnonzero(levels == lv) for lv in np.unique(levels)]
    else:
        keys = [(int(lv), tuple(nl.code for nl in ch)) for lv, ch in zip(levels, chains, strict=True)]
        groups = rows_by_key(keys)
    parts = []
    for rows in groups:
        sub = group_inputs(rows, loop, nl_params, plants, chains, early_stop)
        sub_nl, sub_plants, sub_chains, sub_stop = sub
        parts.append(
            _simulate_group(
                loop,
                modes.take(rows),
                int(levels[rows[0]]),
                s,
                exc,
                full,
                sub_nl,
                block,
                sub_plants,
                sub_chains,
                sub_stop,
                None if windup is None else windup.take(rows),
                spaces,
                dc_inverses,
                value_keys=value_keys,
                costs=costs,
                merged=len(groups) > 1,
            )
        )
    if len(parts) == 1:
        return parts[0]
    return _merge(parts, groups, P)


def simulate_loops(
    loops: Sequence[Loop],
    settings: SimulationSettings | None = None,
    *,
    excitation: Excitation | None = None,
    full: bool = False,
    block: int = 256,
    costs: bool = True,
) -> Outcome:
    """:func:`simulate` for a population given as loops: each loop its own plant, nonlinearity chain and
    controller gains (``controller.theta()``), one controller structure (the first loop's)."""
    if not loops:
        raise ValueError("simulate_loops: no loops")
    ctrl = loops[0].controller
    if any(type(lp.controller) is not type(ctrl) for lp in loops):
        raise ValueError("simulate_loops: the loops must share one controller structure")
    thetas = np.array([lp.controller.theta() for lp in loops], dtype=float).reshape(len(loops), -1)
    return simulate(
        loops[0], thetas, settings, full=full, block=block, excitation=excitation,
        plants=[lp.plant for lp in loops], chains=[lp.nonlinearities for lp in loops], costs=costs,
    )  # fmt: skip


def _delay_order(plants: list[Plant] | None, P: int, block: int, dt: float) -> np.ndarray | None:
    """The order of a group's candidates in which the kernel runs them: within each block (the blocks of
    :func:`_simulate_group`, their members unchanged) by dead time, stably, where the plants' dead times
    differ, are whole steps of dt and repeat (at most one distinct dead time per ``RUN_MIN`` candidates of
    a block): lanes of equal dead time are then adjacent and the kernel reads their delayed inputs run by
    run with plain vector loads (:func:`~fopidlab.sim.kernel_steps._read_delayed_each`) instead of a
    scattered copy per lane. None: the group's order. A lane's result depends on nothing but its candidate
    and its block's members (the kernel's arithmetic is per lane), so the order changes no bit of the
    outcome (checked against the group's order: tests/test_engine_plants.py)."""
    if plants is None or P < 2 * RUN_MIN:
        return None
    L = np.array([float(p.delay) for p in plants])
    if np.all(L == L[0]):
        return None
    steps = L / dt
    if np.any(np.abs(steps - np.round(steps)) > 1e-9 * np.maximum(1.0, steps)):
        return None
    n_blocks = -(-P // max(1, int(block)))
    b = -(-P // n_blocks)
    for b0 in range(0, P, b):
        if np.unique(L[b0 : b0 + b]).size * RUN_MIN > min(b, P - b0):
            return None
    order = np.concatenate([b0 + np.argsort(L[b0 : b0 + b], kind="stable") for b0 in range(0, P, b)])
    if np.array_equal(order, np.arange(P)):
        return None
    return order


def _simulate_group(
    loop: Loop,
    modes: ModeSet,
    level: int,
    s: SimulationSettings,
    exc: Excitation,
    full: bool,
    nl_params: np.ndarray | None,
    block: int,
    plants: list[Plant] | None,
    chains: list[list[Nonlinearity]],
    early_stop: EarlyStop | None = None,
    windup: Windup | None = None,
    spaces: dict[int, tuple] | None = None,
    dc_inverses: dict[int, float] | None = None,
    inv: np.ndarray | None = None,
    value_keys: dict[int, Hashable] | None = None,
    costs: bool = True,
    merged: bool = False,
) -> Outcome:
    """One kernel call for candidates sharing a sub-stepping schedule and a chain of operators (``chains``:
    one chain for the whole group, or one per candidate; ``spaces``: the plants' state spaces by id);
    ``windup``: the group's anti-windup. Per-candidate dead times of whole steps: each block's candidates
    run in the order of their dead times (:func:`_delay_order`), the outcome in the group's order (``inv``:
    the candidates' rows in the order run, for the outcome); ``value_keys``: the plants' value keys by id
    (:func:`~fopidlab.sim.plan.plants_facts`); ``merged``: the outcome is one of several that
    :func:`_merge` copies into the population's arrays, so its records stay views of the kernel's
    (samples x candidates) arrays (one copy less: ~4 ms of the bench's P 1000 FOPID call, two groups)."""
    P = len(modes)
    order = None if inv is not None else _delay_order(plants, P, block, s.dt)
    if order is not None:
        back = np.empty_like(order)
        back[order] = np.arange(P)
        return _simulate_group(
            loop, modes.take(order), level, s, exc, full,
            None if nl_params is None else np.asarray(nl_params, dtype=float)[:, order], block,
            [plants[int(i)] for i in order] if plants is not None else None,
            [chains[int(i)] for i in order] if len(chains) == P and P > 1 else chains,
            None if early_stop is None else replace(early_stop, at=np.asarray(early_stop.at)[order]),
            None if windup is None else windup.take(order), spaces, dc_inverses, back, value_keys, costs,
        )  # fmt: skip
    # Blocks of at most ``block`` candidates, balanced so that padding stays below one candidate per block
    # (full records are P x steps, and padded candidates cost as much as real ones).
    n_blocks = -(-P // max(1, int(block)))
    block = -(-P // n_blocks)
    P_pad = -(-P // block) * block
    plant_list = [loop.plant] if plants is None else list(plants)
    L_max = max(float(p.delay) for p in plant_list)
    # what does not depend on the gains is memoized per loop structure (:mod:`fopidlab.sim.plan`)
    sp = signal_plan(exc, level, L_max, s, full)
    full = sp.full
    if spaces is None:
        spaces = {id(p): plant_state_space(p) for p in plant_list}
    pp = plant_plan(plant_list, spaces, sp.hs, s.initial_output, P_pad, dc_inverses, value_keys)
    cp = chain_plan(chains, P_pad)
    real_l, cplx_l = _pack_levels(modes, sp.hs, block, windup)
    dr = np.zeros(P_pad)
    dy = np.zeros(P_pad)
    dr[:P] = modes.d_e
    dy[:P] = modes.d_e + modes.d_y
    # ``chains``: one chain shared by the group, or one per candidate (same operators, own parameters)
    codes = cp.codes
    S = codes.shape[0]
    prm, nls0 = cp.arrays()
    if nl_params is not None:
        prm[:, :, :P] = np.asarray(nl_params, dtype=float).reshape(S, P, N_PARAMS).transpose(0, 2, 1)
    n_rec = sp.n_rec
    rec_y = np.zeros((n_rec, P_pad))
    rec_u = np.zeros((n_rec, P_pad) if full else (1, 1))
    rec_v = np.zeros((n_rec, P_pad) if full else (1, 1))
    out_acc = np.zeros((N_ACC, P_pad))
    out_yfin = np.zeros(P_pad)
    out_status = np.zeros(P_pad, dtype=np.int8)
    uss = pp.steady_control(sp.r_final, exc, s.t_final, P)
    stop_w = np.zeros(4) if early_stop is None else np.array(early_stop.weights, dtype=float)
    stop_at = np.full(P_pad, -np.inf)
    stop_at[:P] = np.inf if early_stop is None else early_stop.at
    if windup is not None and (S == 0 or codes[0] != NL_SATURATION):
        raise ConfigError("controller.anti_windup: needs a saturation right after the controller (the first "
                          "nonlinearity)")  # fmt: skip
    kernel_for_codes(codes)(
        block, float(s.dt), sp.seg_lv, sp.seg_n, sp.seg_r, sp.seg_du, sp.seg_dy, sp.lv_M,
        pp.Phi, pp.G0, pp.G1, pp.Cp, pp.Dp, pp.xp0, pp.Lp, real_l, cplx_l,
        _contig(dr), _contig(dy), codes, prm, nls0, int(sp.stride),
        sp.div_limit, stop_w, stop_at, out_acc, out_yfin, out_status, rec_y, rec_u, rec_v,
        bool(full), sp.seg_rs, sp.seg_rj, sp.noise, sp.t_change,
        0 if windup is None else windup.code, _NO_INPUT, False, uss, *_NO_SAMPLER, bool(costs),
    )  # fmt: skip
    t_rec = sp.t_rec()
    out_acc = out_acc[:, :P]
    status = out_status[:P].copy()
    if costs:
        status[~np.isfinite(out_acc[:6]).all(axis=0)] = STATUS_DIVERGED
    else:
        out_acc = np.full_like(out_acc, np.nan)
    r_final = sp.r_final
    t_change, r_before = sp.t_change, sp.r_before
    if inv is not None:  # (the rows back in the group's order: each array picked, as the copies below)
        pick = {"ise": out_acc[0], "iae": out_acc[1], "itse": out_acc[2], "itae": out_acc[3],
                "y_peak": out_acc[4], "t_peak": out_acc[5], "y_final": out_yfin[:P], "status": status,
                "y_rec": rec_y[:, :P].T, "u_rec": rec_u[:, :P].T if full else None,
                "v_rec": rec_v[:, :P].T if full else None, "ie": out_acc[6], "isu": out_acc[7],
                "iau": out_acc[8], "tvu": out_acc[9], "sat_time": out_acc[10], "u_ss": uss[:P]}  # fmt: skip
        rows: dict[str, Any] = {name: None if x is None else x[inv] for name, x in pick.items()}
        return Outcome(
            t_rec=t_rec,
            reference=r_final,
            r_rec=None if sp.r_rec is None else sp.r_rec.copy(),
            t_change=t_change,
            r_before=r_before,
            **rows,
        )

    def records(rec: np.ndarray) -> np.ndarray:
        return rec[:, :P].T if merged else rec[:, :P].T.copy()

    return Outcome(
        ise=out_acc[0], iae=out_acc[1], itse=out_acc[2], itae=out_acc[3],
        y_peak=out_acc[4], t_peak=out_acc[5], y_final=out_yfin[:P].copy(), status=status,
        t_rec=t_rec, y_rec=records(rec_y), reference=r_final,
        u_rec=records(rec_u) if full else None, v_rec=records(rec_v) if full else None,
        r_rec=None if sp.r_rec is None else sp.r_rec.copy(),
        t_change=t_change, r_before=r_before,
        ie=out_acc[6], isu=out_acc[7], iau=out_acc[8], tvu=out_acc[9], sat_time=out_acc[10],
        u_ss=uss[:P].copy(),
    )  # fmt: skip
