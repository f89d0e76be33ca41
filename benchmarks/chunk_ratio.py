"""The kernel's chunked step (fopidlab/sim/kernel_chunk.py) against its plain step, in CPU time.

    .venv/bin/python -m benchmarks.chunk_ratio [P ...]      # default 30 100 300 1000

For each population size P: the bench's FOPID loop (20 s at 1 ms), P random candidates in the paper's
bounds, one ``simulate`` call at a time, the kernel as built and a variant of it compiled beside it with
chunking off (``CHUNK_MIN_MODES`` out of reach: the plain step everywhere), interleaved, best of 3; prints
the call's and the kernel's CPU time of each. The variant is compiled in the process (~30 s, not cached).
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

import benchmarks.kernel_bench as kb
import fopidlab.sim.kernel as K
from fopidlab.models.nonlinearities import rebind_globals
from fopidlab.sim.engine import SimulationSettings, simulate


def main(argv: list[str]) -> None:
    sizes = [int(a) for a in argv] or [30, 100, 300, 1000]
    variants = {"chunked": K._kernel, "plain": rebind_globals(K._kernel, {"CHUNK_MIN_MODES": 10**9})}
    current: list[Any] = [None]
    kernel_s = [0.0]

    def timed(_kernel: Any, args: tuple[Any, ...]) -> None:  # the variant under test, its call timed
        t = time.thread_time()
        current[0](*args)
        kernel_s[0] += time.thread_time() - t

    rng = np.random.default_rng(0)
    lo, hi = np.array(list(kb.BOUNDS["fopid"].values())).T
    loop = kb.bench_loop("fopid")
    with kb.kernel_calls(timed):
        for kernel in variants.values():  # compile / load
            current[0] = kernel
            simulate(loop, rng.uniform(lo, hi, (4, 5)), SimulationSettings(t_final=0.05))
        for P in sizes:
            thetas = rng.uniform(lo, hi, (P, 5))
            best: dict[str, tuple[float, float]] = {}
            for _ in range(3):
                for name, kernel in variants.items():
                    current[0] = kernel
                    kernel_s[0] = 0.0
                    t = time.thread_time()
                    simulate(loop, thetas, SimulationSettings())
                    best[name] = min(best.get(name, (np.inf, np.inf)), (time.thread_time() - t, kernel_s[0]))
            parts = (f"{n} call {c * 1e3:.1f} ms (kernel {k * 1e3:.1f} ms)" for n, (c, k) in best.items())
            print(f"P {P}: " + ", ".join(parts), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
