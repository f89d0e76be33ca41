"""The engine's data types and constants: what a loop is (:class:`Loop`), how it is simulated
(:class:`SimulationSettings`, :class:`EarlyStop`) and what comes back (:class:`Outcome`,
:class:`OpenLoopOutcome`), plus the paper defaults and the status codes.

Kept apart from the kernel and the front ends so that every layer of :mod:`fopidlab.sim` can import them
without a circle; :mod:`fopidlab.sim.engine` re-exports every public name.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from fopidlab.models.controllers import Controller, NoController
from fopidlab.models.nonlinearities import (
    Nonlinearity,
)
from fopidlab.models.plants import Plant
from fopidlab.sim.excitation import Excitation

#: Paper defaults that neither paper states (Dakua & Pati give no horizon, solver or step). Chosen here, used
#: everywhere a config leaves them out: unit step, 20 s horizon (every Table 7 / Table 10 response has settled
#: by then), 1 ms step (converged, see the module docstring and tests/test_simulation.py).
DEFAULT_T_FINAL = 20.0
DEFAULT_DT = 1e-3
DEFAULT_AMPLITUDE = 1.0

#: During a transient every non-decayed controller mode has rate * sub-step <= FINE_RATE_STEP: the plant then
#: sees the derivative kick through a trapezoid whose relative area error is ~FINE_RATE_STEP^2/12.
FINE_RATE_STEP = 0.04

STATUS_OK = 0
STATUS_DIVERGED = 1
#: rows of the kernel's accumulators: ISE, IAE, ITSE, ITAE, peak, peak time, IE, ISU, IAU, TVU, sat_time
N_ACC = 11
STATUS_STOPPED = -1  # stopped early (EarlyStop): partial integrals past its bound; not a failure

_FASTMATH = {"contract", "arcp", "nsz"}  # FMA contraction; no 'nnan'/'ninf' so divergence checks stay valid
_NO_INPUT = np.zeros(0)  # the kernel's measured input of a closed loop: none (the feedback path closed)
_NO_SAMPLER = (np.zeros((0, 1)), 1, np.zeros(5), np.zeros((2, 1)))  # a continuous loop's cw, c_sub, c_prm, Hs


@dataclass
class SimulationSettings:
    t_final: float = DEFAULT_T_FINAL
    dt: float = DEFAULT_DT
    reference: str = "step"  # "step" | "zero"; an explicit Excitation given to simulate() overrides it
    amplitude: float = DEFAULT_AMPLITUDE
    initial_output: float = 0.0
    substeps: int = 0  # fine-phase sub-steps per dt; 0 = automatic
    record_points: int = 2000  # decimated record length when only costs are asked for
    #: a candidate diverged once |y| > divergence_limit * the excitation's scale (see divergence_bound)
    divergence_limit: float = 1e6
    record_dt: float | None = None  # per-sample records of y, u, v every record_dt (a multiple of dt)
    #: the loop's inputs when they are more than a step at t = 0 (a config's reference, disturbances, noise)
    inputs: Excitation | None = None

    @property
    def r(self) -> float:
        return self.amplitude if self.reference == "step" else 0.0

    @property
    def disturbances(self) -> list[dict[str, Any]]:
        """The disturbance steps of ``inputs`` as a config gives them: ``{at, time, amplitude}``."""
        if self.inputs is None:
            return []
        out = []
        for at, sig in (("input", self.inputs.d_u), ("output", self.inputs.d_y)):
            steps = np.diff(np.concatenate([[sig.initial], sig.values]))
            out += [
                {"at": at, "time": float(t), "amplitude": float(a)}
                for t, a in zip(sig.times, steps, strict=True)
            ]
        return out

    @property
    def noise(self) -> dict[str, Any] | None:
        """The measurement noise of ``inputs`` as a config gives it: ``{std, seed}``, or None."""
        n = None if self.inputs is None else self.inputs.noise
        return None if n is None else {"std": n.std, "seed": n.seed}

    def excitation(self) -> Excitation:
        """The settings' own excitation: ``inputs`` if given, else a step of ``amplitude`` at t = 0, or none
        (``reference: zero``)."""
        if self.inputs is not None:
            return self.inputs
        return Excitation.step(self.amplitude) if self.reference == "step" else Excitation()


@dataclass
class Loop:
    plant: Plant
    controller: Controller = field(default_factory=NoController)
    nonlinearities: list[Nonlinearity] = field(default_factory=list)


@dataclass(frozen=True)
class EarlyStop:
    """Stop simulating candidate i once ``weights . (ise, iae, itse, itae)`` so far exceeds ``at[i]``.

    Why: a tuning optimiser needs a candidate's exact cost only below a cutoff (see
    :meth:`fopidlab.tuning.optimizers.base.Optimizer.cutoff`), and with nonnegative weights the running
    integrals only grow, so once past ``at[i]`` the final value is too: the candidate is frozen (as a diverged
    one), its status is :data:`STATUS_STOPPED`, its integrals are the partial ones, and a block whose
    candidates have all stopped (or diverged) ends there. Checked every 128 steps (64 for a sampled
    controller), and only where no reference or output-disturbance jump is still to come (a jump's
    trapezoid correction can lower the integrals).
    """

    weights: tuple[float, float, float, float]
    at: np.ndarray  # (P,)

    def __post_init__(self) -> None:
        if len(self.weights) != 4 or min(self.weights) < 0.0 or not np.all(np.isfinite(self.weights)):
            raise ValueError("EarlyStop.weights: four finite nonnegative weights of ise, iae, itse, itae")


#: the effort fields of :class:`Outcome` (each (P,)):
#:
#: * ``ie``: the integral of e = r - y (signed; |ie| is IE), on the costs' clock (from the reference change);
#: * ``isu``: the integral of u^2; ``iau``: of |u - u_ss|; ``tvu``: the total variation of u, the sum of
#:   |u_k - u_(k-1)| over the simulated grid (sub-steps, the jump from rest at t = 0 and every jump at an
#:   event included); ``sat_time``: the time during which a saturation stage of the nonlinearity chain clips
#:   its input (0 without one); all four over the whole horizon [0, t_final];
#: * ``u_ss``: the loop's steady-state control, u_ss = (r_f - d_y,f) / G(0) - d_u,f from the excitation's
#:   final values and the plant's DC gain G(0) (1/G(0) = 0 for an integrating plant, so u_ss = -d_u,f; 0
#:   for a plant with G(0) = 0, which has no steady state). The linear loop's value: a nonlinearity chain is
#:   not inverted (a backlash's or a dead zone's steady state is not unique).
#:
#: u is the controller's output (before the nonlinearities, ``u_rec``), the command the effort is asked of.
EFFORT_FIELDS = ("ie", "isu", "iau", "tvu", "sat_time", "u_ss")


@dataclass
class Outcome:
    """Costs and summaries of a population's responses (arrays of shape (P,) unless stated)."""

    ise: np.ndarray
    iae: np.ndarray
    itse: np.ndarray
    itae: np.ndarray
    y_peak: np.ndarray
    t_peak: np.ndarray
    y_final: np.ndarray
    status: np.ndarray
    t_rec: np.ndarray  # (n,)
    y_rec: np.ndarray  # (P, n)
    reference: float  # the reference at the end of the horizon (the step amplitude for a step)
    u_rec: np.ndarray | None = None  # (P, n), full records only
    v_rec: np.ndarray | None = None
    r_rec: np.ndarray | None = None  # (n,), the reference at the record samples (right limits)
    #: when the reference first changes and its value before: the costs are measured from t_change (with
    #: time t - t_change), the step specifications from the change (fopidlab.sim.specs.change_info)
    t_change: float = 0.0
    r_before: float = 0.0
    #: effort and error integrals per candidate, at the full resolution (both limits at a jump), see
    #: :data:`EFFORT_FIELDS`; NaN where a path does not compute them
    ie: np.ndarray = field(default_factory=lambda: np.zeros(0))
    isu: np.ndarray = field(default_factory=lambda: np.zeros(0))
    iau: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tvu: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sat_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    u_ss: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        P = np.shape(self.ise)[0] if np.ndim(self.ise) else 0
        for name in EFFORT_FIELDS:  # an Outcome built without them (a test's, an old caller's): NaN
            if np.size(getattr(self, name)) != P:
                setattr(self, name, np.full(P, np.nan))

    @property
    def e_rec(self) -> np.ndarray:
        return (self.reference if self.r_rec is None else self.r_rec) - self.y_rec


@dataclass
class OpenLoopOutcome:
    """Open-loop records, (P, N): the plant output y and the nonlinearity chain's output v at the samples."""

    t: np.ndarray
    y: np.ndarray
    v: np.ndarray


def divergence_bound(s: SimulationSettings, excitation: Excitation, input_scale: float = 0.0) -> float:
    """The |y| beyond which a candidate counts as diverged: ``divergence_limit`` times the loop's excitation
    scale, the largest of 1, |r|, |d_u|, |d_y| and ``input_scale``.

    Relative, so that a loop and the same loop driven 1e7 times harder (a linear loop scales exactly) get
    the same verdict; the floor 1 keeps the absolute 1e6 of every unit-scale loop (all verdicts before this
    rule are unchanged). The initial output is a state, not an excitation: a trajectory growing from it is
    measured against the same bound (a loop started at y0 = 3000 beyond its unstable limit cycle is flagged
    once it passes 1e6, tests/test_describing.py)."""
    scale = max(1.0, excitation.scale(s.t_final), abs(input_scale))
    return float(s.divergence_limit) * scale


def rows_by_key(keys: Sequence[Hashable]) -> list[np.ndarray]:
    """The row indices of each distinct key, in the order the keys first appear: the population's groups
    that share one kernel call (a chain of operators, a sub-step level)."""
    return [np.array([i for i, k in enumerate(keys) if k == key]) for key in dict.fromkeys(keys)]


def group_inputs(
    rows: np.ndarray,
    loop: Loop,
    nl_params: np.ndarray | None,
    plants: Sequence[Plant] | None,
    chains: Sequence[Sequence[Nonlinearity]] | None,
    early_stop: EarlyStop | None,
) -> tuple[np.ndarray | None, list[Plant] | None, list[list[Nonlinearity]], EarlyStop | None]:
    """The per-candidate inputs of one group's rows (:func:`rows_by_key`): nonlinearity parameters,
    plants, chains (the loop's own when none is given) and early-stop times."""
    return (
        None if nl_params is None else np.asarray(nl_params, dtype=float)[:, rows],
        None if plants is None else [plants[int(i)] for i in rows],
        [list(loop.nonlinearities)] if chains is None else [list(chains[int(i)]) for i in rows],
        None if early_stop is None else replace(early_stop, at=np.asarray(early_stop.at)[rows]),
    )


def _merge(parts: list[Outcome], groups: list[np.ndarray], P: int) -> Outcome:
    """Reassemble the outcomes of candidate groups in the population's order."""
    out: dict[str, Any] = {"t_change": parts[0].t_change, "r_before": parts[0].r_before}
    for name in (
        "ise",
        "iae",
        "itse",
        "itae",
        "y_peak",
        "t_peak",
        "y_final",
        "status",
        "y_rec",
        "u_rec",
        "v_rec",
        *EFFORT_FIELDS,
    ):
        first = getattr(parts[0], name)
        if first is None:
            out[name] = None
            continue
        arr = np.empty((P, *first.shape[1:]), dtype=first.dtype)
        for part, rows in zip(parts, groups, strict=True):
            arr[rows] = getattr(part, name)
        out[name] = arr
    return Outcome(t_rec=parts[0].t_rec, reference=parts[0].reference, r_rec=parts[0].r_rec, **out)
