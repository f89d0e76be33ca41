"""Matignon's stability test and the gain crossover (Sousa & Barreto sec. III-A, eqs. 13-15, sec. VII-A)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import REPO, SB_EQ31, SB_TABLE2

from fopidlab.analysis.stability import matignon, stability_report
from fopidlab.errors import ConfigError
from fopidlab.models.controllers import FOPID, PID, NoController
from fopidlab.models.discrete import DiscreteFOPID
from fopidlab.models.plants import ArxPlant, TransferFunctionPlant
from fopidlab.sim.engine import Loop, SimulationSettings, simulate

# S&B Table II, eq. 30 (ARX at Ts = 1000 s), eq. 31 (its continuous ZOH equivalent, as printed)
TABLE2 = SB_TABLE2
EQ30 = dict(a=[1.0, -1.5483, 0.5580], b=[0.0044, 0.0455, -0.0474], ts=1000.0)
EQ31 = SB_EQ31
PAPER_MIN_ARG = 0.017794  # S&B sec. VII-A
PAPER_THRESHOLD = 0.015708  # S&B sec. VII-A, q pi / 2 with q = 0.01
PAPER_WC = 0.0022266  # S&B sec. VII-A, rad/s


def _ctrl(**kw) -> DiscreteFOPID:
    return DiscreteFOPID(**TABLE2, T=100.0, wc=PAPER_WC, **kw)


def test_table2_matignon_and_crossover_with_eq30_plant():
    """Eq. 30 converted exactly: min |arg sigma| = 0.017794 to the paper's six digits, w_c within 0.01 %."""
    r = stability_report(ArxPlant(**EQ30), _ctrl(), q=0.01)
    m = r["matignon"]
    assert m["orders_used"] == {"lam": pytest.approx(0.98), "mu": pytest.approx(0.68)}
    assert m["degree"] == 366  # deg Q(sigma) = 100 (2) + 98 + 68
    # den(s) s^lam + num(s)(kp s^lam + ki + kd s^(lam+mu)): 9 terms, leading kd b2 at sigma^366, last ki b0
    Q = dict((k, c) for k, c in m["polynomial"])
    assert len(Q) == 9 and Q[366] == pytest.approx(0.098577 * 0.0044, rel=1e-9)
    assert Q[0] == pytest.approx(0.084473 * 3.3032596e-9, rel=1e-6) and len(m["roots"]) == 366
    assert m["min_abs_arg"] == pytest.approx(PAPER_MIN_ARG, abs=5e-7)
    assert m["threshold"] == pytest.approx(PAPER_THRESHOLD, abs=5e-7)
    assert m["stable"] and m["n_unstable"] == 0
    assert r["wc"] == pytest.approx(PAPER_WC, rel=1e-4)  # measured 0.00222644 (0.007 %)


def test_table2_matignon_and_crossover_with_eq31_plant():
    """Eq. 31 as printed (3-4 digits): min |arg sigma| 0.0177953, w_c 0.0022251 -- both within 0.2 %."""
    r = stability_report(TransferFunctionPlant(**EQ31), _ctrl())
    assert r["matignon"]["min_abs_arg"] == pytest.approx(PAPER_MIN_ARG, rel=2e-3)
    assert r["matignon"]["min_abs_arg"] == pytest.approx(0.0177953, abs=1e-7)
    assert r["wc"] == pytest.approx(PAPER_WC, rel=2e-3)
    assert r["wc"] == pytest.approx(0.00222514, rel=1e-5)
    # the second crossing (kd w^mu outgrowing the plant's high-frequency gain) is listed, not taken as w_c
    assert len(r["gain_crossovers"]) == 2 and r["gain_crossovers"][1] > 1e4
    assert 0 < r["phase_margin_deg"] < 90


def test_principal_roots_are_poles_of_the_fractional_loop():
    """s = sigma^(1/q) for the principal-sheet roots is a root of F(s) = den(s) s^lam + num(s)(kp s^lam + ki
    + kd s^(lam+mu)) with the rounded orders: Newton's method on F from there moves it by < 1e-6 relative."""
    r = stability_report(TransferFunctionPlant(**EQ31), _ctrl())
    lam, mu = 0.98, 0.68
    num, den = np.poly1d(EQ31["num"]), np.poly1d(EQ31["den"])
    kp, ki, kd = TABLE2["kp"], TABLE2["ki"], TABLE2["kd"]

    def F(s):
        return den(s) * s**lam + num(s) * (kp * s**lam + ki + kd * s ** (lam + mu))

    def dF(s, h=1e-7):  # central difference, step relative to |s|
        d = h * abs(s)
        return (F(s + d) - F(s - d)) / (2 * d)

    for re, im in r["matignon"]["dominant_poles"]:
        s0 = s = complex(re, im)
        for _ in range(20):
            s = s - F(s) / dF(s)
        assert abs(F(s)) < 1e-12 * abs(den(s) * s**lam)
        assert abs(s - s0) < 1e-6 * abs(s0)
        assert re < 0


def test_integer_orders_reduce_to_hurwitz():
    """q = 1 with a PID (lam = mu = 1): the roots are the closed-loop poles, |arg| > pi/2 is Re < 0."""
    num, den = [2.0], [1.0, 3.0, 3.0, 1.0]  # 2 / (s + 1)^3
    pid = dict(kp=1.0, ki=0.5, kd=0.2, lam=1.0, mu=1.0, N_F=math.inf)
    m = matignon(np.array(num), np.array(den), pid, q=1.0)
    char = np.polyadd(np.polymul(den, [1.0, 0.0]), np.polymul(num, [0.2, 1.0, 0.5]))
    np.testing.assert_allclose(np.sort_complex(m["roots"]), np.sort_complex(np.roots(char)), rtol=1e-10)
    assert m["stable"] == bool(np.all(np.roots(char).real < 0))
    unstable = matignon(np.array(num), np.array(den), {**pid, "kp": 10.0}, q=1.0)  # gain beyond the margin
    assert not unstable["stable"] and unstable["n_unstable"] == 2


def test_filtered_fopid_and_pid_forms():
    """With the N_F filter (Dakua & Pati eq. 85) the Q(sigma) of a PID with q = 1 is the rational one."""
    plant = TransferFunctionPlant(num=[1.0], den=[1.0, 2.0, 1.0])
    r_pid = stability_report(plant, PID(kp=1.0, ki=0.3, kd=0.1, N_F=100.0), q=1.0)
    r_fo = stability_report(plant, FOPID(kp=1.0, ki=0.3, kd=0.1, lam=1.0, mu=1.0, N_F=100.0), q=1.0)
    assert r_pid["matignon"]["min_abs_arg"] == pytest.approx(r_fo["matignon"]["min_abs_arg"], rel=1e-12)
    assert r_pid["matignon"]["degree"] == 4 and r_pid["matignon"]["stable"]
    fo = stability_report(plant, FOPID(kp=1.0, ki=0.3, kd=0.1, lam=0.5, mu=0.5, N_F=100.0), q=0.5)
    assert fo["matignon"]["orders_used"] == {"lam": 0.5, "mu": 0.5} and fo["matignon"]["stable"]


def test_sampled_loop_check_agrees_with_simulation():
    """The sampled loop's spectral radius says what the kernel shows: Table II converges (no limits); with
    kp = 300 the delayed feedthrough gain kp D = 1.32 > 1 diverges."""
    plant = TransferFunctionPlant(**EQ31)
    good = stability_report(plant, _ctrl())["sampled_loop"]
    assert good["stable"] and good["spectral_radius"] == pytest.approx(0.99526, abs=1e-5)
    wild = DiscreteFOPID(**{**TABLE2, "kp": 300.0}, T=100.0, wc=PAPER_WC)
    bad = stability_report(plant, wild)["sampled_loop"]
    assert not bad["stable"] and bad["spectral_radius"] == pytest.approx(2.80789, abs=1e-5)
    # lam = 0.5: f_0..f_5(0.5) sum to 0, so W(1) = 0 and the incremental law's pole at z = 1 is left marginal
    marginal = stability_report(plant, DiscreteFOPID(**{**TABLE2, "lam": 0.5}, T=100.0, wc=PAPER_WC))
    assert marginal["sampled_loop"]["marginal"] and not marginal["sampled_loop"]["stable"]
    s = SimulationSettings(t_final=2e5, dt=100.0, amplitude=1.0)
    ok = simulate(Loop(plant, _ctrl()), settings=s)
    assert ok.status[0] == 0 and ok.y_final[0] == pytest.approx(1.0, abs=1e-3)
    assert simulate(Loop(plant, wild), settings=s).status[0] == 1


def test_errors_and_delay():
    plant = TransferFunctionPlant(**EQ31)
    with pytest.raises(ConfigError, match="controller.type"):
        stability_report(plant, NoController())
    with pytest.raises(ConfigError, match="--q"):
        stability_report(plant, _ctrl(), q=0.3)
    with pytest.raises(ConfigError, match="degree"):
        stability_report(plant, _ctrl(), q=1e-4)
    delayed = stability_report(TransferFunctionPlant(**EQ31, delay=100.0), _ctrl())
    assert not delayed["matignon"]["checked"] and delayed["wc"] == pytest.approx(0.00222514, rel=1e-5)


def test_cli_stability(tmp_path):
    """``fopidlab stability configs/incubator_table2.yaml``: S&B sec. VII-A's figures, human and JSON."""
    import json

    from typer.testing import CliRunner

    from fopidlab.cli import app

    cfg = str(REPO / "configs" / "incubator_table2.yaml")
    res = CliRunner().invoke(app, ["stability", cfg])
    assert res.exit_code == 0, res.output
    assert "min |arg sigma| = 0.0177942 vs q pi/2 = 0.015708: stable" in res.output
    assert "wc = 0.00222644 rad/s" in res.output
    res = CliRunner().invoke(app, ["stability", cfg, "--json"])
    data = json.loads(res.output)
    assert data["matignon"]["min_abs_arg"] == pytest.approx(PAPER_MIN_ARG, abs=5e-7)
    assert data["controller"]["N_F"] is None
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant: {type: dc_motor}\ncontroller: {type: none}\n")
    res = CliRunner().invoke(app, ["stability", str(bad)])
    assert res.exit_code == 2 and "controller.type" in res.output
