"""A nonlinearity plugged in as one class, through the registry, into every compiled simulator.

The plug-in below (not shipped in the package) is a dead zone followed by an asymmetric output
saturation, with four parameters (width, k, lower, upper):

    v = clip(k (u - clip(u, -width, width)), lower, upper).

Independent references:
* time domain: the same loop with the equivalent chain of builtins [DeadZone(width, k), Saturation(lower,
  upper)], whose operators are already tested against python-control (tests/test_nonlinearities.py), and
  a plain numpy evaluation of the formula above;
* describing function, symmetric bounds lower = -a, upper = a (derived here): the map equals
  k DZ_w(u) - k DZ_s(u), s = width + a / k, the difference of two unit-slope dead zones (both are 0 for
  |u| < width, and for |u| > s the second removes everything above the plateau a). The DF is linear in
  the nonlinearity and a dead zone of half-width d has N = 1 - f(d/X) (Gelb & Vander Velde 1968, f(r) =
  (2/pi)(asin r + r sqrt(1 - r^2)), 1 for r >= 1), so N(X) = k (f(s/X) - f(width/X)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numba
import numpy as np
import pytest
from test_nonlinearities import f_gvv  # [GVV68] f(r), the test suite's independent copy

from fopidlab.config import loop_from_dict
from fopidlab.models.controllers import PID
from fopidlab.models.discrete import DiscreteFOPID
from fopidlab.models.nonlinearities import (
    BUILTIN_CODES,
    N_PARAMS,
    NL_NONE,
    PLUGIN_CODE_START,
    REGISTRY,
    Backlash,
    DeadZone,
    Nonlinearity,
    Quantizer,
    Relay,
    Saturation,
    Stribeck,
    _apply_sequence,
    make_dispatch,
    nl_step_scalar,
    nonlinearity_from_dict,
    register_nonlinearity,
    unregister_nonlinearity,
)
from fopidlab.models.plants import DcMotorPlant, TransferFunctionPlant
from fopidlab.sim.engine import Loop, SimulationSettings, simulate, simulate_open_loop

#: one pytest-xdist worker: the kernel's plug-in variant (compiled once per registry state, ~20-40 s on a
#: fresh clone) is then compiled once per run, not by both workers at once
pytestmark = pytest.mark.xdist_group("test_nl_plugins")


@dataclass(frozen=True)
class DeadZoneSaturation(Nonlinearity):
    """The whole plug-in: parameters, validation, operator, analytic DF (symmetric bounds only)."""

    width: float
    k: float
    lower: float
    upper: float

    type_name: ClassVar[str] = "dead_zone_saturation"
    param_names: ClassVar[tuple[str, ...]] = ("width", "k", "lower", "upper")
    param_rules: ClassVar[dict[str, str]] = {"width": "nonneg", "k": "pos", "lower": "real", "upper": "real"}

    @staticmethod
    @numba.njit(inline="always")
    def operator(p0, p1, p2, p3, u, state):
        return min(max(p1 * (u - min(max(u, -p0), p0)), p2), p3), state

    def _df(self, X):
        if self.lower != -self.upper:
            return super()._df(X)  # the numeric fallback
        s = self.width + self.upper / self.k
        return (self.k * (f_gvv(s / X) - f_gvv(self.width / X))).astype(complex)


@pytest.fixture
def plugin():
    """Register the plug-in for one test (the shipped registry is checked elsewhere to hold the builtins)."""
    register_nonlinearity(DeadZoneSaturation)
    yield DeadZoneSaturation
    unregister_nonlinearity(DeadZoneSaturation)


def _chain(w, k, lo, hi) -> list[Nonlinearity]:
    return [DeadZone(width=w, k=k), Saturation(lower=lo, upper=hi)]


BUILTINS = (Backlash, Saturation, DeadZone, Relay, Quantizer, Stribeck)


def test_builtin_dispatch_covers_exactly_the_builtin_classes():
    assert BUILTIN_CODES == {cls.code for cls in BUILTINS} == {1, 2, 3, 4, 5, 6}
    rng = np.random.default_rng(0)
    by_code = {cls.code: cls for cls in BUILTINS}
    for code in range(-3, 3 * PLUGIN_CODE_START):
        for _ in range(20):
            p = rng.uniform(0.1, 2.0, N_PARAMS)
            u, s = rng.normal(0, 3), float(rng.choice([0.0, 1.5, -0.7]))
            got = nl_step_scalar(code, *p, u, s)
            if code in by_code:  # the branch calls the class's own operator
                assert got == by_code[code].operator(*p, u, s)
            elif code == NL_NONE:
                assert got == (u, s)
            else:  # not a silent identity: NaN flags the candidate
                assert np.isnan(got[0]) and got[1] == s


def test_unknown_code_in_a_kernel_gives_nan_and_front_ends_refuse_it(plugin):
    out, _ = _apply_sequence(plugin.code, np.ones(N_PARAMS), np.linspace(-1, 1, 5), 0.0)  # builtin dispatch
    assert np.isnan(out).all()
    nl = plugin(0.1, 2.0, -0.5, 0.5)
    unregister_nonlinearity(plugin)
    try:
        loop = Loop(DcMotorPlant(), PID(kp=1.0), [nl])
        with pytest.raises(ValueError, match=f"code {plugin.code} is not registered"):
            simulate(loop, settings=SimulationSettings(t_final=0.1))
        with pytest.raises(ValueError, match="not registered"):
            nl.apply([0.0, 1.0])
    finally:
        register_nonlinearity(plugin)


def test_generated_dispatch_covers_builtins_and_plugins(plugin):
    disp = make_dispatch([plugin])
    rng = np.random.default_rng(1)
    for cls in (*BUILTINS, plugin):
        for _ in range(20):
            p = rng.uniform(0.1, 2.0, N_PARAMS)
            u, s = rng.normal(0, 3), 0.3
            assert disp(cls.code, *p, u, s) == cls.operator(*p, u, s)
    assert disp(NL_NONE, 1.0, 2.0, 3.0, 4.0, 0.25, 0.5) == (0.25, 0.5)
    assert np.isnan(disp(plugin.code + 1, 1.0, 2.0, 3.0, 4.0, 0.25, 0.5)[0])


def test_registry_drives_config_and_checks_the_interface(plugin):
    assert plugin.code >= PLUGIN_CODE_START and REGISTRY["dead_zone_saturation"] is plugin
    d = {"type": "dead_zone_saturation", "width": 0.1, "k": 2, "lower": -0.4, "upper": 0.6}
    nl = nonlinearity_from_dict(d)
    assert nl == plugin(0.1, 2.0, -0.4, 0.6) and nl.to_dict() == {**d, "k": 2.0}
    np.testing.assert_array_equal(nl.params(), [0.1, 2.0, -0.4, 0.6])
    loop = loop_from_dict({"plant": {"type": "dc_motor"}, "nonlinearity": [d]})
    assert loop.nonlinearities == [nl]
    with pytest.raises(ValueError, match=r"nonlinearity\.upper is required for type 'dead_zone_saturation'"):
        nonlinearity_from_dict({k: v for k, v in d.items() if k != "upper"})
    with pytest.raises(ValueError, match=r"nonlinearity\.k must be > 0"):
        nonlinearity_from_dict({**d, "k": 0})
    with pytest.raises(ValueError, match="already registered"):

        @register_nonlinearity
        @dataclass(frozen=True)
        class Other(DeadZoneSaturation):
            pass

    with pytest.raises(TypeError, match="at most 4 param_names"):

        @register_nonlinearity
        @dataclass(frozen=True)
        class TooMany(DeadZoneSaturation):
            type_name: ClassVar[str] = "too_many"
            param_names: ClassVar[tuple[str, ...]] = ("width", "k", "lower", "upper", "width")

    with pytest.raises(ValueError, match="builtin"):
        unregister_nonlinearity(Backlash)
    assert "too_many" not in REGISTRY


def test_plugin_operator_and_describing_functions(plugin):
    w, k, lo, hi = 0.2, 2.5, -0.3, 0.45
    nl = plugin(w, k, lo, hi)
    u = np.linspace(-2, 2, 2001)
    expected = np.clip(k * (u - np.clip(u, -w, w)), lo, hi)
    np.testing.assert_array_equal(nl.apply(u), expected)
    chain = u
    for b in _chain(w, k, lo, hi):
        chain = b.apply(chain)
    np.testing.assert_array_equal(nl.apply(u), chain)
    # analytic DF derived in the module docstring vs the numeric first harmonic of the operator; the
    # operator is continuous, so the tolerance of tests/test_nonlinearities.py (1e-6 k) applies
    sym = plugin(w, k, -hi, hi)
    X = np.concatenate([np.linspace(0.05, 0.199, 7), np.geomspace(0.201, 50, 60)])
    N = sym.describing_function(X)
    assert np.all(N[X < w] == 0) and N[-1].real == pytest.approx(4 * hi / (np.pi * 50), rel=1e-3)
    np.testing.assert_allclose(sym.describing_function_numeric(X), N, atol=1e-6 * k)
    # asymmetric bounds: no analytic DF, describing_function is the numeric fallback
    np.testing.assert_array_equal(nl.describing_function(X), nl.describing_function_numeric(X))


def test_closed_loop_with_plugin_equals_the_builtin_chain(plugin):
    """All four parameters reach the engine's kernel: per-candidate overrides (nl_params) change one
    parameter each, and every candidate agrees with the builtin chain of its own parameters."""
    base, alt = (0.1, 2.0, -3.0, 5.0), (0.4, 1.0, -1.0, 3.0)
    prms = np.array([base] + [[alt[j] if j == i else base[j] for j in range(4)] for i in range(4)])
    thetas = np.tile([8.0, 0.0, 4.0], (len(prms), 1))
    s = SimulationSettings(t_final=4.0)
    loop = Loop(DcMotorPlant(), PID(), [plugin(*base)])
    out = simulate(loop, thetas, s, full=True, nl_params=prms[None])
    chain_prm = np.zeros((2, len(prms), 4))
    chain_prm[0, :, :2], chain_prm[1, :, :2] = prms[:, :2], prms[:, 2:]  # DeadZone (width, k), Saturation
    ref = simulate(Loop(DcMotorPlant(), PID(), _chain(*base)), thetas, s, full=True, nl_params=chain_prm)
    assert np.all(out.status == 0)
    np.testing.assert_allclose(out.y_rec, ref.y_rec, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.v_rec, ref.v_rec, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.iae, ref.iae, rtol=1e-12)
    for i in range(1, len(prms)):  # each parameter changes the response
        assert np.max(np.abs(out.y_rec[i] - out.y_rec[0])) > 1e-3
    assert out.v_rec[0].min() == -3.0 and out.v_rec[0].max() == 5.0  # both bounds act


def test_plugin_in_the_sampled_and_open_loop_kernels(plugin):
    p = (0.5, 1.2, 0.0, 200.0)
    plant = TransferFunctionPlant(num=[0.0044, 6.99e-5, 3.30e-9], den=[1.0, 0.0005834, 1.282e-8])
    ctrl = DiscreteFOPID(kp=0.0063584, ki=0.084473, kd=0.098577, lam=0.97507, mu=0.6848, T=100.0)
    s = SimulationSettings(t_final=20000.0, dt=50.0, amplitude=36.1)
    got = simulate(Loop(plant, ctrl, [plugin(*p)]), settings=s, full=True)
    ref = simulate(Loop(plant, ctrl, _chain(*p)), settings=s, full=True)
    np.testing.assert_allclose(got.y_rec, ref.y_rec, rtol=1e-12, atol=1e-12)
    assert got.v_rec.max() == pytest.approx(200.0)  # the upper bound (p3) acts
    u = np.sin(np.linspace(0, 12, 400)) * 3
    a = simulate_open_loop([Loop(DcMotorPlant(), nonlinearities=[plugin(0.3, 2.0, -1.0, 1.5)])], u, 1e-3).y
    b = simulate_open_loop([Loop(DcMotorPlant(), nonlinearities=_chain(0.3, 2.0, -1.0, 1.5))], u, 1e-3).y
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)
