"""The catalogue of model extensions a diagnosis tries, and the extended loop they build.

Each extension (dead time, extra first-order lag, gain error, output offset, backlash, dead zone, actuator
saturation, input quantization) has one or two scalar parameters, a neutral value (the nominal model), a
search range derived from the record (:class:`Context`) and a smallest size the record resolves
(:func:`resolvable`): below it an effect is reported but never named. :func:`extended_loop` applies a set of
effects to the nominal loop: plant changes (gain, delay, lag) go into the plant, input nonlinearities are
put in front of it, an output offset stays outside the loop.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from fopidlab.models.nonlinearities import Backlash, DeadZone, Nonlinearity, Quantizer, Saturation
from fopidlab.models.plants import ArxPlant, DcMotorPlant, Plant, TransferFunctionPlant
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


#: Smallest effect a record resolves (below it an extension is reported but never named): a dead time or lag
#: of a quarter sample, a 2 % gain error, an offset of 1 % of the output's spread, a backlash, dead zone or
#: quantization step of 2 % of the actuator's typical (median) level,
#: a saturation limit at least 2 % below its peak. Why: a
#: nominal loop with a quantizer (Sousa & Barreto's A/D converter) responds discontinuously to its parameters,
#: and a sub-resolution "effect" can shift a quantization limit cycle into a lucky phase with the noise.
def resolvable(name: str, value: float, ctx: Context) -> bool:
    if not math.isfinite(value):
        return False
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


def apply_output_effects(effect_sets: list[dict[str, float]], y: np.ndarray) -> np.ndarray:
    """The sensor-side effects on simulated outputs ``y`` (P, N), one effect set per row: the output offset is
    added, then the sensor range clips (the offset is the sensor's bias, the range its electronics')."""
    off = np.array([float(e.get("offset", 0.0)) for e in effect_sets])[:, None]
    top = np.array([float(e.get("sensor_clip", math.inf)) for e in effect_sets])[:, None]
    return np.minimum(y + off, top)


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
    )
}

#: extensions acting on the measured output, outside the loop (not part of the extended loop's sections)
OUTPUT_EFFECTS = ("offset", "sensor_clip")


def _plant_with_gain(plant: Plant, g: float) -> Plant:
    if g == 1.0:
        return plant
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
    end of the chain, which is the same operator for a linear plant).
    """
    plant = nominal.plant
    if "dead_time" in effects:
        plant = _plant_with_delay(plant, float(effects["dead_time"]))
    if "gain" in effects and gain_in_plant:
        plant = _plant_with_gain(plant, float(effects["gain"]))
    if "lag" in effects:
        plant = _plant_with_lag(plant, float(effects["lag"]))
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
