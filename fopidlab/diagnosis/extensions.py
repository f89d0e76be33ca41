"""The catalogue of model extensions a diagnosis tries, and the extended loop they build.

Each extension (dead time, extra first-order lag, gain error, output offset, backlash, dead zone, actuator
saturation, input quantization; on the sensor side the sensor range, a sensor lag and the sensor's
resolution; level-dependent gains as a static input map, Hammerstein, or output map, Wiener) has one scalar
parameter, a neutral value (the nominal model), a search range derived from the record (:class:`Context`)
and a smallest size the record resolves (:func:`resolvable`): below it an effect is reported but never named.
:func:`extended_loop` applies a set of effects to the nominal loop: plant changes (gain, delay, lag, sensor
lag) go into the plant, input nonlinearities are put in front of it; the static maps of the measured output
(:func:`apply_output_effects`) and of the measured input (:func:`apply_input_effects`) act outside the
engine's loop, which is why they are tried on open-loop records only (:attr:`Extension.open_loop_only`).

Where a sensor effect sits in a closed loop: the controller sees the *measured* output. A sensor lag H(s)
then gives ``y_meas = H P u`` with ``u = C (r - y_meas)``, and an extra plant lag gives ``y_meas = P H u``
with the same ``u``: for a linear plant the two are one operator on (r, u, y_meas), in open and in closed
loop alike, and the engine simulates the sensor lag exactly as a plant lag. They differ only where a
nonlinearity sits between the two places (an actuator lag in front of a saturation or backlash, a Wiener map
ahead of the sensor), which this catalogue does not simulate: the diagnosis names them as a pair the record
cannot separate (:attr:`Extension.same_record_as`). A static map of the output (clip, resolution, Wiener)
inside the feedback path needs an element the engine does not have, so those are open-loop only.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numba
import numpy as np

from fopidlab.diagnosis.stribeck import fit_stribeck
from fopidlab.models.nonlinearities import Backlash, DeadZone, Nonlinearity, Quantizer, Saturation
from fopidlab.models.plants import ArxPlant, DcMotorPlant, FractionalPlant, Plant, TransferFunctionPlant
from fopidlab.sim.engine import Loop

CAUSES = (
    "none",
    "unexplained",
    "dead_time",
    "lag",
    "gain",
    "offset",
    "backlash",
    "dead_zone",
    "saturation",
    "quantization",
    "sensor_clip",
    "sensor_lag",
    "sensor_quant",
    "output_map",
    "input_map",
    "sensor_fold",
    "sensor_hysteresis",
    "sensor_drift",
    "rate_limit",
    "friction",
    "stribeck",
    "stribeck_velocity",
    "fractional_order",
)


@dataclass
class Context:
    """What the extensions' parameter ranges are scaled by."""

    dt: float
    T: float  # record length
    u_scale: float  # typical magnitude of the actuator-side signal (99.5th percentile of |u|)
    y_scale: float = 1.0  # standard deviation of the measured output
    u_typical: float = 1.0  # median |u|: the level the actuator mostly works at
    y_max: float = math.inf  # largest measured output (deviation units): where a sensor's range can end
    y_peak: float = 1.0  # largest |measured output| (deviation units): the level a Wiener map is scaled by
    y_origin: float = 0.0  # the output offset removed from the record: a sensor's resolution grid is absolute
    y_min: float = -math.inf  # smallest measured output (deviation units): where a folding sensor's floor is
    u_span: float = 1.0  # peak-to-peak of the actuator-side signal: the largest step a rate limit slows


#: Smallest effect a record resolves (below it an extension is reported but never named): a dead time or lag
#: of a quarter sample, a 2 % gain error, an offset of 1 % of the output's spread, a backlash, dead zone or
#: quantization step of 2 % of the actuator's typical (median) level,
#: a saturation limit at least 2 % below its peak. Why: a
#: nominal loop with a quantizer (Sousa & Barreto's A/D converter) responds discontinuously to its parameters,
#: and a sub-resolution "effect" can shift a quantization limit cycle into a lucky phase with the noise.
def resolvable(name: str, value: float, ctx: Context) -> bool:
    if not math.isfinite(value):
        return False
    own = EXTENSIONS[name].resolvable(value) if name in EXTENSIONS else None
    if own is not None:  # a plug-in extension's own rule (fractional_order)
        return own
    if name in ("dead_time", "lag"):
        return value >= 0.25 * ctx.dt
    if name == "gain":
        return value > 0 and abs(math.log(value)) >= 0.02
    if name == "offset":
        return abs(value) >= 0.01 * ctx.y_scale
    if name == "saturation":
        return value <= 0.98 * ctx.u_scale
    if name == "sensor_clip":
        return True  # a limit above the model's peak changes nothing and is never significant
    if name == "sensor_lag":
        return value >= 0.25 * ctx.dt
    if name == "sensor_quant":
        return value >= 0.02 * ctx.y_scale
    if name in ("output_map", "input_map"):
        return abs(value) >= 0.02  # the gain at the peak level changes by at least 2 %
    if name == "sensor_fold":
        return True  # a fold below the output's range changes nothing and is never significant
    if name == "sensor_hysteresis":
        return value >= 0.01 * ctx.y_scale
    if name == "sensor_drift":
        return abs(value) * ctx.T >= 0.02 * ctx.y_scale  # drifts by 2 % of the output's spread at least
    if name == "rate_limit":
        return value * 2.0 * ctx.dt <= ctx.u_span
    if name == "friction":
        return value >= 0.02 * ctx.u_typical  # the largest step takes two samples at least
    return value >= 0.02 * ctx.u_typical


class Extension(ABC):
    """One model extension: a named scalar parameter, its range, and how it changes the model.

    ``neutral`` is the parameter value at which the extension leaves the model unchanged (the nominal).
    """

    name: ClassVar[str]
    label: ClassVar[str]
    unit: ClassVar[str]
    neutral: ClassVar[float] = 0.0
    log_grid: ClassVar[bool] = False
    description: ClassVar[str]
    #: an effect in the feedback path that the engine's loop has no element for (a static map of the measured
    #: output or of the input outside the actuator chain): tried on open-loop records only
    open_loop_only: ClassVar[bool] = False
    #: the extension whose simulated record this one's equals for every parameter value (one operator on the
    #: record): not tried separately when both are in the catalogue, and named as a pair the record cannot
    #: separate when the other is found
    same_record_as: ClassVar[str | None] = None
    #: an effect the input does not drive (a function of time alone): told from a slow disturbance only
    #: when it moves the output by several residual standard deviations (``Fitter.score``)
    disturbance_like: ClassVar[bool] = False
    #: tried only when named in ``diagnose.extensions`` (not in the default catalogue): a costly search
    opt_in: ClassVar[bool] = False
    #: the effect this one refines (its parameters are fitted only on top of it, by that extension's
    #: :meth:`after_fit`): never tried alone nor as the second effect of a pair
    companion_of: ClassVar[str | None] = None

    @abstractmethod
    def bounds(self, ctx: Context) -> tuple[float, float]:
        """Search interval of the parameter."""

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        lo, hi = self.bounds(ctx)
        if self.log_grid:
            g = np.geomspace(lo, hi, n)
        else:
            g = np.linspace(lo, hi, n)
        return np.unique(np.concatenate([g, [self.neutral]]))

    def resolvable(self, value: float) -> bool | None:
        """Whether the record resolves ``value``, where the extension has its own rule (None: see
        :func:`resolvable`)."""
        return None

    def profile_sizes(self, ctx: Context) -> list[float] | None:
        """The sizes the joint re-fit starts from (None: a geometric spread, ``fit._profile_start``)."""
        return None

    def on_plant(self, plant: Plant, value: float) -> Plant:
        """The plant a plug-in extension changes (:func:`extended_loop`; the built-in ones act there)."""
        return plant

    def after_fit(self, fitter: Any, effects: dict[str, float]) -> dict[str, float]:
        """The effect set ``Fitter.fit_one`` returns once this extension's parameter is fitted: ``effects``
        itself, or a refinement of it that a companion extension adds where it is significant (Coulomb
        friction -> a Stribeck curve, :func:`fopidlab.diagnosis.stribeck.fit_stribeck`)."""
        return effects


class DeadTime(Extension):
    name = "dead_time"
    label = "additional dead time L"
    unit = "s"
    description = "a transport delay the model does not have (the response starts later than simulated)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 0.2 * ctx.T

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        """0 and a geometric grid from a quarter sample to a fifth of the record: dead times of a fraction of
        a sample and of hundreds of samples are both bracketed, and the zoom refines within the bracket."""
        return np.concatenate([[0.0], np.geomspace(0.25 * ctx.dt, 0.2 * ctx.T, n - 1)])


class Lag(Extension):
    name = "lag"
    label = "extra first-order lag time constant"
    unit = "s"
    log_grid = True
    description = "an unmodelled first-order lag 1/(tau s + 1) (sensor or actuator dynamics)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.25 * ctx.dt, 0.2 * ctx.T

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        return np.concatenate([[0.0], super().grid(ctx, n)])


class Gain(Extension):
    name = "gain"
    label = "gain factor"
    unit = "x"
    neutral = 1.0
    log_grid = True
    description = "a static gain error (the plant is more or less sensitive than modelled)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.25, 4.0


class Offset(Extension):
    name = "offset"
    label = "output offset"
    unit = "output units"
    description = "a constant bias of the measured output (sensor offset, wrong operating point)"

    def bounds(self, ctx: Context) -> tuple[float, float]:  # fitted in closed form, the range is nominal
        return -math.inf, math.inf


class BacklashExt(Extension):
    name = "backlash"
    label = "backlash half-width H"
    unit = "input units"
    description = "play in the actuator or gears (the output holds while the input reverses)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 0.5 * ctx.u_scale


class DeadZoneExt(Extension):
    name = "dead_zone"
    label = "dead-zone half-width"
    unit = "input units"
    description = "an input dead band (small commands do not move the plant: static friction, driver offset)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 0.9 * ctx.u_scale


class SaturationExt(Extension):
    name = "saturation"
    label = "actuator limit (symmetric)"
    unit = "input units"
    description = "actuator saturation (large commands are clipped)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.05 * ctx.u_scale, 1.05 * ctx.u_scale

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        lo, hi = self.bounds(ctx)
        return np.linspace(lo, hi, n)


class QuantizationExt(Extension):
    name = "quantization"
    label = "input quantization step"
    unit = "input units"
    description = "a coarse actuator resolution (the command moves in steps)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 0.5 * ctx.u_scale


class SensorClipExt(Extension):
    """The measurement saturates at the top of the sensor's range: ``y_meas = min(y, limit)``. An output-side
    effect, distinct from an actuator saturation (which clips the input, so both signs and the dynamics after
    it); open-loop records only (in a loop the controller would act on the clipped value)."""

    open_loop_only = True
    name = "sensor_clip"
    label = "sensor range (upper limit of the measured output)"
    unit = "output units"
    neutral = math.inf
    description = "the sensor's range ends below the true output (the measurement is clipped at the top)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        top = ctx.y_max if math.isfinite(ctx.y_max) else 1.0
        return top - 2.0 * ctx.y_scale, top + 0.05 * ctx.y_scale

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        lo, hi = self.bounds(ctx)
        return np.linspace(lo, hi, n)


class SensorLagExt(Lag):
    """A first-order filter on the measured output (a thermocouple's sheath, a filtered transmitter).
    Simulated as a plant lag, which it equals on the record (module docstring: the controller of a closed loop
    sees the measured output either way)."""

    name = "sensor_lag"
    label = "sensor time constant (first-order filter on the measured output)"
    description = "a slow sensor: the measured output is the true one through 1/(tau s + 1)"
    same_record_as = "lag"


class SensorQuantExt(Extension):
    """The sensor's resolution: ``y_meas = q round((y + y0) / q) - y0`` on the absolute scale (``y0`` the
    offset removed from the record), an A/D converter or a display's last digit. Open-loop records only (a
    controller would act on the quantized value)."""

    name = "sensor_quant"
    label = "sensor resolution (quantization step of the measured output)"
    unit = "output units"
    open_loop_only = True
    description = "a coarse sensor resolution (the measured output moves in steps)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 1.0 * ctx.y_scale


class OutputMapExt(Extension):
    """A level-dependent gain on the output side (a Wiener model: a linear plant followed by a static map), as
    a tank's level against its volume: ``y_meas = y + c y^2 / y_peak`` (deviation variables, ``y_peak`` the
    largest measured |y|): the local gain is ``1 + 2 c y / y_peak``, the map is monotonic over the record's
    range for |c| <= 1/2, and the gain error (a separate extension) is its linear part."""

    name = "output_map"
    label = "level-dependent output gain c (Wiener map y + c y^2 / y_peak)"
    unit = "-"
    open_loop_only = True
    description = "a static output nonlinearity: the process' gain changes with its output level (Wiener)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return -0.5, 0.5


class InputMapExt(OutputMapExt):
    """A level-dependent gain on the input side (a Hammerstein model: a static map ahead of a linear plant),
    as a valve's characteristic: ``v = u + c u^2 / u_scale`` (deviation variables, ``u_scale`` the input's
    99.5th percentile magnitude), applied to the measured input. Open-loop records only: in a loop it would
    sit between the controller and the actuator chain, where the engine has no such element."""

    name = "input_map"
    label = "level-dependent input gain c (Hammerstein map u + c u^2 / u_scale)"
    description = "a static input nonlinearity: the process' gain changes with the input level (Hammerstein)"


class SensorFoldExt(Extension):
    """A sign-blind (rectifying) sensor: ``y_meas = c + |y - c|``, the output folded about the level ``c``
    (deviation units; an absolute zero at ``c = -y_origin``): a speed sensor that sees |omega|, an envelope
    detector. Open-loop records only. Its search range sits at the bottom of the measured output, where a
    fold leaves its floor; ``-inf`` is no fold."""

    open_loop_only = True
    name = "sensor_fold"
    label = "fold level c of a sign-blind sensor (y_meas = c + |y - c|)"
    unit = "output units"
    neutral = -math.inf
    description = "a sign-blind (rectifying) sensor: the measured output is |x| about a level"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        bottom = ctx.y_min if math.isfinite(ctx.y_min) else -1.0
        return bottom - 1.0 * ctx.y_scale, bottom + 0.5 * ctx.y_scale

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        lo, hi = self.bounds(ctx)
        return np.concatenate([[-math.inf], np.linspace(lo, hi, n)])


class SensorHysteresisExt(Extension):
    """Play (hysteresis) in the sensor path: ``y_meas = play_H(y)``, the backlash operator of half-width
    ``H`` applied to the measured output (a pointer with friction, a magnetic sensor). Distinct from backlash
    before the plant, which delays and flattens the *input* and so the plant's response to each reversal;
    here the true output is only read with a lag of ``H`` after each reversal. Open-loop records only."""

    open_loop_only = True
    name = "sensor_hysteresis"
    label = "sensor play (hysteresis) half-width H"
    unit = "output units"
    description = "hysteresis in the sensor path: the reading holds while the output reverses"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 0.5 * ctx.y_scale


class SensorDriftExt(Extension):
    """A sensor offset that drifts linearly: ``y_meas = y + d (t - T / 2)`` (centred on the record, so that
    it is orthogonal to the constant offset, which stays a separate effect). Open-loop records only."""

    open_loop_only = True
    disturbance_like = True
    name = "sensor_drift"
    label = "sensor drift rate d (y_meas = y + d (t - T/2))"
    unit = "output units / s"
    description = "a sensor offset that drifts linearly with time"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        r = 2.0 * ctx.y_scale / max(ctx.T, ctx.dt)
        return -r, r


class RateLimitExt(Extension):
    """An actuator rate limit: the command moves by at most ``r dt`` per sample (a slew-rate-limited drive,
    a valve's stroking speed), applied to the measured input (open loop only, like the input map: in a
    loop it would sit between the controller and the actuator chain). ``inf`` is no limit; the range runs
    from the largest input step taken in one sample down to one taking a fifth of the record."""

    open_loop_only = True
    name = "rate_limit"
    label = "actuator rate limit r"
    unit = "input units / s"
    neutral = math.inf
    log_grid = True
    description = "an actuator rate limit: steps of the command become ramps"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return ctx.u_span / (0.2 * max(ctx.T, ctx.dt)), ctx.u_span / ctx.dt

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        lo, hi = self.bounds(ctx)
        return np.geomspace(lo, hi, n)


class FrictionExt(Extension):
    """Coulomb friction at the actuator side of a force-in, velocity-out stage: the plant sees
    ``u - Fc sign(y)``, y its own output (the velocity), and sticks while ``|u| < Fc`` at rest. Unlike a
    dead zone (which subtracts the width from the *command*, whatever the plant does) the friction force
    depends on the output's sign: it brakes a coasting stage and holds a reversal. Simulated by the engine's
    closed loop with the measured input as its input disturbance (:mod:`fopidlab.diagnosis.friction`);
    open-loop records only (in a loop the controller already occupies the engine's feedback path)."""

    open_loop_only = True
    name = "friction"
    label = "Coulomb friction level Fc (plant input u - Fc sign(y))"
    unit = "input units"
    description = "Coulomb friction at the actuator (a force opposing the motion, sticking at rest)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 0.9 * ctx.u_scale

    def after_fit(self, fitter: Any, effects: dict[str, float]) -> dict[str, float]:
        """Coulomb friction found alone: the Stribeck curve tried on top of it (when ``stribeck`` is in the
        catalogue), kept only where it explains the record significantly better. Not on top of another
        effect (a pair's second member is scored with one parameter: the Stribeck curve has two more)."""
        names = fitter.s.extensions or default_catalogue()
        if StribeckExt.name not in names or set(effects) != {self.name} or not effects[self.name] > 0:
            return effects
        return fit_stribeck(fitter, effects, EXTENSIONS["stribeck_velocity"].bounds(fitter.sim.ctx))


class StribeckExt(Extension):
    """The Stribeck effect on top of Coulomb friction (Armstrong-Helouvry, Dupont & Canudas de Wit 1994):
    the friction level falls with speed from the static (breakaway) level ``Fs = Fc + dF`` at rest to the
    Coulomb level ``Fc`` over the Stribeck velocity ``vs`` (:class:`StribeckVelocityExt`):
    ``u - sign(y) (Fc + dF exp(-(y / vs)^2))``. The parameter is ``dF = Fs - Fc`` (0: Coulomb). Fitted only
    with friction, with its velocity (:func:`fopidlab.diagnosis.stribeck.fit_stribeck`), and kept only when
    it beats Coulomb friction alone by the F test with its two parameters."""

    open_loop_only = True
    companion_of = "friction"
    name = "stribeck"
    label = "Stribeck excess of the static over the Coulomb friction level Fs - Fc"
    unit = "input units"
    description = (
        "a Stribeck curve: the friction force falls with speed from a higher static (breakaway) level to "
        "the Coulomb level"
    )

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 0.9 * ctx.u_scale

    def resolvable(self, value: float) -> bool | None:
        return None  # the friction level's rule (:func:`resolvable`: 2 % of the actuator's typical level)


class StribeckVelocityExt(Extension):
    """The Stribeck velocity ``vs`` of :class:`StribeckExt`: the speed (the plant's output) over which the
    friction level falls from ``Fs`` to ``Fc``. Its range runs from 1 % to twice the largest measured |y|."""

    open_loop_only = True
    companion_of = "friction"
    name = "stribeck_velocity"
    label = "Stribeck velocity vs (the level falls as exp(-(y / vs)^2))"
    unit = "output units"
    log_grid = True
    neutral = 1.0
    description = "the speed over which a Stribeck curve falls from the static to the Coulomb level"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.01 * ctx.y_peak, 2.0 * ctx.y_peak

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        lo, hi = self.bounds(ctx)
        return np.geomspace(lo, hi, n)

    def resolvable(self, value: float) -> bool | None:
        return bool(value > 0.0)


def rate_limited(u: np.ndarray, rate: float, dt: float) -> np.ndarray:
    """``u`` through a rate limiter of ``rate`` per unit time, one step per sample of ``dt``, at rest at 0
    (the record's zero state): ``v_k = v_{k-1} + clip(u_k - v_{k-1}, +-r dt)``."""
    if not math.isfinite(rate):
        return u
    return _rate_limited(np.ascontiguousarray(u, dtype=float), float(rate * dt))


@numba.njit(cache=True)
def _rate_limited(u: np.ndarray, step: float) -> np.ndarray:
    """:func:`rate_limited`'s loop, compiled (a Python loop over the record was ~1 ms a call, and a rate
    limit's fit makes hundreds): Python's ``min(max(d, -step), step)`` comparison for comparison."""
    v = np.empty_like(u)
    prev = 0.0
    for k in range(u.size):
        d = u[k] - prev
        m = -step if -step > d else d  # max(d, -step): d unless -step > d
        prev = prev + (step if step < m else m)  # min(m, step): m unless step < m
        v[k] = prev
    return v


def _play(y: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The play (backlash) operator of half-width ``h`` (P, 1) on each row of ``y`` (P, N), at rest at 0:
    ``z <- min(max(z, y - h), y + h)`` (the engine's backlash operator, vectorised over the rows)."""
    return _play_rows(np.ascontiguousarray(y, dtype=float), np.ascontiguousarray(h[:, 0], dtype=float))


@numba.njit(cache=True)
def _play_rows(y: np.ndarray, hh: np.ndarray) -> np.ndarray:
    """:func:`_play`'s loop, compiled (NumPy's ``minimum`` / ``maximum``: a NaN propagates)."""
    out = np.empty_like(y)
    for p in range(y.shape[0]):
        z = 0.0
        for k in range(y.shape[1]):
            z = np.minimum(np.maximum(z, y[p, k] - hh[p]), y[p, k] + hh[p])
            out[p, k] = z
    return out


def _column(effect_sets: Sequence[dict[str, float]], name: str, default: float) -> np.ndarray:
    return np.array([float(e.get(name, default)) for e in effect_sets])[:, None]


def apply_output_effects(effect_sets: Sequence[dict[str, float]], y: np.ndarray, ctx: Context) -> np.ndarray:
    """The output-side effects on simulated outputs ``y`` (P, N), one effect set per row, in the order the
    signal meets them: the process' own output map (Wiener), then the sensor's fold (a sign-blind sensor),
    its play (hysteresis), its bias (offset) and drift, its range (clip) and its resolution (quantization,
    on the absolute scale)."""
    c = _column(effect_sets, "output_map", 0.0)
    if np.any(c != 0.0):
        y = y + c * y * y / ctx.y_peak
    fold = _column(effect_sets, "sensor_fold", -math.inf)
    if np.any(np.isfinite(fold)):
        f = np.where(np.isfinite(fold), fold, 0.0)
        y = np.where(np.isfinite(fold), f + np.abs(y - f), y)
    h = _column(effect_sets, "sensor_hysteresis", 0.0)
    if np.any(h > 0.0):
        y = np.where(h > 0.0, _play(y, h), y)
    d = _column(effect_sets, "sensor_drift", 0.0)
    if np.any(d != 0.0):
        t = np.arange(y.shape[1]) * ctx.dt
        y = y + d * (t - 0.5 * ctx.T)[None, :]
    y = np.minimum(y + _column(effect_sets, "offset", 0.0), _column(effect_sets, "sensor_clip", math.inf))
    q = _column(effect_sets, "sensor_quant", 0.0)
    if np.any(q > 0.0):
        qs = np.where(q > 0.0, q, 1.0)
        y = np.where(q > 0.0, qs * np.round((y + ctx.y_origin) / qs) - ctx.y_origin, y)
    return y


def apply_input_effects(effects: dict[str, float], u: np.ndarray, ctx: Context) -> np.ndarray:
    """The measured input through the rate limit and the input map (Hammerstein), if any. Exact with a held
    input (zero-order hold: a static map of a held sample is held); with ``hold: foh`` the mapped samples are
    interpolated."""
    u = rate_limited(u, float(effects.get("rate_limit", math.inf)), ctx.dt)
    c = float(effects.get("input_map", 0.0))
    return u + c * u * u / ctx.u_scale if c else u


EXTENSIONS: dict[str, Extension] = {
    e.name: e
    for e in (
        DeadTime(),
        Lag(),
        Gain(),
        Offset(),
        BacklashExt(),
        DeadZoneExt(),
        SaturationExt(),
        QuantizationExt(),
        SensorClipExt(),
        SensorLagExt(),
        SensorQuantExt(),
        OutputMapExt(),
        InputMapExt(),
        SensorFoldExt(),
        SensorHysteresisExt(),
        SensorDriftExt(),
        RateLimitExt(),
        FrictionExt(),
        StribeckExt(),
        StribeckVelocityExt(),
    )
}

def default_catalogue() -> list[str]:
    """The extensions a diagnosis tries when ``diagnose.extensions`` names none: all but the opt-in ones."""
    return [n for n, e in EXTENSIONS.items() if not e.opt_in]


#: extensions acting on the measured signals, outside the loop (not part of the extended loop's sections)
OUTPUT_EFFECTS = (
    "offset",
    "sensor_clip",
    "sensor_quant",
    "output_map",
    "input_map",
    "sensor_fold",
    "sensor_hysteresis",
    "sensor_drift",
    "rate_limit",
)


def _plant_with_gain(plant: Plant, g: float) -> Plant:
    if g == 1.0:
        return plant
    if isinstance(plant, FractionalPlant):  # exact, no expanded polynomials of its realization
        return plant.with_gain(g).realizable()
    if isinstance(plant, TransferFunctionPlant):
        return TransferFunctionPlant(num=[g * c for c in plant.num], den=list(plant.den), delay=plant.delay)
    if isinstance(plant, DcMotorPlant):
        return dataclasses.replace(plant, K_A=plant.K_A * g)
    if isinstance(plant, ArxPlant):
        return ArxPlant(
            a=list(plant.a), b=[g * c for c in plant.b], ts=plant.ts, delay_samples=plant.delay_samples
        )
    num, den = plant.transfer_function()
    return TransferFunctionPlant(num=list(g * num), den=list(den), delay=plant.delay)


def _plant_with_delay(plant: Plant, extra: float) -> Plant:
    if extra == 0.0:
        return plant
    if isinstance(plant, FractionalPlant):
        return plant.with_delay(extra)
    if isinstance(plant, (TransferFunctionPlant, DcMotorPlant)):
        return dataclasses.replace(plant, delay=plant.delay + extra)
    if isinstance(plant, ArxPlant):
        k = extra / plant.ts
        if abs(k - round(k)) < 1e-9:
            return ArxPlant(
                a=list(plant.a),
                b=list(plant.b),
                ts=plant.ts,
                delay_samples=plant.delay_samples + int(round(k)),
            )
    num, den = plant.transfer_function()
    return TransferFunctionPlant(
        num=[float(c) for c in num], den=[float(c) for c in den], delay=plant.delay + extra
    )


def _plant_with_lag(plant: Plant, tau: float) -> Plant:
    if tau == 0.0:
        return plant
    if isinstance(plant, FractionalPlant):
        return plant.with_lag(tau).realizable()
    num, den = plant.transfer_function()
    den2 = np.convolve(den, [tau, 1.0])
    lead = den2[0]
    den2 = den2 / lead
    num2 = np.asarray(num) / lead
    return TransferFunctionPlant(
        num=[float(c) for c in num2], den=[float(c) for c in den2], delay=plant.delay
    )


def extended_loop(
    nominal: Loop, effects: dict[str, float], *, gain_in_plant: bool = True
) -> tuple[Loop, float]:
    """The nominal loop with ``effects`` (extension name -> parameter) applied; returns (loop, output offset).

    Order of the actuator chain: saturation and quantization act on the controller's command first (the
    actuator's limits and resolution), then the nominal model's own nonlinearities, then dead zone and
    backlash (in the drive train, next to the plant). An extension of a kind the nominal chain already has
    re-estimates that element's parameter instead of adding a second one. The gain error multiplies the
    plant (``gain_in_plant``; batched, it is a dead zone of width 0 and slope g at the
    end of the chain, which is the same operator for a linear plant). The output and input maps, the
    sensor's range and resolution act outside the loop (:func:`apply_output_effects`,
    :func:`apply_input_effects`); only the offset is returned.
    """
    plant = nominal.plant
    for name, v in effects.items():  # plug-in extensions that change the plant (fractional_order)
        plant = EXTENSIONS[name].on_plant(plant, float(v)) if name in EXTENSIONS else plant
    if "dead_time" in effects:
        plant = _plant_with_delay(plant, float(effects["dead_time"]))
    if "gain" in effects and gain_in_plant:
        plant = _plant_with_gain(plant, float(effects["gain"]))
    if "lag" in effects:
        plant = _plant_with_lag(plant, float(effects["lag"]))
    if "sensor_lag" in effects:  # the same operator on the measured output (module docstring)
        plant = _plant_with_lag(plant, float(effects["sensor_lag"]))
    nls: list[Nonlinearity] = list(nominal.nonlinearities)
    kinds = {type(nl): i for i, nl in enumerate(nls)}

    def put(nl: Nonlinearity, front: bool) -> None:
        if type(nl) in kinds:
            nls[kinds[type(nl)]] = nl
        elif front:
            nls.insert(0, nl)
        else:
            nls.append(nl)

    if "quantization" in effects and effects["quantization"] > 0:
        put(Quantizer(step=float(effects["quantization"])), True)
    if "saturation" in effects and math.isfinite(effects["saturation"]):
        put(Saturation(limit=float(effects["saturation"])), True)
    if "dead_zone" in effects:
        put(DeadZone(width=float(effects["dead_zone"]), k=1.0), False)
    if "backlash" in effects:
        put(Backlash(H=float(effects["backlash"]), k=1.0), False)
    if "gain" in effects and not gain_in_plant:
        nls.append(DeadZone(width=0.0, k=float(effects["gain"])))
    offset = float(effects.get("offset", 0.0))
    return Loop(plant=plant, controller=nominal.controller, nonlinearities=nls), offset
