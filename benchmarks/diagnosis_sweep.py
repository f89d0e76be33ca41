"""The seeded sweep of docs/case-studies.md: hidden effects, sizes, noise levels and record lengths drawn from
seeds, each record diagnosed with only the nominal model, and the confusion table and parameter errors.

The records are simulated independently of the diagnosis' own simulators where a linear method exists:
open loop by scipy's ``lsim`` on a 20 x finer zero-order-hold grid, the closed PI loop with a sensor lag in
its feedback path by scipy's ``lsim`` of the closed-loop transfer function ``C P H / (1 + C P H)``; the
nonlinear closed loops (backlash, dead zone, saturation) by the engine at a 40 x finer step than the
diagnosis' 10 x. Measured output: the true one plus Gaussian noise of ``noise`` x its standard deviation.

Scenarios (each a null case and every effect listed):

* ``first_order_open`` -- 2 / (5 s + 1), dt 0.5 s, a multilevel input (levels uniform in [-1, 1], held 20-60
  samples), 300 (short) or 1200 (long) samples: sensor range, sensor lag, sensor resolution, Wiener and
  Hammerstein level-dependent gains, dead time; out of the catalogue a slow load disturbance and an
  unmodelled resonance (must be ``unexplained``, never ``none``);
* ``staircase_closed`` -- an integrating servo 1 / (s (0.5 s + 1)) under a PID with the derivative on the
  error (k_p 2, k_i 0.2, k_d 0.5, N_F 100), a reference staircase of 6 levels, dt 0.05 s, 600 or 1200
  samples: backlash, dead zone, actuator saturation, dead time;
* ``pi_sensor_lag`` -- 2 / (5 s + 1) under a PI (k_p 2, k_i 0.5) whose controller sees the measured output
  through a sensor lag, staircase reference, dt 0.1 s: the sensor lag (or the plant lag it equals).

A case counts as right when the effects named are the hidden ones, or when the hidden one is named in an
identifiability note of the same record together with the one found (a sensor lag found as the plant lag
with the note that the record cannot separate them). The resonance is right when the verdict is
``unexplained``; the slow load (a disturbance the input does not drive) when no cause is named: since the
diagnosis carries a noise model, a disturbance is the noise model's colour, not a model error (``none`` with
the coloured noise model reported, as MATLAB's ``resid`` passes a model whose error is uncorrelated with
past inputs); an effect named with that verdict is its lead, a partial explanation (the table's
"unexplained (lead ...)"), and counts on an in-catalogue case when it is the hidden one.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.signal

from fopidlab.diagnosis.data import Data
from fopidlab.diagnosis.extensions import _play, extended_loop, rate_limited
from fopidlab.diagnosis.selection import diagnose
from fopidlab.diagnosis.settings import DiagnosisSettings
from fopidlab.models.controllers import PID
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.engine import Loop, SimulationSettings, simulate_loops
from fopidlab.sim.excitation import Excitation, Signal

OUT_OF_CATALOGUE = ("disturbance", "resonance")

#: effect -> (low, high) of the size drawn (a map coefficient's sign is drawn too)
OPEN_RANGES: dict[str, tuple[float, float]] = {
    "sensor_clip": (0.5, 0.8),  # x the true peak
    "sensor_lag": (1.0, 4.0),
    "sensor_quant": (0.3, 0.6),  # x std(y): >= 10 noise sigmas (finer, it acts as white measurement noise)
    "output_map": (0.15, 0.4),
    "input_map": (0.15, 0.4),
    "dead_time": (1.0, 4.0),
}
CLOSED_RANGES: dict[str, tuple[float, float]] = {
    "backlash": (0.05, 0.2),
    "dead_zone": (0.05, 0.2),
    "saturation": (0.5, 2.0),
    "dead_time": (0.05, 0.2),
}


@dataclass
class SweepCase:
    scenario: str
    hidden: str  # an extension, "none", or an out-of-catalogue effect
    truth: dict[str, float]
    seed: int
    noise: float
    n: int
    nominal: Loop
    data: Data
    #: the settings it is diagnosed with (None: the defaults; a closed-loop record diagnosed directly)
    settings: DiagnosisSettings | None = None


@dataclass
class SweepRow:
    case: SweepCase
    found: str
    verdict: str
    parameters: dict[str, float]
    right: bool
    errors: dict[str, float] = field(default_factory=dict)  # relative (dead time: in samples)
    notes: list[str] = field(default_factory=list)


def case_rng(*key: Any) -> np.random.Generator:
    return np.random.default_rng(zlib.crc32("|".join(map(str, key)).encode()))


def multilevel(rng: np.random.Generator, n: int, hold: tuple[int, int], amp: float) -> np.ndarray:
    """Levels uniform in [-amp, amp], each held for a random number of samples in ``hold``."""
    u = np.zeros(n)
    k = 0
    while k < n:
        m = int(rng.integers(*hold))
        u[k : k + m] = rng.uniform(-amp, amp)
        k += m
    return u


def lsim_zoh(num: list[float], den: list[float], u: np.ndarray, dt: float, delay: float = 0.0) -> np.ndarray:
    """Scipy's ``lsim`` of num/den on a 20 x finer grid, the input held, the delay a shift on that grid."""
    fine = 20
    h = dt / fine
    uf = np.repeat(np.asarray(u, float), fine)
    shift = int(round(delay / h))
    uf = np.concatenate([np.zeros(shift), uf])[: uf.size]
    _, yf, _ = scipy.signal.lsim((num, den), uf, np.arange(uf.size) * h, interp=False)
    return yf[::fine][: u.size]


#: coloured measurement noise of the calibration sweep (:func:`coloured_sweep`): (AR, MA polynomials)
COLOURS: dict[str, tuple[list[float], list[float]]] = {
    "white": ([1.0], [1.0]),
    "ar1_0.5": ([1.0, -0.5], [1.0]),
    "ar1_0.8": ([1.0, -0.8], [1.0]),
    "ar1_0.95": ([1.0, -0.95], [1.0]),
    "arma21": ([1.0, -1.2, 0.5], [1.0, 0.4]),  # poles 0.6 +- 0.37 j, zero -0.4
}


def _record(y: np.ndarray, rng: np.random.Generator, noise: float, colour: str = "white") -> np.ndarray:
    """The measured output: ``y`` plus noise of ``noise`` x std(y), white or coloured (:data:`COLOURS`, the
    filtered sequence started 500 samples early and scaled to that standard deviation)."""
    sd = noise * float(np.std(y))
    if colour == "white":
        return y + rng.normal(0.0, sd, y.size)
    a, c = COLOURS[colour]
    v = scipy.signal.lfilter(c, a, rng.normal(0.0, 1.0, y.size + 500))[500:]
    return y + sd * v / float(np.std(v))


def first_order_open(
    hidden: str, seed: int, noise: float, n: int, size: float | None = None, colour: str = "white"
) -> SweepCase:
    """One open-loop case (module docstring); ``size`` fixes the hidden effect's size (not drawn); ``colour``
    the measurement noise's (:data:`COLOURS`; white draws the seeded sweep's records)."""
    key: tuple[Any, ...] = ("first_order_open", hidden, seed, noise, n)
    rng = case_rng(*key) if colour == "white" else case_rng(*key, colour)
    dt = 0.5
    nominal = Loop(TransferFunctionPlant(num=[2.0], den=[5.0, 1.0]))
    u = multilevel(rng, n, (20, 60), 1.0)
    truth: dict[str, float] = {}
    lo, hi = OPEN_RANGES.get(hidden, (0.0, 0.0))
    drawn = float(rng.uniform(lo, hi))
    sign = 1.0 if rng.random() < 0.5 else -1.0
    if size is not None:
        drawn, sign = abs(size), math.copysign(1.0, size)
    size = drawn
    num, den, delay, u_in = [2.0], [5.0, 1.0], 0.0, u
    if hidden == "sensor_lag":
        den = list(np.polymul(den, [size, 1.0]))
        truth["sensor_lag"] = size
    elif hidden == "dead_time":
        delay = size
        truth["dead_time"] = size
    elif hidden == "input_map":
        u_scale = float(np.percentile(np.abs(u), 99.5))
        u_in = u + sign * size * u * u / u_scale
        truth["input_map"] = sign * size
    elif hidden == "resonance":  # an unmodelled mode at 0.5 rad/s, damping 0.1, in series
        den = list(np.polymul(den, [4.0, 0.4, 1.0]))
    y = lsim_zoh(num, den, u_in, dt, delay)
    if hidden == "disturbance":  # a slow load the model does not know: 30 % of the output's spread
        y = y + 0.3 * float(np.std(y)) * np.sin(2 * np.pi * np.arange(n) * dt / 150.0)
    if hidden == "sensor_clip":
        truth["sensor_clip"] = size * float(y.max())
        y = np.minimum(y, truth["sensor_clip"])
    meas = _record(y, rng, noise, colour)
    if hidden == "output_map":
        peak = float(np.max(np.abs(y)))
        meas = _record(y + sign * size * y * y / peak, rng, noise)
        truth["output_map"] = sign * size * float(np.max(np.abs(meas))) / peak  # on the measured peak
    if hidden == "sensor_quant":
        q = size * float(np.std(y))
        meas = q * np.round(meas / q)
        truth["sensor_quant"] = q
    data = Data(t=np.arange(n) * dt, y=meas, u=u, r=None, dt=dt, kind="open", y_offset=0.0, u_offset=0.0,
                source=f"first_order_open/{hidden}/{seed}/{colour}")  # fmt: skip
    return SweepCase("first_order_open", hidden, truth, seed, noise, n, nominal, data)


#: the mechanisms of issue 18 -> (low, high) of the size drawn: the fold level in output standard deviations
#: (below zero), the sensor play in output standard deviations, the drift over the record in output standard
#: deviations, the rate limit as the time (s) a full-range step takes
MECHANISM_RANGES: dict[str, tuple[float, float]] = {
    "sensor_fold": (0.2, 0.6),
    "sensor_hysteresis": (0.1, 0.3),
    "sensor_drift": (0.3, 1.0),
    "rate_limit": (5.0, 20.0),
    "friction": (0.8, 2.0),  # Coulomb level Fc on the friction stage (:func:`friction_stage`)
    # a Stribeck curve on the same stage: Fc in [0.8, 1.5], Fs = Fc x [1.4, 1.8], vs in [0.3, 0.8]
    "stribeck": (0.8, 1.5),
    # the friction stage under a digital PI velocity loop (:func:`friction_closed`), diagnosed directly
    # from the measured controller output (``diagnose.closed_loop: direct``): Coulomb Fc, and a Stribeck
    # curve drawn as above
    "friction_closed": (0.6, 1.2),
    "stribeck_closed": (0.8, 1.5),
    # combinations of two (issue 18: "friction + an offset, a dead time + a saturation"): the second size
    # is drawn from the same seed (an offset of 0.3-1 output standard deviations; a saturation at 50-80 %
    # of the input's peak)
    "friction+offset": (0.8, 2.0),
    "dead_time+saturation": (1.0, 4.0),
}

#: the friction stage (issue 18): m dv/dt = u - b v - Fc sign(v), v the measured velocity, 1 / (m s + b)
STAGE_M, STAGE_B = 2.0, 0.5


def stage_oracle(
    u: np.ndarray,
    dt: float,
    fc: float,
    b_extra: float = 0.0,
    delay: int = 0,
    fs: float | None = None,
    vs: float = 1.0,
) -> np.ndarray:
    """The stage integrated by explicit Euler at dt / 400 with the textbook stick rule (Armstrong-Helouvry,
    Dupont & Canudas de Wit 1994, the classical Coulomb model): at rest the stage stays stuck while the
    net applied force is within +-Fc, and a velocity that would cross zero stops at zero. Independent of
    the engine: no relay, no chattering. Given ``fs`` (> fc), the Stribeck curve of the same survey
    (eq. 2.5): the stage breaks away only when the net force exceeds ``fs``, and sliding at velocity v it
    feels ``fc + (fs - fc) exp(-(v / vs)^2)``."""
    sub = 400
    h = dt / sub
    ud = np.concatenate([np.zeros(delay), u])[: u.size]
    f_static = fc if fs is None else fs
    v, y = 0.0, np.zeros(u.size)
    for k in range(u.size):
        y[k] = v
        for _ in range(sub):
            f = ud[k] - (STAGE_B + b_extra) * v
            if v == 0.0 and abs(f) <= f_static:
                continue
            level = fc if fs is None else fc + (fs - fc) * np.exp(-((v / vs) ** 2))
            vn = v + h * (f - level * np.sign(v if v != 0.0 else f)) / STAGE_M
            v = 0.0 if v != 0.0 and np.sign(vn) != np.sign(v) else vn
    return y


def friction_stage(hidden: str, seed: int, noise: float, n: int, colour: str = "white") -> SweepCase:
    """The positioning stage of issue 18 (force in, velocity out, the linear part 1 / (2 s + 0.5) known
    exactly, dt 0.1 s, a staircase force of random levels in [-4, 4] held 25 samples) with Coulomb friction
    Fc drawn in [0.8, 2] (:func:`stage_oracle`) and, for ``friction+offset``, a sensor offset of 0.3-1
    output standard deviations (its sign drawn); for ``stribeck`` a Stribeck curve (:data:`MECHANISM_RANGES`,
    the stage's breakaway rule of :func:`stage_oracle`)."""
    rng = case_rng("friction_stage", hidden, seed, noise, n, colour)
    dt = 0.1
    fc = float(rng.uniform(*MECHANISM_RANGES[hidden]))
    u = np.repeat(rng.uniform(-4.0, 4.0, -(-n // 25)), 25)[:n]
    truth = {"friction": fc}
    if hidden == "stribeck":  # the Stribeck curve: the static level and the velocity drawn after u
        fs, vs = fc * float(rng.uniform(1.4, 1.8)), float(rng.uniform(0.3, 0.8))
        truth.update(stribeck=fs - fc, stribeck_velocity=vs)
        y = stage_oracle(u, dt, fc, fs=fs, vs=vs)
    else:
        y = stage_oracle(u, dt, fc)
    if hidden == "friction+offset":
        off = float(rng.uniform(0.3, 1.0)) * float(np.std(y)) * (1.0 if rng.random() < 0.5 else -1.0)
        truth["offset"] = off
        y = y + off
    meas = _record(y, rng, noise, colour)
    nominal = Loop(TransferFunctionPlant(num=[1.0], den=[STAGE_M, STAGE_B]))
    data = Data(t=np.arange(n) * dt, y=meas, u=u, r=None, dt=dt, kind="open", y_offset=0.0, u_offset=0.0,
                source=f"friction_stage/{hidden}/{seed}/{colour}")  # fmt: skip
    return SweepCase("friction_stage", hidden, truth, seed, noise, n, nominal, data)


#: the digital PI of the closed-loop friction stage (:func:`closed_stage_oracle`)
STAGE_KP, STAGE_KI = 2.0, 1.0


def closed_stage_oracle(
    r: np.ndarray,
    dt: float,
    rng: np.random.Generator,
    noise: float,
    fc: float = 0.0,
    dead_zone: float = 0.0,
    fs: float | None = None,
    vs: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(u, y_meas): the stage 1 / (m s + b) under a digital PI ``u_k = KP e_k + KI dt sum e`` on the
    *measured* output (its noise, ``noise`` x the reference's spread, fed back), ``u`` held over each
    sample through a dead zone of half-width ``dead_zone`` and against Coulomb friction ``fc`` (or the
    Stribeck curve ``fs``, ``vs``), by :func:`stage_oracle`'s Euler integration and stick rule at dt / 400.
    Independent of the engine."""
    sub = 400
    h = dt / sub
    n = r.size
    v, integ = 0.0, 0.0
    y, u = np.zeros(n), np.zeros(n)
    sd = noise * max(float(np.std(r)), 1e-12)
    f_static = fc if fs is None else fs
    for k in range(n):
        y[k] = v + sd * rng.standard_normal()
        e = r[k] - y[k]
        integ += STAGE_KI * dt * e
        u[k] = STAGE_KP * e + integ
        f_in = float(np.sign(u[k]) * max(abs(u[k]) - dead_zone, 0.0))
        for _ in range(sub):
            f = f_in - STAGE_B * v
            if v == 0.0 and abs(f) <= f_static:
                continue
            level = fc if fs is None else fc + (fs - fc) * np.exp(-((v / vs) ** 2))
            vn = v + h * (f - level * np.sign(v if v != 0.0 else f)) / STAGE_M
            v = 0.0 if v != 0.0 and np.sign(vn) != np.sign(v) else vn
    return u, y


def friction_closed(hidden: str, seed: int, noise: float, n: int) -> SweepCase:
    """The friction stage in a digital PI velocity loop (:func:`closed_stage_oracle`; a reference staircase
    of random levels in [-2, 2] held 30 samples, at rest for the first 5), Coulomb friction or a Stribeck
    curve (:data:`MECHANISM_RANGES`), the record's ``r``, ``u`` (the controller's output) and ``y``; the
    nominal model is the stage and the PI, diagnosed directly (``closed_loop: direct``)."""
    rng = case_rng("friction_closed", hidden, seed, noise, n)
    dt = 0.1
    fc = float(rng.uniform(*MECHANISM_RANGES[hidden]))
    r = np.repeat(rng.uniform(-2.0, 2.0, -(-n // 30)), 30)[:n]
    r[:5] = 0.0
    truth = {"friction": fc}
    fs, vs = None, 1.0
    if hidden == "stribeck_closed":
        fs, vs = fc * float(rng.uniform(1.4, 1.8)), float(rng.uniform(0.3, 0.8))
        truth.update(stribeck=fs - fc, stribeck_velocity=vs)
    u, y = closed_stage_oracle(r, dt, rng, noise, fc=fc, fs=fs, vs=vs)
    nominal = Loop(TransferFunctionPlant(num=[1.0], den=[STAGE_M, STAGE_B]), PID(kp=STAGE_KP, ki=STAGE_KI))
    data = Data(t=np.arange(n) * dt, y=y, u=u, r=r, dt=dt, kind="closed", y_offset=0.0, u_offset=0.0,
                source=f"friction_closed/{hidden}/{seed}")  # fmt: skip
    return SweepCase("friction_closed", hidden, truth, seed, noise, n, nominal, data,
                     DiagnosisSettings(closed_loop="direct"))  # fmt: skip


def mechanism_open(hidden: str, seed: int, noise: float, n: int, colour: str = "white") -> SweepCase:
    """The open-loop scenario (2 / (5 s + 1), dt 0.5 s, multilevel input) with one of the issue-18
    mechanisms hidden (:data:`MECHANISM_RANGES`), its size drawn from the seed. The rate limit acts on the
    held input samples (one step per sample, :func:`fopidlab.diagnosis.extensions.rate_limited`, then scipy's
    ``lsim``), the sensor effects on the true output (the play operator, the fold ``c + |y - c|``, the drift
    ``d (t - T / 2)``) before the measurement noise."""
    if hidden.endswith("_closed"):
        return friction_closed(hidden, seed, noise, n)
    if hidden.startswith("friction") or hidden == "stribeck":
        return friction_stage(hidden, seed, noise, n, colour)
    rng = case_rng("mechanism_open", hidden, seed, noise, n, colour)
    dt = 0.5
    nominal = Loop(TransferFunctionPlant(num=[2.0], den=[5.0, 1.0]))
    u = multilevel(rng, n, (20, 60), 1.0)
    lo, hi = MECHANISM_RANGES.get(hidden, (0.0, 0.0))
    size = float(rng.uniform(lo, hi))
    truth: dict[str, float] = {}
    u_in, delay = u, 0.0
    if hidden == "rate_limit":
        truth["rate_limit"] = float(np.ptp(u)) / size
        u_in = rate_limited(u, truth["rate_limit"], dt)
    if hidden == "dead_time+saturation":  # the input saturated before the plant, then the dead time
        truth["dead_time"] = delay = size
        truth["saturation"] = float(rng.uniform(0.5, 0.8)) * float(np.max(np.abs(u)))
        u_in = np.clip(u, -truth["saturation"], truth["saturation"])
    y = lsim_zoh([2.0], [5.0, 1.0], u_in, dt, delay)
    sd = float(np.std(y))
    if hidden == "sensor_fold":
        truth["sensor_fold"] = -size * sd
        y = truth["sensor_fold"] + np.abs(y - truth["sensor_fold"])
    elif hidden == "sensor_hysteresis":
        truth["sensor_hysteresis"] = size * sd
        y = _play(y[None, :], np.array([[size * sd]]))[0]
    elif hidden == "sensor_drift":
        truth["sensor_drift"] = size * sd / (n * dt)
        y = y + truth["sensor_drift"] * (np.arange(n) * dt - 0.5 * (n - 1) * dt)
    meas = _record(y, rng, noise, colour)
    data = Data(t=np.arange(n) * dt, y=meas, u=u, r=None, dt=dt, kind="open", y_offset=0.0, u_offset=0.0,
                source=f"mechanism_open/{hidden}/{seed}/{colour}")  # fmt: skip
    return SweepCase("mechanism_open", hidden, truth, seed, noise, n, nominal, data)


def mechanism_sweep(
    seeds: tuple[int, ...] = (30, 31, 32), noises: tuple[float, ...] = (0.01, 0.03), n: int = 600
) -> Iterator[SweepRow]:
    """Every issue-18 mechanism (and the two combinations) x seed x noise level, diagnosed with the whole
    catalogue (the friction records have 300 samples at dt 0.1 s: the stage's record of issue 18)."""
    for h in MECHANISM_RANGES:
        for seed in seeds:
            for z in noises:
                c = mechanism_open(h, seed, z, 300 if h.startswith("friction") or "stribeck" in h else n)
                yield judge(c, diagnose(c.nominal, c.data, c.settings))


def staircase(rng: np.random.Generator, n: int, steps: int) -> np.ndarray:
    levels = rng.uniform(-1.0, 1.0, steps)
    levels[0] = 1.0
    return levels[np.minimum(np.arange(n) * steps // n, steps - 1)]


def staircase_closed(hidden: str, seed: int, noise: float, n: int, size: float | None = None) -> SweepCase:
    """One staircase closed-loop case (module docstring); ``size`` fixes the hidden effect's size."""
    rng = case_rng("staircase_closed", hidden, seed, noise, n)
    dt = 0.05
    nominal = Loop(
        TransferFunctionPlant(num=[1.0], den=[0.5, 1.0, 0.0]),
        PID(kp=2.0, ki=0.2, kd=0.5, N_F=100.0, derivative_on="error"),
    )
    truth: dict[str, float] = {}
    if hidden in CLOSED_RANGES:
        drawn = float(rng.uniform(*CLOSED_RANGES[hidden]))
        truth[hidden] = drawn if size is None else size
    r = staircase(rng, n, 6 if n >= 1000 else 4)
    true_loop, _ = extended_loop(nominal, truth)
    st = SimulationSettings(t_final=(n - 1) * dt, dt=dt / 40, record_dt=dt)
    out = simulate_loops([true_loop], st, excitation=Excitation(r=Signal.from_samples(r, dt)))
    y = _record(out.y_rec[0][:n], rng, noise)
    data = Data(t=np.arange(n) * dt, y=y, u=None, r=r, dt=dt, kind="closed", y_offset=0.0, u_offset=0.0,
                source=f"staircase_closed/{hidden}/{seed}")  # fmt: skip
    return SweepCase("staircase_closed", hidden, truth, seed, noise, n, nominal, data)


def pi_sensor_lag(hidden: str, seed: int, noise: float, n: int) -> SweepCase:
    """The controller sees the output through the sensor lag H: y_meas / r = C P H / (1 + C P H) (scipy)."""
    rng = case_rng("pi_sensor_lag", hidden, seed, noise, n)
    dt, kp, ki = 0.1, 2.0, 0.5
    nominal = Loop(TransferFunctionPlant(num=[2.0], den=[5.0, 1.0]), PID(kp=kp, ki=ki, kd=0.0))
    tau = float(rng.uniform(0.5, 2.0)) if hidden == "sensor_lag" else 0.0
    truth = {"sensor_lag": tau} if tau else {}
    r = staircase(rng, n, 6 if n >= 1000 else 4)
    cp_num = np.polymul([kp, ki], [2.0])  # C P = (kp s + ki) 2 / (s (5 s + 1))
    cp_den = np.polymul([1.0, 0.0], [5.0, 1.0])
    h_den = [tau, 1.0] if tau else [1.0]
    den = np.polyadd(np.polymul(cp_den, h_den), cp_num)
    y = _record(lsim_zoh(list(cp_num), list(den), r, dt), rng, noise)
    data = Data(t=np.arange(n) * dt, y=y, u=None, r=r, dt=dt, kind="closed", y_offset=0.0, u_offset=0.0,
                source=f"pi_sensor_lag/{hidden}/{seed}")  # fmt: skip
    return SweepCase("pi_sensor_lag", hidden, truth, seed, noise, n, nominal, data)


SCENARIOS: dict[str, tuple[Callable[[str, int, float, int], SweepCase], tuple[str, ...], tuple[int, int]]] = {
    "first_order_open": (first_order_open, ("none", *OPEN_RANGES, *OUT_OF_CATALOGUE), (300, 1200)),
    "staircase_closed": (staircase_closed, ("none", *CLOSED_RANGES), (600, 1200)),
    "pi_sensor_lag": (pi_sensor_lag, ("none", "sensor_lag"), (300, 1200)),
}


def cases(
    seeds: tuple[int, ...], noises: tuple[float, ...], scenarios: tuple[str, ...] = tuple(SCENARIOS)
) -> Iterator[SweepCase]:
    """Every scenario x hidden effect x seed x noise level; the record is short or long by turns."""
    for make, hidden, lengths in (SCENARIOS[s] for s in scenarios):
        for h in hidden:
            for i, (seed, noise) in enumerate((s, z) for s in seeds for z in noises):
                yield make(h, seed, noise, lengths[i % 2])


def judge(case: SweepCase, d: Any) -> SweepRow:
    """Right or wrong (module docstring), and the relative errors of the hidden parameters found (a Stribeck
    curve's ``stribeck`` error is that of its static level Fs, the parameter the literature names)."""
    named = set(d.parameters)
    paired = {p for n in d.identifiability if n["kind"] in ("same_record",) for p in n["parameters"]}
    found = "+".join(sorted(named)) if named else "none"
    if d.verdict == "unexplained":  # a named effect is then only the lead (a partial explanation)
        found = f"unexplained (lead {found})" if named else "unexplained"
    if case.hidden == "disturbance":
        # a load the input does not drive is the noise model's business (MATLAB resid's rule): right when
        # it is named as no plant effect -- ``none`` with a coloured noise model, or ``unexplained``
        right = d.verdict != "cause"
    elif case.hidden in OUT_OF_CATALOGUE:
        right = d.verdict == "unexplained"
    elif case.hidden == "none":
        right = not named and d.verdict != "cause"
    else:
        right = named == set(case.truth) or (
            len(named) == 1 and set(case.truth) <= paired and named <= paired
        )
    errors = {}
    for k, v in case.truth.items():
        est = d.parameters.get(k)
        if est is None and k == "sensor_lag":
            est = d.parameters.get("lag")
        if est is None:
            continue
        errors[k] = abs(est - v) / case.data.dt if k == "dead_time" else abs(est - v) / abs(v)
    if "stribeck" in errors:  # the Stribeck curve's size is its static level Fs = Fc + (Fs - Fc)
        fs = case.truth["friction"] + case.truth["stribeck"]
        errors["stribeck"] = abs(d.parameters["friction"] + d.parameters["stribeck"] - fs) / fs
    return SweepRow(
        case, found, d.verdict, dict(d.parameters), right, errors, [n["text"] for n in d.identifiability]
    )


def run_sweep(
    seeds: tuple[int, ...] = (10, 11),
    noises: tuple[float, ...] = (0.01, 0.03),
    scenarios: tuple[str, ...] = tuple(SCENARIOS),
) -> Iterator[SweepRow]:
    """Diagnose every case of :func:`cases`, one judged row at a time."""
    for c in cases(seeds, noises, scenarios):
        yield judge(c, diagnose(c.nominal, c.data))


def coloured_cases(
    seeds: tuple[int, ...],
    colours: tuple[str, ...] = ("ar1_0.5", "ar1_0.8", "ar1_0.95", "arma21"),
    noises: tuple[float, ...] = (0.03, 0.1),
    hidden: tuple[str, ...] = ("none", "dead_time"),
    n: int = 300,
) -> Iterator[SweepCase]:
    """The calibration of the noise model: the open-loop scenario with coloured measurement noise, every
    hidden effect x colour x seed x noise level, ``n`` samples (300: the short records of the issue)."""
    for h in hidden:
        for colour in colours:
            for seed in seeds:
                for z in noises:
                    yield first_order_open(h, seed, z, n, colour=colour)


def coloured_sweep(seeds: tuple[int, ...] = tuple(range(20, 27)), **kw: Any) -> Iterator[SweepRow]:
    """Diagnose every case of :func:`coloured_cases` (default: 7 seeds x 4 colours x 2 noise levels = 56
    null records and as many dead-time ones), one judged row at a time."""
    for c in coloured_cases(seeds, **kw):
        yield judge(c, diagnose(c.nominal, c.data))


def confusion(rows: list[SweepRow]) -> dict[tuple[str, str, str], int]:
    """(scenario, hidden, found) -> count."""
    table: dict[tuple[str, str, str], int] = {}
    for r in rows:
        key = (r.case.scenario, r.case.hidden, r.found)
        table[key] = table.get(key, 0) + 1
    return table


def summary_markdown(rows: list[SweepRow]) -> str:
    """The confusion table and the parameter errors as docs/case-studies.md shows them."""
    lines = ["| scenario | hidden | cases | found (count) | right |", "|---|---|---|---|---|"]
    by: dict[tuple[str, str], list[SweepRow]] = {}
    for r in rows:
        by.setdefault((r.case.scenario, r.case.hidden), []).append(r)
    for (sc, h), rs in by.items():
        found: dict[str, int] = {}
        for r in rs:
            found[r.found] = found.get(r.found, 0) + 1
        txt = ", ".join(f"{k} {v}" for k, v in sorted(found.items()))
        lines.append(f"| {sc} | {h} | {len(rs)} | {txt} | {sum(r.right for r in rs)} |")
    right = sum(r.right for r in rows)
    lines += ["", f"{right} of {len(rows)} right ({100 * right / len(rows):.1f} %).", ""]
    lines += ["| parameter | cases | median error | max error |", "|---|---|---|---|"]
    errs: dict[str, list[float]] = {}
    for r in rows:
        for k, e in r.errors.items():
            errs.setdefault(k, []).append(e)
    for k, es in sorted(errs.items()):
        unit = " samples" if k == "dead_time" else " %"
        scale = 1.0 if k == "dead_time" else 100.0
        lines.append(
            f"| {k} | {len(es)} | {scale * float(np.median(es)):.3g}{unit} | {scale * max(es):.3g}{unit} |"
        )
    return "\n".join(lines) + "\n"


def acceptance(rows: list[SweepRow]) -> dict[str, Any]:
    """The issue's acceptance numbers on a sweep."""
    # a slow load is the noise model's business (``none`` is right there, :func:`judge`)
    effect = [r for r in rows if r.case.hidden not in ("none", "disturbance")]
    null = [r for r in rows if r.case.hidden == "none"]
    sized = [(k, e) for r in rows for k, e in r.errors.items()]
    tol = {"dead_time": 1.0, "backlash": 0.1, "dead_zone": 0.1, "saturation": 0.1}
    return {
        "cases": len(rows),
        "right_fraction": sum(r.right for r in rows) / max(1, len(rows)),
        "none_on_effect": sum(r.found == "none" for r in effect),
        "effect_on_null": sum(bool(r.parameters) for r in null),
        "size_misses": [(k, e) for k, e in sized if k in tol and not e <= tol[k]],
        "worst_error": {k: max(e for kk, e in sized if kk == k) for k in {k for k, _ in sized}},
        "finite": all(math.isfinite(e) for _, e in sized),
    }
