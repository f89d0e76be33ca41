"""Realizations of a config's controller for implementation: JSON data and a self-contained C file.

* Continuous ``fopid`` / ``pid`` (Dakua & Pati eqs. 83-89): every fractional element s^lam and s^mu as
  Oustaloup realizes it (:func:`fopidlab.models.fractional.fractional_power`: transfer-function coefficients
  in
  descending powers of s, as printed in eqs. 87-89, zeros/poles/gain and a cascade state space), the two
  branches as the simulator realizes them (ki s^-lam with an exact integrator for lam >= 1; the filtered
  derivative kd s^mu N_F / (s^mu + N_F)), and the whole controller as a real modal state space
  ``x' = A x + B [e; -y]``, ``u = C x + D [e; -y]``. The C file implements it at a sampling period ``ts``
  (exact zero-order-hold discretization of each mode, ``x[k+1] = a x[k] + b in[k]``).
* ``discrete_fopid`` (Sousa & Barreto eqs. 21-22, 29): K_p, K_i, K_d, alpha and the coefficients
  w_0 ... w_{M+1}; the C file implements u[k] = u[k-1] + w^T E[k] with the configured clamp and rounding.

The C code (C99, ``float`` by default or ``double`` with ``precision``, fixed coefficients, a state struct,
an init and a step function, no dynamic memory) is what an 8-bit MCU (S&B's ATmega328p, 2 KB SRAM) needs.
Every running sum (a mode's state, the discrete law's u) is updated with Kahan's compensated summation: in a
plain float sum an integrator under a constant error drifts by ~1 % after 1e6 samples (each increment
rounds to the state's ulp), compensated it stays within 1e-6 (tests/test_realize.py); on AVR ``double`` is
float too, so compensation, not a wider type, is what keeps the integral there. Modes are updated in delta
form,
``x += (a - 1) x + b in`` with ``a - 1 = e^{p ts} - 1`` stored (computed without cancellation,
:func:`fopidlab.models.discretization.zoh_modes`): a slow Oustaloup pole (1e-3 rad/s at
ts = 1 ms gives a = 1 - 1e-6) keeps its precision in single precision, where ``a`` itself would round to
within 6e-8 of 1 and lose the pole.

Anti-windup (``controller.anti_windup``, a saturation [lo, hi] right after the controller; the limits become
constants of the C file): the step computes u = C x + D in, v = min(max(u, lo), hi) and returns v, as the
simulator does (:mod:`fopidlab.models.controllers`, :mod:`fopidlab.sim.engine`):

* back-calculation (gain kb): each integrating state (a mode of ki s^-lam, state z with ki w_i z its share of
  u, so ``c_i = ki w_i``) gets the input ``in + (kb w_i / c_i) (v - u)`` = ``e + (kb / ki) (v - u)``, the
  correction of the step's start held over the step, through the same exact ZOH gain b as the error;
* clamping: while ``(u - v) e > 0`` (saturated, the error driving further in) the integrating states take no
  input for the step, ``x[k+1] = a x[k]``.

A realization that cannot carry the anti-windup (an integrating mode that is complex) is refused with a
:class:`~fopidlab.errors.ConfigError` rather than written without it.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.io import atomic_write, write_json
from fopidlab.models.controllers import Controller, Modes, negative_power_zpk
from fopidlab.models.discrete import DiscreteFOPID
from fopidlab.models.discretization import zoh_modes
from fopidlab.models.fractional import RationalApprox, fractional_power
from fopidlab.models.nonlinearities import Saturation

__all__ = ["realize_controller", "c_source", "realize", "saturation_limits", "windup_gains"]


def _cplx(values: np.ndarray) -> list[list[float]]:
    return [[float(np.real(v)), float(np.imag(v))] for v in np.asarray(values, dtype=complex)]


def _full_conjugates(poles: np.ndarray) -> np.ndarray:
    """Modes keep one pole of each complex pair (Im > 0): put the partners back."""
    p = np.asarray(poles, dtype=complex)
    tol = 1e-12 * np.maximum(1.0, np.abs(p))
    return np.concatenate([p, np.conj(p[np.abs(p.imag) > tol])])


def _block(gain: float, zeros: np.ndarray, poles: np.ndarray) -> dict[str, Any]:
    """Tf (descending powers, den monic), zpk and a state space of gain * prod(s - z) / prod(s - p)."""
    zeros = np.asarray(zeros, dtype=complex)
    poles = np.asarray(poles, dtype=complex)
    num = gain * np.real(np.poly(zeros)) if zeros.size else np.array([gain])
    den = np.real(np.poly(poles)) if poles.size else np.array([1.0])
    out: dict[str, Any] = {
        "tf": {"num": [float(x) for x in num], "den": [float(x) for x in den]},
        "zpk": {"zeros": _cplx(zeros), "poles": _cplx(poles), "gain": float(gain)},
    }
    if np.all(zeros.imag == 0) and np.all(poles.imag == 0) and zeros.size <= poles.size:
        A, B, C, D = RationalApprox(gain, zeros.real, poles.real).cascade_ss()
        out["ss"] = {"form": "cascade", "A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist()}
    return out


def _element(r: RationalApprox) -> dict[str, Any]:
    return _block(r.gain, r.zeros, r.poles)


def modal_state_space(modes: Modes) -> dict[str, Any]:
    """Real modal state space of a controller's modes: inputs [e, -y]; a real mode is one state, a complex
    pair (kept once in ``modes``) two: z = xr + j xi, z' = p z + in, u += Re(c z) = cr xr - ci xi."""
    tol = 1e-12 * np.maximum(1.0, np.abs(modes.poles))
    blocks = []
    for p, c, on_e, t in zip(modes.poles, modes.c, modes.drive_e, tol, strict=True):
        if c == 0:
            continue
        col = 0 if on_e else 1
        if abs(p.imag) <= t:
            blocks.append((np.array([[p.real]]), np.eye(1, 2, col), np.array([[c.real]])))
        else:
            A = np.array([[p.real, -p.imag], [p.imag, p.real]])
            B = np.zeros((2, 2))
            B[0, col] = 1.0
            blocks.append((A, B, np.array([[c.real, -c.imag]])))
    n = sum(b[0].shape[0] for b in blocks)
    A, B, C = np.zeros((n, n)), np.zeros((n, 2)), np.zeros((1, n))
    i = 0
    for a, b, c in blocks:
        k = a.shape[0]
        A[i : i + k, i : i + k], B[i : i + k], C[:, i : i + k] = a, b, c
        i += k
    D = np.array([[modes.d_e, modes.d_y]])
    return {"form": "modal", "inputs": ["e", "-y"], "A": A, "B": B, "C": C, "D": D}


def saturation_limits(loop: Any) -> tuple[float, float] | None:
    """(lower, upper) of the saturation right after the controller (the anti-windup's), None if none."""
    nls = loop.nonlinearities
    return (float(nls[0].lower), float(nls[0].upper)) if nls and isinstance(nls[0], Saturation) else None


def windup_gains(ctrl: Controller) -> np.ndarray:
    """Per state of :func:`modal_state_space`: the gain ``w_i / c_i`` (= 1 / ki) of ``v - u`` into an
    integrating state (times kb for back-calculation; nonzero marks the states clamping stops), 0 on every
    other state. Raises where an integrating mode is complex (the C code corrects real modes only)."""
    theta = ctrl.theta()[None, :]
    modes = ctrl.population_modes(theta)  # the weights' (padded) mode order; c == 0 is skipped as in
    weights = ctrl.integrating_weights(theta)[0]  # modal_state_space(ctrl.modal(...))
    poles, cs = modes.poles[0], modes.c[0]
    tol = 1e-12 * np.maximum(1.0, np.abs(poles))
    gains: list[float] = []
    for p, c, w, t in zip(poles, cs, weights, tol, strict=True):
        if c == 0:
            continue
        if abs(p.imag) > t:
            if w != 0:
                raise ConfigError(
                    f"controller.anti_windup: realize cannot carry it, an integrating mode (pole {p:.6g}) is "
                    "complex; remove anti_windup to realize this controller"
                )
            gains += [0.0, 0.0]
        else:
            gains.append(float(w / c.real) if w != 0 else 0.0)
    return np.array(gains)


def _continuous(ctrl: Controller) -> dict[str, Any]:
    """A continuous controller with a :meth:`~Controller.fopid_form` (``realize_kind = "continuous"``)."""
    form = ctrl.fopid_form()
    assert form is not None  # realize_kind "continuous" controllers have one
    kp, ki, kd, lam, mu = form.kp, form.ki, form.kd, form.lam, form.mu
    N, band = form.N, form.band
    out: dict[str, Any] = {
        "type": ctrl.type_name,
        "parameters": {"kp": kp, "ki": ki, "kd": kd, "lam": lam, "mu": mu, "N_F": form.N_F,
                       "derivative_on": form.derivative_on},
        "approximation": {"method": "oustaloup", "N": N, "band": list(band)},
    }  # fmt: skip
    out["elements"] = {
        f"s^{lam:g}": _element(fractional_power(lam, N, band)),
        f"s^{mu:g}": _element(fractional_power(mu, N, band)),
    }
    g, z, p = negative_power_zpk(np.array([lam]), N, band)
    integral = _block(ki * float(g[0]), z[0], p[0])
    # the derivative branch alone (kp = ki = 0); its zeros are the poles of s^-mu (N / (1 + N s^-mu)), its
    # gain is matched to the modes' response at 1 rad/s
    der_modes = _derivative_branch(ctrl)
    poles = _full_conjugates(der_modes.poles[der_modes.c != 0])
    zeros = negative_power_zpk(np.array([mu]), N, band)[2][0].astype(complex) if poles.size else np.zeros(0)
    w0 = np.array([1.0])
    h = sum(der_modes.freq_response(w0))[0]  # type: ignore[index]  # the branch has modes: an array
    shape = np.prod(1j * w0[0] - zeros) / np.prod(1j * w0[0] - poles) if poles.size else 1.0
    derivative = _block(float(np.real(h / shape)), zeros, poles)
    out["branches"] = {
        f"ki s^-{lam:g}": integral,
        f"kd s^{mu:g} N_F/(s^{mu:g} + N_F)": derivative,
    }
    ss = modal_state_space(ctrl.modal(ctrl.theta()))
    out["controller"] = {
        "note": "u = C x + D [e; -y]; the -y column is zero unless derivative_on: measurement",
        **{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in ss.items()},
        "poles": _cplx(np.linalg.eigvals(ss["A"])) if ss["A"].size else [],
    }
    return out


def _derivative_branch(ctrl: Controller) -> Modes:
    """Modes of the controller's derivative branch alone: the same controller with kp = ki = 0 (on the error,
    the order the modes' response is summed in does not depend on it)."""
    alone = dataclasses.replace(ctrl, kp=0.0, ki=0.0, derivative_on="error")  # type: ignore[call-arg]  # a PID or FOPID
    return alone.modal(alone.theta())


def _discrete(ctrl: DiscreteFOPID) -> dict[str, Any]:
    w = ctrl.coefficients()
    return {
        "type": ctrl.type_name,
        "parameters": {n: getattr(ctrl, n) for n in ("kp", "ki", "kd", "lam", "mu", "T", "M", "wc")},
        "limits": {n: getattr(ctrl, n) for n in ("u_min", "u_max", "adc_step", "decimals")},
        "alpha": ctrl.alpha,
        "gains": ctrl.gains(),
        "w": [float(x) for x in w],
        "w_unrounded": [float(x) for x in ctrl.coefficients(rounded=False)],
        "law": "u[k] = u[k-1] + sum_j w[j] e[k-j], e = r - y (S&B eq. 29)",
    }


def realize_controller(ctrl: Controller) -> dict[str, Any]:
    """Plain-data realization of the controller (see the module docstring), by its ``realize_kind``."""
    return _realizer(ctrl)[0](ctrl)


def _realizer(ctrl: Controller) -> tuple:
    """(data, C source) writers of the controller's ``realize_kind``."""
    if ctrl.realize_kind not in _REALIZERS:
        raise ConfigError(
            f"controller.type: realize needs pid, fopid or discrete_fopid, got {ctrl.type_name!r}"
        )
    return _REALIZERS[ctrl.realize_kind]


# --------------------------------------------------------------------------------------------------------
# C code
# --------------------------------------------------------------------------------------------------------


def _f(x: float) -> str:
    """A C literal of the coefficient ``x``, written as a marker that :func:`_precision` turns into a float
    literal with 9 significant digits (round-trips an IEEE single) or a double one with 17."""
    if not math.isfinite(x):
        raise ConfigError(f"controller: coefficient {x!r} is not finite")
    return f"@{x:.17e}@"


#: the C code's real types
PRECISIONS = ("float", "double")
_MARK = re.compile(r"@([-+0-9.e]+)@")


def _precision(src: str, precision: str) -> str:
    """The generated code (written for ``float``, coefficients as markers) in ``precision``: ``float`` keeps
    the type and writes 9-digit ``f`` literals; ``double`` swaps the type, ``floorf`` and the ``0.0f``-style
    constants and writes 17-digit literals."""
    if precision not in PRECISIONS:
        raise ConfigError(f"--precision: must be float or double, got {precision!r}")
    if precision == "float":
        return _MARK.sub(lambda m: f"{float(m.group(1)):.9e}f", src)
    src = _MARK.sub(lambda m: f"{float(m.group(1)):.17e}", src)
    src = re.sub(r"\bfloat\b", "double", src).replace("floorf(", "floor(")
    return re.sub(r"\b(\d+\.\d+)f\b", r"\1", src)


def _c_array(name: str, values: np.ndarray) -> str:
    rows = [", ".join(_f(float(v)) for v in values[i : i + 4]) for i in range(0, len(values), 4)]
    body = ",\n    ".join(rows)
    return f"static const float {name}[{len(values)}] = {{\n    {body}\n}};\n"


def _prefix(name: str) -> str:
    p = re.sub(r"\W", "_", name).strip("_").lower() or "ctrl"
    return p if p[0].isalpha() else f"c_{p}"


def _c_discrete(ctrl: DiscreteFOPID, prefix: str, header: str, ts: float | None = None) -> str:
    w = ctrl.coefficients()
    n = w.size
    P = prefix.upper()
    rnd = ctrl.decimals is not None
    lines = [header, "#include <math.h>\n" if rnd else "", f"#define {P}_NW {n}\n"]
    lines.append(_c_array(f"{P}_W", w))
    lines.append(
        f"\n/* Controller state: the last output, the errors e[k] ... e[k-{n - 1}], and the rounding error\n"
        " * of u's running sum (Kahan's compensated summation: u does not drift under a constant error). */\n"
        f"typedef struct {{\n    float u;\n    float u_c;\n    float e[{P}_NW];\n}} {prefix}_state_t;\n\n"
        f"void {prefix}_init({prefix}_state_t *s)\n{{\n    int j;\n    s->u = 0.0f;\n    s->u_c = 0.0f;\n"
        f"    for (j = 0; j < {P}_NW; ++j) {{\n        s->e[j] = 0.0f;\n    }}\n}}\n\n"
    )
    if ctrl.decimals is not None:
        scale = f"{10.0**ctrl.decimals:.1f}f"
        lines.append(
            f"/* Round half away from zero to {ctrl.decimals} decimals (S&B: six-decimal arithmetic).\n"
            " * A float holds about 7 significant digits: for |x| >= 10 the rounding is float's own. */\n"
            f"static float {prefix}_round(float x)\n{{\n"
            f"    return x >= 0.0f ? floorf(x * {scale} + 0.5f) / {scale}\n"
            f"                     : -floorf(-x * {scale} + 0.5f) / {scale};\n"
            "}\n\n"
        )
    r = (lambda x: f"{prefix}_round({x})") if rnd else (lambda x: x)
    clamp = ""
    if ctrl.u_min is not None:
        clamp += f"    if (u < {_f(ctrl.u_min)}) {{\n        u = {_f(ctrl.u_min)};\n    }}\n"
    if ctrl.u_max is not None:
        clamp += f"    if (u > {_f(ctrl.u_max)}) {{\n        u = {_f(ctrl.u_max)};\n    }}\n"
    clamp_c = clamp.replace(";\n    }", ";\n        s->u_c = 0.0f;\n    }")  # a clamped u: no residue
    adc = (
        f"/* The measurement y comes from the A/D converter (quantizer step {ctrl.adc_step:g}). */\n"
        if ctrl.adc_step
        else ""
    )
    lines.append(
        f"/* One sample (every T = {ctrl.T:g} s): u[k] = u[k-1] + sum_j w[j] e[k-j] (S&B eq. 29). */\n{adc}"
        f"float {prefix}_step({prefix}_state_t *s, float r, float y)\n{{\n    int j;\n    float du = 0.0f;\n"
        f"    float u;\n    for (j = {P}_NW - 1; j > 0; --j) {{\n        s->e[j] = s->e[j - 1];\n    }}\n"
        f"    s->e[0] = {r('r - y')};\n    for (j = 0; j < {P}_NW; ++j) {{\n"
        f"        du += {P}_W[j] * s->e[j];\n    }}\n"
        + (
            f"    u = {r('s->u + du')};\n{clamp}    s->u = u;\n    return u;\n}}\n"
            if rnd
            else "    {\n        float d = du - s->u_c;\n        float t = s->u + d;\n"
            "        s->u_c = (t - s->u) - d;\n        u = t;\n    }\n"
            f"{clamp_c}    s->u = u;\n    return u;\n}}\n"
        )
    )
    return "".join(lines)


def _mode_table(ss: dict[str, Any], ts: float) -> dict[str, Any]:
    """The C code's per-state coefficients of the real modal form: the exact ZOH step of each mode
    (:func:`fopidlab.models.discretization.zoh_modes`), a real mode as (a - 1, b), a complex pair's two states
    as the 2x2 rotation of a = e^{p ts} (Re(a) - 1, Im(a)) and b's real and imaginary parts."""
    A, B, C = np.asarray(ss["A"]), np.asarray(ss["B"]), np.asarray(ss["C"])
    n = A.shape[0]
    first, pair = [], []  # the first state of every mode; whether it is a complex pair (2 states)
    i = 0
    while i < n:
        first.append(i)
        pair.append(i + 1 < n and A[i, i + 1] != 0.0)
        i += 2 if pair[-1] else 1
    poles = np.array(
        [complex(A[i, i], A[i + 1, i]) if c else A[i, i] for i, c in zip(first, pair, strict=True)], complex
    )
    am1_m, b_m = zoh_modes(poles, ts)
    am1 = np.zeros((n, 2))  # per state: (Re(a) - 1, Im(a)) of its mode (Im 0 for real modes)
    b = np.zeros(n)
    kind = np.zeros(n, dtype=int)  # 0 real, 1 first of a pair (xr), 2 second (xi)
    col = np.zeros(n, dtype=int)
    for i, c, a1, bb in zip(first, pair, am1_m, b_m, strict=True):
        col[i] = int(np.argmax(np.abs(B[i])))
        if c:
            am1[i] = am1[i + 1] = (a1.real, a1.imag)
            b[i], b[i + 1] = bb.real, bb.imag
            kind[i], kind[i + 1], col[i + 1] = 1, 2, col[i]
        else:
            am1[i, 0], b[i] = a1.real, bb.real
    return {"am1": am1, "b": b, "kind": kind, "input": col, "C": C.ravel(), "D": np.asarray(ss["D"]).ravel()}


def _c_windup(ctrl: Controller, saturation: tuple[float, float] | None, n: int, P: str) -> tuple[str, str]:
    """The anti-windup's constants and the expression of an integrating-capable real state's input
    (``in[...]`` plain when the controller has none); see the module docstring."""
    aw = getattr(ctrl, "anti_windup", None)
    if aw is None:
        return "", f"in[{P}_IN[i]]"
    if saturation is None:
        raise ConfigError(
            "controller.anti_windup: realize needs the limits of the saturation right after the controller"
        )
    g = windup_gains(ctrl)
    lo, hi = saturation
    consts = (
        f"/* anti-windup ({aw.method}) against the saturation [{lo:g}, {hi:g}] after the controller */\n"
        f"#define {P}_U_MIN {_f(lo)}\n#define {P}_U_MAX {_f(hi)}\n"
    )
    if not n:
        return consts, ""
    if aw.method == "back_calculation":
        consts += "/* gain of v - u into each state: kb w_i / c_i (kb / ki on the integral's states) */\n"
        consts += _c_array(f"{P}_WINDUP", float(aw.gain) * g)
        return consts, f"(in[{P}_IN[i]] + {P}_WINDUP[i] * (v_sat - u))"
    flags = ", ".join("1" if x != 0 else "0" for x in g)
    consts += (
        f"/* 1: an integrating state (no input while clamped) */\n"
        f"static const unsigned char {P}_WINDUP[{n}] = {{{flags}}};\n"
    )
    return consts, f"((clamped && {P}_WINDUP[i]) ? 0.0f : in[{P}_IN[i]])"


def _c_continuous(
    ctrl: Controller, prefix: str, header: str, ts: float | None,
    saturation: tuple[float, float] | None = None,
) -> str:  # fmt: skip
    if ts is None or not (math.isfinite(ts) and ts > 0):
        raise ConfigError(
            f"--ts: a continuous controller needs a finite sampling period > 0 for its C code, got {ts}"
        )
    ss = modal_state_space(ctrl.modal(ctrl.theta()))
    d = _mode_table(ss, ts)
    n = d["b"].size
    P = prefix.upper()
    lines = [header, f"#define {P}_NX {n}\n"]
    cplx = bool(np.any(d["kind"]))
    if n:
        lines += [_c_array(f"{P}_{k}", v) for k, v in (("AM1", d["am1"][:, 0]), ("B", d["b"]), ("C", d["C"]))]
        inputs = ", ".join(str(int(k)) for k in d["input"])
        lines.append(f"/* input of each state: 0 = e = r - y, 1 = -y */\n"
                     f"static const unsigned char {P}_IN[{n}] = {{{inputs}}};\n")  # fmt: skip
    if cplx:
        kinds = ", ".join(str(int(k)) for k in d["kind"])
        lines += [_c_array(f"{P}_A_IM", d["am1"][:, 1]),
                  f"/* 0: real mode, 1/2: real/imaginary part of a complex mode */\n"
                  f"static const unsigned char {P}_KIND[{n}] = {{{kinds}}};\n"]  # fmt: skip
    aw_consts, vin = _c_windup(ctrl, saturation, n, P)
    aw = getattr(ctrl, "anti_windup", None)
    lines.append(aw_consts)
    nx = max(n, 1)
    lines.append(
        "\n/* x: the modal states; c: the rounding error of each state's running sum (Kahan's compensated\n"
        " * summation: an integrating state does not drift under a constant error, even in float). */\n"
        f"typedef struct {{\n    float x[{nx}];\n    float c[{nx}];\n}} {prefix}_state_t;\n\n"
        f"void {prefix}_init({prefix}_state_t *s)\n{{\n    int i;\n"
        f"    for (i = 0; i < {nx}; ++i) {{\n        s->x[i] = 0.0f;\n        s->c[i] = 0.0f;\n    }}\n}}\n\n"
    )
    decl = "    int i;\n" if n else ""
    body = (
        decl
        + "    float in[2];\n    float u;\n"
        + ("    float v_sat;\n" if aw else "")
        + ("    int clamped;\n" if aw and aw.method == "clamping" and n else "")
        + "    in[0] = r - y;\n    in[1] = -y;\n"
        f"    u = {_f(float(d['D'][0]))} * in[0] + {_f(float(d['D'][1]))} * in[1];\n"
    )
    if n:
        body += f"    for (i = 0; i < {P}_NX; ++i) {{\n        u += {P}_C[i] * s->x[i];\n    }}\n"
    if aw:
        body += f"    v_sat = u < {P}_U_MIN ? {P}_U_MIN : (u > {P}_U_MAX ? {P}_U_MAX : u);\n"
        if aw.method == "clamping" and n:
            body += "    clamped = (u - v_sat) * in[0] > 0.0f;\n"
    if n and not cplx:
        body += (
            f"    for (i = 0; i < {P}_NX; ++i) {{\n"
            f"        {prefix}_add(&s->x[i], &s->c[i], {P}_AM1[i] * s->x[i] + {P}_B[i] * {vin});\n    }}\n"
        )
    elif n:
        vin_v = vin.replace(f"in[{P}_IN[i]]", "v")
        body += (
            f"    for (i = 0; i < {P}_NX; ++i) {{\n"
            f"        float v = in[{P}_IN[i]];\n"
            f"        if ({P}_KIND[i] == 0) {{\n"
            f"            {prefix}_add(&s->x[i], &s->c[i], {P}_AM1[i] * s->x[i] + {P}_B[i] * {vin_v});\n"
            f"        }} else if ({P}_KIND[i] == 1) {{\n"
            f"            float xr = s->x[i];\n            float xi = s->x[i + 1];\n"
            f"            {prefix}_add(&s->x[i], &s->c[i], "
            f"{P}_AM1[i] * xr - {P}_A_IM[i] * xi + {P}_B[i] * v);\n"
            f"            {prefix}_add(&s->x[i + 1], &s->c[i + 1], "
            f"{P}_A_IM[i] * xr + {P}_AM1[i] * xi + {P}_B[i + 1] * v);\n"
            f"            ++i;\n        }}\n    }}\n"
        )
    else:
        body += "    (void)s;\n"
    if n:
        lines.append(
            "/* x += d with Kahan's compensation c (c holds what the last additions lost to rounding;\n"
            " * compile without -ffast-math, which would optimise it away). */\n"
            f"static void {prefix}_add(float *x, float *c, float d)\n{{\n"
            "    float y = d - *c;\n    float t = *x + y;\n    *c = (t - *x) - y;\n    *x = t;\n}\n\n"
        )
    lines.append(
        f"/* One sample (every ts = {ts:g} s): u[k] = C x[k] + D in[k], then x[k+1] = a x[k] + b in[k] per\n"
        f" * mode (exact zero-order hold of the controller's modal form)."
        + (
            "\n * Anti-windup: returns v_sat = sat(u), the integrating states corrected (see the header).\n"
            if aw
            else ""
        )
        + f" */\nfloat {prefix}_step({prefix}_state_t *s, float r, float y)\n{{\n{body}"
        f"    return {'v_sat' if aw else 'u'};\n}}\n"
    )
    return "".join(lines)


def c_source(
    ctrl: Controller, name: str, ts: float | None = None, saturation: tuple[float, float] | None = None,
    precision: str = "float",
) -> str:  # fmt: skip
    """The C99 implementation (see the module docstring); ``ts`` is the sampling period of a continuous
    controller (a discrete one has its own T); ``saturation`` the (lower, upper) limits after the controller,
    which its anti-windup needs (:func:`saturation_limits`); ``precision`` its real type, ``float`` (an 8-bit
    MCU: there ``double`` is float too) or ``double``."""
    if precision not in PRECISIONS:
        raise ConfigError(f"--precision: must be float or double, got {precision!r}")
    return _precision(_c_source(ctrl, name, ts, saturation), precision)


def _c_source(ctrl: Controller, name: str, ts: float | None, saturation: tuple[float, float] | None) -> str:
    prefix = _prefix(name)
    kind = ctrl.type_name
    header = (
        f"/* {name}: {kind} controller, generated by fopidlab realize. Self-contained C99, float (the\n"
        " * running sums compensated, Kahan) or double.\n"
        f" * Use: {prefix}_state_t s; {prefix}_init(&s); then every sample u = {prefix}_step(&s, r, y).\n"
        " */\n"
    )
    writer = _realizer(ctrl)[1]
    if getattr(ctrl, "anti_windup", None) is not None:
        if ctrl.realize_kind != "continuous":
            raise ConfigError(f"controller.anti_windup: realize cannot carry it for type {kind!r}")
        return writer(ctrl, prefix, header, ts, saturation)
    return writer(ctrl, prefix, header, ts)


#: realize_kind -> (plain-data realization, C source)
_REALIZERS = {"continuous": (_continuous, _c_continuous), "incremental": (_discrete, _c_discrete)}


def realize(
    config: Any, out_dir: str | Path | None = None, ts: float | None = None, precision: str = "float"
) -> dict[str, Any]:
    """Realize ``config``'s controller; write ``realization.json`` and ``<name>_controller.c`` under
    ``out_dir`` (when given). ``ts`` defaults to ``simulation.dt`` for a continuous controller;
    ``precision``: the C code's real type (float or double)."""
    ctrl = config.loop.controller
    data = realize_controller(ctrl)
    if not ctrl.sampled:
        ts = float(config.settings.dt) if ts is None else float(ts)
        data["ts"] = ts
    limits = saturation_limits(config.loop)
    src = c_source(ctrl, config.name, ts, limits, precision)
    data["precision"] = precision
    aw = getattr(ctrl, "anti_windup", None)
    if aw is not None:
        data["anti_windup"] = {
            "method": aw.method, "gain": aw.gain, "limits": list(limits or ()),
            "state_gains": windup_gains(ctrl).tolist(),
            "note": "per state of controller: back-calculation adds kb * gain * (sat(u) - u) to its input; "
                    "clamping: no input on a nonzero-gain state while (u - sat(u)) e > 0",
        }  # fmt: skip
    data = {"name": config.name, **data}
    if out_dir is not None:
        write_realization(data, src, out_dir)
    return data


def write_realization(data: dict[str, Any], src: str, out_dir: str | Path) -> list[str]:
    """Write ``realization.json`` (``data``, with its ``files`` added) and the C file ``src`` under
    ``out_dir``; return the two paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jpath, cpath = out / "realization.json", out / f"{_prefix(data['name'])}_controller.c"
    data["files"] = [str(jpath), str(cpath)]
    write_json(jpath, data)
    atomic_write(cpath, src)
    return data["files"]
