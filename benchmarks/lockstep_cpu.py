"""The diagnosis' lockstep, measured: CPU and context switches of a few seeded diagnoses with the fits in
lockstep (their simulations merged, :mod:`fopidlab.diagnosis.lockstep`) or one after the other.

    python -m benchmarks.lockstep_cpu [--sequential] [--gc-freeze] [--repeats 1]

Prints one line per diagnosis (its CPU seconds, cause and parameters) and the totals: the process' CPU and
its voluntary context switches (``getrusage``). docs/performance.md, round 15: one OS thread per task made
~300,000 switches in four servo diagnoses and cost more than the merging saved; as greenlets, none.
``--gc-freeze``: what was imported before the diagnoses out of the cyclic garbage collector's reach
(``gc.freeze``, as tests/conftest.py does for the test suite).
"""

from __future__ import annotations

import argparse
import gc
import resource
import time

from benchmarks.diagnosis_sweep import mechanism_open
from fopidlab.diagnosis import diagnose

#: (hidden effect, seed, noise, samples): two of the issue-18 open-loop mechanisms and the friction stage
CASES = (
    ("rate_limit", 1, 0.01, 600),
    ("sensor_hysteresis", 2, 0.01, 600),
    ("friction", 4, 0.01, 600),
    ("stribeck", 5, 0.01, 600),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequential", action="store_true", help="the fits one after the other, nothing merged")
    ap.add_argument("--gc-freeze", action="store_true", help="gc.freeze() what is imported before the runs")
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args()
    if args.gc_freeze:
        gc.collect()
        gc.freeze()
    if args.sequential:
        import sys

        def one_after_the_other(tasks, sim=None):  # type: ignore[no-untyped-def]
            return [t() for t in tasks]

        for name, mod in list(sys.modules.items()):
            if name.startswith("fopidlab.diagnosis") and hasattr(mod, "in_lockstep"):
                mod.in_lockstep = one_after_the_other  # type: ignore[attr-defined]
    total = 0.0
    for _ in range(args.repeats):
        for hidden, seed, noise, n in CASES:
            case = mechanism_open(hidden, seed, noise, n)
            t0 = time.process_time()
            d = diagnose(case.nominal, case.data, case.settings)
            cpu = time.process_time() - t0
            total += cpu
            params = {k: round(v, 5) for k, v in d.parameters.items()}
            print(f"{hidden:10s} seed {seed}: {cpu:6.2f} CPU s  cause {d.cause}  {params}", flush=True)
    ru = resource.getrusage(resource.RUSAGE_SELF)
    mode = "sequential" if args.sequential else "lockstep"
    print(f"{mode}: {total:.2f} CPU s in the diagnoses, {ru.ru_nvcsw} voluntary context switches")


if __name__ == "__main__":
    main()
