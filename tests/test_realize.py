"""Controller realizations (fopidlab.models.realize): Dakua & Pati eqs. 87-88 from a config, the JSON forms,
and
the generated C compiled with ``cc -c -Wall -Werror`` and run against double-precision references."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from conftest import REPO

from fopidlab.config import config_from_dict, load_config
from fopidlab.errors import ConfigError
from fopidlab.models.discrete import incremental_law, round_half_away
from fopidlab.models.fractional import fractional_power
from fopidlab.models.realize import c_source, modal_state_space, realize, realize_controller

ROOT = REPO
CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]

# Dakua & Pati eq. 87 (s^0.0058) and eq. 88 (s^0.9998), N = 5, band [1e-3, 1e3], descending powers; the
# two eq. 87 misprints (den s^7 printed 6.962e07, num s^2 printed 1.242e05) and eq. 88's garbled/unprinted
# numerator constant are handled as in tests/test_fractional.py.
EQ87_NUM = [
    1.041,
    773.9,
    1.275e05,
    5.631e06,
    6.962e07,
    2.44e08,
    2.431e08,
    6.886e07,
    5.529e06,
    1.243e05,
    748.9,
    1,
]
EQ87_DEN = [
    1,
    748.9,
    1.243e05,
    5.529e06,
    6.886e07,
    2.431e08,
    2.44e08,
    6.962e07,
    5.631e06,
    1.275e05,
    773.9,
    1.041,
]
EQ88_NUM_S11_TO_S1 = [998.6, 3.977e05, 3.511e07, 8.304e08, 5.5e09, 1.033e10, 5.511e09, 8.363e08, 3.597e07,
                      4.333e05, 1398]  # fmt: skip
EQ88_DEN = [
    1,
    1398,
    4.333e05,
    3.597e07,
    8.363e08,
    5.511e09,
    1.033e10,
    5.5e09,
    8.304e08,
    3.511e07,
    3.977e05,
    998.6,
]


def _sig4(x) -> np.ndarray:
    return np.array([float(f"{v:.3e}") for v in np.asarray(x, dtype=float)])


def test_realize_reproduces_eqs_87_88_to_the_printed_digits(tmp_path):
    """configs/fopid_eq59.yaml (eq. 86: s^0.0058 and s^0.9998, N = 5, [1e-3, 1e3])."""
    data = realize(load_config(ROOT / "configs" / "fopid_eq59.yaml"), tmp_path)
    e87 = data["elements"]["s^0.0058"]["tf"]
    e88 = data["elements"]["s^0.9998"]["tf"]
    np.testing.assert_array_equal(_sig4(e87["num"]), EQ87_NUM)
    np.testing.assert_array_equal(_sig4(e87["den"]), EQ87_DEN)
    np.testing.assert_array_equal(_sig4(e88["num"][:-1]), EQ88_NUM_S11_TO_S1)
    np.testing.assert_array_equal(_sig4(e88["den"]), EQ88_DEN)
    assert len(data["elements"]["s^0.0058"]["zpk"]["zeros"]) == 11  # 2N + 1 (FOMCON oustafod)
    on_disk = json.loads((tmp_path / "realization.json").read_text())
    assert on_disk["elements"]["s^0.0058"]["tf"] == e87


def test_json_forms_are_the_controller():
    """The modal state space, the branches' zpk and the elements reproduce the FOPID's frequency response."""
    cfg = load_config(ROOT / "configs" / "fopid_eq59.yaml")
    ctrl = cfg.loop.controller
    data = realize_controller(ctrl)
    w = np.logspace(-3, 3, 25)
    s = 1j * w
    ref = sum(ctrl.modal(ctrl.theta()).freq_response(w))
    ss = data["controller"]
    A, B, C, D = (np.array(ss[k]) for k in "ABCD")
    H = np.array([(C @ np.linalg.solve(si * np.eye(len(A)) - A, B) + D)[0, 0] for si in s])
    np.testing.assert_allclose(H, ref, rtol=1e-9)

    def zpk(b):
        z = np.array([complex(*v) for v in b["zpk"]["zeros"]])
        p = np.array([complex(*v) for v in b["zpk"]["poles"]])
        return b["zpk"]["gain"] * np.prod(s[:, None] - z, axis=1) / np.prod(s[:, None] - p, axis=1)

    branches = list(data["branches"].values())
    np.testing.assert_allclose(ctrl.kp + zpk(branches[0]) + zpk(branches[1]), ref, rtol=1e-9)
    np.testing.assert_allclose(zpk(data["elements"]["s^0.9998"]), fractional_power(0.9998).freq_response(w),
                               rtol=1e-12)  # fmt: skip


def _run_c(tmp_path: Path, src: str, prefix: str, r: float, ys: np.ndarray) -> np.ndarray:
    """Compile the generated file with a harness that feeds r and y[k] and prints u[k]."""
    (tmp_path / "ctrl.c").write_text(src)
    yv = ",\n".join(f"{y:.9e}f" for y in ys)
    harness = (
        '#include <stdio.h>\n#include "ctrl.c"\n'
        f"static const float Y[{ys.size}] = {{\n{yv}\n}};\n"
        f"int main(void)\n{{\n    {prefix}_state_t s;\n    int k;\n    {prefix}_init(&s);\n"
        f"    for (k = 0; k < {ys.size}; ++k) {{\n"
        f'        printf("%.9g\\n", (double){prefix}_step(&s, {r!r}f, Y[k]));\n    }}\n    return 0;\n}}\n'
    )
    (tmp_path / "main.c").write_text(harness)
    exe = tmp_path / "prog"
    subprocess.run([CC, *CFLAGS, "-O1", "main.c", "-o", str(exe), "-lm"], cwd=tmp_path, check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    return np.array([float(v) for v in out.split()])


@needs_cc
@pytest.mark.parametrize("cfg", ["incubator_table2.yaml", "fopid_eq59.yaml"])
def test_c_file_compiles_with_wall_werror(tmp_path, cfg):
    data = realize(load_config(ROOT / "configs" / cfg), tmp_path)
    cfile = Path(data["files"][1])
    subprocess.run([CC, *CFLAGS, "-c", str(cfile), "-o", str(tmp_path / "ctrl.o")], check=True)
    assert (tmp_path / "ctrl.o").stat().st_size > 0


@needs_cc
def test_discrete_c_code_runs_the_incremental_law(tmp_path):
    """S&B Table II with clamp [0, 255] and six decimals: the C step function equals eq. 29 in double
    precision (incremental_law) to float precision."""
    cfg = load_config(ROOT / "configs" / "incubator_table2.yaml")
    ctrl = cfg.loop.controller
    ys = np.concatenate([np.linspace(0.0, 37.0, 60), 36.1 + 0.4 * np.sin(np.arange(60) / 3.0)])
    u_c = _run_c(tmp_path, c_source(ctrl, "inc"), "inc", 36.1, ys)
    e = round_half_away(36.1 - ys.astype(np.float32).astype(float), 6)
    u_ref = incremental_law(e, ctrl.coefficients(), u_min=0.0, u_max=255.0, decimals=6)
    assert u_ref.max() == 255.0 and u_ref.min() < 255.0  # the clamp is exercised
    np.testing.assert_allclose(u_c, u_ref, atol=2e-3)


@needs_cc
@pytest.mark.parametrize(
    "derivative_on, orders",
    [("error", (0.0058, 0.9998)), ("measurement", (0.0058, 0.9998)), ("error", (0.5, 1.5))],
)
def test_continuous_c_code_is_the_zoh_of_the_modal_form(tmp_path, derivative_on, orders):
    """Eq. 86's FOPID (and one with complex modes, mu = 1.5) at ts = 1 ms: the C code equals scipy's ZOH
    discretization (cont2discrete + dlsim, double) of the realization's modal state space, to single
    precision of its largest term (the direct feedthrough ~ kd N_F / 2 = 3.75e4 times |y|, cancelled by the
    fast modes: float leaves ~1e-6 of it)."""
    c = {"type": "fopid", "kp": 3.8581, "ki": 0.6937, "lam": 0.0058, "kd": 75.0, "mu": 0.9998, "N_F": 1000}
    d = {"plant": {"type": "dc_motor"}, "controller": {**c, "derivative_on": derivative_on, "lam": orders[0],
                                                       "mu": orders[1]}}  # fmt: skip
    ctrl = config_from_dict(d).loop.controller
    ts, n = 1e-3, 3000
    ys = 0.8 * (1 - np.exp(-np.arange(n) * ts / 0.3)) + 0.05 * np.sin(np.arange(n) * ts * 20)
    u_c = _run_c(tmp_path, c_source(ctrl, "fo", ts), "fo", 1.0, ys)
    ss = modal_state_space(ctrl.modal(ctrl.theta()))
    sysd = scipy.signal.cont2discrete((ss["A"], ss["B"], ss["C"], ss["D"]), ts, method="zoh")
    yf = ys.astype(np.float32).astype(float)
    _, u_ref, _ = scipy.signal.dlsim(sysd[:4] + (ts,), np.column_stack([1.0 - yf, -yf]))
    u_ref = u_ref.ravel()
    biggest = np.abs(ss["D"]).max() * max(1.0, np.abs(ys).max())
    np.testing.assert_allclose(u_c, u_ref, rtol=0, atol=1e-6 * biggest)
    if orders[1] > 1:  # s^1.5 N / (s^1.5 + N) has complex modes: the C code's 2x2 rotation path
        assert "_KIND" in (tmp_path / "ctrl.c").read_text()
    elif derivative_on == "measurement":
        assert abs(u_ref[0]) < 10  # no derivative kick on the reference step
    else:  # the kick kd N_F / (1 + N_F wh^-mu) ~ 75 * 500 of the filtered derivative at the step
        assert u_ref[0] > 1e4


def test_errors():
    d = {"plant": {"type": "dc_motor"}, "controller": {"type": "none"}}
    with pytest.raises(ConfigError, match="controller.type"):
        realize_controller(config_from_dict(d).loop.controller)
    d = {"plant": {"type": "dc_motor"}, "controller": {"type": "pid", "kp": 1.0}}
    with pytest.raises(ConfigError, match="--ts"):
        c_source(config_from_dict(d).loop.controller, "x", None)


def test_cli_realize(tmp_path):
    from typer.testing import CliRunner

    from fopidlab.cli import app

    res = CliRunner().invoke(
        app, ["realize", str(ROOT / "configs" / "fopid_eq59.yaml"), "--out", str(tmp_path)]
    )
    assert res.exit_code == 0, res.output
    assert "s^0.0058 ~= (1.041 s^11 + 773.9 s^10" in res.output  # eq. 87's leading terms
    res = CliRunner().invoke(app, ["realize", str(ROOT / "configs" / "incubator_table2.yaml"), "--json",
                                   "--out", str(tmp_path)])  # fmt: skip
    data = json.loads(res.output)
    assert len(data["w"]) == 7 and (tmp_path / "incubator_table2_controller.c").is_file()


# --------------------------------------------------------------------------------------------------------
# precision: the float code's integrator does not drift (Kahan), and a double option (issue 22 item 4)
# --------------------------------------------------------------------------------------------------------

DRIFT_STEPS = 1_000_000
PI_CONFIG = """\
name: drift
plant: {type: dc_motor}
controller: {type: pid, kp: 1, ki: 1, kd: 0}
simulation: {t_final: 1, dt: 1.0e-3}
"""


def _final_u(tmp_path: Path, src: str, prefix: str, steps: int, flags: tuple[str, ...] = ()) -> float:
    """Compile ``src`` with a harness that runs ``steps`` samples of a constant error (r = 1, y = 0) and
    prints the last u."""
    (tmp_path / "ctrl.c").write_text(src)
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "ctrl.c"\n'
        f"int main(void)\n{{\n    {prefix}_state_t s;\n    long k;\n    double u = 0.0;\n"
        f"    {prefix}_init(&s);\n"
        f"    for (k = 0; k < {steps}L; ++k) {{\n        u = (double){prefix}_step(&s, 1.0f, 0.0f);\n    }}\n"
        '    printf("%.17g\\n", u);\n    return 0;\n}\n'
    )
    exe = tmp_path / "prog"
    subprocess.run([CC, *CFLAGS, "-O2", *flags, "main.c", "-o", str(exe), "-lm"], cwd=tmp_path, check=True)
    return float(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout)


@needs_cc
def test_the_float_integrator_does_not_drift_over_a_million_samples(tmp_path):
    """PI (kp = ki = 1) at ts = 1 ms under a constant error e = 1: the integrator's exact ZOH step is
    x += ts e (pole 0: a - 1 = 0, b = ts), so after K samples u = kp e + ki ts (K - 1) = 1000.0 for
    K = 1e6 (the output of sample K uses the state of K - 1 steps). A plain float running sum drifts by about
    1.3 % there (float32 cumsum below, the C code before issue 22); the compensated float code and the
    double code must not."""
    cfg = config_from_dict(__import__("yaml").safe_load(PI_CONFIG), "drift.yaml")
    exact = 1.0 + 1e-3 * (DRIFT_STEPS - 1)
    naive = float(
        np.cumsum(np.full(DRIFT_STEPS - 1, np.float32(1e-3), dtype=np.float32), dtype=np.float32)[-1]
    )
    naive_drift = abs(1.0 + naive - exact) / exact
    assert naive_drift > 5e-3  # the drift the plain float sum has (it is the 1.3 % of issue 22)
    for precision, tol in (("float", 1e-6), ("double", 1e-12)):
        src = c_source(cfg.loop.controller, "drift", 1e-3, None, precision)
        assert ("double x[" in src) == (precision == "double")
        u = _final_u(tmp_path, src, "drift", DRIFT_STEPS)
        assert abs(u - exact) / exact < tol, (precision, u, exact, naive_drift)


@needs_cc
@pytest.mark.parametrize("cfg", ["incubator_table2.yaml", "fopid_eq59.yaml"])
def test_double_c_file_compiles_with_wall_werror(tmp_path, cfg):
    data = realize(load_config(ROOT / "configs" / cfg), tmp_path, precision="double")
    src = Path(data["files"][1]).read_text()
    assert data["precision"] == "double" and "float" not in src.replace("floor(", "")
    subprocess.run([CC, *CFLAGS, "-c", data["files"][1], "-o", str(tmp_path / "ctrl.o")], check=True)


@needs_cc
def test_double_c_code_is_the_zoh_of_the_modal_form_to_double_precision(tmp_path):
    """Eq. 86's FOPID at ts = 1 ms, as in test_continuous_c_code_is_the_zoh_of_the_modal_form: in double the C
    code equals the same per-mode recursion in numpy float64 to 1e-12 of the largest term (float: 1e-6)."""
    c = {"type": "fopid", "kp": 3.8581, "ki": 0.6937, "lam": 0.0058, "kd": 75.0, "mu": 0.9998, "N_F": 1000}
    ctrl = config_from_dict({"plant": {"type": "dc_motor"}, "controller": c}).loop.controller
    ts, n = 1e-3, 3000
    ys = 0.8 * (1 - np.exp(-np.arange(n) * ts / 0.3)) + 0.05 * np.sin(np.arange(n) * ts * 20)
    (tmp_path / "ctrl.c").write_text(c_source(ctrl, "fo", ts, None, "double"))
    yv = ",\n".join(f"{y:.17e}" for y in ys)  # y in double (a float array rounds some y twice)
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "ctrl.c"\n'
        f"static const double Y[{n}] = {{\n{yv}\n}};\n"
        "int main(void)\n{\n    fo_state_t s;\n    int k;\n    fo_init(&s);\n"
        f"    for (k = 0; k < {n}; ++k) {{\n"
        '        printf("%.17g\\n", fo_step(&s, 1.0, Y[k]));\n    }\n    return 0;\n}\n'
    )
    subprocess.run([CC, *CFLAGS, "-O1", "main.c", "-o", "prog", "-lm"], cwd=tmp_path, check=True)
    out = subprocess.run([str(tmp_path / "prog")], capture_output=True, text=True, check=True).stdout
    u_c = np.array([float(v) for v in out.split()])
    ss = modal_state_space(ctrl.modal(ctrl.theta()))
    sysd = scipy.signal.cont2discrete((ss["A"], ss["B"], ss["C"], ss["D"]), ts, method="zoh")
    yf = ys
    _, u_ref, _ = scipy.signal.dlsim(sysd[:4] + (ts,), np.column_stack([1.0 - yf, -yf]))
    biggest = np.abs(ss["D"]).max() * max(1.0, np.abs(ys).max())
    # scipy's expm of the whole stiff modal matrix (poles 1e-3 ... 1e6 rad/s) is itself good to ~3e-8 of
    # the largest term; the same per-mode recursion in numpy float64 is the double reference
    np.testing.assert_allclose(u_c, u_ref.ravel(), rtol=0, atol=1e-7 * biggest)
    from fopidlab.models.realize import _mode_table

    m = _mode_table(ss, ts)
    assert not np.any(m["kind"])  # real modes only (mu < 1)
    x = np.zeros(m["b"].size)
    u_np = np.empty(n)
    for k in range(n):
        inp = np.array([1.0 - yf[k], -yf[k]])
        u_np[k] = m["D"] @ inp + m["C"] @ x
        x = x + m["am1"][:, 0] * x + m["b"] * inp[m["input"]]
    np.testing.assert_allclose(u_c, u_np, rtol=0, atol=1e-12 * biggest)


def test_an_unknown_precision_is_refused():
    cfg = load_config(ROOT / "configs" / "fopid_eq59.yaml")
    with pytest.raises(ConfigError, match="--precision: must be float or double, got 'half'"):
        c_source(cfg.loop.controller, "c", 1e-3, None, "half")
