"""Where the ``plants`` bench case spends its time beside the ``pid`` case: the kernel alone, CPU time.

    .venv/bin/python -m benchmarks.plants_profile [P [T_FINAL [ROUNDS]]]      # default 1000 20 5

The two cases' kernel arguments are captured from one :func:`simulate` call each (the plants case's after
the engine's dead-time order), then the kernel is timed on variants of the plants case's arguments with
one per-candidate part made shared: C, D and the initial state (``shared C``: the plant pass of the shared
plant), the dead time (``shared L``: the shared delayed read), both. The variants' results are not the
plants case's (other plants); only their time is. Interleaved, best of ROUNDS, thread time: on a machine
shared with other work only the ratios within one run mean anything. The Python setup of a call is the
difference between ``simulate``'s time and the kernel's (printed as ``setup``).
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

import benchmarks.kernel_bench as kb
from fopidlab.sim.engine import SimulationSettings, simulate

#: the kernel's arguments by name (:func:`fopidlab.sim.kernel._kernel`), those the variants replace
_NAMES = ("Cp", "Dp", "xp0", "Lp")
_INDEX = {"Cp": 11, "Dp": 12, "xp0": 13, "Lp": 14}
#: the kernel's outputs (zeroed before each timed call)
_OUTPUTS = (26, 27, 28, 29, 30, 31)


def _capture(kind: str, P: int, T: float) -> tuple[Any, tuple, float]:
    """The kernel and its arguments of a ``simulate`` call of the bench case ``kind``, and the call's
    thread time (setup included; best of 3)."""
    seen: dict[str, Any] = {}

    def capturing(kernel: Any, args: tuple[Any, ...]) -> None:
        seen["kernel"], seen["args"] = kernel, args
        kernel(*args)

    rng = np.random.default_rng(0)
    lo, hi = np.array(list(kb.BOUNDS["pid"].values())).T
    thetas = rng.uniform(lo, hi, (P, len(lo)))
    s = SimulationSettings(t_final=T)
    loop = kb.bench_loop(kind)
    sk, extra = kb._case(kind, s, P, np.random.default_rng(1))
    with kb.kernel_calls(capturing):
        simulate(loop, thetas, sk, **extra)
        call_s = np.inf
        for _ in range(3):
            t = time.thread_time()
            simulate(loop, thetas, sk, **extra)
            call_s = min(call_s, time.thread_time() - t)
    return seen["kernel"], seen["args"], call_s


def _timed(kernel: Any, args: tuple) -> float:
    a = list(args)
    for i in _OUTPUTS:
        a[i] = np.zeros_like(a[i])
    a[19], a[20] = a[19].copy(), a[20].copy()  # (the chain's parameters and state: written by the kernel)
    t = time.thread_time()
    kernel(*a)
    return time.thread_time() - t


def main(argv: list[str]) -> None:
    P = int(argv[0]) if argv else 1000
    T = float(argv[1]) if len(argv) > 1 else 20.0
    rounds = int(argv[2]) if len(argv) > 2 else 5
    kernel, pid, pid_call = _capture("pid", P, T)
    _, plants, plants_call = _capture("plants", P, T)

    def variant(**kw: np.ndarray) -> tuple:
        a = list(plants)
        for name, value in kw.items():
            a[_INDEX[name]] = value
        return tuple(a)

    shared_c = {
        "Cp": np.ascontiguousarray(plants[11][:, :1]),
        "Dp": plants[12][:1].copy(),
        "xp0": np.ascontiguousarray(plants[13][:, :1]),
    }
    shared_l = {"Lp": pid[14].copy()}
    cases = {
        "pid": pid,
        "plants": plants,
        "plants, shared C": variant(**shared_c),
        "plants, shared L": variant(**shared_l),
        "plants, both shared": variant(**shared_c, **shared_l),
    }
    best = dict.fromkeys(cases, np.inf)
    for _ in range(rounds):
        for name, args in cases.items():
            best[name] = min(best[name], _timed(kernel, args))
    for name, s in best.items():
        print(f"{name:20s} kernel {s * 1e3:7.1f} ms  {best['pid'] / s:.3f}x the pid kernel")
    setup = {k: (c - best[k]) * 1e3 for k, c in (("pid", pid_call), ("plants", plants_call))}
    pid_s, plants_s = setup["pid"], setup["plants"]
    print(f"setup ms (a call, best of 3, less the kernel): pid {pid_s:.1f}, plants {plants_s:.1f}")


if __name__ == "__main__":
    main(sys.argv[1:])
