"""fopidlab.memory: the engine's freed blocks kept for its next calls (docs/performance.md, round 13: a FOPID
tuning study's calls faulted in ~1,100 fresh pages each, 5 % of its CPU time as system time)."""

from __future__ import annotations

import os
import platform
import resource
import subprocess
import sys

import numpy as np
import pytest

import fopidlab.sim  # noqa: F401 (importing the engine sets the allocator's thresholds)
from fopidlab.memory import keep_freed_memory

GLIBC = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"
OWN_SETTINGS = any(k.startswith("MALLOC_") for k in os.environ) or "GLIBC_TUNABLES" in os.environ


def _churn_faults(rounds: int = 10) -> int:
    """Page faults of ``rounds`` allocations of four 5 MiB blocks freed together: glibc's default thresholds
    return them to the system each time (~2,000 faults a round)."""

    def churn() -> None:
        blocks = [np.ones((5 << 20) // 8) for _ in range(4)]
        del blocks

    churn()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(rounds):
        churn()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


@pytest.mark.skipif(not GLIBC or OWN_SETTINGS, reason="glibc's malloc, thresholds not set by the environment")
def test_freed_blocks_are_reused_without_page_faults() -> None:
    assert keep_freed_memory()
    assert _churn_faults() < 200  # (glibc's defaults: ~20,000 here)


@pytest.mark.skipif(not GLIBC, reason="glibc's malloc")
def test_the_opt_out_leaves_glibc_alone() -> None:
    """FOPIDLAB_KEEP_FREED_MEMORY=0: glibc's defaults, and the churn above faults again (a new process)."""
    code = (
        "import fopidlab.sim, tests.test_memory as t; from fopidlab.memory import keep_freed_memory; "
        "print(keep_freed_memory(), t._churn_faults())"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env["FOPIDLAB_KEEP_FREED_MEMORY"] = "0"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    kept, faults = out.stdout.split()
    assert kept == "False" and int(faults) > 5_000
