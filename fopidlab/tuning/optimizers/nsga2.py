"""NSGA-II, the elitist non-dominated sorting genetic algorithm (Deb, Pratap, Agarwal & Meyarivan 2002).

Multi-objective: the cost returns ``(P, k + 1)`` per candidate -- k objectives to minimise and, last, the
total constraint violation (0 = feasible) -- and the algorithm keeps those vectors in ``state.cost``
(:meth:`fitness`). It is written on :class:`~fopidlab.tuning.optimizers.optimizer.Optimizer` like the
single-objective algorithms: the base class owns the loop, the budget ``n_agents * (n_iter + 1)``, the
bounds and the generator; this module writes the step (offspring) and the update (environmental selection)::

    offspring <- binary tournaments (crowded comparison: lower rank, then larger crowding distance)
                 -> SBX crossover (p_c, eta_c) -> polynomial mutation (p_m = 1/D by default, eta_m)
    update    <- parents U offspring, sorted into fronts by constrained domination, the best P kept
                 front by front, the last front cut by crowding distance (Deb et al. 2002, sec. III)

Constrained domination (Deb et al. 2002, sec. IV-B, Deb's feasibility rule for vectors): a feasible candidate
dominates an infeasible one; of two infeasible ones the smaller violation dominates; two feasible ones compare
by Pareto dominance. The result's ``extra["front_x"]`` / ``extra["front_f"]`` is the final population's first
front (feasible members only, duplicates removed); the base class's best-so-far and history track the first
objective of the feasible candidates (:meth:`rank_key`). No early stop: crowding reads every value.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from fopidlab.tuning.optimizers.optimizer import Optimizer, State, check_float, feasibility_key

__all__ = ["NSGA2", "non_dominated_sort", "crowding_distance", "dominates_matrix"]


def dominates_matrix(f: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
    """``D[i, j]``: candidate i constrained-dominates j (objectives ``f`` (N, k), violations ``v`` (N,))."""
    le = np.all(f[:, None, :] <= f[None, :, :], axis=2)
    lt = np.any(f[:, None, :] < f[None, :, :], axis=2)
    d = le & lt
    if v is None:
        return d
    fi, fj = (v <= 0.0)[:, None], (v <= 0.0)[None, :]
    by_v = v[:, None] < v[None, :]
    return np.where(fi & fj, d, np.where(fi & ~fj, True, np.where(~fi & ~fj, by_v, False)))


def non_dominated_sort(f: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
    """Front index (0 = non-dominated) of every row, by (constrained) domination."""
    D = dominates_matrix(f, v)
    n_dom = D.sum(axis=0)  # how many dominate each
    rank = np.full(f.shape[0], -1)
    current = np.flatnonzero(n_dom == 0)
    r = 0
    while current.size:
        rank[current] = r
        n_dom = n_dom - D[current].sum(axis=0)
        n_dom[rank >= 0] = -1
        current = np.flatnonzero(n_dom == 0)
        r += 1
    return rank


def crowding_distance(f: np.ndarray) -> np.ndarray:
    """Deb et al.'s crowding distance of the rows of one front (boundary points: +inf)."""
    n, k = f.shape
    d = np.zeros(n)
    if n <= 2:
        return np.full(n, np.inf)
    for m in range(k):
        order = np.argsort(f[:, m], kind="stable")
        span = f[order[-1], m] - f[order[0], m]
        d[order[0]] = d[order[-1]] = np.inf
        if span > 0:
            d[order[1:-1]] += (f[order[2:], m] - f[order[:-2], m]) / span
    return d


class NSGA2(Optimizer):
    """NSGA-II (doi 10.1109/4235.996017); module docstring. Hyperparameters: ``p_crossover`` (0.9),
    ``eta_c`` (SBX distribution index, 20), ``eta_m`` (mutation index, 20), ``p_mutation`` (per variable;
    None: 1/D)."""

    name: ClassVar[str] = "NSGA2"
    doi: ClassVar[str] = "10.1109/4235.996017"
    min_agents: ClassVar[int] = 4
    multi_objective: ClassVar[bool] = True

    def __init__(
        self, n_agents: int = 40, n_iter: int = 50, *, p_crossover: float = 0.9, eta_c: float = 20.0,
        eta_m: float = 20.0, p_mutation: float | None = None, **hyper: Any,
    ) -> None:  # fmt: skip
        super().__init__(n_agents, n_iter, **hyper)
        self.p_crossover = check_float("p_crossover", p_crossover, 0.0, 1.0)
        self.eta_c = check_float("eta_c", eta_c, 0.0, 1000.0)
        self.eta_m = check_float("eta_m", eta_m, 0.0, 1000.0)
        self.p_mutation = None if p_mutation is None else check_float("p_mutation", p_mutation, 0.0, 1.0)
        self.hyper = {"p_crossover": self.p_crossover, "eta_c": self.eta_c, "eta_m": self.eta_m,
                      "p_mutation": self.p_mutation}  # fmt: skip

    # the (P, k + 1) vectors stay vectors
    def fitness(self, raw: np.ndarray) -> np.ndarray:
        if raw.ndim != 2 or raw.shape[1] < 3:
            raise ValueError(f"NSGA2: cost must return (P, k + 1): k >= 2 objectives and the violation, got "
                             f"{raw.shape}")  # fmt: skip
        if np.any(raw[:, -1] < 0.0):
            raise ValueError("cost returned a negative constraint violation")
        return raw

    def rank_key(self, f: np.ndarray) -> np.ndarray:
        return feasibility_key(f[:, 0], f[:, -1])

    def _ranks(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rank = non_dominated_sort(f[:, :-1], f[:, -1])
        crowd = np.zeros(f.shape[0])
        for r in np.unique(rank):
            sel = rank == r
            crowd[sel] = crowding_distance(f[sel, :-1])
        return rank, crowd

    def initialize(self, state: State, rng: np.random.Generator) -> None:
        state.memory["rank"], state.memory["crowd"] = self._ranks(state.cost)

    def _tournament(self, state: State, rng: np.random.Generator, n: int) -> np.ndarray:
        rank, crowd = state.memory["rank"], state.memory["crowd"]
        a, b = rng.integers(0, state.n_agents, n), rng.integers(0, state.n_agents, n)
        a_wins = (rank[a] < rank[b]) | ((rank[a] == rank[b]) & (crowd[a] >= crowd[b]))
        return np.where(a_wins, a, b)

    def step(self, state: State, iteration: int, rng: np.random.Generator) -> np.ndarray:
        P, D = state.n_agents, state.dim
        lo, hi = state.lower, state.upper
        n_pairs = (P + 1) // 2
        p1 = state.x[self._tournament(state, rng, n_pairs)]
        p2 = state.x[self._tournament(state, rng, n_pairs)]
        # SBX (Deb & Agrawal 1995), the bounded form used by Deb's reference code
        u = rng.random((n_pairs, D))
        beta = np.where(
            u <= 0.5, (2 * u) ** (1 / (self.eta_c + 1)), (1 / (2 * (1 - u))) ** (1 / (self.eta_c + 1))
        )
        cross = (rng.random((n_pairs, 1)) < self.p_crossover) & (rng.random((n_pairs, D)) < 0.5)
        c1 = np.where(cross, 0.5 * ((1 + beta) * p1 + (1 - beta) * p2), p1)
        c2 = np.where(cross, 0.5 * ((1 - beta) * p1 + (1 + beta) * p2), p2)
        kids = np.concatenate([c1, c2])[:P]
        kids = np.clip(kids, lo, hi)
        # polynomial mutation (Deb & Goyal 1996)
        pm = 1.0 / D if self.p_mutation is None else self.p_mutation
        mut = rng.random((P, D)) < pm
        u = rng.random((P, D))
        span = hi - lo
        d1, d2 = (kids - lo) / span, (hi - kids) / span
        e = 1.0 / (self.eta_m + 1)
        dq_lo = (2 * u + (1 - 2 * u) * (1 - d1) ** (self.eta_m + 1)) ** e - 1
        dq_hi = 1 - (2 * (1 - u) + 2 * (u - 0.5) * (1 - d2) ** (self.eta_m + 1)) ** e
        dq = np.where(u < 0.5, dq_lo, dq_hi)
        return np.where(mut, kids + dq * span, kids)

    def update(self, state: State, x_new: np.ndarray, f_new: np.ndarray) -> None:
        x = np.concatenate([state.x, x_new])
        f = np.concatenate([state.cost, f_new])
        rank, crowd = self._ranks(f)
        order = np.lexsort((-crowd, rank))[: state.n_agents]  # by rank, then by crowding (descending)
        state.x, state.cost = x[order], f[order]
        state.memory["rank"], state.memory["crowd"] = rank[order], crowd[order]

    def finalize(self, state: State) -> dict[str, Any]:
        f = state.cost
        feasible = f[:, -1] <= 0.0
        x, fo = state.x[feasible], f[feasible, :-1]
        if fo.shape[0] == 0:
            return {"front_x": x, "front_f": fo}
        first = non_dominated_sort(fo) == 0
        x, fo = x[first], fo[first]
        _, keep = np.unique(fo, axis=0, return_index=True)
        keep = np.sort(keep)
        return {"front_x": x[keep], "front_f": fo[keep]}
