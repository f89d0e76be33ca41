"""``fopidlab analyze CONFIG --json`` on four user loops that are not the papers', through the command line,
checked against calculations that share no code with fopidlab (issue 11, acceptance):

(a) FOPDT 2 e^{-0.5 s}/(10 s + 1) + relay with hysteresis + PI;
(b) third-order plant e^{-0.1 s}/(s (2 s + 1)(0.5 s + 1)) + backlash + FOPID (ki = 0: a PD^mu);
(c) the FOPDT + saturation + PID;
(d) the FOPDT + a discrete FOPID (T = 0.1 s, the dead time five samples).

Oracles:
* [NP] the loop's frequency response written out with numpy: exact e^{-j w L}, exact (j w)^alpha;
* [PC] python-control 0.10 ``stability_margins``: on [NP] as frequency-response data (mag, phase, omega) for
  the continuous loops (its own crossing search and interpolation), with its 'poly' method on
  C(z) G(z) z^-5 for the sampled loop, G(z) from ``control.sample_system`` (an independent ZOH);
* delay margin = PM / w_c (PM in rad), Ms = max |1/(1 + L)|, Mt = max |L/(1 + L)| on a dense grid of [NP];
* [CF] the relay with hysteresis's closed-form describing function (Atherton 1975)
  N = 4M/(pi X) (sqrt(1 - (h/X)^2) - j h/X): the cycle is where Im L(jw) = -pi h/(4M), solved by brentq;
* [HB] the backlash's first harmonic computed here from the play operator's steady response to X sin(theta)
  (piecewise closed form, trapezoid quadrature), and the harmonic balance L(jw) N(X) = -1 solved by
  scipy's fsolve from a rough start of its own;
* the simulated cycle of the same run (its first harmonic), within the DF's own error: 8 % for the relay
  (its square wave's harmonics pass the FOPDT's single lag), 3 % for the backlash.
"""

from __future__ import annotations

# python-control (and the matplotlib.pyplot it imports, ~2 s) is imported in the tests that use it, not
# here: every pytest-xdist worker imports every test module at collection
import json
import math

import numpy as np
import pytest
import scipy.optimize
import yaml
from typer.testing import CliRunner

from fopidlab.cli import app

# module-scoped fixtures: under pytest-xdist (`make test`: -n 2 --dist loadgroup) the module stays on one
# worker, so they are built once
pytestmark = pytest.mark.xdist_group("test_user_loops_analyze")

runner = CliRunner()

K, TAU, LD = 2.0, 10.0, 0.5
FOPDT = {"type": "transfer_function", "num": [K], "den": [TAU, 1.0], "delay": LD}
THIRD = {"type": "transfer_function", "num": [1.0], "den": [1.0, 2.5, 1.0, 0.0], "delay": 0.1}

PI = {"type": "pid", "kp": 0.3, "ki": 0.05, "kd": 0.0}
RELAY = {"type": "relay", "M": 1.0, "hysteresis": 0.05}
FOPID = {"type": "fopid", "kp": 1.5, "ki": 0.0, "lam": 1.0, "kd": 0.3, "mu": 0.9, "N_F": 100.0}
PID = {"type": "pid", "kp": 3.0, "ki": 0.3, "kd": 1.0, "N_F": 20.0}
DFOPID = {"type": "discrete_fopid", "kp": 2.0, "ki": 0.3, "lam": 0.9, "kd": 0.5, "mu": 0.7, "T": 0.1, "M": 20}

LOOPS = {
    "a_relay_pi": {"plant": FOPDT, "nonlinearity": RELAY, "controller": PI,
                   "simulation": {"reference": "zero", "t_final": 120.0}},
    "b_backlash_fopid": {"plant": THIRD, "nonlinearity": {"type": "backlash", "H": 0.1}, "controller": FOPID,
                         "simulation": {"reference": "zero", "t_final": 100.0, "initial_output": 1.0}},
    "c_saturation_pid": {"plant": FOPDT, "nonlinearity": {"type": "saturation", "limit": 1.0},
                         "controller": PID, "simulation": {"t_final": 40.0}},
    "d_discrete_fopid": {"plant": FOPDT, "controller": DFOPID, "simulation": {"t_final": 40.0}},
}  # fmt: skip


#: the loops whose figures are drawn too: between them they run every line of
#: fopidlab/analysis/loop_analysis_plots.py that all four run (184 lines, traced with sys.settrace on
#: 2026-12-24), and the figures were ~3/4 of this module's CPU; the other two write no PNG
FIGURES = {"b_backlash_fopid", "c_saturation_pid"}


@pytest.fixture(scope="module")
def analyzed(tmp_path_factory):
    """Each loop's ``fopidlab analyze CONFIG --out DIR --json``, parsed (one run each for the module)."""
    out = {}
    for name, loop in LOOPS.items():
        folder = tmp_path_factory.mktemp(name)
        cfg = folder / f"{name}.yaml"
        doc = loop if name in FIGURES else {**loop, "study": "analyze", "analyze": {"figures": False}}
        cfg.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
        res = runner.invoke(app, ["analyze", str(cfg), "--out", str(folder / "out"), "--json"])
        assert res.exit_code == 0 and res.exception is None, res.output
        out[name] = json.loads(res.stdout)
        assert (folder / "out" / "analysis.json").is_file()
        pngs = {p.name for p in (folder / "out").glob("*.png")}
        drawn = {"bode.png", "nyquist.png", "step.png", "zero_input.png"} <= pngs
        assert drawn if name in FIGURES else not pngs, (name, pngs)
    return out


# --------------------------------------------------------------------------------------------------------
# [NP]: the loops written out
# --------------------------------------------------------------------------------------------------------


def G_fopdt(w):
    return K * np.exp(-1j * w * LD) / (1.0 + 1j * w * TAU)


def G_third(w):
    s = 1j * w
    return np.exp(-0.1 * s) / (s * (2.0 * s + 1.0) * (0.5 * s + 1.0))


def C_pid(c, w):
    s = 1j * w
    return c["kp"] + c["ki"] / s + c["kd"] * c["N_F"] * s / (s + c["N_F"])


def C_fopid(c, w):
    """kp + ki s^-lam + kd s^mu N_F/(s^mu + N_F) (no filter without N_F: the discrete FOPID's continuous
    form) with the exact (jw)^alpha = w^alpha e^{j alpha pi/2}."""
    p = lambda a: w**a * np.exp(1j * a * math.pi / 2)  # noqa: E731
    d = p(c["mu"]) if "N_F" not in c else p(c["mu"]) * c["N_F"] / (p(c["mu"]) + c["N_F"])
    return c["kp"] + c["ki"] * p(-c["lam"]) + c["kd"] * d


LOOP_GAINS = {
    "a_relay_pi": lambda w: C_pid({**PI, "N_F": 1e300}, w) * G_fopdt(w),
    "b_backlash_fopid": lambda w: C_fopid(FOPID, w) * G_third(w),
    "c_saturation_pid": lambda w: C_pid(PID, w) * G_fopdt(w),
    "d_discrete_fopid": lambda w: C_fopid(DFOPID, w) * G_fopdt(w),  # the continuous FOPID it approximates
}


def _margins(data, variant):
    (m,) = [m for m in data["margins"] if m["variant"] == variant]
    return m


def _check_against_python_control(m, L):
    """[PC] on [NP] over the variant's band: GM and its crossover, PM and its crossover, delay margin."""
    import control
    w = np.geomspace(m["w_min_rad_s"], m["w_max_rad_s"], 10_000)  # python-control's FRD cost grows ~n^2
    z = L(w)
    gm, pm, _sm, wpc, wgc, _ws = control.stability_margins((np.abs(z), np.degrees(np.angle(z)), w))
    assert m["gain_margin"] == pytest.approx(gm, rel=1e-4)  # python-control interpolates |L| (1e-4)
    assert m["phase_crossover_rad_s"] == pytest.approx(wpc, rel=1e-5)
    assert m["phase_margin_deg"] == pytest.approx(pm, abs=1e-3)
    assert m["gain_crossover_rad_s"] == pytest.approx(wgc, rel=1e-5)
    assert m["delay_margin_s"] == pytest.approx(math.radians(pm) / wgc, rel=1e-5)


def _check_peaks(m, L):
    """Ms, Mt against a 4 * 10^5-point grid of [NP] on the variant's band."""
    w = np.geomspace(m["w_min_rad_s"], m["w_max_rad_s"], 400_000)
    z = L(w)
    assert m["Ms"] == pytest.approx(np.max(np.abs(1.0 / (1.0 + z))), rel=1e-5)
    assert m["Mt"] == pytest.approx(np.max(np.abs(z / (1.0 + z))), rel=1e-5)


@pytest.mark.parametrize("name", ["a_relay_pi", "b_backlash_fopid", "c_saturation_pid"])
def test_continuous_loop_margins(analyzed, name):
    m = _margins(analyzed[name], "exact")
    _check_against_python_control(m, LOOP_GAINS[name])
    _check_peaks(m, LOOP_GAINS[name])


def test_discrete_loop_margins(analyzed):
    """The sampled loop against [PC] on C(z) G_zoh(z) z^-5 evaluated by python-control at z = e^{jwT} (the
    plant's feedthrough is zero), and the continuous FOPID it approximates against [PC] on [NP]. (Its 'poly'
    method is no oracle at this order: the 22-coefficient C(z) gives it spurious crossings, e.g. a "GM 4.17"
    at 1.258 rad/s where arg L = -135 deg.)"""
    import control

    from fopidlab.models.discrete import DiscreteFOPID

    data = analyzed["d_discrete_fopid"]
    T = DFOPID["T"]
    Gz = control.sample_system(control.tf([K], [TAU, 1.0]), T, method="zoh")
    delay = control.tf([1.0], [1.0, 0, 0, 0, 0, 0], T)  # z^-5: 0.5 s = 5 samples
    coeffs = DiscreteFOPID(**{k: v for k, v in DFOPID.items() if k != "type"}).coefficients(rounded=False)
    Cz = control.tf(coeffs, np.r_[1.0, -1.0, np.zeros(len(coeffs) - 2)], T)
    s = _margins(data, "sampled")
    assert s["w_max_rad_s"] <= math.pi / T
    loop = Cz * Gz * delay
    _check_against_python_control(s, lambda w: loop(np.exp(1j * w * T)))
    _check_peaks(s, lambda w: loop(np.exp(1j * w * T)))
    _check_against_python_control(_margins(data, "continuous"), LOOP_GAINS["d_discrete_fopid"])
    assert data["describing_function"]["method"] == "none" and data["limit_cycles"] == {}


# --------------------------------------------------------------------------------------------------------
# describing functions
# --------------------------------------------------------------------------------------------------------


def _stable(data, variant="exact"):
    cycles = [c for c in data["limit_cycles"][variant] if c["stable"]]
    assert len(cycles) == 1, data["limit_cycles"]
    return cycles[0]


def test_relay_pi_cycle_closed_form_and_simulation(analyzed):
    """[CF]: the cycle on the horizontal locus Im = -pi h/(4M), the first crossing below the real axis's
    -180 deg point; then the simulated cycle within 8 %."""
    data, L = analyzed["a_relay_pi"], LOOP_GAINS["a_relay_pi"]
    M, h = RELAY["M"], RELAY["hysteresis"]
    line = -math.pi * h / (4.0 * M)
    w = np.geomspace(0.2, 10.0, 20_000)
    f = L(w).imag - line
    i = int(np.flatnonzero(np.sign(f[:-1]) != np.sign(f[1:]))[0])
    w0 = scipy.optimize.brentq(lambda x: L(x).imag - line, w[i], w[i + 1], xtol=1e-14)
    X0 = math.hypot(4.0 * M * L(w0).real / math.pi, h)
    c = _stable(data)
    assert c["frequency_rad_s"] == pytest.approx(w0, rel=1e-7)
    assert c["amplitude"] == pytest.approx(X0, rel=1e-7)
    sim = data["simulation"]
    assert sim["oscillating"] and sim["settled"], sim["message"]
    assert sim["amplitude"] == pytest.approx(X0, rel=0.08)
    assert sim["frequency_rad_s"] == pytest.approx(w0, rel=0.08)
    (row,) = data["comparison"]
    assert abs(row["amplitude_diff_pct"]) < 8 and abs(row["frequency_diff_pct"]) < 8


def backlash_df(X, H, n=20_000):
    """[HB] first harmonic / X of the play operator's steady response to X sin(theta): rising half
    y = max(u - H, -X + H), falling half y = min(u + H, X - H)."""
    theta = np.linspace(-math.pi / 2, 3 * math.pi / 2, n + 1)
    u = X * np.sin(theta)
    rising = theta <= math.pi / 2
    y = np.where(rising, np.maximum(u - H, -X + H), np.minimum(u + H, X - H))
    b1 = np.trapezoid(y * np.sin(theta), theta) / math.pi
    a1 = np.trapezoid(y * np.cos(theta), theta) / math.pi
    return (b1 + 1j * a1) / X


def test_backlash_fopid_cycle_harmonic_balance_and_simulation(analyzed):
    """[HB] with the exact FOPID: L(jw) N(X) = -1 from the start (X, w) = (0.25, 0.6); the stable cycle
    matches to 1e-5, and the simulated cycle (exact s^alpha prediction) within 3 %."""
    data, L = analyzed["b_backlash_fopid"], LOOP_GAINS["b_backlash_fopid"]
    H = 0.1

    def balance(p):
        r = L(p[1]) * backlash_df(p[0], H) + 1.0
        return [r.real, r.imag]

    (X0, w0), info, ok, msg = scipy.optimize.fsolve(balance, [0.25, 0.6], full_output=True, xtol=1e-12)
    assert ok == 1, msg
    c = _stable(data)
    assert c["amplitude"] == pytest.approx(X0, rel=1e-5) and c["frequency_rad_s"] == pytest.approx(
        w0, rel=1e-5
    )
    sim = data["simulation"]
    assert sim["oscillating"] and sim["settled"], sim["message"]
    assert sim["amplitude"] == pytest.approx(X0, rel=0.03) and sim["frequency_rad_s"] == pytest.approx(
        w0, rel=0.03
    )
    assert data["describing_function"]["method"] == "analytic (backlash)"


def test_saturation_pid_honest_none(analyzed):
    """The saturation's locus -1/N is the real axis left of -1: every crossing of [NP] with the negative
    real axis lies right of -1 (GM > 1 at each), so there is no cycle, and the simulation is quenched."""
    data, L = analyzed["c_saturation_pid"], LOOP_GAINS["c_saturation_pid"]
    w = np.geomspace(1e-3, 300.0, 200_000)
    z = L(w)
    cross = np.flatnonzero((np.sign(z.imag[:-1]) != np.sign(z.imag[1:])) & (z.real[:-1] < 0))
    assert cross.size and np.all(z.real[cross] > -1.0)
    assert data["limit_cycles"] == {"exact": []}
    assert not data["simulation"]["oscillating"]
