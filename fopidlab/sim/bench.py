"""Throughput of the batched simulation kernel on the paper's tuning problems.

The loops are the ones the metaheuristics evaluate (Dakua & Pati Fig. 13): DC servo (plant defaults, eq. 21,
L = 0.01 s) with backlash H = 0.05, k = 1, under a unit step over the paper defaults (t_final 20 s,
dt 1e-3 s). The population is ``population`` candidates drawn uniformly in the paper's bounds (sec. 5.1:
K_P, K_I, K_D in [0, 75]; FOPID also lambda, mu in [0, 1]). The PID derivative acts on the measurement and
the FOPID's on the error (the loops Tables 7 and 10 evidently used, see the papers' README).

Two more cases exercise the engine's other paths on the PID loop: ``record`` drives it with a 6,000-sample
reference staircase (a record every 10 ms over 60 s at dt = 1 ms, a new level every second: 60 events, each
restarting the sub-stepping), ``plants`` gives every candidate its own plant (DC servo gain and dead time
drawn within +-20 %, the per-candidate plant and delay path).

The first call (numba compilation or loading of its cache) is made on a tiny run and not timed. The kernel
is serial: the numbers are single-thread throughput. ``seconds`` is the whole :func:`simulate` call
(including the per-candidate modal decomposition, reported separately as ``setup_seconds``).
"""

from __future__ import annotations

import os
import platform
import time
from typing import Any

import numba
import numpy as np

from fopidlab.models.controllers import FOPID, PID, Controller
from fopidlab.models.nonlinearities import Backlash
from fopidlab.models.plants import DcMotorPlant
from fopidlab.sim.engine import (
    DEFAULT_DT,
    DEFAULT_T_FINAL,
    Excitation,
    Loop,
    Signal,
    SimulationSettings,
    simulate,
)

__all__ = ["BOUNDS", "KINDS", "bench_loop", "run_bench"]

#: the timed cases: the paper's two tuning loops, then the PID loop on a reference record and with a plant
#: per candidate
KINDS: tuple[str, ...] = ("pid", "fopid", "record", "plants")

#: the paper's search bounds per controller kind (name -> (low, high))
BOUNDS: dict[str, dict[str, tuple[float, float]]] = {
    "pid": {"kp": (0.0, 75.0), "ki": (0.0, 75.0), "kd": (0.0, 75.0)},
    "fopid": {"kp": (0.0, 75.0), "ki": (0.0, 75.0), "kd": (0.0, 75.0), "lam": (0.0, 1.0), "mu": (0.0, 1.0)},
}


def bench_loop(kind: str) -> Loop:
    """The paper's tuning loop for ``kind`` ('pid' or 'fopid'; 'record' and 'plants' run the PID loop)."""
    if kind in ("pid", "record", "plants"):
        controller: Controller = PID(N_F=1000.0, derivative_on="measurement")
    elif kind == "fopid":
        controller = FOPID(N_F=1000.0, derivative_on="error")
    else:
        raise ValueError(f"unknown bench loop {kind!r} ({', '.join(KINDS)})")
    return Loop(plant=DcMotorPlant(), controller=controller, nonlinearities=[Backlash(H=0.05, k=1.0)])


def run_bench(
    population: int = 1000,
    *,
    seed: int = 0,
    t_final: float = DEFAULT_T_FINAL,
    dt: float = DEFAULT_DT,
    repeats: int = 1,
    kinds: tuple[str, ...] = ("pid", "fopid"),
) -> dict[str, Any]:
    """Time :func:`simulate` on ``population`` random candidates for each loop; best of ``repeats``.

    Returns ``{"settings": {...}, "machine": {...}, "pid": {...}, "fopid": {...}, ...}`` (one entry per kind
    of ``kinds``, any of :data:`KINDS`; ``record`` runs its own 60 s horizon) where each loop entry has
    ``population``, ``steps`` (t_final / dt), ``seconds``, ``setup_seconds``, ``sims_per_s``,
    ``agent_steps_per_s`` (= sims_per_s * steps) and ``diverged`` (candidates flagged unstable).
    """
    if population < 1 or repeats < 1:
        raise ValueError("population and repeats must be >= 1")
    rng = np.random.default_rng(seed)
    settings = SimulationSettings(t_final=t_final, dt=dt)
    result: dict[str, Any] = {
        "settings": {
            "t_final": t_final,
            "dt": dt,
            "reference": "step",
            "population": population,
            "seed": seed,
        },
        "machine": {
            "python": platform.python_version(),
            "numba": numba.__version__,
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
            "threads": 1,
        },
    }
    for kind in kinds:
        loop = bench_loop(kind)
        bounds = BOUNDS["fopid" if kind == "fopid" else "pid"]
        lo, hi = (np.array(v) for v in zip(*bounds.values(), strict=True))
        thetas = rng.uniform(lo, hi, size=(population, lo.size))
        run_settings, kw = _case(kind, settings, population, rng)
        simulate(loop, thetas[:2], SimulationSettings(t_final=10 * dt, dt=dt))  # compile / load cache
        best = best_setup = float("inf")
        out = None
        for _ in range(repeats):
            t0 = time.perf_counter()
            loop.controller.population_modes(thetas)
            best_setup = min(best_setup, time.perf_counter() - t0)
            t0 = time.perf_counter()
            out = simulate(loop, thetas, run_settings, **kw)
            best = min(best, time.perf_counter() - t0)
        sims = population / best
        case_steps = int(round(run_settings.t_final / dt))
        result[kind] = {
            "population": population,
            "steps": case_steps,
            "seconds": best,
            "setup_seconds": best_setup,
            "sims_per_s": sims,
            "agent_steps_per_s": sims * case_steps,
            "diverged": int(np.count_nonzero(out.status)) if out is not None else 0,
        }
    return result


def _case(
    kind: str, settings: SimulationSettings, population: int, rng: np.random.Generator
) -> tuple[SimulationSettings, dict[str, Any]]:
    """The settings and extra :func:`simulate` arguments of a bench case."""
    if kind == "record":  # 6,000 record samples of 10 ms, a new reference level every second
        n_rec, every = 6000, 100
        levels = np.repeat(rng.uniform(-1.0, 1.0, n_rec // every), every)
        ref = Signal.from_samples(levels, 0.01)
        return SimulationSettings(t_final=n_rec * 0.01, dt=settings.dt, record_dt=0.01), {
            "excitation": Excitation(r=ref)
        }
    if kind == "plants":  # each candidate its own DC servo: gain and dead time within +-20 %
        base = DcMotorPlant()
        gain = rng.uniform(0.8, 1.2, population)
        delay = np.round(rng.uniform(0.8, 1.2, population) * base.delay / settings.dt) * settings.dt
        plants = [DcMotorPlant(K_A=base.K_A * g, delay=float(d)) for g, d in zip(gain, delay, strict=True)]
        return settings, {"plants": plants}
    return settings, {}


# The fractional-plant case (issue 21): the PID loop with the DC servo replaced by a FOPDT-alpha plant,
# e^{-0.01 s} / (s^0.7 + 1), simulated as its default realization (approximation.tol 1e-4: ~30 states), so
# its throughput beside "pid" is the price of a fractional plant in the one kernel.
KINDS = (*KINDS, "fractional")
_integer_bench_loop = bench_loop


def bench_loop(kind: str) -> Loop:  # type: ignore[no-redef]  # adds the fractional case
    """:func:`bench_loop` above, and 'fractional': the PID loop on a FOPDT-alpha plant."""
    if kind != "fractional":
        return _integer_bench_loop(kind)
    from fopidlab.models.plants import FopdtAlphaPlant

    plant = FopdtAlphaPlant(K=1.0, T=1.0, alpha=0.7, delay=0.01)
    controller = PID(N_F=1000.0, derivative_on="measurement")
    return Loop(plant=plant, controller=controller, nonlinearities=[Backlash(H=0.05, k=1.0)])
