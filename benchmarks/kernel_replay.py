"""The kernel calls of one :func:`simulate`, captured once and replayed: a kernel-only timing for A/B work.

    .venv/bin/python -m benchmarks.kernel_replay capture KIND P FILE [--costs-only]
    .venv/bin/python -m benchmarks.kernel_replay time FILE [CALLS]

``capture`` runs the bench loop ``KIND`` (pid, fopid, fopid2; :func:`benchmarks.kernel_bench.bench_loop`) on
``P`` random candidates in the bench's bounds (seed 0), 20 s at 1 ms, with the default record or a tuning
call's two-point one (``--costs-only``), and pickles the argument tuples of every kernel call it makes (the
FOPID case makes one per group of sub-stepping levels). ``time`` replays them ``CALLS`` times (default 10)
after one untimed call (the compilation, or the loading of numba's cache) and prints the least thread time
of one replay, in ms. The inputs stay the same bits, so two versions of the engine can be compared on the
same work: a worktree each (``git worktree add``), ``PYTHONPATH`` pointing at it, one process at a time on
one core (``taskset -c 0``), alternating, with the other core idle. On this VM that reads differences of a
few per cent where two processes pinned side by side (round 16's pairs) scattered by 20 % (docs/
performance.md, round 18).
"""

from __future__ import annotations

import pickle
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import benchmarks.kernel_bench as kb
from fopidlab.sim.engine import SimulationSettings, simulate
from fopidlab.sim.kernel import kernel_for_codes
from fopidlab.tuning.costs import get_cost
from fopidlab.tuning.problem import costs_only_settings


def capture(kind: str, population: int, path: Path, costs_only: bool = False) -> int:
    """Pickle the kernel calls of one bench-shaped :func:`simulate` to ``path``; their number."""
    loop = kb.bench_loop(kind)
    lo, hi = np.array(list(kb.BOUNDS.get(kind, kb.BOUNDS["pid"]).values())).T
    thetas = np.random.default_rng(0).uniform(lo, hi, (population, lo.size))
    settings = SimulationSettings(t_final=20.0)
    if costs_only:
        settings = costs_only_settings(settings, get_cost("ISE"))
    calls: list[tuple[Any, ...]] = []

    def recording(kernel: Any, args: tuple[Any, ...]) -> None:
        calls.append(args)
        kernel(*args)

    with kb.kernel_calls(recording):
        simulate(loop, thetas, settings)
    path.write_bytes(pickle.dumps(calls))
    return len(calls)


def loaded(path: Path, lanes: int | None = None) -> list[tuple[Any, tuple[Any, ...]]]:
    """(kernel, arguments) of each captured call of ``path`` (of ``lanes`` candidates only, if given), each
    run once, untimed: the compilation, or the loading of numba's cache, is behind them."""
    captured = pickle.loads(path.read_bytes())
    if lanes is not None:
        captured = [args for args in captured if args[17].shape[0] == lanes]  # (argument 17: dr)
    pairs = [(kernel_for_codes(args[19]), args) for args in captured]  # (argument 19: the chain's codes)
    for kernel, args in pairs:
        kernel(*args)
    return pairs


def replay(path: Path, calls: int = 10) -> float:
    """The least thread time (s) of replaying the captured kernel calls, over ``calls`` replays."""
    pairs = loaded(path)
    best = np.inf
    for _ in range(calls):
        t = time.thread_time()
        for kernel, args in pairs:
            kernel(*args)
        best = min(best, time.thread_time() - t)
    return float(best)


def main(argv: list[str]) -> None:
    if len(argv) >= 4 and argv[0] == "capture":
        n = capture(argv[1], int(argv[2]), Path(argv[3]), "--costs-only" in argv[4:])
        print(f"{n} kernel call(s) -> {argv[3]}")
    elif len(argv) >= 2 and argv[0] == "time":
        print(f"{1e3 * replay(Path(argv[1]), int(argv[2]) if len(argv) > 2 else 10):.1f}")
    else:
        print(__doc__, file=sys.stderr)
        raise SystemExit(2)


if __name__ == "__main__":
    main(sys.argv[1:])
