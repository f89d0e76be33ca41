"""fopidlab.models.discretization against independent calculations.

References: scipy.signal.cont2discrete (ZOH and FOH; its FOH realization is the shifted state
xi = x - G1 u, so Bd = Phi G1 + G0 and Dd = D + C G1), scipy.linalg.expm of the augmented matrix (for the
modal paths), the Taylor series of phi1, phi2 summed to 30 terms, and a classical RK4 integration at 1/200 of
the step (for the dead time that is not a multiple of the step).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from fopidlab.models.controllers import FOPID, PID
from fopidlab.models.discretization import (
    continuous_to_discrete_zoh,
    delayed_input_weights,
    discrete_to_continuous_zoh,
    foh_matrices,
    foh_modal,
    gamma_tau,
    modal_basis,
    mode_coefficients,
    phi12,
    zoh_matrices,
    zoh_modes,
    zoh_transfer_function,
)
from fopidlab.models.plants import DcMotorPlant, TransferFunctionPlant

# plants with a biproper part (D != 0), an integrator (eq. 21, Dakua & Pati) and a complex pair
PLANTS = {
    "dc_motor_eq21": DcMotorPlant(),
    "lag_lead": TransferFunctionPlant(num=[0.5, 2.0, 1.0], den=[1.0, 3.0, 2.0]),
    "oscillator": TransferFunctionPlant(num=[4.0], den=[1.0, 0.4, 4.0]),
}


def _series(z: complex, order: int) -> complex:
    """sum_k z^k / (k + order)!: phi1 (order 1) and phi2 (order 2), 30 terms."""
    return sum(z**k / math.factorial(k + order) for k in range(30))


@pytest.mark.parametrize("z", [0.0, 1e-8, -3e-3, 2e-3 + 5e-3j, -0.0099, 0.0101, -0.5 + 2j, 1.3, -2.0 - 0.7j])
def test_phi12_against_the_series(z):
    """Both branches: the closed form above |z| = 1e-2 to 1e-13 relative, the 5-term series below it to its
    truncation error |z|^5 / 720 (phi1) and |z|^5 / 5040 (phi2), 1.4e-13 at most."""
    p1, p2 = phi12(np.array([z]))
    assert abs(p1[0] - _series(z, 1)) <= 1.5e-13 * abs(_series(z, 1))
    assert abs(p2[0] - _series(z, 2)) <= 1e-13 * abs(_series(z, 2))


@pytest.mark.parametrize("name", PLANTS)
@pytest.mark.parametrize("h", [1e-3, 0.05, 0.7])
def test_zoh_and_foh_match_cont2discrete(name, h):
    A, B, C, D = PLANTS[name].state_space()
    Phi, Gam = zoh_matrices(A, B, h)
    Ad, Bd, _, _, _ = scipy.signal.cont2discrete((A, B, C, D), h, method="zoh")
    np.testing.assert_allclose(Phi, Ad, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Gam, Bd, rtol=1e-12, atol=1e-14 * np.abs(Bd).max())
    Phi, G0, G1 = foh_matrices(A, B, h)
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, C, D), h, method="foh")
    np.testing.assert_allclose(Phi, Ad, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Phi @ G1 + G0, Bd, rtol=1e-10, atol=1e-13 * np.abs(Bd).max())
    np.testing.assert_allclose(D + C @ G1, Dd, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("name", PLANTS)
@pytest.mark.parametrize("h", [1e-3, 0.05, 0.7])
def test_modal_paths_match_expm(name, h):
    """Gamma(tau) and the FOH pair through the eigenbasis equal the augmented matrix exponential."""
    A, B, _, _ = PLANTS[name].state_space()
    modal = modal_basis(A, B)
    assert modal is not None
    for tau in (h, 0.35 * h):
        ref = zoh_matrices(A, B, tau)[1][:, 0]
        got = gamma_tau(A, B, tau, modal)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
    Phi, g0, g1 = foh_modal(A, B, h, modal)
    Phi_e, G0, G1 = foh_matrices(A, B, h)
    np.testing.assert_allclose(Phi, Phi_e, rtol=1e-9, atol=1e-12)
    for got, ref in ((g0, G0[:, 0]), (g1, G1[:, 0])):
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


def test_modal_basis_refuses_a_defective_matrix():
    """A double pole (Jordan block) has no well-conditioned eigenbasis: the expm path is used instead."""
    A, B = np.array([[-1.0, 1.0], [0.0, -1.0]]), np.array([[0.0], [1.0]])
    assert modal_basis(A, B) is None
    np.testing.assert_array_equal(gamma_tau(A, B, 0.3), zoh_matrices(A, B, 0.3)[1][:, 0])


def _rotation(p: complex) -> tuple[np.ndarray, np.ndarray]:
    """The real 2x2 form of x' = p x + in (x = xr + j xi, real input)."""
    return np.array([[p.real, -p.imag], [p.imag, p.real]]), np.array([[1.0], [0.0]])


@pytest.mark.parametrize(
    "ctrl",
    [PID(kp=20.0, ki=1.0, kd=10.0), FOPID(kp=3.8581, ki=0.6937, lam=0.0058, kd=75.0, mu=0.9998),
     FOPID(kp=10.0, ki=5.0, kd=20.0, lam=0.5, mu=1.5)],
    ids=["pid", "fopid_eq59", "fopid_complex_modes"],
)  # fmt: skip
def test_mode_coefficients_and_zoh_modes_match_expm(ctrl):
    """Every controller mode (integrator, Oustaloup's slow and fast poles, the mu = 1.5 complex modes):
    mode_coefficients' FOH step and zoh_modes' ZOH step against expm of the mode's real 2x2 form."""
    modes = ctrl.population_modes(ctrl.theta()[None, :])
    h = 1e-3
    a, g, b_r, b1 = mode_coefficients(modes, h)
    am1, b = zoh_modes(modes.poles[0], h)
    for m, (p, c) in enumerate(zip(modes.poles[0], modes.c[0], strict=True)):
        if c == 0:
            continue
        A2, B2 = _rotation(p)
        Phi, G0, G1 = foh_matrices(A2, B2, h)
        e_a = complex(Phi[0, 0], Phi[1, 0])
        e_g0, e_g1 = complex(*G0[:, 0]), complex(*G1[:, 0])
        assert abs(a[0, m] - e_a) <= 1e-13
        assert abs(b1[0, m] - (-c * e_g1)) <= 1e-12 * abs(c * e_g1)
        assert abs(g[0, m] - (-c * (e_a * e_g1 + e_g0))) <= 1e-12 * abs(c) * h
        if modes.drive_e[0, m]:
            assert abs(b_r[0, m] - c * (e_g0 + e_g1)) <= 1e-12 * abs(c) * h
        Phi_z, Gam_z = zoh_matrices(A2, B2, h)
        am1_ref = complex(Phi_z[0, 0] - 1.0, Phi_z[1, 0])  # e^{ph} - 1: cancellation only in the reference
        assert abs(am1[m] - am1_ref) <= 1e-12 * abs(am1_ref) + 1e-16
        assert abs(b[m] - complex(*Gam_z[:, 0])) <= 1e-12 * h
    slow = np.argmin(np.where(modes.c[0] != 0, np.abs(modes.poles[0]), np.inf))
    z = modes.poles[0, slow] * h
    assert abs(am1[slow] - _series(z, 1) * z) <= 1e-14 * abs(z)  # a - 1 keeps the slowest pole's digits


def _rk4_delayed(plant, v: np.ndarray, h: float, fine: int, hold: str) -> np.ndarray:
    """y at the samples of a plant driven by the sampled input v (held, or linear between the samples)
    delayed by plant.delay: classical RK4 at h / fine. The delay is a multiple of h / fine, so the delayed
    input is constant (ZOH: taken at the fine step's midpoint) or linear (FOH) on every fine step."""
    A, B, C, D = plant.state_space()
    B, C, Dd = B[:, 0], C[0], float(D.ravel()[0])
    t_s = np.arange(v.size) * h
    dt = h / fine

    def u(t: float) -> float:
        td = t - plant.delay
        if hold == "zoh":
            return float(v[min(int(math.floor(td / h)), v.size - 1)]) if td >= 0.0 else 0.0
        return float(np.interp(td, t_s, v, left=0.0))

    x = np.zeros(A.shape[0])
    y = np.zeros(v.size)
    for k in range(v.size):
        tk = k * h
        y[k] = C @ x + Dd * u(tk + (0.5 * dt if hold == "zoh" else 0.0))  # the held input's right limit
        for i in range(fine):
            t = tk + i * dt
            if hold == "zoh":
                u0 = um = u1 = u(t + 0.5 * dt)
            else:
                u0, um, u1 = u(t), u(t + 0.5 * dt), u(t + dt)
            k1 = A @ x + B * u0
            k2 = A @ (x + 0.5 * dt * k1) + B * um
            k3 = A @ (x + 0.5 * dt * k2) + B * um
            k4 = A @ (x + dt * k3) + B * u1
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def _recursion(plant, v: np.ndarray, h: float, hold: str) -> np.ndarray:
    A, B, C, D = plant.state_space()
    Phi, G, H, Di = delayed_input_weights(A, B, float(D.ravel()[0]), plant.delay, h, hold, modal_basis(A, B))
    x = np.zeros(A.shape[0])
    y = np.zeros(v.size)
    for k in range(v.size):
        w = np.array([v[j] if 0 <= j < v.size else 0.0 for j in range(k - Di - 1, k - Di + 2)])
        y[k] = C[0] @ x + H @ w
        x = Phi @ x + G.T @ w
    return y


def test_fractional_dead_time_split_is_exact():
    """ZOH, L = 2.35 h on a biproper lag-lead plant: the held input switches 0.35 h into the sample, and the
    split step reproduces a fine-step integration of the delayed held input to integration accuracy."""
    h = 0.1
    plant = TransferFunctionPlant(num=[0.5, 2.0, 1.0], den=[1.0, 3.0, 2.0], delay=2.35 * h)
    v = np.random.default_rng(5).uniform(-1.0, 1.0, 60)
    ref = _rk4_delayed(plant, v, h, 200, "zoh")
    assert np.max(np.abs(_recursion(plant, v, h, "zoh") - ref)) <= 1e-10 * np.max(np.abs(ref))
    A, B, _, _ = plant.state_space()
    _, G, H, Di = delayed_input_weights(A, B, 0.25, plant.delay, h, "zoh")
    assert Di == 2 and list(H) == [0.25, 0.0, 0.0]
    np.testing.assert_allclose(G[0] + G[1], zoh_matrices(A, B, h)[1][:, 0], rtol=1e-12)  # sum: Gamma(h)


def test_foh_dead_time_exact_for_whole_samples_second_order_otherwise():
    """FOH: with L = 2 h the ramp-invariant step is exact; with L = 2.35 h the delayed input's kinks fall
    inside the steps, which the interpolated samples miss: an O(h^2) error (halving h quarters it)."""
    smooth = lambda t: np.sin(3.0 * t) * np.minimum(1.0, t)  # noqa: E731
    errs = {}
    for h, frac in ((0.1, 2.0), (0.1, 2.35), (0.05, 2.35)):
        plant = TransferFunctionPlant(num=[0.5, 2.0, 1.0], den=[1.0, 3.0, 2.0], delay=frac * 0.1)
        v = smooth(np.arange(int(round(6.0 / h))) * h)
        ref = _rk4_delayed(plant, v, h, 200, "foh")
        errs[h, frac] = np.max(np.abs(_recursion(plant, v, h, "foh") - ref)) / np.max(np.abs(ref))
    assert errs[0.1, 2.0] < 1e-10
    assert 1e-4 < errs[0.1, 2.35] < 1e-2
    assert errs[0.1, 2.35] / errs[0.05, 2.35] == pytest.approx(4.0, rel=0.3)


def test_zoh_transfer_function_conversions():
    """1/(s + 1) at ts = 0.5: b = [0, 1 - e^-0.5], a = [1, -e^-0.5] (closed form); the transfer function of
    the ZOH state space equals cont2discrete's; the inverse recovers the continuous model."""
    b, a = continuous_to_discrete_zoh([1.0], [1.0, 1.0], 0.5)
    np.testing.assert_allclose(b, [0.0, 1 - math.exp(-0.5)], rtol=1e-14)
    np.testing.assert_allclose(a, [1.0, -math.exp(-0.5)], rtol=1e-14)
    A, B, C, D = PLANTS["lag_lead"].state_space()
    num, den = zoh_transfer_function(A, B, C, D, 0.2)
    Ad, Bd = scipy.signal.cont2discrete((A, B, C, D), 0.2, method="zoh")[:2]
    ref_num, ref_den = scipy.signal.ss2tf(Ad, Bd, C, D)
    np.testing.assert_allclose(num, np.ravel(ref_num), rtol=1e-12)
    np.testing.assert_allclose(den, ref_den, rtol=1e-12)
    bz, az = continuous_to_discrete_zoh([0.5, 2.0, 1.0], [1.0, 3.0, 2.0], 0.2)
    n2, d2 = discrete_to_continuous_zoh(bz, az, 0.2)
    np.testing.assert_allclose(d2, [1.0, 3.0, 2.0], rtol=1e-9)
    np.testing.assert_allclose(n2, [0.5, 2.0, 1.0], rtol=1e-9)


def test_spectral_log_agrees_with_logm_and_falls_back_on_a_repeated_eigenvalue():
    """_real_log (the eigendecomposition) against scipy.linalg.logm on augmented ZOH matrices of seeded
    continuous plants (real and complex poles, orders 1-4, ts 0.05-2: the round trip exp(log M) = M too),
    and on an integrator's, whose eigenvalue 1 is repeated (logm's result, bit for bit)."""
    import scipy.linalg

    from fopidlab.models.discretization import _real_log

    rng = np.random.default_rng(11)
    for _ in range(60):
        n = int(rng.integers(1, 5))
        A = rng.normal(size=(n, n)) - 2.0 * np.eye(n)
        B = rng.normal(size=(n, 1))
        ts = float(rng.uniform(0.05, 2.0))
        M = np.eye(n + 1)
        E = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * ts)
        M[:n, :] = E[:n, :]
        if np.any((np.abs(np.linalg.eigvals(M).imag) < 1e-12) & (np.linalg.eigvals(M).real <= 0)):
            continue
        L = _real_log(M).real
        ref = scipy.linalg.logm(M).real
        np.testing.assert_allclose(L, ref, rtol=0, atol=1e-11 * max(1.0, np.abs(ref).max()))
        np.testing.assert_allclose(scipy.linalg.expm(L), M, rtol=0, atol=1e-12)
    M = np.array([[1.0, 0.1], [0.0, 1.0]])  # an integrator's ZOH (z = 1) beside the augmented 1
    assert np.array_equal(_real_log(M), scipy.linalg.logm(M))
