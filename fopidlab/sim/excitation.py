"""What drives a simulated loop: reference and disturbance sequences, and measurement noise.

A :class:`Signal` is right-continuous and piecewise linear: ``initial`` before its first event, then
``values[i] + slopes[i] (t - times[i])`` on ``[times[i], times[i+1])`` (slopes default to 0: piecewise
constant). A ramp is one piece with a slope; it is continuous, so the engine gives it no event (no kick, no
sub-step restart): only a *jump* (a piece that starts away from the previous piece's end) is an event. An
:class:`Excitation` bundles the three signals the engine (:func:`fopidlab.sim.engine.simulate`) takes, and
the measurement noise:

* ``r``   -- the reference;
* ``d_u`` -- an input (load) disturbance added to the plant input *at the plant*, i.e. after the
  nonlinearities and after the dead time (a load torque acts on the motor, not on the command): it enters the
  plant through the exact zero-order-hold gain, so its steps need no sub-steps;
* ``d_y`` -- an output disturbance added to the plant output: the loop's output ``y`` (recorded, in the
  costs and fed back) includes it;
* ``noise`` -- measurement noise n (:class:`Noise`): the controller sees ``y + n``, the recorded output and
  the costs are the true ``y``. One sample per step of ``dt``, linear between them (the first-order hold the
  engine gives the measurement), drawn from ``numpy.random.default_rng(seed)``: every candidate of a
  population sees the same sequence, so a tuning comparison is fair and a run is reproducible.

Only the reference may have slopes (d_u and d_y are steps).

Before t = 0 the loop is at rest (plant input history zero); an event at t = 0 is part of the start. Every
event time must lie on the simulation grid (a multiple of ``dt``): the engine restarts its sub-stepping at
every reference or output-disturbance event and treats the jump it causes exactly.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Excitation", "Noise", "Signal", "disturbance_signal"]

#: a piece that starts within this (relative) distance of the previous piece's end continues it: no jump
_JUMP_TOL = 1e-9


@dataclass(frozen=True)
class Signal:
    """A piecewise-linear, right-continuous signal: ``initial`` before ``times[0]``, ``values[i] + slopes[i]
    (t - times[i])`` from ``times[i]`` on. ``times`` strictly increasing, finite; ``slopes`` default 0."""

    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    initial: float = 0.0
    slopes: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float).ravel()
        v = np.asarray(self.values, dtype=float).ravel()
        sl = np.zeros_like(v) if self.slopes is None else np.asarray(self.slopes, dtype=float).ravel()
        if t.shape != v.shape or sl.shape != v.shape:
            raise ValueError(f"Signal: {t.size} event times but {v.size} values and {sl.size} slopes")
        finite = np.all(np.isfinite(t)) and np.all(np.isfinite(v)) and np.all(np.isfinite(sl))
        if not (finite and np.isfinite(self.initial)):
            raise ValueError("Signal: event times, values and slopes must be finite")
        if np.any(np.diff(t) <= 0):
            raise ValueError("Signal: event times must be strictly increasing")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "slopes", sl)
        object.__setattr__(self, "initial", float(self.initial))

    @property
    def has_slopes(self) -> bool:
        assert self.slopes is not None
        return bool(np.any(self.slopes != 0.0))

    @classmethod
    def constant(cls, value: float = 0.0) -> Signal:
        return cls(initial=value)

    @classmethod
    def step(cls, amplitude: float, at: float = 0.0, initial: float = 0.0) -> Signal:
        """``initial`` until ``at``, then ``amplitude``."""
        return cls(np.array([at]), np.array([amplitude]), initial)

    @classmethod
    def staircase(cls, times: np.ndarray, values: np.ndarray, initial: float = 0.0) -> Signal:
        """Levels ``values[i]`` from ``times[i]`` on (the constructor, named for readability)."""
        return cls(np.asarray(times, float), np.asarray(values, float), initial)

    @classmethod
    def ramp(cls, slope: float, at: float = 0.0, initial: float = 0.0) -> Signal:
        """``initial`` until ``at``, then ``initial + slope (t - at)``: continuous, no jump."""
        return cls(np.array([at]), np.array([initial]), initial, np.array([slope]))

    @classmethod
    def from_record(cls, t: np.ndarray, x: np.ndarray, hold: str = "linear") -> Signal:
        """A recorded signal: samples ``x`` at the times ``t`` (strictly increasing), linear between samples
        (``hold="linear"``: continuous, no event) or held from each sample to the next (``hold="step"``:
        every change is a jump). Before ``t[0]`` it is ``x[0]``, after ``t[-1]`` it stays ``x[-1]``."""
        t = np.asarray(t, dtype=float).ravel()
        x = np.asarray(x, dtype=float).ravel()
        if hold not in ("linear", "step"):
            raise ValueError(f"Signal.from_record: hold must be 'linear' or 'step', got {hold!r}")
        if t.size != x.size or t.size == 0:
            raise ValueError("Signal.from_record: t and x must be non-empty and of one length")
        slopes = np.zeros_like(x)
        if hold == "linear":
            slopes[:-1] = np.diff(x) / np.diff(t)
        return cls(t, x, float(x[0]), slopes)

    @classmethod
    def from_samples(cls, samples: np.ndarray, dt: float, t0: float = 0.0) -> Signal:
        """A per-sample record held over each sample interval: ``samples[k]`` on
        ``[t0 + k dt, t0 + (k+1) dt)`` (the value before ``t0`` is 0). Only the changes become events."""
        x = np.asarray(samples, dtype=float).ravel()
        if x.size == 0:
            return cls()
        k = np.concatenate([[0], np.flatnonzero(np.diff(x) != 0) + 1])
        return cls(t0 + k * float(dt), x[k], 0.0)

    def at(self, t: np.ndarray | float) -> np.ndarray:
        """Values at the times ``t`` (right limits)."""
        assert self.slopes is not None
        t = np.asarray(t, dtype=float)
        if self.values.size == 0:
            return np.full(t.shape, self.initial)
        i = np.searchsorted(self.times, t, side="right") - 1
        j = np.maximum(i, 0)
        return np.where(i >= 0, self.values[j] + self.slopes[j] * (t - self.times[j]), self.initial)

    def peak(self, t_final: float | None = None) -> float:
        """The largest |value| the signal takes (up to ``t_final``, which a ramp needs: it grows forever)."""
        assert self.slopes is not None
        ends = self.values
        if self.has_slopes:
            if t_final is None:
                return math.inf
            nxt = np.append(self.times[1:], max(float(t_final), float(self.times[-1])))
            ends = np.concatenate([self.values, self.values + self.slopes * (nxt - self.times)])
        return float(max(abs(self.initial), np.max(np.abs(ends), initial=0.0)))

    def jumps(self) -> np.ndarray:
        """Per piece, the jump at its start (right limit minus left limit; 0 where the piece continues the
        previous one to within a relative 1e-9)."""
        assert self.slopes is not None
        left = np.concatenate([[self.initial], self.values[:-1] + self.slopes[:-1] * np.diff(self.times)])
        d = self.values - left
        # after a sloped piece the end is computed, so a continuation may miss it by rounding
        after_ramp = np.concatenate([[False], self.slopes[:-1] != 0.0])
        tol = _JUMP_TOL * np.maximum(1.0, np.maximum(np.abs(self.values), np.abs(left)))
        return np.where(after_ramp & (np.abs(d) <= tol), 0.0, d)

    def first_change(self) -> float | None:
        """The time the signal first leaves its initial value (a jump or the start of a slope), or None."""
        assert self.slopes is not None
        moving = (self.jumps() != 0.0) | (self.slopes != 0.0)
        return float(self.times[np.argmax(moving)]) if moving.any() else None

    def pieces_on_grid(self, dt: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The pieces on the grid t = k dt, k < n: (start indices k, value at k, slope, jump at k), index 0
        always first (the value at t = 0, pieces before 0 folded into it); consecutive equal constant pieces
        merged. Raises ValueError for a piece starting off the grid."""
        assert self.slopes is not None
        self.on_grid(dt, n)  # the grid check
        ki = _grid_index(self.times, dt, n)
        jumps = self.jumps()
        keep = (ki > 0) & (ki < n)
        i0 = np.flatnonzero(ki <= 0)
        if i0.size:  # the piece in force at t = 0
            last = int(i0[-1])
            v0, s0 = self.values[last] + self.slopes[last] * (0.0 - self.times[last]), self.slopes[last]
        else:
            v0, s0 = self.initial, 0.0
        k = np.concatenate([[0], ki[keep]])
        v = np.concatenate([[v0], self.values[keep]])
        sl = np.concatenate([[s0], self.slopes[keep]])
        jp = np.concatenate([[0.0], jumps[keep]])
        same = np.concatenate([[False], (sl[1:] == 0.0) & (sl[:-1] == 0.0) & (v[1:] == v[:-1])])
        return k[~same], v[~same], sl[~same], jp[~same]

    def on_grid(self, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Events as (indices k of t = k dt, values), those at k >= n dropped and those before 0 folded into
        the value at 0. Raises ValueError for an event time that is not a multiple of ``dt``."""
        k = self.times / dt
        ki = _grid_index(self.times, dt, n)
        off = np.abs(k - ki) > 1e-6 * np.maximum(1.0, np.abs(k))
        if np.any(off & (ki >= 0) & (ki < n)):
            bad = self.times[off][0]
            raise ValueError(f"Signal: event time {bad!r} is not a multiple of the step dt = {dt!r}")
        keep = ki < n
        ki, vals = np.maximum(ki[keep], 0), self.values[keep]
        if ki.size > 1:  # several events at or before t = 0: the last one wins
            last = np.concatenate([ki[1:] != ki[:-1], [True]])
            ki, vals = ki[last], vals[last]
        return ki, vals


def _grid_index(times: np.ndarray, dt: float, n: int) -> np.ndarray:
    """round(times / dt) as int64, clipped to [-1, n] first: an event beyond the horizon (t = 1e20 s is more
    steps than int64 holds, and casting wrapped it onto k = 0, acting over the whole run) stays beyond it."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.round(np.clip(np.asarray(times, dtype=float) / dt, -1.0, float(n))).astype(np.int64)


@dataclass(frozen=True)
class Noise:
    """Gaussian measurement noise of standard deviation ``std``, from ``numpy.random.default_rng(seed)``."""

    std: float
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.std) and self.std >= 0.0):
            raise ValueError(f"Noise: std must be a finite number >= 0, got {self.std!r}")

    def samples(self, n: int) -> np.ndarray:
        """The ``n`` samples n(k dt), k = 0 .. n-1: the same for every call with the same seed."""
        return self.std * np.random.default_rng(self.seed).standard_normal(n)


def disturbance_signal(steps: list[tuple[float, float]]) -> Signal:
    """The sum of steps ``(time, amplitude)`` (several at one time add up), as one staircase."""
    if not steps:
        return Signal()
    times = np.array(sorted({t for t, _ in steps}), dtype=float)
    inc = np.zeros(times.size)
    for t, a in steps:
        inc[np.searchsorted(times, t)] += a
    return Signal.staircase(times, np.cumsum(inc))


@dataclass(frozen=True)
class Excitation:
    """The loop's external signals: reference ``r``, input disturbance ``d_u`` (at the plant, after the dead
    time), output disturbance ``d_y`` (added to the plant output), measurement ``noise``. Absent ones are
    zero."""

    r: Signal = field(default_factory=Signal)
    d_u: Signal = field(default_factory=Signal)
    d_y: Signal = field(default_factory=Signal)
    noise: Noise | None = None

    def __post_init__(self) -> None:
        if self.d_u.has_slopes or self.d_y.has_slopes:
            raise ValueError("Excitation: the disturbances d_u and d_y must be piecewise constant")

    def reference_change(self) -> tuple[float, float]:
        """(t0, r before t0): when the reference first changes (a step, the start of a ramp), and its value
        before. The costs and the step specifications are measured from there; (0, 0) for a reference that
        never changes."""
        t0 = self.r.first_change()
        return (0.0, 0.0) if t0 is None else (max(0.0, t0), float(self.r.initial))

    def digest(self) -> str:
        """A hash of everything that determines a simulation (for cache keys: a repr elides long arrays)."""
        h = hashlib.sha256()
        for sig in (self.r, self.d_u, self.d_y):
            for arr in (sig.times, sig.values, sig.slopes, np.array([sig.initial])):
                h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
                h.update(b"|")
        h.update(repr(self.noise).encode())
        return h.hexdigest()

    @classmethod
    def step(cls, amplitude: float = 1.0, at: float = 0.0) -> Excitation:
        return cls(r=Signal.step(amplitude, at))

    @property
    def is_single_step(self) -> bool:
        """True for a reference that only jumps at t = 0 (or not at all) and no disturbances: the case the
        step specifications and the streamed costs were defined for."""
        r = self.r
        return (
            self.d_u.peak() == 0.0
            and self.d_y.peak() == 0.0
            and r.times.size <= 1
            and (r.times.size == 0 or r.times[0] <= 0.0)
            and not r.has_slopes
            and self.noise is None
        )

    def scale(self, t_final: float | None = None) -> float:
        """The largest |value| any of the signals takes up to ``t_final`` (the divergence rule's scale)."""
        return max(self.r.peak(t_final), self.d_u.peak(), self.d_y.peak())
