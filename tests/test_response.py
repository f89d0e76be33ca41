"""Steady-oscillation measurement and response summaries (fopidlab.sim.response)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import REPO

from fopidlab.config import load_config
from fopidlab.sim.engine import simulate
from fopidlab.sim.response import measure_oscillation, response_summary, response_table


def test_sine_amplitude_frequency_and_offset():
    t = np.arange(0.0, 400.0, 0.01)
    x = 0.3 + 0.2 * np.sin(0.5 * t + 0.7)
    m = measure_oscillation(t, x)
    assert m["settled"] and m["message"] == ""
    assert m["amplitude"] == pytest.approx(0.2, rel=1e-4)
    assert m["half_p2p"] == pytest.approx(0.2, rel=1e-4)
    assert m["frequency"] == pytest.approx(0.5, rel=1e-4)
    assert m["period"] == pytest.approx(2 * math.pi / 0.5, rel=1e-4)
    assert m["mean"] == pytest.approx(0.3, abs=1e-4)
    assert m["n_periods"] >= 10
    assert 200.0 <= m["window"][0] < m["window"][1] <= 400.0


def test_square_wave_fundamental_is_4_over_pi():
    """The amplitude is the first harmonic (the describing function's X), not half the peak-to-peak."""
    t = np.arange(0.0, 200.0, 1e-3)
    x = np.sign(np.sin(2.0 * t))
    m = measure_oscillation(t, x)
    assert m["settled"]
    assert m["amplitude"] == pytest.approx(4 / math.pi, rel=2e-3)
    assert m["half_p2p"] == pytest.approx(1.0)
    assert m["frequency"] == pytest.approx(2.0, rel=1e-3)


def test_chatter_near_zero_is_not_a_crossing():
    t = np.arange(0.0, 300.0, 0.01)
    x = np.sin(t) + 1e-3 * np.sin(400.0 * t)  # ripple makes several sign changes at each zero
    m = measure_oscillation(t, x)
    assert m["frequency"] == pytest.approx(1.0, rel=1e-3)


def test_decaying_oscillation_is_not_settled():
    t = np.arange(0.0, 400.0, 0.01)
    x = np.exp(-t / 200.0) * np.sin(t)
    m = measure_oscillation(t, x)
    assert not m["settled"]
    assert m["amplitude_change"] < -0.01
    assert "not settled" in m["message"] and "decays" in m["message"] and "t_final" in m["message"]


def test_growing_oscillation_is_not_settled():
    t = np.arange(0.0, 400.0, 0.01)
    m = measure_oscillation(t, np.exp(t / 300.0) * np.sin(t))
    assert not m["settled"] and "grows" in m["message"]


def test_no_oscillation():
    t = np.linspace(0.0, 10.0, 1001)
    m = measure_oscillation(t, np.full_like(t, 2.0))
    assert not m["settled"] and "constant" in m["message"]
    assert math.isnan(m["amplitude"]) and m["mean"] == pytest.approx(2.0)
    m = measure_oscillation(t, np.exp(-t))  # monotone decay: no crossing
    assert not m["settled"] and "no steady oscillation" in m["message"]
    m = measure_oscillation(t, np.sin(t))  # less than 4 periods in the window
    assert not m["settled"] and "at least 4" in m["message"]


def test_bad_inputs():
    t = np.linspace(0.0, 1.0, 100)
    with pytest.raises(ValueError):
        measure_oscillation(t, t[:-1])
    with pytest.raises(ValueError):
        measure_oscillation(t, t, settle_fraction=1.0)
    with pytest.raises(ValueError):
        measure_oscillation(t[::-1], t)


def test_step_summary_has_step_info(tmp_path):
    cfg = load_config(REPO / "configs" / "pid_eq58.yaml")
    cfg.settings.t_final = 8.0
    out = simulate(cfg.loop, settings=cfg.settings, full=True)
    s = response_summary(out, cfg.settings)
    assert s["status"] == "ok" and s["reference"] == "step"
    assert 0.5 < s["step"]["rise_time"] < 3.0
    assert s["step"]["overshoot_pct"] >= 0.0
    assert s["ise"] > 0 and s["iae"] > 0
    assert "oscillation" not in s
    table = response_table(out)
    assert list(table) == ["t", "r", "e", "u", "v", "y"]
    np.testing.assert_allclose(table["e"], table["r"] - table["y"])


@pytest.mark.slow
def test_fig1_limit_cycle_matches_describing_function():
    """Acceptance: the Fig. 1 loop (configs/backlash_open_loop.yaml) settles into a limit cycle whose error
    has amplitude within 1.5 % of 0.1770 and frequency within 1 % of 0.1510 rad/s (Dakua & Pati, Tables 2-4).
    """
    cfg = load_config(REPO / "configs" / "backlash_open_loop.yaml")
    out = simulate(cfg.loop, settings=cfg.settings, full=True)
    s = response_summary(out, cfg.settings)
    osc = s["oscillation"]
    assert osc["settled"], osc["message"]
    assert osc["amplitude"] == pytest.approx(0.1770, rel=0.015)
    assert osc["frequency"] == pytest.approx(0.1510, rel=0.01)
