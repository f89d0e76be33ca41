"""The closed-loop stability verdict (Nyquist on the exact loop, :mod:`fopidlab.analysis.nyquist`) against
independent computations: the roots of the closed-loop characteristic polynomial (rational loops, numpy),
Matignon's test (delay-free fractional loops, :mod:`fopidlab.analysis.stability`), the analytic stability
limits of two delayed loops, and a dense simulation (the engine, exact dead time) of delayed and fractional
loops; 40+ loops in all, stable and unstable, open-loop unstable plants among them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SB_TABLE2

from fopidlab.analysis.nyquist import closed_loop_verdict, continuous_verdict, sampled_verdict
from fopidlab.analysis.stability import _discrete_check, matignon
from fopidlab.models.controllers import FOPID, PID, NoController
from fopidlab.models.discrete import DiscreteFOPID
from fopidlab.models.plants import ArxPlant, TransferFunctionPlant
from fopidlab.sim.engine import Loop, SimulationSettings, simulate_loops

TF = TransferFunctionPlant


def _pid_char_roots(num, den, kp, ki, kd, N):
    """Closed-loop poles of G = num/den with kp + ki/s + kd N s/(s + N): roots of
    den s (s + N) + num (kp s (s + N) + ki (s + N) + kd N s^2), expanded here independently."""
    cn = np.polyadd(np.polyadd(kp * np.array([1.0, N, 0.0]), ki * np.array([0.0, 1.0, N])), [kd * N, 0, 0])
    char = np.polyadd(np.polymul(den, [1.0, N, 0.0]), np.polymul(num, cn))
    return np.roots(np.trim_zeros(char, "f"))


RATIONAL = [  # (num, den, kp, ki, kd); N = 50
    ([1.0], [1, 3, 3, 1], 5.0, 0.0, 0.0),  # (s+1)^-3, P: Routh limit kp < 8
    ([1.0], [1, 3, 3, 1], 10.0, 0.0, 0.0),
    ([1.0], [1, -1], 2.0, 0.0, 0.0),  # open-loop unstable
    ([1.0], [1, -1], 0.5, 0.0, 0.0),
    ([1.0], [1, 0, -1], 3.0, 0.0, 2.0),  # 1/(s^2 - 1), PD
    ([1.0], [1, 0, -1], 0.5, 0.0, 0.0),
    ([1.0], [1, 3, 2, 0], 3.0, 0.0, 0.0),  # integrating plant, kp < 6
    ([1.0], [1, 3, 2, 0], 3.0, 2.0, 0.0),
    ([1.0, -1.0], [1, 3, 2], 1.0, 0.0, 0.0),  # non-minimum phase
    ([1.0, -1.0], [1, 3, 2], 3.0, 0.0, 0.0),
    ([1.0], [1, 0.1, 4], 1.0, 0.5, 0.3),  # lightly damped
    ([1.0], [1, 4, -5], 10.0, 2.0, 1.0),  # (s - 1)(s + 5)
    ([1.0], [1, 0, 0], 1.0, 0.0, 1.0),  # double integrator, PD
    ([2.0], [1, 0, 1], 1.0, 0.0, 0.5),  # undamped plant poles at +-j: indented
    ([1.0], [1, 0, 1], 0.0, 1.0, 0.0),  # ... with an integrator: unstable
]


@pytest.mark.parametrize("num,den,kp,ki,kd", RATIONAL)
def test_rational_loops_match_closed_loop_roots(num, den, kp, ki, kd):
    N = 50.0
    v = continuous_verdict(TF(num, den), PID(kp=kp, ki=ki, kd=kd, N_F=N))
    roots = _pid_char_roots(np.array(num), np.array(den), kp, ki, kd, N)
    n_rhp = int(np.sum(roots.real > 1e-9))
    assert v.n_rhp == n_rhp and v.stable == (n_rhp == 0)
    assert v.rational is not None and v.rational["n_rhp"] == n_rhp and v.agrees
    assert v.n_open_rhp == int(np.sum(np.roots(den).real > 1e-9))


def test_random_rational_loops_match_roots():
    """30 random plants (2nd-3rd order, some unstable) with random PID gains: Nyquist count == root count."""
    rng = np.random.default_rng(20)
    stable_seen = unstable_seen = 0
    for _ in range(30):
        n = int(rng.integers(2, 4))
        poles = rng.uniform(-3.0, 0.7, n)
        den = np.poly(poles)
        num = np.array([rng.uniform(0.5, 3.0)])
        kp, ki, kd = rng.uniform(0, 8), rng.uniform(0, 3), rng.uniform(0, 2)
        v = continuous_verdict(TF(list(num), list(den)), PID(kp=kp, ki=ki, kd=kd, N_F=30.0))
        roots = _pid_char_roots(num, den, kp, ki, kd, 30.0)
        if np.min(np.abs(roots.real)) < 1e-3:
            continue  # too close to marginal for either count
        n_rhp = int(np.sum(roots.real > 0))
        assert v.n_rhp == n_rhp, (poles, kp, ki, kd)
        stable_seen += n_rhp == 0
        unstable_seen += n_rhp > 0
    assert stable_seen >= 5 and unstable_seen >= 5


def test_no_controller_is_unity_feedback():
    # 1/(s^3 + 3 s^2 + 3 s + 1) with u = e: char s^3 + 3 s^2 + 3 s + 2: stable; 10/(...) : 11 > 9 unstable
    assert continuous_verdict(TF([1.0], [1, 3, 3, 1]), NoController()).stable is True
    assert continuous_verdict(TF([10.0], [1, 3, 3, 1]), NoController()).n_rhp == 2


@pytest.mark.parametrize(
    "kp,L,stable", [(2.0, 0.2, True), (2.0, 0.55, True), (2.0, 0.7, False), (0.8, 0.1, False)]
)
def test_unstable_first_order_plant_with_delay_analytic_limit(kp, L, stable):
    """k e^{-Ls}/(s - 1): stable iff k > 1 and L < arccos(1/k) / sqrt(k^2 - 1) (the crossing of the
    imaginary axis, solved by hand: for k = 2 the limit is 0.6046 s)."""
    limit = math.acos(1.0 / kp) / math.sqrt(kp**2 - 1.0) if kp > 1 else -1.0
    assert (L < limit) == stable
    v = continuous_verdict(TF([1.0], [1.0, -1.0], delay=L), PID(kp=kp))
    assert v.n_open_rhp == 1 and v.stable is stable
    assert v.n_rhp == (0 if stable else (1 if kp < 1 else 2))


def test_fopdt_ultimate_gain():
    """e^{-s}/(s + 1) under P control: the ultimate gain sqrt(1 + w^2) with w + atan(w) = pi (w = 2.0288,
    ku = 2.2618, solved here by bisection)."""
    a, b = 1.0, 3.0
    for _ in range(60):
        m = 0.5 * (a + b)
        a, b = (m, b) if m + math.atan(m) < math.pi else (a, m)
    ku = math.sqrt(1.0 + a * a)
    plant = TF([1.0], [1.0, 1.0], delay=1.0)
    assert continuous_verdict(plant, PID(kp=0.99 * ku)).stable is True
    v = continuous_verdict(plant, PID(kp=1.01 * ku))
    assert v.stable is False and v.n_rhp == 2 and v.rational["n_rhp"] == 2


def test_fractional_delay_free_loops_match_matignon():
    """FOPID on delay-free plants: the Nyquist count on the exact s^alpha equals Matignon's (orders on the
    q = 0.01 grid, no rounding), stable and unstable."""
    cases = [
        ([1.0], [1.0, 1.0, 0.0], dict(kp=2, ki=1, kd=0.5, lam=0.9, mu=0.8)),
        ([1.0], [1.0, 1.0, 0.0], dict(kp=40, ki=30, kd=0.0, lam=0.9, mu=0.8)),
        ([1.0], [1.0, -0.5], dict(kp=2, ki=0.5, kd=0.1, lam=0.7, mu=0.5)),
        ([1.0], [1.0, -0.5], dict(kp=0.3, ki=0.05, kd=0.0, lam=0.7, mu=0.5)),
        ([1.0], [1.0, 0.2, 1.0], dict(kp=0.5, ki=2.0, kd=0.0, lam=1.3, mu=0.5)),
    ]
    got = []
    for num, den, g in cases:
        ctrl = FOPID(**g, N_F=100.0)
        v = continuous_verdict(TF(num, den), ctrl)
        m = matignon(np.array(num, float), np.array(den, float), ctrl.fopid_form().gains(), q=0.01)
        assert v.stable == m["stable"], (g, v.as_dict(), m["n_unstable"])
        got.append(v.stable)
    assert True in got and False in got


def _sim_stable(loops: list[Loop], t_final: float, dt: float) -> list[bool]:
    """Stability from a dense simulation (exact delay): the step response's deviation from its final value
    over the last quarter of the horizon is small and shrinking; a diverged candidate is unstable."""
    out = simulate_loops(loops, SimulationSettings(t_final=t_final, dt=dt, record_points=4000))
    y, t = out.y_rec, out.t_rec
    res = []
    for i in range(len(loops)):
        if int(out.status[i]) != 0 or not np.all(np.isfinite(y[i])):
            res.append(False)
            continue
        q3 = (t >= 0.5 * t[-1]) & (t < 0.75 * t[-1])
        q4 = t >= 0.75 * t[-1]
        a3 = np.ptp(y[i][q3])
        a4 = np.ptp(y[i][q4])
        res.append(bool(a4 < 1e-4 or a4 < 0.5 * a3))
    return res


def test_delayed_loops_against_simulation():
    """PID loops with dead time, the issue's example among them: 1.5 e^{-2s}/((8s+1)(3s+1)) with PI kp 4,
    ki 0.4 is unstable (two closed-loop poles in the RHP), kp 1, ki 0.1 stable."""
    cases = [
        (TF([1.5], [24.0, 11.0, 1.0], delay=2.0), dict(kp=4.0, ki=0.4)),
        (TF([1.5], [24.0, 11.0, 1.0], delay=2.0), dict(kp=1.0, ki=0.1)),
        (TF([1.5], [24.0, 11.0, 1.0], delay=2.0), dict(kp=2.0, ki=0.15, kd=3.0)),
        (TF([1.0], [1.0, -1.0], delay=0.3), dict(kp=2.0, ki=0.2)),
        (TF([1.0], [1.0, -1.0], delay=0.8), dict(kp=2.0)),
        (TF([1.0], [1.0, 1.0], delay=1.0), dict(kp=1.5, ki=0.5)),
        (TF([1.0], [1.0, 1.0], delay=1.0), dict(kp=3.0, ki=0.5)),
        (TF([1.0], [1.0, 1.0, 0.0], delay=0.5), dict(kp=0.5, kd=0.4)),
        (TF([1.0], [1.0, 1.0, 0.0], delay=0.5), dict(kp=3.0)),
    ]
    loops = [Loop(p, PID(**g, N_F=20.0)) for p, g in cases]
    verdicts = [continuous_verdict(lp.plant, lp.controller) for lp in loops]
    assert verdicts[0].n_rhp == 2 and verdicts[0].stable is False  # the loop
    sim = _sim_stable(loops, t_final=300.0, dt=0.01)
    assert [v.stable for v in verdicts] == sim
    assert all(v.agrees for v in verdicts)
    assert True in sim and False in sim


def test_fractional_loops_with_delay_against_simulation():
    """FOPID loops with dead time (crossovers well inside the Oustaloup band, so the simulated realization
    is the exact loop there); an open-loop unstable plant among them."""
    cases = [
        (TF([1.0], [1.0, 1.0, 0.0], delay=0.1), dict(kp=2.0, ki=1.0, kd=0.5, lam=0.9, mu=0.8)),
        (TF([1.0], [1.0, 1.0, 0.0], delay=0.5), dict(kp=20.0, ki=10.0, kd=0.5, lam=0.9, mu=0.8)),
        (TF([1.5], [24.0, 11.0, 1.0], delay=2.0), dict(kp=1.0, ki=0.1, kd=1.0, lam=0.9, mu=0.6)),
        (TF([1.5], [24.0, 11.0, 1.0], delay=2.0), dict(kp=5.0, ki=0.5, kd=4.0, lam=1.1, mu=0.6)),
        (TF([1.0], [1.0, -0.5], delay=0.2), dict(kp=2.0, ki=0.5, kd=0.2, lam=0.8, mu=0.5)),
        (TF([1.0], [1.0, -0.5], delay=1.5), dict(kp=2.0, ki=0.5, kd=0.2, lam=0.8, mu=0.5)),
    ]
    loops = [Loop(p, FOPID(**g, N_F=50.0)) for p, g in cases]
    verdicts = [continuous_verdict(lp.plant, lp.controller) for lp in loops]
    sim = _sim_stable(loops, t_final=300.0, dt=0.01)
    assert [v.stable for v in verdicts] == sim
    assert all(v.agrees for v in verdicts)
    assert True in sim and False in sim


def test_sampled_loop_in_z_matches_spectral_radius():
    """S&B's sampled loop (ARX plant eq. 30, Table II FOPID at T = 100 s) and a detuned one: the unit-circle
    Nyquist count agrees with the spectral radius of the closed-loop poles (stability.py's own check)."""
    plant = ArxPlant(a=[1.0, -1.5483, 0.5580], b=[0.0044, 0.0455, -0.0474], ts=1000.0)
    for kp in (SB_TABLE2["kp"], 300.0):
        ctrl = DiscreteFOPID(**{**SB_TABLE2, "kp": kp}, T=100.0, wc=0.0022266)
        v = sampled_verdict(plant, ctrl)
        ref = _discrete_check(plant, ctrl)
        assert v is not None and v.domain == "z" and v.stable == ref["stable"]
        assert v.rational["n_rhp"] == v.n_rhp and closed_loop_verdict(plant, ctrl).domain == "z"
    assert sampled_verdict(plant, DiscreteFOPID(**{**SB_TABLE2, "kp": 300.0}, T=100.0)).stable is False


def test_improper_loop_has_no_verdict():
    """A biproper delayed loop with |L(j inf)| > 1 (a neutral system): no verdict, and it says why."""
    v = continuous_verdict(TF([2.0, 1.0], [1.0, 1.0], delay=0.5), PID(kp=1.0))
    assert v.stable is None and "high frequency" in v.reason


def test_improper_delay_free_continuous_form_matches_matignon():
    """The continuous form kp + ki s^-lam + kd s^mu of a sampled FOPID (unfiltered) on biproper plants:
    |L| grows without bound, the arc is followed like the axis, and the count equals Matignon's test
    (orders on the q = 0.01 grid): S&B's Table II on eq. 31, and (s + 2)/(s - 1) with a weak and a strong
    controller (f(s) = (s - 1) + (kp + kd s^0.5)(s + 2) + ... is -0.8 at s = 0 and > 0 at s = 1 for the
    weak one: a real RHP root)."""
    from conftest import SB_EQ31

    cases = [
        (SB_EQ31["num"], SB_EQ31["den"], {**SB_TABLE2, "lam": 0.98, "mu": 0.68}),
        ([1.0, 2.0], [1.0, -1.0], dict(kp=0.1, ki=0.01, kd=0.1, lam=1.0, mu=0.5)),
        ([1.0, 2.0], [1.0, -1.0], dict(kp=5.0, ki=0.01, kd=0.1, lam=1.0, mu=0.5)),
    ]
    seen = set()
    for num, den, g in cases:
        ctrl = DiscreteFOPID(**g, T=100.0)
        v = continuous_verdict(TF(list(num), list(den)), ctrl)
        m = matignon(np.array(num, float), np.array(den, float), ctrl.fopid_form().gains(), q=0.01)
        assert v.stable is not None and v.stable == m["stable"], (g, v.as_dict()["reason"], m["n_unstable"])
        seen.add(v.stable)
    assert seen == {True, False}
