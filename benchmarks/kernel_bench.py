"""Throughput of the batched simulation kernel on the paper's tuning problems.

The loops are the ones the metaheuristics evaluate (Dakua & Pati Fig. 13): DC servo (plant defaults, eq. 21,
L = 0.01 s) with backlash H = 0.05, k = 1, under a unit step over the paper defaults (t_final 20 s,
dt 1e-3 s). The population is ``population`` candidates drawn uniformly in the paper's bounds (sec. 5.1:
K_P, K_I, K_D in [0, 75]; FOPID also lambda, mu in [0, 1]). The PID derivative acts on the measurement and
the FOPID's on the error (the loops Tables 7 and 10 evidently used, see the papers' README).

``fopid2`` is the FOPID loop with the orders in [0, 2] (the paper's second box, Table 9: about half the
candidates have a complex pair of derivative modes). More cases exercise the engine's other paths on the
PID loop: ``record`` drives it with a 6,000-sample reference staircase (a record every 10 ms over 60 s at
dt = 1 ms, a new level every second: 60 events, each restarting the sub-stepping), ``plants`` gives every
candidate its own plant (DC servo gain and dead time drawn within +-20 %, the per-candidate plant and
delay path), ``sampled`` runs the PID loop's plant and
backlash under a sampled controller (:class:`~fopidlab.models.discrete.DiscreteFOPID`, T = 10 ms, its
5-sample memory; the same random gains and orders as the FOPID case).

The speed references: the hand-written scalar numba kernels of ``shared/bench/speed_ref.py`` (one candidate
at a time, one loop each: the PID loop and a FOPID loop with the bench's per-step work), found in the
repository's parent folders or at ``$FOPIDLAB_SPEED_REF``. When found, every round times each case and then
its reference right after it (interleaved, so that a change of the machine's load hits both), and the
result carries ``ref_sims_per_s`` and ``ratio`` (the best of the rounds of each); the ``plants`` case
carries ``ratio_to_shared``, its speed over the shared-plant ``pid`` case's, on the ``pid`` case's
candidates and timed right after it in each round (timed after the ``record`` case, whose 6,000-sample
records a call allocates, it ran ~25 % slower: docs/performance.md, round 16).

The cases simulate with the default settings: a 2,001-point record of y, u and v beside the costs. The
reference kernels record nothing, and a tuning study's call records nothing but two points
(:func:`~fopidlab.tuning.problem.costs_only_settings`): each case with a reference is also timed so
(``costs_only_sims_per_s``, ``costs_only_ratio``), interleaved with the rest, the same candidates.

The first call (numba compilation or loading of its cache) is made on a tiny run and not timed. The kernel
is serial: the numbers are single-thread throughput. ``seconds`` is the whole :func:`simulate` call
(including the per-candidate modal decomposition, reported separately as ``setup_seconds``).
"""

from __future__ import annotations

import contextlib
import io
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numba
import numpy as np

import fopidlab.sim.engine as engine
from fopidlab.models.controllers import FOPID, PID, Controller
from fopidlab.models.discrete import DiscreteFOPID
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
from fopidlab.tuning.costs import get_cost
from fopidlab.tuning.problem import costs_only_settings

__all__ = ["BOUNDS", "KINDS", "bench_loop", "find_reference", "kernel_calls", "run_bench"]

#: the timed cases: the paper's two tuning loops, then the PID loop on a reference record, with a plant
#: per candidate, under a sampled controller, and on a fractional plant (issue 21: the PID loop with the DC
#: servo replaced by e^{-0.01 s} / (s^0.7 + 1), simulated as its default realization, approximation.tol 1e-4,
#: ~30 states: its throughput beside "pid" is the price of a fractional plant in the one kernel)
KINDS: tuple[str, ...] = ("pid", "fopid", "fopid2", "record", "plants", "sampled", "fractional")

#: the case each reference kernel of speed_ref.py times (its function name; ``fopid2``'s candidates have
#: the same 24 modes as ``fopid``'s, the per-step work of batch_fopid)
REFERENCE_KERNELS = {"pid": "batch", "fopid": "batch_fopid", "fopid2": "batch_fopid"}

#: the paper's search bounds per controller kind (name -> (low, high))
BOUNDS: dict[str, dict[str, tuple[float, float]]] = {
    "pid": {"kp": (0.0, 75.0), "ki": (0.0, 75.0), "kd": (0.0, 75.0)},
    "fopid": {"kp": (0.0, 75.0), "ki": (0.0, 75.0), "kd": (0.0, 75.0), "lam": (0.0, 1.0), "mu": (0.0, 1.0)},
    "fopid2": {"kp": (0.0, 75.0), "ki": (0.0, 75.0), "kd": (0.0, 75.0), "lam": (0.0, 2.0), "mu": (0.0, 2.0)},
}


@contextlib.contextmanager
def kernel_calls(on_call: Callable[[Any, tuple[Any, ...]], Any]) -> Iterator[None]:
    """Within the block, every kernel call the engine makes (:func:`simulate` and the open loop of
    :func:`fopidlab.sim.open_loop.simulate_open_loop`) goes to ``on_call(kernel, args)`` instead (``kernel``:
    the one it would have called; ``on_call`` runs it, times it, records it or stubs it): how the
    benchmarks time or capture the kernel apart from the setup around it."""
    import fopidlab.sim.open_loop as open_loop

    modules: tuple[ModuleType, ...] = (engine, open_loop)
    real = [m.kernel_for_codes for m in modules]

    def intercepting(choose: Any) -> Any:
        def intercepted(codes: np.ndarray, kernel: Any = None) -> Any:
            chosen = choose(codes, kernel)
            return lambda *args: on_call(chosen, args)

        return intercepted

    for m, r in zip(modules, real, strict=True):
        setattr(m, "kernel_for_codes", intercepting(r))  # noqa: B010 (a module's attribute, typed loosely)
    try:
        yield
    finally:
        for m, r in zip(modules, real, strict=True):
            setattr(m, "kernel_for_codes", r)  # noqa: B010


def bench_loop(kind: str) -> Loop:
    """The paper's tuning loop for ``kind`` ('pid' or 'fopid'; 'record' and 'plants' run the PID loop,
    'fractional' the PID loop on a FOPDT-alpha plant)."""
    if kind == "fractional":
        from fopidlab.models.plants import FopdtAlphaPlant

        plant = FopdtAlphaPlant(K=1.0, T=1.0, alpha=0.7, delay=0.01)
        controller_f = PID(N_F=1000.0, derivative_on="measurement")
        return Loop(plant=plant, controller=controller_f, nonlinearities=[Backlash(H=0.05, k=1.0)])
    if kind in ("pid", "record", "plants"):
        controller: Controller = PID(N_F=1000.0, derivative_on="measurement")
    elif kind in ("fopid", "fopid2"):
        controller = FOPID(N_F=1000.0, derivative_on="error")
    elif kind == "sampled":
        controller = DiscreteFOPID(T=0.01)
    else:
        raise ValueError(f"unknown bench loop {kind!r} ({', '.join(KINDS)})")
    return Loop(plant=DcMotorPlant(), controller=controller, nonlinearities=[Backlash(H=0.05, k=1.0)])


def find_reference() -> Path | None:
    """``$FOPIDLAB_SPEED_REF``, else the first ``shared/bench/speed_ref.py`` in this checkout's parent
    folders (a worktree or a clone beside the project's shared folder), else None."""
    env = os.environ.get("FOPIDLAB_SPEED_REF")
    if env:
        return Path(env) if Path(env).is_file() else None
    for parent in Path(__file__).resolve().parents[1:]:
        cand = parent / "shared" / "bench" / "speed_ref.py"
        if cand.is_file():
            return cand
    return None


def _load_reference(path: Path) -> ModuleType:
    """Import speed_ref.py by path (it times itself once on import: its print is swallowed, its compiled
    kernels and inputs are what the interleaved rounds use). Compiled without numba's cache: a cache
    written under this module name would not load for ``python speed_ref.py`` (its module is __main__),
    and the compile call is not timed anyway."""
    name = "fopidlab_speed_ref"
    if name in sys.modules:
        return sys.modules[name]
    source = path.read_text().replace("cache=True", "cache=False")
    mod = ModuleType(name)
    mod.__file__ = str(path)
    sys.modules[name] = mod
    with contextlib.redirect_stdout(io.StringIO()):
        exec(compile(source, str(path), "exec"), mod.__dict__)
    return mod


def _reference_call(ref: ModuleType, kind: str, population: int, steps: int) -> Callable[[], Any]:
    """A call of speed_ref's kernel for ``kind`` on ``population`` of its candidates (its 1000 repeated)."""
    idx = np.arange(population) % ref.KP.shape[0]
    KP, KI, KD = (np.ascontiguousarray(x[idx]) for x in (ref.KP, ref.KI, ref.KD))
    if kind == "pid":
        return lambda: ref.batch(
            ref.Ad, ref.Bd, ref.Cv, steps, 10, 0.05, KP, KI, KD, 1000.0, ref.dt, 1.0, ref.dt
        )
    Aa, Gg = np.ascontiguousarray(ref.Aa[idx]), np.ascontiguousarray(ref.Gg[idx])
    return lambda: ref.batch_fopid(ref.Ad, ref.Bd, ref.Cv, steps, 10, 0.05, KP, Aa, Gg, ref.dt, 1.0)


def run_bench(
    population: int = 1000,
    *,
    seed: int = 0,
    t_final: float = DEFAULT_T_FINAL,
    dt: float = DEFAULT_DT,
    repeats: int = 1,
    kinds: tuple[str, ...] = ("pid", "fopid"),
    reference: Path | str | bool | None = True,
) -> dict[str, Any]:
    """Time :func:`simulate` on ``population`` random candidates for each loop; best of ``repeats`` rounds,
    the cases (and their references) interleaved in each round.

    Returns ``{"settings": {...}, "machine": {...}, "pid": {...}, "fopid": {...}, ...}`` (one entry per kind
    of ``kinds``, any of :data:`KINDS`; ``record`` runs its own 60 s horizon) where each loop entry has
    ``population``, ``steps`` (t_final / dt), ``seconds``, ``setup_seconds``, ``sims_per_s``,
    ``agent_steps_per_s`` (= sims_per_s * steps) and ``diverged`` (candidates flagged unstable), and, with a
    reference (``reference``: True finds it, see :func:`find_reference`; a path; False/None none),
    ``ref_sims_per_s`` and ``ratio`` for the cases :data:`REFERENCE_KERNELS` names; ``plants`` (with
    ``pid``) has ``ratio_to_shared``.
    """
    if population < 1 or repeats < 1:
        raise ValueError("population and repeats must be >= 1")
    ref_path = find_reference() if reference is True else (Path(reference) if reference else None)
    ref = _load_reference(ref_path) if ref_path is not None else None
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
            "reference": None if ref_path is None else str(ref_path),
        },
    }
    cases: list[tuple[Any, ...]] = []
    for kind in kinds:
        loop = bench_loop(kind)
        bounds = BOUNDS["fopid" if kind == "sampled" else kind if kind in BOUNDS else "pid"]
        lo, hi = (np.array(v) for v in zip(*bounds.values(), strict=True))
        thetas = rng.uniform(lo, hi, size=(population, lo.size))
        shared = [c for c in cases if c[0] == "pid"]
        if kind == "plants" and shared:
            # the shared-plant case's candidates: its ratio_to_shared is then the price of per-candidate
            # plants alone (other gains from the same bounds ran 0.79-0.98x of pid's speed on one machine)
            thetas = shared[0][2]
        run_settings, kw = _case(kind, settings, population, rng)
        simulate(loop, thetas[:2], SimulationSettings(t_final=10 * dt, dt=dt))  # compile / load cache
        steps = int(round(run_settings.t_final / dt))
        ref_call = None
        if ref is not None and kind in REFERENCE_KERNELS:
            ref_call = _reference_call(ref, kind, population, steps)
            ref_call()  # (compiled on import; one untimed call)
        cases.append((kind, loop, thetas, run_settings, kw, steps, ref_call))
    kinds_run = [c[0] for c in cases]
    if "plants" in kinds_run and "pid" in kinds_run:  # timed right after the case it is compared with
        cases.insert(kinds_run.index("pid") + 1, cases.pop(kinds_run.index("plants")))
    best = {kind: float("inf") for kind in kinds}
    best_setup = dict(best)
    best_ref = dict(best)
    best_costs = dict(best)
    costs_only = costs_only_settings(settings, get_cost("ISE"))
    status: dict[str, np.ndarray] = {}
    for _ in range(repeats):  # rounds: every case, then its reference, in each
        for kind, loop, thetas, run_settings, kw, _steps, ref_call in cases:
            t0 = time.perf_counter()
            if kind != "sampled":
                loop.controller.population_modes(thetas)
            best_setup[kind] = min(best_setup[kind], time.perf_counter() - t0)
            t0 = time.perf_counter()
            status[kind] = simulate(loop, thetas, run_settings, **kw).status
            best[kind] = min(best[kind], time.perf_counter() - t0)
            if ref_call is not None:
                t0 = time.perf_counter()
                ref_call()
                best_ref[kind] = min(best_ref[kind], time.perf_counter() - t0)
                t0 = time.perf_counter()
                simulate(loop, thetas, costs_only, **kw)
                best_costs[kind] = min(best_costs[kind], time.perf_counter() - t0)
    for kind, _loop, _thetas, _s, _kw, case_steps, ref_call in cases:
        sims = population / best[kind]
        entry: dict[str, Any] = {
            "population": population,
            "steps": case_steps,
            "seconds": best[kind],
            "setup_seconds": best_setup[kind],
            "sims_per_s": sims,
            "agent_steps_per_s": sims * case_steps,
            "diverged": int(np.count_nonzero(status[kind])),
        }
        if ref_call is not None:
            entry["ref_sims_per_s"] = population / best_ref[kind]
            entry["ratio"] = sims / entry["ref_sims_per_s"]
            entry["costs_only_sims_per_s"] = population / best_costs[kind]
            entry["costs_only_ratio"] = entry["costs_only_sims_per_s"] / entry["ref_sims_per_s"]
        result[kind] = entry
    if "plants" in result and "pid" in result:
        result["plants"]["ratio_to_shared"] = result["plants"]["sims_per_s"] / result["pid"]["sims_per_s"]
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
