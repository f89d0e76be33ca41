"""The memos on the realization/discretization path (issue 19 item 5): a diagnosis or a fit rebuilds the same
plant thousands of times, so FractionalTF.realize, Plant.state_space and delayed_input_weights are memoized
on immutable keys. Each memoized result must be bit-identical to a fresh, unmemoized computation (the
reference: the same function bodies called directly, the independent computation done here)."""

import numpy as np
import pytest

from fopidlab.models import discretization as dz
from fopidlab.models import fotf
from fopidlab.models.plants import (
    FopdtAlphaPlant,
    FractionalApproximation,
    FractionalTransferFunctionPlant,
    TransferFunctionPlant,
    _balanced_ss,
)


def _fresh(num, den, band, tol, mpd):
    return fotf.FractionalTF(num, den)._realize(band, tol, mpd)


def test_realization_memo_is_bit_identical_and_read_only():
    approx = FractionalApproximation(band=(0.03, 30.0), tol=2e-3)
    p = FopdtAlphaPlant(K=1.0, T=1.0, alpha=0.7, delay=0.1, approximation=approx)
    r1 = p.realization()
    r2 = FopdtAlphaPlant(K=1.0, T=1.0, alpha=0.7, delay=0.3, approximation=approx).realization()
    assert r2 is r1  # a new delay (a new plant, a new FractionalTF): the same realization, shared
    ref = _fresh(p.fotf().num, p.fotf().den, (0.03, 30.0), 2e-3, None)
    for a, b in zip((r1.A, r1.B, r1.C, r1.D), (ref.A, ref.B, ref.C, ref.D), strict=True):
        assert a.tobytes() == b.tobytes() and a.shape == b.shape
        assert not a.flags.writeable
    assert (r1.error, r1.modes_per_decade, r1.modes) == (ref.error, ref.modes_per_decade, ref.modes)
    A, B, C, D = p.state_space()
    assert A.flags.writeable and np.array_equal(A, ref.A)  # the plant hands out copies
    # a different setting is a different key
    q = FractionalTransferFunctionPlant([1.0], [0.0], [0.8, 0.5, 1.0], [2.2, 0.9, 0.0],
                                        approximation=FractionalApproximation(tol=1e-3))  # fmt: skip
    rq = q.realization()
    assert rq is not r1
    ref_q = _fresh(q.fotf().num, q.fotf().den, None, 1e-3, None)
    assert rq.A.tobytes() == ref_q.A.tobytes() and rq.C.tobytes() == ref_q.C.tobytes()


def test_a_refused_realization_still_raises_every_time():
    from fopidlab.errors import ConfigError

    p = FractionalTransferFunctionPlant([1.0], [0.0], [1.0, 1.0], [0.999, 0.0],
                                        approximation=FractionalApproximation(tol=1e-9))  # fmt: skip
    for _ in range(2):
        with pytest.raises(ConfigError, match="approximation"):
            p.realization()


def test_state_space_memo_is_bit_identical_and_copies():
    import scipy.linalg
    import scipy.signal

    p = TransferFunctionPlant([2.0, 1.0], [1.0, 3.0, 2.0, 0.5], delay=0.2)
    A, B, C, D = p.state_space()
    A[0, 0] = 99.0  # the caller's copy: the memo is not touched
    A2, B2, C2, D2 = p.state_space()
    # the unmemoized computation: tf2ss, then diagonal balancing
    Ar, Br, Cr, Dr = scipy.signal.tf2ss(*p.transfer_function())
    _, (s, _) = scipy.linalg.matrix_balance(Ar, permute=False, separate=True)
    Ar, Br, Cr = Ar * s[None, :] / s[:, None], Br / s[:, None], Cr * s[None, :]
    for a, b in zip((A2, B2, C2, D2), (Ar, Br, Cr, Dr), strict=True):
        assert a.tobytes() == b.tobytes()
    assert _balanced_ss.cache_info().hits >= 1


def test_state_space_memo_repeats_the_warnings():
    """A badly conditioned plant warns on every state_space call, not only on the first (the CLI reports
    a successful command's numerical warnings)."""
    import warnings

    import scipy.signal

    p = TransferFunctionPlant([1e-20, 0.0, 1.0], [1.0, 2.0, 1.0])
    for _ in range(2):
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            p.state_space()
        assert any(issubclass(w.category, scipy.signal.BadCoefficients) for w in rec)


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_delayed_input_weights_memo_is_bit_identical(hold):
    A = np.array([[-1.0, 0.5], [0.0, -3.0]])
    B = np.array([[1.0], [2.0]])
    got = dz.delayed_input_weights(A, B, 0.1, 0.37, 0.05, hold)
    again = dz.delayed_input_weights(A.copy(), B.copy(), 0.1, 0.37, 0.05, hold)
    ref = dz._delayed_input_weights(A, B, 0.1, 0.37, 0.05, hold, None)
    for x, y, z in zip(got[:3], again[:3], ref[:3], strict=True):
        assert x is y and x.tobytes() == z.tobytes() and not x.flags.writeable
    assert got[3] == ref[3] == 7


def test_plant_coefficient_trim_equals_numpy():
    """TransferFunctionPlant strips leading zeros without numpy's trim_zeros (a diagnosis builds ~10^4 plants
    per case): the same arrays, bit for bit, as ``np.trim_zeros(np.asarray(v, float), "f")``, and the
    plant's (num, den) as the numpy formula gives them."""
    from fopidlab.models.plants import _trimmed

    for v in ([0.0, 0.0, 1.0, 2.0], [-0.0, 3.0, 0.0], [0.0, 0.0], [1.0, 0.0, 0.0], [5e-324, 0.0, 1.0], [7.0]):
        ref = np.trim_zeros(np.asarray(v, dtype=float), "f")
        got = _trimmed(v)
        assert got.tobytes() == ref.tobytes() and got.shape == ref.shape and got.dtype == ref.dtype
    p = TransferFunctionPlant([0.0, 2.0, 1.0], [0.0, 4.0, 3.0, 2.0], delay=0.2)
    num, den = p.transfer_function()
    n_ref, d_ref = np.array([2.0, 1.0]), np.array([4.0, 3.0, 2.0])
    assert num.tobytes() == (n_ref / 4.0).tobytes() and den.tobytes() == (d_ref / 4.0).tobytes()
    num[0] = 99.0  # the caller's array: the plant is not touched
    assert p.transfer_function()[0][0] == 0.5


def test_inverse_zoh_memo_is_bit_identical_copies_and_refuses_every_time():
    """An ArxPlant's transfer function is the inverse ZOH (a matrix logarithm), asked at every frequency a
    stability or margin search evaluates: memoized, each result equal bit for bit to the unmemoized body,
    handed out as copies; a pole on the negative real axis is refused on every call."""
    from fopidlab.errors import ConfigError
    from fopidlab.models.plants import ArxPlant

    p = ArxPlant(a=[1.0, -1.5, 0.56], b=[0.0, 0.3, 0.1], ts=0.1, delay_samples=2)
    num, den = p.transfer_function()
    ref_num, ref_den = dz._discrete_to_continuous_zoh(*p.discrete_transfer_function(), 0.1)
    assert num.tobytes() == ref_num.tobytes() and den.tobytes() == ref_den.tobytes()
    num[0] = 99.0  # the caller's copy: the memo is not touched
    again = p.transfer_function()
    assert again[0].tobytes() == ref_num.tobytes() and again[0].flags.writeable
    assert dz._d2c_cached.cache_info().hits >= 1
    bad = ArxPlant(a=[1.0, 0.5], b=[1.0], ts=0.1)  # the pole z = -0.5
    for _ in range(2):
        with pytest.raises(ConfigError, match="negative real axis"):
            bad.transfer_function()


# --------------------------------------------------------------------------------------------------------
# The engine's per-structure plans (fopidlab/sim/plan.py): a cached call must give what an uncached one gives
# --------------------------------------------------------------------------------------------------------


def _plan_case():
    from fopidlab.models.controllers import PID
    from fopidlab.models.nonlinearities import Backlash, Saturation
    from fopidlab.models.plants import DcMotorPlant
    from fopidlab.sim.engine import EarlyStop, Loop, SimulationSettings

    rng = np.random.default_rng(3)
    th = rng.uniform(0.0, 40.0, (12, 3))
    plants = [DcMotorPlant(K_A=float(g), delay=float(d)) for g, d in zip(rng.uniform(0.8, 1.2, 12),
              rng.choice([0.008, 0.01, 0.012], 12), strict=True)]  # fmt: skip
    loop = Loop(DcMotorPlant(), PID(N_F=1000.0, derivative_on="measurement"),
                [Saturation(limit=20.0), Backlash(H=0.05)])  # fmt: skip
    return (
        loop,
        th,
        plants,
        SimulationSettings(t_final=0.5),
        EarlyStop((1.0, 0.0, 0.0, 0.0), np.full(12, 0.2)),
    )


def _fields(out):
    return [np.asarray(getattr(out, f)).tobytes() for f in ("ise", "itae", "y_final", "isu", "tvu", "status",
                                                               "y_rec", "u_ss")]  # fmt: skip


def test_engine_plans_hit_gives_the_uncached_bits():
    """The second and third calls (every plan cached; the kernel writes into the chain state and, under early
    stop's compaction, into the lanes' parameters, so these must be fresh copies) equal the first call after
    the caches were emptied, bit for bit; shared plant, per-candidate plants, and early stop."""
    from fopidlab.sim import plan
    from fopidlab.sim.engine import EarlyStop, simulate

    loop, th, plants, s, stop = _plan_case()
    stop = EarlyStop(stop.weights, np.full(12, np.median(simulate(loop, th, s).ise)))  # half of them stop
    assert 0 < np.count_nonzero(simulate(loop, th, s, early_stop=stop).status) < 12
    for kw in ({}, {"plants": plants}, {"early_stop": stop}, {"plants": plants, "early_stop": stop}):
        plan.clear_plans()
        first = _fields(simulate(loop, th, s, **kw))
        assert plan._SIGNALS.misses >= 1
        hits = plan._SIGNALS.hits
        again = [_fields(simulate(loop, th, s, **kw)) for _ in range(2)]
        assert plan._SIGNALS.hits == hits + 2  # (the calls above found their plan)
        assert again[0] == first and again[1] == first


def test_engine_plans_follow_a_mutated_plant():
    """Plants are mutable dataclasses: the plan is keyed by their content, so a plant changed in place (its
    gain, its dead time) is simulated as changed -- the same bits as a fresh plant with those values."""
    from fopidlab.models.plants import DcMotorPlant
    from fopidlab.sim.engine import simulate

    loop, th, _, s, _ = _plan_case()
    simulate(loop, th, s)
    loop.plant.K_A = 1.3
    loop.plant.delay = 0.012
    mutated = _fields(simulate(loop, th, s))
    loop.plant = DcMotorPlant(K_A=1.3, delay=0.012)
    assert _fields(simulate(loop, th, s)) == mutated
    loop.plant = DcMotorPlant()
    assert _fields(simulate(loop, th, s)) != mutated


def test_engine_plans_are_bounded_in_bytes(monkeypatch):
    """A plan larger than the cache's byte budget is built, used and not kept (a fit's thousand fractional
    plants must not pin gigabytes); the results are the cached call's bits."""
    from fopidlab.sim import plan
    from fopidlab.sim.engine import simulate

    loop, th, plants, s, _ = _plan_case()
    plan.clear_plans()
    cached = _fields(simulate(loop, th, s, plants=plants))
    assert len(plan._PLANTS.data) == 1 and 0 < plan._PLANTS.bytes <= plan.CACHE_BYTES
    plan.clear_plans()
    monkeypatch.setattr(plan._PLANTS, "max_bytes", 64)
    assert _fields(simulate(loop, th, s, plants=plants)) == cached
    assert len(plan._PLANTS.data) == 0 and plan._PLANTS.bytes == 0


def test_diagnosis_plant_key_memo_is_the_unmemoized_key():
    """diagnosis.replay.plant_key memoizes a transfer-function plant's key on its coefficient lists: the key
    of every plant is the one computed from its transfer function's bits, also after the plant is mutated,
    and a signed zero (equal to 0.0, other bits) gets its own key."""
    from fopidlab.diagnosis import replay

    def fresh(p):
        return f"{replay._coefficients_key(p)}|{p.delay!r}"

    replay._TF_KEYS.clear()
    p = TransferFunctionPlant(num=[2.0], den=[5.0, 6.0, 1.0], delay=0.3)
    assert replay.plant_key(p) == replay.plant_key(p) == fresh(p)
    assert len(replay._TF_KEYS) == 1
    q = TransferFunctionPlant(num=[4.0], den=[10.0, 12.0, 2.0])  # the same normalized G: the same bits
    assert replay.plant_key(q, with_delay=False) == replay.plant_key(p, with_delay=False)
    p.den = [5.0, 6.0, 1.5]  # mutated: a new key, not the memoized one
    assert replay.plant_key(p) == fresh(p)
    assert replay.plant_key(p, with_delay=False) != replay.plant_key(q, with_delay=False)
    plus, minus = (TransferFunctionPlant(num=[1.0, z], den=[1.0, 1.0, 1.0]) for z in (0.0, -0.0))
    assert replay.plant_key(plus) == fresh(plus) != replay.plant_key(minus) == fresh(minus)
    replay._TF_KEYS.clear()
