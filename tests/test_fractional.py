"""fopidlab.models.fractional: Oustaloup approximation of s^alpha (Dakua & Pati 2024, eqs. 11-14, 87-89)."""

import numpy as np
import pytest

from fopidlab.models.fractional import (
    RationalApprox,
    exact_power_response,
    fractional_power,
    oustaloup,
)

BAND = (1e-3, 1e3)  # Dakua & Pati sec. 2.3 (sec. 7 prints "[10^-3, 10^-3]", a misprint: papers/README.md)


def _sig4(x: np.ndarray) -> np.ndarray:
    """Round to 4 significant digits, the precision the paper prints (MATLAB tf display)."""
    return np.array([float(f"{v:.3e}") for v in np.asarray(x, dtype=float)])


def _check_printed(ours: np.ndarray, printed: list[float]) -> None:
    ours = np.asarray(ours, dtype=float)
    printed = np.asarray(printed, dtype=float)
    assert ours.shape == printed.shape
    np.testing.assert_allclose(ours, printed, rtol=5e-4)
    # stronger: our value rounds to exactly the printed digits
    np.testing.assert_allclose(_sig4(ours), printed, rtol=1e-12)


# ----------------------------------------------------------------------------------------------------
# 1. Published coefficients, eqs. 87-89 (descending powers s^11 ... s^0; N = 5, band [1e-3, 1e3]).
# ----------------------------------------------------------------------------------------------------

# fmt: off
# Dakua & Pati eq. 87, s^0.0058 (numerator as printed, except the s^2 term: printed 1.242e05, see below)
EQ87_NUM = [1.041, 773.9, 1.275e05, 5.631e06, 6.962e07, 2.44e08,
            2.431e08, 6.886e07, 5.529e06, 1.243e05, 748.9, 1]
# Dakua & Pati eq. 87 denominator (as printed, except the s^7 term: printed 6.962e07, see below)
EQ87_DEN = [1, 748.9, 1.243e05, 5.529e06, 6.886e07, 2.431e08,
            2.44e08, 6.962e07, 5.631e06, 1.275e05, 773.9, 1.041]
# Dakua & Pati eq. 88, s^0.9998. The extraction prints the numerator's last term as "1398s^{11}": it is 1398 s
# (the s^1 coefficient); the numerator's constant term is not printed at all: only s^11 ... s^1 are checked.
EQ88_NUM_S11_TO_S1 = [998.6, 3.977e05, 3.511e07, 8.304e08, 5.5e09, 1.033e10,
                      5.511e09, 8.363e08, 3.597e07, 4.333e05, 1398]
# Dakua & Pati eq. 88 denominator
EQ88_DEN = [1, 1398, 4.333e05, 3.597e07, 8.363e08, 5.511e09,
            1.033e10, 5.5e09, 8.304e08, 3.511e07, 3.977e05, 998.6]
# Dakua & Pati eq. 89 (unnumbered in the extraction), s^0.0001. Readings of garbled cells: the numerator's
# s^10 term "746.7 e05s^{10}" is 746.7 s^10 (the denominator's mirrored s^1 term is 746.7); "746.2s^{+1}" is
# 746.2 s + 1; the denominator tail "746.7s^{+1}.001" is 746.7 s + 1.001.
EQ89_NUM = [1.001, 746.7, 1.235e05, 5.472e06, 6.79e07, 2.388e08,
            2.388e08, 6.789e07, 5.47e06, 1.234e05, 746.2, 1]
EQ89_DEN = [1, 746.2, 1.234e05, 5.47e06, 6.789e07, 2.388e08,
            2.388e08, 6.79e07, 5.472e06, 1.235e05, 746.7, 1.001]
# fmt: on


def test_eq87_s0p0058_coefficients():
    """oustaloup(0.0058) gives Dakua & Pati eq. 87 to the printed 4 digits, with two misprints corrected."""
    num, den = oustaloup(0.0058, 5, BAND).tf()
    _check_printed(num, EQ87_NUM)
    _check_printed(den, EQ87_DEN)
    # Misprint 1 (papers/README.md): eq. 87 prints the denominator's s^7 coefficient as 6.962e07. Our value is
    # 6.886e07, which is also the numerator's s^4 coefficient, as the mirror symmetry (test below) requires.
    printed_den_s7 = 6.962e07  # as printed in eq. 87
    assert _sig4(den[4:5])[0] == 6.886e07
    assert not np.isclose(den[4], printed_den_s7, rtol=5e-3)
    # Misprint 2: eq. 87 prints the numerator's s^2 coefficient as 1.242e05; the value is 124326.9 -> 1.243e05
    # (not a rounding of 1.2425, so the printed digit is wrong), equal to the denominator's s^9 term.
    printed_num_s2 = 1.242e05  # as printed in eq. 87
    assert _sig4(num[9:10])[0] == 1.243e05
    assert not np.isclose(num[9], printed_num_s2, rtol=5e-4)


def test_eq88_s0p9998_coefficients():
    """oustaloup(0.9998) reproduces Dakua & Pati eq. 88 wherever the extraction prints a coefficient."""
    num, den = oustaloup(0.9998, 5, BAND).tf()
    _check_printed(num[:-1], EQ88_NUM_S11_TO_S1)
    _check_printed(den, EQ88_DEN)


def test_eq89_s0p0001_coefficients():
    """oustaloup(0.0001) gives Dakua & Pati eq. 89 (all 24 coefficients, with the readings above)."""
    num, den = oustaloup(0.0001, 5, BAND).tf()
    _check_printed(num, EQ89_NUM)
    _check_printed(den, EQ89_DEN)


@pytest.mark.parametrize("alpha", [0.0058, 0.9998, 0.0001, -0.37])
def test_mirror_symmetry_when_wb_wh_is_one(alpha):
    """With wb * wh = 1, w'_i = 1 / w_{-i} (eqs. 12-13), so num(s) = s^11 den(1/s): the numerator's
    coefficients are the denominator's reversed, and its constant term is K * prod(w'_i) = wh^a * wh^-a = 1.

    This is what identifies the eq. 87 misprints, and it gives eq. 88's unprinted constant term: 1 (derived,
    not printed in the paper)."""
    num, den = oustaloup(alpha, 5, BAND).tf()
    np.testing.assert_allclose(num, den[::-1], rtol=1e-12)
    assert num[-1] == pytest.approx(1.0, rel=1e-12)
    assert den[-1] == pytest.approx(BAND[1] ** alpha, rel=1e-12)  # = K, eq. 14


def test_structure_and_gain():
    """2N + 1 = 11 zero/pole pairs for N = 5 (FOMCON oustafod convention), real, inside the band; K = wh^a."""
    r = oustaloup(0.5, 5, BAND)
    assert r.zeros.shape == (11,) and r.poles.shape == (11,)
    assert r.gain == pytest.approx(1e3**0.5)  # eq. 14
    for roots in (r.zeros, r.poles):
        assert np.all(roots < 0) and np.all(-roots > BAND[0]) and np.all(-roots < BAND[1])
    # zeros and poles interleave: w'_{-N} < w_{-N} < w'_{-N+1} < ... (alpha > 0)
    both = np.sort(np.concatenate([-r.zeros, -r.poles]))
    np.testing.assert_array_equal(both[0::2], np.sort(-r.zeros))
    assert oustaloup(0.5, 3, BAND).zeros.shape == (7,)
    # eq. 12-13 directly for one index, i = 2, N = 5
    a, N, (wb, wh) = 0.3, 5, BAND
    r = oustaloup(a, N, BAND)
    assert -r.zeros[N + 2] == pytest.approx(
        wb * (wh / wb) ** ((2 + N + 0.5 * (1 - a)) / (2 * N + 1)), rel=1e-14
    )
    assert -r.poles[N + 2] == pytest.approx(
        wb * (wh / wb) ** ((2 + N + 0.5 * (1 + a)) / (2 * N + 1)), rel=1e-14
    )


def test_alpha_zero_is_exactly_one():
    r = oustaloup(0.0)
    assert r.gain == 1.0 and r.zeros.size == 0 and r.poles.size == 0
    np.testing.assert_array_equal(r.freq_response([0.1, 1.0, 10.0]), np.ones(3))


# ----------------------------------------------------------------------------------------------------
# 2. Frequency-domain accuracy against (j w)^alpha.
# ----------------------------------------------------------------------------------------------------


def _errors(alpha: float, lo: float, hi: float, n: int = 4001) -> tuple[float, float]:
    """Max |magnitude error| (dB), max |phase error| (deg) of oustaloup(alpha) vs (j w)^alpha on [lo, hi]."""
    w = np.logspace(np.log10(lo), np.log10(hi), n)
    ratio = oustaloup(alpha, 5, BAND).freq_response(w) / exact_power_response(alpha, w)
    return float(np.max(np.abs(20 * np.log10(np.abs(ratio))))), float(
        np.max(np.abs(np.degrees(np.angle(ratio))))
    )


# Measured (N = 5, band [1e-3, 1e3], 4001 log-spaced points), max |mag err| dB / max |phase err| deg:
#   alpha      two decades in [0.1,10]   one decade in [1e-2,1e2]   full band [1e-3,1e3]
#   +-0.2        0.0040 / 0.10             0.0102 / 1.09               0.540 /  9.01
#   +-0.5        0.0069 / 0.25             0.0238 / 2.75               1.386 / 22.52
#   +-0.9        0.0024 / 0.51             0.0390 / 5.09               2.656 / 40.51
#   +-0.9998     0.0004 / 0.58             0.0432 / 5.71               3.010 / 44.99
#   0.0058       -                         0.0003 / 0.03               0.016 /  0.26
# The errors scale with |alpha| and are identical for +alpha and -alpha (oustaloup(-a) = 1 / oustaloup(a)).
# At the band edges the filter gives half the phase, alpha * 45 deg, and ~3 dB * |alpha| magnitude error.
ALPHAS = [-0.9998, -0.9, -0.5, -0.2, 0.0058, 0.2, 0.5, 0.9, 0.9998]


@pytest.mark.parametrize("alpha", ALPHAS)
def test_accuracy_one_decade_inside_band(alpha):
    """One decade inside the band edges, w in [10 wb, wh/10]: |mag err| <= 0.06 |alpha| dB and |phase err| <=
    6 |alpha| deg (measured up to 0.051 |alpha| dB at alpha = 0.2 and 5.71 |alpha| deg at alpha = 0.9998: one
    decade in, a near-differentiator is still ~6 deg short of 90 deg)."""
    mag_db, phase_deg = _errors(alpha, 10 * BAND[0], BAND[1] / 10)
    assert mag_db <= 0.06 * abs(alpha)
    assert phase_deg <= 6.0 * abs(alpha)


@pytest.mark.parametrize("alpha", ALPHAS)
def test_accuracy_two_decades_inside_band(alpha):
    """Two decades in, w in [100 wb, wh/100]: |mag err| <= 0.025 |alpha| dB and |phase err| <= 0.6 |alpha| deg
    (measured up to 0.020 |alpha| dB and 0.58 |alpha| deg)."""
    mag_db, phase_deg = _errors(alpha, 100 * BAND[0], BAND[1] / 100)
    assert mag_db <= 0.025 * abs(alpha)
    assert phase_deg <= 0.6 * abs(alpha)


@pytest.mark.parametrize("alpha", ALPHAS)
def test_accuracy_full_band(alpha):
    """Over the whole band [wb, wh]: |mag err| <= 3.05 |alpha| dB and |phase err| <= 45.2 |alpha| deg
    (measured up to 3.010 |alpha| dB and 45.07 |alpha| deg, both at the band edges, where the phase is about
    half)."""
    mag_db, phase_deg = _errors(alpha, *BAND)
    assert mag_db <= 3.05 * abs(alpha)
    assert phase_deg <= 45.2 * abs(alpha)


def test_edge_phase_is_half():
    """At w = wb and w = wh the Oustaloup phase is alpha * 45 deg, half the exact alpha * 90 deg (measured
    44.99 deg for alpha = 0.9998); the band's geometric centre, w = 1, is on target."""
    r = oustaloup(0.9998, 5, BAND)
    for w_edge in BAND:
        assert np.degrees(np.angle(r.freq_response(w_edge))) == pytest.approx(0.9998 * 45, abs=0.2)
    assert np.degrees(np.angle(r.freq_response(1.0))) == pytest.approx(0.9998 * 90, abs=0.6)


def test_negative_order_is_exact_inverse():
    """oustaloup(-a) has the poles of oustaloup(a) as zeros and vice versa: their product is exactly 1."""
    p, m = oustaloup(0.37), oustaloup(-0.37)
    np.testing.assert_array_equal(p.zeros, m.poles)
    np.testing.assert_array_equal(p.poles, m.zeros)
    prod = p * m
    assert prod.zeros.size == 0 and prod.poles.size == 0
    assert prod.gain == pytest.approx(1.0, rel=1e-15)


def test_exact_power_response():
    w = np.array([0.5, 1.0, 4.0])
    np.testing.assert_allclose(exact_power_response(0.5, w), np.sqrt(w) * np.exp(1j * np.pi / 4), rtol=1e-15)
    np.testing.assert_allclose(exact_power_response(1.0, w), 1j * w, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(
        exact_power_response(0.3, -w), np.conj(exact_power_response(0.3, w)), rtol=1e-15
    )


# ----------------------------------------------------------------------------------------------------
# 3. fractional_power: exact integer part + Oustaloup fractional part.
# ----------------------------------------------------------------------------------------------------


def test_fractional_power_1p5_and_minus_1p5():
    """s^1.5 = s * oustaloup(0.5), s^-1.5 = (1/s) * oustaloup(-0.5): errors are those of oustaloup(+-0.5),
    <= 0.03 dB and 3 deg one decade inside the band (measured 0.0238 dB, 2.75 deg)."""
    w = np.logspace(-2, 2, 2001)
    for gamma, f in ((1.5, 0.5), (-1.5, -0.5)):
        r = fractional_power(gamma, 5, BAND)
        assert np.count_nonzero(r.zeros == 0.0) == (1 if gamma > 0 else 0)
        assert np.count_nonzero(r.poles == 0.0) == (1 if gamma < 0 else 0)
        ratio = r.freq_response(w) / exact_power_response(gamma, w)
        assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) <= 0.03
        assert np.max(np.abs(np.degrees(np.angle(ratio)))) <= 3.0
        n = round(gamma - f)
        np.testing.assert_allclose(
            r.freq_response(w), (1j * w) ** n * oustaloup(f, 5, BAND).freq_response(w), rtol=1e-13
        )


def test_fractional_power_integer_orders_are_exact():
    """Integer gamma uses no Oustaloup filter: s, 1/s^2 and 1 exactly."""
    w = np.logspace(-4, 4, 101)
    s1 = fractional_power(1.0)
    assert s1.gain == 1.0 and list(s1.zeros) == [0.0] and s1.poles.size == 0
    np.testing.assert_array_equal(s1.freq_response(w), 1j * w)
    s_2 = fractional_power(-2.0)
    assert s_2.gain == 1.0 and s_2.zeros.size == 0 and list(s_2.poles) == [0.0, 0.0]
    np.testing.assert_allclose(s_2.freq_response(w), -1.0 / w**2, rtol=1e-15)
    np.testing.assert_allclose(s_2.freq_response(w), exact_power_response(-2.0, w), rtol=1e-15)
    one = fractional_power(0.0)
    assert one.gain == 1.0 and one.zeros.size == 0 and one.poles.size == 0
    np.testing.assert_array_equal(one.freq_response(w), np.ones_like(w))


def test_fractional_power_truncates_toward_zero():
    """-2.3 = -2 + (-0.3): two exact integrators and an Oustaloup s^-0.3 (not -3 + 0.7)."""
    r = fractional_power(-2.3)
    assert np.count_nonzero(r.poles == 0.0) == 2 and r.poles.size == 13 and r.zeros.size == 11
    np.testing.assert_allclose(r.gain, 1e3**-0.3)
    r = fractional_power(0.7)
    np.testing.assert_array_equal(r.zeros, oustaloup(0.7).zeros)


# ----------------------------------------------------------------------------------------------------
# 4. Realisations: cascade state space, modal form, products and inverses.
# ----------------------------------------------------------------------------------------------------


def _ss_response(A, B, C, D, w):
    n = A.shape[0]
    return np.array([(C @ np.linalg.solve(1j * wk * np.eye(n) - A, B) + D)[0, 0] for wk in w])


PROPER_CASES = [
    oustaloup(0.0058),
    oustaloup(0.5),
    oustaloup(0.9998),
    oustaloup(-0.9998),
    fractional_power(-1.5),
    fractional_power(-2.3),
    fractional_power(-1.0),
    oustaloup(0.5, 3, (1e-2, 1e4)),
    RationalApprox(2.5),
]


@pytest.mark.parametrize("r", PROPER_CASES)
def test_cascade_ss_matches_freq_response(r):
    w = np.logspace(-5, 5, 301)
    A, B, C, D = r.cascade_ss()
    n = len(r.poles)
    assert A.shape == (n, n) and B.shape == (n, 1) and C.shape == (1, n) and D.shape == (1, 1)
    h = r.freq_response(w)
    np.testing.assert_allclose(_ss_response(A, B, C, D, w), h, rtol=1e-9)
    # eig(A) are the poles exactly: A is lower triangular with the poles on its diagonal
    np.testing.assert_array_equal(np.diag(A), r.poles)
    np.testing.assert_array_equal(np.triu(A, 1), 0.0)


def test_cascade_ss_strictly_proper_tail_is_bidiagonal():
    """s^-2.3's integrators (strictly proper sections) sit at the end, coupled only to their neighbour."""
    A, B, C, D = fractional_power(-2.3).cascade_ss()
    assert D[0, 0] == 0.0
    assert A[12, 11] == 1.0 and np.all(A[12, :11] == 0.0)
    np.testing.assert_array_equal(C[0, :12], 0.0)


@pytest.mark.parametrize("r", [c for c in PROPER_CASES if np.unique(c.poles).size == c.poles.size])
def test_modal_matches_freq_response(r):
    w = np.logspace(-5, 5, 301)
    d, res, poles = r.modal()
    h = d + np.sum(res / (1j * w[:, None] - poles), axis=1) if poles.size else np.full(w.shape, d, complex)
    np.testing.assert_allclose(h, r.freq_response(w), rtol=1e-9)


def test_modal_rejects_repeated_poles_and_improper():
    with pytest.raises(ValueError, match="distinct"):
        fractional_power(-2.3).modal()  # double integrator
    with pytest.raises(ValueError, match="proper"):
        fractional_power(1.5).modal()


def test_properness():
    assert oustaloup(0.5).is_proper
    assert fractional_power(-1.5).is_proper
    assert not fractional_power(1.5).is_proper  # 12 zeros, 11 poles
    assert not fractional_power(1.0).is_proper
    with pytest.raises(ValueError, match="proper"):
        fractional_power(1.5).cascade_ss()
    with pytest.raises(ValueError, match="proper"):
        fractional_power(2.0).cascade_ss()


def test_inverse_times_self_is_one():
    w = np.logspace(-4, 4, 101)
    for r in (
        oustaloup(0.5),
        fractional_power(1.5),
        fractional_power(-2.3),
        RationalApprox(3.0, [-1.0], [-2.0, 0.0]),
    ):
        one = r * r.inverse()
        assert one.zeros.size == 0 and one.poles.size == 0  # exact cancellation of identical roots
        np.testing.assert_allclose(one.freq_response(w), 1.0, rtol=1e-15)
        np.testing.assert_allclose(r.inverse().freq_response(w) * r.freq_response(w), 1.0, rtol=1e-12)
    with pytest.raises(ValueError):
        RationalApprox(0.0, [], [-1.0]).inverse()


def test_product_and_tf():
    a, b = RationalApprox(2.0, [-1.0], [-3.0]), RationalApprox(0.5, [], [-1.0, -4.0])
    ab = a * b  # (s+1) cancels
    assert ab.gain == 1.0 and ab.zeros.size == 0 and sorted(ab.poles) == [-4.0, -3.0]
    num, den = a.tf()
    np.testing.assert_array_equal(num, [2.0, 2.0])
    np.testing.assert_array_equal(den, [1.0, 3.0])
    w = np.array([0.3, 7.0])
    np.testing.assert_allclose((a * b).freq_response(w), a.freq_response(w) * b.freq_response(w), rtol=1e-15)


def test_freq_response_shape_and_conjugate_symmetry():
    r = oustaloup(0.4)
    assert r.freq_response(2.0).shape == ()
    assert r.freq_response(np.ones((3, 2))).shape == (3, 2)
    np.testing.assert_allclose(r.freq_response(-2.0), np.conj(r.freq_response(2.0)), rtol=1e-15)


# ----------------------------------------------------------------------------------------------------
# 5. Bad inputs.
# ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("alpha", [1.5, -1.01, float("nan"), float("inf")])
def test_oustaloup_rejects_alpha_out_of_range(alpha):
    with pytest.raises(ValueError, match="alpha"):
        oustaloup(alpha)


@pytest.mark.parametrize("band", [(1e3, 1e-3), (1.0, 1.0), (0.0, 1e3), (-1.0, 1e3), (1e-3, float("inf"))])
def test_rejects_bad_band(band):
    with pytest.raises(ValueError, match="band"):
        oustaloup(0.5, 5, band)
    with pytest.raises(ValueError, match="band"):
        fractional_power(1.5, 5, band)


@pytest.mark.parametrize("N", [0, -2, 2.5, True])
def test_rejects_bad_N(N):
    with pytest.raises(ValueError, match="N"):
        oustaloup(0.5, N)
    with pytest.raises(ValueError, match="N"):
        fractional_power(1.5, N)


def test_rejects_bad_gamma_and_roots():
    with pytest.raises(ValueError):
        fractional_power(float("nan"))
    with pytest.raises(ValueError):
        RationalApprox(1.0, [-1.0 + 1.0j], [-2.0])
    with pytest.raises(ValueError):
        RationalApprox(float("inf"), [], [])


def test_alpha_range_endpoints_are_accepted():
    """alpha = +-1 is allowed (eqs. 12-13 then give a lead/lag filter, ~ s or 1/s inside the band)."""
    w = np.logspace(-1, 1, 51)
    for alpha in (1.0, -1.0):
        ratio = oustaloup(alpha).freq_response(w) / exact_power_response(alpha, w)
        assert np.max(np.abs(np.degrees(np.angle(ratio)))) <= 0.6
