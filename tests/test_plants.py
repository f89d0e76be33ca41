"""Plants: eq. 20 -> eq. 21 (Dakua & Pati), ARX inverse ZOH (Sousa & Barreto eq. 30 -> 31), exact delay."""

import numpy as np
import pytest
import scipy.signal

from fopidlab.errors import ConfigError
from fopidlab.models.discretization import discrete_to_continuous_zoh
from fopidlab.models.plants import ArxPlant, DcMotorPlant, TransferFunctionPlant


def test_dc_motor_gives_eq21():
    """Dakua & Pati eq. 21: G(s) = 0.6 e^{-0.01 s} / (0.2025 s^3 + 20.2522 s^2 + 1.025 s)."""
    num, den = DcMotorPlant(delay=0.01).raw_transfer_function()
    np.testing.assert_allclose(num, [0.6], rtol=1e-12)
    np.testing.assert_allclose(den, [0.2025, 20.2522, 1.025, 0.0], rtol=5e-6, atol=1e-12)


def test_table1_printed_B_is_a_misprint():
    """Table 1 prints B = 0.0025; that gives 20.25025 s^2 and 0.825 s, which eq. 21 does not have."""
    _, den = DcMotorPlant(B=0.0025).raw_transfer_function()
    assert abs(den[1] - 20.2522) > 1e-3
    assert abs(den[2] - 1.025) > 0.1


def test_exact_delay_in_frequency_response():
    p = DcMotorPlant(delay=0.5)
    w = np.array([0.1, 1.0, 10.0])
    g0 = DcMotorPlant(delay=0.0).freq_response(w)
    np.testing.assert_allclose(p.freq_response(w), g0 * np.exp(-0.5j * w), rtol=1e-13)


def test_state_space_matches_transfer_function():
    p = DcMotorPlant()
    A, B, C, D = p.state_space()
    w = np.logspace(-2, 3, 30)
    g_ss = np.array([(C @ np.linalg.solve(1j * x * np.eye(3) - A, B) + D)[0, 0] for x in w])
    np.testing.assert_allclose(g_ss, DcMotorPlant(delay=0.0).freq_response(w), rtol=1e-10)


def test_initial_state_at_rest_for_integrating_plant():
    p = DcMotorPlant()
    A, _B, C, _D = p.state_space()
    x0 = p.initial_state(1.0)
    assert float((C @ x0)[0]) == pytest.approx(1.0)
    np.testing.assert_allclose(A @ x0, 0.0, atol=1e-12)


def test_arx_inverse_zoh_gives_sb_eq31():
    """Sousa & Barreto eq. 30 (Ts = 1000 s) -> eq. 31:
    (0.0044 s^2 + 6.99e-5 s + 3.30e-9)/(s^2 + 0.0005834 s + 1.282e-8).

    (eq. 31 prints the denominator's s term without its s, see shared/papers/README.md)."""
    plant = ArxPlant(a=[1, -1.5483, 0.5580], b=[0.0044, 0.0455, -0.0474], ts=1000)
    num, den = plant.transfer_function()
    np.testing.assert_allclose(num, [0.0044, 6.99e-5, 3.30e-9], rtol=2e-3)
    np.testing.assert_allclose(den, [1.0, 0.0005834, 1.282e-8], rtol=1e-3)
    # and back: the ZOH discretization of eq. 31 is eq. 30
    numz, denz, _ = scipy.signal.cont2discrete((num, den), 1000.0, method="zoh")
    np.testing.assert_allclose(np.ravel(numz), [0.0044, 0.0455, -0.0474], atol=1e-9)
    np.testing.assert_allclose(np.ravel(denz), [1, -1.5483, 0.5580], atol=1e-9)


def test_inverse_zoh_roundtrip_random():
    rng = np.random.default_rng(3)
    poles = -rng.uniform(0.1, 2.0, 3)
    den = np.poly(poles)
    num = np.array([0.0, 0.5, 1.0, 2.0])
    numz, denz, _ = scipy.signal.cont2discrete((num, den), 0.1, method="zoh")
    n2, d2 = discrete_to_continuous_zoh(np.ravel(numz), np.ravel(denz), 0.1)
    np.testing.assert_allclose(d2, den, rtol=1e-7)
    np.testing.assert_allclose(np.trim_zeros(n2, "f"), num[1:], rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"num": [1.0], "den": [1.0, 2.0], "delay": -0.1}, "plant.delay"),
        ({"num": [1.0, 2.0, 3.0], "den": [1.0, 2.0], "delay": 0.0}, "plant.num"),
        ({"num": ["a"], "den": [1.0, 2.0], "delay": 0.0}, "plant.num[0]"),
        ({"num": [1.0], "den": [0.0, 0.0], "delay": 0.0}, "plant.den"),
    ],
)
def test_bad_transfer_function_names_field(kwargs, field):
    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        TransferFunctionPlant(**kwargs)


def test_arx_with_zero_b0_converts_silently(recwarn):
    """b0 = 0 (no direct feedthrough) is the usual ARX; it must not trip scipy's conditioning warning."""
    plant = ArxPlant(a=[1, -1.5483, 0.5580], b=[0.0, 0.0455, -0.0474], ts=1000)
    num, den = plant.transfer_function()
    numz, denz, _ = scipy.signal.cont2discrete((num, den), 1000.0, method="zoh")
    np.testing.assert_allclose(np.ravel(numz), [0.0, 0.0455, -0.0474], atol=1e-9)
    assert not [w for w in recwarn if "Badly conditioned" in str(w.message)]


def _scipy_balanced_ss(num, den):
    """The balanced controllable form as it was built before the fast path: scipy's tf2ss (its warnings
    recorded) and matrix_balance's diagonal scaling."""
    import warnings

    import scipy.linalg

    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        A, B, C, D = scipy.signal.tf2ss(num, den)
    if A.size:
        _, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
        A, B, C = A * scale[None, :] / scale[:, None], B / scale[:, None], C * scale[None, :]
    return (A, B, C, D), tuple((str(w.message), w.category) for w in rec)


def test_fast_controllable_form_is_scipys_bit_for_bit():
    """The fast path of the plants' state space (fopidlab.models.plants._controllable_form and LAPACK's
    gebal called directly) against scipy.signal.tf2ss + scipy.linalg.matrix_balance, the code it replaced:
    the same arrays bit for bit and the same recorded warnings, on 3,000 seeded transfer functions of orders
    0-5 with coefficients over 12 decades, trailing and leading zeros, a tiny leading numerator (scipy's
    trim and warning), and an overflowing normalization (scipy's path)."""
    import warnings

    from fopidlab.models.plants import _balanced_ss, _controllable_form

    rng = np.random.default_rng(19)
    cases = [
        (np.array([0.6]), np.array([0.2025, 20.2522, 1.025, 0.0])),  # Dakua & Pati eq. 21
        (np.array([1.0, 2.0]), np.array([1.0, 3.0])),  # biproper
        (np.array([2.0]), np.array([1.0])),  # a static gain
        (np.array([1e300]), np.array([1e-300, 1.0])),  # overflow: scipy's path
        (np.array([1e-16, 1.0]), np.array([1.0, 2.0, 3.0])),  # scipy trims and warns
    ]
    for _ in range(3000):
        K = int(rng.integers(1, 7))
        M = int(rng.integers(1, K + 1))
        den = rng.normal(size=K) * 10.0 ** rng.uniform(-6, 6, K)
        num = rng.normal(size=M) * 10.0 ** rng.uniform(-6, 6, M)
        if rng.random() < 0.1:
            den[-1] = 0.0
        if rng.random() < 0.05:
            num[0] = 0.0
        if rng.random() < 0.05:
            den[0] = 0.0
        cases.append((num, den))
    fast = 0
    for num, den in cases:
        fast += _controllable_form(num, den) is not None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                want = _scipy_balanced_ss(num, den)
            except ValueError as err:
                with pytest.raises(ValueError, match=str(err)[:40]):
                    _balanced_ss.__wrapped__(num.shape, num.tobytes(), den.shape, den.tobytes())
                continue
            got = _balanced_ss.__wrapped__(num.shape, num.tobytes(), den.shape, den.tobytes())
        assert got[1] == want[1], (num, den)
        for g, w in zip(got[0], want[0], strict=True):
            assert g.shape == w.shape and g.dtype == w.dtype and g.tobytes() == w.tobytes(), (num, den)
    assert fast > 2000  # the fast path is the common one


def test_tf2ss_is_scipys_bit_for_bit():
    """fopidlab.models.plants.tf2ss (the Nyquist verdicts' Pade sections use it) against scipy.signal.tf2ss:
    the same arrays bit for bit, through the fast path ([4/4] Pade sections of e^{-s h}, analysis/nyquist.py's
    _pade_ss, over five decades of h) and through scipy's own (a numerator that tf2ss trims, with its
    warning; a 2-D numerator)."""
    import warnings

    from fopidlab.models.plants import tf2ss

    cases = []
    for h in np.geomspace(1e-3, 1e2, 40):
        cases.append(([1.0, -20.0 / h, 180.0 / h**2, -840.0 / h**3, 1680.0 / h**4],
                      [1.0, 20.0 / h, 180.0 / h**2, 840.0 / h**3, 1680.0 / h**4]))  # fmt: skip
    cases += [([1e-16, 1.0], [1.0, 2.0, 3.0]), ([[1.0, 2.0]], [1.0, 3.0]), ([3.0], [2.0, 1.0])]
    for num, den in cases:
        with warnings.catch_warnings(record=True) as got_w:
            warnings.simplefilter("always")
            got = tf2ss(num, den)
        with warnings.catch_warnings(record=True) as want_w:
            warnings.simplefilter("always")
            want = scipy.signal.tf2ss(num, den)
        assert [str(w.message) for w in got_w] == [str(w.message) for w in want_w]
        for g, w in zip(got, want, strict=True):
            assert g.shape == w.shape and g.dtype == w.dtype and g.tobytes() == w.tobytes(), (num, den)


def test_simulating_a_delayed_loop_never_imports_scipy_signal():
    """A process that simulates a loop with a dead time and its verdicts (the Nyquist check's Pade sections)
    never imports scipy.signal: that import (scipy.stats with it) was ~0.8 s of every `fopidlab simulate`,
    `run` and joblib worker, a third of a small simulate's wall time."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from fopidlab.config import config_from_dict, parse_yaml\n"
        "from fopidlab.studies.simulate import simulate_config\n"
        "text = 'plant: {type: dc_motor, delay: 0.01}\\ncontroller: {type: pid, kp: 5, ki: 1, kd: 0.2}\\n'\n"
        "doc = parse_yaml(text + 'simulation: {t_final: 1}\\n', 'c.yaml')\n"
        "assert simulate_config(config_from_dict(doc, None)) is not None\n"
        "print(sorted(m for m in sys.modules if m.startswith(('scipy.signal', 'scipy.stats'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]", out.stdout
