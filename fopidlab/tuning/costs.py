"""Cost functions for controller tuning: a small plug-in interface, a registry and finite penalties.

Every cost maps a batched simulation outcome (see :class:`SimOutcome`) to a (P,) array of finite values:

* ``ISE``, ``IAE``, ``ITSE``, ``ITAE``: Dakua & Pati (2024) eqs. (53)-(56), the integrals of e^2, |e|,
  t e^2 and t |e| over [0, t_sim], read from the simulator's accumulators (computed at full resolution there).
  For a reference that first changes at t0 > 0 (a later step, a ramp's start) the simulator integrates over
  [t0, t_sim] with the time ``t - t0``, so a step at t0 costs what the same step at 0 costs.
* ``ZLG``: Dakua & Pati eq. (57), after Zwe-Lee Gaing (2004),
  ``J = (1 - e^-beta) (Mp + Ess) + e^-beta (Ts - Tr)``, beta = 1.5 (:class:`ZLG` documents the unit choices
  and the comparison with the paper's Table 7).
* ``JRT``: Sousa & Barreto eq. (27), after Aghababa,
  ``J = 1/(1 + e^-r) (Ts + Ta) + e^-r/(1 + e^-r) (Ms + Eep)``, r = -0.2, with Ts the rise time, Ta the
  settling time, Ms the overshoot and Eep the steady-state error (Portuguese symbols).
* ``JITSE``: Sousa & Barreto eq. (26), ``J = sum_{k=0}^{N} kT e^2[k]``, a plain sum over the controller's
  sampling instants kT (not multiplied by T, so ``JITSE ~= ITSE / T``).

Step characteristics for ``ZLG`` and ``JRT`` are MATLAB ``stepinfo`` definitions (:mod:`fopidlab.sim.specs`)
evaluated on the decimated record ``t_rec``/``y_rec`` with the peak tracked at full resolution merged in;
``yfinal`` is the last recorded sample and ``Ess = reference - yfinal``; for a reference change at t0 > 0,
from t0 on with time from t0 and relative to y(t0) (:func:`fopidlab.sim.specs.change_info`).

Effort terms (read from the simulator's effort accumulators, computed at full resolution there like the error
integrals): ``IE`` = |integral of e| (for a load step d on a PI loop it is |d|/ki, the quantity Astrom &
Hagglund's MIGO minimises), ``ISU`` = integral of u^2, ``IAU`` = integral of |u - u_final|, ``TV_u`` = total
variation of u (sum of |u[k+1] - u[k]|), ``SAT`` = share of the horizon during which a saturation clips.

Composite costs: :class:`CompositeCost` is a weighted sum of registered terms, ``{IAE: 1, TV_u: 0.05}`` in a
config; its name is the label ``IAE+0.05TV_u`` (``get_cost`` parses it back), so the label is the cost's
identity in results.csv, run keys and ``best/`` file names.

Penalties: where ``status != 0`` (the simulation diverged or produced NaN) or the value is not finite (e.g. a
response that never reaches 90 % of its final value has no rise time), the cost is ``penalty``; finite values
above ``penalty`` are clipped to it, so the penalty is the worst value a cost can return.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from fopidlab.sim.engine import STATUS_STOPPED
from fopidlab.sim.specs import StepSpecs, change_info

__all__ = [
    "PENALTY",
    "JITSE_PENALTY",
    "SimOutcome",
    "Cost",
    "IntegralCost",
    "SpecCost",
    "ISE",
    "IAE",
    "ITSE",
    "ITAE",
    "ZLG",
    "JRT",
    "JITSE",
    "IE",
    "ISU",
    "IAU",
    "TV_u",
    "SAT",
    "CompositeCost",
    "composite_label",
    "COSTS",
    "register_cost",
    "get_cost",
    "apply_penalty",
    "outcome_specs",
    "zlg_value",
    "jrt_value",
]

PENALTY: float = 1e6
"""Default cost of an infeasible candidate (diverged simulation, NaN, undefined specification).

It is finite on purpose: optimisers average, subtract, normalise and sort fitness values (fitness-proportional
weights, greedy comparisons, the mean and standard deviation of Dakua & Pati's Tables 6, 8, 9), and an inf
turns that arithmetic into NaN (inf - inf) or makes every infeasible candidate tie. 1e6 is far above any
feasible value of the costs for Dakua & Pati's unit-step problem: with |e| <= 1 for a stable response and a
horizon of tens of seconds, ISE/IAE are O(10), ITSE/ITAE O(10^2 - 10^3), ZLG O(1-10). Problems on another
scale (Sousa & Barreto's 36.1 degC reference and horizons of 10^4 s, where ISE alone is O(10^6)) must pass a
larger ``penalty`` to each cost, so that no feasible candidate reaches it; :class:`JITSE` defaults to
:data:`JITSE_PENALTY` for that reason.
"""

JITSE_PENALTY: float = 1e15
"""Default penalty of :class:`JITSE`: Sousa & Barreto's eq. (26) is a sum in degC^2 s over sampling instants
(reference 36.1 degC, T = 100 s, horizons of 10^4 s): a response settling in about 6500 s already gives
about 10^7, and slow feasible responses orders of magnitude more."""


@runtime_checkable
class SimOutcome(Protocol):
    """What a cost reads from the batched simulator's result (duck-typed).

    Arrays are per population member (P,) unless noted; ``t_rec`` (n,) and ``y_rec`` (P, n) are the decimated
    output record; ``y_peak``/``t_peak`` the output's extreme and its time tracked at full resolution;
    ``status`` int8, 0 = ok, -1 = stopped early (a partial integral), other = diverged/NaN; ``reference``
    the step amplitude.
    """

    ise: np.ndarray
    iae: np.ndarray
    itse: np.ndarray
    itae: np.ndarray
    t_rec: np.ndarray
    y_rec: np.ndarray
    y_peak: np.ndarray
    t_peak: np.ndarray
    status: np.ndarray
    reference: float


def apply_penalty(values, status=None, penalty: float = PENALTY) -> np.ndarray:
    """Replace values with ``penalty`` where ``status`` is a failure (nonzero, not ``STATUS_STOPPED``) or not
    finite; clip the rest at ``penalty``.

    A candidate stopped early (``STATUS_STOPPED``) keeps its value: a partial integral, a lower bound of the
    exact one that is already past the bound the optimiser compares it with."""
    v = np.array(values, dtype=float, ndmin=1)
    bad = ~np.isfinite(v)
    if status is not None:
        st = np.asarray(status).reshape(v.shape)
        bad |= (st != 0) & (st != STATUS_STOPPED)
    return np.where(bad, penalty, np.minimum(v, penalty))


def outcome_specs(
    outcome: SimOutcome,
    *,
    settling_threshold: float = 0.02,
    rise_limits: tuple[float, float] = (0.1, 0.9),
) -> StepSpecs:
    """MATLAB-``stepinfo`` characteristics of an outcome's record, with the full-resolution peak merged in,
    of the response to the reference change (at ``outcome.t_change``, 0 unless the outcome says otherwise:
    :func:`fopidlab.sim.specs.change_info`)."""
    return change_info(
        outcome.t_rec,
        outcome.y_rec,
        t_change=float(getattr(outcome, "t_change", 0.0)),
        reference=float(outcome.reference),
        settling_threshold=settling_threshold,
        rise_limits=rise_limits,
        peak=getattr(outcome, "y_peak", None),
        peak_time=getattr(outcome, "t_peak", None),
    )


class Cost(ABC):
    """A cost plug-in: ``cost(outcome) -> (P,)`` finite values, lower is better.

    Subclasses set ``name`` and implement :meth:`evaluate` (raw values, NaN allowed); ``__call__`` applies the
    penalty. ``needs_specs`` says whether step characteristics are used (callers evaluating several costs can
    compute them once with :func:`outcome_specs` and pass ``specs=``); ``needs_record`` whether the output
    record ``t_rec``/``y_rec`` is read (the integral costs only need the accumulators).
    """

    name: ClassVar[str]
    needs_specs: ClassVar[bool] = False
    needs_record: ClassVar[bool] = False
    default_penalty: ClassVar[float] = PENALTY

    def __init__(self, *, penalty: float | None = None) -> None:
        self.penalty = float(self.default_penalty if penalty is None else penalty)
        if not np.isfinite(self.penalty):
            raise ValueError("penalty must be finite")

    def __call__(self, outcome: SimOutcome, specs: StepSpecs | None = None) -> np.ndarray:
        with np.errstate(all="ignore"):
            raw = self.evaluate(outcome, specs)
        return apply_penalty(raw, outcome.status, self.penalty)

    @abstractmethod
    def evaluate(self, outcome: SimOutcome, specs: StepSpecs | None = None) -> np.ndarray:
        """Raw (P,) cost values; may contain NaN/inf, which ``__call__`` maps to the penalty."""

    def integral_weights(self) -> tuple[float, float, float, float] | None:
        """The weights w when this cost is ``w . (ise, iae, itse, itae)`` with w >= 0: a running sum of
        nonnegative terms, so a candidate may stop once its partial sum passes a bound (see
        :class:`fopidlab.sim.engine.EarlyStop`); ``None`` for a cost without that property (spec-based)."""
        return None

    def params(self) -> dict[str, Any]:
        """Constructor parameters of this instance (for run records)."""
        return {"penalty": self.penalty}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params().items())
        return f"{type(self).__name__}({args})"


class IntegralCost(Cost):
    """An error integral accumulated by the simulator at full resolution (attribute ``attr``)."""

    attr: ClassVar[str]

    def evaluate(self, outcome: SimOutcome, specs: StepSpecs | None = None) -> np.ndarray:
        return np.asarray(getattr(outcome, self.attr), dtype=float)

    def integral_weights(self) -> tuple[float, float, float, float]:
        w = [0.0, 0.0, 0.0, 0.0]
        w[_ACCUMULATORS.index(self.attr)] = 1.0
        return (w[0], w[1], w[2], w[3])


_ACCUMULATORS = ("ise", "iae", "itse", "itae")


class ISE(IntegralCost):
    """Dakua & Pati eq. (53): integral of e^2(t) over [0, t_sim]."""

    name = "ISE"
    attr = "ise"


class IAE(IntegralCost):
    """Dakua & Pati eq. (54): integral of |e(t)| over [0, t_sim]."""

    name = "IAE"
    attr = "iae"


class ITSE(IntegralCost):
    """Dakua & Pati eq. (55): integral of t e^2(t) over [0, t_sim]."""

    name = "ITSE"
    attr = "itse"


class ITAE(IntegralCost):
    """Dakua & Pati eq. (56): integral of t |e(t)| over [0, t_sim]."""

    name = "ITAE"
    attr = "itae"


class EffortCost(Cost):
    """A control-effort integral accumulated by the simulator (attribute ``attr`` of the outcome), absolute
    value taken where ``signed`` (IE); not stoppable (the kernel's early stop watches the error integrals)."""

    attr: ClassVar[str]
    signed: ClassVar[bool] = False

    def evaluate(self, outcome: SimOutcome, specs: StepSpecs | None = None) -> np.ndarray:
        value = getattr(outcome, self.attr, None)
        if value is None:
            raise ValueError(f"{self.name} needs the simulator's effort accumulator {self.attr!r}")
        v = np.asarray(value, dtype=float)
        return np.abs(v) if self.signed else v


class IE(EffortCost):
    """|integral of e(t)|: for a unit load step at the plant input of a stable PI loop, 1/ki (the final value
    theorem: the integral of e is -d/ki), which MIGO (Astrom & Hagglund 2006, sec. 6.4) minimises."""

    name = "IE"
    attr = "ie"
    signed = True


class ISU(EffortCost):
    """Integral of u(t)^2, the controller output before any nonlinearity."""

    name = "ISU"
    attr = "isu"


class IAU(EffortCost):
    """Integral of |u(t) - u_final|: the effort spent beyond the steady state's."""

    name = "IAU"
    attr = "iau"


class TV_u(EffortCost):
    """Total variation of u: the sum of |u[k+1] - u[k]| over the fine steps (noise amplification shows)."""

    name = "TV_u"
    attr = "tvu"


class SAT(EffortCost):
    """Share of the horizon (from the reference change on) during which a saturation clips, in [0, 1]."""

    name = "SAT"
    attr = "sat_time"

    def evaluate(self, outcome: SimOutcome, specs: StepSpecs | None = None) -> np.ndarray:
        t = np.asarray(outcome.t_rec, dtype=float)
        span = float(t[-1]) - float(getattr(outcome, "t_change", 0.0)) if t.size else 0.0
        return super().evaluate(outcome, specs) / span if span > 0 else np.full(len(outcome.status), np.nan)


_OVERSHOOT_UNITS = ("fraction", "percent")
_ESS_MODES = ("abs", "signed")


def _overshoot(overshoot_pct, unit: str) -> np.ndarray:
    mp = np.asarray(overshoot_pct, dtype=float)
    return mp / 100.0 if unit == "fraction" else mp


def _ess(ess, mode: str) -> np.ndarray:
    e = np.asarray(ess, dtype=float)
    return np.abs(e) if mode == "abs" else e


def zlg_value(
    rise_time,
    settling_time,
    overshoot_pct,
    ess,
    *,
    beta: float = 1.5,
    overshoot_unit: str = "fraction",
    ess_mode: str = "abs",
) -> np.ndarray:
    """Dakua & Pati eq. (57) from step characteristics (``overshoot_pct`` in percent, ``ess`` signed)."""
    w = np.exp(-beta)
    mp = _overshoot(overshoot_pct, overshoot_unit)
    return (1.0 - w) * (mp + _ess(ess, ess_mode)) + w * (
        np.asarray(settling_time, float) - np.asarray(rise_time, float)
    )


def jrt_value(
    rise_time,
    settling_time,
    overshoot_pct,
    ess,
    *,
    r: float = -0.2,
    overshoot_unit: str = "percent",
    ess_mode: str = "abs",
) -> np.ndarray:
    """Sousa & Barreto eq. (27) from step characteristics (``overshoot_pct`` in percent, ``ess`` signed)."""
    er = np.exp(-r)
    ms = _overshoot(overshoot_pct, overshoot_unit)
    times = np.asarray(rise_time, float) + np.asarray(settling_time, float)
    return times / (1.0 + er) + er / (1.0 + er) * (ms + _ess(ess, ess_mode))


class SpecCost(Cost):
    """A cost computed from MATLAB-``stepinfo`` step characteristics of the recorded response."""

    needs_specs = True
    needs_record = True

    def __init__(
        self,
        *,
        settling_threshold: float = 0.02,
        rise_limits: tuple[float, float] = (0.1, 0.9),
        penalty: float | None = None,
    ) -> None:
        super().__init__(penalty=penalty)
        self.settling_threshold = float(settling_threshold)
        self.rise_limits = (float(rise_limits[0]), float(rise_limits[1]))

    def specs_of(self, outcome: SimOutcome) -> StepSpecs:
        return outcome_specs(
            outcome, settling_threshold=self.settling_threshold, rise_limits=self.rise_limits
        )

    def evaluate(self, outcome: SimOutcome, specs: StepSpecs | None = None) -> np.ndarray:
        """``specs``, when given, must have been computed with this cost's thresholds."""
        return self.from_specs(self.specs_of(outcome) if specs is None else specs)

    @abstractmethod
    def from_specs(self, specs: StepSpecs) -> np.ndarray:
        """Raw cost from step characteristics."""

    def params(self) -> dict[str, Any]:
        return {
            "settling_threshold": self.settling_threshold,
            "rise_limits": self.rise_limits,
            **super().params(),
        }


def _check_choice(value: str, choices: tuple[str, ...], what: str) -> str:
    if value not in choices:
        raise ValueError(f"{what} must be one of {', '.join(choices)}; got {value!r}")
    return value


class WeightedSpecCost(SpecCost):
    """A cost of step characteristics with one weight between its time and its error terms (ZLG's beta,
    JRT's r): the weight's name, the formula and the options are the subclass's; storing, evaluating and
    reporting them is shared."""

    #: the weight's keyword (an attribute of the cost and an argument of :attr:`formula`)
    weight_name: ClassVar[str]
    #: ``formula(rise, settling, overshoot_pct, ess, *, <weight_name>, overshoot_unit, ess_mode)``
    formula: ClassVar[Any]

    def _configure(
        self,
        weight: float,
        overshoot_unit: str,
        ess_mode: str,
        settling_threshold: float,
        rise_limits: tuple[float, float],
        penalty: float | None,
    ) -> None:
        super().__init__(settling_threshold=settling_threshold, rise_limits=rise_limits, penalty=penalty)
        setattr(self, self.weight_name, float(weight))
        self.overshoot_unit = _check_choice(overshoot_unit, _OVERSHOOT_UNITS, "overshoot_unit")
        self.ess_mode = _check_choice(ess_mode, _ESS_MODES, "ess_mode")

    def from_specs(self, specs: StepSpecs) -> np.ndarray:
        return type(self).formula(
            specs.rise_time,
            specs.settling_time,
            specs.overshoot_pct,
            specs.steady_state_error,
            overshoot_unit=self.overshoot_unit,
            ess_mode=self.ess_mode,
            **{self.weight_name: getattr(self, self.weight_name)},
        )

    def params(self) -> dict[str, Any]:
        return {
            self.weight_name: getattr(self, self.weight_name),
            "overshoot_unit": self.overshoot_unit,
            "ess_mode": self.ess_mode,
            **super().params(),
        }


class ZLG(WeightedSpecCost):
    """Dakua & Pati eq. (57) (Zwe-Lee Gaing's criterion): ``(1 - e^-beta)(Mp + Ess) + e^-beta (Ts - Tr)``.

    Tr = rise time (10-90 %), Ts = settling time (2 %), Mp = overshoot, Ess = steady-state error, all MATLAB
    ``stepinfo`` definitions. The paper says neither whether Mp is a fraction or a percentage nor whether Ess
    is signed; both are parameters:

    * ``overshoot_unit="fraction"`` (default, Mp = 0.02022 for 2.022 %) or ``"percent"`` (Mp = 2.022);
    * ``ess_mode="abs"`` (default, |Ess|) or ``"signed"`` (Ess = reference - yfinal, which would reward a
      response settling above the reference and can make J negative).

    Check against Table 7's ZLG row (J = 0.1991 with Tr = 1.587 s, Ts = 3.447 s, Mp = 2.022 %,
    Ess = 0.00002), beta = 1.5, e^-1.5 = 0.22313: the time term alone is 0.22313 * 1.860 = 0.4150 > 0.1991, so
    **no variant reproduces the printed cost**: fraction 0.4307 (abs or signed Ess alike, 2.16x the printed
    value), percent 1.9859 (close to 10 x 0.1991 = 1.991, but not within the table's rounding, and the same
    factor does not hold for Table 10's FOPID rows: ZLG-1 1.842 vs 0.09006, ZLG-2 1.545 vs 0.08901), swapped
    weights 1.449. With Mp as a fraction the beta that would give 0.1991 is 2.33 for that row, 2.89 and 1.76
    for ZLG-1 and ZLG-2: inconsistent, so the paper's cost used specifications computed differently from the
    ones it prints (or a different formula). The default is the fraction / |Ess| variant: it is Gaing's usual
    reading, the closest of the variants to the printed value, and the one whose terms have comparable size
    (with percent, overshoot dominates the time term ten-fold at beta = 1.5).
    """

    name = "ZLG"
    weight_name = "beta"
    formula = staticmethod(zlg_value)

    def __init__(
        self,
        beta: float = 1.5,
        *,
        overshoot_unit: str = "fraction",
        ess_mode: str = "abs",
        settling_threshold: float = 0.02,
        rise_limits: tuple[float, float] = (0.1, 0.9),
        penalty: float | None = None,
    ) -> None:
        self._configure(beta, overshoot_unit, ess_mode, settling_threshold, rise_limits, penalty)


class JRT(WeightedSpecCost):
    """Sousa & Barreto eq. (27): ``1/(1+e^-r) (Ts + Ta) + e^-r/(1+e^-r) (Ms + Eep)``, r = -0.2.

    Ts = rise time (10-90 %), Ta = settling time (2 %), Ms = overshoot, Eep = steady-state error (MATLAB
    ``stepinfo`` definitions). Ms is in percent by default (``overshoot_unit="percent"``), because that is how
    Sousa & Barreto report it (1.181 %, Table I); ``"fraction"`` is available. Eep is |reference - yfinal| by
    default (``ess_mode="signed"`` for the signed error). The paper prints no J_RT values to check against; at
    its scale (times of 4.4e3 and 6.5e3 s, overshoot about 1 %) the unit of Ms changes J_RT by less than
    0.02 %.
    """

    name = "JRT"
    weight_name = "r"
    formula = staticmethod(jrt_value)

    def __init__(
        self,
        r: float = -0.2,
        *,
        overshoot_unit: str = "percent",
        ess_mode: str = "abs",
        settling_threshold: float = 0.02,
        rise_limits: tuple[float, float] = (0.1, 0.9),
        penalty: float | None = None,
    ) -> None:
        self._configure(r, overshoot_unit, ess_mode, settling_threshold, rise_limits, penalty)


class JITSE(Cost):
    """Sousa & Barreto eq. (26): ``J = sum_{k=0}^{N} kT e^2[k]``, e[k] = reference - y(kT).

    A sum over the controller's sampling instants t_k = kT, k = 0..N, with kT <= the record's span; it is not
    multiplied by T (so J ~= ITSE / T). The samples are taken from the output record ``t_rec``/``y_rec``:

    * ``sample_period=None`` (default): the record itself is taken as sampled at T, i.e. it must be uniformly
      spaced and T = t_rec[1] - t_rec[0] (the simulator records at the controller period for this cost);
    * ``sample_period=T``: y(kT) is read from the record at t_rec[0] + kT by linear interpolation, which is
      exact when the record contains those instants (a record at T or at T / m).

    Time kT is counted from the first recorded instant (the step). The default penalty is
    :data:`JITSE_PENALTY`, because this sum in degC^2 s is far above 1e6 for Sousa & Barreto's problem.
    """

    name = "JITSE"
    needs_record = True
    default_penalty = JITSE_PENALTY

    def __init__(self, sample_period: float | None = None, *, penalty: float | None = None) -> None:
        super().__init__(penalty=penalty)
        if sample_period is not None and not (np.isfinite(sample_period) and sample_period > 0):
            raise ValueError(f"sample_period must be positive; got {sample_period!r}")
        self.sample_period = None if sample_period is None else float(sample_period)

    def evaluate(self, outcome: SimOutcome, specs: StepSpecs | None = None) -> np.ndarray:
        t = np.asarray(outcome.t_rec, dtype=float)
        y = np.array(outcome.y_rec, dtype=float, ndmin=2)
        if t.ndim != 1 or t.size < 2 or y.shape[-1] != t.size:
            raise ValueError("JITSE needs a record with t_rec (n,) and y_rec (P, n), n >= 2")
        span = t[-1] - t[0]
        if self.sample_period is None:
            T = t[1] - t[0]
            if not np.allclose(np.diff(t), T, rtol=1e-6, atol=1e-12 * max(1.0, abs(span))):
                raise ValueError("JITSE without sample_period needs a uniformly sampled record (at T)")
            k = np.arange(t.size)
            ys = y
        else:
            T = self.sample_period
            k = np.arange(int(np.floor(span / T * (1 + 1e-12) + 1e-9)) + 1)
            tk = t[0] + k * T
            i = np.clip(np.searchsorted(t, tk, side="right") - 1, 0, t.size - 2)
            w = np.clip((tk - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)
            ys = y[:, i] * (1.0 - w) + y[:, i + 1] * w
        e = float(outcome.reference) - ys
        terms = (k * T) * e**2
        # row by row: a 2-D reduction sums in an order that depends on the number of rows (1-3 ulp apart
        # between a candidate alone and in a batch); each row's own sum does not
        return np.array([np.sum(row) for row in terms])

    def params(self) -> dict[str, Any]:
        return {"sample_period": self.sample_period, **super().params()}


def _weight_text(w: float) -> str:
    text = f"{w:g}".replace("e+", "e")
    return "" if text == "1" else text


def composite_label(terms: dict[str, float]) -> str:
    """``{IAE: 1, TV_u: 0.05}`` -> ``IAE+0.05TV_u`` (term order kept; a weight of 1 is left out)."""
    return "+".join(f"{_weight_text(float(w))}{n}" for n, w in terms.items())


_TERM_RE = re.compile(r"^((?:\d+\.?\d*|\.\d+)(?:e-?\d+)?)?([A-Za-z][A-Za-z0-9_]*)$")


class CompositeCost(Cost):
    """A weighted sum of registered costs, ``sum_i w_i J_i`` (``{IAE: 1, TV_u: 0.05}``), weights >= 0.

    Each term's raw value is weighted and summed, then the penalty applies to the sum (a diverged candidate
    costs ``penalty``). Step characteristics are computed once for all spec-based terms that share the
    default thresholds. A sum of integral costs is itself an integral cost (its accumulator weights are the
    weighted sum of the terms'), so the optimisers' early stop still applies to it.
    """

    name = "SUM"

    def __init__(self, terms: dict[str, float], *, penalty: float | None = None) -> None:
        super().__init__(penalty=penalty)
        if not isinstance(terms, dict) or not terms:
            raise ValueError("a composite cost needs at least one term, e.g. {IAE: 1, TV_u: 0.05}")
        self.terms: dict[str, float] = {}
        self._costs: list[tuple[float, Cost]] = []
        for tname, w in terms.items():
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not np.isfinite(w) or w < 0:
                raise ValueError(f"{tname}: a term's weight must be a finite number >= 0, got {w!r}")
            c = get_cost(str(tname))
            if isinstance(c, CompositeCost):
                raise ValueError(f"{tname}: a composite cost cannot be a term")
            self.terms[c.name] = float(w)
            self._costs.append((float(w), c))
        self.name = composite_label(self.terms)  # type: ignore[misc]
        self.needs_specs = any(c.needs_specs for _, c in self._costs)  # type: ignore[misc]
        self.needs_record = any(c.needs_record for _, c in self._costs)  # type: ignore[misc]

    @classmethod
    def from_label(cls, label: str, **params: Any) -> CompositeCost:
        terms: dict[str, float] = {}
        for part in label.split("+"):
            m = _TERM_RE.match(part.strip())
            if m is None:
                raise ValueError(f"cannot read the term {part!r} of the composite cost {label!r}")
            terms[m.group(2)] = float(m.group(1)) if m.group(1) else 1.0
        return cls(terms, **params)

    def evaluate(self, outcome: SimOutcome, specs: StepSpecs | None = None) -> np.ndarray:
        total = np.zeros(len(np.atleast_1d(outcome.status)))
        for w, c in self._costs:
            if w == 0.0:
                continue
            shared = specs if isinstance(c, SpecCost) and c.settling_threshold == 0.02 else None
            total = total + w * np.asarray(c.evaluate(outcome, shared), dtype=float)
        return total

    def integral_weights(self) -> tuple[float, float, float, float] | None:
        out = np.zeros(4)
        for w, c in self._costs:
            cw = c.integral_weights()
            if cw is None:
                return None
            out += w * np.asarray(cw)
        return (float(out[0]), float(out[1]), float(out[2]), float(out[3]))

    def params(self) -> dict[str, Any]:
        return {"terms": dict(self.terms), **super().params()}


COSTS: dict[str, type[Cost]] = {}


def register_cost(cls: type[Cost]) -> type[Cost]:
    """Add a :class:`Cost` subclass to :data:`COSTS` under its ``name`` (usable as a class decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, Cost)):
        raise TypeError("only Cost subclasses can be registered")
    COSTS[cls.name] = cls
    return cls


for _cls in (ISE, IAE, ITSE, ITAE, ZLG, JRT, JITSE, IE, ISU, IAU, TV_u, SAT):
    register_cost(_cls)


def get_cost(name: str, **params: Any) -> Cost:
    """Instantiate the registered cost ``name`` (case-insensitive) with ``params``.

    >>> get_cost("ZLG", beta=1.5)
    ZLG(beta=1.5, overshoot_unit='fraction', ess_mode='abs', settling_threshold=0.02, rise_limits=(0.1, 0.9), penalty=1000000.0)
    """  # noqa: E501
    cls = COSTS.get(name)
    if cls is None:
        by_upper = {k.upper(): v for k, v in COSTS.items()}
        cls = by_upper.get(str(name).upper())
    if cls is None and isinstance(name, str) and ("+" in name or name[:1].isdigit() or name[:1] == "."):
        return CompositeCost.from_label(name, **params)
    if cls is None:
        raise ValueError(f"unknown cost {name!r}; valid costs: {', '.join(COSTS)}")
    return cls(**params)
