"""Loop shaping (Dakua & Pati 2024, sec. 5.2, eqs. 60-81, Tables 11-16).

The acceptance check evaluates every converged design *independently* of :mod:`fopidlab.analysis.loopshape`:
the
plant from the printed coefficients of eq. 21, the backlash describing function from eq. 17 written out
again, s^a as w^a e^{j a pi/2}, and the phase slope by a central difference of the unwrapped phase.
"""

from __future__ import annotations

import cmath
import json
import math

import numpy as np
import pytest

from fopidlab.analysis.loopshape import LoopSpec, design, evaluate
from fopidlab.config import config_from_dict, load_config
from fopidlab.studies.loop_shaping import REFERENCE_FILE, run_loop_shaping

REF = json.loads(REFERENCE_FILE.read_text())["tables"]
PID_BOUNDS = [(0.0, 75.0)] * 3  # sec. 5.2.1
FOPID_BOUNDS = [(0.0, 75.0)] * 3 + [(0.0, 1.0)] * 2  # sec. 5.2.2
X_DESIGN = 0.1794  # Table 2 (Fig. 1 limit cycle), our stated design amplitude


def _T_independent(p, w, X=X_DESIGN, H=0.05):
    """T(jw) from eq. 21 as printed, eq. 17 for N(X) and s^a = w^a exp(j a pi/2)."""
    s = 1j * w
    G = 0.6 / (s * (0.2025 * s**2 + 20.2522 * s + 1.0250)) * cmath.exp(-0.01 * s)  # eq. 21
    b = math.asin(1 - 2 * H / X)
    N = (1 / math.pi) * ((math.pi / 2 + b + 0.5 * math.sin(2 * b)) - 1j * math.cos(b) ** 2)  # eq. 17, k = 1
    kp, ki, kd, lam, mu = (list(p) + [1.0, 1.0])[:5]

    def pw(a):
        return w**a * cmath.exp(1j * a * math.pi / 2)

    return G * (kp + ki * pw(-lam) + kd * pw(mu)) * N


def _check_independent(p, pm, A_N=None, B_D=None):
    T = _T_independent(p, 1.0)
    assert abs(math.degrees(cmath.phase(T)) + 180 - pm) < 0.5  # eq. 60 within 0.5 deg
    assert abs(abs(T) - 1) < 0.01  # eq. 61 within 1 %
    if A_N is not None:
        Tt = _T_independent(p, 10.0)
        assert 20 * math.log10(abs(Tt / (1 + Tt))) <= A_N + 0.01  # eq. 63 at w_t = 10
    if B_D is not None:
        Ts = _T_independent(p, 1e-3)
        assert 20 * math.log10(abs(1 / (1 + Ts))) <= B_D + 0.01  # eq. 64 at w_s = 1e-3
    h = 1e-4
    ph = np.unwrap([cmath.phase(_T_independent(p, 1 + d)) for d in (-h, 0, h)])
    return (ph[2] - ph[0]) / (2 * h)


@pytest.mark.parametrize("pm", [60.0, 65.0, 70.0])
@pytest.mark.parametrize("objective", ["paper", "flat"])
def test_pid_designs_verified_independently(pm, objective):
    """Tables 11-13 problems (w_c = 1, phi_m = 60/65/70), started from Table 11's first guess."""
    spec = LoopSpec(phase_margin_deg=pm)
    r = design(spec, "pid", REF["table11"]["initial"][0], PID_BOUNDS, objective)
    assert r["converged"]
    slope = _check_independent(r["params"], pm)
    assert slope == pytest.approx(r["evaluation"]["phase_slope"], abs=1e-4)
    assert all(0 <= v <= 75 for v in r["params"])


@pytest.mark.parametrize("objective", ["paper", "flat"])
def test_fopid_design_verified_independently(objective):
    """Table 16 problem (phi_m = 70, A_N = -10 dB at 10 rad/s, B_D = -20 dB at 1e-3 rad/s), third guess."""
    spec = LoopSpec(phase_margin_deg=70.0, A_N_dB=-10.0, B_D_dB=-20.0)
    r = design(spec, "fopid", REF["table16"]["initial"][2], FOPID_BOUNDS, objective)
    assert r["converged"]
    slope = _check_independent(r["params"], 70.0, A_N=-10.0, B_D=-20.0)
    if objective == "flat":
        assert abs(slope) < 1e-3  # eq. 62 met
    assert slope == pytest.approx(r["evaluation"]["phase_slope"], abs=1e-4)


@pytest.mark.parametrize(
    "table,row,printed",
    [
        ("table11", 0, -0.5276),  # Table 11 row 1
        ("table11", 4, -0.40978),  # Table 11 row 5 (eq. 71)
        ("table12", 0, -0.3779),  # Table 12 row 1
        ("table13", 1, -0.3799),  # Table 13 row 2
    ],
)
def test_paper_objective_is_signed_eq70(table, row, printed):
    """The printed objective is eq. 70 = -dArgT/dw at w_c (independent of X, eq. 69 footnote)."""
    spec = LoopSpec(phase_margin_deg=REF[table]["phase_margin_deg"])
    ev = evaluate(spec, "pid", REF[table]["converged"][row])
    assert ev["objective_paper"] == pytest.approx(printed, abs=2e-3)


@pytest.mark.parametrize(
    "table,row,printed",
    [
        ("table14", 0, -0.1505),  # Table 14 column 1
        ("table14", 1, -1.4905),  # Table 14 column 2
        ("table14", 2, -0.0693),  # Table 14 column 3
        ("table16", 2, 0.0087),  # Table 16 column 3 (eq. 81)
    ],
)
def test_paper_objective_is_signed_eq78(table, row, printed):
    """Eq. 78 is also -dArgT/dw at w_c: the FOPID tables' printed objectives come out of our slope."""
    spec = LoopSpec(phase_margin_deg=REF[table]["phase_margin_deg"], A_N_dB=-10.0, B_D_dB=-20.0)
    ev = evaluate(spec, "fopid", REF[table]["converged"][row])
    assert ev["objective_paper"] == pytest.approx(printed, abs=2e-3)


def test_paper_fopid_rows_miss_the_crossover():
    """No printed row of Tables 14-16 has |T(jw_c)| within 1 % of 1 at X = 0.1794 (we find 1.37-2.14)."""
    for table in ("table14", "table15", "table16"):
        spec = LoopSpec(phase_margin_deg=REF[table]["phase_margin_deg"], A_N_dB=-10.0, B_D_dB=-20.0)
        for p in REF[table]["converged"]:
            assert abs(evaluate(spec, "fopid", p)["gain_residual"]) > 0.3


def test_eq71_violates_the_phase_margin_at_any_design_amplitude():
    """Eq. 71 (Table 11 row 5) misses phi_m = 60 deg by > 5 deg for every X from 1.2 H to 20 H."""
    for X in np.geomspace(0.06, 1.0, 25):
        ev = evaluate(LoopSpec(design_X=float(X)), "pid", REF["table11"]["converged"][4])
        assert ev["phase_margin_deg"] < 55.0


def test_table11_first_row_nearly_feasible():
    """Table 11 row 1 (K_P 9.5059, K_I 34.4001, K_D 75) meets eqs. 60-61 at X = 0.1794 to 0.3 deg / 0.5 %:
    evidence that the paper's N(X) was evaluated near the Fig. 1 amplitude."""
    ev = evaluate(LoopSpec(), "pid", REF["table11"]["converged"][0])
    assert abs(ev["phase_residual_deg"]) < 0.3 and abs(ev["gain_residual"]) < 0.005


def test_configs_load():
    for name in ("loopshape_pid", "loopshape_fopid"):
        cfg = load_config(f"configs/{name}.yaml")
        assert cfg.study == "loop_shaping"


def test_runner_quick(tmp_path):
    cfg = load_config("configs/loopshape_pid.yaml")
    raw = dict(cfg.raw)
    raw["loop_shaping"] = dict(
        raw["loop_shaping"],
        tables=[{"name": "table11", "phase_margin": 60}],
        zero_input_t_final=100,
        step_t_final=30,
        objectives=["flat"],
    )
    summary = run_loop_shaping(config_from_dict(raw), tmp_path, quick=True).summary
    assert (tmp_path / "table11.csv").exists()
    assert summary["tables"]["table11"]["paper_rows_feasible"] == 0
    assert summary["tables"]["table11"]["our_rows_converged"] == 5


def test_table17_loop_shaping_pid(tmp_path):
    """Table 17, loop-shaping PID column (eq. 71): Tr 2.1361 s, Ts 3.4819 s, Tp 5.11 s in the Fig. 13 loop."""
    raw = dict(load_config("configs/table17.yaml").raw)
    entries = raw["loop_shaping"]["table17"]
    raw["loop_shaping"] = dict(raw["loop_shaping"], table17=entries[:4], table17_t_final=60)
    rows = run_loop_shaping(config_from_dict(raw), tmp_path).summary["table17"]
    eq71 = rows[3]
    assert eq71["paper_column"] == "pid_loop_shaping"
    assert eq71["rise_time_s"] == pytest.approx(2.1361, rel=0.02)
    assert eq71["settling_time_s"] == pytest.approx(3.4819, rel=0.02)
    assert eq71["peak_time_s"] == pytest.approx(5.11, rel=0.02)
    assert (tmp_path / "table17.csv").exists()


def test_loop_margins_exact():
    """Margins of the linear loop (backlash removed) for eq. 71 (Table 11 row 5): the crossover found has
    |L| = 1 and the stated phase; adding the delay margin to L = 0.01 s puts the loop at PM = 0."""
    from fopidlab.analysis.describing import loop_gain_for
    from fopidlab.analysis.loopshape import loop_margins
    from fopidlab.models.controllers import PID
    from fopidlab.models.plants import DcMotorPlant

    pid = PID(kp=56.3399, ki=0.005, kd=74.9992, N_F=1000, derivative_on="measurement")  # eq. 71
    m = loop_margins(loop_gain_for(DcMotorPlant(delay=0.01), pid))
    Lc = complex(loop_gain_for(DcMotorPlant(delay=0.01), pid)(np.array([m["wc"]]))[0])
    assert abs(Lc) == pytest.approx(1.0, abs=1e-9)
    assert 180 + math.degrees(cmath.phase(Lc)) == pytest.approx(m["phase_margin_deg"], abs=1e-9)
    m2 = loop_margins(loop_gain_for(DcMotorPlant(delay=0.01 + m["delay_margin_s"]), pid))
    assert m2["phase_margin_deg"] == pytest.approx(0.0, abs=1e-6)
