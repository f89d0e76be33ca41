"""Multi-objective tuning: ``tuning.objectives: [IAE, TV_u, Ms]`` and the Pareto-front arithmetic.

Objectives (2 or 3, all minimised) are registered costs (IAE, ISE, TV_u, ISU, SAT, ...: from one simulation
of the population) or the frequency-domain peaks ``Ms`` / ``Mt`` (from the exact loop gain, one vectorised
pass: :mod:`fopidlab.analysis.batch_margins`). :class:`ParetoProblem` evaluates a population to
``(P, k + 1)``: the k objectives and the total violation of ``tuning.constraints`` (NSGA-II's constrained
domination, :mod:`fopidlab.tuning.optimizers.nsga2`).

Front arithmetic (used by the study and its tests):

* :func:`non_dominated` -- the rows no other row dominates (weakly better everywhere, better somewhere);
* :func:`hypervolume` -- the exact dominated hypervolume of a 2- or 3-objective front below a reference point
  (2-D: a sum of rectangles; 3-D: slices along the third objective, each an exact 2-D hypervolume);
* :func:`normalizer` -- the study's common scale: objectives mapped by the merged front's ideal and nadir
  points to [0, 1], the reference point 1.1 in every coordinate, so the hypervolumes of the repeats compare;
* :func:`knee` -- the compromise point: the front member nearest (Euclidean, normalised) to the ideal point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fopidlab.errors import ConfigError, brief
from fopidlab.sim.engine import Loop, SimulationSettings, simulate
from fopidlab.tuning.constraints import Constraints
from fopidlab.tuning.costs import COSTS, get_cost

__all__ = [
    "FREQUENCY_OBJECTIVES", "ParetoProblem", "parse_objectives", "non_dominated", "hypervolume",
    "normalizer", "knee",
]  # fmt: skip

FREQUENCY_OBJECTIVES = ("Ms", "Mt")


def parse_objectives(value, path: str, optimizers: list[tuple[str, dict]]) -> list[str]:
    """``[IAE, TV_u, Ms]`` -> canonical names (2 or 3, unique); the optimisers must be multi-objective ones
    then, and single-objective ones otherwise (an error names the field)."""
    from fopidlab.tuning.optimizers import MULTI_OBJECTIVE

    multi = [o for o, _ in optimizers if o in MULTI_OBJECTIVE]
    if value is None:
        if multi:
            raise ConfigError(f"{path}: {multi[0]} is multi-objective: give tuning.objectives (2 or 3 names)")
        return []
    if not isinstance(value, list) or not 2 <= len(value) <= 3:
        raise ConfigError(f"{path}: must be a list of 2 or 3 objective names, got {brief(value)}")
    known = {k.upper(): k for k in (*COSTS, *FREQUENCY_OBJECTIVES)}
    out: list[str] = []
    for i, name in enumerate(value):
        canon = known.get(str(name).upper()) if isinstance(name, str) else None
        if canon is None:
            raise ConfigError(
                f"{path}[{i}]: unknown objective {brief(name)} (known: {', '.join(known.values())})"
            )
        if canon in out:
            raise ConfigError(f"{path}[{i}]: {canon} given twice")
        out.append(canon)
    single = [o for o, _ in optimizers if o not in MULTI_OBJECTIVE]
    if single:
        raise ConfigError(
            f"{path.rsplit('.', 1)[0]}.optimizers: {single[0]} is single-objective; with objectives use "
            f"{', '.join(MULTI_OBJECTIVE)}"
        )
    return out


@dataclass
class ParetoProblem:
    """A population -> ``(P, k + 1)``: the objectives (module docstring) and the constraint violation."""

    loop: Loop
    settings: SimulationSettings
    objectives: list[str]
    constraints: Constraints = field(default_factory=Constraints)
    penalty: float = 1e6

    def __call__(self, thetas: np.ndarray) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        P = thetas.shape[0]
        cols: dict[str, np.ndarray] = {}
        freq = [o for o in self.objectives if o in FREQUENCY_OBJECTIVES]
        v = np.zeros(P)
        if freq or self.constraints.frequency:
            from fopidlab.analysis.batch_margins import BatchLoopGain, batch_margins

            c = self.constraints
            wanted = tuple(dict.fromkeys([*freq, *(b.quantity for b in c.frequency)]))
            m = batch_margins(
                BatchLoopGain(self.loop.controller, thetas, self.loop.plant), c.w_range, c.points, wanted
            )
            for o in freq:
                q = m.quantity(o)
                cols[o] = np.where(np.isfinite(q), np.minimum(q, self.penalty), self.penalty)
            for b in c.frequency:
                v = v + b.violation(m.quantity(b.quantity))
        sim = [o for o in self.objectives if o not in FREQUENCY_OBJECTIVES]
        if sim or self.constraints.time:
            out = simulate(self.loop, thetas, self.settings)
            for o in sim:
                cols[o] = get_cost(o, penalty=self.penalty)(out)
            if self.constraints.time:
                v = v + self.constraints.time_violation(out)
        return np.column_stack([*(cols[o] for o in self.objectives), v])


def non_dominated(f: np.ndarray) -> np.ndarray:
    """Boolean mask of the rows of ``f`` (N, k) that no other row dominates (duplicates all kept)."""
    f = np.asarray(f, dtype=float)
    if f.shape[0] == 0:
        return np.zeros(0, bool)
    le = np.all(f[:, None, :] <= f[None, :, :], axis=2)
    lt = np.any(f[:, None, :] < f[None, :, :], axis=2)
    dominated = np.any(le & lt, axis=0)
    return ~dominated


def _hv2(f: np.ndarray, ref: np.ndarray) -> float:
    f = f[np.all(f < ref, axis=1)]
    if f.shape[0] == 0:
        return 0.0
    f = f[np.lexsort((f[:, 1], f[:, 0]))]
    hv, best_y = 0.0, ref[1]
    for x, y in f:  # by x ascending: each lower y adds the strip [x, ref_x] x [y, best_y]
        if y < best_y:
            hv += (ref[0] - x) * (best_y - y)
            best_y = y
    return float(hv)


def hypervolume(f: np.ndarray, ref: np.ndarray) -> float:
    """Exact hypervolume dominated by the rows of ``f`` (N, 2 or 3) and bounded by ``ref`` (minimisation)."""
    f = np.asarray(f, dtype=float)
    ref = np.asarray(ref, dtype=float)
    if f.ndim != 2 or f.shape[1] != ref.size or ref.size not in (2, 3):
        raise ValueError("hypervolume: a front of 2 or 3 objectives and a reference point of that size")
    if ref.size == 2:
        return _hv2(f, ref)
    f = f[np.all(f < ref, axis=1)]
    if f.shape[0] == 0:
        return 0.0
    z = np.sort(np.unique(f[:, 2]))
    hv = 0.0
    for i, zi in enumerate(z):
        z_next = z[i + 1] if i + 1 < z.size else ref[2]
        hv += _hv2(f[f[:, 2] <= zi, :2], ref[:2]) * (z_next - zi)
    return float(hv)


def normalizer(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ideal, nadir) of the merged front ``f``: objectives map to (f - ideal) / (nadir - ideal)."""
    f = np.asarray(f, dtype=float)
    ideal, nadir = f.min(axis=0), f.max(axis=0)
    return ideal, np.where(nadir > ideal, nadir, ideal + 1.0)


def knee(f: np.ndarray) -> int:
    """Index of the front member nearest the ideal point in the normalised objectives."""
    ideal, nadir = normalizer(f)
    z = (np.asarray(f, dtype=float) - ideal) / (nadir - ideal)
    return int(np.argmin(np.sqrt((z**2).sum(axis=1))))
