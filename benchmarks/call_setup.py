"""A tuning call's CPU time split into the kernel call and the rest (the Python setup and the Outcome).

    .venv/bin/python -m benchmarks.call_setup [KIND [P [CALLS]]]      # default pid 30 20

``simulate`` on ``CALLS`` populations of ``P`` random gains of the bench loop ``KIND`` (pid, fopid or
fopid2), 20 s at 1 ms, as a tuning study calls it (one generation of its repeats in lockstep: P = repeats x
agents); the kernel call is timed inside (thread time). Then the same calls with an early stop that freezes
every candidate at the kernel's first check (step 128): the call is then nearly all setup (best of 5 rounds).
docs/performance.md (round 6) has the figures; run it beside another version of the engine, alternately.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

import benchmarks.kernel_bench as kb
from fopidlab.sim.engine import EarlyStop, SimulationSettings, simulate


def main(argv: list[str]) -> None:
    kind = argv[0] if argv else "pid"
    P = int(argv[1]) if len(argv) > 1 else 30
    n = int(argv[2]) if len(argv) > 2 else 20
    loop = kb.bench_loop(kind)
    lo, hi = np.array(list(kb.BOUNDS.get(kind, kb.BOUNDS["pid"]).values())).T
    rng = np.random.default_rng(0)
    s = SimulationSettings(t_final=20.0)
    thetas = [rng.uniform(lo, hi, (P, len(lo))) for _ in range(n)]
    spent = [0.0]

    def timed(kernel: Any, args: tuple[Any, ...]) -> None:  # the kernel, its call timed
        t = time.thread_time()
        kernel(*args)
        spent[0] += time.thread_time() - t

    with kb.kernel_calls(timed):
        simulate(loop, thetas[0], s)  # compile / load the cache
        spent[0] = 0.0
        t = time.thread_time()
        for th in thetas:
            simulate(loop, th, s)
        total = (time.thread_time() - t) / n
        kern = spent[0] / n
    stop = EarlyStop((1.0, 0.0, 0.0, 0.0), np.full(P, -1.0))
    best = np.inf
    for _ in range(5):
        t = time.thread_time()
        for th in thetas:
            simulate(loop, th, s, early_stop=stop)
        best = min(best, (time.thread_time() - t) / n)
    rest = total - kern
    line = f"{kind} P={P}: {1e3 * total:.2f} ms a call, kernel {1e3 * kern:.2f} ms, "
    line += f"setup and outcome {1e3 * rest:.3f} ms ({100 * rest / total:.1f} %); "
    print(line + f"stopped at step 128: {1e3 * best:.3f} ms")


if __name__ == "__main__":
    main(sys.argv[1:])
