"""The seeded diagnosis sweep of docs/case-studies.md ("Validation: sensor effects, level-dependent gains,
closed-loop staircases"): the confusion table and the parameter errors, printed as markdown.

    PYTHONPATH=. .venv/bin/python docs/diagnosis_sweep.py            # seeds 10 11, noise 1 % and 3 %
    PYTHONPATH=. .venv/bin/python docs/diagnosis_sweep.py --rows     # and every case's line

The same sweep is the slow test ``tests/test_diagnosis_catalogue.py::test_seeded_sweep_acceptance``.
"""

from __future__ import annotations

import sys
import time

from fopidlab.diagnosis.sweep import acceptance, run_sweep, summary_markdown


def main() -> None:
    t0 = time.perf_counter()
    rows = run_sweep()
    if "--rows" in sys.argv:
        for r in rows:
            c = r.case
            print(f"{c.scenario} {c.hidden} seed {c.seed} noise {c.noise} n {c.n}: {r.verdict} {r.found} "
                  f"{r.parameters} truth {c.truth} right {r.right}")  # fmt: skip
    print(summary_markdown(rows))
    print(acceptance(rows))
    print(f"wall {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
