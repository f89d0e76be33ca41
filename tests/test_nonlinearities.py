"""Tests for fopidlab.models.nonlinearities: operators, analytic and numeric describing functions.

References used below:
* [DP24]  Dakua & Pati (2024), Int. J. Automotive Sci. Tech. 8(4), sec. 2.5, eqs. 17-19 (backlash DF).
* [GVV68] Gelb & Vander Velde, Multiple-Input Describing Functions and Nonlinear System Design (1968):
          f(r) = (2/pi)(asin r + r sqrt(1 - r^2)) for saturation / dead zone / backlash; DF is linear in
          the nonlinearity (superposition of static parts); quantizer as a sum of dead-zone relays.
* [A75]   Atherton, Nonlinear Control Engineering (1975): relay with hysteresis and ideal relay DF.
* [SL91]  Slotine & Li, Applied Nonlinear Control (1991), ch. 5: relay/saturation/dead-zone DFs; the
          relay-with-hysteresis DF has phase -asin(h/X).
* python-control 0.10 (control.friction_backlash_nonlinearity, saturation_nonlinearity,
  relay_hysteresis_nonlinearity) as an independent implementation.

Measured analytic-vs-numeric errors (n_samples = 4096, one warm-up period):
* continuous operators (backlash, saturation, dead zone): max |N - N_num| ~ 1.1e-7 * k
  (backlash k=2.5: 2.8e-7) over X in [0.2, 100] x threshold -> tolerance 1e-6 * k;
* discontinuous operators (relay, quantizer): O(1/n) quadrature error of the switching instants,
  max |N - N_num| / S(X) ~ 7.7e-4 (= pi/n) where S(X) = 4 max|v| / (pi X) bounds |N| -> tolerance 1e-3 * S.
"""

# python-control (and the matplotlib.pyplot it imports, ~2 s) is imported in the tests that use it, not
# here: every pytest-xdist worker imports every test module at collection
import math

import numba
import numpy as np
import pytest

from fopidlab.models.nonlinearities import (
    N_PARAMS,
    NL_BACKLASH,
    NL_DEAD_ZONE,
    NL_QUANTIZER,
    NL_RELAY,
    NL_SATURATION,
    REGISTRY,
    Backlash,
    DeadZone,
    Nonlinearity,
    Quantizer,
    Relay,
    Saturation,
    Stribeck,
    nl_step,
    nonlinearity_from_dict,
)


def f_gvv(r):
    """[GVV68] f(r) = (2/pi)(asin r + r sqrt(1-r^2)), saturating at 1 for r >= 1."""
    r = np.minimum(np.asarray(r, dtype=float), 1.0)
    return (2 / np.pi) * (np.arcsin(r) + r * np.sqrt(1 - r * r))


def amplitude_grid(threshold):
    """Amplitudes below, near (both sides) and well above a threshold."""
    t = threshold
    return t * np.concatenate(
        [np.linspace(0.2, 0.999, 17), np.linspace(1.001, 1.1, 23), np.geomspace(1.1, 100.0, 60)]
    )


# --------------------------------------------------------------------------------------------------------
# 1. analytic vs numeric DF
# --------------------------------------------------------------------------------------------------------
CONTINUOUS = [
    (Backlash(H=0.05, k=1.0), 0.05),
    (Backlash(H=0.3, k=2.5), 0.3),
    (Backlash(H=0.0, k=1.7), 0.1),
    (Saturation(limit=0.5), 0.5),
    (Saturation(lower=-2.0, upper=2.0), 2.0),
    (DeadZone(width=0.2, k=1.5), 0.2),
    (DeadZone(width=0.0, k=0.8), 0.1),
]
DISCONTINUOUS = [
    (Relay(M=1.0, hysteresis=0.1), 0.1),
    (Relay(M=0.5, hysteresis=0.3), 0.3),
    (Relay(M=2.0, hysteresis=0.0), 0.05),
    (Quantizer(step=0.1), 0.05),
    (Quantizer(step=1.0), 0.5),
]


@pytest.mark.parametrize("nl,thr", CONTINUOUS, ids=lambda v: repr(v) if isinstance(v, Nonlinearity) else "")
def test_analytic_vs_numeric_continuous(nl, thr):
    X = amplitude_grid(thr)
    err = np.abs(nl.describing_function(X) - nl.describing_function_numeric(X, n_samples=4096))
    k = getattr(nl, "k", 1.0)
    assert err.max() < 1e-6 * k, (err.max(), X[err.argmax()])


def peak_output(nl, X):
    if isinstance(nl, Relay):
        return np.where(X > nl.hysteresis, nl.M, 0.0)
    return nl.step * np.floor(X / nl.step + 0.5)


@pytest.mark.parametrize(
    "nl,thr", DISCONTINUOUS, ids=lambda v: repr(v) if isinstance(v, Nonlinearity) else ""
)
def test_analytic_vs_numeric_discontinuous(nl, thr):
    X = amplitude_grid(thr)
    err = np.abs(nl.describing_function(X) - nl.describing_function_numeric(X, n_samples=4096))
    scale = 4 * peak_output(nl, X) / (np.pi * X)
    assert np.all(err <= 1e-3 * scale + 1e-12), np.max(err / np.maximum(scale, 1e-300))
    # error is first order in 1/n: quadrupling n shrinks it
    err16 = np.abs(nl.describing_function(X) - nl.describing_function_numeric(X, n_samples=16384))
    assert err16.max() < 0.5 * err.max()


def test_numeric_df_zero_below_thresholds():
    X = np.array([0.01, 0.04, 0.0999, 0.1])
    assert np.all(Relay(M=1, hysteresis=0.1).describing_function_numeric(X) == 0)  # X <= h: never switches
    assert np.all(Relay(M=1, hysteresis=0.1).describing_function(X) == 0)
    assert np.all(DeadZone(width=0.1).describing_function_numeric(X) == 0)
    assert np.all(Backlash(H=0.1).describing_function_numeric(X) == 0)
    assert np.all(Quantizer(step=0.25).describing_function_numeric(X) == 0)  # X < q/2


# --------------------------------------------------------------------------------------------------------
# 2. backlash: [DP24] eqs. 17-19
# --------------------------------------------------------------------------------------------------------
def test_backlash_eq17_to_19():
    H, k = 0.05, 1.0  # the paper's parameters
    nl = Backlash(H=H, k=k)
    X = np.geomspace(H * 1.0001, 100 * H, 200)
    N = nl.describing_function(X)
    b = np.arcsin(1 - 2 * H / X)
    re = np.pi / 2 + b + 0.5 * np.sin(2 * b)
    mag = (k / np.pi) * np.sqrt(re**2 + np.cos(b) ** 4)  # eq. 18
    phase = -np.arctan(np.cos(b) ** 2 / re)  # eq. 19
    np.testing.assert_allclose(np.abs(N), mag, rtol=1e-12)
    np.testing.assert_allclose(np.angle(N), phase, rtol=1e-12, atol=1e-15)
    assert np.all(N.imag <= 0)  # lagging (memory) nonlinearity
    # slope scales linearly
    np.testing.assert_allclose(Backlash(H=H, k=3.0).describing_function(X), 3.0 * N, rtol=1e-14)


def test_backlash_at_and_below_H():
    nl = Backlash(H=0.05, k=2.0)
    assert nl.describing_function(0.05) == 0  # X = H: beta = -pi/2, both terms vanish (continuous)
    assert abs(nl.describing_function(0.05 * (1 + 1e-12))) < 1e-5
    np.testing.assert_array_equal(nl.describing_function(np.array([1e-6, 0.01, 0.0499])), 0)
    # no play: N = k
    np.testing.assert_allclose(Backlash(H=0.0, k=2.0).describing_function(np.array([0.1, 5.0])), 2.0)
    # large amplitude: N -> k
    assert abs(nl.describing_function(1e6) - 2.0) < 1e-6


@pytest.mark.parametrize("c", [0.01, 0.5, 3.0, 1e3])
def test_backlash_depends_on_H_over_X_only(c):
    X = np.geomspace(0.01, 10, 50)
    N1 = Backlash(H=0.05, k=1.3).describing_function(X)
    N2 = Backlash(H=0.05 * c, k=1.3).describing_function(c * X)
    np.testing.assert_allclose(N2, N1, rtol=1e-10, atol=1e-14)


# --------------------------------------------------------------------------------------------------------
# other textbook identities
# --------------------------------------------------------------------------------------------------------
def test_saturation_df_gvv():
    a = 0.5
    X = np.array([0.1, 0.5, 0.7, 1.0, 5.0])
    N = Saturation(limit=a).describing_function(X)
    assert N.dtype == np.complex128 and np.all(N.imag == 0)
    np.testing.assert_allclose(N.real, [1, 1, f_gvv(a / 0.7), f_gvv(0.5), f_gvv(0.1)], rtol=1e-14)


def test_dead_zone_is_identity_minus_saturation():
    # [GVV68] the DF is linear in the nonlinearity: dead_zone(d) = u - sat(d)  =>  N_dz = 1 - N_sat
    X = np.geomspace(0.01, 10, 80)
    np.testing.assert_allclose(
        DeadZone(width=0.3).describing_function(X),
        1 - Saturation(limit=0.3).describing_function(X),
        atol=1e-14,
    )
    np.testing.assert_allclose(
        DeadZone(width=0.3, k=2.0).describing_function(X), 2.0 * DeadZone(width=0.3).describing_function(X)
    )


def test_relay_df_atherton():
    M, h = 1.5, 0.2
    X = np.array([0.2001, 0.3, 1.0, 10.0])
    N = Relay(M=M, hysteresis=h).describing_function(X)
    np.testing.assert_allclose(np.abs(N), 4 * M / (np.pi * X), rtol=1e-13)  # [A75] |N| = 4M/(pi X)
    np.testing.assert_allclose(np.angle(N), -np.arcsin(h / X), rtol=1e-12)  # [SL91] phase -asin(h/X)
    # ideal relay (h = 0): 4M/(pi X), real
    np.testing.assert_allclose(Relay(M=M).describing_function(X), 4 * M / (np.pi * X), rtol=1e-14)
    # X <= h: defined as 0 (no switching)
    assert Relay(M=M, hysteresis=h).describing_function(h) == 0


def test_quantizer_df_relay_sum():
    q = 0.2
    nl = Quantizer(step=q)
    # between the first two thresholds (q/2, 3q/2) it is a dead-zone relay with level q, dead zone q/2
    X = np.linspace(0.1001, 0.2999, 20)
    np.testing.assert_allclose(
        nl.describing_function(X), (4 * q / (np.pi * X)) * np.sqrt(1 - (q / (2 * X)) ** 2), rtol=1e-13
    )
    assert nl.describing_function(0.05) == 0 and nl.describing_function(0.1) == 0
    # continuous across a threshold (the new term starts at sqrt(0))
    assert abs(nl.describing_function(0.3 - 1e-12) - nl.describing_function(0.3 + 1e-12)) < 1e-5
    # fine quantization -> unit gain
    assert abs(nl.describing_function(1e3) - 1) < 1e-6


# --------------------------------------------------------------------------------------------------------
# 3. python-control cross-checks
# Mapping: friction_backlash_nonlinearity(b): b = TOTAL width = 2 H (k = 1);
#          saturation_nonlinearity(ub[, lb]): ub = limit (or upper), lb = lower;
#          relay_hysteresis_nonlinearity(b, c): b = M, c = hysteresis h. Their relay starts on the lower
#          branch (-b) and returns NaN for A < c and -4jb/(pi c) at A == c; ours starts at 0 ("not
#          switched") and defines N = 0 for X <= h (the relay never switches for a strict threshold).
# --------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("H", [0.05, 0.5])
def test_backlash_vs_python_control(H):
    import control
    pc = control.friction_backlash_nonlinearity(2 * H)
    X = np.concatenate([[H * 0.5, H], np.geomspace(H * 1.001, 100 * H, 40)])
    ours = Backlash(H=H).describing_function(X)
    theirs = np.array([complex(pc.describing_function(x)) for x in X])
    np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(
        Backlash(H=H, k=2.0).describing_function(X), 2.0 * theirs, rtol=1e-12, atol=1e-14
    )
    # time domain: their 'center' is our play position z (same initial state 0)
    rng = np.random.default_rng(0)
    u = np.cumsum(rng.normal(scale=H, size=500))
    theirs_t = np.array([pc(x) for x in u], dtype=float)
    np.testing.assert_allclose(Backlash(H=H).apply(u), theirs_t, rtol=0, atol=1e-12)


def test_saturation_vs_python_control():
    import control
    pc = control.saturation_nonlinearity(0.7)
    X = np.concatenate([[0.1, 0.7], np.geomspace(0.71, 50, 30)])
    theirs = np.array([complex(pc.describing_function(x)) for x in X])
    np.testing.assert_allclose(Saturation(limit=0.7).describing_function(X), theirs, rtol=1e-12)
    u = np.linspace(-2, 2, 101)
    np.testing.assert_array_equal(Saturation(limit=0.7).apply(u), pc(u))


def test_asymmetric_saturation_numeric_first_harmonic():
    import control
    lo, hi = -0.3, 0.8
    nl = Saturation(lower=lo, upper=hi)
    assert not nl.is_symmetric and not nl.is_odd_static
    with pytest.raises(NotImplementedError, match="describing_function_numeric"):
        nl.describing_function(1.0)
    with pytest.warns(UserWarning, match="asymmetric"):
        pc = control.saturation_nonlinearity(hi, lo)
    # python-control's formula is only valid for A > max(|lb|, ub); there it equals [GVV68]
    # (f(ub/X) + f(-lb/X)) / 2, the first (sine) harmonic with the bias dropped.
    X = np.geomspace(0.81, 20, 30)
    num = nl.describing_function_numeric(X)
    theirs = np.array([complex(pc.describing_function(x)) for x in X])
    np.testing.assert_allclose(num, theirs, atol=1e-6)
    np.testing.assert_allclose(num, 0.5 * (f_gvv(hi / X) + f_gvv(-lo / X)), atol=1e-6)
    # between the bounds only one side clips
    X2 = np.array([0.4, 0.6])
    np.testing.assert_allclose(nl.describing_function_numeric(X2), 0.5 * (1 + f_gvv(-lo / X2)), atol=1e-6)


def test_relay_vs_python_control():
    import control
    M, h = 1.2, 0.25
    pc = control.relay_hysteresis_nonlinearity(M, h)
    X = np.geomspace(h * 1.0001, 50 * h, 40)
    theirs = np.array([complex(pc.describing_function(x)) for x in X])
    np.testing.assert_allclose(Relay(M=M, hysteresis=h).describing_function(X), theirs, rtol=1e-12)
    # convention differences below / at the threshold
    assert (
        math.isnan(pc.describing_function(0.5 * h))
        and Relay(M=M, hysteresis=h).describing_function(0.5 * h) == 0
    )
    assert pc.describing_function(h) == pytest.approx(-4j * M / (np.pi * h))
    assert Relay(M=M, hysteresis=h).describing_function(h) == 0
    # time domain: identical once the input has left [-h, h]; before that theirs is -M, ours 0
    rng = np.random.default_rng(1)
    u = np.concatenate([[0.1, -0.2, 0.0], rng.normal(scale=0.5, size=400)])
    theirs_t = np.array([pc(x) for x in u], dtype=float)
    ours_t = Relay(M=M, hysteresis=h).apply(u)
    first = int(np.argmax(np.abs(u) > h))
    assert first >= 3
    np.testing.assert_array_equal(ours_t[:first], 0.0)
    np.testing.assert_array_equal(theirs_t[:first], -M)
    np.testing.assert_array_equal(ours_t[first:], theirs_t[first:])


def test_numeric_df_vs_python_control_numeric():
    # python-control's own numeric DF of its backlash (try_method=False) vs ours
    import control
    H = 0.1
    X = np.array([0.15, 0.3, 1.0])
    theirs = np.array(
        [
            control.describing_function(
                control.friction_backlash_nonlinearity(2 * H), x, num_points=4096, try_method=False
            ).item()
            for x in X
        ]
    )
    np.testing.assert_allclose(Backlash(H=H).describing_function_numeric(X), theirs, atol=1e-6)


# --------------------------------------------------------------------------------------------------------
# 4. operators
# --------------------------------------------------------------------------------------------------------
def test_backlash_operator():
    nl = Backlash(H=0.5, k=2.0)
    # rise from 0: holds until u exceeds H, then follows k (u - H)
    u = np.array([0.0, 0.3, 0.5, 1.0, 2.0, 1.8, 1.5, 1.0, 0.0, -1.0, -0.5])
    z = np.array([0.0, 0.0, 0.0, 0.5, 1.5, 1.5, 1.5, 1.5, 0.5, -0.5, -0.5])
    np.testing.assert_allclose(nl.apply(u), 2.0 * z)
    # memory: same input value, different history -> different output
    v1 = nl.apply(np.array([2.0, 1.0]))[-1]  # came down from above: z = 2 - H = 1.5 held
    v2 = nl.apply(np.array([-2.0, 1.0]))[-1]  # came up from below: z = 1 - H = 0.5
    assert v1 == pytest.approx(2.0 * 1.5) and v2 == pytest.approx(2.0 * 0.5)
    # explicit state and return_state
    out, s = nl.apply(np.array([0.2]), state=1.0, return_state=True)
    assert out[0] == pytest.approx(2.0 * 0.7) and s == pytest.approx(0.7)
    # continuing from the returned state equals one long run
    long = nl.apply(u)
    a, s = nl.apply(u[:5], return_state=True)
    np.testing.assert_array_equal(np.concatenate([a, nl.apply(u[5:], state=s)]), long)


def test_saturation_operator():
    u = np.linspace(-3, 3, 61)
    np.testing.assert_array_equal(Saturation(lower=-1.0, upper=2.0).apply(u), np.clip(u, -1, 2))
    np.testing.assert_array_equal(Saturation(limit=0.5).apply(u), np.clip(u, -0.5, 0.5))


def test_dead_zone_operator():
    u = np.array([-2.0, -0.5, -0.3, 0.0, 0.29, 0.5, 2.0])
    np.testing.assert_allclose(
        DeadZone(width=0.3, k=2.0).apply(u), [-3.4, -0.4, 0, 0, 0, 0.4, 3.4], atol=1e-15
    )


def test_relay_operator():
    nl = Relay(M=2.0, hysteresis=0.5)
    u = np.array([0.0, 0.4, 0.6, 0.0, -0.4, -0.5, -0.6, 0.0, 0.5, 0.51])
    np.testing.assert_array_equal(nl.apply(u), [0, 0, 2, 2, 2, 2, -2, -2, -2, 2])
    # first crossing downwards -> -M
    assert nl.apply(np.array([0.0, -1.0, 0.0]))[-1] == -2.0
    # memory: same input 0, different history
    assert nl.apply(np.array([1.0, 0.0]))[-1] != nl.apply(np.array([-1.0, 0.0]))[-1]
    # ideal relay
    np.testing.assert_array_equal(Relay(M=1.0).apply(np.array([0.0, 1e-9, 0.0, -1e-9])), [0, 1, 1, -1])
    assert nl.initial_state() == 0.0


def test_quantizer_operator():
    q = 0.25
    nl = Quantizer(step=q)
    u = np.linspace(-1, 1, 2001)
    v = nl.apply(u)
    np.testing.assert_allclose(v, q * np.floor(u / q + 0.5))
    assert np.all(np.abs(v - u) <= q / 2 + 1e-15)
    np.testing.assert_allclose(np.unique(v), q * np.arange(-4, 5))
    # staircase: thresholds at (i - 1/2) q; exact half steps round up (towards +inf)
    np.testing.assert_array_equal(
        nl.apply(np.array([0.12, 0.125, 0.13, -0.125, -0.13, 0.375, -0.375])),
        [0, 0.25, 0.25, 0, -0.25, 0.5, -0.25],
    )


def test_apply_shapes_and_dtypes():
    nl = Saturation(limit=1.0)
    assert nl.apply([0.5, 2.0]).tolist() == [0.5, 1.0]
    assert nl.apply(np.zeros((2, 3))).shape == (2, 3)
    assert nl.apply(np.array([], dtype=float)).shape == (0,)
    assert nl(np.array([3])).dtype == np.float64


def test_nl_step_in_foreign_kernel():
    # the scalar step must inline into another numba kernel (e.g. a population closed loop)
    @numba.njit
    def kernel(codes, prms, u):
        n = codes.shape[0]
        out = np.empty((n, u.shape[0]))
        for p in range(n):
            s = 0.0
            for t in range(u.shape[0]):
                v, s = nl_step(codes[p], prms[p], u[t], s)
                out[p, t] = v
        return out

    nls = [
        Backlash(H=0.1, k=2),
        Saturation(limit=0.4),
        DeadZone(width=0.2),
        Relay(M=1, hysteresis=0.1),
        Quantizer(step=0.3),
    ]
    codes = np.array([n.code for n in nls])
    assert codes.tolist() == [NL_BACKLASH, NL_SATURATION, NL_DEAD_ZONE, NL_RELAY, NL_QUANTIZER]
    prms = np.stack([n.params() for n in nls])
    assert prms.shape == (5, N_PARAMS) and prms.dtype == np.float64
    u = np.sin(np.linspace(0, 20, 300))
    out = kernel(codes, prms, u)
    for i, n in enumerate(nls):
        np.testing.assert_array_equal(out[i], n.apply(u))
    # unknown code / NL_NONE passes through
    assert nl_step(0, np.zeros(N_PARAMS), 1.25, 3.0) == (1.25, 3.0)


# --------------------------------------------------------------------------------------------------------
# DF API details
# --------------------------------------------------------------------------------------------------------
def test_df_shapes_and_domain():
    nl = Backlash(H=0.1)
    assert isinstance(nl.describing_function(0.5), complex)
    assert isinstance(nl.describing_function_numeric(0.5), complex)
    assert nl.describing_function(np.ones((2, 3))).shape == (2, 3)
    assert nl.describing_function_numeric(np.ones((2, 3))).shape == (2, 3)
    for bad in (0.0, -1.0, np.nan, np.inf, [0.5, 0.0]):
        with pytest.raises(ValueError, match="X"):
            nl.describing_function(bad)
        with pytest.raises(ValueError, match="X"):
            nl.describing_function_numeric(bad)
    with pytest.raises(ValueError, match="n_samples"):
        nl.describing_function_numeric(1.0, n_samples=2)


def test_static_flags():
    assert not Backlash(H=0.1).is_static and not Relay(M=1).is_static
    assert Saturation(limit=1).is_odd_static and DeadZone(width=0.1).is_odd_static
    assert Quantizer(step=0.1).is_odd_static and not Backlash(H=0.1).is_odd_static


# --------------------------------------------------------------------------------------------------------
# 5. validation and dict round trip
# --------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "ctor,field",
    [
        (lambda: Backlash(H=-0.1), r"nonlinearity\.H must be >= 0, got -0\.1"),
        (lambda: Backlash(H=0.1, k=0), r"nonlinearity\.k must be > 0"),
        (lambda: Backlash(H="a"), r"nonlinearity\.H must be a real number"),
        (lambda: Backlash(H=True), r"nonlinearity\.H must be a real number"),
        (lambda: Backlash(H=float("nan")), r"nonlinearity\.H must be finite"),
        (lambda: Saturation(limit=0), r"nonlinearity\.limit must be > 0"),
        (lambda: Saturation(lower=1.0, upper=1.0), r"nonlinearity\.upper must be > lower"),
        (lambda: Saturation(lower=-1.0), r"nonlinearity\.upper is required"),
        (lambda: Saturation(upper=1.0), r"nonlinearity\.lower is required"),
        (lambda: Saturation(limit=1.0, upper=1.0), r"nonlinearity\.limit cannot be combined"),
        (lambda: DeadZone(width=-1), r"nonlinearity\.width must be >= 0"),
        (lambda: DeadZone(width=1, k=-2), r"nonlinearity\.k must be > 0"),
        (lambda: Relay(M=0), r"nonlinearity\.M must be > 0"),
        (lambda: Relay(M=1, hysteresis=-0.1), r"nonlinearity\.hysteresis must be >= 0"),
        (lambda: Quantizer(step=0), r"nonlinearity\.step must be > 0"),
    ],
)
def test_validation_names_field(ctor, field):
    with pytest.raises(ValueError, match=field):
        ctor()


def test_from_dict_and_round_trip():
    nl = nonlinearity_from_dict({"type": "backlash", "H": 0.05, "k": 1})
    assert nl == Backlash(H=0.05, k=1.0) and isinstance(nl.k, float)
    assert nonlinearity_from_dict({"type": "backlash", "H": 0.05}).k == 1.0
    cases = [
        Backlash(H=0.05, k=2.0),
        Saturation(limit=0.5),
        Saturation(lower=-1.0, upper=0.5),
        DeadZone(width=0.1, k=3.0),
        Relay(M=2.0, hysteresis=0.1),
        Quantizer(step=0.01),
        Stribeck(Fc=1.0, Fs=1.5, vs=0.2, b=0.1),
    ]
    for c in cases:
        d = c.to_dict()
        assert d["type"] in REGISTRY and REGISTRY[d["type"]] is type(c)
        back = nonlinearity_from_dict(d)
        assert back == c and back.to_dict() == d
        np.testing.assert_array_equal(back.params(), c.params())
    assert Saturation(limit=1.0) == Saturation(lower=-1.0, upper=1.0)
    assert set(REGISTRY) == {"backlash", "saturation", "dead_zone", "relay", "quantizer", "stribeck"}


@pytest.mark.parametrize(
    "d,match",
    [
        ({"type": "gear", "H": 1}, r"nonlinearity\.type must be one of"),
        ({"H": 1}, r"nonlinearity\.type is required"),
        ({"type": 3}, r"nonlinearity\.type must be one of"),
        ({"type": "backlash", "H": 0.1, "width": 2}, r"nonlinearity\.width: unknown key"),
        ({"type": "backlash", "k": 1}, r"nonlinearity\.H is required"),
        ({"type": "backlash", "H": "0.1"}, r"nonlinearity\.H must be a real number"),
        ({"type": "relay", "M": [1]}, r"nonlinearity\.M must be a real number"),
        ({"type": "quantizer"}, r"nonlinearity\.step is required"),
        ({"type": "saturation"}, r"nonlinearity\.lower is required"),
        ({"type": "saturation", "limit": -1}, r"nonlinearity\.limit must be > 0"),
        ({"type": "dead_zone", "width": 0.1, "slope": 1}, r"nonlinearity\.slope: unknown key"),
    ],
)
def test_from_dict_rejects(d, match):
    with pytest.raises(ValueError, match=match):
        nonlinearity_from_dict(d)
    with pytest.raises(ValueError, match="mapping"):
        nonlinearity_from_dict([("type", "relay")])
