"""Tests of fopidlab.tuning.costs with fake simulation outcomes."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from fopidlab.tuning.costs import (
    COSTS,
    JITSE,
    JITSE_PENALTY,
    JRT,
    PENALTY,
    ZLG,
    Cost,
    SimOutcome,
    get_cost,
    jrt_value,
    outcome_specs,
    zlg_value,
)


@dataclass
class FakeOutcome:
    t_rec: np.ndarray
    y_rec: np.ndarray
    reference: float = 1.0
    ise: np.ndarray = field(default=None)
    iae: np.ndarray = field(default=None)
    itse: np.ndarray = field(default=None)
    itae: np.ndarray = field(default=None)
    y_peak: np.ndarray = field(default=None)
    t_peak: np.ndarray = field(default=None)
    status: np.ndarray = field(default=None)

    def __post_init__(self):
        self.y_rec = np.atleast_2d(np.asarray(self.y_rec, dtype=float))
        P = self.y_rec.shape[0]
        for name in ("ise", "iae", "itse", "itae"):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros(P))
        if self.y_peak is None:
            k = np.argmax(self.y_rec, axis=1)
            self.y_peak = self.y_rec[np.arange(P), k]
            self.t_peak = self.t_rec[k]
        if self.status is None:
            self.status = np.zeros(P, dtype=np.int8)


def _piecewise_response(tr, ts, mp_pct, ess, reference=1.0):
    """Piecewise-linear record whose stepinfo characteristics are exactly (tr, ts, mp_pct, ess).

    step_info interpolates linearly between samples, so a record made of the breakpoints reproduces the
    specifications exactly: a ramp to 90 % of yfinal at 9/8 tr (10 % at 1/8 tr), then either
    (mp <= 2 %) a slow approach entering the 2 % band at ts and a peak inside the band, or (mp > 2 %) a peak
    before ts and a descent leaving the band for good at ts.
    """
    yf = reference - ess
    mp = mp_pct / 100.0
    ta = 9.0 / 8.0 * tr
    if mp <= 0.02:
        pts = [
            (0, 0),
            (ta, 0.9 * yf),
            (ts, 0.98 * yf),
            (ts + tr, yf * (1 + mp)),
            (ts + 2 * tr, yf),
            (ts + 10 * tr, yf),
        ]
    else:
        tp = 0.5 * (ta + ts)
        tx = tp + (ts - tp) * mp / (mp - 0.02)
        pts = [(0, 0), (ta, 0.9 * yf), (tp, yf * (1 + mp)), (tx, yf), (tx + 10 * tr, yf)]
    t, y = (np.array(v, dtype=float) for v in zip(*pts, strict=True))
    return t, y


# Dakua & Pati (2024) Table 7, ZLG row: J = 0.1991, Tr = 1.587 s, Ts = 3.447 s, Mp = 2.022 %, Ess = 0.00002
TABLE7_ZLG = dict(J=0.1991, tr=1.587, ts=3.447, mp=2.022, ess=0.00002)


def test_fake_outcome_satisfies_protocol():
    t, y = _piecewise_response(1.0, 3.0, 5.0, 0.0)
    assert isinstance(FakeOutcome(t, y), SimOutcome)


@pytest.mark.parametrize("name,attr", [("ISE", "ise"), ("IAE", "iae"), ("ITSE", "itse"), ("ITAE", "itae")])
def test_integral_costs_read_accumulators_and_penalise(name, attr):
    t = np.linspace(0, 1, 5)
    vals = np.array([0.5, 2.0, np.nan, np.inf, 3.0, 1e9])
    status = np.array([0, 0, 0, 0, 1, 0], dtype=np.int8)
    out = FakeOutcome(t, np.ones((6, 5)), status=status, **{attr: vals})
    cost = get_cost(name)
    j = cost(out)
    assert j.shape == (6,)
    assert np.all(np.isfinite(j))
    np.testing.assert_array_equal(j, [0.5, 2.0, PENALTY, PENALTY, PENALTY, PENALTY])
    assert not cost.needs_specs and not cost.needs_record


def test_piecewise_builder_reproduces_specs():
    for tr, ts, mp, ess in [(1.587, 3.447, 2.022, 0.00002), (4412.1988, 6468.20, 1.181, 0.01)]:
        t, y = _piecewise_response(tr, ts, mp, ess)
        s = outcome_specs(FakeOutcome(t, y))
        assert s.rise_time[0] == pytest.approx(tr, rel=1e-12)
        assert s.settling_time[0] == pytest.approx(ts, rel=1e-12)
        assert s.overshoot_pct[0] == pytest.approx(mp, rel=1e-9)
        assert s.steady_state_error[0] == pytest.approx(ess, rel=1e-9)


def test_zlg_table7_arithmetic_no_variant_matches():
    """Eq. (57) with Table 7's ZLG specifications and beta = 1.5.

    e^-1.5 (Ts - Tr) = 0.4150 alone exceeds the printed 0.1991, so no unit choice reproduces it:
    fraction 0.43075, percent 1.98587 (about 10x the printed value), swapped weights 1.4495.
    """
    r = TABLE7_ZLG
    frac = zlg_value(r["tr"], r["ts"], r["mp"], r["ess"])
    pct = zlg_value(r["tr"], r["ts"], r["mp"], r["ess"], overshoot_unit="percent")
    signed = zlg_value(r["tr"], r["ts"], r["mp"], r["ess"], ess_mode="signed")
    w = np.exp(-1.5)
    assert frac == pytest.approx((1 - w) * (0.02022 + 0.00002) + w * (3.447 - 1.587))
    assert frac == pytest.approx(0.43075, abs=1e-5)
    assert pct == pytest.approx(1.98587, abs=1e-5)
    assert signed == pytest.approx(frac)  # Ess > 0 in that row
    assert w * (r["ts"] - r["tr"]) > r["J"]
    for v in (frac, pct, signed):
        assert abs(v - r["J"]) > 0.2


def test_zlg_cost_on_fake_outcome_equals_formula():
    r = TABLE7_ZLG
    t, y = _piecewise_response(r["tr"], r["ts"], r["mp"], r["ess"])
    out = FakeOutcome(t, y)
    cost = get_cost("ZLG")
    assert isinstance(cost, ZLG) and cost.beta == 1.5 and cost.needs_specs
    assert cost(out)[0] == pytest.approx(zlg_value(r["tr"], r["ts"], r["mp"], r["ess"]), rel=1e-9)
    assert cost(out)[0] == pytest.approx(0.43075, abs=1e-5)
    pct = get_cost("ZLG", overshoot_unit="percent")
    assert pct(out)[0] == pytest.approx(1.98587, abs=1e-5)
    other_beta = get_cost("ZLG", beta=0.7)
    w = np.exp(-0.7)
    assert other_beta(out)[0] == pytest.approx((1 - w) * 0.02024 + w * 1.86, rel=1e-6)


def test_zlg_signed_vs_abs_ess():
    t, y = _piecewise_response(1.0, 3.0, 5.0, -0.01)  # settles above the reference: Ess = -0.01
    out = FakeOutcome(t, y)
    a = get_cost("ZLG")(out)[0]
    s = get_cost("ZLG", ess_mode="signed")(out)[0]
    assert a - s == pytest.approx((1 - np.exp(-1.5)) * 0.02, rel=1e-6)


def test_jrt_value_and_cost():
    # Sousa & Barreto Table I, J_RT row: rise 4412.1988 s, settling 6468.20 s, overshoot 1.181 %
    tr, ts, mp, ess = 4412.1988, 6468.20, 1.181, 0.01
    er = np.exp(0.2)
    expected = (tr + ts) / (1 + er) + er / (1 + er) * (mp + ess)
    assert jrt_value(tr, ts, mp, ess) == pytest.approx(expected)
    frac = jrt_value(tr, ts, mp, ess, overshoot_unit="fraction")
    assert frac == pytest.approx((tr + ts) / (1 + er) + er / (1 + er) * (mp / 100 + ess))
    assert abs(frac - expected) / expected < 2e-4  # the unit of Ms hardly matters at that scale
    t, y = _piecewise_response(tr, ts, mp, ess, reference=36.1)
    out = FakeOutcome(t, y, reference=36.1)
    cost = get_cost("JRT")
    assert isinstance(cost, JRT) and cost.r == -0.2
    assert cost(out)[0] == pytest.approx(expected, rel=1e-9)


def test_spec_costs_penalise_status_nan_and_undefined_specs():
    t, y = _piecewise_response(1.0, 3.0, 5.0, 0.0)
    flat = np.zeros_like(y)  # never rises: specs NaN
    nan_row = y.copy()
    nan_row[2] = np.nan
    Y = np.stack([y, y, flat, nan_row])
    out = FakeOutcome(t, Y, status=np.array([0, 2, 0, 0], dtype=np.int8))
    for name in ("ZLG", "JRT"):
        j = get_cost(name)(out)
        assert np.all(np.isfinite(j))
        assert j[0] < PENALTY
        np.testing.assert_array_equal(j[1:], PENALTY)
    custom = get_cost("ZLG", penalty=123.0)(out)
    np.testing.assert_array_equal(custom[1:], 123.0)


def test_precomputed_specs_are_reused():
    t, y = _piecewise_response(1.0, 3.0, 5.0, 0.0)
    out = FakeOutcome(t, np.stack([y, 0.5 * y]), reference=1.0)
    specs = outcome_specs(out)
    for name in ("ZLG", "JRT"):
        c = get_cost(name)
        np.testing.assert_allclose(c(out, specs=specs), c(out))


def test_jitse_sum_over_samples():
    T = 0.5
    t = np.arange(0, 21) * T
    y = np.stack([1 - np.exp(-t), 0.8 * (1 - np.exp(-2 * t))])
    out = FakeOutcome(t, y, reference=1.0)
    cost = get_cost("JITSE")
    assert cost.needs_record and not cost.needs_specs
    expected = [sum(k * T * (1 - y[p, k]) ** 2 for k in range(t.size)) for p in range(2)]
    np.testing.assert_allclose(cost(out), expected, rtol=1e-12)
    # a record 4x finer than T, read at t = kT with sample_period=T, gives the same sum
    tf = np.arange(0, 81) * (T / 4)
    yf = np.stack([1 - np.exp(-tf), 0.8 * (1 - np.exp(-2 * tf))])
    fine = get_cost("JITSE", sample_period=T)(FakeOutcome(tf, yf))
    np.testing.assert_allclose(fine, expected, rtol=1e-12)
    # the same fine record without sample_period sums over its own (finer) samples: about 4x larger
    own = get_cost("JITSE")(FakeOutcome(tf, yf))
    assert np.all(own > 3 * np.asarray(expected))


def test_jitse_penalty_and_validation():
    t = np.arange(0, 201) * 100.0  # T = 100 s, 20000 s
    y = np.stack([36.1 * (1 - np.exp(-t / 1650.0)), np.full(t.size, np.nan)])  # settles in about 6500 s
    out = FakeOutcome(t, y, reference=36.1)
    j = JITSE()(out)
    assert j[0] > PENALTY  # feasible values exceed 1e6 at Sousa & Barreto's scale
    assert j[1] == JITSE_PENALTY
    with pytest.raises(ValueError):
        JITSE()(FakeOutcome(np.array([0.0, 1.0, 3.0]), np.ones((1, 3))))
    with pytest.raises(ValueError):
        JITSE(sample_period=0.0)


def test_registry_and_lookup():
    effort = {"IE", "ISU", "IAU", "TV_u", "SAT"}
    assert set(COSTS) == {"ISE", "IAE", "ITSE", "ITAE", "ZLG", "JRT", "JITSE"} | effort
    for name, cls in COSTS.items():
        assert issubclass(cls, Cost) and cls.name == name
        assert isinstance(get_cost(name), cls)
    assert isinstance(get_cost("zlg"), ZLG)  # case-insensitive
    assert get_cost("ZLG", beta=1.0).beta == 1.0
    assert get_cost("JRT", r=0.5).params()["r"] == 0.5
    with pytest.raises(ValueError) as err:
        get_cost("MSE")
    msg = str(err.value)
    assert "MSE" in msg
    for name in COSTS:
        assert name in msg
    with pytest.raises(ValueError):
        get_cost("ZLG", overshoot_unit="permille")
    with pytest.raises(ValueError):
        get_cost("JRT", ess_mode="squared")
    with pytest.raises(ValueError):
        get_cost("ISE", penalty=np.inf)
    assert "beta=1.5" in repr(get_cost("ZLG"))
