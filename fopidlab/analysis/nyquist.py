"""Closed-loop stability of any linear loop by the Nyquist criterion, cross-checked by the roots of a
rational approximation.

The loop gain ``L(s) = C(s) G0(s) e^{-sL}`` is evaluated *exactly* at complex ``s`` (exact dead time, the
principal branch of every fractional power ``s^alpha``), so the verdict holds for the loop as written, not for
an approximation of it. By the argument principle on ``F = 1 + L`` along the D-contour (up the imaginary
axis, indented to the right around the imaginary-axis poles of ``L``: integrators, ``s^-lam``, undamped
modes; closed by a large arc in the right half plane) the number of closed-loop poles in the open right half
plane is ``Z = N + P``: ``P`` the open-loop poles of ``L`` there (the plant's unstable poles; a FOPID with
``0 <= mu < 2`` has none on the principal sheet: ``s^mu = -N_F`` puts them at ``|arg s| = pi / mu > pi/2``),
``N`` the clockwise encirclements of -1. By conjugate symmetry only the upper half of the contour is
traversed: ``Z = P - Delta / pi``, ``Delta`` the change of ``arg F`` from the small arc's real point
``s = eps`` up to ``s = j R`` and round to ``s = R``.

Robustness of the count:

* the change of argument is summed from an *adaptive* grid: an interval is bisected while ``F`` turns by
  more than 0.3 rad across it or moves by more than 0.3 of its distance from 0, so a close pass by -1 or the
  fast phase of a long delay is never stepped over;
* the arc radius ``R`` is chosen where the delay-free gain ``|C G0|`` has fallen below 0.5 for good, and
  ``|C G0| < 1`` is checked on the arc; then ``|L| < 1`` everywhere beyond (``|e^{-sL}| <= 1`` for
  ``Re s >= 0``), so no closed-loop pole lies outside and the arc adds less than a half-turn, taken exactly;
  a delay-free improper loop (an unfiltered ``s^mu`` outgrowing the plant's roll-off, S&B's continuous
  form) has ``|L| > 2`` on a large arc instead, which is then followed like the axis; a delayed loop whose
  gain does not fall below 1 at high frequency (neutral) gets no verdict (``stable = None``) and says why;
* the count must come out an integer (within 0.05 turn) and the curve must stay away from -1
  (``min |1 + L| > 1e-6``, else the loop is *marginal*).

Cross-check: the closed-loop poles of a rational approximation, the eigenvalues of its state-space closed
loop (well conditioned, unlike expanded polynomials): the controller's own realization (the Oustaloup filters
the simulator runs for a FOPID; exact for a PID), and a cascade of ``k`` [4/4] Pade sections of ``e^{-sL/k}``
(``k`` from the highest frequency where ``|L| >= 0.1``, so the Pade phase is accurate where the loop gain
matters). Its count of right-half-plane poles is reported beside the Nyquist count; they may differ where
the Oustaloup band does not cover the crossover (then the simulated loop is not the exact loop).

The sampled loop of a ``discrete_fopid`` (plant ZOH-discretized at T, ``C(z)`` of S&B eq. 22, dead time
``z^-d``) is treated the same way in z: the unit circle, indented outward around its poles on the circle
(the incremental law's ``z = 1``), ``Z_out = P_out - Delta / pi``, cross-checked by the roots of the
characteristic polynomial (:mod:`fopidlab.analysis.stability`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import scipy.linalg

from fopidlab.analysis.stability import sampled_plant
from fopidlab.models.controllers import Controller, FopidForm
from fopidlab.models.fractional import fractional_power
from fopidlab.models.plants import Plant, tf2ss

if TYPE_CHECKING:
    from fopidlab.models.discrete import DiscreteFOPID

__all__ = [
    "Verdict",
    "closed_loop_verdict",
    "loop_verdicts",
    "continuous_verdict",
    "rational_closed_loop_poles",
    "sampled_verdict",
    "verdict_columns",
    "verdict_text",
]

Fn = Callable[[np.ndarray], np.ndarray]

#: |1 + L| below this anywhere on the contour: the loop is marginal (a closed-loop pole on the axis / circle)
MARGINAL = 1e-6
#: bisection thresholds of the adaptive contour grid (rad of turn; fraction of |F|)
_TURN, _MOVE = 0.3, 0.3
#: points of the adaptive grid at most (a larger need means a pathological loop: no verdict)
_MAX_POINTS = 3_000_000
#: a real part within this fraction of |pole| (or 1e-12 absolute) counts as on the imaginary axis
_AXIS_TOL = 1e-7


@dataclass
class Verdict:
    """The closed-loop stability of one loop.

    ``stable``: True / False, None when no verdict (``reason`` says why); ``n_rhp``: closed-loop poles in
    the right half plane (outside the unit circle for ``domain = "z"``) by Nyquist; ``n_open_rhp``: the
    open-loop ones (P); ``encirclements``: clockwise encirclements of -1 (N); ``marginal``: the curve passes
    within :data:`MARGINAL` of -1; ``rational``: the cross-check (``n_rhp``, ``stable``, ``dominant_poles``,
    the approximation used), ``agrees`` whether its count equals Nyquist's."""

    domain: str
    stable: bool | None
    n_rhp: int | None
    n_open_rhp: int
    encirclements: int | None
    marginal: bool = False
    min_distance: float = math.nan
    axis_poles: list[float] = field(default_factory=list)
    n_points: int = 0
    R: float = math.nan
    reason: str = ""
    rational: dict[str, Any] | None = None

    @property
    def agrees(self) -> bool | None:
        if self.rational is None or self.n_rhp is None or self.rational.get("n_rhp") is None:
            return None
        return bool(self.rational["n_rhp"] == self.n_rhp)

    @property
    def label(self) -> str:
        """'stable', 'UNSTABLE (n RHP poles)', 'marginal' or 'undetermined'."""
        if self.marginal:
            return "marginal"
        if self.stable is None:
            return "undetermined"
        where = "outside the unit circle" if self.domain == "z" else "in the RHP"
        return "stable" if self.stable else f"UNSTABLE ({self.n_rhp} closed-loop poles {where})"

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON data (NaN: None)."""
        return {
            "method": "nyquist" + (" (z, unit circle)" if self.domain == "z" else " (s, D-contour)"),
            "stable": self.stable,
            "verdict": self.label,
            "n_rhp_closed_loop": self.n_rhp,
            "n_rhp_open_loop": self.n_open_rhp,
            "encirclements_cw": self.encirclements,
            "marginal": self.marginal,
            "min_abs_1_plus_L": self.min_distance if math.isfinite(self.min_distance) else None,
            "indented_at": self.axis_poles,
            "contour_points": self.n_points,
            "arc_radius": self.R if math.isfinite(self.R) else None,
            "reason": self.reason,
            "rational_check": self.rational,
            "rational_agrees": self.agrees,
        }


def verdict_text(v: dict[str, Any]) -> str:
    """'UNSTABLE (2 closed-loop poles in the RHP): N = 2, P = 0; rational check 2 (agrees)' and the like."""
    text = v["verdict"]
    if v["n_rhp_closed_loop"] is not None:
        text += f": Z = N + P = {v['encirclements_cw']} + {v['n_rhp_open_loop']}"
    if v["reason"]:
        text += f" ({v['reason']})"
    r = v.get("rational_check")
    if r is not None and r.get("n_rhp") is not None:
        agree = {True: "agrees", False: "DISAGREES", None: "nothing to compare"}[v["rational_agrees"]]
        text += f"; rational approximation: {r['n_rhp']} unstable pole(s) ({agree})"
    return text


def verdict_columns(v: Verdict | None) -> dict[str, Any]:
    """The verdict as table columns: ``cl_stable`` (true / false / empty) and ``cl_rhp_poles``."""
    if v is None:
        return {"cl_stable": None, "cl_rhp_poles": None}
    return {"cl_stable": None if v.marginal else v.stable, "cl_rhp_poles": v.n_rhp}


# --------------------------------------------------------------------------------------------------------
# the argument change along a contour, on an adaptive grid
# --------------------------------------------------------------------------------------------------------


def _arg_change(F: Fn, path: Fn, n0: int) -> tuple[float, float, int, bool]:
    """(change of arg F along ``path(t)``, t in [0, 1]; min |F|; points used; resolved). Vectorised:
    every interval that turns or moves too much is bisected at once, until none is left."""
    t = np.linspace(0.0, 1.0, max(int(n0), 3))
    f = F(path(t))
    resolved = False
    for _ in range(64):
        if not np.all(np.isfinite(f)):
            return math.nan, math.nan, t.size, False
        a, b = f[:-1], f[1:]
        with np.errstate(divide="ignore", invalid="ignore"):
            turn = np.abs(np.angle(b / a))
        move = np.abs(b - a) > _MOVE * np.minimum(np.abs(a), np.abs(b))
        bad = (turn > _TURN) | move
        bad &= np.diff(t) > 1e-15
        if not bad.any():
            resolved = True
            break
        if t.size + int(bad.sum()) > _MAX_POINTS:
            break
        tm = 0.5 * (t[:-1][bad] + t[1:][bad])
        t = np.concatenate([t, tm])
        f = np.concatenate([f, F(path(tm))])
        order = np.argsort(t, kind="stable")
        t, f = t[order], f[order]
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = float(np.sum(np.angle(f[1:] / f[:-1])))
    return delta, float(np.min(np.abs(f))), int(t.size), resolved


def _count(F: Fn, segments: list[tuple[Fn, int]]) -> tuple[float, float, int, bool]:
    total, dmin, points, ok = 0.0, math.inf, 0, True
    for path, n0 in segments:
        d, m, n, r = _arg_change(F, path, n0)
        total += d
        dmin = min(dmin, m)
        points += n
        ok &= r and math.isfinite(d)
    return total, dmin, points, ok


# --------------------------------------------------------------------------------------------------------
# the continuous loop in s
# --------------------------------------------------------------------------------------------------------


def _axis_path(a: float, b: float) -> Fn:
    """The axis s = j w, w from a to b, logarithmically in t."""
    return lambda t: 1j * a * (b / a) ** t


def _indent_path(w0: float, r0: float) -> Fn:
    """The half circle of radius r0 to the right of j w0, from j (w0 - r0) to j (w0 + r0)."""
    return lambda t: 1j * w0 + r0 * np.exp(1j * math.pi * (t - 0.5))


def _circle_path(a: float, b: float) -> Fn:
    """The unit circle z = e^{j th}, th from a to b."""
    return lambda t: np.exp(1j * (a + (b - a) * t))


def _form_of(ctrl: Controller) -> FopidForm | None:
    return ctrl.fopid_form()


def controller_s(ctrl: Controller) -> tuple[Fn, list[complex]]:
    """(s -> C(s) at complex s, exact; C's poles off the origin that are not in the open left half plane).

    A controller with a FOPID form: kp + ki s^-lam + kd s^mu [N_F / (s^mu + N_F)] on the principal branch
    (its only right-half-plane singularities: none for mu < 2; mu = 2 with a filter puts two on the axis).
    Any other (rational) controller: its modal form."""
    form = _form_of(ctrl)
    if form is not None:
        kp, ki, kd, lam, mu, NF = form.kp, form.ki, form.kd, form.lam, form.mu, form.N_F

        def power(s: np.ndarray, g: float) -> np.ndarray:
            return s ** int(g) if g == int(g) else np.exp(g * np.log(s))

        def C(s: np.ndarray) -> np.ndarray:
            out = np.full(s.shape, kp, dtype=complex)
            if ki != 0.0:
                out = out + ki * power(s, -lam)
            if kd != 0.0:
                smu = power(s, mu)
                out = out + kd * (smu if math.isinf(NF) else smu * NF / (smu + NF))
            return out

        extra = [complex(0.0, math.sqrt(NF))] if (kd != 0.0 and mu == 2.0 and math.isfinite(NF)) else []
        return C, extra
    m = ctrl.modal(ctrl.theta())
    p, c = m.poles, m.c
    d = m.d_e + m.d_y

    def Cm(s: np.ndarray) -> np.ndarray:
        z = s[..., None]
        return d + np.sum((c / (z - p) + np.conj(c) / (z - np.conj(p))) / 2.0, axis=-1)

    poles = [complex(x) for x in np.concatenate([p, np.conj(p)]) if x != 0 and not x.real < 0]
    return Cm, poles


def _plant_parts(plant: Plant) -> tuple[np.ndarray, np.ndarray, float]:
    num, den = plant.transfer_function()
    return np.asarray(num, float), np.asarray(den, float), float(plant.delay)


def _on_axis(r: complex) -> bool:
    return abs(r.real) <= max(_AXIS_TOL * abs(r), 1e-12)


def _poles_of(den: np.ndarray) -> np.ndarray:
    """Roots of a polynomial, its exact roots at 0 (trailing zero coefficients) returned as exact zeros."""
    d = np.trim_zeros(np.asarray(den, float), "f")
    k = d.size - np.trim_zeros(d, "b").size
    rest = np.roots(np.trim_zeros(d, "b")) if np.trim_zeros(d, "b").size > 1 else np.zeros(0)
    return np.concatenate([np.zeros(k, complex), rest.astype(complex)])


def _corners(num: np.ndarray, den: np.ndarray, delay: float, form: FopidForm | None) -> list[float]:
    r = np.concatenate([_poles_of(num), _poles_of(den)])
    out = [float(abs(x)) for x in r if abs(x) > 1e-12]
    if delay > 0:
        out.append(1.0 / delay)
    if form is not None:
        kp, ki, kd = abs(form.kp), abs(form.ki), abs(form.kd)
        with np.errstate(all="ignore"):
            if kp > 0 and ki > 0 and form.lam > 0:
                out.append(float((ki / kp) ** (1.0 / form.lam)))
            if kp > 0 and kd > 0 and form.mu > 0:
                out.append(float((kp / kd) ** (1.0 / form.mu)))
            if kd > 0 and math.isfinite(form.N_F) and form.mu > 0:
                out.append(float(form.N_F ** (1.0 / form.mu)))
    out = [x for x in out if math.isfinite(x) and 1e-12 < x < 1e12]
    return out or [1.0]


def continuous_verdict(plant: Plant, ctrl: Controller, *, rational: bool = True) -> Verdict:
    """The Nyquist verdict of the unity-feedback loop ``C G`` in s (module docstring)."""
    num, den, delay = _plant_parts(plant)
    C, c_poles = controller_s(ctrl)

    def G0(s: np.ndarray) -> np.ndarray:
        return np.polyval(num, s) / np.polyval(den, s)

    def CG0(s: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            return C(s) * G0(s)

    def F(s: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            return 1.0 + CG0(s) * np.exp(-s * delay)

    poles = np.concatenate([_poles_of(den), np.asarray(c_poles, complex)])
    n_open = int(sum(1 for p in poles if p.real > 0 and not _on_axis(p)))
    axis = sorted({round(float(p.imag), 12) for p in poles if _on_axis(p) and p.imag > 1e-12})
    corners = _corners(num, den, delay, _form_of(ctrl))
    lo_c, hi_c = min(corners), max(corners)
    eps = 1e-6 * lo_c
    # R: |C G0| below 0.5 from there on (coarse grid up to 1e6 x the highest corner), < 1 on the arc
    wg = np.geomspace(1e-3 * lo_c, 1e6 * hi_c, 40 * max(2, math.ceil(math.log10(1e9 * hi_c / lo_c))))
    mag = np.abs(CG0(1j * wg))
    big = np.flatnonzero(~(mag < 0.5))
    undetermined = Verdict("s", None, None, n_open, None, axis_poles=axis)
    theta = np.linspace(0.0, 0.5 * math.pi, 181)
    growing = bool(big.size and big[-1] == wg.size - 1)  # |L| does not fall below 0.5 up to the grid's top
    if growing:
        # an improper delay-free loop (an unfiltered s^mu outgrowing the plant's roll-off): on a large arc
        # |L| >> 1, so 1 + L has no zero beyond it and the arc's turn is counted like the axis'
        R = float(wg[-1])
        if delay > 0 or not np.all(np.abs(CG0(R * np.exp(1j * theta))) > 2.0):
            undetermined.reason = "|L(jw)| does not fall below 1 at high frequency (improper or neutral loop)"
            return _with_rational(undetermined, plant, ctrl, rational)
    else:
        R = float(max(10.0 * eps, 2.0 * wg[big[-1] + 1] if big.size else wg[0], 1.1 * max(axis, default=0.0)))
        if not np.all(np.abs(CG0(R * np.exp(1j * theta))) < 1.0):
            undetermined.reason = f"|C G0| does not stay below 1 on the arc |s| = {R:.3g}"
            return _with_rational(undetermined, plant, ctrl, rational)

    def per_span(a: float, b: float) -> int:
        return int(60 * math.log10(b / a) + (b - a) * delay / 0.3) + 8

    segs: list[tuple[Fn, int]] = [(lambda t: eps * np.exp(0.5j * math.pi * t), 16)]  # small arc at 0
    a = eps
    for w0 in axis:
        if not eps < w0 < R:
            continue
        r0 = min(1e-6 * w0, 0.25 * (w0 - a))
        b = w0 - r0
        segs.append((_axis_path(a, b), per_span(a, b)))
        segs.append((_indent_path(w0, r0), 16))
        a = w0 + r0
    segs.append((_axis_path(a, R), per_span(a, R)))
    if per_span(eps, R) > _MAX_POINTS:
        undetermined.reason = (
            f"the delay turns the phase {R * delay:.3g} rad below |L| < 0.5: too fast to follow"
        )
        return _with_rational(undetermined, plant, ctrl, rational)
    if growing:  # the arc from j R down to R, followed like the axis
        segs.append((lambda t: R * np.exp(0.5j * math.pi * (1.0 - t)), 64))
    delta, dmin, npts, ok = _count(F, segs)
    if (
        not growing
    ):  # the arc: F stays in the right half plane (|L| < 1): it turns by the principal difference
        fa, fb = F(np.array([1j * R]))[0], F(np.array([R + 0j]))[0]
        delta += float(np.angle(fb / fa))
    turns = -delta / math.pi
    v = Verdict("s", None, None, n_open, None, min_distance=dmin, axis_poles=axis, n_points=npts, R=R)
    v.marginal = bool(dmin < MARGINAL)
    if not ok or abs(turns - round(turns)) > 0.05:
        v.reason = f"the contour count is not resolved ({turns:.3f} turns)"
    else:
        N = int(round(turns))
        v.encirclements, v.n_rhp = N, n_open + N
        v.stable = bool(v.n_rhp == 0 and not v.marginal)
        if v.n_rhp < 0:
            v.stable, v.reason = None, f"negative count Z = {v.n_rhp}: the open-loop poles are miscounted"
    return _with_rational(v, plant, ctrl, rational)


# --------------------------------------------------------------------------------------------------------
# the rational cross-check (state-space closed loop)
# --------------------------------------------------------------------------------------------------------

SS = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _series(s1: SS, s2: SS) -> SS:
    """s2 after s1 (SISO)."""
    A1, B1, C1, D1 = s1
    A2, B2, C2, D2 = s2
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    return A, B, C, D2 @ D1


def _parallel(parts: list[tuple[float, SS]]) -> SS:
    A = scipy.linalg.block_diag(*[p[1][0] for p in parts])
    B = np.vstack([p[1][1] for p in parts])
    C = np.hstack([g * p[2] for g, p in parts])
    D = sum((g * p[3] for g, p in parts), np.zeros((1, 1)))
    return A, B, C, D


def _modes_ss(ctrl: Controller) -> SS:
    """The controller's realization (its modes) as a real state space from -y (= e at r = 0) to u."""
    m = ctrl.modal(ctrl.theta())
    blocks, bs, cs = [], [], []
    for p, c in zip(m.poles, m.c, strict=True):
        if c == 0:
            continue
        if abs(p.imag) > 0:  # z = x + j y, z' = p z + in, out Re(c z)
            blocks.append(np.array([[p.real, -p.imag], [p.imag, p.real]]))
            bs += [1.0, 0.0]
            cs += [c.real, -c.imag]
        else:
            blocks.append(np.array([[p.real]]))
            bs.append(1.0)
            cs.append(c.real)
    n = sum(b.shape[0] for b in blocks)
    A = scipy.linalg.block_diag(*blocks) if blocks else np.zeros((0, 0))
    return (
        A,
        np.array(bs, float).reshape(n, 1),
        np.array(cs, float).reshape(1, n),
        np.array([[m.d_e + m.d_y]]),
    )


def _fraction_ss(gamma: float, form: FopidForm) -> SS:
    A, B, C, D = fractional_power(gamma, form.N, form.band).cascade_ss()
    return (
        np.asarray(A, float),
        np.asarray(B, float).reshape(-1, 1),
        np.asarray(C, float).reshape(1, -1),
        (np.asarray(D, float).reshape(1, 1)),
    )


def _form_ss(form: FopidForm) -> SS:
    """The FOPID kp + ki O(-lam) + kd O(mu) with Oustaloup filters (a sampled controller's continuous form,
    unfiltered; needs mu <= 1 for a proper O(mu))."""
    one: SS = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1)))
    parts: list[tuple[float, SS]] = [(form.kp, one)]
    if form.ki:
        parts.append((form.ki, _fraction_ss(-form.lam, form)))
    if form.kd:
        parts.append((form.kd, _fraction_ss(form.mu, form)))
    return _parallel(parts)


def _pade_ss(delay: float, k: int) -> SS:
    """A cascade of k [4/4] Pade sections of e^{-s delay / k}."""
    h = delay / k
    # [4/4] Pade of e^{-x}, x = s h: (1680 - 840x + 180x^2 - 20x^3 + x^4) / (the same with +x)
    num = np.array([1.0, -20.0 / h, 180.0 / h**2, -840.0 / h**3, 1680.0 / h**4])
    den = np.array([1.0, 20.0 / h, 180.0 / h**2, 840.0 / h**3, 1680.0 / h**4])
    one = tf2ss(num, den)  # (scipy.signal's, without importing it: a simulate's verdicts need it)
    sec: SS = tuple(np.atleast_2d(np.asarray(x, float)) for x in one)  # type: ignore[assignment]
    out = sec
    for _ in range(k - 1):
        out = _series(out, sec)
    return out


def rational_closed_loop_poles(plant: Plant, ctrl: Controller, w_top: float) -> tuple[np.ndarray, dict]:
    """Closed-loop poles of the loop with the controller's realization and a Pade cascade for the delay
    (accurate to ``w_top`` rad/s); and a description of the approximation."""
    delay = float(plant.delay)
    info: dict[str, Any] = {}
    if ctrl.sampled:
        form = cast("FopidForm", ctrl.fopid_form())
        if form.kd and form.mu > 1.0:
            raise ValueError("the unfiltered s^mu with mu > 1 has no proper rational approximation")
        Cs = _form_ss(form)
        info["controller"] = f"Oustaloup N = {form.N} on {list(form.band)} (continuous form)"
    else:
        Cs = _modes_ss(ctrl)
        info["controller"] = "the realization as simulated" + (
            " (Oustaloup filters)" if ctrl.approximated else " (exact)"
        )
    Gs: SS = tuple(np.atleast_2d(np.asarray(x, float)) for x in plant.state_space())  # type: ignore[assignment]
    sys = Cs
    if delay > 0:
        k = int(min(60, max(1, math.ceil(w_top * delay / 2.0))))
        sys = _series(sys, _pade_ss(delay, k))
        info["delay"] = f"{k} x [4/4] Pade of e^(-s {delay:g}/{k})"
    A, B, C, D = _series(sys, Gs)
    gain = 1.0 + float(D[0, 0])
    if abs(gain) < 1e-12:
        raise ValueError("1 + L(inf) = 0: the loop is ill-posed")
    Acl = A - B @ C / gain
    return np.linalg.eigvals(Acl) if Acl.size else np.zeros(0, complex), info


def _w_top(plant: Plant, ctrl: Controller) -> float:
    """The highest frequency where |L(jw)| >= 0.1 (coarse grid), what the Pade cascade must follow."""
    num, den, delay = _plant_parts(plant)
    C, _ = controller_s(ctrl)
    corners = _corners(num, den, delay, _form_of(ctrl))
    w = np.geomspace(1e-3 * min(corners), 1e4 * max(corners), 800)
    with np.errstate(all="ignore"):
        mag = np.abs(C(1j * w) * np.polyval(num, 1j * w) / np.polyval(den, 1j * w))
    big = np.flatnonzero(mag >= 0.1)
    return float(w[big[-1]]) if big.size else float(w[0])


def _with_rational(v: Verdict, plant: Plant, ctrl: Controller, rational: bool) -> Verdict:
    if not rational:
        return v
    try:
        poles, info = rational_closed_loop_poles(plant, ctrl, _w_top(plant, ctrl))
    except (ValueError, np.linalg.LinAlgError) as exc:
        v.rational = {"n_rhp": None, "reason": str(exc)}
        return v
    v.rational = _pole_summary(poles, info, "s")
    return v


def _pole_summary(poles: np.ndarray, info: dict[str, Any], domain: str) -> dict[str, Any]:
    if domain == "s":
        key = poles.real
        tol = 1e-9 * np.maximum(1.0, np.abs(poles))
        n = int(np.sum(key > tol))
        marginal = bool(np.any(np.abs(key) <= tol))
    else:
        key = np.abs(poles)
        n = int(np.sum(key > 1.0 + 1e-9))
        marginal = bool(np.any(np.abs(key - 1.0) <= 1e-9))
    order = np.argsort(-key)[:4]
    return {
        **info,
        "n_poles": int(poles.size),
        "n_rhp": n,
        "stable": bool(n == 0 and not marginal),
        "marginal": marginal,
        "dominant_poles": [[float(p.real), float(p.imag)] for p in poles[order]],
    }


# --------------------------------------------------------------------------------------------------------
# the sampled loop in z
# --------------------------------------------------------------------------------------------------------


def sampled_verdict(plant: Plant, ctrl: Controller) -> Verdict | None:
    """The Nyquist verdict of the sampled loop ``C(z) G_zoh(z)`` on the unit circle, with the roots of its
    characteristic polynomial as the cross-check; None when the dead time is not a multiple of T."""
    T = float(cast("DiscreteFOPID", ctrl).T)
    gz = sampled_plant(plant, T)
    if gz is None:
        return None
    gn, gd = gz
    wc = np.asarray(cast("DiscreteFOPID", ctrl).coefficients(), dtype=float)
    cd = np.zeros(wc.size)
    cd[0], cd[1] = 1.0, -1.0
    num, den = np.polymul(gn, wc), np.polymul(gd, cd)

    def F(z: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            return 1.0 + np.polyval(num, z) / np.polyval(den, z)

    poles = _poles_of(den)
    r = np.abs(poles)
    on = np.abs(r - 1.0) <= 1e-9
    n_open = int(np.sum(r > 1.0 + 1e-9))
    angles = sorted({round(float(abs(np.angle(p))), 12) for p in poles[on]})
    eps = 1e-6
    psi = 0.5 * math.pi + math.asin(eps / 2.0)  # the outward arc around e^{j th} meets the circle at +-psi
    delta_th = float(np.angle(1.0 + eps * np.exp(1j * psi)))  # ... at angle th +- delta_th

    def arc(th: float, p0: float, p1: float) -> Fn:
        c = complex(math.cos(th), math.sin(th))
        return lambda t: c + eps * np.exp(1j * (th + p0 + (p1 - p0) * t))

    segs: list[tuple[Fn, int]] = []
    a = 0.0
    if angles and angles[0] == 0.0:
        segs.append((arc(0.0, 0.0, psi), 16))
        a = delta_th
    for th in angles:
        if th == 0.0 or th == round(math.pi, 12):
            continue
        b = th - delta_th
        segs.append((_circle_path(a, b), 400))
        segs.append((arc(th, -psi, psi), 16))
        a = th + delta_th
    end = math.pi
    last: tuple[Fn, int] | None = None
    if angles and angles[-1] == round(math.pi, 12):
        end = math.pi - delta_th
        last = (arc(math.pi, -psi, 0.0), 16)
    segs.append((_circle_path(a, end), 800))
    if last is not None:
        segs.append(last)
    delta, dmin, npts, ok = _count(F, segs)
    turns = delta / math.pi  # counter-clockwise turns of the whole circle (twice the upper half, / 2 pi)
    v = Verdict("z", None, None, n_open, None, min_distance=dmin, n_points=npts, R=1.0)
    v.axis_poles = [float(x) for x in angles]
    v.marginal = bool(dmin < MARGINAL)
    if not ok or abs(turns - round(turns)) > 0.05:
        v.reason = f"the contour count is not resolved ({turns:.3f} turns)"
    else:
        W = int(round(turns))
        v.encirclements, v.n_rhp = -W, n_open - W  # ccw turns W: Z_out = P_out - W
        v.stable = bool(v.n_rhp == 0 and not v.marginal)
    char = np.trim_zeros(np.polyadd(den, num), "f")
    roots = np.roots(char) if char.size > 1 else np.zeros(0, complex)
    v.rational = _pole_summary(roots, {"polynomial": "characteristic polynomial in z (exact)"}, "z")
    return v


def closed_loop_verdict(plant: Plant, ctrl: Controller, *, rational: bool = True) -> Verdict:
    """The loop's primary verdict: the sampled loop in z for a sampled controller whose plant delay is a
    multiple of T, else the continuous loop in s."""
    if ctrl.sampled:
        v = sampled_verdict(plant, ctrl)
        if v is not None:
            return v
    return continuous_verdict(plant, ctrl, rational=rational)


def _safe(fn: Callable[[], Verdict | None], domain: str) -> Verdict | None:
    """A verdict that never raises: an unexpected numerical failure is an undetermined verdict."""
    try:
        return fn()
    except (ValueError, ArithmeticError, np.linalg.LinAlgError, AttributeError, TypeError) as exc:
        # (a plug-in controller without the sampled interface, a numerical failure): no verdict, says why
        return Verdict(domain, None, None, 0, None, reason=f"not computed: {type(exc).__name__}: {exc}")


def loop_verdicts(plant: Plant, ctrl: Controller) -> dict[str, Verdict]:
    """The verdicts of the loop's variants as :func:`fopidlab.analysis.loop_analysis.loop_variants` names
    them: ``exact`` for a continuous controller; ``sampled`` (z) and ``continuous`` (the FOPID it
    approximates, in s) for a sampled one. The first is the primary verdict."""
    out: dict[str, Verdict] = {}
    if ctrl.sampled:
        v = _safe(lambda: sampled_verdict(plant, ctrl), "z")
        if v is not None:
            out["sampled"] = v
        c = _safe(lambda: continuous_verdict(plant, ctrl), "s")
        out["continuous"] = cast(Verdict, c)
        return out
    out["exact"] = cast(Verdict, _safe(lambda: continuous_verdict(plant, ctrl), "s"))
    return out
