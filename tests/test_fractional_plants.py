"""Fractional-order plants (``fractional_transfer_function``, ``fopdt_alpha``): exact frequency response,
principal-sheet poles and Matignon's test, and the accuracy of the realization the engine steps.

References, each computed independently in this file:

* the formula sum b (jw)^a / sum a (jw)^b with (jw)^g = w^g (cos(g pi/2) + j sin(g pi/2)) written out;
* the step response of 1/(s^alpha + 1) is 1 - E_alpha(-t^alpha) (Podlubny 1999, *Fractional Differential
  Equations*, eq. 1.80 / 4.2), E_alpha by its power series sum z^k / Gamma(alpha k + 1) in mpmath at 60
  digits;
* Podlubny's plant 1/(0.8 s^2.2 + 0.5 s^0.9 + 1) (IEEE TAC 44(1), 1999, eq. 18) by the Grunwald-Letnikov
  scheme with zero initial conditions, Richardson-extrapolated from steps h and h/2 (first-order scheme);
* a closed loop (PI, FOPDT-alpha, dead time) by numerical inverse Laplace (mpmath's Talbot and de Hoog).

Default settings (approximation.tol = 1e-4 on the band) must meet 1e-3 of the step in each; the measured
errors are 1e-5 .. 7e-5 (docs/fractional.md).
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest

from fopidlab.errors import ConfigError
from fopidlab.models.controllers import PID
from fopidlab.models.fotf import FractionalTF, commensurate_base
from fopidlab.models.plants import FopdtAlphaPlant, FractionalTransferFunctionPlant
from fopidlab.sim.engine import Loop, SimulationSettings, simulate, simulate_open_loop

TOL = 1e-3  # the acceptance bound on step-response error, fraction of the step


def _podlubny(**kw) -> FractionalTransferFunctionPlant:
    return FractionalTransferFunctionPlant(num=[1.0], num_orders=[0.0], den=[0.8, 0.5, 1.0],
                                           den_orders=[2.2, 0.9, 0.0], **kw)  # fmt: skip


def _jw(g: float, w: np.ndarray) -> np.ndarray:
    return w**g * (np.cos(g * math.pi / 2) + 1j * np.sin(g * math.pi / 2))


def test_frequency_response_is_the_formula():
    w = np.logspace(-4, 4, 200)
    p = _podlubny(delay=0.3)
    ref = 1.0 / (0.8 * _jw(2.2, w) + 0.5 * _jw(0.9, w) + 1.0) * np.exp(-1j * w * 0.3)
    got = p.freq_response(w)
    assert np.max(np.abs(got - ref) / np.abs(ref)) < 1e-12
    f = FopdtAlphaPlant(K=2.0, T=3.0, alpha=0.6, delay=0.5)
    ref = 2.0 / (3.0 * _jw(0.6, w) + 1.0) * np.exp(-0.5j * w)
    assert np.max(np.abs(f.freq_response(w) - ref) / np.abs(ref)) < 1e-12


def test_validation_refuses_bad_plants():
    with pytest.raises(ConfigError, match="proper"):
        FractionalTransferFunctionPlant(num=[1.0], num_orders=[1.5], den=[1.0, 1.0], den_orders=[1.2, 0.0])
    with pytest.raises(ConfigError, match=">= 0"):
        FractionalTransferFunctionPlant(num=[1.0], num_orders=[0.0], den=[1.0, 1.0], den_orders=[1.2, -0.5])
    with pytest.raises(ConfigError, match="alpha"):
        FopdtAlphaPlant(K=1.0, T=1.0, alpha=2.5)
    with pytest.raises(ConfigError, match="T must be > 0"):
        FopdtAlphaPlant(K=1.0, T=0.0, alpha=0.5)


def test_commensurate_base_and_poles():
    assert commensurate_base([2.2, 0.9, 0.0]) == pytest.approx(0.1, abs=1e-15)
    assert commensurate_base([1.5, 0.5]) == pytest.approx(0.5, abs=1e-15)
    g = _podlubny().fotf()
    poles = g.poles()
    # each is a zero of the denominator on the principal sheet (residual against the formula)
    assert poles.size == 2 and np.all(np.abs(g.den_at(poles)) < 1e-10)
    assert np.all(np.abs(np.angle(poles)) < math.pi)
    m = g.matignon()
    # stable iff the principal poles lie in the left half plane: here -0.108 +- 1.197j
    assert m["stable"] and np.all(poles.real < 0) and m["q"] == pytest.approx(0.1)
    # 1/(s^1.5 - 1): lambda = s^0.5, lambda^3 = 1 has lambda = 1 with arg 0 < q pi / 2: an unstable pole at 1
    u = FractionalTF.from_lists([1.0], [0.0], [1.0, -1.0], [1.5, 0.0])
    assert not u.matignon()["stable"]
    assert np.allclose(u.poles(), [1.0], atol=1e-12)
    r = u.realize()
    assert np.max(np.linalg.eigvals(r.A).real) == pytest.approx(1.0, abs=1e-12)


def _mittag_leffler(alpha: float, z: float) -> float:
    """E_alpha(z) = sum_k z^k / Gamma(alpha k + 1), summed in 60-digit arithmetic (no cancellation)."""
    mpmath.mp.dps = 60
    zz, total, k = mpmath.mpf(z), mpmath.mpf(0), 0
    while True:
        term = zz**k / mpmath.gamma(alpha * k + 1)
        total += term
        k += 1
        if k > 10 and abs(term) < mpmath.mpf(10) ** -25:
            return float(total)


@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.9, 1.2, 1.5, 1.8])
def test_step_matches_mittag_leffler(alpha):
    """ZOH of a step is exact, so the engine's open-loop record is the realization's step response."""
    dt, n = 0.01, 1000
    y = simulate_open_loop([Loop(FopdtAlphaPlant(K=1.0, T=1.0, alpha=alpha))], np.ones(n), dt, "zoh").y[0]
    k = np.arange(20, n, 49)
    ref = np.array([1.0 - _mittag_leffler(alpha, -((i * dt) ** alpha)) for i in k])
    err = float(np.max(np.abs(y[k] - ref)))
    assert err < 1e-4 < TOL, err  # measured 7e-7 .. 7e-5


def _grunwald_letnikov(h: float, t_end: float) -> np.ndarray:
    """0.8 D^2.2 y + 0.5 D^0.9 y + y = 1 (t >= 0), zero initial conditions, implicit GL, step h."""
    n = int(round(t_end / h)) + 1

    def weights(b: float) -> np.ndarray:
        w = np.empty(n)
        w[0] = 1.0
        for j in range(1, n):
            w[j] = w[j - 1] * (1.0 - (b + 1.0) / j)
        return w

    a1, a2 = 0.8 * h**-2.2, 0.5 * h**-0.9
    w1, w2 = weights(2.2), weights(0.9)
    y = np.zeros(n)
    for k in range(1, n):
        hist = y[k - 1 :: -1] if k > 1 else y[:1]
        memory = a1 * np.dot(w1[1 : k + 1], hist[:k]) + a2 * np.dot(w2[1 : k + 1], hist[:k])
        y[k] = (1.0 - memory) / (a1 + a2 + 1.0)
    return y


def test_podlubny_plant_matches_grunwald_letnikov():
    t_end, h = 20.0, 0.004
    coarse, fine = _grunwald_letnikov(h, t_end), _grunwald_letnikov(h / 2, t_end)
    ref = 2.0 * fine[::2] - coarse  # Richardson: the scheme is first order
    assert np.max(np.abs(fine[::2] - coarse)) < 0.02  # the converging step difference itself
    dt = 0.01
    n = int(round(t_end / dt)) + 1
    y = simulate_open_loop([Loop(_podlubny())], np.ones(n), dt, "zoh").y[0]
    k = np.arange(0, n, 50)
    err = float(np.max(np.abs(y[k] - ref[k * 5 // 2])))  # t = k dt = 2.5 k h (k even)
    assert err < 5e-4 < TOL, err


def test_closed_loop_with_dead_time_matches_inverse_laplace():
    K, T, a, L, kp, ki = 1.0, 1.0, 0.7, 0.2, 0.8, 0.5
    mpmath.mp.dps = 20

    def Y(s):
        G = K * mpmath.exp(-L * s) / (T * s**a + 1)
        C = kp + ki / s
        return C * G / (1 + C * G) / s

    loop = Loop(FopdtAlphaPlant(K=K, T=T, alpha=a, delay=L), controller=PID())
    out = simulate(loop, np.array([[kp, ki, 0.0]]), SimulationSettings(dt=0.01, t_final=6.0), full=True)
    for tk in (0.6, 2.0, 5.0):
        i = int(np.argmin(np.abs(out.t_rec - tk)))
        talbot = float(mpmath.invertlaplace(Y, float(out.t_rec[i]), method="talbot"))
        assert abs(out.y_rec[0, i] - talbot) < 1e-4 < TOL  # measured 3e-5 at t = 0.5


def test_realization_meets_its_tolerance_and_keeps_integrators():
    g = FractionalTF.from_lists([1.0], [0.0], [1.0, 1.0], [1.5, 1.0])  # 1/(s (s^0.5 + 1)): one integrator
    r = g.realize(tol=1e-5)
    assert r.integrators == 1 and r.error <= 1e-5
    w = np.logspace(-3, 3, 50)
    assert np.max(np.abs(r.freq_response(w) - g.freq_response(w)) / np.abs(g.freq_response(w))) < 1e-3
    assert np.sum(np.abs(np.linalg.eigvals(r.A)) < 1e-14) == 1  # the exact integrator
    fixed = g.realize(band=(1e-2, 1e2), modes_per_decade=2.0)
    assert fixed.modes_per_decade == 2.0 and fixed.band == (1e-2, 1e2)


def test_gain_delay_lag_variants_stay_fractional():
    """What the diagnosis' gain / dead-time / lag extensions need: exact variants, checked on the formula."""
    p = FopdtAlphaPlant(K=2.0, T=1.5, alpha=0.6, delay=0.2)
    w = np.logspace(-2, 2, 40)
    base = 2.0 / (1.5 * _jw(0.6, w) + 1.0)
    cases = [
        (p.with_gain(3.0), 3.0 * base * np.exp(-0.2j * w)),
        (p.with_delay(0.3), base * np.exp(-0.5j * w)),
        (p.with_lag(0.4), base / (0.4j * w + 1.0) * np.exp(-0.2j * w)),
    ]
    for q, ref in cases:
        assert np.max(np.abs(q.freq_response(w) - ref) / np.abs(ref)) < 1e-12


@pytest.mark.parametrize(
    "plant",
    [
        FopdtAlphaPlant(K=1.0, T=1.0, alpha=0.7, delay=0.01),
        FopdtAlphaPlant(K=2.0, T=0.5, alpha=1.3),
        _podlubny(),
    ],
    ids=["fopdt_alpha_0.7", "fopdt_alpha_1.3", "podlubny"],
)
def test_the_realization_steps_as_a_band(plant):
    """The realization is modal (real poles on A's diagonal, a complex pair a 2 x 2 block) and its exact
    discretization at the kernel's sub-step levels keeps Phi tridiagonal, so the kernel steps it by
    ``_plant_step_band``, ~3n products a state instead of n^2 (docs/performance.md round 21: the bench's
    30-state case 420 -> ~2,700 sims/s). A realization that lost the structure would still be right, and
    6x slower: this is its guard."""
    from fopidlab.sim.kernel_steps import _tridiagonal
    from fopidlab.sim.plan import _plant_arrays

    A, B, C, D = plant.state_space()
    assert A.shape[0] > 3
    Phi = _plant_arrays([plant], [1e-3 / 2**k for k in range(6)], 0.0, 8, {id(plant): (A, B, C, D)})[0]
    assert _tridiagonal(Phi)
    assert np.count_nonzero(Phi[0, :, :, 0] - np.diag(np.diag(Phi[0, :, :, 0]))) == np.count_nonzero(
        A - np.diag(np.diag(A))
    )  # the complex pairs' blocks, no more


def test_the_state_and_its_scratch_lie_apart_modulo_4k():
    """The band step reads the states' rows while it writes the next states': with the next states within a
    row past the states' end modulo 4 KiB (where two arrays allocated one after the other land) it ran at
    2.5x its time, 1,450 against 2,400-3,000 sims/s in the bench's fractional case (docs/performance.md
    round 22). ``_state_pair`` places them [s, 4 KiB) apart for every block size the engine uses (s a row);
    the two are C-contiguous and disjoint."""
    from fopidlab.sim.kernel_ring import _state_pair

    for n, nb in [(30, 250), (30, 256), (30, 200), (3, 8), (1, 1), (7, 129), (64, 64)]:
        xp, xtmp = _state_pair(n, nb)
        assert xp.shape == xtmp.shape == (n, nb)
        assert xp.flags.c_contiguous and xtmp.flags.c_contiguous
        gap = xtmp.ctypes.data - (xp.ctypes.data + xp.nbytes)
        assert gap >= 0 and gap % 64 == 0, (n, nb, gap)
        assert gap % 4096 >= 8 * nb, (n, nb, gap)  # (a row or more past xp's end, modulo 4 KiB)
