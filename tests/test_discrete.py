"""Merrikh-Bayat's discrete FOPID as Sousa & Barreto (S&B) use it: eqs. 16-22, 28, 29, Table II.

The reference for the coefficients is an independent expansion: ((1-x)/(1+x))^a = (1-x)^a (1+x)^-a, the
Cauchy product of two binomial series, against the module's recurrence
(k+1) f_{k+1} = -2a f_k + (k-1) f_{k-1}.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SB_T, SB_TABLE2, SB_WC

from fopidlab.config import config_from_dict
from fopidlab.errors import ConfigError
from fopidlab.models.controllers import REGISTRY
from fopidlab.models.discrete import (
    DiscreteFOPID,
    incremental_law,
    round_half_away,
    tustin_alpha,
    tustin_series,
    w_coefficients,
)

# S&B Table II (the J_RT optimum) and the crossover of section VII-A
TABLE2, WC, T = SB_TABLE2, SB_WC, SB_T


def _binom(a: float, k: int) -> float:
    out = 1.0
    for i in range(k):
        out *= (a - i) / (i + 1)
    return out


def _series_by_binomials(a: float, M: int) -> np.ndarray:
    """f_k(a) from (1 - x)^a (1 + x)^-a, independent of the recurrence."""
    p = [_binom(a, i) * (-1) ** i for i in range(M + 1)]
    q = [_binom(-a, j) for j in range(M + 1)]
    return np.array([sum(p[i] * q[k - i] for i in range(k + 1)) for k in range(M + 1)])


@pytest.mark.parametrize("a", [0.0, 0.3, 0.6848, 1.0, 0.02493, -0.4, 1.7])
def test_series_recurrence_equals_binomial_product(a):
    np.testing.assert_allclose(tustin_series(a, 12), _series_by_binomials(a, 12), rtol=1e-12, atol=1e-14)


def test_series_first_terms_closed_form():
    """f_0..f_5 as polynomials in a (derived by hand from eq. 19; they generate eq. 28's brackets)."""
    a = 0.37
    expect = [1, -2 * a, 2 * a**2, -(4 * a**3 + 2 * a) / 3, (2 * a**4 + 4 * a**2) / 3,
              -(4 * a**5 + 20 * a**3 + 6 * a) / 15]  # fmt: skip
    np.testing.assert_allclose(tustin_series(a, 5), expect, rtol=1e-14)


def _eq28_printed(Kp, Ki, Kd, lam, mu):
    """S&B eq. 28 exactly as printed (M = 5), b = 1 - lam."""
    b = 1.0 - lam
    return np.array([
        Kp + Ki + Kd,
        -(Kp + Kd * (2 * mu + 1) + Ki * (2 * b - 1)),
        2 * (Kd * (mu**2 + mu) + Ki * (b**2 - b)),
        -2 * (Kd * (2 / 3 * mu**3 + mu**2 + 1 / 3 * mu) + Ki * (2 / 3 * b**3 - b**2 + 1 / 3 * b)),
        2 * (Kd * (mu**4 / 3 + 2 / 3 * mu**3 + 2 / 3 * mu**2 + mu / 3)
             + Ki * (b**4 / 3 - 2 / 3 * b**3 + 2 / 3 * b**2 - b / 3)),
        -2 * (Kd * (2 / 15 * mu**5 + mu**4 / 3 + 2 / 3 * mu**3 + 2 / 3 * mu**2 + mu / 5)
              + Ki * (2 / 15 * b**5 - b**4 / 3 + 2 / 3 * b**3 + 2 / 3 * b**2 + b / 5)),
        2 * (Kd * (2 / 15 * mu**5 + 2 / 3 * mu**3 + mu / 5) + Ki * (2 / 15 * b**5 + 2 / 3 * b**3 + b / 5)),
    ])  # fmt: skip


def _eq28_corrected(Kp, Ki, Kd, lam, mu):
    """Eq. 28 with the two misprints (shared/papers/README.md) corrected: in w5 the K_i bracket has
    -(2/3)(1-lam)^2, and in w6 the K_i part enters with a minus sign."""
    w = _eq28_printed(Kp, Ki, Kd, lam, mu)
    b = 1.0 - lam
    w[5] = -2 * (Kd * (2 / 15 * mu**5 + mu**4 / 3 + 2 / 3 * mu**3 + 2 / 3 * mu**2 + mu / 5)
                 + Ki * (2 / 15 * b**5 - b**4 / 3 + 2 / 3 * b**3 - 2 / 3 * b**2 + b / 5))  # fmt: skip
    w[6] = 2 * (Kd * (2 / 15 * mu**5 + 2 / 3 * mu**3 + mu / 5) - Ki * (2 / 15 * b**5 + 2 / 3 * b**3 + b / 5))
    return w


def _exact_w(Kp, Ki, Kd, lam, mu, M=5):
    """Eq. 20 multiplied by (1 - z^-1), from the binomial-product series (independent of the module)."""
    fi = np.concatenate([[0.0], _series_by_binomials(1.0 - lam, M), [0.0]])
    fd = np.concatenate([[0.0], _series_by_binomials(mu, M), [0.0]])
    w = Ki * (fi[1:] + fi[:-1]) + Kd * (fd[1:] - fd[:-1])
    w[0] += Kp
    w[1] -= Kp
    return w


def _module_w(Kp, Ki, Kd, lam, mu, M=5):
    """w from the module with alpha = 1 (plain Tustin, T = 2: alpha = 2 / T = 1, so K = k)."""
    return w_coefficients(np.array([[Kp, Ki, Kd, lam, mu]]), 2.0, M, None)[0]


def test_m5_coefficients_equal_exact_expansion_and_show_eq28_misprints():
    """M = 5: the module's w0..w6 equal the exact expansion of eq. 20; eq. 28 as printed agrees in w0..w4
    and differs exactly in the K_i parts of w5 and w6 (S&B eq. 28 misprints)."""
    rng = np.random.default_rng(28)
    for _ in range(20):
        Kp, Ki, Kd = rng.uniform(-2, 2, 3)
        lam, mu = rng.uniform(0, 2, 2)
        ours = _module_w(Kp, Ki, Kd, lam, mu)
        np.testing.assert_allclose(ours, _exact_w(Kp, Ki, Kd, lam, mu), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ours, _eq28_corrected(Kp, Ki, Kd, lam, mu), rtol=1e-12, atol=1e-12)
        printed = _eq28_printed(Kp, Ki, Kd, lam, mu)
        np.testing.assert_allclose(ours[:5], printed[:5], rtol=1e-12, atol=1e-12)
        b = 1.0 - lam
        # where the print is wrong: w5 by (8/3) K_i b^2 (the sign of its (2/3) b^2 term), w6 by twice its
        # K_i part (the sign of that part)
        assert ours[5] - printed[5] == pytest.approx(Ki * 8 / 3 * b**2, rel=1e-9, abs=1e-12)
        ki_part6 = 2 * Ki * (2 / 15 * b**5 + 2 / 3 * b**3 + b / 5)
        assert ours[6] - printed[6] == pytest.approx(-2 * ki_part6, rel=1e-9, abs=1e-12)
    # The K_d parts of w5, w6 are printed right: with K_i = 0 the print is exact.
    np.testing.assert_allclose(_module_w(0.3, 0.0, 1.1, 0.4, 0.7), _eq28_printed(0.3, 0.0, 1.1, 0.4, 0.7))


def test_table2_gains_alpha_and_w():
    """S&B eqs. 17, 21 with Table II and w_c = 0.0022266 rad/s, T = 100 s (values derived here: S&B's
    printed w_0..w_6 after sec. VII-A are missing from the extracted text)."""
    c = DiscreteFOPID(**TABLE2, T=T, wc=WC)
    alpha = WC / math.tan(WC * T / 2)
    assert c.alpha == pytest.approx(alpha, rel=1e-15)
    assert alpha == pytest.approx(0.0199173, rel=1e-5)  # close to the plain Tustin 2/T = 0.02
    g = c.gains()
    assert g["Ki"] == pytest.approx(0.084473 * alpha**-0.97507, rel=1e-14)
    assert g["Kd"] == pytest.approx(0.098577 * alpha**0.6848, rel=1e-14)
    w = c.coefficients(rounded=False)
    np.testing.assert_allclose(w, _exact_w(g["Kp"], g["Ki"], g["Kd"], 0.97507, 0.6848), rtol=1e-12)
    # W(1) = sum w: K_p and K_d terms carry (1 - z^-1) and vanish, the integrator leaves 2 K_i F_{1-lam}(1)
    assert w.sum() == pytest.approx(2 * g["Ki"] * tustin_series(1 - 0.97507, 5).sum(), rel=1e-12)
    c6 = DiscreteFOPID(**TABLE2, T=T, wc=WC, decimals=6)
    np.testing.assert_array_equal(c6.coefficients(), np.round(w, 6))
    assert tustin_alpha(T, None) == 0.02


def test_frequency_response_converges_at_wc_as_memory_grows():
    """The modified Tustin map is exact at w_c (eq. 16), so |C(e^{j w_c T}) / C(j w_c) - 1| -> 0 as M grows;
    elsewhere Tustin's frequency warping remains. Measured: 1.4e-2 (M=5), 5.1e-3 (20), 1.0e-3 (100),
    8.4e-5 (1000)."""
    w = np.array([WC])
    errs = []
    for M in (5, 20, 100, 1000):
        c = DiscreteFOPID(**TABLE2, T=T, wc=WC, M=M)
        errs.append(abs(c.freq_response(w)[0] / c.continuous_freq_response(w)[0] - 1))
    assert all(b < a for a, b in zip(errs, errs[1:], strict=False))
    assert errs[0] == pytest.approx(0.01406, rel=1e-2)
    assert errs[-1] < 1e-4
    # with the plain Tustin map (alpha = 2/T) the error at w_c does not vanish (warping: 0.41 % of w_c)
    far = DiscreteFOPID(**TABLE2, T=T, wc=None, M=1000)
    assert abs(far.freq_response(w)[0] / far.continuous_freq_response(w)[0] - 1) > 10 * errs[-1]


def test_integer_orders_give_tustin_pid():
    """lam = mu = 1: C(z) = Kp + Ki (1+z^-1)/(1-z^-1) + Kd (1-z^-1)/(1+z^-1) truncated: f_k(0) = delta_k0,
    so the integral is Tustin's exactly, and w has M + 2 taps."""
    c = DiscreteFOPID(kp=1.0, ki=0.5, kd=0.0, lam=1.0, mu=1.0, T=2.0, M=3)
    np.testing.assert_allclose(c.coefficients(), [1.5, -0.5, 0, 0, 0], atol=1e-15)  # Kp + Ki, -Kp + Ki


def test_incremental_law_is_the_transfer_function():
    """u[k] = u[k-1] + w^T E[k] (eq. 29) on an impulse gives the impulse response of W(z)/(1 - z^-1)."""
    c = DiscreteFOPID(**TABLE2, T=T, wc=WC)
    w = c.coefficients()
    e = np.zeros(40)
    e[0] = 1.0
    u = incremental_law(e, w)
    np.testing.assert_allclose(u, np.cumsum(np.concatenate([w, np.zeros(40 - w.size)])), rtol=1e-13)
    clamped = incremental_law(np.full(10, 36.1), w, u_min=0.0, u_max=255.0, decimals=6)
    assert clamped.max() == 255.0 and clamped.min() >= 0.0
    assert round_half_away(-0.0000025, 6) == pytest.approx(-0.000003)
    assert round_half_away(0.0000025, 6) == pytest.approx(0.000003)


def test_config_schema_and_registry():
    assert REGISTRY["discrete_fopid"] is DiscreteFOPID
    d = {
        "plant": {"type": "transfer_function", "num": [1], "den": [100, 1]},
        "controller": {"type": "discrete_fopid", **TABLE2, "T": 100, "M": 5, "wc": WC, "u_min": 0,
                       "u_max": 255, "adc_step": 0.1, "decimals": 6},
    }  # fmt: skip
    c = config_from_dict(d).loop.controller
    assert isinstance(c, DiscreteFOPID) and c.sampled and c.u_max == 255.0 and c.decimals == 6
    for field, value, where in [
        ("T", 0, "controller.T"),
        ("M", -1, "controller.M"),
        ("lam", 2.5, "controller.lam"),
        ("wc", 1.0, "controller.wc"),  # above pi / T
        ("adc_step", -0.1, "controller.adc_step"),
        ("decimals", 1.5, "controller.decimals"),
    ]:
        bad = {**d, "controller": {**d["controller"], field: value}}
        with pytest.raises(ConfigError, match=where.replace(".", r"\.")):
            config_from_dict(bad)
    bad = {**d, "controller": {**d["controller"], "u_min": 300}}
    with pytest.raises(ConfigError, match=r"controller\.u_min"):
        config_from_dict(bad)
    missing = {**d, "controller": {k: v for k, v in d["controller"].items() if k != "T"}}
    with pytest.raises(ConfigError, match=r"controller\.T"):
        config_from_dict(missing)
