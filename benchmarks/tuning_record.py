"""A costs-only tuning call with the default record against the two-point one it runs with now.

    .venv/bin/python -m benchmarks.tuning_record [P [CALLS [ROUNDS]]]      # default 300 6 3

For the bench's PID and FOPID loops (20 s at 1 ms): ``CALLS`` populations of ``P`` random candidates in the
paper's bounds, each ``simulate`` call with an early stop at the median ISE of a first full call (about
half the candidates stop), once with the default settings (a 2,001-point output record) and once with
:func:`fopidlab.tuning.problem.costs_only_settings`' (two points), interleaved, best of ``ROUNDS``, CPU time
per call; then whether every accumulator, y_final and status are the same bits (docs/performance.md,
round 11).
"""

from __future__ import annotations

import sys
import time

import numpy as np

import benchmarks.kernel_bench as kb
from fopidlab.sim.engine import EarlyStop, SimulationSettings, simulate
from fopidlab.tuning.costs import get_cost
from fopidlab.tuning.problem import costs_only_settings

FIELDS = ("ise", "iae", "itse", "itae", "y_peak", "t_peak", "y_final", "status", "ie", "isu", "iau", "tvu",
          "sat_time", "u_ss")  # fmt: skip


def main(argv: list[str]) -> None:
    P = int(argv[0]) if argv else 300
    calls = int(argv[1]) if len(argv) > 1 else 6
    rounds = int(argv[2]) if len(argv) > 2 else 3
    full = SimulationSettings()
    two = costs_only_settings(full, get_cost("ISE"))
    for kind in ("pid", "fopid"):
        rng = np.random.default_rng(0)
        lo, hi = np.array(list(kb.BOUNDS[kind].values())).T
        loop = kb.bench_loop(kind)
        thetas = [rng.uniform(lo, hi, (P, len(lo))) for _ in range(calls)]
        stop = EarlyStop((1.0, 0.0, 0.0, 0.0), np.full(P, np.median(simulate(loop, thetas[0], full).ise)))
        best = {"record of 2,001": np.inf, "record of 2": np.inf}
        outs: dict[str, list] = {}
        for _ in range(rounds):
            for name, s in zip(best, (full, two), strict=True):
                t = time.thread_time()
                outs[name] = [simulate(loop, th, s, early_stop=stop) for th in thetas]
                best[name] = min(best[name], (time.thread_time() - t) / calls)
        a, b = outs.values()
        pairs = zip(a, b, strict=True)
        same = all(getattr(x, f).tobytes() == getattr(y, f).tobytes() for x, y in pairs for f in FIELDS)
        print(f"{kind} P {P}: " + ", ".join(f"{n} {t * 1e3:.1f} ms a call" for n, t in best.items())
              + ("; the same bits" if same else "; DIFFERENT"), flush=True)  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
