"""The FOPID derivative group's roots by its secular equation against ``np.linalg.eigvals`` (issue 19, the
FOPID setup budget; docs/performance.md round 19). A measurement, not the library's method.

    .venv/bin/python -m benchmarks.secular_roots [P [SEED]]      # default 1000 0

For ``P`` orders mu uniform in (0, 1) (N 5, band 1e-3 .. 1e3, N_F 1000: the bench's FOPID), the roots of
1 + F(s), F = N_F s^-mu realized by Oustaloup, are found twice: as :func:`fopidlab.models.controllers.
_derivative_group` finds them (eigenvalues of F's closed-loop matrix, then its three-step Newton polish), and
from the secular equation (1 + d_F) + sum_i r_i / (s - p_i) = 0 by a safeguarded Newton iteration in the
brackets its poles give (every r_i > 0 and 1 + d_F > 0 there: one root between each two poles, one left of
the leftmost), then the same polish. Prints the preconditions, both times and how far the polished roots
agree: the bits of a row decide whether a study's tables could stay byte-identical.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from fopidlab.models import controllers as C

N, BAND, N_F = 5, (1e-3, 1e3), 1000.0


def secular_roots(c: np.ndarray, poles: np.ndarray, res: np.ndarray, iters: int = 80) -> np.ndarray:
    """Roots (G, n) of c + sum_i res_i / (s - poles_i) for real poles, res > 0 and c > 0 (see the module
    docstring): Newton's step where it stays inside the root's bracket, else the bracket's midpoint."""
    order = np.argsort(poles, axis=1)
    ps = np.take_along_axis(poles, order, 1)
    rs = np.take_along_axis(res, order, 1)
    hi = ps.copy()
    lo = np.empty_like(ps)
    lo[:, 1:] = ps[:, :-1]
    lo[:, 0] = ps[:, 0] - 2.0 * rs.sum(1) / c - 1.0  # g(lo_0) > 0: the sum there is at least -c / 2
    x = 0.5 * (lo + hi)
    for _ in range(iters):
        d = x[:, :, None] - ps[:, None, :]
        q = rs[:, None, :] / d
        g = c[:, None] + q.sum(2)
        dg = -(q / d).sum(2)
        right = g > 0  # g falls from +inf to -inf across each bracket
        lo = np.where(right, x, lo)
        hi = np.where(right, hi, x)
        with np.errstate(all="ignore"):
            xn = x - g / dg
        xn = np.where((xn > lo) & (xn < hi), xn, 0.5 * (lo + hi))
        if np.array_equal(xn, x):
            break
        x = xn
    return x


def main(argv: list[str]) -> None:
    P = int(argv[0]) if argv else 1000
    mu = np.random.default_rng(int(argv[1]) if len(argv) > 1 else 0).uniform(0.0, 1.0, P)
    gain, z, p = C.negative_power_zpk(mu, N, BAND)
    Fk = gain * N_F
    n = p.shape[1]
    dF, rF = C.residues_batch(Fk, z, p)
    r = rF.real
    Acl = np.zeros((P, n, n))
    Acl[:, np.arange(n), np.arange(n)] = p
    Acl -= (r / (1.0 + dF)[:, None])[:, None, :]
    t0 = time.perf_counter()
    eig = np.linalg.eigvals(Acl).astype(complex)  # (the matrix and call of _derivative_group, timed alone)
    t1 = time.perf_counter()
    zc, pc = z.astype(complex), p.astype(complex)
    C._polish_roots(eig, Fk, zc, pc)
    t2 = time.perf_counter()
    polished = C._derivative_group(mu, N, BAND, N_F)[0]  # the library's roots: the bits to keep
    sec = secular_roots(1.0 + dF, p, r)
    t3 = time.perf_counter()
    polished_sec = C._polish_roots(sec.astype(complex), Fk, zc, pc)
    print(f"P {P}: residues all > 0: {bool((r > 0).all())}, 1 + d_F > 0: {bool((1 + dF > 0).all())}, "
          f"eigvals' roots all real: {bool((eig.imag == 0).all())}")  # fmt: skip
    print(f"eigvals {1e3 * (t1 - t0):.1f} ms, the polish {1e3 * (t2 - t1):.1f} ms, "
          f"the secular iteration (numpy) {1e3 * (t3 - t2):.1f} ms")  # fmt: skip
    a, b = np.sort(polished.real, 1), np.sort(polished_sec.real, 1)
    e, s = np.sort(eig.real, 1), np.sort(sec, 1)
    print(f"before the polish: max relative difference {np.max(np.abs(e - s) / np.abs(e)):.2e}")
    rows, roots = 100 * np.mean((a == b).all(1)), 100 * np.mean(a == b)
    print(f"after it: max relative difference {np.max(np.abs(a - b) / np.abs(a)):.2e}, rows bit-identical "
          f"{rows:.1f} %, roots bit-identical {roots:.1f} %")  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
