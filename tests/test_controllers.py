"""Controllers in modal form against an independent evaluation of the paper's transfer functions.

PID: eq. 83, kp + ki/s + kd N s/(s + N). FOPID: eq. 85, kp + ki s^-lam + kd s^mu N/(s^mu + N) with s^gamma by
fractional.fractional_power (Oustaloup eqs. 11-14, exact integer part) — the modal form (vectorized partial
fractions, eigenvalues of the fractional filter's closed loop) must reproduce it to rounding error.
"""

import numpy as np
import pytest

from fopidlab.errors import ConfigError
from fopidlab.models.controllers import FOPID, PID, NoController
from fopidlab.models.fractional import fractional_power, oustaloup

W = np.logspace(-3, 3, 61)


def _s_pow_neg(order: float) -> np.ndarray:
    """s^-order as the simulator realizes it (order 2: one exact integrator times Oustaloup's 1/s)."""
    if order >= 2.0:
        return (fractional_power(-1.0) * oustaloup(-(order - 1.0))).freq_response(W)
    return fractional_power(-order).freq_response(W)


def _fopid_reference(kp, ki, kd, lam, mu, N=1000.0):
    return kp + ki * _s_pow_neg(lam) + kd * N / (1.0 + N * _s_pow_neg(mu))


THETAS = [
    (3.8581, 0.6937, 75.0, 0.0058, 0.9998),  # eq. 59
    (3.8273, 0.7578, 73.9489, 0.0001, 0.9998),  # eq. 81
    (10.0, 5.0, 20.0, 0.5, 1.5),  # complex closed-loop modes in the fractional filter
    (10.0, 5.0, 20.0, 1.3, 0.3),
    (1.0, 2.0, 3.0, 1.0, 1.0),  # integer orders: a PID
    (1.0, 2.0, 3.0, 0.0, 0.0),  # static
    (1.0, 2.0, 3.0, 2.0, 2.0),  # the upper bound of the [0, 2] study
]


@pytest.mark.parametrize("theta", THETAS)
def test_fopid_modal_form_matches_transfer_function(theta):
    modes = FOPID(derivative_on="error").population_modes(np.array([theta])).row(0)
    ce, cy = modes.freq_response(W)
    ref = _fopid_reference(*theta)
    np.testing.assert_allclose(ce + cy, ref, rtol=1e-9)
    assert np.all(cy == 0)  # everything acts on the error


def test_fopid_population_equals_rows_one_by_one():
    rng = np.random.default_rng(1)
    th = rng.uniform(0, 1, (20, 5)) * np.array([75, 75, 75, 2, 2])
    ctrl = FOPID()
    pop = ctrl.population_modes(th)
    for i in range(len(th)):
        ce, cy = pop.row(i).freq_response(W)
        ce1, cy1 = ctrl.population_modes(th[i : i + 1]).row(0).freq_response(W)
        np.testing.assert_allclose(ce + cy, ce1 + cy1, rtol=1e-12)


def test_fopid_with_integer_orders_is_the_pid():
    th = np.array([[5.0, 2.0, 3.0, 1.0, 1.0]])
    for on in ("error", "measurement"):
        a = FOPID(derivative_on=on).population_modes(th).row(0).freq_response(W)
        b = PID(derivative_on=on).population_modes(th[:, :3]).row(0).freq_response(W)
        np.testing.assert_allclose(a[0], b[0], rtol=1e-12)
        np.testing.assert_allclose(a[1], b[1], rtol=1e-12, atol=1e-12)


def test_pid_derivative_on_measurement_splits_branches():
    ce, cy = (
        PID(derivative_on="measurement")
        .population_modes(np.array([[75.0, 1.0, 56.228]]))
        .row(0)
        .freq_response(W)
    )
    s = 1j * W
    np.testing.assert_allclose(ce, 75.0 + 1.0 / s, rtol=1e-12)
    np.testing.assert_allclose(cy, 56.228 * 1000 * s / (s + 1000), rtol=1e-9)  # kd N - kd N^2/(s+N) cancels


def test_no_controller_is_unity_feedback():
    ce, cy = NoController().population_modes(np.zeros((1, 0))).row(0).freq_response(W)
    np.testing.assert_allclose(ce, 1.0)
    np.testing.assert_allclose(cy, 0.0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"N_F": 0.0}, "controller.N_F"),
        ({"N_F": -5.0}, "controller.N_F"),
        ({"lam": 2.5}, "controller.lam"),
        ({"derivative_on": "output"}, "controller.derivative_on"),
        ({"approximation": {"band": [1e3, 1e-3]}}, "controller.approximation.band"),
        ({"approximation": {"N": 0}}, "controller.approximation.N"),
    ],
)
def test_bad_controller_fields_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        FOPID(**kwargs)
