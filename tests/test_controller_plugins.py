"""Controllers declare themselves: the analyses call their methods, so a controller plugged in from outside
the package (tests/plugin_controllers.py) works without an isinstance branch anywhere.

References: the ideal PI Kc (1 + 1/(Ti jw)) by hand; FOPID eq. 85 (Dakua & Pati) with exact powers
(jw)^a = w^a e^{j a pi/2}; the discrete FOPID's C(z) of S&B eq. 22 at z = e^{jwT}.
"""

import numpy as np
import pytest
from plugin_controllers import IdealPI

from fopidlab.analysis.describing import loop_gain_for
from fopidlab.analysis.stability import continuous_controller
from fopidlab.errors import ConfigError
from fopidlab.models.controllers import FOPID, PID, NoController
from fopidlab.models.discrete import DiscreteFOPID
from fopidlab.models.plants import DcMotorPlant
from fopidlab.models.realize import c_source, realize_controller

W = np.logspace(-2, 2, 41)


def test_a_plugged_in_controller_runs_through_the_analyses():
    ctrl = IdealPI(Kc=4.0, Ti=2.0)
    assert not ctrl.sampled and not ctrl.approximated and ctrl.fopid_form() is None
    np.testing.assert_allclose(ctrl.frequency_response(W), 4.0 * (1 + 1 / (2.0j * W)), rtol=1e-14)
    plant = DcMotorPlant()
    np.testing.assert_allclose(
        loop_gain_for(plant, ctrl)(W), 4.0 * (1 + 1 / (2.0j * W)) * plant.freq_response(W), rtol=1e-14
    )
    with pytest.raises(ConfigError, match="stability needs a pid, fopid or discrete_fopid controller"):
        continuous_controller(ctrl)
    with pytest.raises(ConfigError, match="realize needs pid, fopid or discrete_fopid, got 'ideal_pi'"):
        realize_controller(ctrl)
    with pytest.raises(ConfigError, match="realize needs"):
        c_source(ctrl, "x", 1e-3)


def test_declared_flags_and_responses_of_the_shipped_controllers():
    fopid = FOPID(kp=2.0, ki=1.5, kd=0.5, lam=0.7, mu=0.4, N_F=100.0)
    s = 1j * W
    exact = 2.0 + 1.5 * W**-0.7 * np.exp(-0.35j * np.pi) + 0.5 * 100.0 / (1 + 100.0 * (s**-0.4))
    np.testing.assert_allclose(fopid.frequency_response(W, exact=True), exact, rtol=1e-12)
    ce, cy = fopid.modal(fopid.theta()).freq_response(W)
    np.testing.assert_array_equal(fopid.frequency_response(W), ce + cy)  # the Oustaloup realization
    assert fopid.approximated and fopid.realize_kind == "continuous" and not fopid.sampled
    pid = PID(kp=1.0, ki=2.0, kd=0.1, N_F=50.0)
    pid_ref = 1.0 + 2.0 / s + 0.1 * 50.0 * s / (s + 50.0)
    for exact_flag in (True, False):  # rational: exact either way
        np.testing.assert_allclose(pid.frequency_response(W, exact=exact_flag), pid_ref, rtol=1e-12)
    assert pid.fopid_form().gains() == dict(kp=1.0, ki=2.0, kd=0.1, lam=1.0, mu=1.0, N_F=50.0)
    np.testing.assert_array_equal(NoController().frequency_response(W), np.ones(W.size))
    d = DiscreteFOPID(kp=0.5, ki=0.1, kd=0.2, lam=0.9, mu=0.6, T=0.1, M=4)
    zinv = np.exp(-1j * W * 0.1)
    ref = np.polyval(d.coefficients(rounded=False)[::-1], zinv) / (1 - zinv)
    np.testing.assert_allclose(d.frequency_response(W, exact=True), ref, rtol=1e-13)
    assert d.sampled and d.realize_kind == "incremental" and d.fopid_form().N_F == np.inf
