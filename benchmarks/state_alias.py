"""The band step's cost against where its next-state array lies after its state array (round 22).

    .venv/bin/python -m benchmarks.state_alias [NB ...]      # default 8 16 32 64 100 128 192 200 250 256

A copy of the kernel's shared-plant band step (``kernel_steps._plant_step_band``: three rows of ``xp`` read,
one row of ``xtmp`` written, then ``xp <- xtmp``) on 30 states x NB lanes, with ``xtmp`` placed at each gap
after ``xp``'s end in 128-byte steps (0 .. 4 KiB); best of 3 timings a gap. Prints, per NB, one character a
gap ('#' slower than 1.5x the best gap, '.' otherwise) and the best and worst ns a state-lane. The kernel
places the pair by :func:`fopidlab.sim.kernel_ring._state_pair` (a gap in [s, 4 KiB), s a row).
"""

from __future__ import annotations

import sys
import time

import numba
import numpy as np


@numba.njit(fastmath=True)
def _steps(pm, pd, pu, g0, g1, xp, xtmp, w0, w1, n, nb, K):
    for _ in range(K):
        for i in range(n):
            a, b, c, e, f = pm[i], pd[i], pu[i], g0[i], g1[i]
            if i == 0:
                for j in range(nb):
                    t = e * w0[j] + f * w1[j]
                    t += b * xp[i, j]
                    t += c * xp[i + 1, j]
                    xtmp[i, j] = t
            elif i + 1 < n:
                for j in range(nb):
                    t = e * w0[j] + f * w1[j]
                    t += a * xp[i - 1, j]
                    t += b * xp[i, j]
                    t += c * xp[i + 1, j]
                    xtmp[i, j] = t
            else:
                for j in range(nb):
                    t = e * w0[j] + f * w1[j]
                    t += a * xp[i - 1, j]
                    t += b * xp[i, j]
                    xtmp[i, j] = t
        for i in range(n):
            for j in range(nb):
                xp[i, j] = xtmp[i, j]


def scan(nb: int, n: int = 30) -> list[tuple[int, float]]:
    """(gap in bytes, ns a state-lane) for each gap of 128 bytes steps below 4 KiB."""
    rng = np.random.default_rng(0)
    pm, pd, pu, g0, g1 = (rng.uniform(-0.3, 0.3, n) for _ in range(5))
    w0, w1 = rng.uniform(size=nb), rng.uniform(size=nb)
    big = np.zeros(2 * n * nb + 512)
    K = max(2000, 500_000 // nb)
    out = []
    for gap in range(0, 4096, 128):
        xp = big[: n * nb].reshape(n, nb)
        xtmp = big[n * nb + gap // 8 : 2 * n * nb + gap // 8].reshape(n, nb)
        xp[:] = 0.0
        _steps(pm, pd, pu, g0, g1, xp, xtmp, w0, w1, n, nb, 10)
        best = np.inf
        for _ in range(3):
            t = time.perf_counter()
            _steps(pm, pd, pu, g0, g1, xp, xtmp, w0, w1, n, nb, K)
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
