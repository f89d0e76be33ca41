"""Coulomb + viscous friction at the actuator side, simulated by the one engine (no simulator of its own).

A force-in, velocity-out stage with friction sees ``u - Fc sign(y) - b y`` (y its output, the velocity):
the friction is a feedback from the plant's *output* to its input, which an open-loop simulation (the
measured input through a chain and the plant) has no path for. The engine's closed loop has exactly that
path, so the record runs there with the roles swapped::

    r = 0 --(+)--> e = -y --> P(kp = 1) --> [relay M = Fc] --> -Fc sign(y) --(+ d_u = u)--> G_b(s) --> y
            -^                                                                                       |
             '---------------------------------------------------------------------------------------'

* the measured input enters as the engine's input disturbance ``d_u`` (added at the plant, after the dead
  time), held over each sample (ZOH) and shifted by the plant's dead time (``Signal.from_samples`` with
  ``t0 = L`` rounded to the engine's sub-step ``dt / substeps``, where its events must sit: a tenth of a
  sample at the default), so the friction acts on the plant side of the delay, where the moving mass is;
* the Coulomb term is the engine's ideal relay of level Fc behind a unit proportional "controller" on
  ``e = -y``: ``-Fc sign(y)``. At rest with ``|u| < Fc`` the relay switches every sub-step and the output
  chatters about zero with an amplitude of order ``Fc h |G|`` (h the sub-step): the stick phase, to the
  engine's sub-step;
* a Stribeck curve (:class:`fopidlab.models.nonlinearities.Stribeck`: the level falls from the static
  ``Fs = Fc + dF`` at rest to ``Fc`` over the Stribeck velocity ``vs``) takes the relay's place, the same
  loop: ``-sign(y) (Fc + dF exp(-(y / vs)^2))``; at rest it chatters by ``Fs h |G|``;
* the viscous term is linear, so it is folded into the plant exactly: ``G_b = G / (1 + b G)``
  (``num / (den + b num)``).

Any nonlinearity chain of the candidate (a dead zone, a saturation in front of the friction) is applied to
the measured input first (:func:`fopidlab.sim.engine.simulate_open_loop` records its output ``v``). The
independent check is tests/test_diagnosis_friction.py (a fine Euler integration with an explicit stick
rule).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fopidlab import limits
from fopidlab.models.controllers import PID
from fopidlab.models.nonlinearities import Nonlinearity, Relay, Stribeck
from fopidlab.models.plants import Plant, TransferFunctionPlant
from fopidlab.sim.engine import Loop, SimulationSettings, simulate_loops, simulate_open_loop
from fopidlab.sim.excitation import Excitation, Signal


def with_viscous(plant: Plant, b: float) -> TransferFunctionPlant:
    """``G / (1 + b G)`` without the dead time (which the caller applies to the input): the viscous
    feedback ``-b y`` closed around the plant, exactly."""
    num, den = plant.transfer_function()
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    if b:
        den = den + b * np.concatenate([np.zeros(den.size - num.size), num])
    return TransferFunctionPlant(num=[float(c) for c in num], den=[float(c) for c in den])


def _biproper(plant: Plant) -> bool:
    num, den = plant.transfer_function()
    return np.trim_zeros(np.asarray(num, dtype=float), "f").size >= np.asarray(den).size


def friction_outputs(
    loops: Sequence[Loop],
    u: np.ndarray,
    dt: float,
    coulomb: Sequence[float],
    viscous: Sequence[float] | None = None,
    substeps: int = 10,
    stribeck: Sequence[tuple[float, float]] | None = None,
) -> np.ndarray:
    """(P, N): each loop's plant (its dead time, its nonlinearity chain in front) driven by the measured
    input ``u`` (held over each sample of ``dt``) less the friction ``Fc_i sign(y) + b_i y`` of its own
    output, simulated by the engine's closed loop at ``dt / substeps`` (module docstring); given
    ``stribeck`` ((dF_i, vs_i) per loop), a loop with ``dF_i > 0`` sees the Stribeck curve
    ``sign(y) (Fc_i + dF_i exp(-(y / vs_i)^2))`` instead. The record starts at rest. A diverged
    candidate, or one whose plant is biproper, predicts NaN."""
    u = np.ascontiguousarray(u, dtype=float)
    N = u.size
    P = len(loops)
    b = np.zeros(P) if viscous is None else np.asarray(viscous, dtype=float)
    dip = [(0.0, 1.0)] * P if stribeck is None else [(float(a), float(v)) for a, v in stribeck]
    y = np.full((P, N), np.nan)
    settings = SimulationSettings(t_final=(N - 1) * dt, dt=dt / substeps, record_dt=dt)
    # candidates that share the input seen by the plant (dead time, chain) are one batched engine call
    groups: dict[tuple, list[int]] = {}
    for i, lp in enumerate(loops):
        rubs = float(coulomb[i]) > 0 or dip[i][0] > 0
        groups.setdefault((*friction_call(lp, dip[i][0] > 0), rubs), []).append(i)
    for idx_all in groups.values():
        # a biproper plant (force to velocity with a direct feedthrough) closes an algebraic loop with the
        # friction's sign(y), which the engine's loop has no solver for: not simulated (NaN, never named)
        idx = [i for i in idx_all if not _biproper(loops[i].plant)]
        if not idx:
            continue
        lp0 = loops[idx[0]]
        v = u
        if lp0.nonlinearities:
            unit = TransferFunctionPlant(num=[1.0], den=[1.0, 1.0])  # any plant: only the chain's v is used
            v = simulate_open_loop([Loop(unit, nonlinearities=list(lp0.nonlinearities))], u, dt, "zoh").v[0]
        # the engine's events sit on its sub-step grid: the dead time is resolved to dt / substeps
        h = dt / substeps
        exc = Excitation(d_u=Signal.from_samples(v, dt, t0=round(float(lp0.plant.delay) / h) * h))
        # a full record keeps every sub-step: batches within the engine's record limit (a Stribeck grid of
        # 360 candidates on a 2,000-sample record at 40 sub-steps passed it)
        per_call = rows_per_call(N, substeps)
        for k in range(0, len(idx), per_call):
            part = idx[k : k + per_call]
            batch = [
                Loop(with_viscous(loops[i].plant, float(b[i])), PID(kp=1.0), _element(coulomb[i], dip[i]))
                for i in part
            ]
            out = simulate_loops(batch, settings, excitation=exc, full=True, costs=False)  # (the record only)
            yy = out.y_rec[:, :N]
            y[part] = np.where((out.status != 0)[:, None], np.nan, yy)
    return y


def friction_call(loop: Loop, stribeck: bool) -> tuple:
    """What decides the engine call a friction row of :func:`friction_outputs` runs in: the input its plant
    sees (the dead time, the chain of operators and their parameters) and the friction operator (a Stribeck
    curve or the Coulomb relay). A diagnosis merges the rows of one such call from independent fits
    (:meth:`fopidlab.diagnosis.replay.ModelSimulator.merge_groups`)."""
    chain_key = tuple((nl.code, *nl.params()) for nl in loop.nonlinearities)
    return (float(loop.plant.delay), chain_key, stribeck)


def rows_per_call(n_samples: int, substeps: int) -> int:
    """The most friction rows of one engine call on a record of ``n_samples`` (each keeps its full record of
    every sub-step, within the engine's record limit)."""
    return max(1, limits.current().record_samples // ((n_samples - 1) * substeps + 1))


def _element(fc: float, dip: tuple[float, float]) -> list[Nonlinearity]:
    """The loop's friction operator on ``e = -y``: the ideal relay of level ``fc`` (Coulomb), the Stribeck
    curve where its excess static level ``dip[0]`` is positive, nothing without friction."""
    dF, vs = dip
    level = max(float(fc), 0.0)
    if dF > 0:
        return [Stribeck(Fc=level, Fs=level + float(dF), vs=max(float(vs), 1e-12))]
    return [Relay(M=float(fc))] if fc > 0 else []
