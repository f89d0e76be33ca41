"""Re-fitting the nominal model's own parameters: a mis-estimated model or a missing mechanism?

Users bring models fitted under the wrong structure (an ARX model fitted with no input delay to a process
with a dead time, a first-order model fitted to a second-order process). An extension added on top of such a
model can only partly make up for it (a gain and a fractional dead time standing in for the right delay), so
the diagnosis fits every candidate twice: on the model as given, and with the nominal model's own parameters
re-estimated jointly with the effect (:func:`fopidlab.diagnosis.selection.diagnose`); the *re-fit only*
candidate (no new effect) is one of them. This module holds what is specific to the model kind:

* **ARX** (:func:`refit_arx`): the structure search of MATLAB's ``delayest`` then ``arxstruc``: the input
  delay nk over 0..10 (or twice the nominal's) at the nominal orders, then the orders na, nb over 1..4, each
  structure by least squares on the fit blocks, scored by ``selstruc``'s MDL criterion ``V (1 + d log N /
  N)`` on the *held-out free-run simulation* error (the score every candidate gets); the few best refined by
  output-error least squares and scored again. Why the simulation score: an equation-error ARX of a record
  with output noise is biased, and with a small first input coefficient (a second-order process: ``b_1 ~ K
  ts^2 / (2 tau_1 tau_2)``) the one-step loss hardly changes when the delay grows by a sample -- the search
  overshoots by one or two; the free-run simulation sees the missing sample. A delay change is reported as
  ``delayest`` reads it: a first input coefficient at lag nk is a dead time of ``(nk - 1) ts``.
* **ARX jointly with an effect** (:func:`joint_arx`): the search above is linear, so a nonlinearity it
  does not have bends its delay and poles (a backlash delays every reversal: the delay overshoots; a dead
  zone holds the start). Each catalogue effect that sits around the difference equation (:data:`ARX_AROUND`:
  the actuator chain and the input map before it, the Wiener map and the sensor after it) is fitted again
  with the coefficients, the delay (within :data:`DELAYS` samples of the search's or the nominal's) and the
  orders (up to the larger) re-estimated with it, from the search's and the nominal's coefficients (the
  search, blind to a sign-blind sensor, can land anywhere: ARX(1,1) nk=10 for ARX(3,1) nk=3 on the CE8
  drives): each size profiled over its range, output-error least squares of the
  coefficients at every point (damped Gauss-Newton with the difference equation's analytic Jacobian), run on
  the difference equation itself -- with a held input exactly the extended model the engine scores. Gain,
  dead time and lag are an ARX's own structure (:data:`ARX_STRUCTURE`) and are not fitted on top of free
  coefficients. The coefficients are free as a whole (``refit: false`` keeps them as given); ``delay`` and
  ``orders`` in ``diagnose.refit.fix`` hold in the joint fit as well.
* **Transfer functions** (:class:`TfParameters`, :func:`fit_plant`): ``G(s) = K N(s) / D(s) e^{-sL}``, N and
  D normalised to a lowest-order nonzero coefficient of 1 (K the static or velocity gain; for ``K / (tau s +
  1)`` ``den[0]`` is the time constant). Free: K, every other nonzero coefficient and the model's own dead
  time L if it has one (else the ``dead_time`` extension gives it); zeros stay zero. Each varied on a log
  scale (``p = p0 exp(x)``: signs kept) by least squares (:func:`scipy.optimize.least_squares`) of the fit
  blocks' simulation error, forward-difference Jacobian in one batched simulation; ``diagnose.refit.fix``
  names the parameters that stay at the nominal values.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.optimize
import scipy.signal
import scipy.stats

from fopidlab.diagnosis.data import Data
from fopidlab.diagnosis.extensions import (
    EXTENSIONS,
    Context,
    apply_input_effects,
    apply_output_effects,
    extended_loop,
)
from fopidlab.errors import ConfigError
from fopidlab.models.plants import ArxPlant, Plant, TransferFunctionPlant
from fopidlab.sim.engine import Loop
from fopidlab.sysid.arx import arx_regressors
from fopidlab.sysid.residuals import nrmse_fit, tau_int

MAX_ORDER = 4  # arxstruc's usual na, nb range 1..4
LOG_RANGE = 20.0  # a re-fitted parameter stays within a factor e^20 of its start
OE_REFINED = 6  # orders refined by output-error least squares (the best by the least-squares score)

#: The ARX parameters ``diagnose.refit.fix`` may name: ``delay`` (nk stays the nominal's), ``orders`` (na
#: and nb stay the nominal's), in the structure search and in the joint fit with an effect; the coefficients
#: are re-estimated as a whole whenever the re-fit runs (a coefficient of A or B alone has no meaning that
#: survives a change of the delay or the orders), ``refit: false`` keeps them.
ARX_PARAMETERS = ("delay", "orders")


def refit_parameter_names(plant: Plant) -> tuple[str, ...]:
    """What ``diagnose.refit.fix`` may name for this plant."""
    if isinstance(plant, ArxPlant):
        return ARX_PARAMETERS
    return TfParameters(plant).names


def check_refit_names(fix: Sequence[str], plant: Plant, path: str = "diagnose.refit.fix") -> None:
    """A name in ``fix`` the plant does not have: one line naming the field and the allowed names."""
    allowed = refit_parameter_names(plant)
    for i, name in enumerate(fix):
        if name not in allowed:
            raise ConfigError(
                f"{path}[{i}]: unknown parameter {name!r} for a {plant.type_name} plant "
                f"(one of {', '.join(allowed)})"
            )


# -- ARX: the structure search ---------------------------------------------------------------------------


@dataclass
class Refit:
    """The best re-fitted ARX structure and how it scores against the nominal model."""

    plant: ArxPlant
    na: int
    nb: int
    nk: int
    nominal: tuple[int, int, int]
    sse_hold: float
    sse_hold_nominal: float
    fit_hold: float
    y: np.ndarray
    p_value: float
    rel_improvement: float
    n_eff: float
    structures: list[dict[str, Any]]

    @property
    def n_parameters(self) -> int:
        return self.na + self.nb

    @property
    def dead_time_change(self) -> float:
        """Change of the dead time, ``(nk - 1) ts`` as delayest reads a delay (a feedthrough nk = 0 counts as
        no dead time)."""
        ts = self.plant.ts
        return (max(self.nk - 1, 0) - max(self.nominal[2] - 1, 0)) * ts

    def describe(self) -> str:
        return describe_arx_change(self.nominal, self.plant, self.dead_time_change)

    def to_dict(self) -> dict[str, Any]:
        return {
            "structure": {"na": self.na, "nb": self.nb, "nk": self.nk},
            "nominal_structure": dict(zip(("na", "nb", "nk"), self.nominal, strict=True)),
            "a": list(self.plant.a),
            "b": list(self.plant.b),
            "dead_time_change": self.dead_time_change,
            "fit_heldout": self.fit_hold,
            "sse_heldout": self.sse_hold,
            "sse_heldout_nominal": self.sse_hold_nominal,
            "relative_improvement": self.rel_improvement,
            "p_value": self.p_value,
            "n_eff": self.n_eff,
            "description": self.describe(),
            "structures": self.structures,
        }


def describe_arx_change(
    nominal: tuple[int, int, int], plant: ArxPlant, dead_time_change: float, how: str = ""
) -> str:
    """An ARX re-fit in words: the structure before and after, ``how`` (the coefficients re-estimated with
    an effect), the dead time it changed and the poles it added."""
    na0, nb0, nk0 = nominal
    na, nb = len(plant.a) - 1, len(plant.b)
    parts = [f"ARX({na0},{nb0}) nk={nk0} -> ARX({na},{nb}) nk={plant.delay_samples}"]
    parts += [how] if how else []
    if dead_time_change:
        parts.append(f"dead time {dead_time_change:+.4g} s")
    if na > na0:
        parts.append(f"{na - na0} more pole(s)")
    return ", ".join(parts)


def simulate_arx(a: np.ndarray, b: np.ndarray, nk: int, u: np.ndarray) -> np.ndarray:
    """Free-run ARX simulation from rest: ``A(z^-1) y = z^-nk B(z^-1) u``."""
    return scipy.signal.lfilter(np.concatenate([np.zeros(nk), b]), a, u)


def negative_real_poles(a: Sequence[float] | np.ndarray) -> np.ndarray:
    """The poles of ``A(z^-1)`` on the closed negative real axis (z = 0 included): they have no continuous
    ZOH equivalent (:func:`fopidlab.models.discretization.discrete_to_continuous_zoh` refuses them)."""
    poles = np.roots(np.asarray(a, dtype=float))
    return np.sort(poles[(np.abs(poles.imag) < 1e-9) & (poles.real <= 0)].real)


def _fit_structure(
    u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, fit_mask: np.ndarray, hold_mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, int] | None:
    """Least squares on the fit blocks' equations: (a, b, held-out one-step prediction loss, its rows); None
    when too few equations or the fit is unstable."""
    X, k0 = arx_regressors(u, y, na, nb, nk)
    rows = fit_mask[k0:]
    if rows.sum() < 4 * (na + nb):
        return None
    theta, *_ = np.linalg.lstsq(X[rows], y[k0:][rows], rcond=None)
    b, a = theta[:nb], np.concatenate([[1.0], theta[nb:]])
    if np.any(np.abs(np.roots(a)) >= 1.0):  # an unstable fit cannot be simulated on the record
        return None
    h = hold_mask[k0:]
    loss = float(np.mean((y[k0:][h] - X[h] @ theta) ** 2))
    return a, b, loss, int(h.sum())


def _loadable(a: np.ndarray, nb: int) -> bool:
    """Stable and no pole on the closed negative real axis: the ARX has a continuous ZOH equivalent, which
    the simulator (and ``fopidlab simulate`` on the extended model) needs. ``ArxPlant`` pads A(z^-1) to the
    length of B(z^-1), so ``nb > na + 1`` puts poles at z = 0 (pure delays, which have none either)."""
    padded = np.concatenate([a, np.zeros(max(0, nb - a.size))])
    return bool(np.all(np.abs(np.roots(a)) < 1.0)) and negative_real_poles(padded).size == 0


def _output_error(
    u: np.ndarray, y: np.ndarray, a: np.ndarray, b: np.ndarray, nk: int, fit_mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Output-error refinement of an ARX's coefficients: least squares of the free-run simulation error on
    the fit blocks, from the equation-error estimate; the start is kept when the refinement does not lower
    the error."""
    nb = b.size
    scale = float(np.std(y)) or 1.0

    def resid(theta: np.ndarray) -> np.ndarray:
        aa = np.concatenate([[1.0], theta[nb:]])
        if np.any(np.abs(np.roots(aa)) >= 1.0):
            return np.full(int(fit_mask.sum()), 1e3 * scale)
        return (y - simulate_arx(aa, theta[:nb], nk, u))[fit_mask]

    theta0 = np.concatenate([b, a[1:]])
    r0 = resid(theta0)
    try:
        res = scipy.optimize.least_squares(resid, theta0, method="trf", max_nfev=40 * theta0.size)
    except (ValueError, np.linalg.LinAlgError):
        return a, b
    a1 = np.concatenate([[1.0], res.x[nb:]])
    if float(res.fun @ res.fun) >= float(r0 @ r0):
        return a, b
    return a1, res.x[:nb].copy()


def refit_arx(
    plant: ArxPlant,
    data: Data,
    fit_mask: np.ndarray,
    hold_mask: np.ndarray,
    max_lag: int,
    fix: Sequence[str] = (),
) -> Refit | None:
    """The delay and order search (module docstring) for an open-loop record sampled at the model's own
    ``ts``; None when it does not apply (another sampling time, closed loop) or finds no loadable model.
    ``fix``: ``delay`` keeps nk, ``orders`` keeps na and nb."""
    if data.kind != "open" or data.u is None or not math.isclose(data.dt, plant.ts, rel_tol=1e-6):
        return None
    u, y = data.u, data.y
    na0, nb0, nk0 = len(plant.a) - 1, len(plant.b), plant.delay_samples
    y_nom = simulate_arx(np.asarray(plant.a), np.asarray(plant.b), nk0, u)
    sse0 = float(np.sum((y - y_nom)[hold_mask] ** 2))
    n_hold = int(hold_mask.sum())

    def simulated(na: int, nb: int, k: int, refine: bool) -> tuple[float, np.ndarray, np.ndarray] | None:
        """(MDL of the held-out simulation error, a, b) of one structure, least squares on the fit blocks
        then (``refine``) output error; None when its least-squares fit is unstable."""
        got = _fit_structure(u, y, na, nb, k, fit_mask, hold_mask)
        if got is None:  # a start with a negative real pole is kept: the refinement may move it
            return None
        a, b = _output_error(u, y, got[0], got[1], k, fit_mask) if refine else (got[0], got[1])
        sse = float(np.sum((y - simulate_arx(a, b, k, u))[hold_mask] ** 2))
        return mdl(sse / n_hold, na + nb, n_hold), a, b

    # delayest: the delay at the nominal orders (every delay the same number of coefficients)
    nk = nk0
    if "delay" not in fix:
        by_delay = {k: simulated(na0, nb0, k, True) for k in range(max(10, 2 * nk0) + 1)}
        ok = {k: v[0] for k, v in by_delay.items() if v is not None}
        nk = min(ok, key=lambda k: ok[k]) if ok else nk0
    # arxstruc + selstruc at that delay: least squares for every order, output error for the best few
    orders = (
        [(na0, nb0)]
        if "orders" in fix
        else [(na, nb) for na in range(1, MAX_ORDER + 1) for nb in range(1, MAX_ORDER + 1)]
    )
    scored = []
    for na, nb in orders:
        got = simulated(na, nb, nk, False)
        if got is not None:
            scored.append((got[0], na, nb))
    scored.sort()
    refined = []
    for _, na, nb in scored:  # the best few that the simulator can load
        got = simulated(na, nb, nk, True)
        if got is not None and _loadable(got[1], nb):
            refined.append((got[0], na, nb, nk, got[1], got[2]))
        if len(refined) == OE_REFINED:
            break
    if not refined:
        return None
    _, na, nb, k, a, b = min(refined, key=lambda r: r[0])
    rows = [
        {"na": r[1], "nb": r[2], "nk": r[3], "mdl_heldout_simulation": r[0], "output_error": True}
        for r in sorted(refined, key=lambda r: r[0])
    ]
    yh = simulate_arx(a, b, k, u)
    sse1 = float(np.sum((y - yh)[hold_mask] ** 2))
    e = (y - yh)[hold_mask]
    d = na + nb
    n_eff = max(d + 2.0, e.size / tau_int(e, max_lag))
    rel = (sse0 - sse1) / sse0 if sse0 > 0 else 0.0
    f_stat = ((sse0 - sse1) / d) / (sse1 / (n_eff - d)) if sse1 > 0 and sse0 > sse1 else 0.0
    p = float(scipy.stats.f.sf(f_stat, d, n_eff - d)) if f_stat > 0 else 1.0
    return Refit(
        plant=ArxPlant(a=[float(x) for x in a], b=[float(x) for x in b], ts=plant.ts, delay_samples=k),
        na=na,
        nb=nb,
        nk=k,
        nominal=(na0, nb0, nk0),
        sse_hold=sse1,
        sse_hold_nominal=sse0,
        fit_hold=nrmse_fit(y[hold_mask], yh[hold_mask]),
        y=yh,
        p_value=p,
        rel_improvement=float(rel),
        n_eff=float(n_eff),
        structures=rows,
    )


# -- ARX: the coefficients re-estimated jointly with an effect -------------------------------------------

#: Catalogue effects *around* an ARX's difference equation: on the held input before it (actuator chain,
#: input map) or on its output after it (Wiener map; the sensor's fold, bias, drift, range, resolution).
#: With a held input the extended model is exactly "input side -> A y = z^-nk B u -> output side" at the
#: samples, so the joint fit runs on the difference equation (:class:`ArxAround`), not on the engine.
ARX_INPUT_SIDE = ("quantization", "saturation", "dead_zone", "backlash", "input_map")
ARX_OUTPUT_SIDE = ("offset", "sensor_clip", "sensor_quant", "output_map", "sensor_fold", "sensor_drift")
ARX_AROUND = (*ARX_INPUT_SIDE, *ARX_OUTPUT_SIDE)
#: Not carried by the ARX joint fit (a rate limit and friction, Stribeck's too, act within a sample; the
#: sensor's play is a per-sample loop, which doubled an ARX diagnosis' time in the joint fit;
#: ``fractional_order`` leaves an ARX unchanged): tried as given and on the re-fitted ARX as it is
ARX_NOT_JOINT = ("rate_limit", "friction", "stribeck", "stribeck_velocity", "fractional_order",
                 "sensor_hysteresis")  # fmt: skip
#: A non-monotonic output map: the linear structure search, blind to it, says nothing of the structure
#: under it, so its joint fit starts from the nominal ARX as well (:func:`joint_arx`)
NON_MONOTONIC = ("sensor_fold",)
#: Effects that are part of an ARX's own structure, which the re-fit already estimates: a gain error is the
#: scale of B, a dead time the delay nk (its fraction a change of B), a lag or a sensor lag (the same
#: operator on a linear plant) one more pole. With the coefficients free they are not identifiable on top.
ARX_STRUCTURE = ("gain", "dead_time", "lag", "sensor_lag")
#: the joint fit's delay search: nk within DELAYS samples of the re-fit's (an input nonlinearity the linear
#: structure search did not have shifts its delay: a backlash delays every reversal, a dead zone the start)
DELAYS = 3
JOINT_ROUNDS = 3  # alternations of the structure and the effects' sizes
PROFILE_GRID = 9  # points of an effect's coarse profile (then Brent's search in the best bracket)
INNER_STEPS = 6  # Gauss-Newton steps of one coefficient fit (warm started along the profile)
POLISH_STEPS = 200  # ... and of the last one, at the joint optimum
LEADING_SHARE = 0.05  # a leading input coefficient below this share of sum |b| is a zero (ArxJoint)


def mdl(v: float, d: int, n: int) -> float:
    return v * (1.0 + d * math.log(n) / n)  # selstruc's MDL: a loss V, d parameters, N samples


@dataclass
class ArxJoint:
    """An ARX re-fitted jointly with effects around it (:func:`joint_arx`), and the fit-block SSE of the
    sequential fit it started from (the effects' sizes on the re-fitted ARX with its coefficients held)."""

    plant: ArxPlant
    effects: dict[str, float]
    sse_fit: float
    sequential_sse_fit: float
    delays: list[int]

    @property
    def n_parameters(self) -> int:
        return len(self.plant.a) - 1 + len(self.plant.b)

    def dead_time_change(self, nominal_nk: int) -> float:
        """The dead time against the nominal's (nk - 1) ts, read at the first input coefficient that carries
        at least :data:`LEADING_SHARE` of B: the joint delay search may keep a shorter nk with a leading
        coefficient that fits to zero (the same model, the dead time one sample longer)."""
        b = np.abs(np.asarray(self.plant.b))
        first = int(np.flatnonzero(b >= LEADING_SHARE * b.sum())[0]) if b.sum() > 0 else 0
        nk = self.plant.delay_samples + first
        return (max(nk - 1, 0) - max(nominal_nk - 1, 0)) * self.plant.ts


#: one point of the joint fit: (MDL of the fit-block SSE, (na, nb, nk), coefficients [b, a_1..], effects)
Fitted = tuple[float, tuple[int, int, int], np.ndarray, dict[str, float]]


class ArxAround:
    """ARX difference equations with catalogue effects around them (:data:`ARX_AROUND`) on one open-loop
    record: their simulation, and the output-error least squares of the coefficients (and of the output
    offset, which enters linearly) at given effect sizes and structure, with the analytic Jacobian of the
    difference equation (``dy/db_j = z^-(nk+j) u / A``, ``dy/da_i = -z^-i y / A``, times the output side's
    slope; a sensor's resolution is passed straight through)."""

    def __init__(self, u: np.ndarray, y: np.ndarray, fit_mask: np.ndarray, ctx: Context, controller: Any):
        self.u, self.y, self.fit_mask, self.ctx = u, y, fit_mask, ctx
        self._loop = Loop(TransferFunctionPlant(num=[1.0], den=[1.0]), controller, [])  # the chain's host
        self._inputs: dict[tuple, np.ndarray] = {}

    def input_signal(self, effects: dict[str, float]) -> np.ndarray:
        """The measured input through the input map and the actuator chain of ``effects`` (in
        :func:`fopidlab.diagnosis.extensions.extended_loop`'s order), cached per input-side setting."""
        key = tuple(sorted((k, v) for k, v in effects.items() if k in ARX_INPUT_SIDE))
        if key not in self._inputs:
            w = apply_input_effects(effects, self.u, self.ctx)
            for nl in extended_loop(self._loop, dict(key))[0].nonlinearities:
                w = nl(w)
            if len(self._inputs) > 64:  # a profile visits a few dozen sizes: the memory stays bounded
                self._inputs.clear()
            self._inputs[key] = np.asarray(w, dtype=float)
        return self._inputs[key]

    def output(self, x: np.ndarray, effects: dict[str, float]) -> np.ndarray:
        if not any(k in effects for k in ARX_OUTPUT_SIDE):
            return x
        return apply_output_effects([effects], x[None, :], self.ctx)[0]

    def simulate(self, plant: ArxPlant, effects: dict[str, float]) -> np.ndarray:
        """One ARX with ``effects`` around it on the record's input."""
        x = simulate_arx(
            np.asarray(plant.a), np.asarray(plant.b), plant.delay_samples, self.input_signal(effects)
        )
        return self.output(x, effects)

    def sse(self, plant: ArxPlant, effects: dict[str, float]) -> float:
        """The fit blocks' squared simulation error of one ARX with ``effects`` around it."""
        e = (self.y - self.simulate(plant, effects))[self.fit_mask]
        return float(e @ e)

    def start(self, structure: tuple[int, int, int], effects: dict[str, float]) -> np.ndarray | None:
        """Equation-error least squares of a structure on the effects' input (a start; None: unstable)."""
        na, nb, nk = structure
        w = self.input_signal(effects)
        got = _fit_structure(w, self.y, na, nb, nk, self.fit_mask, self.fit_mask)
        return None if got is None else np.concatenate([got[1], got[0][1:]])

    def fit(
        self,
        effects: dict[str, float],
        structure: tuple[int, int, int],
        theta0: np.ndarray,
        steps: int = INNER_STEPS,
    ) -> Fitted:
        """Output-error least squares of the coefficients (and an offset) from ``theta0``: (MDL of the
        fit-block SSE, structure, coefficients, effects with the fitted offset); the MDL is infinite when
        the result is not loadable (:func:`_loadable`: the engine scores every candidate)."""
        na, nb, nk = structure
        y, mask, N = self.y, self.fit_mask, self.y.size
        w = self.input_signal(effects)
        with_offset = "offset" in effects
        smooth = {k: v for k, v in effects.items() if k != "sensor_quant"}
        h = 1e-6 * self.ctx.y_scale
        big = 1e3 * self.ctx.y_scale

        def unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
            e = {**effects, "offset": float(z[-1])} if with_offset else effects
            return np.concatenate([[1.0], z[nb : nb + na]]), z[:nb], e

        def delayed(s: np.ndarray, d: int) -> np.ndarray:
            return np.concatenate([np.zeros(d), s[: N - d]]) if d else s

        def resid(z: np.ndarray) -> np.ndarray:
            a, b, e = unpack(z)
            if np.any(np.abs(np.roots(a)) >= 1.0):
                return np.full(int(mask.sum()), big)
            r = (y - self.output(simulate_arx(a, b, nk, w), e))[mask]
            return r if np.all(np.isfinite(r)) else np.full(r.size, big)

        def jac(z: np.ndarray) -> np.ndarray:
            a, b, e = unpack(z)
            x = simulate_arx(a, b, nk, w)
            es = {**smooth, "offset": e["offset"]} if with_offset else smooth
            g0 = self.output(x, es)
            slope = (self.output(x + h, es) - g0) / h
            wf, xf = scipy.signal.lfilter([1.0], a, w), scipy.signal.lfilter([1.0], a, x)
            cols = [delayed(wf, nk + j) for j in range(nb)] + [-delayed(xf, i) for i in range(1, na + 1)]
            J = np.column_stack(cols) * slope[:, None]
            if with_offset:
                J = np.column_stack([J, (self.output(x, {**es, "offset": e["offset"] + h}) - g0) / h])
            J = -J[mask]
            return np.where(np.isfinite(J), J, 0.0)

        z0 = np.concatenate([theta0, [float(effects.get("offset", 0.0))]]) if with_offset else theta0
        z, r = gauss_newton(resid, jac, z0, steps)
        a, _, e = unpack(z)
        ok = _loadable(a, nb) and not np.all(r == big)
        score = mdl(float(r @ r), na + nb, int(mask.sum())) if ok else math.inf
        return score, structure, z[: nb + na], dict(e)


def gauss_newton(
    resid: Callable[[np.ndarray], np.ndarray],
    jac: Callable[[np.ndarray], np.ndarray],
    z0: np.ndarray,
    iterations: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Damped Gauss-Newton on ``|resid(z)|^2`` (the prediction-error method's iteration, Ljung, *System
    Identification*, 2nd ed., sec. 10.2): the least-squares step of the Jacobian, halved until the loss
    drops (at most 6 times), stopped after ``iterations`` steps or when a step gains less than 1e-9 of the
    loss. Why not scipy's trust-region solver: this problem has a handful of parameters and an analytic
    Jacobian, and the solver's own overhead per call was most of the joint fit's time. Returns (z, its
    residual)."""
    z, r = z0, resid(z0)
    cost = float(r @ r)
    for _ in range(iterations):
        try:
            step = np.linalg.lstsq(jac(z), -r, rcond=None)[0]
        except np.linalg.LinAlgError:
            break
        for _halving in range(7):
            z_new = z + step
            r_new = resid(z_new)
            c_new = float(r_new @ r_new)
            if c_new < cost:
                break
            step = 0.5 * step
        else:
            break
        gain, z, r, cost = cost - c_new, z_new, r_new, c_new
        if gain <= 1e-9 * cost:
            break
    return z, r


def _profile(
    at: Callable[[float], Fitted], name: str, best: Fitted, ctx: Context, refine: bool = True
) -> Fitted:
    """One effect's size profiled: ``at(size)`` (the coefficients re-fitted) on a coarse grid over its
    range, then (``refine``) Brent's bounded search in the bracket around the best grid point (the fit SSE
    is sharp in a backlash's size: 1.5 % off costs 4 % of it on the seeded case of
    tests/test_diagnosis_refit.py)."""
    ext = EXTENSIONS[name]
    lo, hi = ext.bounds(ctx)
    grid = np.unique(np.concatenate([ext.grid(ctx, PROFILE_GRID), [best[3][name]]]))
    grid = grid[(grid >= lo) & (grid <= hi)] if math.isfinite(lo) and math.isfinite(hi) else grid
    for v in grid:
        best = min(best, at(float(v)), key=lambda r: r[0])
    i = int(np.argmin(np.abs(grid - best[3][name])))
    a, b = float(grid[max(i - 1, 0)]), float(grid[min(i + 1, grid.size - 1)])
    if refine and b > a:
        found = [best]

        def score(v: float) -> float:
            found.append(at(float(v)))
            return found[-1][0] if math.isfinite(found[-1][0]) else 1e300

        scipy.optimize.minimize_scalar(
            score, bounds=(a, b), method="bounded", options={"xatol": 1e-3 * (b - a), "maxiter": 25}
        )
        best = min(found, key=lambda r: r[0])
    return best


def joint_arx(
    refit: Refit,
    data: Data,
    fit_mask: np.ndarray,
    ctx: Context,
    effects: dict[str, float],
    controller: Any,
    fix: Sequence[str] = (),
    screen: float = 0.05,
    rounds: int = JOINT_ROUNDS,
    nominal: ArxPlant | None = None,
) -> ArxJoint | None:
    """The re-fitted ARX's coefficients re-estimated jointly with ``effects`` (all in :data:`ARX_AROUND`;
    their values the sequential fit's, on the re-fitted ARX as it is), on the fit blocks. Alternately: the
    structure -- nk within :data:`DELAYS` samples of the re-fit's (or, under a :data:`NON_MONOTONIC` map, the
    ``nominal``'s: a second start) and orders up to theirs (a linear search may add a pole to mimic a
    nonlinearity), by MDL on the fit blocks; ``fix: [delay]`` / ``[orders]`` keep them -- and each effect's
    size profiled over its range (:func:`_profile`), the coefficients (and an offset) by output-error least
    squares at every point, warm started. Why a profile and not one least squares over everything: backlash,
    dead zone and the quantizers are not smooth in their size, and the size the model as given prefers is
    often across a ridge from the joint optimum. None when no loadable fit exists."""
    assert data.u is not None
    around = ArxAround(data.u, data.y, fit_mask, ctx, controller)
    k_r = refit.nk
    nominal = nominal if any(k in NON_MONOTONIC for k in effects) else None
    n_struct = (refit.na, refit.nb, k_r) if nominal is None else (
        len(nominal.a) - 1, len(nominal.b), nominal.delay_samples)  # fmt: skip
    centres = sorted({k_r, n_struct[2]})
    delays = sorted({k for c in centres for k in range(max(0, c - DELAYS), c + DELAYS + 1)})
    delays = [k_r] if "delay" in fix else delays
    na_max, nb_max = max(refit.na, n_struct[0]), max(refit.nb, n_struct[1])
    orders = (
        [(refit.na, refit.nb)]
        if "orders" in fix
        else [(na, nb) for na in range(1, na_max + 1) for nb in range(1, nb_max + 1)]
    )

    def structures(first: bool, now: tuple[int, int, int]) -> list[tuple[int, int, int]]:
        """Every delay and order the first time; then the delays next to the current one at its orders,
        and the orders at its delay."""
        if first:
            return [(na, nb, k) for k in delays for na, nb in orders]
        near = [(now[0], now[1], k) for k in delays if abs(k - now[2]) == 1]
        return near + [(na, nb, now[2]) for na, nb in orders if (na, nb) != now[:2]]

    r_struct = (refit.na, refit.nb, k_r)
    theta_r = np.concatenate([refit.plant.b, refit.plant.a[1:]])
    best = around.fit(dict(effects), r_struct, theta_r)
    names = [k for k in effects if k != "offset" and math.isfinite(effects[k])]

    def state(f: Fitted) -> tuple:
        return f[1], tuple(f[3].get(n) for n in names)

    def profiles(best: Fitted, refine: bool) -> Fitted:
        for name in names:
            now = best

            def at(v: float, n: str = name, f: Fitted = now) -> Fitted:
                return around.fit({**f[3], n: v}, f[1], f[2])

            best = _profile(at, name, now, ctx, refine)
        return best

    # screening: the sizes on a coarse grid at the re-fit's structure; an effect that does not lower the
    # re-fit only's fit-block criterion by ``screen`` (the diagnosis' min_improvement) there is not searched
    # further: that coarse fit is its candidate (bounded cost: most of the catalogue is absent on a record)
    best = profiles(best, refine=False)
    if nominal is not None and n_struct != r_struct:  # the nominal's own structure and coefficients
        alt = around.fit(dict(effects), n_struct, np.concatenate([nominal.b, nominal.a[1:]]))
        best = min(best, profiles(alt, refine=False), key=lambda r: r[0])
    if best[0] > (1.0 - screen) * around.fit({}, r_struct, theta_r)[0]:
        rounds = 0
    for round_ in range(rounds):
        before = state(best)
        for st in structures(round_ == 0, best[1]):  # at the current sizes, each from its least-squares start
            start = around.start(st, best[3]) if st != best[1] else None
            if start is not None:
                best = min(best, around.fit(best[3], st, start), key=lambda r: r[0])
        best = profiles(best, refine=True)
        if state(best) == before:
            break
    if not math.isfinite(best[0]):
        return None
    polished = around.fit(best[3], best[1], best[2], steps=POLISH_STEPS)  # converged at the optimum
    _, (_, nb, k), theta, eff = min(best, polished, key=lambda r: r[0])
    plant = ArxPlant(a=[1.0, *(float(c) for c in theta[nb:])], b=[float(c) for c in theta[:nb]],
                     ts=refit.plant.ts, delay_samples=int(k))  # fmt: skip
    return ArxJoint(plant=plant, effects=eff, sse_fit=around.sse(plant, eff),
                    sequential_sse_fit=around.sse(refit.plant, effects), delays=delays)  # fmt: skip


# -- transfer functions: gain, coefficients, own dead time -----------------------------------------------


class TfParameters:
    """A plant's transfer function as ``K N(s) / D(s) e^{-sL}`` (module docstring) and its free parameters.

    Names: ``gain``, ``num[i]`` / ``den[i]`` (index into the normalised coefficient lists, descending powers
    of s as the config writes them), ``delay`` (only when the model has a dead time of its own)."""

    def __init__(self, plant: Plant, fix: Sequence[str] = (), delay_unit: float = 1.0) -> None:
        num, den = plant.transfer_function()
        num = np.trim_zeros(np.asarray(num, dtype=float), "f")
        den = np.trim_zeros(np.asarray(den, dtype=float), "f")
        jn, jd = int(np.flatnonzero(num)[-1]), int(np.flatnonzero(den)[-1])
        self.gain0 = float(num[jn] / den[jd])
        self.num0, self.den0 = num / num[jn], den / den[jd]
        self.delay0 = float(plant.delay)
        self._slots: list[tuple[str, str, int]] = [("gain", "gain", 0)]
        self._slots += [(f"num[{i}]", "num", i) for i in range(num.size) if i != jn and num[i] != 0]
        self._slots += [(f"den[{i}]", "den", i) for i in range(den.size) if i != jd and den[i] != 0]
        if self.delay0 > 0:
            self._slots.append(("delay", "delay", 0))
        self.delay_unit = delay_unit  # the delay's offset is additive, in these units (the sample time)
        self.names = tuple(s[0] for s in self._slots)
        self.fixed = tuple(n for n in self.names if n in fix)
        self.free = tuple(n for n in self.names if n not in fix)

    def without(self, names: Sequence[str]) -> TfParameters:
        """The same model with ``names`` fixed as well (a parameter an extension already carries: the gain
        error is the gain, an added dead time the delay)."""
        out = object.__new__(TfParameters)
        out.__dict__.update(self.__dict__)
        out.fixed = tuple(n for n in self.names if n in self.fixed or n in names)
        out.free = tuple(n for n in self.names if n not in out.fixed)
        return out

    def nominal_values(self) -> dict[str, float]:
        return self.values(np.zeros(len(self.free)))

    def values(self, x: np.ndarray) -> dict[str, float]:
        """Every parameter's value (name -> value) at the offsets ``x`` of the free ones (log scale; the delay
        additive in ``delay_unit``)."""
        step = dict(zip(self.free, np.asarray(x, dtype=float), strict=True))
        out = {}
        for name, kind, i in self._slots:
            base = {"gain": self.gain0, "delay": self.delay0}.get(
                kind, self.num0[i] if kind == "num" else self.den0[i]
            )
            if kind == "delay":
                out[name] = max(0.0, float(base + self.delay_unit * step.get(name, 0.0)))
            else:
                out[name] = float(base * math.exp(step.get(name, 0.0)))
        return out

    def plant(self, x: np.ndarray) -> TransferFunctionPlant:
        v = self.values(x)
        num, den = self.num0.copy(), self.den0.copy()
        for name, kind, i in self._slots:
            if kind == "num":
                num[i] = v[name]
            elif kind == "den":
                den[i] = v[name]
        return TransferFunctionPlant(
            num=[float(c) for c in v["gain"] * num],
            den=[float(c) for c in den],
            delay=v["delay"] if "delay" in v else 0.0,
        )

    def describe(self, x: np.ndarray) -> str:
        """The changes in words: every free parameter that moved by more than 0.5 %, and the time constants
        (real poles) or natural frequencies and damping (complex pairs) before and after."""
        v0, v1 = self.nominal_values(), self.values(x)
        moved = [f"{n} {v0[n]:.4g} -> {v1[n]:.4g}" for n in self.free if abs(v1[n] / v0[n] - 1) > 5e-3]
        before, after = _pole_words(self.den0), _pole_words(self.plant(x).transfer_function()[1])
        if before != after:
            moved.append(f"poles {before} -> {after}")
        return ", ".join(moved) if moved else "parameters unchanged"


def _pole_words(den: np.ndarray) -> str:
    """Time constants of the real poles, (wn, zeta) of the complex pairs, integrators counted."""
    words = []
    for p in sorted(np.roots(den), key=lambda p: (abs(p), p.imag)):
        if abs(p) < 1e-12:
            words.append("integrator")
        elif abs(p.imag) < 1e-9 * abs(p):
            words.append(f"tau {-1.0 / p.real:.4g} s")
        elif p.imag > 0:
            words.append(f"wn {abs(p):.4g} rad/s zeta {-p.real / abs(p):.3g}")
    return "[" + ", ".join(words) + "]"


def fit_parameters(
    run: Callable[[list[tuple[Plant, dict[str, float]]]], np.ndarray],
    params: TfParameters,
    y: np.ndarray,
    fit_mask: np.ndarray,
    x0: np.ndarray | None = None,
    effects: dict[str, float] | None = None,
    max_nfev: int = 15,
) -> tuple[np.ndarray, dict[str, float]]:
    """Least squares of the fit blocks' simulation error over ``params.free`` (the plant's log-scale offsets,
    module docstring; the dead time additive in samples, bounded at zero) and, jointly, the positive finite
    parameters of ``effects`` (log scale; an offset additive in output units; zero and infinite values stay:
    an absent effect or a limit never reached). ``run`` simulates a batch of (plant, effects) and returns
    their outputs, (batch, N); the forward-difference Jacobian is one batched call. Returns (x, effects)."""
    effects = dict(effects or {})
    x0 = np.zeros(len(params.free)) if x0 is None else np.asarray(x0, dtype=float)
    moved = [k for k, v in effects.items() if math.isfinite(v) and (v > 0 or k == "offset")]
    if not params.free and not moved:
        return x0, effects
    y_scale = float(np.std(y)) or 1.0
    big = 1e3 * y_scale
    i_delay = params.free.index("delay") if "delay" in params.free else -1
    m = len(params.free)

    def unpack(z: np.ndarray) -> tuple[Plant, dict[str, float]]:
        e = dict(effects)
        for k, zi in zip(moved, z[m:], strict=True):
            e[k] = effects[k] + y_scale * zi if k == "offset" else effects[k] * math.exp(zi)
        return params.plant(z[:m]), e

    def resid_of(yh: np.ndarray) -> np.ndarray:
        r = (y - yh)[fit_mask]
        return r if np.all(np.isfinite(r)) else np.full(r.size, big)

    cache: dict[bytes, np.ndarray] = {}

    def fun(z: np.ndarray) -> np.ndarray:
        key = np.asarray(z, dtype=float).tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = resid_of(run([unpack(z)])[0])
        return cache[key]

    h = 1e-4

    def jac(z: np.ndarray) -> np.ndarray:
        r0 = fun(z)
        eye = np.eye(z.size)
        Y = run([unpack(z + h * eye[i]) for i in range(z.size)])
        return np.column_stack([(resid_of(Y[i]) - r0) / h for i in range(z.size)])

    z0 = np.concatenate([x0, np.zeros(len(moved))])
    # log-scale offsets within a factor e^20 (no overflow on a wild step); additive ones unbounded
    lower, upper = np.full(z0.size, -LOG_RANGE), np.full(z0.size, LOG_RANGE)
    if i_delay >= 0:  # the delay's offset is additive (params.plant): it may reach zero, not below
        lower[i_delay], upper[i_delay] = -params.delay0 / params.delay_unit, np.inf
    for j, k in enumerate(moved):
        if k == "offset":
            lower[m + j], upper[m + j] = -np.inf, np.inf
    z0 = np.clip(z0, lower + 1e-12, upper - 1e-12)
    try:
        res = scipy.optimize.least_squares(
            fun, z0, jac=jac, method="trf", max_nfev=max_nfev, bounds=(lower, upper)
        )
    except (ValueError, np.linalg.LinAlgError, ConfigError):
        return x0, effects
    r_best, r_start = res.fun, fun(z0)
    z = res.x if float(r_best @ r_best) < float(r_start @ r_start) else z0
    plant_x = z[:m]
    return plant_x, unpack(z)[1]
