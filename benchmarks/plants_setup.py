"""The Python setup of a ``simulate`` call of the ``plants`` bench case beside the ``pid`` case, the kernel
stubbed out (so the setup is measured alone, not as the difference of two ~100 ms calls: that difference,
``benchmarks.plants_profile``'s ``setup`` line, moves by +-10 ms with the machine's load).

    .venv/bin/python -m benchmarks.plants_setup [P [T_FINAL [ROUNDS]]]      # default 1000 20 15

Thread time, best of ROUNDS, for: the shared plant (``pid``); the case's plants, the same objects every call
(robust design re-uses one family every generation); new objects of the same values every call (a family
rebuilt); ten plant objects repeated over the population. Everything but the kernel runs (the outcome's
copies included), after one untimed call that fills the memos.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

import numpy as np

import benchmarks.kernel_bench as kb
from fopidlab.models.plants import DcMotorPlant
from fopidlab.sim.engine import SimulationSettings, simulate


def _best(call: Callable[[], object], rounds: int) -> float:
    best = np.inf
    for _ in range(rounds):
        t = time.thread_time()
        call()
        best = min(best, time.thread_time() - t)
    return best * 1e3


def main(argv: list[str]) -> None:
    P = int(argv[0]) if argv else 1000
    T = float(argv[1]) if len(argv) > 1 else 20.0
    rounds = int(argv[2]) if len(argv) > 2 else 15
    s = SimulationSettings(t_final=T)
    loop = kb.bench_loop("plants")
    lo, hi = np.array(list(kb.BOUNDS["pid"].values())).T
    thetas = np.random.default_rng(0).uniform(lo, hi, (P, len(lo)))
    sk, extra = kb._case("plants", s, P, np.random.default_rng(1))
    plants = extra["plants"]
    with kb.kernel_calls(lambda kernel, args: None):  # the kernel stubbed: the setup alone
        simulate(loop, thetas, sk, plants=plants)
        simulate(loop, thetas, sk)
        pid = _best(lambda: simulate(loop, thetas, sk), rounds)
        same = _best(lambda: simulate(loop, thetas, sk, plants=plants), rounds)
        fresh = iter([[DcMotorPlant(K_A=p.K_A, delay=p.delay) for p in plants] for _ in range(rounds)])
        new = _best(lambda: simulate(loop, thetas, sk, plants=next(fresh)), rounds)
        ten = [plants[i % 10] for i in range(P)]
        repeated = _best(lambda: simulate(loop, thetas, sk, plants=ten), rounds)
    print(f"setup ms (kernel stubbed, best of {rounds}): pid {pid:.2f}, plants: same objects {same:.2f}, "
          f"new objects {new:.2f}, 10 objects repeated {repeated:.2f}")  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
