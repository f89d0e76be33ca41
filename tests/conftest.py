"""Shared test fixtures and reference values: the repository's paths and the Sousa & Barreto loop, each value
with its source, so that no test file keeps its own copy."""

from __future__ import annotations

import gc
from pathlib import Path

import numpy as np
import pytest

#: the repository root, its shipped configs, and the real recordings beside the checkout (../shared/realdata,
#: read-only; absent on a machine without it, where the tests that need it skip)
REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"
REALDATA = REPO.parent / "shared" / "realdata"

#: Sousa & Barreto Table II: the PSO-tuned discrete FOPID (K_p, K_i, K_d, lambda, mu)
SB_TABLE2 = dict(kp=0.0063584, ki=0.084473, kd=0.098577, lam=0.97507, mu=0.6848)
SB_TABLE2_THETA = np.array(list(SB_TABLE2.values()))
#: S&B sec. VII-A: the gain crossover used as the Tustin pre-warping frequency (rad/s); sec. VI: T_c = 100 s
SB_WC = 0.0022266
SB_T = 100.0
#: S&B eq. 31 (its denominator's misprint read as s^2 + 0.0005834 s + 1.282e-8, see shared/papers/README.md)
SB_EQ31 = dict(num=[0.0044, 6.99e-5, 3.30e-9], den=[1.0, 0.0005834, 1.282e-8])


def pytest_collection_finish(session: pytest.Session) -> None:
    """Everything imported and collected so far (numba, scipy, matplotlib, the ~1,450 collected items) out
    of the cyclic garbage collector's reach: each of its full collections walked that whole static heap
    again, ~10-20 % of a diagnosis' CPU in a fresh process (``python -m benchmarks.lockstep_cpu --gc-freeze``;
    gc.freeze is CPython's tool for this). The tests' own objects are collected as before."""
    gc.collect()  # (what is garbage now is freed, not frozen)
    gc.freeze()
    # and a young generation of 100,000 container allocations instead of 700: the diagnosis and the numpy
    # code under test allocate (and free, by reference counting) millions of small containers, and every
    # 700 of them started a collection that finds almost nothing. Four pinned pairs on test_diagnosis_noise
    # + test_diagnosis_catalogue: 3-8 % less CPU (docs/performance.md, round 17)
    gc.set_threshold(*GC_THRESHOLDS)


#: the collector's thresholds in the test workers (:func:`pytest_collection_finish`; CPython's: 700, 10, 10)
GC_THRESHOLDS = (100_000, 100, 100)


@pytest.fixture
def repo() -> Path:
    """The repository root."""
    return REPO


@pytest.fixture
def realdata() -> Path:
    """The real recordings (skips the test where they are not beside the checkout)."""
    if not REALDATA.is_dir():
        pytest.skip(f"no real recordings at {REALDATA}")
    return REALDATA
