"""The FOPID call's setup fast paths (docs/performance.md, round 8) against the code they replaced.

The references below are main's code before round 7 (commit b10e40d), copied verbatim: the derivative's
roots for the whole population at once with three Newton steps on every row, the structure groups by a
loop over the rows, phi12 evaluating both branches everywhere, and the gather of complex coefficients.
"""

from __future__ import annotations

import numpy as np
import pytest

from fopidlab.models import controllers as C
from fopidlab.models import discretization as D
from fopidlab.models.controllers import FOPID, ModeSet
from fopidlab.models.discretization import _SERIES_RADIUS, mode_coefficients, phi12
from fopidlab.sim.packing import _pack_rows


def _groups_ref(orders: np.ndarray) -> dict[tuple[int, bool], np.ndarray]:
    groups: dict[tuple[int, bool], list[int]] = {}
    for idx, o in enumerate(orders):
        n, f = C._power_structure(float(o))
        groups.setdefault((n, f != 0.0), []).append(idx)
    return {k: np.array(v) for k, v in groups.items()}


def _population_modes_ref(ctrl: FOPID, th: np.ndarray) -> ModeSet:
    """Main's FOPID.population_modes (b10e40d), verbatim but for the reference's structure groups."""
    kp, ki, kd, lam, mu = (th[:, i] for i in range(5))
    P = th.shape[0]
    ap, N_F = ctrl.approximation, ctrl.N_F
    width = 2 * ap.N + 2
    ip, ic = np.full((P, width), -1.0 + 0j), np.zeros((P, width), complex)
    dp, dc = np.full((P, width), -1.0 + 0j), np.zeros((P, width), complex)
    d_e = kp.copy()
    d_der = np.zeros(P)
    for rows in _groups_ref(lam).values():
        gain, z, p = C.negative_power_zpk(lam[rows], ap.N, ap.band)
        if p.shape[1] == 0:
            d_e[rows] += ki[rows] * gain
            continue
        direct, res = C.residues_batch(ki[rows] * gain, z, p)
        d_e[rows] += direct
        ip[rows, : p.shape[1]], ic[rows, : p.shape[1]] = p, res
    for rows in _groups_ref(mu).values():
        gain, z, p = C.negative_power_zpk(mu[rows], ap.N, ap.band)
        Fk = gain * N_F
        if p.shape[1] == 0:
            d_der[rows] = N_F / (1.0 + Fk)
            continue
        n = p.shape[1]
        dF, rF = C.residues_batch(Fk, z, p)
        Acl = np.zeros((len(rows), n, n))
        Acl[:, np.arange(n), np.arange(n)] = p
        Acl -= (rF.real / (1.0 + dF)[:, None])[:, None, :]
        roots = np.linalg.eigvals(Acl).astype(complex)
        zc, pc = z.astype(complex), p.astype(complex)
        for _ in range(3):
            with np.errstate(all="ignore"):
                Fs = Fk[:, None] * np.prod(roots[:, :, None] - zc[:, None, :], axis=2)
                Fs = Fs / np.prod(roots[:, :, None] - pc[:, None, :], axis=2)
                dlog = np.sum(1.0 / (roots[:, :, None] - zc[:, None, :]), axis=2)
                dlog = dlog - np.sum(1.0 / (roots[:, :, None] - pc[:, None, :]), axis=2)
                step = (1.0 + Fs) / (Fs * dlog)
            ok = np.isfinite(step) & (np.abs(step) < 1e-3 * np.abs(roots))
            roots = np.where(ok, roots - step, roots)
        lead = 1.0 + Fk if z.shape[1] == n else np.ones(len(rows))
        direct, res = C.residues_batch(N_F / lead, pc, roots)
        d_der[rows] = direct
        dp[rows, :n], dc[rows, :n] = roots, C.fold_conjugates(roots, res)
    dc *= kd[:, None]
    d_der *= kd
    on_error = ctrl.derivative_on == "error"
    d_y = np.zeros(P)
    if on_error:
        d_e += d_der
    else:
        d_y += d_der
    drive = np.concatenate([np.ones((P, width), bool), np.full((P, width), on_error)], axis=1)
    return ModeSet(np.concatenate([ip, dp], axis=1), np.concatenate([ic, dc], axis=1), drive, d_e, d_y)


def _population(rng: np.random.Generator, P: int, hi: float) -> np.ndarray:
    """A tuning population with the bounds' values a clipped optimiser produces (0, 1, hi) and repeats."""
    th = np.column_stack([rng.uniform(0, 75, (P, 3)), rng.uniform(0, hi, (P, 2))])
    k = P // 5
    th[:k, 4] = rng.choice([0.0, 1.0, hi], k)
    th[k : 2 * k, 3] = rng.choice([0.0, 1.0, hi], k)
    th[2 * k : 2 * k + 3, 1:3] = 0.0  # ki = kd = 0: inert modes (the pack's ragged masks)
    th[-4:] = th[-8:-4]  # candidates evaluated twice in one call
    return th


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("hi, on", [(1.0, "error"), (2.0, "error"), (2.0, "measurement")])
def test_population_modes_equal_the_batched_reference(hi: float, on: str) -> None:
    """Every array of the ModeSet is main's, bit for bit (orders at the bounds, repeats, ki = kd = 0)."""
    rng = np.random.default_rng(19)
    th = _population(rng, 120, hi)
    ctrl = FOPID(N_F=1000.0, derivative_on=on)
    got = ctrl.population_modes(th)
    ref = _population_modes_ref(ctrl, th)
    for name in ("poles", "c", "drive_e", "d_e", "d_y"):
        assert _same(getattr(got, name), getattr(ref, name)), name
    # a row alone gives the same bits as within the population (what the per-mu dedup relies on)
    for i in (0, 7, 30, 119):
        one = ctrl.population_modes(th[i : i + 1])
        for name in ("poles", "c", "d_e", "d_y"):
            assert _same(getattr(one, name)[0], getattr(got, name)[i])


def test_structure_groups_match_the_row_loop() -> None:
    rng = np.random.default_rng(3)
    orders = np.concatenate([rng.uniform(0, 2, 50), [0.0, 1.0, 2.0, 1.0, 0.0, 0.5, 2.0]])
    rng.shuffle(orders)
    got, ref = C._structure_groups(orders), _groups_ref(orders)
    assert list(got) == list(ref)  # same keys, same order of first appearance
    for k in ref:
        assert _same(got[k], ref[k])


def test_polish_drops_settled_rows_without_changing_them() -> None:
    """Newton on the moving rows only equals three steps on every row (main's loop)."""
    mu = np.random.default_rng(5).uniform(0.05, 0.95, 40)
    gain, z, p = C.negative_power_zpk(mu, 5, (1e-3, 1e3))
    Fk = gain * 1000.0
    n = p.shape[1]
    dF, rF = C.residues_batch(Fk, z, p)
    Acl = np.zeros((len(mu), n, n))
    Acl[:, np.arange(n), np.arange(n)] = p
    Acl -= (rF.real / (1.0 + dF)[:, None])[:, None, :]
    roots0 = np.linalg.eigvals(Acl).astype(complex)
    zc, pc = z.astype(complex), p.astype(complex)
    roots = roots0
    for _ in range(3):
        with np.errstate(all="ignore"):
            Fs = Fk[:, None] * np.prod(roots[:, :, None] - zc[:, None, :], axis=2)
            Fs = Fs / np.prod(roots[:, :, None] - pc[:, None, :], axis=2)
            dlog = np.sum(1.0 / (roots[:, :, None] - zc[:, None, :]), axis=2)
            dlog = dlog - np.sum(1.0 / (roots[:, :, None] - pc[:, None, :]), axis=2)
            step = (1.0 + Fs) / (Fs * dlog)
        ok = np.isfinite(step) & (np.abs(step) < 1e-3 * np.abs(roots))
        roots = np.where(ok, roots - step, roots)
    got = C._polish_roots(roots0, Fk, zc, pc)
    assert _same(got, roots)
    # and the polished roots are roots: |1 + F(s)| tiny against |F| there
    F = (
        Fk[:, None]
        * np.prod(got[:, :, None] - zc[:, None, :], axis=2)
        / np.prod(got[:, :, None] - pc[:, None, :], axis=2)
    )
    assert np.max(np.abs(1.0 + F)) < 1e-8


def _phi12_ref(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    z = np.asarray(z, dtype=complex)
    small = np.abs(z) < _SERIES_RADIUS
    zs = np.where(small, 0.0, z)
    zs_safe = np.where(small, 1.0, zs)
    ez = np.exp(zs)
    phi1 = np.where(small, 1 + z / 2 + z**2 / 6 + z**3 / 24 + z**4 / 120, (ez - 1) / zs_safe)
    phi2 = np.where(small, 0.5 + z / 6 + z**2 / 24 + z**3 / 120 + z**4 / 720, (ez - 1 - zs) / zs_safe**2)
    return phi1, phi2


def test_phi12_branches_where_used_equal_both_everywhere() -> None:
    rng = np.random.default_rng(7)
    n = 3000
    re = rng.normal(size=n) * 10.0 ** rng.uniform(-7, 2, n)
    im = rng.normal(size=n) * 10.0 ** rng.uniform(-7, 2, n) * (rng.uniform(size=n) < 0.4)
    z = np.concatenate([re + 1j * im, [0, 1e-2, -1e-2, 0.0099999, -700.0, 1e-300]]).reshape(-1, 6)
    with np.errstate(all="ignore"):
        for arr in (z, z[:, :2], np.full((4, 3), 1e-4 + 0j), np.full(5, -3.0 + 0j)):
            got, ref = phi12(arr), _phi12_ref(arr)
            assert _same(got[0], ref[0]) and _same(got[1], ref[1])
        for s in (-0.5, 1e-5, -2.0 + 1.0j):
            got, ref = phi12(s), _phi12_ref(s)
            assert np.shape(got[0]) == () and got[0] == ref[0] and got[1] == ref[1]


def test_pack_rows_with_ragged_modes_is_each_candidates_own() -> None:
    """The block-major layout of a population whose candidates select different modes (ki = 0, lam >= 1 with
    one more integral mode): lane j of block b holds candidate b * block + j's real modes, in order, their
    coefficients from :func:`mode_coefficients`; unused slots 0 (an independent per-candidate packing)."""
    rng = np.random.default_rng(11)
    th = _population(rng, 37, 2.0)
    modes: ModeSet = FOPID(N_F=1000.0).population_modes(th)
    hs, block = [1e-3 / 4, 1e-3], 16
    real, cplx = _pack_rows(modes, hs, block)
    tol = 1e-12 * np.maximum(1.0, np.abs(modes.poles))
    is_real = ~((np.abs(modes.poles.imag) > tol) & (modes.c != 0)) & (modes.c != 0)
    width = int(is_real.sum(axis=1).max())
    assert real.shape == (2, 6, 3, width, block)
    for lv, h in enumerate(hs):
        a, g, b_r, b1 = mode_coefficients(modes, h)
        rows = (a, g, b_r, b1, np.where(modes.drive_e & (modes.c != 0), -b1, 0.0))
        for i in range(len(th)):
            cols = np.flatnonzero(is_real[i])
            b, j = divmod(i, block)
            for k, x in enumerate(rows):
                want = np.zeros(width)
                want[: cols.size] = x[i, cols].real
                assert _same(real[lv, k, b, :, j], want)
            assert not real[lv, 5, b, :, j].any()
    assert cplx.shape[4] == int(((np.abs(modes.poles.imag) > tol) & (modes.c != 0)).sum(axis=1).max())


@pytest.mark.parametrize(("lo", "hi"), [(0.01, 0.99), (1.01, 1.99)])
def test_real_residues_equal_the_complex_ones(lo: float, hi: float) -> None:
    """residues_batch on the Oustaloup filters' real zeros and poles (Dakua & Pati eqs. 12-14; its real
    path) against the same call on complex copies (numpy's complex arithmetic), bit for bit: for ki s^-lam
    and for F = N_F s^-mu, orders below 1 and above (an integrator pole at 0)."""
    rng = np.random.default_rng(4)
    orders = rng.uniform(lo, hi, 400)
    gain, z, p = C.negative_power_zpk(orders, 5, (1e-3, 1e3))
    for g in (rng.uniform(0.0, 75.0, 400) * gain, 1000.0 * gain):
        d_real, r_real = C.residues_batch(g, z, p)
        d_cplx, r_cplx = C.residues_batch(g, z.astype(complex), p.astype(complex))
        assert d_real.tobytes() == d_cplx.tobytes()
        assert r_real.real.tobytes() == r_cplx.real.tobytes()
        assert not r_real.imag.any() and not r_cplx.imag.any()


def test_real_newton_steps_equal_the_complex_ones() -> None:
    """The derivative's Newton polish (1 + N_F s^-mu = 0, Dakua & Pati eq. 85 with Oustaloup's F): rows of
    real roots step in real arithmetic (_polish_roots), bit for bit as numpy's complex arithmetic steps
    them (every row through the complex path), for orders below 1, at 1 and above (complex pairs)."""
    rng = np.random.default_rng(6)
    mu = np.concatenate([rng.uniform(0.01, 0.99, 200), rng.uniform(1.01, 1.99, 200)])
    for rows in C._structure_groups(mu).values():
        gain, z, p = C.negative_power_zpk(mu[rows], 5, (1e-3, 1e3))
        Fk = gain * 1000.0
        dF, rF = C.residues_batch(Fk, z, p)
        n = p.shape[1]
        Acl = np.zeros((rows.size, n, n))
        Acl[:, np.arange(n), np.arange(n)] = p
        Acl -= (rF.real / (1.0 + dF)[:, None])[:, None, :]
        roots = np.linalg.eigvals(Acl).astype(complex)
        zc, pc = z.astype(complex), p.astype(complex)
        fast = C._polish_roots(roots, Fk, zc, pc)
        ref = C._newton_steps(roots, Fk, zc, pc, C._COMPLEX_OPS)
        assert fast.tobytes() == ref.tobytes()
        assert (roots.imag == 0).all(axis=1).any()  # (real rows: the real path taken)


@pytest.mark.parametrize("n", [0, 1, 3, 4, 7, 11, 12, 13, 17])
def test_real_sums_and_products_in_numpys_complex_order(n: int) -> None:
    """The real path's sum and product over an axis against numpy's on the same values as complex (its
    pairwise sum of complex values, its in-order product), bit for bit, on values spread over 10 decades
    (where the order of a sum shows)."""
    rng = np.random.default_rng(n)
    x = rng.normal(size=(300, 12, n)) * np.exp(5.0 * rng.normal(size=(300, 12, n)))
    assert C._sum_as_complex(x).tobytes() == np.sum(x + 0j, axis=-1).real.tobytes()
    assert C._prod_in_order(x).tobytes() == np.prod(x + 0j, axis=-1).real.tobytes()
    if n >= 8:  # (the test sees the order: a plain sum differs)
        assert np.sum(x, axis=-1).tobytes() != np.sum(x + 0j, axis=-1).real.tobytes()


@pytest.mark.parametrize("h", [1e-3, 1e-3 / 32, 7e-4, 0.01])
def test_real_mode_coefficients_equal_the_complex_ones(h: float) -> None:
    """mode_coefficients of real poles (a PID's, a FOPID's with mu <= 1; Dakua & Pati eqs. 83, 85) in real
    arithmetic against its complex path, bit for bit on every live mode (c != 0). An inert mode (c = 0:
    padding, or ki = 0) is never packed (_pack_rows keeps the modes with c != 0); its coefficients are 0
    in both, the sign of that 0 as each path's arithmetic leaves it."""
    rng = np.random.default_rng(8)
    th = rng.uniform([0.0, 0.0, 0.0, 0.0, 0.0], [75.0, 75.0, 75.0, 1.0, 1.0], (300, 5))
    th[::4, 3], th[::7, 4], th[::9, 3], th[::5, 1] = 1.0, 1.0, 0.0, 0.0
    pid = C.PID(N_F=1000.0, derivative_on="measurement")
    for ctrl, thetas in ((FOPID(N_F=1000.0), th), (pid, th[:, :3])):
        modes = ctrl.population_modes(thetas)
        live = modes.c != 0
        fast = D._mode_coefficients_real(modes.poles.real, modes.c.real, modes.drive_e, h)
        ref = D._mode_coefficients_complex(modes, h)
        for x, y in zip(fast, ref, strict=True):
            assert x[live].tobytes() == y.real[live].tobytes()
            assert not x[~live].any() and not y[~live].any() and not y.imag.any()
