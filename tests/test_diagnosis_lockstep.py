"""The diagnosis' simulation machinery made cheaper without changing a bit of its results: independent fits
in lockstep with their simulations merged (fopidlab/diagnosis/lockstep.py), the per-record memo of
simulations (replay.py), the compiled rate limiter and sensor play (extensions.py), the leading-zero trim of
a transfer function (models/plants.py). Each reference is the computation it replaces, done in the test:
the same fits run one after the other, the same batch simulated alone, the Python loops the compiled ones
replaced, ``np.trim_zeros``."""

from __future__ import annotations

import importlib
import math
from functools import partial

import numpy as np
import pytest

from benchmarks.diagnosis_sweep import multilevel
from fopidlab.diagnosis.data import Data
from fopidlab.diagnosis.extensions import _play, rate_limited
from fopidlab.diagnosis.fit import Fitter, _joint_candidates, fit_and_score
from fopidlab.diagnosis.lockstep import MERGE_ROWS, in_lockstep
from fopidlab.diagnosis.replay import ModelSimulator
from fopidlab.diagnosis.settings import DiagnosisSettings
from fopidlab.models.plants import TransferFunctionPlant, _trimmed
from fopidlab.sim.engine import Loop


def _record(n: int = 200, seed: int = 3) -> tuple[Loop, Data]:
    """A first-order model (2 / (5 s + 1), dt 0.5 s) and a record of the same plant with a dead time of
    1.3 s and a backlash of 0.1 (lsim-free: the engine simulates the truth; the tests compare the engine
    with itself), 1 % noise."""
    rng = np.random.default_rng(seed)
    nominal = Loop(TransferFunctionPlant(num=[2.0], den=[5.0, 1.0]))
    u = multilevel(rng, n, (10, 30), 1.0)
    data = Data(t=np.arange(n) * 0.5, y=np.zeros(n), u=u, r=None, dt=0.5, kind="open", y_offset=0.0,
                u_offset=0.0, source="lockstep")  # fmt: skip
    return _measured(nominal, data, {"dead_time": 1.3, "backlash": 0.1}, rng)


def _measured(nominal: Loop, data: Data, truth: dict[str, float], rng) -> tuple[Loop, Data]:
    """``data`` with its output the engine's simulation of the nominal loop with ``truth``, 1 % noise."""
    y = ModelSimulator(nominal, data, DiagnosisSettings()).run([truth])[0][0]
    data.y = y + rng.normal(0.0, 0.01 * float(np.std(y)), data.n)
    return nominal, data


def _sequential(tasks, sim=None):
    return [t() for t in tasks]


def _count_engine_calls(
    monkeypatch, target: str = "fopidlab.diagnosis.replay.simulate_open_loop"
) -> list[int]:
    """Count the calls of the function at ``target`` (a module's attribute, by its dotted path)."""
    module, name = target.rsplit(".", 1)
    real = getattr(importlib.import_module(module), name)
    calls = [0]

    def counted(*a, **k):
        calls[0] += 1
        return real(*a, **k)

    monkeypatch.setattr(target, counted)
    return calls


def _fingerprint(cands) -> list[tuple]:
    return [(c.label(), c.sse_fit, c.sse_hold, c.sse_white, c.p_value, tuple(c.effects.items()))
            for c in cands]  # fmt: skip


def test_refits_in_lockstep_equal_the_refits_one_after_the_other(monkeypatch):
    """The joint re-fits of four effect sets (each a least-squares fit of the model with its effect, the
    effect's grid search on the re-fitted model -- for the dead time, a profile of plant re-fits at four
    sizes, themselves in lockstep -- and a joint fit) give bit-identical candidates in lockstep and one
    after the other, and the lockstep needs fewer engine calls (the fits' Jacobians merged)."""
    nominal, data = _record(n=120)
    s = DiagnosisSettings()
    sets = [{}, {"dead_time": 1.0}, {"backlash": 0.05}, {"gain": 1.1}]

    def joint(lockstep: bool):
        if not lockstep:
            monkeypatch.setattr("fopidlab.diagnosis.fit.in_lockstep", _sequential)
        calls = _count_engine_calls(monkeypatch)
        sim = ModelSimulator(nominal, data, s)
        fitter = Fitter(sim, s)
        ref0 = fitter.score({}, (math.inf, math.inf, None)).ref
        cands, _ = _joint_candidates(nominal, data, fitter, s, ref0, [dict(e) for e in sets])
        monkeypatch.undo()
        return _fingerprint(cands), calls[0]

    together, n_together = joint(True)
    alone, n_alone = joint(False)
    assert together == alone
    assert len(together) == 4 and all(np.isfinite(t[2]) for t in together)
    assert n_together < 0.9 * n_alone, (n_together, n_alone)


def test_single_effects_in_lockstep_equal_them_one_after_the_other():
    """Stage 1 of the diagnosis (every effect alone, grid, zoom and score) in lockstep: bit-identical."""
    nominal, data = _record(n=120, seed=5)
    s = DiagnosisSettings()
    names = ["dead_time", "lag", "backlash", "dead_zone", "offset", "sensor_clip", "rate_limit"]

    def stage1(lockstep: bool):
        sim = ModelSimulator(nominal, data, s)
        fitter = Fitter(sim, s)
        ref0 = fitter.score({}, (math.inf, math.inf, None)).ref
        tasks = [partial(fit_and_score, fitter, {}, n, ref0) for n in names]
        return _fingerprint(in_lockstep(tasks, sim) if lockstep else [t() for t in tasks])

    assert stage1(True) == stage1(False)


def test_a_task_error_is_raised_after_the_others_finish():
    """A task that raises does not stall the others (their results are computed) and its error reaches the
    caller; the first failing task's error first."""
    nominal, data = _record(n=120)
    sim = ModelSimulator(nominal, data, DiagnosisSettings())
    done = []

    def ok(k: float):
        done.append(float(sim.run([{"gain": k}])[0][0].sum()))

    def bad():
        sim.run([{"gain": 1.2}])
        raise ValueError("task 1 failed")

    with pytest.raises(ValueError, match="task 1 failed"):
        in_lockstep([partial(ok, 1.0), bad, partial(ok, 0.9)], sim)
    assert len(done) == 2


def test_the_tasks_run_in_the_calling_thread_in_rounds_of_every_live_task(monkeypatch):
    """The tasks are greenlets of the calling thread (no thread is started: one thread per task made every
    round a convoy of GIL hand-offs, 30-50 % of a servo diagnosis' CPU, docs/performance.md round 15), and
    a round holds one request of every live task: three tasks of two, three and one simulations make three
    rounds of 3, 2 and 1 requests, in task order; a task that starts tasks of its own waits outside the
    rounds while they run in them."""
    import threading

    import fopidlab.diagnosis.lockstep as ls

    def no_thread(self):
        raise AssertionError("in_lockstep started a thread")

    monkeypatch.setattr(threading.Thread, "start", no_thread)
    rounds: list[list[float]] = []
    real_execute = ls._execute

    def recorded(requests):
        rounds.append([float(r[1][0]["gain"]) for r in requests])
        return real_execute(requests)

    monkeypatch.setattr(ls, "_execute", recorded)
    nominal, data = _record(n=120)
    sim = ModelSimulator(nominal, data, DiagnosisSettings())

    def task(gains: list[float]) -> float:
        return sum(float(sim.run([{"gain": g}])[0][0].sum()) for g in gains)

    got = in_lockstep([partial(task, [1.1, 1.2]), partial(task, [2.1, 2.2, 2.3]), partial(task, [3.1])], sim)
    assert rounds == [[1.1, 2.1, 3.1], [1.2, 2.2], [2.3]]
    alone = ModelSimulator(nominal, data, DiagnosisSettings())
    assert got == [sum(float(alone.run([{"gain": g}])[0][0].sum()) for g in gs)
                   for gs in ([1.1, 1.2], [2.1, 2.2, 2.3], [3.1])]  # fmt: skip

    rounds.clear()

    def parent() -> float:  # 4.1, then two nested tasks (5.1, 5.2 and 6.1), then 4.2
        first = task([4.1])
        inner = in_lockstep([partial(task, [5.1, 5.2]), partial(task, [6.1])], sim)
        return first + sum(inner) + task([4.2])

    in_lockstep([parent, partial(task, [7.1, 7.2, 7.3, 7.4])], sim)
    assert rounds == [[4.1, 7.1], [7.2, 5.1, 6.1], [7.3, 5.2], [4.2, 7.4]]  # (a round in task order)


def test_an_interrupt_in_a_task_ends_the_rounds_at_once():
    """A KeyboardInterrupt (Ctrl-C) raised in a task reaches the caller at once, the other tasks left
    unfinished (an ordinary error waits for them: the test above), and a later lockstep runs normally."""
    nominal, data = _record(n=120)
    sim = ModelSimulator(nominal, data, DiagnosisSettings())
    done = []

    def slow():
        for k in (1.0, 1.1, 1.2, 1.3):
            sim.run([{"gain": k}])
        done.append("slow")

    def interrupted():
        sim.run([{"gain": 0.9}])
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        in_lockstep([slow, interrupted], sim)
    assert done == []
    assert in_lockstep([lambda: 1, lambda: 2], sim) == [1, 2]


def test_merged_rows_are_bit_identical_and_the_memo_returns_copies():
    """Batches merged into one engine call give each batch's rows bit-identical to the batch alone (several
    Jacobian-like batches of per-candidate plants; grid batches on the nominal plant); a batch whose kernel
    call would pass MERGE_ROWS rows is not merged. The memo answers a repeated batch with equal arrays
    without the engine, and a caller's change to them does not reach it."""
    nominal, data = _record(n=150)
    sim = ModelSimulator(nominal, data, DiagnosisSettings())

    def plants(f: float, k: int) -> list[TransferFunctionPlant]:
        return [TransferFunctionPlant(num=[2.0 * f], den=[5.0 * (1 + 0.01 * i), 1.0]) for i in range(k)]

    requests = [
        (sim, [{}] * 3, plants(1.0, 3)),
        (sim, [{"backlash": 0.1}] * 2, plants(1.1, 2)),
        (sim, [{"offset": 0.1 * i} for i in range(5)], None),
        (sim, [{"sensor_clip": 2.0 + i} for i in range(4)], None),
    ]
    loops = [r[0].loops(r[1], r[2]) for r in requests]
    groups = [r[0].merge_groups(r[1], lp) for r, lp in zip(requests, loops, strict=True)]
    assert groups[0] == {(0.0, math.inf, ()): ("", 3)}  # several plants: the per-candidate path
    pairs = [(r[0], r[1], lp) for r, lp in zip(requests, loops, strict=True)]
    merged = ModelSimulator.run_merged(pairs[:2]) + ModelSimulator.run_merged(pairs[2:])
    for (s_, eff, pl), (y, _) in zip(requests, merged, strict=True):
        assert np.array_equal(y, s_._simulate(eff, pl)[0])
    wide = [{"offset": 0.01 * i} for i in range(MERGE_ROWS + 1)]
    assert sim.merge_groups(wide, sim.loops(wide, None)) is None

    calls = [0]
    real = sim._simulate

    def counted(*a):
        calls[0] += 1
        return real(*a)

    sim._simulate = counted  # type: ignore[method-assign]
    y1 = sim.run([{"dead_time": 0.7}])[0]
    y1[0, :] = 0.0
    y2 = sim.run([{"dead_time": 0.7}])[0]
    assert calls[0] == 1 and np.any(y2 != 0.0)
    assert np.array_equal(y2, real([{"dead_time": 0.7}], None)[0])


def test_friction_rows_merge_bit_identically_and_nested_lockstep_equals_sequential(monkeypatch):
    """Friction rows (Coulomb and Stribeck, the friction loop's engine calls) of independent batches merge
    into one call with each batch's rows bit-identical to the batch alone, where every merged friction call
    has one plant; a batch of another plant's friction rows is not merged with them. A task that starts
    tasks of its own (a nested in_lockstep: the Stribeck curve's starts) gets the same results as the same
    tasks one after the other, and its tasks' friction runs share engine calls."""
    nominal, data = _record(n=120)
    sim = ModelSimulator(nominal, data, DiagnosisSettings())
    rub = [
        [{"friction": 0.05}],
        [{"friction": 0.08}, {"friction": 0.03, "stribeck": 0.04, "stribeck_velocity": 0.2}],
        [{"friction": 0.02, "stribeck": 0.01, "stribeck_velocity": 0.5}, {"dead_time": 1.0}],
    ]
    loops = [sim.loops(e, None) for e in rub]
    groups = [sim.merge_groups(e, lp) for e, lp in zip(rub, loops, strict=True)]
    assert all(g is not None for g in groups)
    merged = ModelSimulator.run_merged([(sim, e, lp) for e, lp in zip(rub, loops, strict=True)])
    for eff, (y, _) in zip(rub, merged, strict=True):
        assert np.array_equal(y, sim._simulate(eff, None)[0])
    other = [TransferFunctionPlant(num=[2.1], den=[5.0, 1.0])]
    g_other = sim.merge_groups(rub[0], sim.loops(rub[0], other))
    assert g_other is not None and g_other.keys() == groups[0].keys()
    assert next(iter(g_other.values()))[0] != next(iter(groups[0].values()))[0]  # another plant: apart

    calls = _count_engine_calls(monkeypatch, "fopidlab.diagnosis.friction.simulate_loops")

    def fits(nested: bool):
        s2 = ModelSimulator(nominal, data, DiagnosisSettings())
        fitter = Fitter(s2, DiagnosisSettings())
        starts = [{"friction": f, "stribeck": 0.02, "stribeck_velocity": 0.3} for f in (0.03, 0.06, 0.1)]

        def parent():
            tasks = [partial(fitter.refine, e, max_evals=12) for e in starts]
            return in_lockstep(tasks, s2) if nested else [t() for t in tasks]

        calls[0] = 0
        out = in_lockstep([parent, partial(fitter.fit_one, {}, "gain")], s2)
        return out, calls[0]

    nested, n_nested = fits(True)
    flat, n_flat = fits(False)
    assert nested == flat
    assert n_nested < 0.6 * n_flat, (n_nested, n_flat)


def test_compiled_loops_equal_the_python_loops():
    """The rate limiter and the sensor play, compiled, against the Python loops they replaced (NaN and
    infinite samples included), and the leading-zero trim against np.trim_zeros."""
    rng = np.random.default_rng(11)

    def rate_ref(u, step):
        v, prev = np.empty_like(u), 0.0
        for k, x in enumerate(u):
            prev = prev + min(max(x - prev, -step), step)
            v[k] = prev
        return v

    def play_ref(y, h):
        z, out = np.zeros(y.shape[0]), np.empty_like(y)
        for k in range(y.shape[1]):
            z = np.minimum(np.maximum(z, y[:, k] - h[:, 0]), y[:, k] + h[:, 0])
            out[:, k] = z
        return out

    for trial in range(20):
        u = 3.0 * rng.normal(size=200)
        y = rng.normal(size=(3, 200))
        if trial % 4 == 0:
            u[17], y[1, 40], y[2, 90:] = np.nan, np.nan, np.inf
        rate = float(rng.uniform(0.05, 20.0))
        h = rng.uniform(0.0, 0.5, size=(3, 1))
        assert np.array_equal(rate_limited(u, rate, 0.1), rate_ref(u, rate * 0.1), equal_nan=True)
        assert np.array_equal(_play(y, h), play_ref(y, h), equal_nan=True)
    for a in ([0.0, 0.0, 2.0, 1.0], [1.0, 0.0], [-0.0, 3.0], [0.0, np.nan], [0.0, 0.0]):
        x = np.asarray(a)
        assert np.array_equal(_trimmed(a), np.trim_zeros(x, "f"), equal_nan=True)


def _closed_record(n: int = 150, seed: int = 4) -> tuple[Loop, Data]:
    """A closed loop (2 / (5 s + 1) behind 0.2 s, a PID with a derivative, dt 0.1 s, 10 sub-steps) on two
    reference steps, recorded with a dead time of 0.3 s more and a backlash of 0.05, 1 % noise."""
    from fopidlab.models.controllers import PID

    rng = np.random.default_rng(seed)
    nominal = Loop(TransferFunctionPlant(num=[2.0], den=[5.0, 1.0], delay=0.2), PID(kp=1.5, ki=0.4, kd=0.3))
    r = np.where(np.arange(n) >= 10, 1.0, 0.0) + np.where(np.arange(n) >= 80, 0.5, 0.0)
    data = Data(t=np.arange(n) * 0.1, y=np.zeros(n), u=None, r=r, dt=0.1, kind="closed", y_offset=0.0,
                u_offset=0.0, source="lockstep-closed")  # fmt: skip
    return _measured(nominal, data, {"dead_time": 0.3, "backlash": 0.05}, rng)


def test_closed_loop_batches_merge_when_their_kernel_calls_share_the_schedule(monkeypatch):
    """A closed-loop record's batches merge where each kernel call (a chain of operators) has the same one
    plant or several in both and the same longest dead time (its sub-step schedule): the merged rows are
    bit-identical to each batch alone; batches of another longest dead time do not merge. The single
    effects' fits in lockstep equal them one after the other, in fewer engine calls."""
    import fopidlab.diagnosis.lockstep as lockstep_module
    import fopidlab.diagnosis.replay as replay

    nominal, data = _closed_record()
    s = DiagnosisSettings()
    sim = ModelSimulator(nominal, data, s)

    def plants(f: float, k: int) -> list[TransferFunctionPlant]:
        return [
            TransferFunctionPlant(num=[2.0 * f], den=[5.0 * (1 + 0.01 * i), 1.0], delay=0.2) for i in range(k)
        ]

    requests = [
        (sim, [{}] * 3, plants(1.0, 3)),
        (sim, [{"backlash": 0.1}] * 2, plants(1.1, 2)),
        (sim, [{"offset": 0.1 * i} for i in range(4)], None),
        (sim, [{"backlash": 0.02 * (i + 1)} for i in range(3)], None),
    ]
    loops = [r[0].loops(r[1], r[2]) for r in requests]
    groups = [r[0].merge_groups(r[1], lp) for r, lp in zip(requests, loops, strict=True)]
    assert groups[0] == {("closed", ()): ("|longest 0.2", 3)}  # several plants
    assert groups[2] == {("closed", ()): (f"{replay.plant_key(nominal.plant)}|longest 0.2", 4)}
    pairs = [(r[0], r[1], lp) for r, lp in zip(requests, loops, strict=True)]
    merged = ModelSimulator.run_merged(pairs[:2]) + ModelSimulator.run_merged(pairs[2:])
    for (s_, eff, pl), (y, u) in zip(requests, merged, strict=True):
        alone = s_._simulate(eff, pl)
        assert np.array_equal(y, alone[0]) and np.array_equal(u, alone[1])
    later = [{"dead_time": 0.1}, {"dead_time": 0.2}]  # the nominal chain, a longer schedule
    g_later = sim.merge_groups(later, sim.loops(later, None))
    assert g_later == {("closed", ()): ("|longest 0.4", 2)}
    assert not lockstep_module._compatible(dict(groups[0]), g_later)

    def stage1(together: bool):
        calls = _count_engine_calls(monkeypatch, "fopidlab.diagnosis.replay.simulate_closed_loop")
        sim = ModelSimulator(nominal, data, s)
        fitter = Fitter(sim, s)
        ref0 = fitter.score({}, (math.inf, math.inf, None)).ref
        tasks = [
            partial(fit_and_score, fitter, {}, n, ref0) for n in ("backlash", "dead_zone", "offset", "gain")
        ]
        got = _fingerprint(in_lockstep(tasks, sim) if together else [t() for t in tasks])
        monkeypatch.undo()
        return got, calls[0]

    (together, n_together), (alone, n_alone) = stage1(True), stage1(False)
    assert together == alone
    assert n_together < n_alone, (n_together, n_alone)


def test_batches_of_two_records_in_one_round_are_not_merged():
    """A round's requests merge only on one record (and one settings object): two simulators of records
    of the same length, with kernel calls that would merge, each get their own record's rows."""
    from fopidlab.diagnosis.lockstep import _execute

    nominal, data_a = _record(n=120, seed=3)
    _, data_b = _record(n=120, seed=8)
    s = DiagnosisSettings()
    sim_a, sim_b = ModelSimulator(nominal, data_a, s), ModelSimulator(nominal, data_b, s)
    eff = [{"backlash": 0.05}, {"backlash": 0.1}]
    assert sim_a.merge_groups(eff, sim_a.loops(eff, None)) == sim_b.merge_groups(eff, sim_b.loops(eff, None))
    got = _execute([(sim_a, eff, None, ("a",)), (sim_b, eff, None, ("b",))])
    for sim, (y, _) in zip((sim_a, sim_b), got, strict=True):
        assert np.array_equal(y, sim._simulate(eff, None)[0])
    assert not np.array_equal(got[0][0], got[1][0])  # (the two records' inputs differ)
