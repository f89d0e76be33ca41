"""Particle swarm optimisation with a damped inertia weight."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from fopidlab.tuning.optimizers.optimizer import Optimizer, State, check_float


class PSO(Optimizer):
    """Particle Swarm Optimization, Kennedy & Eberhart 1995, doi:10.1109/ICNN.1995.488968,
    with the inertia weight of Shi & Eberhart 1998, doi:10.1109/ICEC.1998.699146.

    Update (per particle i, per coordinate, r1, r2 ~ U(0, 1) drawn per element)::

        v_i <- chi (w_t v_i + c1 r1 (p_i - x_i) + c2 r2 (g - x_i))
        v_i <- clip(v_i, -v_max, v_max),      v_max = v_max_frac (ub - lb)
        x_i <- x_i + v_i
        w_{t+1} = w_damp * w_t,               w_1 = w

    Sousa & Barreto's variant (eqs. 23-25): a constriction factor ``chi`` (``constriction``, default 1: none)
    and, with ``w_final`` given, the linearly decreasing inertia of their eq. 25 instead of the damping,
    ``w_t = w_final + (w - w_final) (n_iter - t) / (n_iter - 1)``, t = 1 .. n_iter (w_1 = w, w_n = w_final).

    ``p_i`` is the particle's personal best, ``g`` the swarm's best-so-far (global-best topology).
    Defaults ``w = 1``, ``w_damp = 0.99``, ``c1 = 1.5`` (personal), ``c2 = 2.0`` (global) are the settings of
    Dakua & Pati 2024, Table 5.

    Choices not fixed by the 1995/1998 papers (they coincide with the widely used Yarpiz MATLAB PSO, whose
    parameter names -- inertia weight, damping ratio, personal/global learning coefficients -- and values
    Table 5 reproduces):

    * velocities start at zero;
    * velocity clamp ``v_max = 0.1 (ub - lb)`` per coordinate (``v_max_frac=None`` disables it; with
      ``w = 1`` in the first iterations an unclamped swarm diverges to the bounds);
    * bounds: a coordinate that leaves the box is clipped to the bound and its velocity is reversed
      ("velocity mirror"), so the particle does not stick to the wall;
    * synchronous update: personal and global bests are refreshed once per iteration after the one
      vectorised evaluation of the whole swarm (the per-particle MATLAB loop updates ``g`` asynchronously).

    No greedy replacement of positions: every particle moves every iteration; only the personal bests
    are memories (mealpy's ``OriginalPSO`` also greedily keeps the better of old/new position and re-samples
    out-of-bound coordinates uniformly, which is not part of the original algorithm).

    Budget: ``n_agents * (n_iter + 1)`` evaluations.
    """

    name: ClassVar[str] = "PSO"
    doi: ClassVar[str] = "10.1109/ICNN.1995.488968"

    def __init__(
        self,
        n_agents: int = 30,
        n_iter: int = 100,
        *,
        w: float = 1.0,
        w_damp: float = 0.99,
        c1: float = 1.5,
        c2: float = 2.0,
        v_max_frac: float | None = 0.1,
        w_final: float | None = None,
        constriction: float = 1.0,
    ) -> None:
        super().__init__(n_agents, n_iter)
        self.w = check_float("w", w, 0.0)
        self.w_damp = check_float("w_damp", w_damp, 0.0, 1.0, lo_open=True)
        self.c1 = check_float("c1", c1, 0.0)
        self.c2 = check_float("c2", c2, 0.0)
        self.v_max_frac = (
            None if v_max_frac is None else check_float("v_max_frac", v_max_frac, 0.0, lo_open=True)
        )
        self.w_final = None if w_final is None else check_float("w_final", w_final, 0.0)
        self.constriction = check_float("constriction", constriction, 0.0, lo_open=True)
        self.hyper = {
            "w": self.w,
            "w_damp": self.w_damp,
            "c1": self.c1,
            "c2": self.c2,
            "v_max_frac": self.v_max_frac,
        }
        if self.w_final is not None:  # only when used, so the Table 5 runs' records are unchanged
            self.hyper["w_final"] = self.w_final
        if self.constriction != 1.0:
            self.hyper["constriction"] = self.constriction

    def inertia(self, iteration: int) -> float:
        """w_t of iteration t (1-based): damped (w w_damp^(t-1)) or S&B eq. 25 (linear to ``w_final``)."""
        if self.w_final is None:
            return self.w * self.w_damp ** (iteration - 1)
        if self.n_iter == 1:
            return self.w
        return self.w_final + (self.w - self.w_final) * (self.n_iter - iteration) / (self.n_iter - 1)

    def initialize(self, state: State, rng: np.random.Generator) -> None:
        m = state.memory
        m["v"] = np.zeros_like(state.x)
        m["p_x"] = state.x.copy()
        m["p_f"] = state.cost.copy()
        m["v_max"] = None if self.v_max_frac is None else self.v_max_frac * (state.upper - state.lower)

    def step(self, state: State, iteration: int, rng: np.random.Generator) -> np.ndarray:
        m = state.memory
        x = state.x
        w_t = self.inertia(iteration)
        r = rng.random((2, *x.shape))
        v = w_t * m["v"] + self.c1 * r[0] * (m["p_x"] - x) + self.c2 * r[1] * (state.best_x - x)
        if self.constriction != 1.0:
            v = self.constriction * v
        if m["v_max"] is not None:
            v = np.clip(v, -m["v_max"], m["v_max"])
        x_new = x + v
        outside = (x_new < state.lower) | (x_new > state.upper)
        v[outside] = -v[outside]  # velocity mirror; the position itself is clipped by repair()
        m["v"] = v
        return x_new

    def cutoff(self, state: State) -> np.ndarray:
        """A particle's personal best: only a strictly better cost moves it (and g is the best of them)."""
        return state.memory["p_f"]

    def update(self, state: State, x_new: np.ndarray, f_new: np.ndarray) -> None:
        m = state.memory
        better = f_new < m["p_f"]
        m["p_x"][better] = x_new[better]
        m["p_f"][better] = f_new[better]
        state.x = x_new
        state.cost = f_new
