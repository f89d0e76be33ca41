"""The band step's cost against where its next-state array lies after its state array (round 22).

    .venv/bin/python -m benchmarks.state_alias [NB ...]      # default 8 16 32 64 100 128 192 200 250 256

The kernel's shared-plant band step (``kernel_steps._plant_step_band``: three rows of ``xp`` read, one row
of ``xtmp`` written, then ``xp <- xtmp`` and the output) on 30 states x NB lanes, with ``xtmp`` placed at
each gap after ``xp``'s end in 128-byte steps (0 .. 4 KiB); best of 3 timings a gap. Prints, per NB, one
character a gap ('#' slower than 1.5x the best gap, '.' otherwise) and the best and worst ns a state-lane.
The kernel places the pair by :func:`fopidlab.sim.kernel_ring._state_pair` (a gap in [s, 4 KiB), s a row).
"""

from __future__ import annotations

import sys
import time

import numba
import numpy as np

from fopidlab.sim.kernel_steps import _plant_step_band


@numba.njit
def _steps(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, K):
    """``K`` of the kernel's band steps of a shared plant (its own helper, called as the kernel calls it)."""
    n, nb = xp.shape
    for _ in range(K):
        _plant_step_band(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, n, nb, 0, False, False)


def scan(nb: int, n: int = 30) -> list[tuple[int, float]]:
    """(gap in bytes, ns a state-lane) for each gap of 128 bytes steps below 4 KiB."""
    rng = np.random.default_rng(0)
    Phi = np.zeros((n, n, 1))
    i = np.arange(n)
    Phi[i, i, 0] = rng.uniform(0.5, 0.99, n)  # a stable band: the diagonal and its two neighbours
    Phi[i[1:], i[:-1], 0] = rng.uniform(-0.01, 0.01, n - 1)
    Phi[i[:-1], i[1:], 0] = rng.uniform(-0.01, 0.01, n - 1)
    G0, G1, Cp = (rng.uniform(-0.3, 0.3, (n, 1)) for _ in range(3))
    Dp = np.zeros(1)
    w0, w1, ynew = rng.uniform(size=nb), rng.uniform(size=nb), np.zeros(nb)
    big = np.zeros(2 * n * nb + 512)
    K = max(2000, 500_000 // nb)
    out = []
    for gap in range(0, 4096, 128):
        xp = big[: n * nb].reshape(n, nb)
        xtmp = big[n * nb + gap // 8 : 2 * n * nb + gap // 8].reshape(n, nb)
        xp[:] = 0.0
        _steps(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, 10)
        best = np.inf
        for _ in range(3):
            t = time.perf_counter()
            _steps(Phi, G0, G1, Cp, Dp, xp, xtmp, w0, w1, ynew, K)
            best = min(best, time.perf_counter() - t)
        out.append((gap, 1e9 * best / (K * n * nb)))
    return out


def main(argv: list[str]) -> None:
    for nb in [int(a) for a in argv] or [8, 16, 32, 64, 100, 128, 192, 200, 250, 256]:
        res = scan(nb)
        best = min(r[1] for r in res)
        marks = "".join("#" if r[1] > 1.5 * best else "." for r in res)
        worst = max(r[1] for r in res)
        print(f"nb {nb:4d} (row {8 * nb:5d} B): {marks}  best {best:.3f} worst {worst:.3f} ns")


if __name__ == "__main__":
    main(sys.argv[1:])
