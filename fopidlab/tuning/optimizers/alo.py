"""Ant lion optimiser."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from fopidlab.tuning.optimizers.optimizer import Optimizer, State, best_of_union, sort_by_cost


class ALO(Optimizer):
    """Ant Lion Optimizer, Mirjalili 2015, doi:10.1016/j.advengsoft.2015.01.010.

    Two populations of ``n`` = n_agents: antlions (the elite memory: the ``n`` best positions obtained so
    far, sorted; initially the evaluated first population) and ants (the population evaluated each
    iteration). At iteration ``t = 1..T`` every ant is placed at ``(R_A + R_E) / 2`` (Eq. 2.13), where
    ``R_A`` is a random walk around an antlion chosen by roulette wheel and ``R_E`` one around the elite
    (the best antlion). A walk around antlion ``L`` in dimension ``d``::

        X      = [0, cumsum(2 r_k - 1)]_{k=1..T},  r_k ~ Bernoulli(1/2)      (Eq. 2.1, length T + 1)
        I      = 1 for t <= 0.1 T,  else 10^w t / T,  w = 2, 3, 4, 5, 6 for t > 0.1, 0.5, 0.75, 0.9, 0.95 T
        c, d   = lb / I, ub / I                                                (Eq. 2.10-2.11)
        c     <- L +/- c,  d <- L +/- d   (sign drawn per walk, as in the authors' code; Eq. 2.8-2.9)
        R(t)   = (X_t - min X) (d - c) / (max X - min X) + c                   (Eq. 2.7)

    i.e. the walk is min-max normalised over its whole length and read at step ``t``. Only the value at
    step ``t`` is needed, but min/max need the full walk, so each iteration draws ``(2 n, D, T)`` steps in
    one vectorised call (30 x 5 x 100 x 2 = 3e4 steps: negligible next to a simulation).
    (The authors' code uses ``I = 1 + 10^w t/T``; the paper's Eq. 2.11 has no ``+1``; the paper is followed.)

    Roulette wheel on weights ``1 / f`` of the sorted antlions (authors' code,
    ``RouletteWheelSelection(1./fitness)``), computed as ``f_min / f`` to avoid overflow. ``1/f`` is only
    meaningful for positive costs; if some cost is <= 0 the weights are ``1 / (f - f_min + mean(f - f_min))``
    (uniform when all costs are equal) -- an extension, the paper assumes positive fitness.

    Antlion update: the best ``n`` of the union of antlions and ants ("an antlion is replaced when an ant
    becomes fitter", Eq. 2.12); this keeps the elite automatically (Eq. 2.13's elitism).

    Bounds: ants are clipped to the box (as in the authors' code). Budget: ``n_agents * (n_iter + 1)``:
    the initial antlions, then the ants once per iteration (antlions are never re-evaluated).
    """

    name: ClassVar[str] = "ALO"
    doi: ClassVar[str] = "10.1016/j.advengsoft.2015.01.010"

    def __init__(self, n_agents: int = 30, n_iter: int = 100) -> None:
        super().__init__(n_agents, n_iter)

    def initialize(self, state: State, rng: np.random.Generator) -> None:
        ax, af = sort_by_cost(state.x, state.cost)
        state.memory["antlions_x"] = ax
        state.memory["antlions_f"] = af

    @staticmethod
    def ratio(iteration: int, n_iter: int) -> float:
        """Boundary shrinking ratio ``I`` of Eq. 2.11."""
        t, T = iteration, n_iter
        w = 0
        for thr, wk in ((0.1, 2), (0.5, 3), (0.75, 4), (0.9, 5), (0.95, 6)):
            if t > thr * T:
                w = wk
        return 1.0 if w == 0 else 10.0**w * t / T

    @staticmethod
    def roulette(f: np.ndarray, size: int, rng: np.random.Generator) -> np.ndarray:
        """Indices drawn with probability proportional to ``1/f`` (see class docstring for ``f <= 0``)."""
        fmin = f.min()
        if fmin > 0:
            wts = fmin / f
        else:
            shifted = f - fmin
            scale = shifted.mean()
            wts = np.ones_like(f) if scale == 0 else 1.0 / (shifted + scale)
        cw = np.cumsum(wts)
        idx = np.searchsorted(cw, rng.random(size) * cw[-1], side="right")
        return np.minimum(idx, f.size - 1)

    @staticmethod
    def random_walk(
        centres: np.ndarray,
        iteration: int,
        n_iter: int,
        lower: np.ndarray,
        upper: np.ndarray,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """Value at step ``iteration`` of min-max normalised random walks around ``centres`` ``(K, D)``."""
        K, D = centres.shape
        I = ALO.ratio(iteration, n_iter)
        lb, ub = lower / I, upper / I
        flip = rng.random((2, K, 1)) < 0.5
        c = centres + np.where(flip[0], lb, -lb)
        d = centres + np.where(flip[1], ub, -ub)
        steps = np.where(rng.random((K, D, n_iter)) > 0.5, 1, -1).astype(np.int32)
        X = np.cumsum(steps, axis=-1)
        lo_w = np.minimum(X.min(axis=-1), 0)  # the walk starts at X_0 = 0
        hi_w = np.maximum(X.max(axis=-1), 0)
        x_t = X[..., iteration - 1]
        return (x_t - lo_w) * (d - c) / (hi_w - lo_w) + c

    def step(self, state: State, iteration: int, rng: np.random.Generator) -> np.ndarray:
        m = state.memory
        P = state.n_agents
        sel = self.roulette(m["antlions_f"], P, rng)
        elite = m["antlions_x"][0]
        centres = np.concatenate([m["antlions_x"][sel], np.broadcast_to(elite, (P, state.dim))])
        walks = self.random_walk(centres, iteration, state.n_iter, state.lower, state.upper, rng)
        return 0.5 * (walks[:P] + walks[P:])

    def cutoff(self, state: State) -> float:
        """The worst antlion's cost: an ant at or above it does not become an antlion (ties favour the
        antlions). The roulette wheel reads the antlions' costs only, which stay exact."""
        return float(state.memory["antlions_f"][-1])

    def update(self, state: State, x_new: np.ndarray, f_new: np.ndarray) -> None:
        m = state.memory
        m["antlions_x"], m["antlions_f"] = best_of_union(
            m["antlions_x"], m["antlions_f"], x_new, f_new, self.n_agents
        )
        state.x = x_new
        state.cost = f_new
