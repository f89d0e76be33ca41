"""Limit cycles by the describing function (fopidlab.analysis.describing); Tables 2-4 as a sweep of
``study: analyze`` (configs/limit_cycle.yaml) are tested in tests/test_sweep.py.

References:
* [DP24] Dakua & Pati (2024), Int. J. Automotive Sci. Tech. 8(4): sec. 4, Table 2 (X0 = 0.1794, w0 = 0.1512
  analytical; 0.1774, 0.1520 graphical; 0.1770, 0.1510 simulated), Tables 3-4, Fig. 25 (quench claim).
  Transcribed in fopidlab/reference/dakua_pati_tables.json.
* [A75] Atherton, Nonlinear Control Engineering (1975) / [GVV68] Gelb & Vander Velde (1968): Loeb's criterion.
* python-control 0.10 (control.describing_function_response) as an independent implementation on rational
  loops (Pade delay); the cases below show where it and ours agree and where it duplicates or invents.
"""

from __future__ import annotations

# python-control (and the matplotlib.pyplot it imports, ~2 s) is imported in the tests that use it, not
# here: every pytest-xdist worker imports every test module at collection
import json
import warnings

import numpy as np
import pytest
import scipy.optimize
from conftest import REPO
from hypothesis import given, settings
from hypothesis import strategies as st

from fopidlab.analysis.describing import (
    find_limit_cycles,
    graphical_limit_cycles,
    loop_gain_for,
    simulated_limit_cycle,
    simulated_limit_cycles,
)
from fopidlab.models.controllers import FOPID, PID
from fopidlab.models.fractional import exact_power_response
from fopidlab.models.nonlinearities import Backlash, Saturation
from fopidlab.models.plants import DcMotorPlant, TransferFunctionPlant
from fopidlab.sim.engine import Loop

# module-scoped fixtures: under pytest-xdist (`make test`: -n 2 --dist loadgroup) the module stays on one
# worker, so they are built once
pytestmark = pytest.mark.xdist_group("test_describing")

REF = json.loads((REPO / "fopidlab" / "reference" / "dakua_pati_tables.json").read_text())
H0 = 0.05
XR = (H0 * (1 + 1e-9), 1000 * H0)
WR = (1e-4, 1e4)

PID58 = PID(kp=72.69, ki=0.0, kd=74.997, N_F=1000, derivative_on="measurement")
PID71 = PID(kp=56.3399, ki=0.005, kd=74.9992, N_F=1000, derivative_on="measurement")
FOPID59 = FOPID(kp=3.8581, ki=0.6937, kd=75.0, lam=0.0058, mu=0.9998, N_F=1000)
FOPID81 = FOPID(kp=3.8273, ki=0.7578, kd=73.9489, lam=0.0001, mu=0.9998, N_F=1000)


def stable_cycle(cycles):
    st_ = [c for c in cycles if c.stable]
    assert len(st_) == 1, cycles
    return st_[0]


def paper(table, key=None, value=None, method=None):
    rows = REF[table]["rows"]
    for r in rows:
        if (method is None or r.get("method") == method) and (key is None or r[key] == value):
            return r
    raise KeyError((table, key, value, method))


# --------------------------------------------------------------------------------------------------------
# Table 2 [DP24]
# --------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fig1():
    L = loop_gain_for(DcMotorPlant())
    nl = Backlash(H0, 1.0)
    return (
        L,
        nl,
        find_limit_cycles(L, nl, X_range=XR, w_range=WR),
        graphical_limit_cycles(L, nl, X_range=XR, w_range=WR),
    )


def test_table02_analytical(fig1):
    """Table 2, analytical: X0 = 0.1794, w0 = 0.1512 rad/s, within +-0.0005 (exact delay, no Pade)."""
    _, _, cycles, _ = fig1
    c = stable_cycle(cycles)
    p = paper("table02", method="analytical")
    assert abs(c.X - p["amplitude"]) <= 5e-4 and abs(c.w - p["frequency_rad_s"]) <= 5e-4
    assert c.residual < 1e-12
    # eq. 36: the intersection the paper read off Fig. 4, G(jw0) = -1.17 - 0.39 j
    assert c.point == pytest.approx(complex(-1.17, -0.39), abs=0.005)
    # every solution in the box: also an unstable cycle just above the play, where the Nyquist curve's
    # low-frequency asymptote (Re -> -11.6) meets the far tail of the locus (X -> H+)
    unstable = [x for x in cycles if not x.stable]
    assert len(cycles) == 2 and len(unstable) == 1
    assert unstable[0].X / H0 == pytest.approx(1.0085, abs=1e-4) and unstable[0].w == pytest.approx(
        0.006229, rel=1e-3
    )


def test_table02_graphical_within_1pct_of_analytical(fig1):
    _, _, cycles, graph = fig1
    assert len(graph) == len(cycles)
    for a, g in zip(cycles, graph, strict=True):
        assert g.X == pytest.approx(a.X, rel=0.01) and g.w == pytest.approx(a.w, rel=0.01)
        assert g.stable == a.stable
    # and it is in fact far better than 1 % (adaptively refined polylines): 1e-5
    g = stable_cycle(graph)
    assert g.X == pytest.approx(0.1793622, rel=1e-5)


def test_table02_simulation_within_1p5pct():
    """Table 2, digital simulation: 0.1770, 0.1510 rad/s; ours (dt 1 ms, 1500 s, last third) within 1.5 %."""
    sim = simulated_limit_cycle(Loop(DcMotorPlant(), nonlinearities=[Backlash(H0)]), t_final=1500.0, dt=1e-3)
    p = paper("table02", method="simulation")
    assert sim.settled and sim.oscillating, sim.message
    assert sim.amplitude == pytest.approx(p["amplitude"], rel=0.015)
    assert sim.frequency == pytest.approx(p["frequency_rad_s"], rel=0.015)
    assert sim.amplitude == pytest.approx(0.17621, abs=1e-4) and sim.frequency == pytest.approx(
        0.15042, abs=1e-4
    )


def test_simulation_not_settled_says_so():
    """300 s is not enough (the cycle needs ~500 s from y(0) = 1): a clear message, no amplitude claimed."""
    loop = Loop(DcMotorPlant(), nonlinearities=[Backlash(H0)])
    sim = simulated_limit_cycle(loop, t_final=300.0, dt=5e-3, settle_fraction=0.3)
    assert not sim.settled and not sim.oscillating
    assert "not settled" in sim.message and "decays" in sim.message and "t_final" in sim.message
    short = simulated_limit_cycle(loop, t_final=300.0, dt=5e-3, settle_fraction=0.5)
    assert not short.oscillating and "3 full period(s)" in short.message and "quenched" not in short.message


# --------------------------------------------------------------------------------------------------------
# Tables 3 and 4: all three methods for every case
# --------------------------------------------------------------------------------------------------------


def test_table03_04_all_methods():
    """Every case of Tables 3-4 has one stable cycle by each method; graphical within 1 % of analytical,
    simulation within 2 % (amplitude, the describing function's harmonic error) and 1 % (frequency) of it, and
    everything within 4 % of the paper (the differences above 2 % are explained in comparison.md)."""
    cases = [("table03", "delay_s", L, L, H0) for L in (0.01, 0.1, 0.5)]
    cases += [("table04", "H", H, 0.01, H) for H in (0.005, 0.05, 0.25)]
    for table, key, value, delay, H in cases:
        plant = DcMotorPlant(delay=delay)
        L = loop_gain_for(plant)
        xr = (H * (1 + 1e-9), 1000 * H)
        a = stable_cycle(find_limit_cycles(L, Backlash(H), X_range=xr, w_range=WR))
        g = stable_cycle(graphical_limit_cycles(L, Backlash(H), X_range=xr, w_range=WR))
        s = simulated_limit_cycle(Loop(plant, nonlinearities=[Backlash(H)]), t_final=1500.0, dt=5e-3)
        assert s.settled, (table, value, s.message)
        assert g.X == pytest.approx(a.X, rel=0.01) and g.w == pytest.approx(a.w, rel=0.01)
        assert s.amplitude == pytest.approx(a.X, rel=0.02) and s.frequency == pytest.approx(a.w, rel=0.01)
        p = paper(table, key, value)
        for x, w in ((a.X, a.w), (s.amplitude, s.frequency)):
            assert x == pytest.approx(p["amplitude"], rel=0.04), (table, value)
            assert w == pytest.approx(p["frequency_rad_s"], rel=0.04), (table, value)


def test_simulation_dt_converged():
    """dt = 5 ms (used by the tests and --quick) gives the dt = 1 ms cycle to 1e-6 for L = 0.5 s."""
    loop = Loop(DcMotorPlant(delay=0.5), nonlinearities=[Backlash(H0)])
    a = simulated_limit_cycle(loop, t_final=1500.0, dt=1e-3)
    b = simulated_limit_cycle(loop, t_final=1500.0, dt=5e-3)
    assert b.amplitude == pytest.approx(a.amplitude, rel=1e-5) and b.frequency == pytest.approx(
        a.frequency, rel=1e-5
    )


# --------------------------------------------------------------------------------------------------------
# properties
# --------------------------------------------------------------------------------------------------------


@settings(max_examples=8, deadline=None)
@given(H=st.floats(min_value=1e-3, max_value=10.0), delay=st.sampled_from([0.0, 0.01, 0.3]))
def test_amplitude_scales_linearly_with_H(H, delay):
    """N depends on H/X only, so every cycle's X is proportional to H and its frequency does not move."""
    L = loop_gain_for(DcMotorPlant(delay=delay))
    ref = find_limit_cycles(L, Backlash(H0), X_range=XR, w_range=WR)
    got = find_limit_cycles(L, Backlash(H), X_range=(H * (1 + 1e-9), 1000 * H), w_range=WR)
    assert len(got) == len(ref) == 2
    for r, c in zip(ref, got, strict=True):
        assert c.X / H == pytest.approx(r.X / H0, rel=1e-9)
        assert c.w == pytest.approx(r.w, rel=1e-10) and c.stable == r.stable


def test_simulated_amplitude_scales_with_H():
    """The play operator and the linear plant are positively homogeneous: the settled cycle scales with H
    exactly (one population simulation, H per candidate)."""
    Hs = np.array([0.005, 0.05, 0.25])
    nlp = np.zeros((1, 3, 4))
    nlp[0, :, 0], nlp[0, :, 1] = Hs, 1.0
    sims, _ = simulated_limit_cycles(
        Loop(DcMotorPlant(), nonlinearities=[Backlash(H0)]), nl_params=nlp, dt=5e-3
    )
    for H, s in zip(Hs, sims, strict=True):
        assert s.amplitude / H == pytest.approx(sims[1].amplitude / H0, rel=1e-5)
        assert s.frequency == pytest.approx(sims[1].frequency, rel=1e-5)


@settings(max_examples=10, deadline=None)
@given(
    k=st.floats(min_value=0.1, max_value=100.0),
    a=st.floats(min_value=0.05, max_value=20.0),
    b=st.floats(min_value=0.05, max_value=20.0),
)
def test_loop_that_misses_the_locus_returns_no_cycle(k, a, b):
    """Nyquist curves that cannot meet the locus give []: a second-order lag k/((s+a)(s+b)) (phase above
    -180 deg) never meets the saturation locus (-inf, -1]; a first-order lag k/(s+a) (fourth quadrant) never
    meets the backlash locus (open third quadrant). A second-order lag can meet the backlash locus, and does
    where the DF says so (checked against the harmonic balance residual)."""
    lag2 = loop_gain_for(TransferFunctionPlant([k], list(np.polymul([1, a], [1, b]))))
    lag1 = loop_gain_for(TransferFunctionPlant([k], [1, a]))
    sat = Saturation(limit=1.0)
    for L, nl, xr in ((lag2, sat, (1e-3, 1e3)), (lag1, sat, (1e-3, 1e3)), (lag1, Backlash(H0), XR)):
        assert find_limit_cycles(L, nl, X_range=xr, w_range=WR) == []
        assert graphical_limit_cycles(L, nl, X_range=xr, w_range=WR, n_w=300, n_X=100) == []
    for c in find_limit_cycles(lag2, Backlash(H0), X_range=XR, w_range=WR):
        assert abs(1 + Backlash(H0).describing_function(c.X) * lag2(c.w)) < 1e-9


# --------------------------------------------------------------------------------------------------------
# Loeb's criterion: one stable and one unstable cycle
# --------------------------------------------------------------------------------------------------------

# A conditionally stable loop: the phase of 50 (2s+1)^2 / (s^3 (s/20+1)^2) rises from -270 deg above -180 deg
# and falls back, so the Nyquist curve crosses the saturation locus (-inf, -1] twice.
COND = TransferFunctionPlant(
    list(50.0 * np.polymul([2.0, 1.0], [2.0, 1.0])),
    list(np.polymul([1, 0, 0, 0], np.polymul([0.05, 1], [0.05, 1]))),
)


def test_loeb_one_stable_one_unstable():
    L = loop_gain_for(COND)
    sat = Saturation(limit=1.0)
    cycles = find_limit_cycles(L, sat, X_range=(1e-3, 1e5), w_range=(1e-3, 1e3))
    assert [c.stable for c in cycles] == [False, True]  # sorted by frequency
    low, high = cycles
    assert low.X == pytest.approx(917.30, rel=1e-4) and low.w == pytest.approx(0.52707, rel=1e-4)
    assert high.X == pytest.approx(7.0454, rel=1e-4) and high.w == pytest.approx(18.973, rel=1e-4)
    assert "unstable" in low.criterion and "stable" in high.criterion
    graph = graphical_limit_cycles(L, sat, X_range=(1e-3, 1e5), w_range=(1e-3, 1e3))
    assert [c.stable for c in graph] == [False, True]
    # the simulation agrees: a small start grows into the stable cycle, a start inside the unstable cycle's
    # amplitude converges to it too, a start beyond it diverges
    loop = Loop(COND, nonlinearities=[sat])
    small = simulated_limit_cycle(loop, t_final=200.0, dt=1e-3, initial_output=0.01, settle_fraction=0.5)
    assert small.oscillating and small.amplitude == pytest.approx(high.X, rel=0.1)
    assert small.frequency == pytest.approx(high.w, rel=0.05)
    inside = simulated_limit_cycle(loop, t_final=200.0, dt=1e-3, initial_output=600.0, settle_fraction=0.5)
    assert inside.oscillating and inside.amplitude == pytest.approx(small.amplitude, rel=1e-3)
    beyond = simulated_limit_cycle(loop, t_final=200.0, dt=1e-3, initial_output=3000.0, settle_fraction=0.5)
    assert not beyond.oscillating and "diverged" in beyond.message


def test_loeb_backlash_fig1(fig1):
    """The Fig. 1 cycle the paper reports is stable (its simulation oscillates); the near-play one is not."""
    _, _, cycles, _ = fig1
    assert cycles[1].stable and cycles[1].loeb_sine > 0.5
    assert not cycles[0].stable and cycles[0].loeb_sine < 0


# --------------------------------------------------------------------------------------------------------
# controllers: loop gains and the quench (section 5, Fig. 25)
# --------------------------------------------------------------------------------------------------------


def test_loop_gain_for_controllers():
    plant = DcMotorPlant()
    w = np.geomspace(1e-2, 1e2, 50)
    G = plant.freq_response(w)
    s = 1j * w
    pid = PID71.kp + PID71.ki / s + PID71.kd * PID71.N_F * s / (s + PID71.N_F)
    np.testing.assert_allclose(loop_gain_for(plant, PID71)(w), pid * G, rtol=1e-10)
    smu = exact_power_response(0.9998, w)
    fo = 3.8581 + 0.6937 * exact_power_response(-0.0058, w) + 75.0 * smu * 1000 / (smu + 1000)
    np.testing.assert_allclose(loop_gain_for(plant, FOPID59, exact_fractional=True)(w), fo * G, rtol=1e-12)
    # the Oustaloup realization (N = 5, band [1e-3, 1e3]) follows the exact powers to 2 % up to 10 rad/s (its
    # filtered derivative departs by ~10 % at 100 rad/s, where |L| << 1 and no cycle can be)
    ous = loop_gain_for(plant, FOPID59, exact_fractional=False)(w)
    np.testing.assert_allclose(ous[w <= 10], (fo * G)[w <= 10], rtol=0.02)


@pytest.mark.parametrize("ctrl", [FOPID59, FOPID81], ids=["eq59", "eq81"])
def test_fopid_quench_predicted_and_simulated(ctrl):
    """Fig. 25 for the FOPIDs: no intersection with the exact s^alpha nor with the Oustaloup realization, and
    the simulated zero-input response (Oustaloup realization) shows no sustained oscillation."""
    plant = DcMotorPlant()
    for exact in (True, False):
        L = loop_gain_for(plant, ctrl, exact_fractional=exact)
        assert find_limit_cycles(L, Backlash(H0), X_range=XR, w_range=WR) == []
        assert graphical_limit_cycles(L, Backlash(H0), X_range=XR, w_range=WR) == []
    sim = simulated_limit_cycle(Loop(plant, ctrl, [Backlash(H0)]), t_final=1500.0, dt=1e-3)
    assert not sim.oscillating and "quenched" in sim.message
    assert sim.residual_oscillation < 1e-4


@pytest.mark.parametrize("ctrl", [PID58, PID71], ids=["eq58", "eq71"])
def test_pid_quench_claim_does_not_hold(ctrl):
    """Fig. 25 claims no intersection for the PIDs too. With the loop gain C(jw)G(jw) that the backlash sees
    (between controller and plant, Fig. 13) the Nyquist curve does cross the locus at X ~ 1.3-1.4 H; the
    simulation confirms a small sustained oscillation (output amplitude < 1e-3 rad, invisible at the scale
    of the paper's figures). The DF misses the frequency by 15-20 % here: C G filters the third harmonic
    less well (|L(3jw)|/|L(jw)| ~ 0.26 against 0.12 for Fig. 1)."""
    plant = DcMotorPlant()
    c = stable_cycle(find_limit_cycles(loop_gain_for(plant, ctrl), Backlash(H0), X_range=XR, w_range=WR))
    assert 1.3 < c.X / H0 < 1.4 and 0.8 < c.w < 1.1
    sim = simulated_limit_cycle(
        Loop(plant, ctrl, [Backlash(H0)]), t_final=300.0, dt=1e-3, settle_fraction=0.5
    )
    assert sim.oscillating, sim.message
    assert sim.amplitude == pytest.approx(c.X, rel=0.06)
    assert sim.frequency == pytest.approx(c.w, rel=0.2)
    assert 5e-4 < sim.output_amplitude < 1e-3


# --------------------------------------------------------------------------------------------------------
# python-control cross-check (rational loops, Pade delay)
# --------------------------------------------------------------------------------------------------------


def _ct_loop(controller=None, pade_order=3):
    import control
    num, den = DcMotorPlant().transfer_function()
    G = control.tf(num, den) * control.tf(*control.pade(0.01, pade_order))
    if controller is None:
        return G
    m = controller.population_modes(controller.theta()[None, :]).row(0)
    C = control.tf([m.d_e + m.d_y], [1])
    for p, c in zip(m.poles, m.c, strict=True):
        if abs(p.imag) < 1e-12:
            C = C + control.tf([c.real], [1, -p.real])
        else:  # Re(c/(s-p)) for a pair: (Re(c) s - Re(c conj(p))) / (s^2 - 2 Re(p) s + |p|^2)
            C = C + control.tf([c.real, -(c * np.conj(p)).real], [1, -2 * p.real, abs(p) ** 2])
    return C * G


def _ours(sys):
    return lambda w: sys(1j * np.asarray(w, dtype=float))


def _theirs(sys, F, A, omega=None):
    import control
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [
            tuple(map(float, x))
            for x in control.describing_function_response(sys, F, A, omega=omega).intersections
        ]


def test_python_control_same_crossing_on_pade_loop():
    """Fig. 1 loop with a 3rd-order Pade delay: both find the Table 2 cycle (python-control to its minimize
    tolerance, ~1e-6), and ours with the Pade delay equals ours with the exact delay to 1e-7 (L = 0.01 s)."""
    import control
    G = _ct_loop()
    F = control.friction_backlash_nonlinearity(2 * H0)  # python-control's b is the full play width, 2 H
    A = np.geomspace(0.0505, 2.0, 120)  # above the near-play cycle: one crossing in this box
    theirs = _theirs(G, F, A)
    ours = find_limit_cycles(_ours(G), Backlash(H0), X_range=(A[0], A[-1]), w_range=WR)
    assert len(theirs) == len(ours) == 1
    assert theirs[0][0] == pytest.approx(ours[0].X, rel=1e-5) and theirs[0][1] == pytest.approx(
        ours[0].w, rel=1e-5
    )
    exact = stable_cycle(
        find_limit_cycles(loop_gain_for(DcMotorPlant()), Backlash(H0), X_range=XR, w_range=WR)
    )
    assert ours[0].X == pytest.approx(exact.X, rel=1e-7) and ours[0].w == pytest.approx(exact.w, rel=1e-7)


def test_python_control_duplicates_a_crossing():
    """4/(s(s+1)^2) with saturation crosses the locus at w = 1 exactly (G(j) = -2, N(X) = 1/2). With a
    frequency grid that contains w = 1 (logspace(-2, 2, 401)) python-control reports the crossing twice (a
    shared Nyquist vertex counts on both segments) and only to ~1e-5; ours reports it once, to round-off."""
    import control
    G = control.tf([4], [1, 2, 1, 0])
    theirs = _theirs(
        G, control.saturation_nonlinearity(1), np.linspace(1, 5, 41), omega=np.logspace(-2, 2, 401)
    )
    assert len(theirs) == 2 and theirs[0] == pytest.approx(theirs[1], rel=1e-12)
    X_exact = scipy.optimize.brentq(
        lambda X: Saturation(limit=1.0).describing_function(X).real - 0.5, 1.0, 10.0
    )
    (ours,) = find_limit_cycles(_ours(G), Saturation(limit=1.0), X_range=(1e-3, 1e3), w_range=(1e-3, 1e3))
    assert ours.w == pytest.approx(1.0, abs=1e-12) and ours.X == pytest.approx(X_exact, rel=1e-12)
    assert abs(theirs[0][1] - 1.0) > 1e-7  # theirs: minimize's tolerance
    (g,) = graphical_limit_cycles(_ours(G), Saturation(limit=1.0), X_range=(1e-3, 1e3), w_range=(1e-3, 1e3))
    assert g.X == pytest.approx(X_exact, rel=1e-4)


def test_python_control_invents_crossings_where_none_exist():
    """The quenching FOPID (eq. 59, Oustaloup realization, Pade delay) misses the locus. With the amplitude
    grid linspace(0.0501, 2, 200) python-control's chords of the locus near X -> H cut across the Nyquist
    curve: it reports crossings, which its refinement then drives to negative amplitudes. Ours: none."""
    import control
    sys = _ct_loop(FOPID59)
    F = control.friction_backlash_nonlinearity(2 * H0)
    theirs = _theirs(sys, F, np.linspace(0.0501, 2.0, 200))
    assert len(theirs) >= 1 and all(a < 0 for a, _ in theirs)  # not a solution of 1 + N L = 0
    assert find_limit_cycles(_ours(sys), Backlash(H0), X_range=XR, w_range=WR) == []
    assert graphical_limit_cycles(_ours(sys), Backlash(H0), X_range=XR, w_range=WR) == []
    # and on the Fig. 1 loop the same grid turns the real near-play cycle into a negative amplitude, while
    # ours finds it (X = 1.0085 H, w = 0.00623 rad/s) with a residual at round-off
    G = _ct_loop()
    theirs = _theirs(G, F, np.linspace(0.0501, 2.0, 200))
    assert any(a < 0 for a, _ in theirs)
    ours = find_limit_cycles(_ours(G), Backlash(H0), X_range=XR, w_range=WR)
    assert ours[0].X / H0 == pytest.approx(1.0085, abs=1e-4) and ours[0].residual < 1e-10


def _all_pairs_intersections(A: np.ndarray, B: np.ndarray) -> list[tuple[int, float, int, float]]:
    """Every segment of A against every segment of B, one pair at a time: the reference for the pruned
    search (the same formulas for s and t; the half-open [0, 1), the last vertex of each curve closed)."""
    out = []
    for i in range(A.size - 1):
        a0, da = A[i], A[i + 1] - A[i]
        if not (np.isfinite(a0) and np.isfinite(da)):
            continue
        for j in range(B.size - 1):
            b0, db = B[j], B[j + 1] - B[j]
            if not (np.isfinite(b0) and np.isfinite(B[j + 1])):
                continue
            det = da.real * db.imag - da.imag * db.real
            if det == 0:
                continue
            r = b0 - a0
            s = (r.real * db.imag - r.imag * db.real) / det
            t = (r.real * da.imag - r.imag * da.real) / det
            s_ok = 0 <= s < 1 or (i == A.size - 2 and s == 1)
            if s_ok and (0 <= t < 1 or (j == B.size - 2 and t == 1)):
                out.append((i, float(s), j, float(t)))
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_pruned_segment_intersections_are_the_all_pairs_ones(seed):
    """describing._segment_intersections skips the pairs whose bounding boxes are apart (and A's segments
    inside the disk B never enters): the same hits, bits and order as testing every pair, also with
    non-finite vertices and with the curves meeting at a vertex."""
    from fopidlab.analysis.describing import _segment_intersections

    rng = np.random.default_rng(seed)
    A = np.cumsum(rng.normal(size=500) + 1j * rng.normal(size=500))
    B = np.cumsum(rng.normal(size=60) + 1j * rng.normal(size=60))
    A[rng.integers(0, A.size, 3)] = np.nan
    B[rng.integers(0, B.size, 2)] = np.inf
    B[30] = A[250]  # a shared vertex
    with np.errstate(invalid="ignore"):
        got = _segment_intersections(A, B, chunk=32)
    want = _all_pairs_intersections(A, B)
    assert len(want) > 10
    assert got == want
