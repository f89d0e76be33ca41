"""Independent fits advancing together, their simulations merged into one engine call per round.

A diagnosis fits many candidates that do not depend on each other (every catalogue effect alone, every
effect set again with the nominal model re-estimated, a profile's starting sizes). Each fit is a sequence
of small simulations -- one model for a least-squares residual, a handful for its Jacobian -- and the
engine's cost per call is nearly flat in the number of candidates it simulates (its per-step work is
shared by a block of lanes): a record's diagnosis spent most of its time in calls of one to four lanes.

:func:`in_lockstep` runs each task in a thread of its own; a task's call of
:meth:`fopidlab.diagnosis.replay.ModelSimulator.run` is handed to the calling thread, which waits until every
live task has asked for one (or finished), runs them as one merged engine call
(:meth:`~fopidlab.diagnosis.replay.ModelSimulator.run_merged`) and hands each its rows. The threads never run
a simulation themselves, and each task sees exactly the sequence of results it would see alone (a row's
arithmetic only by the engine's per-candidate-plant path, within a few ulps of the same row simulated alone),
so the result does not depend on the threads' timing. Why threads and not a rewrite of the fits as
coroutines: the fits are scipy's (``least_squares``, ``minimize``), which call their objective themselves.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

if TYPE_CHECKING:
    from fopidlab.diagnosis.replay import ModelSimulator
    from fopidlab.models.plants import Plant

T = TypeVar("T")

#: the most rows of one kernel call in a merged call
#: (:meth:`~fopidlab.diagnosis.replay.ModelSimulator.merge_groups`): a block of up to 35 lanes gave every
#: lane bit-identical to the same row in a block of 10; 40 and more did not
MERGE_ROWS = 24

#: what a lockstep worker thread knows of itself (:func:`current`)
_WORKER = threading.local()

Request = tuple["ModelSimulator", Sequence[dict[str, float]], "Sequence[Plant] | None", tuple]
Result = tuple[np.ndarray, "np.ndarray | None"]


class _Rounds:
    """The rounds of one :func:`in_lockstep`: the requests of the live tasks, their answers. Each task waits
    on an event of its own and only the serving thread on the condition (a shared condition woke every task
    at every answer: ~n^2 wake-ups a round)."""

    def __init__(self, n: int) -> None:
        self.cond = threading.Condition()
        self.live = set(range(n))
        self.pending: dict[int, Request] = {}
        self.answers: dict[int, Result | BaseException] = {}
        self.ready = {i: threading.Event() for i in range(n)}
        self.next_index = n
        #: tasks waiting for tasks of their own (a nested :func:`in_lockstep`): not live, not finished
        self.suspended = 0

    def spawn(self, n: int) -> list[int]:
        """``n`` new live tasks (a nested :func:`in_lockstep`'s), their indices."""
        with self.cond:
            ids = list(range(self.next_index, self.next_index + n))
            self.next_index += n
            for i in ids:
                self.ready[i] = threading.Event()
                self.live.add(i)
            return ids

    def suspend(self, i: int) -> None:
        """Task ``i`` waits for its nested tasks: the rounds go on without it."""
        with self.cond:
            self.live.discard(i)
            self.suspended += 1
            if len(self.pending) >= len(self.live):
                self.cond.notify()

    def resume(self, i: int) -> None:
        with self.cond:
            self.live.add(i)
            self.suspended -= 1

    def submit(self, i: int, request: Request) -> Result:
        """Task ``i``'s simulation: wait for its round, return its rows (or raise what its call raised)."""
        self.ready[i].clear()
        with self.cond:
            self.pending[i] = request
            if len(self.pending) >= len(self.live):
                self.cond.notify()
        self.ready[i].wait()
        got = self.answers.pop(i)
        if isinstance(got, BaseException):
            raise got
        return got

    def done(self, i: int) -> None:
        with self.cond:
            self.live.discard(i)
            if len(self.pending) >= len(self.live):
                self.cond.notify()

    def serve(self) -> None:
        """The calling thread's loop: one merged engine call per round, until every task has finished."""
        while True:
            with self.cond:
                # (no live task but a suspended one: its nested tasks have finished, it has not resumed)
                while len(self.pending) < len(self.live) or (not self.live and self.suspended):
                    self.cond.wait()
                if not self.live:
                    return
                batch = sorted(self.pending.items())
                self.pending.clear()
            answers = _execute([r for _, r in batch])
            for (i, _), a in zip(batch, answers, strict=True):
                self.answers[i] = a
                self.ready[i].set()


def _execute(requests: list[Request]) -> list[Result | BaseException]:
    """Each request's (y, u): those whose rows stay bit-identical in one merged call (open loop, the same
    kernel-call paths: :meth:`~fopidlab.diagnosis.replay.ModelSimulator.merge_groups`) merged, greedily in
    task order; the others alone, and alone again when a merged call raises, so that an error reaches only
    the task whose call raised it."""
    out: list[Result | BaseException | None] = [None] * len(requests)
    buckets: list[tuple[dict[tuple, tuple[str, int]] | None, list[int]]] = []  # (kernel calls, requests)
    loops = []
    for j, (sim, eff, plants, _) in enumerate(requests):
        try:
            lps = sim.loops(eff, plants)
        except Exception as err:
            out[j], lps = err, []
        loops.append(lps)
        groups = sim.merge_groups(eff, lps) if out[j] is None else None
        if groups is not None:
            for merged, members in buckets:
                if merged is not None and _compatible(merged, groups):
                    for g, (plant, rows) in groups.items():
                        merged[g] = (plant, rows + merged[g][1] if g in merged else rows)
                    members.append(j)
                    break
            else:
                buckets.append((dict(groups), [j]))
        else:
            buckets.append((None, [j]))
    for _, members in buckets:
        if len(members) > 1:
            head = requests[members[0]][0]
            got: list[Result] | None
            try:
                got = type(head).run_merged([(requests[j][0], requests[j][1], loops[j]) for j in members])
            except Exception:  # each request alone below: the error reaches the task that caused it
                got = None
            if got is not None:
                for j, one in zip(members, got, strict=True):
                    out[j] = one
                continue
        for j in members:
            if out[j] is not None:
                continue
            sim, eff, plants, _ = requests[j]
            try:
                out[j] = sim._simulate(eff, plants)
            except Exception as err:
                out[j] = err
    for (sim, _, _, key), res in zip(requests, out, strict=True):
        if isinstance(res, tuple):
            sim.memo.put(key, res)
    assert all(r is not None for r in out)
    return [r for r in out if r is not None]


def _compatible(merged: dict[tuple, tuple[str, int]], groups: dict[tuple, tuple[str, int]]) -> bool:
    """Can a request's kernel calls (``groups``) join a bucket's (``merged``) bit-identically: every shared
    kernel call on the same one plant, or on several in both, and within :data:`MERGE_ROWS` rows?"""
    for g, (plant, rows) in groups.items():
        if g in merged and (merged[g][0] != plant or merged[g][1] + rows > MERGE_ROWS):
            return False
    return True


def current() -> _Rounds | None:
    """The rounds this thread's simulations go to (None: not a lockstep task, simulate directly)."""
    return getattr(_WORKER, "rounds", None)


def worker_index() -> int:
    return int(_WORKER.index)


def in_lockstep(tasks: Sequence[Callable[[], T]], sim: ModelSimulator | None = None) -> list[T]:
    """``[t() for t in tasks]``, the tasks advancing together (module docstring). A single task and the
    tasks on a closed-loop record's ``sim`` (nothing to merge:
    :meth:`~fopidlab.diagnosis.replay.ModelSimulator.merge_groups`) run directly. A nested call (a task
    that starts tasks of its own: the Stribeck curve's starts within the friction candidate's fit) adds
    its tasks to the rounds the calling task is in, which waits for them outside the rounds. An exception
    of a task is raised here, the first task's first, once every task has finished."""
    if len(tasks) < 2 or (sim is not None and sim.closed):
        return [t() for t in tasks]
    outer = current()
    rounds = outer if outer is not None else _Rounds(len(tasks))
    ids = rounds.spawn(len(tasks)) if outer is not None else list(range(len(tasks)))
    results: list[Any] = [None] * len(tasks)
    errors: list[BaseException | None] = [None] * len(tasks)

    def work(k: int) -> None:
        _WORKER.rounds, _WORKER.index = rounds, ids[k]
        try:
            results[k] = tasks[k]()
        except BaseException as err:
            errors[k] = err
        finally:
            rounds.done(ids[k])

    threads = [threading.Thread(target=work, args=(k,), daemon=True) for k in range(len(tasks))]
    if outer is not None:
        parent = worker_index()
        rounds.suspend(parent)  # (after its tasks are live: the rounds never run dry in between)
    for t in threads:
        t.start()
    if outer is None:
        rounds.serve()
    for t in threads:
        t.join()
    if outer is not None:
        rounds.resume(parent)
    for err in errors:
        if err is not None:
            raise err
    return results
