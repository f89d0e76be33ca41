"""Old home of :mod:`fopidlab.models.discretization` (the exact ZOH/FOH discretizations), kept only for
the two callers not yet rewritten -- ``fopidlab/sim/engine.py`` and ``fopidlab/models/plants.py``, owned by
other branches at the time of the move. Delete it once they import ``fopidlab.models.discretization``
(until then ``models.plants -> sim.discretization`` keeps the models <-> sim layer circle)."""

from fopidlab.models.discretization import (
    Modal,
    continuous_to_discrete_zoh,
    delayed_input_weights,
    discrete_to_continuous_zoh,
    foh_matrices,
    foh_modal,
    gamma_tau,
    modal_basis,
    mode_coefficients,
    phi12,
    split_delay,
    zoh_matrices,
    zoh_modes,
    zoh_transfer_function,
)

__all__ = [
    "Modal",
    "continuous_to_discrete_zoh",
    "delayed_input_weights",
    "discrete_to_continuous_zoh",
    "foh_matrices",
    "foh_modal",
    "gamma_tau",
    "modal_basis",
    "mode_coefficients",
    "phi12",
    "split_delay",
    "zoh_matrices",
    "zoh_modes",
    "zoh_transfer_function",
]
