"""Common machinery of the population-based optimisers.

The design follows the template idea of mealpy (one base class owns the main loop, each algorithm
only writes its population update) without mealpy's per-agent evaluation and parallel-mode branches:
the whole population is evaluated in ONE call of a vectorised cost function, which is what the
compiled batch simulator of :mod:`fopidlab` needs.

Loop owned by :meth:`Optimizer.search` (an ask/tell generator: it yields every population with its cutoffs and
is sent its costs, so the caller decides how populations are evaluated; :meth:`Optimizer.minimize` drives one
search,
:meth:`Optimizer.minimize_many` drives several in lockstep with one concatenated cost call per iteration)::

    x  <- uniform(lower, upper), shape (n_agents, D)        # initial population
    f  <- cost(x)                                           # evaluation 0
    initialize(state, rng)                                  # algorithm memory (velocities, flames, ...)
    for t in 1..n_iter:
        x_new <- step(state, t, rng)                        # the algorithm's update (abstract)
        x_new <- repair(x_new, state)                       # bounds handling (default: clip)
        c     <- max(cutoff(state), best_cost)              # per candidate: above it no value matters
        f_new <- cost(x_new, c)                             # one vectorised evaluation (yield / send)
        update(state, x_new, f_new)                         # default: replace population (no greedy)
        best-so-far tracking, history[t]

Budget: ``n_agents * (n_iter + 1)`` cost evaluations for every registered algorithm.

Early stopping (exact). Each algorithm declares, from its state, per candidate of the next population, the
*cutoff*: a value such that any exact cost at or above it leads to the same decisions as any other value at
or above it (:meth:`Optimizer.cutoff`; default +inf: every value matters). A cost wrapped in
:class:`StoppableCost` receives the cutoffs and may return, for a candidate whose exact cost is >= its cutoff,
any value >= the cutoff instead (a monotone integral cost stops simulating it once its running integral has
passed the cutoff, see :func:`fopidlab.tuning.runner.population_cost`); below the cutoff it must return the
exact value. The cutoff is never below the best-so-far cost, so best tracking is unaffected: best_x,
best_cost, history and every later population are identical with and without early stopping; only
``final_cost`` (the last population's values) may then hold such lower bounds.

Constraints (Deb's feasibility rule). A cost may return ``(P, 2)`` instead of ``(P,)``: per candidate its
objective and its total constraint violation (>= 0; 0 = feasible). The base class turns the pair into one
*feasibility key* (:func:`feasibility_key`): the objective for a feasible candidate, and for an infeasible one
``INFEASIBLE * (1 + log1p(violation))``, above every finite objective a cost can return. Keys order the
candidates exactly as Deb (2000) compares them -- a feasible candidate beats an infeasible one, two feasible
ones compare by objective, two infeasible ones by violation -- so every comparison an algorithm makes on
``state.cost`` (``<``, ``argmin``, sorting its memories) *is* Deb's rule, in every algorithm, with no code of
its own. (ALO's roulette wheel reads cost magnitudes: an infeasible antlion gets a weight about 1e-300 of a
feasible one's, i.e. it is picked only when no feasible antlion is left, still ordered by violation.) The
cutoffs sent with a population are keys too: a cutoff below ``INFEASIBLE`` is an objective level (a candidate
known to be infeasible is already past it, whatever its objective), one above it a violation level
(:func:`violation_cutoff`). ``OptimResult.best_objective`` / ``best_violation`` give the best's pair.

Randomness: every random number is drawn from the ``rng`` argument (a ``numpy.random.Generator``);
no global random state is used, so a seed fully determines a run.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass, field
from numbers import Integral, Real
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

CostFn = Callable[[np.ndarray], np.ndarray]
"""Vectorised cost: ``(P, D)`` positions -> ``(P,)`` finite costs (failures mapped to a finite penalty), or
``(P, 2)``: objective and total constraint violation per candidate (Deb's rule, module docstring)."""

INFEASIBLE: float = 1e300
"""The feasibility key of an infeasible candidate starts here: above every finite objective (costs are
clipped at their finite penalty, at most 1e15 for the shipped ones), and ``INFEASIBLE * (1 + log1p(v))``
stays finite for any finite violation, so sums and means of keys (ALO's roulette) do not overflow."""


def feasibility_key(objective: ArrayLike, violation: ArrayLike) -> np.ndarray:
    """Deb's feasibility rule as one number per candidate (module docstring): smaller is better."""
    f = np.asarray(objective, dtype=float)
    v = np.asarray(violation, dtype=float)
    return np.where(v > 0.0, INFEASIBLE * (1.0 + np.log1p(np.maximum(v, 0.0))), f)


def violation_cutoff(cutoff: ArrayLike) -> np.ndarray:
    """The violation level of a key cutoff: a candidate with a violation at or above it has a key at or
    above the cutoff (so its objective does not matter); 0 for a cutoff below :data:`INFEASIBLE` (every
    infeasible candidate is past it), +inf for an infinite cutoff."""
    c = np.asarray(cutoff, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        v = np.expm1(c / INFEASIBLE - 1.0)
    return np.where(c < INFEASIBLE, 0.0, np.where(np.isfinite(c), v, np.inf))


class StoppableCost:
    """A vectorised cost that accepts per-candidate cutoffs: ``fn(x (P, D), cutoff (P,)) -> (P,)``.

    Contract: where the exact cost of row i is below ``cutoff[i]`` the exact cost is returned; elsewhere any
    value >= ``cutoff[i]`` may be (so the evaluation of that row may stop early). Called with one argument
    (as a plain :data:`CostFn`), it evaluates every row exactly.
    """

    def __init__(self, fn: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
        self.fn = fn

    def __call__(self, x: np.ndarray, cutoff: np.ndarray | None = None) -> np.ndarray:
        return self.fn(x, np.full(x.shape[0], np.inf) if cutoff is None else cutoff)


class Ask(NamedTuple):
    """What a search asks for: a population ``x`` ``(P, D)`` and, per row, the cutoff above which its exact
    cost does not matter (see :class:`StoppableCost`)."""

    x: np.ndarray
    cutoff: np.ndarray


Search = Generator[Ask, np.ndarray, "OptimResult"]
"""An optimisation in ask/tell form: yields :class:`Ask` (population ``(P, D)`` and cutoffs ``(P,)``), is sent
the costs ``(P,)``, returns the :class:`OptimResult` (see :meth:`Optimizer.search`)."""


@dataclass
class OptimResult:
    """Outcome of :meth:`Optimizer.minimize`.

    Attributes:
        best_x: best position ever evaluated, shape ``(D,)`` (bit-identical to a row passed to the cost).
        best_cost: its cost.
        n_evals: number of cost evaluations (rows passed to the cost function).
        history: best-so-far cost after the initial population (index 0) and after each iteration,
            shape ``(n_iter + 1,)``; non-increasing.
        final_x: last evaluated population, shape ``(n_agents, D)``.
        final_cost: its costs, shape ``(n_agents,)`` (with a :class:`StoppableCost`, a value at or above
            its cutoff may be a lower bound of the exact cost).
        algorithm: registry name of the algorithm.
        hyper: all hyperparameters used (``n_agents``, ``n_iter`` and the algorithm's own).
        best_objective, best_violation: the best's objective and constraint violation (a constrained cost,
            see :func:`feasibility_key`; then ``best_cost``, ``history`` and ``final_cost`` are keys);
            without constraints ``best_cost`` and 0.
    """

    best_x: np.ndarray
    best_cost: float
    n_evals: int
    history: np.ndarray
    final_x: np.ndarray
    final_cost: np.ndarray
    algorithm: str = ""
    hyper: dict[str, Any] = field(default_factory=dict)
    best_objective: float = math.nan
    best_violation: float = 0.0
    #: what an algorithm adds to its result (:meth:`Optimizer.finalize`; NSGA-II: its Pareto front)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return self.best_violation <= 0.0


@dataclass
class State:
    """Mutable search state handed to :meth:`Optimizer.step` / :meth:`Optimizer.update`.

    Attributes:
        x: current population (last evaluated positions), ``(P, D)``.
        cost: their costs, ``(P,)``.
        best_x, best_cost: best position/cost evaluated so far (maintained by the base class).
        lower, upper: bounds, ``(D,)``.
        n_iter: total number of iterations ``T`` (for schedules depending on ``t / T``).
        memory: algorithm-specific arrays (velocities, personal bests, flames, antlions, ...).
    """

    x: np.ndarray
    cost: np.ndarray
    best_x: np.ndarray
    best_cost: float
    lower: np.ndarray
    upper: np.ndarray
    n_iter: int
    memory: dict[str, Any] = field(default_factory=dict)

    @property
    def n_agents(self) -> int:
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        return self.x.shape[1]


def check_int(name: str, value: Any, minimum: int) -> int:
    """Validate an integer hyperparameter (bools rejected)."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def check_float(
    name: str,
    value: Any,
    lo: float = -np.inf,
    hi: float = np.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """Validate a real hyperparameter in ``[lo, hi]`` (open ends on request; bools and NaN rejected)."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{name} must lie in {lb}{lo}, {hi}{rb}, got {v}")
    return v


class Optimizer(ABC):
    """Population-based minimiser; subclasses implement :meth:`step` (and optionally the hooks).

    Args:
        n_agents: population size (>= ``min_agents``).
        n_iter: number of iterations after the initial population (>= 1).

    Subclasses declare their own hyperparameters as keyword arguments of ``__init__`` (so an unknown
    name raises ``TypeError``) and validate them (an invalid value raises ``ValueError``/``TypeError``).
    """

    name: ClassVar[str]
    doi: ClassVar[str]
    min_agents: ClassVar[int] = 2

    def __init__(self, n_agents: int = 30, n_iter: int = 100, **hyper: Any) -> None:
        if hyper:
            raise TypeError(f"{type(self).__name__} got unknown hyperparameter(s): {sorted(hyper)}")
        self.n_agents = check_int("n_agents", n_agents, self.min_agents)
        self.n_iter = check_int("n_iter", n_iter, 1)
        self.hyper: dict[str, Any] = {}

    # ------------------------------------------------------------------ public API
    @property
    def budget(self) -> int:
        """Number of cost evaluations of one :meth:`minimize` call."""
        return self.n_agents * (self.n_iter + 1)

    def hyperparameters(self) -> dict[str, Any]:
        """All settings of this optimiser (for logging / reproducibility)."""
        return {"n_agents": self.n_agents, "n_iter": self.n_iter, **self.hyper}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.hyperparameters().items())
        return f"{type(self).__name__}({args})"

    def minimize(
        self, cost: CostFn | StoppableCost, lower: ArrayLike, upper: ArrayLike, rng: np.random.Generator
    ) -> OptimResult:
        """Minimise ``cost`` over the box ``[lower, upper]``.

        Args:
            cost: vectorised cost, ``(P, D) -> (P,)`` finite values.
            lower, upper: bounds, scalars or ``(D,)`` arrays with ``lower < upper`` (D from their shape).
            rng: the only source of randomness.

        Raises:
            ValueError: bad bounds, or the cost returns a wrong shape or non-finite values.
            TypeError: ``rng`` is not a ``numpy.random.Generator``.
        """
        return drive([self.search(lower, upper, rng)], cost)[0]

    def minimize_many(
        self,
        cost: CostFn | StoppableCost,
        lower: ArrayLike,
        upper: ArrayLike,
        rngs: Sequence[np.random.Generator],
    ) -> list[OptimResult]:
        """Run ``len(rngs)`` independent minimisations in lockstep, one cost call per iteration for all.

        Why: the batched simulator's throughput grows with the population (its per-step overhead is paid
        once per call), so ten repeats of 30 agents evaluated as one population of 300 are several times
        faster than ten calls of 30. Each run has its own generator and its own state; the populations are
        only concatenated for the cost call and the costs split back, so -- for a cost whose value for a
        row does not depend on the other rows -- every result is bit-identical to
        ``minimize(cost, lower, upper, rng)`` with the same generator.
        """
        rngs = list(rngs)
        if not rngs:
            return []
        return drive([self.search(lower, upper, rng) for rng in rngs], cost)

    def search(self, lower: ArrayLike, upper: ArrayLike, rng: np.random.Generator) -> Search:
        """The optimisation as an ask/tell generator: it yields each population to evaluate, ``(P, D)``,
        receives its costs ``(P,)`` through ``send``, and returns the :class:`OptimResult`.

        The arguments are validated here, before the generator starts (so a bad call fails at once, not
        at the first ``next``). The caller owns the evaluation; :func:`drive` is the standard caller.
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator (use np.random.default_rng(seed))")
        lo, hi = _check_bounds(lower, upper)
        return self._search(lo, hi, rng)

    def _search(self, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator) -> Search:
        P, D, T = self.n_agents, lo.size, self.n_iter

        x = lo + rng.random((P, D)) * (hi - lo)
        x = np.clip(x, lo, hi)  # guards the rounding of lo + u (hi - lo) at u -> 1
        raw = yield Ask(x, np.full(P, np.inf))
        f = self.fitness(raw)
        n_evals = P
        k = self.rank_key(f)
        i = int(np.argmin(k))
        state = State(x=x, cost=f, best_x=x[i].copy(), best_cost=float(k[i]), lower=lo, upper=hi, n_iter=T)
        best_pair = _pair(raw, i)
        history = np.empty(T + 1)
        history[0] = state.best_cost
        self.initialize(state, rng)

        for t in range(1, T + 1):
            x_new = np.asarray(self.step(state, t, rng), dtype=float)
            if x_new.shape != (P, D):
                raise RuntimeError(f"{self.name}.step returned shape {x_new.shape}, expected {(P, D)}")
            x_new = self.repair(x_new, state)
            raw = yield Ask(x_new, self._cutoffs(state))
            f_new = self.fitness(raw)
            n_evals += P
            self.update(state, x_new, f_new)
            k = self.rank_key(f_new)
            i = int(np.argmin(k))
            if k[i] < state.best_cost:
                state.best_cost = float(k[i])
                state.best_x = x_new[i].copy()
                best_pair = _pair(raw, i)
            history[t] = state.best_cost

        return OptimResult(
            best_x=state.best_x,
            best_cost=state.best_cost,
            n_evals=n_evals,
            history=history,
            final_x=state.x,
            final_cost=state.cost,
            algorithm=self.name,
            hyper=self.hyperparameters(),
            best_objective=best_pair[0],
            best_violation=best_pair[1],
            extra=self.finalize(state),
        )

    def _cutoffs(self, state: State) -> np.ndarray:
        """The algorithm's cutoffs, never below the best-so-far cost (which the base class compares with)."""
        c = self.cutoff(state)
        if c is None:
            return np.full(state.n_agents, np.inf)
        c = np.broadcast_to(np.asarray(c, dtype=float), (state.n_agents,))
        return np.maximum(c, state.best_cost)

    # ------------------------------------------------------------------ algorithm hooks
    def fitness(self, raw: np.ndarray) -> np.ndarray:
        """What ``state.cost`` holds for the evaluated values: the costs ``(P,)``, or for ``(P, 2)``
        (objective, violation) Deb's feasibility keys (module docstring). A multi-objective algorithm
        overrides it (and :meth:`rank_key`) to keep the objective vectors."""
        if raw.ndim == 2 and raw.shape[1] != 2:
            raise ValueError(
                f"{self.name}: cost must return shape (P,) or (P, 2) (objective, violation), got {raw.shape}"
            )
        if raw.ndim == 2 and np.any(raw[:, 1] < 0.0):
            raise ValueError("cost returned a negative constraint violation")
        return _keys(raw)

    def rank_key(self, f: np.ndarray) -> np.ndarray:
        """``(P,)`` scalars the base class tracks the best-so-far and the history by (default: ``f``)."""
        return f

    def finalize(self, state: State) -> dict[str, Any]:
        """Extra results of the algorithm after the last iteration (default: none)."""
        return {}

    def cutoff(self, state: State) -> np.ndarray | float | None:
        """Per candidate of the population about to be evaluated (after :meth:`step`), the value at or above
        which its exact cost cannot change :meth:`update` or the next :meth:`step` (a scalar for all, or
        ``(P,)``); ``None`` (default): every value matters, no early stop. Must be exact, not a heuristic:
        an algorithm whose decisions read every value (a roulette wheel over the new population) returns
        ``None``."""
        return None

    def initialize(self, state: State, rng: np.random.Generator) -> None:  # noqa: B027 (optional hook)
        """Set up ``state.memory`` after the initial population has been evaluated (default: nothing)."""

    @abstractmethod
    def step(self, state: State, iteration: int, rng: np.random.Generator) -> np.ndarray:
        """Return the next population, ``(P, D)``, for iteration ``iteration`` in ``1..n_iter``.

        Must be vectorised over the population and draw randomness only from ``rng``. Must not modify
        ``state.x``/``state.cost`` in place (the base class hands them to :meth:`update`).
        """

    def repair(self, x: np.ndarray, state: State) -> np.ndarray:
        """Bounds handling of the proposed positions (default: clip to the box)."""
        return np.clip(x, state.lower, state.upper)

    def update(self, state: State, x_new: np.ndarray, f_new: np.ndarray) -> None:
        """Absorb the evaluated population (default: replace it, NO greedy selection)."""
        state.x = x_new
        state.cost = f_new


def _keys(raw: np.ndarray) -> np.ndarray:
    """Costs ``(P,)`` as they are, or ``(P, 2)`` (objective, violation) as feasibility keys."""
    return raw if raw.ndim == 1 else feasibility_key(raw[:, 0], raw[:, 1])


def _pair(raw: np.ndarray, i: int) -> tuple[float, float]:
    return (float(raw[i]), 0.0) if raw.ndim == 1 else (float(raw[i, 0]), float(raw[i, -1]))


def _check_bounds(lower: ArrayLike, upper: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    lo = np.atleast_1d(np.asarray(lower, dtype=float))
    hi = np.atleast_1d(np.asarray(upper, dtype=float))
    lo, hi = np.broadcast_arrays(lo, hi)
    if lo.ndim != 1 or lo.size == 0:
        raise ValueError(
            f"bounds must be scalars or 1-D arrays, got shapes {np.shape(lower)}, {np.shape(upper)}"
        )
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("bounds must be finite")
    if np.any(lo >= hi):
        raise ValueError("every lower bound must be strictly below its upper bound")
    return lo.copy(), hi.copy()


def drive(searches: Sequence[Search], cost: CostFn | StoppableCost) -> list[OptimResult]:
    """Run ask/tell searches (:meth:`Optimizer.search`) to completion, all together.

    Each round concatenates the populations of the searches still running into ONE cost call, validates
    the costs and sends each search its slice. Searches may differ in algorithm, population size and
    length (one that finishes drops out of later rounds); results come back in the order given. The
    searches share nothing but the cost call, so each result equals that search driven alone whenever a
    row's cost does not depend on the other rows of the call.
    """
    searches = list(searches)
    results: list[OptimResult | None] = [None] * len(searches)
    pending: dict[int, Ask] = {}
    for k, s in enumerate(searches):
        try:
            pending[k] = _ask(next(s), k)
        except StopIteration as stop:  # pragma: no cover - a search always asks at least once
            results[k] = stop.value
    while pending:
        keys = list(pending)
        asks = [pending[k] for k in keys]
        pops = [a.x for a in asks]
        if len(asks) == 1:
            x_all, c_all = asks[0]
        else:
            x_all, c_all = np.concatenate(pops), np.concatenate([a.cutoff for a in asks])
        f_all = _evaluate(cost, x_all, c_all)
        pending = {}
        start = 0
        for k, x in zip(keys, pops, strict=True):
            f = f_all[start : start + x.shape[0]]
            start += x.shape[0]
            try:
                pending[k] = _ask(searches[k].send(f.copy() if len(pops) > 1 else f), k)
            except StopIteration as stop:
                results[k] = stop.value
    return results  # type: ignore[return-value]


def _ask(ask: Ask, k: int) -> Ask:
    x = np.asarray(ask.x, dtype=float)
    if x.ndim != 2:
        raise RuntimeError(f"search {k} yielded a population of shape {x.shape}, expected (P, D)")
    return Ask(x, np.asarray(ask.cutoff, dtype=float))


def _evaluate(cost: CostFn | StoppableCost, x: np.ndarray, cutoff: np.ndarray) -> np.ndarray:
    if isinstance(cost, StoppableCost):
        f = np.asarray(cost(x.copy(), cutoff.copy()), dtype=float)
    else:
        f = np.asarray(cost(x.copy()), dtype=float)
    if f.ndim not in (1, 2) or f.shape[0] != x.shape[0] or (f.ndim == 2 and f.shape[1] < 2):
        raise ValueError(
            f"cost must return shape ({x.shape[0]},) (or ({x.shape[0]}, 2): objective, violation) for "
            f"{x.shape[0]} positions, got {f.shape}"
        )
    if not np.all(np.isfinite(f)):
        raise ValueError("cost returned non-finite values; map failed simulations to a finite penalty")
    return f


def sort_by_cost(x: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stable ascending sort of a population by cost."""
    order = np.argsort(f, kind="stable")
    return x[order], f[order]


def best_of_union(
    x_a: np.ndarray, f_a: np.ndarray, x_b: np.ndarray, f_b: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """The ``n`` best (sorted, stable; ties favour ``a``) of the union of two populations."""
    x = np.concatenate([x_a, x_b])
    f = np.concatenate([f_a, f_b])
    order = np.argsort(f, kind="stable")[:n]
    return x[order], f[order]
