"""Independent fits advancing together, their simulations merged into one engine call per round.

A diagnosis fits many candidates that do not depend on each other (every catalogue effect alone, every
effect set again with the nominal model re-estimated, a profile's starting sizes). Each fit is a sequence
of small simulations -- one model for a least-squares residual, a handful for its Jacobian -- and the
engine's cost per call is nearly flat in the number of candidates it simulates (its per-step work is
shared by a block of lanes): a record's diagnosis spent most of its time in calls of one to four lanes.

:func:`in_lockstep` runs each task in a greenlet of its own (a coroutine with its own stack, in the
calling thread); a task's call of :meth:`fopidlab.diagnosis.replay.ModelSimulator.run` switches back to
the caller, which resumes every live task until each has asked for one (or finished), runs them as one
merged engine call (:meth:`~fopidlab.diagnosis.replay.ModelSimulator.run_merged`) and resumes each with
its rows. The tasks never run a simulation themselves, and each task sees exactly the sequence of results
it would see alone (a row's arithmetic only by the engine's per-candidate-plant path, within a few ulps of
the same row simulated alone). The schedule is fixed: tasks advance in index order, a round holds every
live task's request.

Why greenlets: the fits are scipy's (``least_squares``, ``minimize``), which call their objective
themselves, so a task must be suspended inside that call; generators cannot, threads can but cost more
than the merging saves. With one thread per task every round was a convoy of GIL and futex hand-offs
(~300,000 context switches in four servo diagnoses, 30-50 % more CPU than the same fits run one after
another: docs/performance.md, round 15); a greenlet switch is a stack swap in the same thread.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import greenlet
import numpy as np

if TYPE_CHECKING:
    from fopidlab.diagnosis.replay import ModelSimulator
    from fopidlab.models.plants import Plant

T = TypeVar("T")

#: the most rows of one kernel call in a merged call
#: (:meth:`~fopidlab.diagnosis.replay.ModelSimulator.merge_groups`): a block of up to 35 lanes gave every
#: lane bit-identical to the same row in a block of 10; 40 and more did not
MERGE_ROWS = 24

Request = tuple["ModelSimulator", Sequence[dict[str, float]], "Sequence[Plant] | None", tuple]
Result = tuple[np.ndarray, "np.ndarray | None"]

class _Task(greenlet.greenlet):
    """A lockstep task: its rounds and index (what :func:`current` and :func:`worker_index` read)."""

    rounds: _Rounds
    index: int


class _Rounds:
    """The rounds of one outermost :func:`in_lockstep`, served by the greenlet that called it: the
    requests of the live tasks, and the tasks to resume next (each with the value its switch returns)."""

    def __init__(self) -> None:
        self.server = greenlet.getcurrent()
        self.next_index = 0
        #: the unfinished tasks (the live ones and those waiting for their nested tasks)
        self.tasks: dict[int, _Task] = {}
        self.pending: dict[int, Request] = {}
        #: task index -> what its switch returns when it is resumed (its rows, or None: a task not started
        #: yet, or one whose nested tasks have finished)
        self.runnable: dict[int, Any] = {}
        #: a suspended task (waiting for its nested tasks) -> how many of them are unfinished
        self.waiting: dict[int, int] = {}
        self.parent_of: dict[int, int] = {}

    def spawn(self, work: Callable[[int], None], n: int, parent: int | None) -> None:
        """``n`` new live tasks running ``work(k)``, k = 0 .. n - 1 (``parent``'s nested ones, or none)."""
        for k in range(n):
            i = self.next_index + k
            task = _Task(run=_bind(work, k), parent=self.server)
            task.rounds, task.index = self, i
            self.tasks[i] = task
            self.runnable[i] = None
            if parent is not None:
                self.parent_of[i] = parent
        self.next_index += n

    def submit(self, i: int, request: Request) -> Result:
        """Task ``i``'s simulation: wait for its round, return its rows (or raise what its call raised)."""
        self.pending[i] = request
        got = self.server.switch()
        if isinstance(got, BaseException):
            raise got
        return got

    def wait_nested(self, i: int, n: int) -> None:
        """Task ``i`` waits for its ``n`` nested tasks: the rounds go on without it."""
        self.waiting[i] = n
        self.server.switch()

    def _finished(self, i: int) -> None:
        del self.tasks[i]
        parent = self.parent_of.pop(i, None)
        if parent is not None:
            self.waiting[parent] -= 1
            if not self.waiting[parent]:
                del self.waiting[parent]
                self.runnable[parent] = None

    def serve(self) -> None:
        """The calling greenlet's loop: resume the tasks in index order until every live one has asked for
        a simulation, run the round as one merged engine call, until every task has finished."""
        while True:
            while self.runnable:
                i = min(self.runnable)
                value = self.runnable.pop(i)
                task = self.tasks[i]
                task.switch(value)
                if task.dead:
                    self._finished(i)
            if not self.pending:
                if self.tasks:  # (cannot happen: an unfinished task is pending, runnable or waiting on one)
                    raise RuntimeError("lockstep: unfinished tasks that neither ask nor finish")
                return
            batch = sorted(self.pending.items())
            self.pending.clear()
            answers = _execute([r for _, r in batch])
            for (i, _), a in zip(batch, answers, strict=True):
                self.runnable[i] = a


def _bind(work: Callable[[int], None], k: int) -> Callable[..., None]:
    """A task's body; its first switch's value (None) is dropped."""
    return lambda *_: work(k)


def _execute(requests: list[Request]) -> list[Result | BaseException]:
    """Each request's (y, u): those whose rows stay bit-identical in one merged call (the same kernel-call
    paths and, in a closed loop, schedules: :meth:`~fopidlab.diagnosis.replay.ModelSimulator.merge_groups`)
    merged, greedily in task order; the others alone, and alone again when a merged call raises, so that an
    error reaches only the task whose call raised it."""
    out: list[Result | BaseException | None] = [None] * len(requests)
    # (the record and settings simulated, kernel calls, requests): a merged call simulates one record
    buckets: list[tuple[tuple[int, int], dict[tuple, tuple[str, int]] | None, list[int]]] = []
    loops = []
    for j, (sim, eff, plants, _) in enumerate(requests):
        try:
            lps = sim.loops(eff, plants)
        except Exception as err:
            out[j], lps = err, []
        loops.append(lps)
        groups = sim.merge_groups(eff, lps) if out[j] is None else None
        record = (id(sim.data), id(sim.settings))
        if groups is not None:
            for of, merged, members in buckets:
                if of == record and merged is not None and _compatible(merged, groups):
                    for g, (plant, rows) in groups.items():
                        merged[g] = (plant, rows + merged[g][1] if g in merged else rows)
                    members.append(j)
                    break
            else:
                buckets.append((record, dict(groups), [j]))
        else:
            buckets.append((record, None, [j]))
    for _, _, members in buckets:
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
    """The rounds this greenlet's simulations go to (None: not a lockstep task, simulate directly)."""
    g = greenlet.getcurrent()
    return g.rounds if isinstance(g, _Task) else None


def worker_index() -> int:
    g = greenlet.getcurrent()
    assert isinstance(g, _Task)
    return g.index


def in_lockstep(tasks: Sequence[Callable[[], T]], sim: ModelSimulator | None = None) -> list[T]:
    """``[t() for t in tasks]``, the tasks advancing together (module docstring). A single task and the
    tasks on a record whose batches cannot merge (a sampled controller's closed loop:
    :attr:`~fopidlab.diagnosis.replay.ModelSimulator.mergeable`) run directly. A nested call (a task
    that starts tasks of its own: the Stribeck curve's starts within the friction candidate's fit) adds
    its tasks to the rounds the calling task is in, which waits for them outside the rounds. An exception
    of a task is raised here, the first task's first, once every task has finished."""
    if len(tasks) < 2 or (sim is not None and not sim.mergeable):
        return [t() for t in tasks]
    outer = current()
    rounds = outer if outer is not None else _Rounds()
    results: list[Any] = [None] * len(tasks)
    errors: list[BaseException | None] = [None] * len(tasks)

    def work(k: int) -> None:
        try:
            results[k] = tasks[k]()
        except Exception as err:  # (raised below, in the caller, once every task has finished)
            errors[k] = err  # (a KeyboardInterrupt reaches the serving greenlet at once, ending the rounds)

    if outer is not None:
        parent = worker_index()
        rounds.spawn(work, len(tasks), parent)
        rounds.wait_nested(parent, len(tasks))
    else:
        rounds.spawn(work, len(tasks), None)
        rounds.serve()
    for err in errors:
        if err is not None:
            raise err
    return results
