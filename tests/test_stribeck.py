"""The builtin Stribeck friction operator (issue 18, item 2): its time-domain operator against the formula,
its analytic describing function against the numeric Fourier fallback and against an independent
quadrature, its config keys, and the engine's friction loop with it against an engine-free integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate

from benchmarks.diagnosis_sweep import STAGE_B, STAGE_M, stage_oracle
from fopidlab.config import loop_from_dict
from fopidlab.diagnosis.friction import friction_outputs
from fopidlab.models.nonlinearities import NL_STRIBECK, Relay, Stribeck, nl_step, nonlinearity_from_dict
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.engine import Loop, SimulationSettings, simulate

S = Stribeck(Fc=1.0, Fs=1.8, vs=0.5, b=0.2)


def test_operator_is_the_stribeck_curve():
    """Armstrong-Helouvry, Dupont & Canudas de Wit (1994) eq. 2.5, evaluated here by hand: the level falls
    from Fs at rest to Fc; odd; 0 at u = 0; the kernel's dispatch gives the class's operator."""
    u = np.array([-3.0, -0.5, -1e-9, 0.0, 1e-9, 0.25, 0.5, 3.0])
    want = np.sign(u) * (1.0 + 0.8 * np.exp(-((u / 0.5) ** 2))) + 0.2 * u
    np.testing.assert_allclose(S.apply(u), want, rtol=1e-14, atol=1e-14)
    assert S.apply([0.0])[0] == 0.0 and abs(S.apply([1e-12])[0] - 1.8) < 1e-9
    v, st = nl_step(NL_STRIBECK, S.params(), 0.5, 7.0)
    assert v == pytest.approx(1.0 + 0.8 * math.exp(-1.0) + 0.1) and st == 7.0
    # Fs = Fc, b = 0: the ideal relay of level Fc away from u = 0 (where the relay holds its last output)
    w = np.array([-2.0, -0.1, 0.3, 4.0])
    np.testing.assert_array_equal(Stribeck(Fc=1.5, Fs=1.5, vs=1.0).apply(w), Relay(M=1.5).apply(w))


def test_operator_past_the_dip_underflow_is_the_formula_bit_for_bit():
    """Past (u / vs)^2 = 746 the operator skips exp: e^-746 < 2^-1075, so exp (glibc's, which math.exp and
    the compiled operator call) rounds it to 0 exactly, and the skip changes no bit. Here the compiled
    operator (nl_step, the kernel's dispatch) against the formula with math.exp on both sides of the
    threshold and through exp's subnormal range (r^2 708-745), at Fc = 0 and Fs = 1e300 too (where the
    subnormal dip alone is the level: a threshold inside that range fails here). The skip is what makes a
    friction loop's small blocks fast: glibc's exp takes its underflow path for arguments under -708 (the
    diagnosis' servo replays, docs/performance.md round 19)."""
    for fc, fs, vs, b in ((1.0, 1.8, 0.5, 0.2), (0.0, 1e300, 0.01, 0.0), (0.3, 0.3, 2.0, 0.0)):
        params = Stribeck(Fc=fc, Fs=fs, vs=vs, b=b).params()
        for r in (*np.linspace(26.0, 28.0, 401), 27.31, 27.313, 27.314, 30.0, 1e3, 1e200):
            for u in (r * vs, -r * vs):
                want = math.copysign(1.0, u) * (fc + (fs - fc) * math.exp(-(u / vs) * (u / vs))) + b * u
                got, _ = nl_step(NL_STRIBECK, params, u, 0.0)
                assert got == want or (math.isnan(got) and math.isnan(want)), (fc, fs, vs, u, got, want)
    assert math.exp(-746.0) == 0.0 and math.exp(-745.0) > 0.0  # the threshold's premise, on this libm


def test_analytic_describing_function_matches_numeric_and_quadrature():
    """N(X) = 4 Fc / (pi X) + 4 (Fs - Fc) D(X / vs) / (pi X (X / vs)) + b (D Dawson's integral, derived in
    Stribeck._df) against (a) the numeric first harmonic of the operator (the project's fallback) and (b)
    an independent adaptive quadrature of (4 / (pi X)) int_0^{pi/2} f(X sin t) sin t dt (scipy.quad)."""
    X = np.array([0.02, 0.3, 0.5, 1.0, 2.0, 5.0, 50.0])
    ana = S.describing_function(X)
    num = S.describing_function_numeric(X, n_samples=1 << 14)
    np.testing.assert_allclose(num.real, ana.real, rtol=1e-6)
    assert np.all(np.abs(num.imag) <= 4 * 1.8 / (X * (1 << 14)))  # the rectangle rule's O(1/n) at the jump
    for x, n_a in zip(X, ana, strict=True):
        def f(t: float, x: float = x) -> float:
            w = x * math.sin(t)
            return (1.0 + 0.8 * math.exp(-((w / 0.5) ** 2)) + 0.2 * w) * math.sin(t)

        q = scipy.integrate.quad(f, 0.0, math.pi / 2, epsabs=1e-13, epsrel=1e-12)[0]
        assert n_a.real == pytest.approx(4.0 * q / (math.pi * x), rel=1e-9) and n_a.imag == 0.0
    # the limits: a relay of level Fs for X << vs, the Coulomb relay + b for X >> vs
    assert S.describing_function(1e-4).real == pytest.approx(4 * 1.8 / (math.pi * 1e-4) + 0.2, rel=1e-6)
    big = S.describing_function(1e4).real
    assert big == pytest.approx(4 * 1.0 / (math.pi * 1e4) + 0.2, rel=1e-6)


def test_config_keys_and_errors():
    """The YAML keys Fc, Fs, vs, b (b optional); unknown keys, Fs < Fc and vs <= 0 rejected by name."""
    nl = nonlinearity_from_dict({"type": "stribeck", "Fc": 1, "Fs": 1.8, "vs": 0.5})
    assert nl == Stribeck(Fc=1.0, Fs=1.8, vs=0.5, b=0.0) and nl.to_dict()["b"] == 0.0
    for d, match in [
        ({"type": "stribeck", "Fc": 1, "Fs": 1.8, "vs": 0.5, "bb": 1}, r"nonlinearity\.bb: unknown key"),
        ({"type": "stribeck", "Fc": 1, "Fs": 0.8, "vs": 0.5}, r"nonlinearity\.Fs must be >= Fc"),
        ({"type": "stribeck", "Fc": 1, "Fs": 1.8, "vs": 0.0}, r"nonlinearity\.vs must be > 0"),
        ({"type": "stribeck", "Fc": 1, "vs": 0.5}, r"nonlinearity\.Fs is required"),
    ]:
        with pytest.raises(ValueError, match=match):
            nonlinearity_from_dict(d)
    loop = loop_from_dict(
        {
            "plant": {"type": "transfer_function", "num": [1.0], "den": [1.0, 1.0]},
            "controller": {"type": "pid", "kp": 2.0},
            "nonlinearity": {"type": "stribeck", "Fc": 0.1, "Fs": 0.2, "vs": 0.05},
        }
    )
    out = simulate(loop, settings=SimulationSettings(t_final=2.0, dt=0.01))
    assert int(out.status[0]) == 0 and np.isfinite(out.y_final[0])


def test_engine_friction_loop_with_stribeck_matches_independent_integration():
    """The stage 1 / (2 s + 0.5) with Stribeck friction Fc 1, Fs 1.8, vs 0.4 and a random staircase force:
    the engine's friction loop (the Stribeck operator in the relay's place, 40 sub-steps) within 0.5 % of
    the output's spread of the engine-free Euler integration with the breakaway rule (stage_oracle), while
    the Coulomb curve alone is 10 % off (the Stribeck dip is visible on this record)."""
    rng = np.random.default_rng(5)
    dt, n = 0.1, 300
    u = np.repeat(rng.uniform(-4.0, 4.0, -(-n // 25)), 25)[:n]
    ref = stage_oracle(u, dt, 1.0, fs=1.8, vs=0.4)
    plant = TransferFunctionPlant(num=[1.0], den=[STAGE_M, STAGE_B])
    y = friction_outputs([Loop(plant)] * 2, u, dt, [1.0, 1.0], substeps=40, stribeck=[(0.8, 0.4), (0.0, 1.0)])
    assert np.max(np.abs(y[0] - ref)) <= 0.005 * np.ptp(ref)
    assert np.max(np.abs(y[1] - ref)) >= 0.10 * np.ptp(ref)
    np.testing.assert_allclose(y[1], friction_outputs([Loop(plant)], u, dt, [1.0], substeps=40)[0])
    assert np.mean(ref == 0.0) > 0.05  # the record does stick
