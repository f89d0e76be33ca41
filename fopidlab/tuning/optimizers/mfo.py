"""Moth-flame optimisation."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from fopidlab.tuning.optimizers.optimizer import Optimizer, State, best_of_union, check_float, sort_by_cost


class MFO(Optimizer):
    """Moth-Flame Optimization, Mirjalili 2015, doi:10.1016/j.knosys.2015.07.006.

    Flames ``F`` are the ``n`` best positions obtained so far, sorted (after each evaluation: the best
    ``n`` of the union of the previous flames and the moths just evaluated; initially the sorted first
    population). At iteration ``t = 1..T`` (``n`` = n_agents)::

        flame_no = round(n - t (n - 1) / T)                  (Eq. 3.14, decreases to 1)
        r        = -1 - t / T                                (decreases linearly -1 -> -2)
        k_i      = min(i, flame_no)   (1-based)              (moths beyond flame_no share the last flame)
        D        = |F_{k_i} - M_i|                           (Eq. 3.13)
        M_i     <- D e^{b s} cos(2 pi s) + F_{k_i},  s ~ U(r, 1) per coordinate    (Eq. 3.12, b = 1)

    Deviations of the authors' MATLAB code not copied: it merges the flames with the moths of the previous
    iteration (a one-iteration lag), and for moths beyond ``flame_no`` takes ``D`` to flame ``i`` while
    spiralling around flame ``flame_no``. Here both follow the paper's equations.

    No greedy replacement of moths (mealpy's ``OriginalMFO`` keeps the better of old/new moth and spirals
    the surplus moths around the best flame); the flames are the algorithm's memory.

    Bounds: positions are clipped to the box (as in the authors' code). Budget: ``n_agents * (n_iter + 1)``.
    """

    name: ClassVar[str] = "MFO"
    doi: ClassVar[str] = "10.1016/j.knosys.2015.07.006"

    def __init__(self, n_agents: int = 30, n_iter: int = 100, *, b: float = 1.0) -> None:
        super().__init__(n_agents, n_iter)
        self.b = check_float("b", b, 0.0, lo_open=True)
        self.hyper = {"b": self.b}

    def initialize(self, state: State, rng: np.random.Generator) -> None:
        fx, ff = sort_by_cost(state.x, state.cost)
        state.memory["flames_x"] = fx
        state.memory["flames_f"] = ff

    def flame_number(self, iteration: int) -> int:
        """Number of flames used at ``iteration`` (MATLAB ``round``: half away from zero)."""
        n, T = self.n_agents, self.n_iter
        return int(np.floor(n - iteration * (n - 1) / T + 0.5))

    def step(self, state: State, iteration: int, rng: np.random.Generator) -> np.ndarray:
        x = state.x
        P = x.shape[0]
        r = -1.0 - iteration / state.n_iter
        k = np.minimum(np.arange(P), self.flame_number(iteration) - 1)
        F = state.memory["flames_x"][k]
        s = (r - 1.0) * rng.random(x.shape) + 1.0
        return np.abs(F - x) * np.exp(self.b * s) * np.cos(2.0 * np.pi * s) + F

    def cutoff(self, state: State) -> float:
        """The worst flame's cost: a moth at or above it does not become a flame (ties favour the flames),
        and the moths' own costs are read nowhere else."""
        return float(state.memory["flames_f"][-1])

    def update(self, state: State, x_new: np.ndarray, f_new: np.ndarray) -> None:
        m = state.memory
        m["flames_x"], m["flames_f"] = best_of_union(
            m["flames_x"], m["flames_f"], x_new, f_new, self.n_agents
        )
        state.x = x_new
        state.cost = f_new
