"""ARX identification (Sousa & Barreto sec. II, eqs. 2-9) on generated PRBS data, and the ZOH conversions
between S&B's discrete model (eq. 30) and its continuous equivalent (eq. 31)."""

from __future__ import annotations

import numpy as np
import pytest

from fopidlab.config import config_from_dict, parse_yaml
from fopidlab.errors import ConfigError
from fopidlab.sysid.arx import (
    LFSR_TAPS,
    ArxModel,
    continuous_to_discrete_zoh,
    discrete_to_continuous_zoh,
    fit_metrics,
    identify,
    least_squares_arx,
    prbs,
    read_io_csv,
    residual_checks,
    rls_arx,
)

# S&B eq. 30 (Ts = 1000 s) and eq. 31 as printed (denominator read with "s" on 0.0005834, papers/README.md)
EQ30_A, EQ30_B = [1.0, -1.5483, 0.5580], [0.0044, 0.0455, -0.0474]
EQ31_NUM, EQ31_DEN = [0.0044, 6.99e-5, 3.30e-9], [1.0, 0.0005834, 1.282e-8]


def _data(rng, n=1500, noise=0.01, equation_error=False):
    """Eq. 30 driven by a PRBS 0..100; white noise on the output, or (``equation_error``) entering the
    difference equation, the ARX noise model for which LS is unbiased and the residuals white."""
    u = prbs(n, rng, order=9, hold=3, levels=(0.0, 100.0))
    v = noise * rng.standard_normal(n)
    if not equation_error:
        return u, ArxModel(np.array(EQ30_A), np.array(EQ30_B), 1000.0).simulate(u, np.zeros(2)) + v
    y = np.zeros(n)
    for k in range(2, n):
        y[k] = (
            sum(EQ30_B[i] * u[k - i] for i in range(3)) - EQ30_A[1] * y[k - 1] - EQ30_A[2] * y[k - 2] + v[k]
        )
    return u, y


def test_prbs_is_maximal_length():
    """Every LFSR order gives period 2^n - 1 with 2^(n-1) ones (a primitive feedback polynomial)."""
    rng = np.random.default_rng(0)
    for n in LFSR_TAPS:
        P = 2**n - 1
        s = prbs(2 * P, rng, order=n)
        assert np.array_equal(s[:P], s[P:]) and s[:P].sum() == 2 ** (n - 1)
        assert all(not np.array_equal(s[:P], np.roll(s[:P], -d)) for d in range(1, P) if P % d == 0)
    held = prbs(20, rng, order=3, hold=4, levels=(-1.0, 1.0))
    assert set(held) <= {-1.0, 1.0} and all(len(set(held[i : i + 4])) == 1 for i in range(0, 20, 4))


def test_least_squares_recovers_eq30_from_noisy_prbs_data():
    """S&B eq. 30 as the true system, PRBS input 0..100, white output noise 0.01 (SNR ~ 60 dB)."""
    u, y = _data(np.random.default_rng(30))
    m = least_squares_arx(u, y, na=2, nb=3, ts=1000.0)
    np.testing.assert_allclose(m.a, EQ30_A, atol=2e-3)
    np.testing.assert_allclose(m.b, EQ30_B, atol=2e-4)
    # equation-error LS is biased by output noise; the bias is small at this SNR and the fit excellent
    fit = fit_metrics(y[2:], m.simulate(u, y)[2:])
    assert fit["fit_percent"] > 99.0 and fit["rmse"] < 0.05


def test_rls_without_forgetting_equals_least_squares():
    u, y = _data(np.random.default_rng(31))
    ls = least_squares_arx(u, y, 2, 3)
    rls, hist = rls_arx(u, y, 2, 3, forgetting=1.0, p0=1e8)
    np.testing.assert_allclose(rls.theta, ls.theta, rtol=1e-5, atol=1e-7)
    assert hist.shape == (1498, 5)


def test_rls_with_forgetting_tracks_a_parameter_step():
    """The plant's a1 steps from -1.5483 to -1.45 half way: with phi = 0.96 (S&B sec. VII) RLS follows it
    within ~100 samples; with phi = 1 the estimate stays between the two values."""
    rng = np.random.default_rng(32)
    n = 1200
    u = prbs(n, rng, order=9, hold=2, levels=(0.0, 100.0))
    a_new = [1.0, -1.45, 0.5580]
    y = np.zeros(n)
    for k in range(2, n):
        a = EQ30_A if k < n // 2 else a_new
        y[k] = sum(EQ30_B[i] * u[k - i] for i in range(3)) - a[1] * y[k - 1] - a[2] * y[k - 2]
    y += 1e-3 * rng.standard_normal(n)
    _, hist96 = rls_arx(u, y, 2, 3, forgetting=0.96)
    _, hist1 = rls_arx(u, y, 2, 3, forgetting=1.0)
    a1_96 = hist96[:, 3]  # theta = [b0 b1 b2 a1 a2]
    i_step = n // 2 - 2
    assert a1_96[i_step - 1] == pytest.approx(-1.5483, abs=5e-3)
    assert a1_96[i_step + 100 :].mean() == pytest.approx(-1.45, abs=5e-3)
    assert abs(hist1[-1, 3] - -1.45) > 0.05  # no forgetting: the old half still weighs as much as the new


def test_residual_checks_tell_white_from_coloured():
    rng = np.random.default_rng(33)
    u = prbs(2000, rng, order=10)
    white = residual_checks(rng.standard_normal(2000), u)
    assert white["white"] and white["independent"] and white["band_99"] == pytest.approx(2.58 / np.sqrt(2000))
    coloured = residual_checks(np.convolve(rng.standard_normal(2000), np.ones(5), "same"), u)
    assert not coloured["white"]
    leaking = residual_checks(rng.standard_normal(2000) + 0.5 * (u - u.mean()), u)
    assert not leaking["independent"]


def test_zoh_conversions_eq30_eq31():
    """Eq. 30 -> continuous gives eq. 31 to its printed digits; back to discrete gives eq. 30 exactly; eq. 31
    as printed (3-4 digits) -> discrete gives eq. 30's a to the printed 4 decimals and b within 1e-4."""
    num, den = discrete_to_continuous_zoh(np.array(EQ30_B), np.array(EQ30_A), 1000.0)
    np.testing.assert_allclose(num, EQ31_NUM, rtol=2e-3)
    np.testing.assert_allclose(den, EQ31_DEN, rtol=2e-3)
    b, a = continuous_to_discrete_zoh(num, den, 1000.0)
    np.testing.assert_allclose(a, EQ30_A, rtol=1e-9)
    np.testing.assert_allclose(b, EQ30_B, rtol=1e-9)
    b31, a31 = continuous_to_discrete_zoh(EQ31_NUM, EQ31_DEN, 1000.0)
    np.testing.assert_array_equal(np.round(a31, 4), EQ30_A)
    np.testing.assert_allclose(b31, EQ30_B, atol=1e-4)
    b2, a2 = continuous_to_discrete_zoh([1.0], [1.0, 1.0], 0.5)  # 1/(s+1): b = [0, 1 - e^-0.5]
    np.testing.assert_allclose(b2, [0.0, 1 - np.exp(-0.5)]) and np.testing.assert_allclose(
        a2, [1, -np.exp(-0.5)]
    )


def test_identify_writes_a_model_usable_as_plant(tmp_path):
    rng = np.random.default_rng(34)
    u, y = _data(rng, n=800, noise=0.005, equation_error=True)
    t = np.arange(u.size) * 1000.0
    csv = tmp_path / "incubator.csv"
    np.savetxt(csv, np.column_stack([t, u, y]), delimiter=",", header="t,u,y", comments="")
    rep = identify(csv, na=2, nb=3, forgetting=0.99, out_dir=tmp_path / "out")
    assert rep["ts"] == 1000.0 and rep["stable"]
    np.testing.assert_allclose(rep["a"], EQ30_A, atol=0.02)
    assert rep["simulation"]["fit_percent"] > 95.0 and rep["residuals"]["white"]
    assert rep["dc_gain"] == pytest.approx(0.0025 / 0.0097, rel=0.05)  # eq. 30's DC gain 0.2577 degC / unit
    doc = parse_yaml((tmp_path / "out" / "model.yaml").read_text())
    cfg = config_from_dict(doc)
    assert cfg.loop.plant.type_name == "arx" and cfg.loop.plant.ts == 1000.0
    np.testing.assert_allclose(cfg.loop.plant.a, rep["a"])
    for name in ("comparison.csv", "identification.json"):
        assert (tmp_path / "out" / name).is_file()


def test_data_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("time,input\n0,1\n")
    with pytest.raises(ConfigError, match="--data"):
        read_io_csv(bad)
    ok = tmp_path / "ok.csv"
    ok.write_text("u,y\n0,1\n1,2\n")
    with pytest.raises(ConfigError, match="--ts"):
        read_io_csv(ok)
    assert read_io_csv(ok, ts=2.0)[2] == 2.0
    with pytest.raises(ConfigError, match="--forgetting"):
        rls_arx(np.zeros(10), np.zeros(10), 2, 3, forgetting=1.5)
    with pytest.raises(ConfigError, match="--na"):
        least_squares_arx(np.zeros(10), np.zeros(10), -1, 3)


def test_cli_identify(tmp_path):
    from typer.testing import CliRunner

    from fopidlab.cli import app

    u, y = _data(np.random.default_rng(35), n=600, noise=0.005, equation_error=True)
    csv = tmp_path / "d.csv"
    np.savetxt(csv, np.column_stack([np.arange(u.size) * 1000.0, u, y]), delimiter=",", header="t,u,y",
               comments="")  # fmt: skip
    args = [
        "identify",
        "--data",
        str(csv),
        "--na",
        "2",
        "--nb",
        "3",
        "--forgetting",
        "0.96",
        "--out",
        str(tmp_path),
    ]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "simulation: fit" in res.output and (tmp_path / "model.yaml").is_file()
    res = CliRunner().invoke(app, ["identify", "--data", str(tmp_path / "missing.csv")])
    assert res.exit_code == 2 and "--data" in res.output


def test_excitation_order():
    """Rank of the lagged-input matrix (Ljung sec. 13.2): a constant is exciting of order 1, one sinusoid of
    order 2, a maximal-length PRBS of every order below its period."""
    from fopidlab.sysid.adequacy import excitation_order

    t = np.arange(400)
    assert excitation_order(np.ones(400), 5) == 1
    assert excitation_order(np.sin(0.3 * t), 5) == 2
    assert excitation_order(prbs(400, np.random.default_rng(3), order=7, levels=(-1.0, 1.0)), 5) == 5
    assert excitation_order(np.zeros(400), 5) == 0


@pytest.mark.parametrize(
    "u, y, message",
    [
        ("const", "ok", "the input u is constant (1)"),
        ("ok", "zero", "the output y is zero over the whole record"),
        ("sine", "ok", "persistently exciting of order 2"),
        ("short", "short", "too few samples"),
    ],
)
def test_identify_refuses_records_without_information(tmp_path, u, y, message):
    """A constant input (today: a 92.8 % 'fit' and an unstable model), an all-zero output, one sinusoid for
    three input coefficients, 12 samples for 5 parameters: one line, exit 2, no model written."""
    from typer.testing import CliRunner

    from fopidlab.cli import app

    n = 12 if u == "short" else 300
    k = np.arange(n)
    pr = prbs(n, np.random.default_rng(5), order=7, levels=(-1.0, 1.0))
    uu = {"const": np.ones(n), "sine": np.sin(0.3 * k), "ok": pr, "short": pr}[u]
    yy = np.zeros(n) if y == "zero" else np.convolve(uu, [0.0, 0.5, 0.3])[:n] + 0.01 * np.cos(1.7 * k)
    csv = tmp_path / "d.csv"
    np.savetxt(csv, np.column_stack([k * 1.0, uu, yy]), delimiter=",", header="t,u,y", comments="")
    res = CliRunner().invoke(
        app, ["identify", "--data", str(csv), "--na", "2", "--nb", "3", "--out", str(tmp_path / "o")]
    )
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("fopidlab: error:") and message in lines[0], res.output
    assert not (tmp_path / "o" / "model.yaml").exists()
