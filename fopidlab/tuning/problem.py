"""The tuning problem as the optimisers see it: a population in, objective (and violation) out, in one batch.

:class:`TuningProblem` evaluates a population of controller parameter vectors on a loop -- or on every member
of a plant family (:mod:`fopidlab.tuning.family`) -- with a cost (any registered or composite cost) and
explicit constraints (:mod:`fopidlab.tuning.constraints`):

1. the frequency-domain constraints (Ms, Mt, PM, GM) of all candidates x members in one vectorised pass
   (:func:`fopidlab.analysis.batch_margins.batch_margins`, exact loop gain);
2. one :func:`~fopidlab.sim.engine.simulate` call for all candidates x members (per-candidate plants and
   nonlinearity chains), the cost per member aggregated (``mean``, ``worst``, ``cvar``), the time-domain
   constraints per member, all violations summed;
3. ``(P,)`` objectives without constraints, else ``(P, 2)`` (objective, total violation): the optimiser base
   class ranks those by Deb's feasibility rule (:func:`fopidlab.tuning.optimizers.optimizer.feasibility_key`).

Early stop, exact. The optimisers send per candidate a cutoff (a feasibility key) at or above which its value
does not matter. (a) A candidate whose frequency-domain violation alone already puts its key at or above the
cutoff is not simulated at all (its pair: the penalty and that violation). (b) For an objective-level cutoff c
(below ``INFEASIBLE``) and an integral cost, each member's simulation stops once its running cost passes
``c`` (``worst``: the maximum is then >= c) or ``M c`` (``mean``, ``cvar``: both are >= the mean, which is
then >= c since costs are >= 0); a stopped candidate's pair has an objective >= c, and any violation keeps the
key above c too, so what the optimiser decides is unchanged (tested against runs without cutoffs).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from fopidlab.sim.engine import EarlyStop, Loop, SimulationSettings, simulate
from fopidlab.tuning.constraints import Constraints
from fopidlab.tuning.costs import Cost
from fopidlab.tuning.family import aggregate
from fopidlab.tuning.optimizers.optimizer import INFEASIBLE, StoppableCost, feasibility_key

__all__ = ["TuningProblem", "MemberEvaluation", "TIME_OFFSET_BASE", "costs_only_settings"]

#: the integral a time offset adds to each time-weighted cost: int (t + t0) e^2 = ITSE + t0 ISE, same for |e|
TIME_OFFSET_BASE = {"ITSE": "ise", "ITAE": "iae"}


def costs_only_settings(
    settings: SimulationSettings, cost: Cost, record_needed: bool = False
) -> SimulationSettings:
    """``settings`` for a tuning call whose outcome is read by ``cost`` alone: a cost that is a sum of the
    kernel's error integrals (:meth:`Cost.integral_weights`, what early stop relies on too) and reads neither
    the output record nor step specs gets a record of two points instead of ``record_points`` (a P = 300 PID
    call spent ~12 % of its time allocating, filling and transposing the unread 2,001-point record). The
    accumulators do not depend on the record's grid, so the costs are the same bits. ``record_needed``
    (:attr:`Constraints.needs_record`: a constraint on a step spec or a record-reading cost) or a
    ``record_dt``: unchanged."""
    if record_needed or cost.needs_record or cost.needs_specs or settings.record_dt is not None:
        return settings
    if cost.integral_weights() is None:
        return settings
    return replace(settings, record_points=1)


@dataclass
class MemberEvaluation:
    """Per candidate and member (P, M): the cost, and the violation summed over the constraints."""

    cost: np.ndarray
    violation: np.ndarray


@dataclass
class TuningProblem:
    """One vectorised evaluation of a population (module docstring). ``members``: the family's loops (None:
    the loop alone); ``aggregate`` / ``alpha``: how member costs combine."""

    loop: Loop
    settings: SimulationSettings
    cost: Cost
    time_offset: float = 0.0
    constraints: Constraints = field(default_factory=Constraints)
    members: list[Loop] | None = None
    aggregate: str = "worst"
    alpha: float = 0.0

    @property
    def loops(self) -> list[Loop]:
        return [self.loop] if not self.members else list(self.members)

    @property
    def constrained(self) -> bool:
        return bool(self.constraints)

    def stop_weights(self) -> tuple[float, float, float, float] | None:
        """The accumulator weights of the cost with its time offset, or None (no early stop)."""
        w = self.cost.integral_weights()
        if w is None or self.time_offset < 0.0:
            return None
        base = TIME_OFFSET_BASE.get(self.cost.name) if self.time_offset else None
        if base is None:
            return w
        out = list(w)
        out[("ise", "iae", "itse", "itae").index(base)] += self.time_offset
        return (out[0], out[1], out[2], out[3])

    def as_cost(self) -> StoppableCost:
        """The optimisers' cost: always a :class:`StoppableCost` (the cutoffs also skip candidates that the
        frequency-domain constraints already rule out)."""
        return StoppableCost(self.__call__)

    # ------------------------------------------------------------------------------------------------
    def frequency_violation(self, thetas: np.ndarray) -> np.ndarray:
        """(P, M): the frequency-domain violations of every candidate on every member (one batch)."""
        P, loops = thetas.shape[0], self.loops
        if not self.constraints.frequency:
            return np.zeros((P, len(loops)))
        rep = np.repeat(thetas, len(loops), axis=0)
        plants = [lp.plant for lp in loops] * P
        return self.constraints.frequency_violation(self.loop.controller, rep, plants).reshape(P, -1)

    def simulate_members(self, thetas: np.ndarray, stop_at: np.ndarray | None = None) -> MemberEvaluation:
        """(P, M) costs (penalised) and time-domain violations; ``stop_at`` (P,) a per-member stop level."""
        P, loops = thetas.shape[0], self.loops
        M = len(loops)
        weights = self.stop_weights()
        stop = None
        if stop_at is not None and weights is not None and np.any(np.isfinite(stop_at)):
            c = np.repeat(np.asarray(stop_at, dtype=float), M)
            stop = EarlyStop(weights, c + 1e-12 * np.abs(c))
        rep = np.repeat(thetas, M, axis=0)
        settings = costs_only_settings(self.settings, self.cost, self.constraints.needs_record)
        if M == 1:
            out = simulate(self.loop, rep, settings, early_stop=stop)
        else:
            same_chain = all(lp.nonlinearities is loops[0].nonlinearities for lp in loops)
            out = simulate(
                loops[0], rep, settings, plants=[lp.plant for lp in loops] * P,
                chains=None if same_chain else [lp.nonlinearities for lp in loops] * P, early_stop=stop,
            )  # fmt: skip
        base = TIME_OFFSET_BASE.get(self.cost.name) if self.time_offset else None
        if base is not None:
            attr = self.cost.name.lower()
            out = replace(out, **{attr: getattr(out, attr) + self.time_offset * getattr(out, base)})
        cost = self.cost(out).reshape(P, M)
        v = np.zeros((P, M))
        if self.constraints.time:
            v = self.constraints.time_violation(out).reshape(P, M)
        return MemberEvaluation(cost, v)

    def evaluate_members(self, thetas: np.ndarray) -> MemberEvaluation:
        """Every candidate on every member, exactly (no early stop): for reports."""
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        ev = self.simulate_members(thetas)
        return MemberEvaluation(ev.cost, ev.violation + self.frequency_violation(thetas))

    def __call__(self, thetas: np.ndarray, cutoff: np.ndarray | None = None) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        P, M = thetas.shape[0], len(self.loops)
        v = self.frequency_violation(thetas).sum(axis=1)
        cut = np.full(P, np.inf) if cutoff is None else np.asarray(cutoff, dtype=float)
        skip = (v > 0.0) & (feasibility_key(np.zeros(P), v) >= cut) if self.constrained else np.zeros(P, bool)
        obj = np.full(P, self.cost.penalty)
        rows = np.flatnonzero(~skip)
        if rows.size:
            level = np.where(cut[rows] < INFEASIBLE, cut[rows], np.inf)
            if self.aggregate != "worst" and M > 1:
                level = level * M
            ev = self.simulate_members(thetas[rows], level)
            obj[rows] = aggregate(ev.cost, self.aggregate, self.alpha) if M > 1 else ev.cost[:, 0]
            v[rows] += ev.violation.sum(axis=1)
        if not self.constrained:
            return obj
        return np.column_stack([obj, v])
