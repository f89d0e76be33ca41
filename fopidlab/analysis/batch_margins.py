"""Ms, Mt, phase and gain margins of a whole population of loops in one vectorised pass.

Why: a constrained tuning (``tuning.constraints: {Ms: {max: 1.4}, PM: {min: 45}}``) needs these quantities for
every candidate of every iteration; :func:`fopidlab.analysis.margins.loop_margins` finds them for one loop
with scalar root finding, which for 300 candidates x 100 iterations is far slower than the simulation they
guard. Here the loop gains of all candidates are evaluated on one logarithmic grid as a ``(P, W)`` array and
every refinement (golden section for the peaks, bisection for the crossings) is a vectorised loop over the
candidates (or over all crossings of all candidates at once).

The loop gain is exact: ``L(jw) = C(jw) G(jw)`` with the plant's exact ``e^{-jwL}`` and, for the (F)OPID
family, the exact fractional powers ``kp + ki (jw)^-lam + kd (jw)^mu N_F / ((jw)^mu + N_F)`` (eq. 85, the
analysis's ``exact`` variant); any other continuous controller gives its own
``frequency_response(exact=True)``
per candidate. The conventions are :func:`~fopidlab.analysis.margins.loop_margins`'s (python-control's): the
phase margin of smallest magnitude over all gain crossings, the gain margin closest to 1 in log over all phase
crossings, ``Ms = max |1/(1 + L)|``, ``Mt = max |L/(1 + L)|``; a test compares the two on delayed and
fractional loops. A loop without a gain crossing in the band has ``PM = +inf``, one without a phase
crossing ``GM = +inf`` (nothing to violate a lower bound).

Like every margin, these describe the closed loop only if it is stable, so the batch also counts each loop's
closed-loop poles in the right half plane, ``Z``, by the Nyquist criterion on the same grid (the argument
principle on the half contour w = 0+ .. inf, indented around the n = lam + plant integrators at s = 0):
``Z = P + n/2 - D/pi``, with P the plant's RHP poles and D the unwrapped phase change of ``1 + L(jw)`` from
its low-frequency asymptote ``arg(K) - n pi/2`` to 0 at w -> inf (rounded to the nearest integer: the grid
ends where ``|L| < 0.3``, so the phase left out on either side is well under pi/2). An unstable loop can have
Ms <= 1.4 (its Nyquist curve encircles -1 far from it), which is why a constrained tuning asks for Z = 0 with
any frequency-domain bound.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fopidlab.analysis.margins import margin_grid_size
from fopidlab.models.controllers import Controller
from fopidlab.models.plants import Plant

__all__ = ["BatchMargins", "batch_band", "batch_margins", "BatchLoopGain"]

_FOPID_NAMES = ("kp", "ki", "kd", "lam", "mu")
#: most complex values held at once (P x W): the population is evaluated in chunks below it
_CHUNK = 2_000_000
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def _power(gamma: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(j w)^gamma for broadcastable gamma and w > 0 (principal branch); exact integer powers +-1 when every
    order is one (a PID), which is also several times faster."""
    g = np.asarray(gamma)
    if np.all(g == 1.0):
        return np.broadcast_to(1j * w, np.broadcast_shapes(g.shape, np.shape(w)))
    if np.all(g == -1.0):
        return np.broadcast_to(1.0 / (1j * w), np.broadcast_shapes(g.shape, np.shape(w)))
    return np.exp(g * np.log(w)) * np.exp(1j * g * (np.pi / 2.0))


class BatchLoopGain:
    """``L_i(jw) = C(theta_i, jw) G_i(jw)`` for a population: on a common grid or each row at its own w.

    ``plants`` is one plant for all rows or one per row (a plant family: members may differ in delay,
    order and gain)."""

    def __init__(self, controller: Controller, thetas: np.ndarray, plants: Plant | Sequence[Plant]) -> None:
        if controller.sampled:
            raise ValueError(
                "Ms, Mt, PM and GM constraints need a continuous-time controller (the sampled loop's "
                "margins: "
                "fopidlab analyze)"
            )
        self.controller = controller
        self.thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        P = self.thetas.shape[0]
        plist = [plants] * P if isinstance(plants, Plant) else list(plants)
        if len(plist) != P:
            raise ValueError(f"BatchLoopGain: {len(plist)} plants for {P} candidates")
        self.plants = plist
        uniq: dict[int, Plant] = {id(p): p for p in plist}
        self._tf = {k: (*p.transfer_function(), float(p.delay)) for k, p in uniq.items()}
        keys = list(uniq)
        #: per row, the index of its plant in ``keys`` (one lookup per call, not one ``id`` per row)
        self._pidx = np.array([keys.index(id(p)) for p in plist]) if len(keys) > 1 else np.zeros(P, int)
        self._keys = keys
        names = tuple(controller.param_names)
        form = controller.fopid_form()
        self._fopid = form is not None and set(names) <= set(_FOPID_NAMES)
        if self._fopid:
            assert form is not None
            cols = {n: self.thetas[:, names.index(n)] for n in names}
            base = form.gains()
            self._k = {n: cols.get(n, np.full(P, float(base.get(n, 1.0 if n in ("lam", "mu") else 0.0))))
                       for n in _FOPID_NAMES}  # fmt: skip
            self._nf = float(form.N_F)

    @property
    def size(self) -> int:
        return self.thetas.shape[0]

    def delays(self) -> np.ndarray:
        return np.array([float(p.delay) for p in self.plants])

    def _controller(self, rows: np.ndarray, w: np.ndarray, grid: bool) -> np.ndarray:
        """C for ``rows`` at ``w``: on the grid ``w`` (len(rows), W), or row k at ``w[k]`` (len(rows),)."""
        if self._fopid:
            k = {n: v[rows] for n, v in self._k.items()}
            if grid:
                k = {n: v[:, None] for n, v in k.items()}
                ww = w[None, :]
            else:
                ww = w
            smu = _power(k["mu"], ww)
            return k["kp"] + k["ki"] * _power(-k["lam"], ww) + k["kd"] * smu * self._nf / (smu + self._nf)
        out = []
        names = self.controller.param_names
        for j, r in enumerate(rows):
            c = dataclasses.replace(self.controller, **dict(zip(names, self.thetas[r], strict=True)))
            out.append(c.frequency_response(w if grid else w[j : j + 1], exact=True))
        return np.array(out) if grid else np.concatenate(out)

    def _plant(self, rows: np.ndarray, w: np.ndarray, grid: bool) -> np.ndarray:
        shape = (rows.size, w.size) if grid else (rows.size,)
        out = np.empty(shape, dtype=complex)
        idx = self._pidx[rows]
        for j, key in enumerate(self._keys):
            num, den, delay = self._tf[key]
            sel = idx == j
            if not np.any(sel):
                continue
            s = 1j * (w if grid else w[sel])
            g = np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * delay)
            out[sel] = g[None, :] if grid else g
        return out

    def on_grid(self, w: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """(len(rows), W): every row on the common grid ``w``."""
        rows = np.arange(self.size) if rows is None else rows
        with np.errstate(all="ignore"):
            return self._controller(rows, w, True) * self._plant(rows, w, True)

    def at(self, rows: np.ndarray, w: np.ndarray) -> np.ndarray:
        """(K,): row ``rows[k]`` at its own frequency ``w[k]``."""
        with np.errstate(all="ignore"):
            return self._controller(rows, w, False) * self._plant(rows, w, False)


@dataclass
class BatchMargins:
    """Per candidate (P,): Ms, Mt, the headline phase margin (deg) and gain margin (ratio), with their
    frequencies (rad/s); ``w_range`` and ``n`` the grid they were searched on."""

    Ms: np.ndarray
    Mt: np.ndarray
    PM: np.ndarray
    GM: np.ndarray
    #: closed-loop poles in the right half plane (Nyquist, module docstring); 0: the loop is stable
    Z: np.ndarray
    w_Ms: np.ndarray
    w_PM: np.ndarray
    w_GM: np.ndarray
    w_range: tuple[float, float]
    n: int

    def quantity(self, name: str) -> np.ndarray:
        return np.asarray(getattr(self, name), dtype=float)


def batch_band(L: BatchLoopGain) -> tuple[float, float]:
    """A band for the whole population: 1e-3 of the plants' lowest corner (poles, zeros, 1/L) to 1e2 of the
    highest, the top widened by decades (up to 1e8 rad/s) while some candidate's ``|L|`` there is above 0.3
    (as :func:`fopidlab.analysis.band.frequency_band` does for one loop)."""
    corners: list[float] = []
    for num, den, delay in L._tf.values():
        roots = np.concatenate([np.roots(num) if len(num) > 1 else [], np.roots(den) if len(den) > 1 else []])
        corners += [float(abs(r)) for r in roots if abs(r) > 1e-12]
        if delay > 0:
            corners.append(1.0 / delay)
    corners = corners or [1.0]
    lo, hi = 1e-3 * min(corners), 1e2 * max(corners)
    while hi < 1e8:
        z = np.abs(L.on_grid(np.array([hi])))[:, 0]
        if not np.any(np.isfinite(z) & (z > 0.3)):
            break
        hi *= 10.0
    return lo, hi


def batch_margins(
    L: BatchLoopGain,
    w_range: tuple[float, float] | None = None,
    n: int | None = None,
    quantities: tuple[str, ...] = ("Ms", "Mt", "PM", "GM"),
) -> BatchMargins:
    """Ms, Mt, PM, GM and Z of every row of ``L`` (module docstring); ``n`` grid points (default: as dense
    as :func:`~fopidlab.analysis.margins.margin_grid_size` asks for the largest delay, at most 20 000). Only
    the ``quantities`` named are computed (the others stay NaN; Z always is): a constraint on Ms alone
    skips the crossings' root finding."""
    lo, hi = batch_band(L) if w_range is None else (float(w_range[0]), float(w_range[1]))
    if not 0 < lo < hi:
        raise ValueError(f"w_range must satisfy 0 < low < high, got {(lo, hi)!r}")
    if n is None:
        n = min(margin_grid_size((lo, hi), float(np.max(L.delays(), initial=0.0)), per_decade=300), 20_000)
    w = np.geomspace(lo, hi, n)
    P = L.size
    out = {k: np.full(P, np.nan) for k in ("Ms", "Mt", "w_Ms", "w_Mt")}
    pm, wpm = np.full(P, np.inf if "PM" in quantities else np.nan), np.full(P, np.nan)
    gm, wgm = np.full(P, np.inf if "GM" in quantities else np.nan), np.full(P, np.nan)
    Z = np.zeros(P, dtype=int)
    step = max(1, _CHUNK // n)
    for start in range(0, P, step):
        rows = np.arange(start, min(P, start + step))
        z = L.on_grid(w, rows)
        for name, fn in (("Ms", _s_mag), ("Mt", _t_mag)):
            if name in quantities:
                val, wk = _peaks(L, rows, w, fn(z), fn)
                out[name][rows], out["w" + "_" + name][rows] = val, wk
        if "PM" in quantities:
            pm[rows], wpm[rows] = _phase_margins(L, rows, w, z)
        if "GM" in quantities:
            gm[rows], wgm[rows] = _gain_margins(L, rows, w, z)
        Z[rows] = _rhp_poles(L, rows, z)
    return BatchMargins(
        out["Ms"], out["Mt"], pm, gm, Z, out["w_Ms"], wpm, wgm, (lo, hi), int(n)
    )  # fmt: skip


def _low_frequency(L: BatchLoopGain, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row: the plant's RHP poles P, the low-frequency order n (controller integral order + plant
    integrators) and the asymptotic phase of 1 + L at w -> 0+."""
    P = np.zeros(rows.size)
    n = np.zeros(rows.size)
    theta0 = np.zeros(rows.size)
    idx = L._pidx[rows]
    for j, key in enumerate(L._keys):
        num, den, _delay = L._tf[key]
        sel = idx == j
        if not np.any(sel):
            continue
        den = np.trim_zeros(np.asarray(den, dtype=float), "f")
        num = np.trim_zeros(np.asarray(num, dtype=float), "f")
        m = 0
        while m < den.size - 1 and den[-1 - m] == 0.0:
            m += 1
        roots = np.roots(den[: den.size - m]) if den.size - m > 1 else np.zeros(0)
        P[sel] = float(np.sum(roots.real > 0))
        g_lf = num[-1] / den[-1 - m] if num.size and num[-1] != 0 else 0.0
        r = rows[sel]
        if L._fopid:
            ki, lam, kp = L._k["ki"][r], L._k["lam"][r], L._k["kp"][r]
        else:  # a general controller: its own response at a very low frequency
            ki, lam, kp = (
                np.zeros(r.size),
                np.zeros(r.size),
                np.real(L._controller(r, np.array([1e-12]), True)[:, 0]),
            )
        integral = (ki != 0) & (lam > 0)
        n[sel] = m + np.where(integral, lam, 0.0)
        k_lf = np.where(integral, ki, kp) * g_lf
        theta0[sel] = np.where(
            n[sel] > 0, np.angle(k_lf + 0j) - n[sel] * np.pi / 2, np.angle(1.0 + k_lf + 0j)
        )
    return P, n, theta0


def _rhp_poles(L: BatchLoopGain, rows: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Closed-loop RHP poles of each row by the Nyquist criterion (module docstring)."""
    P, n, theta0 = _low_frequency(L, rows)
    with np.errstate(invalid="ignore"):
        th = np.unwrap(np.angle(1.0 + z), axis=1)
    start = th[:, 0] - _wrap(th[:, 0] - theta0)  # continued to its asymptote at w -> 0+
    end = 2.0 * np.pi * np.round(th[:, -1] / (2.0 * np.pi))  # 1 + L -> 1 at w -> inf
    Z = np.round(P + n / 2.0 - (end - start) / np.pi)
    return np.where(np.all(np.isfinite(z), axis=1), Z, -1).astype(int)


def _wrap(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2.0 * np.pi) - np.pi


def _s_mag(z: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        return np.abs(1.0 / (1.0 + z))


def _t_mag(z: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        return np.abs(z / (1.0 + z))


def _peaks(L: BatchLoopGain, rows: np.ndarray, w: np.ndarray, vals: np.ndarray, fn) -> tuple:
    """Grid maximum per row, polished by golden-section search in log w between its neighbours."""
    v = np.where(np.isfinite(vals), vals, -np.inf)
    k = np.argmax(v, axis=1)
    best = v[np.arange(rows.size), k]
    wbest = w[k]
    a = np.log(w[np.maximum(k - 1, 0)])
    b = np.log(w[np.minimum(k + 1, w.size - 1)])
    c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    fc, fd = fn(L.at(rows, np.exp(c))), fn(L.at(rows, np.exp(d)))
    for _ in range(48):
        left = fc > fd  # the maximum lies in [a, d]
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        c_new, d_new = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        # one new evaluation per row: reuse the kept interior point
        x_new = np.where(left, c_new, d_new)
        f_new = fn(L.at(rows, np.exp(x_new)))
        fd, fc = np.where(left, fc, f_new), np.where(left, f_new, fd)
        c, d = np.where(left, c_new, d), np.where(left, c, d_new)
    x = (a + b) / 2.0
    fx = fn(L.at(rows, np.exp(x)))
    better = np.isfinite(fx) & (fx > best)
    best = np.where(better, fx, best)
    wbest = np.where(better, np.exp(x), wbest)
    best = np.where(np.isfinite(best), best, np.nan)
    return best, wbest


def _bisect(L: BatchLoopGain, r: np.ndarray, a: np.ndarray, b: np.ndarray, g, ga: np.ndarray) -> np.ndarray:
    """Roots of ``g(L)`` per crossing (row r[k] between log-frequencies a[k] < b[k], g changes sign)."""
    for _ in range(55):
        m = (a + b) / 2.0
        gm = g(L.at(r, np.exp(m)))
        same = np.sign(gm) == np.sign(ga)
        a, ga = np.where(same, m, a), np.where(same, gm, ga)
        b = np.where(same, b, m)
    return np.exp((a + b) / 2.0)


def _reduce(rows_n: int, r: np.ndarray, key: np.ndarray, value: np.ndarray, wk: np.ndarray, empty: float):
    """Per row, the value of the crossing with the smallest key (``empty`` where a row has none)."""
    val, wo = np.full(rows_n, empty), np.full(rows_n, np.nan)
    if r.size:
        order = np.lexsort((key, r))
        first = np.unique(r[order], return_index=True)[1]
        pick = order[first]
        val[r[pick]], wo[r[pick]] = value[pick], wk[pick]
    return val, wo


def _phase_margins(L: BatchLoopGain, rows: np.ndarray, w: np.ndarray, z: np.ndarray):
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.log(np.abs(z))
    ok = np.isfinite(m[:, :-1]) & np.isfinite(m[:, 1:])
    ri, ii = np.nonzero(ok & (np.sign(m[:, :-1]) != np.sign(m[:, 1:])))
    if ri.size == 0:
        return np.full(rows.size, np.inf), np.full(rows.size, np.nan)
    lw = np.log(w)

    def g(x: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.log(np.abs(x))

    wc = _bisect(L, rows[ri], lw[ii], lw[ii + 1], g, m[ri, ii])
    Lc = L.at(rows[ri], wc)
    pm = np.remainder(np.degrees(np.angle(Lc)), 360.0) - 180.0
    return _reduce(rows.size, ri, np.abs(pm), pm, wc, np.inf)


def _gain_margins(L: BatchLoopGain, rows: np.ndarray, w: np.ndarray, z: np.ndarray):
    with np.errstate(invalid="ignore"):
        phi = np.angle(-z)
    ok = np.isfinite(z[:, :-1]) & np.isfinite(z[:, 1:])
    p0, p1 = phi[:, :-1], phi[:, 1:]
    ri, ii = np.nonzero(ok & (np.sign(p0) != np.sign(p1)) & (np.abs(p1 - p0) < np.pi))
    if ri.size == 0:
        return np.full(rows.size, np.inf), np.full(rows.size, np.nan)
    lw = np.log(w)
    wc = _bisect(L, rows[ri], lw[ii], lw[ii + 1], lambda x: np.angle(-x), p0[ri, ii])
    Lc = L.at(rows[ri], wc)
    real = (Lc.real < 0) & (np.abs(Lc.imag) <= 1e-6 * np.abs(Lc)) & (np.abs(Lc) > 0)
    ri, wc, Lc = ri[real], wc[real], Lc[real]
    gmv = 1.0 / np.abs(Lc)
    return _reduce(rows.size, ri, np.abs(np.log(gmv)), gmv, wc, np.inf)
