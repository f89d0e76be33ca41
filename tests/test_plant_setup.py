"""The per-candidate plants' setup keyed by the plants' values (issue 19: the ``plants`` bench case's Python
setup, ``fopidlab.sim.plan.plants_facts``) changes no bit of a simulation.

The reference is the engine's setup before it (main at 6d49731), copied verbatim below: a state space and
1/G(0) per distinct plant object from its transfer function (``_old_plant_facts``), the content key of its
arrays (``_old_plant_key``), the plant plan built from them (``_old_plant_plan``, built in every call: a key
that misses builds exactly this, so the reference needs no memo). The engine's calls with the value keys --
cold (every memo cleared), warm (the same plant objects again), on new objects of the same values, after a
plant was changed in place -- must hand the kernel the same arrays (every argument compared byte for byte)
and give bit-identical outcomes (``tobytes``) for populations of DC servos (own gains, whole-step dead
times, so the dead-time order runs), transfer-function plants of orders 1 to 3 (a biproper one among them),
mixed types (an ARX plant, keyed by content), repeated objects, one value in several objects, fields that
are not floats (keyed by content), several start levels (groups of subsets) and an initial output."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

import fopidlab.sim.engine as engine
import fopidlab.sim.plan as plan
from fopidlab.errors import ConfigError
from fopidlab.models.controllers import PID
from fopidlab.models.nonlinearities import Backlash
from fopidlab.models.plants import ArxPlant, DcMotorPlant, Plant, TransferFunctionPlant
from fopidlab.sim.engine import Loop, Outcome, SimulationSettings, simulate
from fopidlab.sim.packing import _contig, _plant_arrays, _tf_state_space, plant_dc_inverse

FIELDS = ("ise", "iae", "itse", "itae", "y_peak", "t_peak", "y_final", "status", "y_rec", "u_rec", "v_rec",
          "ie", "isu", "iau", "tvu", "sat_time", "u_ss")  # fmt: skip
S = SimulationSettings(t_final=0.25, dt=1e-3)


# ---- the reference: main's setup at 6d49731, verbatim (the memo left out) ------------------------------


def _old_plant_facts(p: Plant) -> tuple[tuple[np.ndarray, ...], float]:
    if type(p).state_space is not Plant.state_space:
        return p.state_space(), plant_dc_inverse(p)
    num, den = p.transfer_function()
    num, den = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    space = _tf_state_space(num.shape, num.tobytes(), den.shape, den.tobytes())
    n0 = float(num[-1]) if len(num) else 0.0
    d0 = float(den[-1]) if len(den) else 0.0
    return space, (0.0 if n0 == 0.0 or d0 == 0.0 else d0 / n0)


def _old_plant_key(p: Plant, space: tuple, dc_inverse: float, y0: float) -> tuple:
    A, B, C, D = space
    init = np.asarray(p.initial_state(y0), dtype=float).tobytes() if y0 else b""
    return (type(p), A.shape, A.tobytes(), B.tobytes(), C.tobytes(), D.tobytes(), float(p.delay),
            dc_inverse, init)  # fmt: skip


def _old_plant_plan(
    plants: Sequence[Plant], spaces: dict[int, tuple], hs: Sequence[float], y0: float, P_pad: int,
    dc_inverses: dict[int, float] | None = None, *_: Any,
) -> plan.PlantPlan:  # fmt: skip
    by_id: dict[int, tuple] = {}
    for p in plants:
        if id(p) not in by_id:
            inv = plant_dc_inverse(p) if dc_inverses is None else dc_inverses[id(p)]
            by_id[id(p)] = _old_plant_key(p, spaces[id(p)], inv, y0)
    arrays = _plant_arrays(list(plants), list(hs), y0, P_pad, spaces)
    inv_arr = np.zeros(P_pad if len(plants) > 1 else 1)
    inv_arr[: len(plants)] = [by_id[id(p)][7] for p in plants]
    Phi, G0, G1, Cp, Dp, xp0, Lp = (_contig(x) for x in arrays)
    return plan.PlantPlan(Phi, G0, G1, Cp, Dp, xp0, Lp, inv_arr, int(P_pad))


def _old_facts(plants: Sequence[Plant]) -> tuple[dict, dict, dict, list[int]]:
    """The engine's loop before: ``facts = {key: plant_facts(p) ...}`` over the distinct plants, and the
    biproper test of its check (``D.size and float(D.ravel()[0]) != 0.0``), in the plants' order."""
    facts = {id(p): _old_plant_facts(p) for p in plants}
    spaces = {key: f[0] for key, f in facts.items()}
    dc_inverses = {key: f[1] for key, f in facts.items()}
    biproper = [pid for pid, sp in spaces.items() if sp[3].size and float(sp[3].ravel()[0]) != 0.0]
    return spaces, dc_inverses, {}, biproper


# ---- the runs --------------------------------------------------------------------------------------------


def _run(monkeypatch: pytest.MonkeyPatch, old: bool, thetas: np.ndarray, plants: list[Plant],
         settings: SimulationSettings = S, block: int = 256) -> tuple[Outcome, list[tuple]]:  # fmt: skip
    """``simulate(..., full=True)`` of the bench's PID loop, and every kernel call's arguments."""
    calls: list[tuple] = []
    orig = engine.kernel_for_codes

    def capturing(codes: np.ndarray, kernel: Any = None) -> Any:
        k = orig(codes, kernel)

        def call(*args: Any) -> None:
            # (copied before the call: the inputs, the outputs zero)
            calls.append(tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args))
            k(*args)

        return call

    loop = Loop(plant=DcMotorPlant(), controller=PID(N_F=1000.0, derivative_on="measurement"),
                nonlinearities=[Backlash(H=0.05, k=1.0)])  # fmt: skip
    with monkeypatch.context() as m:
        m.setattr(engine, "kernel_for_codes", capturing)
        if old:
            m.setattr(engine, "plants_facts", _old_facts)
            m.setattr(engine, "plant_plan", _old_plant_plan)
        out = simulate(loop, thetas, settings, full=True, plants=plants, block=block)
    return out, calls


def _assert_bitwise(a: tuple[Outcome, list[tuple]], b: tuple[Outcome, list[tuple]]) -> None:
    (oa, ca), (ob, cb) = a, b
    assert len(ca) == len(cb)
    for args_a, args_b in zip(ca, cb, strict=True):
        assert len(args_a) == len(args_b)
        for i, (x, y) in enumerate(zip(args_a, args_b, strict=True)):
            if isinstance(x, np.ndarray):
                assert isinstance(y, np.ndarray) and x.dtype == y.dtype and x.shape == y.shape, i
                assert x.tobytes() == y.tobytes(), f"kernel argument {i}"
            elif isinstance(x, float) and np.isnan(x):
                assert np.isnan(y), i
            else:
                assert type(x) is type(y) and x == y, i
    for name in FIELDS:
        x, y = getattr(oa, name), getattr(ob, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name


def _thetas(rng: np.random.Generator, P: int) -> np.ndarray:
    th = rng.uniform(0.0, 75.0, (P, 3))
    th[::7, 2] = 0.0  # no derivative: another start level, so groups of subsets of the plants
    return th


def _servos(rng: np.random.Generator, P: int) -> list[Any]:
    gain = rng.uniform(0.8, 1.2, P)
    delay = rng.choice([0.008, 0.010, 0.012], P)
    return [DcMotorPlant(K_A=g, delay=float(d)) for g, d in zip(gain, delay, strict=True)]


def _tf_plants(rng: np.random.Generator, P: int) -> list[Any]:
    out: list[Any] = []
    for i in range(P):
        k = float(rng.uniform(0.5, 2.0))
        order = 1 + i % 3
        den = [1.0, *rng.uniform(0.5, 3.0, order).tolist()]
        num = [0.2, k] if i % 5 == 0 else [k]  # (a biproper plant when order 1: D != 0, dead time >= dt)
        out.append(TransferFunctionPlant(num, den, delay=0.005 + 0.001 * (i % 4)))
    return out


def _populations() -> dict[str, list[Plant]]:
    rng = np.random.default_rng(19)
    servos = _servos(rng, 72)
    tfs = _tf_plants(rng, 48)
    arx = ArxPlant(a=[1.0, -0.9], b=[0.1], ts=0.01, delay_samples=1)
    one = DcMotorPlant(K_A=1.1, delay=0.01)
    mixed: list[Plant] = [*servos[:20], *tfs[:20], arx, one, one, *servos[20:30]]
    same_value: list[Plant] = [DcMotorPlant(K_A=0.9, delay=0.011) for _ in range(12)]
    same_value += [copy.deepcopy(one) for _ in range(12)]
    odd = _servos(rng, 30)
    odd[3].K_A = np.float64(1.05)  # (not a float: keyed by content)
    odd[4].delay = 0.0  # (no dead time: a strictly proper plant needs none)
    odd[5] = DcMotorPlant(K_A=1.0, delay=0)  # an int dead time (the engine reads float(p.delay))
    tf_odd = _tf_plants(rng, 12)
    tf_odd[2].num = [0.0, 1.5]  # (a leading zero: the same transfer function as [1.5], another value key)
    return {
        "servos": servos,
        "tfs": tfs,
        "mixed": mixed,
        "repeated": [servos[i % 5] for i in range(40)],
        "same value": same_value,
        "odd fields": [*odd, *tf_odd],
    }


@pytest.mark.parametrize("name", list(_populations()))
def test_value_keyed_setup_is_bit_identical(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    plants = _populations()[name]
    thetas = _thetas(np.random.default_rng(len(plants)), len(plants))
    ref = _run(monkeypatch, True, thetas, plants)
    plan.clear_plans()
    _assert_bitwise(_run(monkeypatch, False, thetas, plants), ref)  # cold
    _assert_bitwise(_run(monkeypatch, False, thetas, plants), ref)  # warm: the same objects
    _assert_bitwise(_run(monkeypatch, False, thetas, copy.deepcopy(plants)), ref)  # new objects, same values
    # smaller blocks (the dead-time order per block) and an initial output (the plants' initial states)
    s_y0 = SimulationSettings(t_final=0.25, dt=1e-3, initial_output=0.5)
    ref_y0 = _run(monkeypatch, True, thetas, plants, s_y0, block=16)
    for _ in range(2):
        _assert_bitwise(_run(monkeypatch, False, thetas, plants, s_y0, block=16), ref_y0)


def test_a_plant_changed_in_place_is_keyed_by_its_new_values(monkeypatch: pytest.MonkeyPatch) -> None:
    """The plant classes are mutable dataclasses: after a memoized call, a dead time, a gain, a coefficient
    of a list changed in place (one at a time, each then simulated) must simulate the changed plant: the
    reference's outcome, and not the call's before."""
    rng = np.random.default_rng(3)
    plants = [*_servos(rng, 24), *_tf_plants(rng, 12)]
    thetas = _thetas(rng, len(plants))
    before = _run(monkeypatch, False, thetas, plants)

    def delay() -> None:
        plants[3].delay = 0.02

    def gain() -> None:
        servo = plants[2]
        assert isinstance(servo, DcMotorPlant)
        servo.K_A *= 1.5

    def coefficient() -> None:
        tf = plants[30]
        assert isinstance(tf, TransferFunctionPlant)
        tf.den[1] += 0.5  # (in the list itself)

    for change, row in ((delay, 3), (gain, 2), (coefficient, 30)):
        change()
        ref = _run(monkeypatch, True, thetas, plants)
        now = _run(monkeypatch, False, thetas, plants)
        _assert_bitwise(now, ref)
        assert now[0].y_rec[row].tobytes() != before[0].y_rec[row].tobytes()
        before = now


def test_value_keys_only_for_float_fields_of_the_exact_types() -> None:
    rng = np.random.default_rng(5)
    servos = _servos(rng, 4)
    servos[1].K_A = np.float64(1.0)

    class Servo(DcMotorPlant):  # a subclass may compute its model otherwise
        pass

    sub = Servo(K_A=1.0)
    arx = ArxPlant(a=[1.0, -0.5], b=[0.2], ts=0.1)
    plan.clear_plans()
    plants: list[Plant] = [*servos, sub, arx]
    spaces, inverses, keys, biproper = plan.plants_facts(plants)
    assert set(keys) == {id(servos[0]), id(servos[2]), id(servos[3])}
    assert biproper == [id(arx)]  # (b0 != 0: a direct feedthrough)
    for p in plants:  # the facts are the reference's
        space, inv = _old_plant_facts(p)
        assert inverses[id(p)] == inv
        for x, y in zip(spaces[id(p)], space, strict=True):
            assert x.shape == y.shape and x.tobytes() == y.tobytes()
    # one family of servos: the batched values; a second call finds them all
    again = plan.plants_facts([copy.copy(servos[0]), copy.copy(servos[2])])
    assert list(again[2].values()) == [keys[id(servos[0])], keys[id(servos[2])]]
    # a plant whose state space warns (tf2ss: a numerator within 1e-14 of 0) is not memoized by value: it
    # goes through the state space's memo in every call, as before, so it warns whenever that computes it
    mute = DcMotorPlant(K_A=0.0)
    with pytest.warns(Warning, match="Badly conditioned"):
        _tf_state_space.cache_clear()
        first = plan.plants_facts([mute])
    assert (DcMotorPlant, mute.value_keys([mute])[0]) not in plan._FACTS
    assert first[2] == {} and plan.plants_facts([mute])[0][id(mute)] is first[0][id(mute)]
    # numpy told to act on underflow: every transfer function computed (it may warn or raise)
    with np.errstate(under="warn"):
        assert plan.plants_facts(servos)[2] == {}


def test_biproper_without_dead_time_raises_every_call(monkeypatch: pytest.MonkeyPatch) -> None:
    plants: list[Plant] = [TransferFunctionPlant([0.5, 1.0], [1.0, 2.0], delay=0.0), DcMotorPlant()]
    thetas = np.full((2, 3), 1.0)
    messages = []
    for old in (True, False, False):
        with pytest.raises(ConfigError) as err:
            _run(monkeypatch, old, thetas, plants)
        messages.append(str(err.value))
    expected = "plant: a biproper plant without dead time closes an algebraic loop; add plant.delay"
    assert messages == [expected] * 3
