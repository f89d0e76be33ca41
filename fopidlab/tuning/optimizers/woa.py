"""Whale optimisation algorithm."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from fopidlab.tuning.optimizers.optimizer import Optimizer, State, check_float


class WOA(Optimizer):
    """Whale Optimization Algorithm, Mirjalili & Lewis 2016, doi:10.1016/j.advengsoft.2016.01.008.

    Per whale (scalars r1, r2, p ~ U(0, 1) and l ~ U(a2, 1) drawn per whale, as in the authors' code),
    with ``X*`` the best solution obtained so far::

        A = 2 a r1 - a,  C = 2 r2
        p <  0.5, |A| <  1:  X <- X* - A |C X* - X|                       (encircling, Eq. 2.1-2.2)
        p <  0.5, |A| >= 1:  X <- X_rand - A |C X_rand - X|               (search for prey, Eq. 2.7-2.8)
        p >= 0.5:            X <- |X* - X| e^{b l} cos(2 pi l) + X*        (bubble-net spiral, Eq. 2.5)

    ``b = 1`` (spiral shape) and ``p_spiral = 0.5`` are keyword hyperparameters. ``a`` decreases linearly
    2 -> 0 and ``a2`` -1 -> -2: at iteration ``t = 1..T``, ``a = 2 - 2 (t - 1) / T``,
    ``a2 = -1 - (t - 1) / T`` (authors' code, t counted from 0 there).
    ``X_rand``: the paper's "random whale chosen from the current population", with the index drawn per
    coordinate as in the authors' MATLAB code (``rand_leader_index`` is drawn inside the loop over
    dimensions). This matters: drawing one whole whale per agent gives a median best of ~0.9 instead of
    ~0.05 on a shifted 5-D sphere (30 x 100). The vectorised update uses the pack before the move (the
    MATLAB loop overwrites positions in place, so later whales may pick already-moved ones).

    No greedy replacement: whales move unconditionally (mealpy's ``OriginalWOA`` keeps the better of old
    and new position and draws ``X_rand`` uniformly in the box instead of from the pack).

    Bounds: positions are clipped to the box (as in the authors' code). Budget: ``n_agents * (n_iter + 1)``.
    """

    name: ClassVar[str] = "WOA"
    doi: ClassVar[str] = "10.1016/j.advengsoft.2016.01.008"

    def __init__(
        self, n_agents: int = 30, n_iter: int = 100, *, b: float = 1.0, p_spiral: float = 0.5
    ) -> None:
        super().__init__(n_agents, n_iter)
        self.b = check_float("b", b, 0.0, lo_open=True)
        self.p_spiral = check_float("p_spiral", p_spiral, 0.0, 1.0)
        self.hyper = {"b": self.b, "p_spiral": self.p_spiral}

    def step(self, state: State, iteration: int, rng: np.random.Generator) -> np.ndarray:
        T = state.n_iter
        a = 2.0 - 2.0 * (iteration - 1) / T
        a2 = -1.0 - (iteration - 1) / T
        x = state.x
        P = x.shape[0]
        u = rng.random((4, P, 1))
        A = 2.0 * a * u[0] - a
        C = 2.0 * u[1]
        l = (a2 - 1.0) * u[2] + 1.0
        p = u[3]
        j = rng.integers(0, P, size=x.shape)
        x_best = state.best_x[None, :]
        x_rand = np.take_along_axis(x, j, axis=0)

        encircle = x_best - A * np.abs(C * x_best - x)
        search = x_rand - A * np.abs(C * x_rand - x)
        spiral = np.abs(x_best - x) * np.exp(self.b * l) * np.cos(2.0 * np.pi * l) + x_best
        shrink = np.where(np.abs(A) < 1.0, encircle, search)
        return np.where(p < self.p_spiral, shrink, spiral)

    def cutoff(self, state: State) -> float:
        """The best-so-far cost: the update reads positions and X* only, never the pack's costs."""
        return state.best_cost
