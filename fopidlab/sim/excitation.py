"""What drives a simulated loop: piecewise-constant reference and disturbance sequences.

A :class:`Signal` is right-continuous and piecewise constant: ``initial`` before its first event, then
``values[i]`` on ``[times[i], times[i+1])``. An :class:`Excitation` bundles the three signals the engine
(:func:`fopidlab.sim.engine.simulate`) takes:

* ``r``   -- the reference;
* ``d_u`` -- an input (load) disturbance added to the plant input *at the plant*, i.e. after the
  nonlinearities and after the dead time (a load torque acts on the motor, not on the command): it enters the
  plant through the exact zero-order-hold gain, so its steps need no sub-steps;
* ``d_y`` -- an output disturbance added to the plant output: the loop's output ``y`` (recorded, in the
  costs and fed back) includes it.

Before t = 0 the loop is at rest (plant input history zero); an event at t = 0 is part of the start. Every
event time must lie on the simulation grid (a multiple of ``dt``): the engine restarts its sub-stepping at
every reference or output-disturbance event and treats the jump it causes exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Excitation", "Signal"]


@dataclass(frozen=True)
class Signal:
    """A piecewise-constant, right-continuous signal: ``initial`` before ``times[0]``, ``values[i]`` from
    ``times[i]`` on. ``times`` strictly increasing, finite."""

    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    initial: float = 0.0

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float).ravel()
        v = np.asarray(self.values, dtype=float).ravel()
        if t.shape != v.shape:
            raise ValueError(f"Signal: {t.size} event times but {v.size} values")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v)) and np.isfinite(self.initial)):
            raise ValueError("Signal: event times and values must be finite")
        if np.any(np.diff(t) <= 0):
            raise ValueError("Signal: event times must be strictly increasing")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "initial", float(self.initial))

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
        t = np.asarray(t, dtype=float)
        if self.values.size == 0:
            return np.full(t.shape, self.initial)
        i = np.searchsorted(self.times, t, side="right") - 1
        return np.where(i >= 0, self.values[np.maximum(i, 0)], self.initial)

    def peak(self) -> float:
        """The largest |value| the signal takes."""
        return float(max(abs(self.initial), np.max(np.abs(self.values), initial=0.0)))

    def on_grid(self, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Events as (indices k of t = k dt, values), those at k >= n dropped and those before 0 folded into
        the value at 0. Raises ValueError for an event time that is not a multiple of ``dt``."""
        k = self.times / dt
        ki = np.round(k).astype(np.int64)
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


@dataclass(frozen=True)
class Excitation:
    """The loop's external signals: reference ``r``, input disturbance ``d_u`` (at the plant, after the dead
    time), output disturbance ``d_y`` (added to the plant output). Absent ones are zero."""

    r: Signal = field(default_factory=Signal)
    d_u: Signal = field(default_factory=Signal)
    d_y: Signal = field(default_factory=Signal)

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
        )

    def scale(self) -> float:
        """The largest |value| any of the signals takes (the divergence rule's scale)."""
        return max(self.r.peak(), self.d_u.peak(), self.d_y.peak())
