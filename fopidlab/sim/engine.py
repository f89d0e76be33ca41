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

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, cast

import numba
import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.limits import check_simulation
from fopidlab.models.controllers import Controller, ModeSet, NoController
from fopidlab.models.discretization import (
    delayed_input_weights,
    foh_matrices,
    foh_modal,
    modal_basis,
    mode_coefficients,
    phi12,
    split_delay,
)
from fopidlab.models.nonlinearities import (
    N_PARAMS,
    NL_BACKLASH,
    NL_DEAD_ZONE,
    NL_QUANTIZER,
    NL_RELAY,
    NL_SATURATION,
    Nonlinearity,
    kernel_for,
    nl_step_scalar,
    rebind_globals,
)
from fopidlab.models.plants import Plant
from fopidlab.sim.excitation import Excitation, Signal

if TYPE_CHECKING:
    from fopidlab.models.discrete import DiscreteFOPID

# foh_matrices, mode_coefficients and phi12 live in fopidlab.models.discretization; re-exported for old
# imports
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


# --------------------------------------------------------------------------------------------------------
# The kernels
# --------------------------------------------------------------------------------------------------------


@numba.njit(cache=True, fastmath=False)
def _round(x, scale):
    """Round half away from zero at 1/scale (scale <= 0: no rounding), as C's round(x * s) / s."""
    if scale <= 0.0:
        return x
    a = math.floor(abs(x) * scale + 0.5) / scale
    return a if x >= 0.0 else -a


@numba.njit(cache=True, fastmath=_FASTMATH)
def _nl_stage(code, prm, v, state, nb):
    """Apply one nonlinearity (parameters ``prm``, shape (N_PARAMS, nb)) to a block in place. The dispatch on
    a builtin ``code`` is hoisted out of the loop and each loop calls the single operator definition with a
    literal code, so every loop is branch-free and vectorizes; any other code goes through the per-sample
    dispatch (NaN for an unknown code, the plug-in's operator in :func:`kernel_for_codes`'s variant)."""
    if code == NL_BACKLASH:
        for j in range(nb):
            v[j], state[j] = nl_step_scalar(
                NL_BACKLASH, prm[0, j], prm[1, j], prm[2, j], prm[3, j], v[j], state[j]
            )
    elif code == NL_SATURATION:
        for j in range(nb):
            v[j], state[j] = nl_step_scalar(
                NL_SATURATION, prm[0, j], prm[1, j], prm[2, j], prm[3, j], v[j], state[j]
            )
    elif code == NL_DEAD_ZONE:
        for j in range(nb):
            v[j], state[j] = nl_step_scalar(
                NL_DEAD_ZONE, prm[0, j], prm[1, j], prm[2, j], prm[3, j], v[j], state[j]
            )
    elif code == NL_RELAY:
        for j in range(nb):
            v[j], state[j] = nl_step_scalar(
                NL_RELAY, prm[0, j], prm[1, j], prm[2, j], prm[3, j], v[j], state[j]
            )
    elif code == NL_QUANTIZER:
        for j in range(nb):
            v[j], state[j] = nl_step_scalar(
                NL_QUANTIZER, prm[0, j], prm[1, j], prm[2, j], prm[3, j], v[j], state[j]
            )
    else:
        for j in range(nb):
            v[j], state[j] = nl_step_scalar(code, prm[0, j], prm[1, j], prm[2, j], prm[3, j], v[j], state[j])


@numba.njit(cache=True, fastmath=_FASTMATH)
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


@numba.njit(cache=True, fastmath=_FASTMATH)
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


@numba.njit(cache=True, fastmath=_FASTMATH)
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


@numba.njit(cache=True, fastmath=_FASTMATH)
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
    for j in range(nb):
        ynew[j] = Dp * w1[j]
    for i in range(n):
        ci = Cp[i]
        for j in range(nb):
            xp[i, j] = xtmp[i, j]
            ynew[j] += ci * xtmp[i, j]


@numba.njit(cache=True, fastmath=_FASTMATH)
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


@numba.njit(cache=True, fastmath=_FASTMATH)
def _plant_each1(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0):
    """:func:`plant_step_each` of first-order strictly proper plants in one pass (the nest's arithmetic)."""
    for j in range(nb):
        c = b0 + j
        wa = w0[j]
        wb = w1[j]
        t0 = G0[0, c] * wa + G1[0, c] * wb
        t0 += Phi[0, 0, c] * xp[0, j]
        xp[0, j] = t0
        yy = 0.0 * wb
        yy += Cp[0, c] * t0
        ynew[j] = yy


@numba.njit(cache=True, fastmath=_FASTMATH)
def _plant_each2(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0):
    """:func:`plant_step_each` of second-order strictly proper plants in one pass (the nest's arithmetic)."""
    for j in range(nb):
        c = b0 + j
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


@numba.njit(cache=True, fastmath=_FASTMATH)
def _plant_each3(Phi, G0, G1, Cp, xp, w0, w1, ynew, nb, b0):
    """:func:`plant_step_each` of third-order strictly proper plants in one pass (the nest's arithmetic)."""
    for j in range(nb):
        c = b0 + j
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


@numba.njit(cache=True, fastmath=_FASTMATH)
def _plant_step_c(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, fused):
    """:func:`plant_step` for plants that share Phi, G0, G1 (the same A and B: plants that differ in their
    gain or zeros) with C and D per candidate (``Cp`` (n, P), ``Dp`` (P,), the block at ``b0``): the
    per-candidate nest's arithmetic in its order, so its bits, with the shared coefficients in registers.
    ``fused``: third order and D = 0, one pass."""
    if fused and n == 3:
        p00, p01, p02 = Phi[0, 0], Phi[0, 1], Phi[0, 2]
        p10, p11, p12 = Phi[1, 0], Phi[1, 1], Phi[1, 2]
        p20, p21, p22 = Phi[2, 0], Phi[2, 1], Phi[2, 2]
        a0, a1, a2 = G0[0], G0[1], G0[2]
        g0, g1, g2 = G1[0], G1[1], G1[2]
        for j in range(nb):
            c = b0 + j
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
    for j in range(nb):
        ynew[j] = Dp[b0 + j] * w1[j]
    for i in range(n):
        for j in range(nb):
            xp[i, j] = xtmp[i, j]
            ynew[j] += Cp[i, b0 + j] * xtmp[i, j]


@numba.njit(cache=True, fastmath=_FASTMATH)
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


@numba.njit(cache=True, fastmath=_FASTMATH)
def _record(rec_y, rec_u, rec_v, kidx, per, cand, y, u, v, nb, full):
    """Store the block's y (and u, v for full records) when sample ``kidx`` of the active grid is record
    sample ``kidx / per`` (lane j holds candidate ``cand[j]``)."""
    if kidx % per == 0:
        rec_index = kidx // per
        if rec_index < rec_y.shape[0]:
            for j in range(nb):
                rec_y[rec_index, cand[j]] = y[j]
            if full:
                for j in range(nb):
                    rec_u[rec_index, cand[j]] = u[j]
                    rec_v[rec_index, cand[j]] = v[j]


@numba.njit(cache=True)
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


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def _write_lane(j, cand, acc, y, alive, stopped, out_acc, out_yfin, out_status):
    """A lane's outputs into its candidate's column (status 0 live, 1 diverged, -1 stopped early)."""
    for a in range(acc.shape[0]):
        out_acc[a, cand[j]] = acc[a, j]
    out_yfin[cand[j]] = y[j]
    out_status[cand[j]] = 0 if alive[j] else (-1 if stopped[j] else 1)


@numba.njit(cache=True, fastmath=_FASTMATH)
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


@numba.njit(cache=True, fastmath=_FASTMATH)
def _read_delayed_each(ring, jring, jflag, R, kidx, Di_b, f_b, w0, w1, nb, ahead):
    """The delayed plant inputs w0 = w(t_k - L_j), w1 = w(t_k+1 - L_j) for candidates with their own dead
    times (the shared-delay read of :func:`_kernel`, candidate by candidate; left limit before a jump).
    ``ahead``: the sample at t_k+1 is in the history already (the open loop). The slots are offsets from the
    current one (no integer division per candidate: 0 <= Di < R)."""
    sk = kidx % R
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
        w0[j] = (1.0 - fj) * a0 + fj * ring[sm, j]
        if Dj >= 1 or ahead:
            s1 = s0 + 1 if s0 + 1 < R else 0
            a1 = ring[s1, j]
            if jflag[s1]:
                a1 -= jring[s1, j]
            w1[j] = (1.0 - fj) * a1 + fj * ring[s0, j]
        else:  # dead time shorter than one step: hold the latest sample (first-order)
            w1[j] = ring[sk, j]


@numba.njit(cache=True, fastmath=_FASTMATH)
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


@numba.njit(cache=True, fastmath=_FASTMATH)
def noise_at(noise, k_c, kk, Mq):
    """The noise at sub-step ``kk`` of a segment starting at sample ``k_c`` (``Mq`` sub-steps per sample),
    linear between the samples."""
    i = k_c + kk // Mq
    fr = (kk % Mq) / Mq
    return noise[i] if fr == 0.0 else noise[i] + fr * (noise[i + 1] - noise[i])


@numba.njit(cache=True, fastmath=_FASTMATH)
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


@numba.njit(cache=True, fastmath=_FASTMATH)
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


@numba.njit(cache=True, fastmath=False)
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


@numba.njit(cache=True, fastmath=False)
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


@numba.njit(cache=True, fastmath=False)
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


@numba.njit(cache=True, fastmath=_FASTMATH)
def _kernel(
    block, dt, seg_lv, seg_n, seg_r, seg_du, seg_dy, lv_M,
    Phi_l, G0_l, G1_l, Cp, Dp, xp0, Lp, real_l, cplx_l,
    dr, dy, codes, prm, nls0, rec_stride, div_limit, stop_w, stop_at,
    out_acc, out_yfin, out_status, rec_y, rec_u, rec_v, full,
    seg_rs, seg_rj, noise, t_c0, aw_mode, u_in, u_held, uss, cw, c_sub, c_prm, Hs,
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
    limit at its end, the record holds y(t^-) (see the sampled-data section below)."""
    P = dr.shape[0]
    nw = cw.shape[0]
    sampled = nw > 0
    # divergence (and early stop) checked every 128 steps, every 64 for a sampled controller (its steps are
    # samples: a loop of gains 50 on the S&B incubator overflows within 128 of them)
    check_mask = 63 if sampled else 127
    fused_each = 1 <= Phi_l.shape[1] <= 3  # per-candidate plants: one fused pass if all strictly proper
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
    Mr = real_l.shape[3]
    Mc = cplx_l.shape[4]
    S = codes.shape[0]
    nseg = seg_lv.shape[0]
    nlv = lv_M.shape[0]
    Lmax = 0.0
    for j in range(Lp.shape[0]):
        Lmax = max(Lmax, Lp[j])
    # ring of the plant-input history per level: it always holds the last L + 3 dt (what any level reads and
    # any re-grid needs), with room to spare for the samples written since
    R_l = np.empty(nlv, dtype=np.int64)
    F_l = np.empty(nlv, dtype=np.int64)
    Rmax = 2
    for a in range(nlv):
        hl = dt / lv_M[a]
        F_l[a] = int(math.ceil((Lmax + 3.0 * dt) / hl)) + 2
        R_l[a] = int(math.ceil((Lmax + 5.0 * dt) / hl)) + 4
        Rmax = max(Rmax, R_l[a])
    n_total = 0
    for q in range(nseg):
        n_total += seg_n[q] * lv_M[seg_lv[q]]
    nb = block  # arrays are padded to whole blocks; padding candidates are inert
    xp = np.empty((n, nb))
    xtmp = np.empty((n, nb))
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
                        _nl_stage(NL_SATURATION, prm_b[s], v, nls[s], nb)
                        for j in range(nb):
                            if v[j] != v_in[j]:
                                clip[j] = 1.0
                    else:
                        _nl_stage(codes[s], prm_b[s], v, nls[s], nb)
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
            for kk in range(nsteps):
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
                                _nl_stage(NL_SATURATION, prm_b[s], v, nls[s], nb)
                                for j in range(nb):
                                    if v[j] != v_in[j]:
                                        clip[j] = 1.0
                            else:
                                _nl_stage(codes[s], prm_b[s], v, nls[s], nb)
                        if kidx == 0 and full:  # the command held from t = 0 on
                            for j in range(nb):
                                rec_u[0, cand[j]] = u[j]
                                rec_v[0, cand[j]] = v[j]
                    # -- the held input behind the dead time: v[k - Di - 1] on the step's first part,
                    # v[k - Di] on the rest (the split ZOH pair G0, G1 of delayed_input_weights)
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
                    # the output at the step's start, its right limit (a biproper plant's jumps with u)
                    _sampled_output(ys, w0, w1, Hs, Cp, xp, c_y0, dyo, each, b0, n, nb)
                    if du != 0.0:
                        for j in range(nb):
                            w0[j] += du
                            w1[j] += du
                    if each:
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
                            _nl_stage(codes[s], prm_b[s], v, nls[s], nb)
                        _store_input(ring, jring, jflag, R, kidx + 1, v, held, nb)
                    # -- delayed plant inputs w(t_k - L), w(t_k+1 - L) from the ring buffer (linear
                    # interpolation)
                    # At a jump (flagged sample) a step *ending* there uses the left limit, a step *starting*
                    # there the right limit, so the jump is not smeared into a ramp over the preceding step.
                    if each_delay:
                        _read_delayed_each(ring, jring, jflag, R, kidx, Di_b, f_b, w0, w1, nb, n_in > 0)
                    else:
                        i0 = kidx - Di
                        s0 = i0 % R
                        s0m = (i0 - 1) % R
                        jump0 = jflag[s0] and f > 0.0
                        if Di >= 1 or n_in > 0:  # both reads in one pass (the jump tests are per step)
                            s1 = (i0 + 1) % R
                            jump1 = jflag[s1]
                            for j in range(nb):
                                a0 = ring[s0, j]
                                if jump0:
                                    a0 = a0 - jring[s0, j]
                                a1 = ring[s1, j]
                                if jump1:
                                    a1 = a1 - jring[s1, j]
                                w0[j] = (1.0 - f) * a0 + f * ring[s0m, j]
                                w1[j] = (1.0 - f) * a1 + f * ring[s0, j]
                        else:  # dead time under one step: hold the latest sample (first-order accurate)
                            sk = kidx % R
                            for j in range(nb):
                                a0 = ring[s0, j]
                                if jump0:
                                    a0 = a0 - jring[s0, j]
                                w0[j] = (1.0 - f) * a0 + f * ring[s0m, j]
                                w1[j] = ring[sk, j]
                    if du != 0.0:  # input disturbance at the plant: held over the step, exact through G0 + G1
                        for j in range(nb):
                            w0[j] += du
                            w1[j] += du
                    # -- plant
                    if each:
                        _plant_step_each(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, fused_each)
                    elif each_c:
                        _plant_step_c(Phi1, G01, G11, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, b0, fused_each)
                    else:
                        plant_step(Phi1, G01, G11, Cp1, Dp1, xp, xtmp, w0, w1, ynew, n, nb)
                    if dyo != 0.0:
                        for j in range(nb):
                            ynew[j] += dyo
                    # -- controller modes: z[k+1] = a z[k] + g y[k] + b_r r; u = sum Re z + sum(b1) y[k+1]
                    # + ...
                    # (two modes per pass over the block, u and y moving once for both; the first pass also
                    # starts u from its direct terms)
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
                                _nl_stage(NL_SATURATION, prm_b[s], v, nls[s], nb)
                                for j in range(nb):
                                    if v[j] != v_in[j]:
                                        clip[j] = 1.0
                            else:
                                _nl_stage(codes[s], prm_b[s], v, nls[s], nb)
                    kidx += 1
                    slot = kidx % R
                    jflag[slot] = held
                    for j in range(nb):
                        ring[slot, j] = v[j]
                        yj = ynew[j]
                        y[j] = yj
                        e = r_k1 - yj
                        e2 = e * e
                        ea = abs(e)
                        acc[0, j] += wgt * e2
                        acc[1, j] += wgt * ea
                        acc[2, j] += wgt * t_w * e2
                        acc[3, j] += wgt * t_w * ea
                        if yj > acc[4, j]:
                            acc[4, j] = yj
                            acc[5, j] = t_new
                        # effort (a pass of its own would cost a second sweep of the block)
                        acc[6, j] += wgt * e
                        uj = u[j]
                        acc[7, j] += w_all * (uj * uj)
                        acc[8, j] += w_all * abs(uj - ussb[j])
                        acc[9, j] += abs(uj - u_last[j])
                        u_last[j] = uj
                        acc[10, j] += w_all * clip[j]
                # -- record (on the coarse grid)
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
                            for i in range(n):
                                xp[i, j] = 0.0
                            for m in range(Mr):
                                xr[m, j] = 0.0
                            for m in range(Mc):
                                xcr[m, j] = 0.0
                                xci[m, j] = 0.0
                            for a in range(Rmax):
                                ring[a, j] = 0.0
                                jring[a, j] = 0.0
                            y[j] = 0.0
                            if sampled:  # at rest at the offset, the controller's memory cleared
                                for m in range(nw):
                                    hist[m, j] = 0.0
                                u[j] = 0.0
                                v[j] = 0.0
                                y[j] = c_y0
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
    coeffs = np.empty((nlv, 6, *modes.poles.shape), complex)  # (nlv, 6, P, M)
    for i, h in enumerate(hs):
        a, g, b_r, b1 = mode_coefficients(modes, h)
        coeffs[i, :4] = a, g, b_r, b1
        coeffs[i, 4] = np.where(modes.drive_e & (modes.c != 0), -b1, 0.0)
        coeffs[i, 5] = 0.0 if windup is None else windup[i]
    tol = 1e-12 * np.maximum(1.0, np.abs(modes.poles))
    is_cplx = (np.abs(modes.poles.imag) > tol) & (modes.c != 0)
    is_real = ~is_cplx & (modes.c != 0)

    def gather(mask: np.ndarray, parts: tuple[Any, ...]) -> np.ndarray:
        """The selected modes first, in order, as (nlv, 6, nblk, len(parts), width, block) of the parts
        (real and/or imaginary) of their coefficients."""
        count = mask.sum(axis=1)
        width = int(count.max()) if P else 0
        out = np.zeros((nlv, 6, len(parts), nblk * block, width))
        if width:
            order = np.argsort(~mask, axis=1, kind="stable")[:, :width]
            picked = np.take_along_axis(coeffs, np.broadcast_to(order, (nlv, 6, *order.shape)), axis=3)
            valid = np.arange(width)[None, :] < count[:, None]
            for k, part in enumerate(parts):
                out[:, :, k, :P] = np.where(valid, part(picked), 0.0)
        out = out.reshape(nlv, 6, len(parts), nblk, block, width)
        return np.ascontiguousarray(out.transpose(0, 1, 3, 2, 5, 4))  # (nlv, 6, nblk, parts, width, block)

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


def segment_plan(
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
) -> Outcome:
    """Simulate the loop for every parameter vector in ``thetas`` (P x n_params) in one kernel call.

    ``excitation`` (default: the settings' step or zero reference) gives r, d_u and d_y as piecewise-constant
    sequences. ``full=True`` records u, v, y at every step (for plots and response files),
    ``settings.record_dt`` at that spacing; otherwise only the costs, the peak and a decimated output record
    are kept.
    Per candidate: ``plants`` (P plants: matrices, order, dead time may differ), ``chains`` (P nonlinearity
    chains; candidates with different chains of operators run in separate kernel calls), ``nl_params``
    (n_nonlinearities x P x N_PARAMS, overriding the chain's parameters; model fitting). ``early_stop``:
    stop a candidate once its weighted integrals pass its bound (:class:`EarlyStop`).
    """
    s = settings or SimulationSettings()
    exc = excitation if excitation is not None else s.excitation()
    if thetas is None:
        thetas = loop.controller.theta()[None, :]
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    check_simulation(s.t_final, s.dt, delay=float(loop.plant.delay), substeps=max(1, s.substeps),
                     candidates=thetas.shape[0], full=full)  # fmt: skip
    P = thetas.shape[0]
    if not (s.dt > 0 and s.t_final > 0):
        raise ConfigError("simulation.dt and simulation.t_final must be > 0")
    if plants is not None and len(plants) != P:
        raise ValueError(f"simulate: {len(plants)} plants for {P} candidates")
    if chains is not None and len(chains) != P:
        raise ValueError(f"simulate: {len(chains)} nonlinearity chains for {P} candidates")
    if loop.controller.sampled:  # a discrete-time controller: the sampled-data section below
        return _simulate_sampled(loop, thetas, s, exc, full, nl_params, block, plants, chains, early_stop)
    if int(round(s.t_final / s.dt)) < 2:
        raise ConfigError("simulation.t_final must be at least two steps of simulation.dt")
    distinct = {id(p): p for p in ([loop.plant] if plants is None else plants)}
    spaces = {key: plant_state_space(p) for key, p in distinct.items()}  # once per plant and call
    for pid, plant in distinct.items():
        D = spaces[pid][3]
        if D.size and float(D.ravel()[0]) != 0.0 and float(plant.delay) < s.dt:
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
                     candidates=P, full=full)  # fmt: skip
    windup = Windup.of(loop.controller, thetas)
    if chains is None:
        groups = [np.flatnonzero(levels == lv) for lv in np.unique(levels)]
    else:
        keys = [(int(lv), tuple(nl.code for nl in ch)) for lv, ch in zip(levels, chains, strict=True)]
        groups = [np.array([i for i, k in enumerate(keys) if k == key]) for key in dict.fromkeys(keys)]
    parts = []
    for rows in groups:
        sub_nl = None if nl_params is None else np.asarray(nl_params, dtype=float)[:, rows]
        sub_plants = None if plants is None else [plants[int(i)] for i in rows]
        sub_chains = [list(loop.nonlinearities)] if chains is None else [list(chains[int(i)]) for i in rows]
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
                None if early_stop is None else replace(early_stop, at=np.asarray(early_stop.at)[rows]),
                None if windup is None else windup.take(rows),
                spaces,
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
        plants=[lp.plant for lp in loops], chains=[lp.nonlinearities for lp in loops],
    )  # fmt: skip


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
) -> Outcome:
    """One kernel call for candidates sharing a sub-stepping schedule and a chain of operators (``chains``:
    one chain for the whole group, or one per candidate; ``spaces``: the plants' state spaces by id);
    ``windup``: the group's anti-windup."""
    P = len(modes)
    n_coarse_total = int(round(s.t_final / s.dt))
    # Blocks of at most ``block`` candidates, balanced so that padding stays below one candidate per block
    # (full records are P x steps, and padded candidates cost as much as real ones).
    n_blocks = -(-P // max(1, int(block)))
    block = -(-P // n_blocks)
    P_pad = -(-P // block) * block
    plant_list = [loop.plant] if plants is None else list(plants)
    L_max = max(float(p.delay) for p in plant_list)
    try:
        segments = segment_plan(exc, level, L_max, s)
    except ValueError as exc_err:
        raise ConfigError(f"simulation: {exc_err}") from None
    lv_M = sorted({seg[0] for seg in segments}, key=lambda M: -M)
    lv_index = {M: i for i, M in enumerate(lv_M)}
    hs = [s.dt / M for M in lv_M]
    Phi, G0, G1, Cp, Dp, xp0, Lp = _plant_arrays(plant_list, hs, s.initial_output, P_pad, spaces)
    real_l, cplx_l = _pack_levels(modes, hs, block, windup)
    dr = np.zeros(P_pad)
    dy = np.zeros(P_pad)
    dr[:P] = modes.d_e
    dy[:P] = modes.d_e + modes.d_y
    # ``chains``: one chain shared by the group, or one per candidate (same operators, own parameters)
    S = len(chains[0])
    codes = np.array([nl.code for nl in chains[0]], dtype=np.int64)
    prm = np.zeros((S, N_PARAMS, P_pad))
    nls0 = np.zeros((S, P_pad))
    for i in range(S):
        prm[i] = np.array([ch[i].params() for ch in chains]).T[
            :, np.minimum(np.arange(P_pad), len(chains) - 1)
        ]
        nls0[i] = np.array([ch[i].initial_state() for ch in chains])[
            np.minimum(np.arange(P_pad), len(chains) - 1)
        ]
    if nl_params is not None:
        prm[:, :, :P] = np.asarray(nl_params, dtype=float).reshape(S, P, N_PARAMS).transpose(0, 2, 1)
    if s.record_dt is not None:
        stride = int(round(s.record_dt / s.dt))
        if stride < 1 or abs(stride * s.dt - s.record_dt) > 1e-9 * s.record_dt:
            raise ConfigError(f"simulation.record_dt must be a multiple of dt, got {s.record_dt!r}")
        full = True
    else:
        stride = 1 if full else max(1, int(math.ceil(n_coarse_total / s.record_points)))
    n_rec = n_coarse_total // stride + 1
    rec_y = np.zeros((n_rec, P_pad))
    rec_u = np.zeros((n_rec, P_pad) if full else (1, 1))
    rec_v = np.zeros((n_rec, P_pad) if full else (1, 1))
    out_acc = np.zeros((N_ACC, P_pad))
    out_yfin = np.zeros(P_pad)
    out_status = np.zeros(P_pad, dtype=np.int8)
    r_pieces = exc.r.pieces_on_grid(s.dt, n_coarse_total)
    r_final = float(_reference_at(r_pieces, np.array([n_coarse_total]), s.dt)[0])
    uss = np.zeros(P_pad)
    uss[:P] = steady_control(plant_list, r_final, exc, s.t_final, P)
    stop_w = np.zeros(4) if early_stop is None else np.array(early_stop.weights, dtype=float)
    stop_at = np.full(P_pad, -np.inf)
    stop_at[:P] = np.inf if early_stop is None else early_stop.at
    seg = np.array([[lv_index[M], n] for M, n, *_ in segments], dtype=np.int64)
    vals = np.array([sg[2:] for sg in segments], dtype=float)  # r, d_u, d_y, r's slope, r's jump
    if windup is not None and (S == 0 or codes[0] != NL_SATURATION):
        raise ConfigError("controller.anti_windup: needs a saturation right after the controller (the first "
                          "nonlinearity)")  # fmt: skip
    noise = exc.noise.samples(n_coarse_total + 2) if exc.noise is not None else np.zeros(0)
    t_change, r_before = exc.reference_change()
    kernel_for_codes(codes)(
        block, float(s.dt), np.ascontiguousarray(seg[:, 0]), np.ascontiguousarray(seg[:, 1]),
        _contig(vals[:, 0]), _contig(vals[:, 1]), _contig(vals[:, 2]), np.array(lv_M, dtype=np.int64),
        _contig(Phi), _contig(G0), _contig(G1), _contig(Cp), _contig(Dp), _contig(xp0), _contig(Lp),
        real_l, cplx_l,
        _contig(dr), _contig(dy), codes, _contig(prm), _contig(nls0), int(stride),
        divergence_bound(s, exc), stop_w, stop_at, out_acc, out_yfin, out_status, rec_y, rec_u, rec_v,
        bool(full), _contig(vals[:, 3]), _contig(vals[:, 4]), _contig(noise), float(t_change),
        0 if windup is None else windup.code, _NO_INPUT, False, uss, *_NO_SAMPLER,
    )  # fmt: skip
    t_rec = np.arange(n_rec) * stride * s.dt
    out_acc = out_acc[:, :P]
    status = out_status[:P].copy()
    status[~np.isfinite(out_acc[:6]).all(axis=0)] = STATUS_DIVERGED
    single = exc.is_single_step
    return Outcome(
        ise=out_acc[0], iae=out_acc[1], itse=out_acc[2], itae=out_acc[3],
        y_peak=out_acc[4], t_peak=out_acc[5], y_final=out_yfin[:P].copy(), status=status,
        t_rec=t_rec, y_rec=rec_y[:, :P].T.copy(), reference=r_final,
        u_rec=rec_u[:, :P].T.copy() if full else None, v_rec=rec_v[:, :P].T.copy() if full else None,
        r_rec=None if single else _reference_at(r_pieces, np.arange(n_rec) * stride, s.dt),
        t_change=t_change, r_before=r_before,
        ie=out_acc[6], isu=out_acc[7], iau=out_acc[8], tvu=out_acc[9], sat_time=out_acc[10],
        u_ss=uss[:P].copy(),
    )  # fmt: skip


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


def simulate_open_loop(
    loops: Sequence[Loop],
    u: np.ndarray,
    dt: float,
    hold: str = "foh",
    *,
    nl_params: np.ndarray | None = None,
    block: int = 64,
) -> OpenLoopOutcome:
    """The feedback path open: the sampled input ``u`` (N samples, step ``dt``) through each loop's
    nonlinearity chain, dead time and plant (its controller is ignored), every loop in one engine call
    (:func:`_kernel` with the measured input in the controller's place) per chain of operators. ``hold``:
    "foh" (input linear between samples) or "zoh" (input held: every sample is a jump of the plant-input
    history, read with its left and right limits). ``nl_params`` (n_nonlinearities x P x N_PARAMS) overrides
    the chains' parameters. Exact for the hold at the record step, so no sub-steps (nothing reacts to a
    jump): one level, M = 1. The plant is at rest at t = 0, the input zero before the record; the record
    holds the right limits (a biproper plant's output at a held input's switch). A candidate whose output
    turns non-finite predicts NaN."""
    if hold not in ("foh", "zoh"):
        raise ConfigError(f"hold must be 'foh' or 'zoh', got {hold!r}")
    u = _contig(u).ravel()
    P, N = len(loops), u.size
    y = np.zeros((P, N))
    v = np.zeros((P, N))
    if not (P and N):
        return OpenLoopOutcome(t=np.arange(N) * dt, y=y, v=v)
    chain_keys = [tuple(nl.code for nl in lp.nonlinearities) for lp in loops]
    cache: dict[tuple, tuple] = {}
    for key in dict.fromkeys(chain_keys):
        rows = np.array([i for i, k in enumerate(chain_keys) if k == key])
        Pg = rows.size
        n_blocks = -(-Pg // max(1, int(block)))
        nb = -(-Pg // n_blocks)
        P_pad = n_blocks * nb
        keys = []
        for i in rows:
            plant = loops[i].plant
            A, B, C, D = plant.state_space()
            ck = (A.tobytes(), B.tobytes(), C.tobytes(), D.tobytes(), A.shape, float(plant.delay))
            if ck not in cache:
                Dv = float(D.ravel()[0]) if D.size else 0.0
                if not A.size:
                    Ph, g0, g1 = np.zeros((0, 0)), np.zeros(0), np.zeros(0)
                elif hold == "foh":
                    Ph, g0, g1 = foh_modal(A, B, dt)
                else:  # the held input switches f dt into the step: the split ZOH pair
                    Ph, G, _, _ = delayed_input_weights(A, B, Dv, float(plant.delay), dt, "zoh")
                    g0, g1 = G[0], G[1]
                cache[ck] = (Ph, g0, g1, C.ravel(), Dv, float(plant.delay))
            keys.append(ck)
        shared = len(set(keys)) == 1  # one plant (and dead time): the engine's shared plant step
        mats = [cache[keys[0]]] if shared else [cache[k] for k in keys]
        K = 1 if shared else P_pad
        n = max(1, max(m[0].shape[0] for m in mats))
        Phi, G0, G1 = np.zeros((1, n, n, K)), np.zeros((1, n, K)), np.zeros((1, n, K))
        Cp, Dp, Lp = np.zeros((n, K)), np.zeros(K), np.zeros(K)
        for j, (Ph, g0, g1, Cv, Dv, L) in enumerate(mats):
            m = Ph.shape[0]
            Phi[0, :m, :m, j], G0[0, :m, j], G1[0, :m, j], Cp[:m, j] = Ph, g0, g1, Cv
            Dp[j], Lp[j] = Dv, L
        chain = loops[rows[0]].nonlinearities
        S = len(chain)
        prm = np.zeros((S, N_PARAMS, P_pad))
        nls0 = np.zeros((S, P_pad))
        for j, i in enumerate(rows):
            for s_, nl in enumerate(loops[i].nonlinearities):
                prm[s_, :, j] = nl.params()
                nls0[s_, j] = nl.initial_state()
        if nl_params is not None:
            prm[:, :, :Pg] = (
                np.asarray(nl_params, dtype=float)[:, rows].reshape(S, Pg, N_PARAMS).transpose(0, 2, 1)
            )
        prm[:, :, Pg:] = prm[:, :, :1]  # padded lanes run the first set: a zero quantizer step would divide
        codes = np.array([nl.code for nl in chain], dtype=np.int64)
        one = np.ones(1, dtype=np.int64)
        zero = np.zeros(1)
        rec_y = np.zeros((N, P_pad))
        rec_u = np.zeros((N, P_pad))
        rec_v = np.zeros((N, P_pad))
        status = np.zeros(P_pad, dtype=np.int8)
        kernel_for_codes(codes)(
            nb, float(dt), np.zeros(1, dtype=np.int64), np.array([N - 1], dtype=np.int64), zero, zero, zero,
            one, Phi, G0, G1, Cp, Dp, np.zeros((n, K)), Lp,
            np.zeros((1, 6, n_blocks, 0, nb)), np.zeros((1, 6, n_blocks, 2, 0, nb)),
            np.zeros(P_pad), np.zeros(P_pad), codes, prm, nls0, 1, np.inf,
            np.zeros(4), np.full(P_pad, np.inf), np.zeros((N_ACC, P_pad)), np.zeros(P_pad), status,
            rec_y, rec_u, rec_v, True,
            zero, zero, _NO_INPUT, 0.0, 0, u, hold == "zoh", np.zeros(P_pad), *_NO_SAMPLER,
        )  # fmt: skip
        yg, vg = rec_y[:, :Pg].T, rec_v[:, :Pg].T
        for j in range(Pg):
            Dv, L = mats[0 if shared else j][4:]
            if Dv != 0.0:
                _feed_through_right_limits(yg[j], vg[j], Dv, L, dt, hold)
        yg[status[:Pg] != 0] = np.nan
        y[rows] = yg
        v[rows] = vg
    return OpenLoopOutcome(t=np.arange(N) * dt, y=y, v=v)


def _feed_through_right_limits(
    y: np.ndarray, v: np.ndarray, D: float, L: float, dt: float, hold: str
) -> None:
    """A biproper plant's open-loop record at the right limits, in place: the engine's output at a sample is
    C x + D w(t_k - L) with w's left limit at a jump (and the plant at rest, w = 0, at t = 0); the record
    holds what follows the jump. ZOH with a dead time of whole samples: every sample is one, of
    v[k - Di] - v[k - Di - 1]; the FOH input is continuous but at t = 0 (w jumps to (1 - f) v[0] when
    L < dt)."""
    Di, f = split_delay(L, dt)
    if hold == "foh":
        if Di == 0:
            y[0] += D * (1.0 - f) * v[0]
    elif f == 0.0 and Di < y.size:
        jump = np.diff(v, prepend=0.0)
        y[Di:] += D * jump[: y.size - Di]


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
    if chains is None:
        groups = [np.arange(P)]
    else:
        keys = [tuple(nl.code for nl in ch) for ch in chains]
        groups = [np.array([i for i, k in enumerate(keys) if k == key]) for key in dict.fromkeys(keys)]
    parts = [
        _simulate_sampled_group(
            loop,
            thetas[rows],
            s,
            exc,
            full,
            None if nl_params is None else np.asarray(nl_params, dtype=float)[:, rows],
            block,
            None if plants is None else [plants[int(i)] for i in rows],
            [list(loop.nonlinearities)] if chains is None else [list(chains[int(i)]) for i in rows],
            None if early_stop is None else replace(early_stop, at=np.asarray(early_stop.at)[rows]),
        )
        for rows in groups
    ]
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
        c(cw), int(n_sub), c_prm, c(Hs),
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
