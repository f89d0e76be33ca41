"""Population-based optimisers for controller tuning (Dakua & Pati 2024, section 5.1, Table 5).

Each algorithm follows its original paper (DOI in its class docstring) and evaluates the whole
population in ONE call of a vectorised cost ``(P, D) -> (P,)``. The base class
(:class:`~fopidlab.tuning.optimizers.optimizer.Optimizer`) owns the loop, the budget
``n_agents * (n_iter + 1)``, bounds handling, best-so-far tracking and the history; each algorithm only
writes its update.

Note on mealpy: mealpy's "Original" PSO/GWO/WOA/MFO add a greedy replacement (an agent keeps its old
position when the new one is worse). The papers have no such step -- agents move unconditionally and only
the algorithm's own memories (PSO personal bests, GWO leaders, MFO flames, ALO antlions) are elitist --
and neither do the implementations here. mealpy is used in the tests only as a quality oracle.

Usage::

    from fopidlab.tuning.optimizers import get_optimizer
    opt = get_optimizer("PSO", n_agents=30, n_iter=100)           # Table 5 defaults
    res = opt.minimize(cost, lower, upper, np.random.default_rng(seed))
    res.best_x, res.best_cost, res.history, res.n_evals

Adding an optimiser: one module with an :class:`Optimizer` subclass, plus one entry in :data:`REGISTRY`.
"""

from __future__ import annotations

from typing import Any

from fopidlab.tuning.optimizers.alo import ALO
from fopidlab.tuning.optimizers.gwo import GWO
from fopidlab.tuning.optimizers.mfo import MFO
from fopidlab.tuning.optimizers.nsga2 import NSGA2
from fopidlab.tuning.optimizers.optimizer import CostFn, Optimizer, OptimResult, State, StoppableCost
from fopidlab.tuning.optimizers.pso import PSO
from fopidlab.tuning.optimizers.woa import WOA

REGISTRY: dict[str, type[Optimizer]] = {cls.name: cls for cls in (ALO, PSO, GWO, WOA, MFO)}
#: multi-objective optimisers (their cost returns (P, k + 1): k objectives and the violation), kept apart
#: from :data:`REGISTRY` because a single-objective study cannot use them
MULTI_OBJECTIVE: dict[str, type[Optimizer]] = {NSGA2.name: NSGA2}


def get_optimizer(name: str, **hyper: Any) -> Optimizer:
    """Instantiate the optimiser registered as ``name`` (case-insensitive) with ``hyper``.

    Raises:
        KeyError: unknown name.
        TypeError / ValueError: unknown or invalid hyperparameters.
    """
    key = name.upper()
    known = {**REGISTRY, **MULTI_OBJECTIVE}
    if key not in known:
        raise KeyError(f"unknown optimiser {name!r}; available: {sorted(known)}")
    return known[key](**hyper)


__all__ = [
    "ALO",
    "GWO",
    "MFO",
    "NSGA2",
    "MULTI_OBJECTIVE",
    "PSO",
    "WOA",
    "REGISTRY",
    "CostFn",
    "Optimizer",
    "OptimResult",
    "State",
    "StoppableCost",
    "get_optimizer",
]
