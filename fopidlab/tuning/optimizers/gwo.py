"""Grey wolf optimiser."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from fopidlab.tuning.optimizers.optimizer import Optimizer, State, best_of_union, sort_by_cost


class GWO(Optimizer):
    """Grey Wolf Optimizer, Mirjalili, Mirjalili & Lewis 2014, doi:10.1016/j.advengsoft.2013.12.007.

    Leaders alpha, beta, delta are the three best solutions obtained so far (an archive: the best three of
    the previous leaders and the newly evaluated pack). Every wolf moves to the mean of three points::

        A_k = 2 a r1 - a,  C_k = 2 r2            (r1, r2 ~ U(0, 1) per wolf, per leader, per coordinate)
        X_k = L_k - A_k |C_k L_k - X|,  k in {alpha, beta, delta}
        X  <- (X_1 + X_2 + X_3) / 3

    with ``a`` decreasing linearly from 2 towards 0: ``a_t = 2 - 2 (t - 1) / T`` at iteration ``t = 1..T``
    (first update with a = 2, as in the authors' MATLAB code ``a = 2 - l*(2/Max_iter)``, l = 0..T-1).

    No greedy replacement: the pack moves unconditionally (mealpy's ``OriginalGWO`` keeps the better of old
    and new position per wolf, and takes the leaders from that greedy population).
    The authors' code updates alpha/beta/delta with sequential ``if``s that do not demote a displaced
    alpha to beta; the archive here keeps the exact best three, as the paper's text says.

    Bounds: positions are clipped to the box (as in the authors' code). Budget: ``n_agents * (n_iter + 1)``.
    """

    name: ClassVar[str] = "GWO"
    doi: ClassVar[str] = "10.1016/j.advengsoft.2013.12.007"
    min_agents: ClassVar[int] = 3

    def __init__(self, n_agents: int = 30, n_iter: int = 100) -> None:
        super().__init__(n_agents, n_iter)

    def initialize(self, state: State, rng: np.random.Generator) -> None:
        lx, lf = sort_by_cost(state.x, state.cost)
        state.memory["leaders_x"] = lx[:3].copy()
        state.memory["leaders_f"] = lf[:3].copy()

    def step(self, state: State, iteration: int, rng: np.random.Generator) -> np.ndarray:
        a = 2.0 - 2.0 * (iteration - 1) / state.n_iter
        x = state.x
        L = state.memory["leaders_x"][:, None, :]  # (3, 1, D)
        r = rng.random((2, 3, *x.shape))  # (2, 3, P, D)
        A = 2.0 * a * r[0] - a
        C = 2.0 * r[1]
        Xk = L - A * np.abs(C * L - x[None])
        return Xk.mean(axis=0)

    def cutoff(self, state: State) -> float:
        """The delta wolf's cost: a wolf at or above it does not enter the leaders (ties favour the leaders),
        and the pack's own costs are read nowhere else."""
        return float(state.memory["leaders_f"][-1])

    def update(self, state: State, x_new: np.ndarray, f_new: np.ndarray) -> None:
        m = state.memory
        m["leaders_x"], m["leaders_f"] = best_of_union(m["leaders_x"], m["leaders_f"], x_new, f_new, 3)
        state.x = x_new
        state.cost = f_new
