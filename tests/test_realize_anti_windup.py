"""Anti-windup in the realized controller (issue 11: a user loop FOPDT + saturation + PID with anti-windup
through analyze, a quick tuning study, best/*.yaml -> realize -> C compile).

The generated C is run by a tiny harness (tests/test_realize.py ``_run_c``) on a saturating error sequence
and compared with an independent double-precision reference written here from the textbook law (Astrom &
Hagglund, *Advanced PID Control*, 2006, sec. 3.5): back-calculation ``ki/s e -> 1/s (ki e + kb (v - u))``,
clamping = no integration while saturated with the error driving further in, on the realization's modal
state space discretized by scipy's zero-order hold (cont2discrete, matrix exponential) with the correction
of each step's start held over the step.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from test_realize import _run_c
from typer.testing import CliRunner

from fopidlab.cli import app
from fopidlab.config import config_from_dict, load_config
from fopidlab.errors import ConfigError
from fopidlab.models.controllers import FOPID, PID, negative_power_zpk
from fopidlab.models.realize import c_source, modal_state_space, realize

# module-scoped fixtures: under pytest-xdist (`make test`: -n 2 --dist loadgroup) the module stays on one
# worker, so they are built once
pytestmark = pytest.mark.xdist_group("test_realize_anti_windup")

runner = CliRunner()
CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]

FOPDT = {"type": "transfer_function", "num": [2], "den": [10, 1], "delay": 0.5}  # 2 e^{-0.5 s} / (10 s + 1)
SAT = {"type": "saturation", "limit": 1}

# the user loop of issue 11: FOPDT + saturation +-1 + PID with back-calculation anti-windup
FOPDT_PID_AW = """
name: fopdt_pid_aw
study: tuning
plant: {type: transfer_function, num: [2], den: [10, 1], delay: 0.5}
nonlinearity: {type: saturation, limit: 1}
controller: {type: pid, N_F: 100, anti_windup: {method: back_calculation, gain: 1}}
simulation: {t_final: 40, dt: 0.01}
tuning:
  optimizers: [PSO]
  costs: [IAE]
  bounds:
    k5: {kp: [0, 5], ki: [0, 2], kd: [0, 1]}
  quick: {repeats: 2, agents: 4, iterations: 3, t_final: 20}
"""

TS = 0.01
N_SAT, N_BACK = 1000, 1500  # 10 s with e = 1 (saturated), then 15 s with e = -0.5
R = 1.0
YS = np.concatenate([np.zeros(N_SAT), np.full(N_BACK, 1.5)])


def _invoke(*args: object):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


def _integral_states(ctrl: PID | FOPID, A: np.ndarray) -> np.ndarray:
    """The states of ki s^-lam: a PID's integrator (pole 0); a FOPID's real states whose pole is one of the
    Oustaloup poles of s^-lam (negative_power_zpk, the realization's integral branch)."""
    real = np.abs(A - np.diag(np.diag(A))).sum(axis=0) + np.abs(A - np.diag(np.diag(A))).sum(axis=1) == 0
    if isinstance(ctrl, FOPID):
        ap = ctrl.approximation
        poles = negative_power_zpk(np.array([ctrl.lam]), ap.N, ap.band)[2][0].real
    else:
        poles = np.array([0.0])
    return real & np.isclose(np.diag(A)[:, None], poles[None, :], rtol=1e-9, atol=1e-12).any(axis=1)


def _reference(ctrl: PID | FOPID, lo: float, hi: float, ys: np.ndarray) -> np.ndarray:
    """sat(u[k]) of the controller's modal form (realize's modal_state_space: an integral state z with
    u = ki w z + ...), ZOH-discretized by scipy, with the anti-windup of A & H sec. 3.5 in double precision:
    back-calculation z' = e + (kb / ki) (v - u) on the states of ki s^-lam, v - u of the step's start held
    over the step; clamping: those states take no input while (u - v) e > 0."""
    ss = modal_state_space(ctrl.modal(ctrl.theta()))
    A, B, C, D = ss["A"], ss["B"], ss["C"].ravel(), ss["D"].ravel()
    integ = _integral_states(ctrl, A)
    aw = ctrl.anti_windup
    kb = aw.gain if aw is not None and aw.method == "back_calculation" else 0.0
    b_aw = np.where(integ, kb / ctrl.ki, 0.0)
    Ad, Bd, *_ = scipy.signal.cont2discrete((A, np.column_stack([B, b_aw]), C[None, :], np.zeros((1, 3))), TS)
    x = np.zeros(A.shape[0])
    out = []
    for y in ys.astype(np.float32).astype(float):
        inp = np.array([R - y, -y])
        u = float(C @ x + D @ inp)
        v = min(max(u, lo), hi)
        if aw is not None and aw.method == "clamping" and (u - v) * inp[0] > 0:
            x = Ad @ x + np.where(integ[:, None], 0.0, Bd[:, :2]) @ inp
        else:
            x = Ad @ x + Bd @ np.append(inp, v - u)
        out.append(v if aw is not None else u)
    return np.array(out)


def _steps_to_leave_saturation(v: np.ndarray) -> int:
    """Steps after the error turns negative until the output leaves the upper limit 1 for good (the
    derivative kick of the switch dips it for a few steps: the last step at the limit counts)."""
    at_limit = np.flatnonzero(v[N_SAT:] >= 1.0 - 1e-6)
    return int(at_limit[-1]) + 1 if at_limit.size else 0


@pytest.fixture(scope="module")
def tuned(tmp_path_factory) -> tuple[Path, Path]:
    """(config file, run folder) of the loop's quick tuning study through the CLI."""
    folder = tmp_path_factory.mktemp("aw")
    config = folder / "fopdt_pid_aw.yaml"
    config.write_text(FOPDT_PID_AW)
    res = _invoke("run", config, "--out", folder / "run", "--quick", "--jobs", "1")
    assert res.exit_code == 0, res.output
    return config, folder / "run"


def test_user_loop_with_anti_windup_analyze_tune_realize_compile_run(tmp_path, tuned):
    config, run_dir = tuned
    res = _invoke("analyze", config, "--out", tmp_path / "an")
    assert res.exit_code == 0, res.output
    best = run_dir / "quick" / "best" / "k5_IAE.yaml"
    cfg = load_config(best)
    ctrl = cfg.loop.controller
    assert ctrl.anti_windup is not None and ctrl.anti_windup.method == "back_calculation"

    real_dir = tmp_path / "realize"
    res = _invoke("realize", run_dir, "--out", real_dir)
    assert res.exit_code == 0, res.output
    data = json.loads((real_dir / "realization.json").read_text())
    # the integrator (pole 0, first state) gets kb / ki of v - u (A & H sec. 3.5), the derivative filter none
    assert data["anti_windup"]["limits"] == [-1.0, 1.0]
    np.testing.assert_allclose(data["anti_windup"]["state_gains"][0], 1.0 / ctrl.ki, rtol=1e-12)
    assert all(g == 0.0 for g in data["anti_windup"]["state_gains"][1:])
    (c_file,) = real_dir.glob("*_controller.c")
    src = c_file.read_text()
    prefix = c_file.stem.removesuffix("_controller")
    assert f"#define {prefix.upper()}_U_MAX 1.000000000e+00f" in src  # the saturation's limits as constants
    if CC is None:
        pytest.skip("no C compiler")
    done = subprocess.run([CC, *CFLAGS, "-c", str(c_file), "-o", str(tmp_path / "c.o")], capture_output=True)
    assert done.returncode == 0, done.stderr.decode()
    v_c = _run_c(tmp_path, src, prefix, R, YS)
    np.testing.assert_allclose(v_c, _reference(ctrl, -1.0, 1.0, YS), rtol=0, atol=1e-4)
    assert np.all(np.abs(v_c) <= 1.0)


@needs_cc
@pytest.mark.parametrize("windup", [{"method": "back_calculation", "gain": 1.0}, {"method": "clamping"}])
def test_c_anti_windup_matches_reference_and_stops_winding(tmp_path, windup):
    """kp 2, ki 0.5, kd 0.3 at ts = 10 ms: e = 1 for 10 s, then e = -0.5. Without anti-windup the integrator
    winds to ki * 10 s = 5 and u = -1 + 5 - 0.25 t' stays above 1 for t' = 12 s (1200 steps, by hand); with
    either anti-windup the output leaves saturation within a few steps."""
    pid = {"type": "pid", "kp": 2.0, "ki": 0.5, "kd": 0.3, "N_F": 100, "anti_windup": windup}
    d = {"name": "aw", "plant": FOPDT, "nonlinearity": SAT, "simulation": {"dt": TS}, "controller": pid}
    cfg = config_from_dict(d)
    ctrl = cfg.loop.controller
    data = realize(cfg, tmp_path / "r")
    src = Path(data["files"][1]).read_text()
    v_c = _run_c(tmp_path, src, "aw", R, YS)
    # float vs double: ~eps_float of the largest |u| (the derivative kick kd N_F 1.5 = 45)
    np.testing.assert_allclose(v_c, _reference(ctrl, -1.0, 1.0, YS), rtol=0, atol=2e-5)

    plain = dataclasses.replace(ctrl, anti_windup=None)
    (tmp_path / "plain").mkdir()
    u_plain = _run_c(tmp_path / "plain", c_source(plain, "plain", TS), "plain", R, YS)
    # the wound-up float integrator (|x| up to 10, 2500 float additions of 1e-2 e) drifts ~1e-5 per 1e3 steps
    np.testing.assert_allclose(u_plain, _reference(plain, -1.0, 1.0, YS), rtol=0, atol=1e-4)
    back_plain = _steps_to_leave_saturation(np.clip(u_plain, -1.0, 1.0))
    back_aw = _steps_to_leave_saturation(v_c)
    assert abs(back_plain - 1200) <= 2
    assert back_aw <= 5
    assert u_plain[N_SAT - 1] == pytest.approx(2.0 + 0.5 * (N_SAT - 1) * TS, rel=1e-4)  # wound up


@needs_cc
@pytest.mark.parametrize("windup", [{"method": "back_calculation", "gain": 2.0}, {"method": "clamping"}])
def test_c_anti_windup_of_a_fopid(tmp_path, windup):
    """A FOPID (lam 0.9: seven Oustaloup integral modes; mu 1.5: complex derivative modes, the C code's 2x2
    path) under an asymmetric saturation [-0.5, 2]: the correction reaches exactly the s^-lam states (gain
    kb / ki) and the C output equals the reference."""
    fo = {"type": "fopid", "kp": 2.0, "ki": 0.5, "kd": 0.3, "lam": 0.9, "mu": 1.5, "N_F": 100,
          "approximation": {"N": 3, "band": [0.01, 100]}, "anti_windup": windup}  # fmt: skip
    sat = {"type": "saturation", "lower": -0.5, "upper": 2.0}
    cfg = config_from_dict({"name": "fo", "plant": FOPDT, "nonlinearity": sat, "simulation": {"dt": TS},
                            "controller": fo})  # fmt: skip
    ctrl = cfg.loop.controller
    data = realize(cfg, tmp_path / "r")
    integ = _integral_states(ctrl, np.array(data["controller"]["A"]))
    assert integ.sum() == 7  # 2 N + 1 Oustaloup poles
    gains = np.array(data["anti_windup"]["state_gains"])
    np.testing.assert_allclose(gains[integ], 1.0 / ctrl.ki, rtol=1e-9)
    assert np.all(gains[~integ] == 0.0)
    v_c = _run_c(tmp_path, Path(data["files"][1]).read_text(), "fo", R, YS)
    v_ref = _reference(ctrl, -0.5, 2.0, YS)
    assert v_ref.max() == 2.0 and v_ref.min() == -0.5  # both limits are hit
    np.testing.assert_allclose(v_c, v_ref, rtol=0, atol=1e-4)


def test_anti_windup_needs_limits_and_real_integrating_modes(tmp_path, monkeypatch):
    ctrl = PID(kp=1.0, ki=1.0, anti_windup={"method": "clamping"})
    with pytest.raises(ConfigError, match="needs the limits of the saturation"):
        c_source(ctrl, "x", TS)
    # a realization whose integrating mode were complex cannot carry the correction: refused, exit 2, one line
    monkeypatch.setattr(FOPID, "integrating_weights", lambda self, thetas: np.ones_like(self.modal(
        self.theta()).c.real)[None, :])  # fmt: skip
    cfg = tmp_path / "fo.yaml"
    cfg.write_text(
        "name: fo\nplant: {type: dc_motor}\nnonlinearity: {type: saturation, limit: 1}\n"
        "controller: {type: fopid, kp: 1, ki: 1, kd: 1, lam: 0.9, mu: 1.5, anti_windup: {method: clamping}}\n"
    )
    res = _invoke("realize", cfg, "--out", tmp_path / "r")
    assert res.exit_code == 2
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith("fopidlab: error: controller.anti_windup: realize cannot carry it")
    assert not (tmp_path / "r").exists()
