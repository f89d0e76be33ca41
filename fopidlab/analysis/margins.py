"""Linear stability margins of a loop gain ``L(jw)``: every crossing, not only the first.

The loop gain is any vectorised ``w -> L(jw)``: with the exact delay ``e^{-jwL}`` and the exact ``s^alpha``
(:func:`fopidlab.analysis.describing.loop_gain_for`), with the Oustaloup realization, or a sampled loop
``C(z) G_zoh(z)`` at ``z = e^{jwT}`` (:func:`sampled_loop_gain`, only for ``w < pi/T``). Nothing is
approximated by a Pade or fitted: the margins are found on a dense logarithmic grid and refined by root
finding on the exact response.

* gain crossings ``|L(jw)| = 1`` (:func:`fopidlab.analysis.stability.gain_crossovers`: sign changes of
  ``log|L|`` on the grid, Brent's method): each with its phase margin ``PM = mod(arg L, 360) - 180`` deg
  (python-control's ``stability_margins`` convention) and its delay margin ``mod(PM, 360) pi/180 / w``, the
  extra dead time that moves that crossing onto -1;
* phase crossings ``arg L = -180`` deg (``L`` real and negative): roots of ``arg(-L(jw))`` with a sign change
  that is not the wrap at +-pi, refined by Brent's method; each with its gain margin ``1 / |L|``;
* headline values as python-control states them: the gain margin closest to 1 (in log), the phase margin of
  smallest magnitude, the smallest delay margin; ``Ms = max |1/(1 + L)|``, ``Mt = max |L/(1 + L)|`` (grid
  maximum polished by a bounded scalar search), and the closed-loop bandwidth, the lowest frequency where
  ``|T(jw)|`` falls below ``|T(j w_low)| / sqrt(2)`` (-3 dB from its low-frequency value).

The margins describe the closed loop only if it is stable (Nyquist); they are reported for the band searched,
:attr:`Margins.w_range`, which is part of the result.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import scipy.optimize

from fopidlab.analysis.stability import MAX_CROSSINGS, gain_crossovers, refine_roots, sampled_plant
from fopidlab.models.controllers import Controller
from fopidlab.models.plants import Plant

if TYPE_CHECKING:
    from fopidlab.models.discrete import DiscreteFOPID

__all__ = [
    "GainCrossing",
    "PhaseCrossing",
    "Margins",
    "loop_margins",
    "margin_grid_size",
    "sampled_loop_gain",
]

LoopGain = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class GainCrossing:
    """``|L(jw)| = 1``: phase margin (deg) and delay margin (s) of this crossing."""

    w: float
    phase_margin_deg: float
    delay_margin_s: float
    falling: bool  # |L| falls through 1 with increasing w
    L: complex

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": "gain crossover (|L| = 1)",
            "frequency_rad_s": self.w,
            "phase_margin_deg": self.phase_margin_deg,
            "delay_margin_s": self.delay_margin_s,
            "falling": self.falling,
            "re": self.L.real,
            "im": self.L.imag,
        }


@dataclass(frozen=True)
class PhaseCrossing:
    """``arg L(jw) = -180`` deg: the gain margin ``1/|L|`` of this crossing."""

    w: float
    gain_margin: float
    L: complex

    @property
    def gain_margin_db(self) -> float:
        return 20.0 * math.log10(self.gain_margin) if self.gain_margin > 0 else -math.inf

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": "phase crossover (arg L = -180 deg)",
            "frequency_rad_s": self.w,
            "gain_margin": self.gain_margin,
            "gain_margin_db": self.gain_margin_db,
            "re": self.L.real,
            "im": self.L.imag,
        }


@dataclass
class Margins:
    """Every crossing of one loop gain in ``w_range`` and the headline margins (NaN: none in the band)."""

    variant: str
    w_range: tuple[float, float]
    gain_crossings: list[GainCrossing] = field(default_factory=list)
    phase_crossings: list[PhaseCrossing] = field(default_factory=list)
    Ms: float = math.nan
    w_Ms: float = math.nan
    Mt: float = math.nan
    w_Mt: float = math.nan
    bandwidth: float = math.nan

    @property
    def gain_margin(self) -> PhaseCrossing | None:
        """The phase crossing whose gain margin is closest to 1 in log (python-control's choice)."""
        c = [p for p in self.phase_crossings if p.gain_margin > 0 and math.isfinite(p.gain_margin)]
        return min(c, key=lambda p: abs(math.log(p.gain_margin))) if c else None

    @property
    def phase_margin(self) -> GainCrossing | None:
        """The gain crossing of smallest |phase margin| (python-control's choice)."""
        return min(self.gain_crossings, key=lambda g: abs(g.phase_margin_deg), default=None)

    @property
    def delay_margin(self) -> GainCrossing | None:
        """The gain crossing with the smallest delay margin."""
        return min(self.gain_crossings, key=lambda g: g.delay_margin_s, default=None)

    def summary(self) -> dict[str, Any]:
        gm, pm, dm = self.gain_margin, self.phase_margin, self.delay_margin
        nan = math.nan
        return {
            "variant": self.variant,
            "w_min_rad_s": self.w_range[0],
            "w_max_rad_s": self.w_range[1],
            "gain_margin": gm.gain_margin if gm else nan,
            "gain_margin_db": gm.gain_margin_db if gm else nan,
            "phase_crossover_rad_s": gm.w if gm else nan,
            "phase_margin_deg": pm.phase_margin_deg if pm else nan,
            "gain_crossover_rad_s": pm.w if pm else nan,
            "delay_margin_s": dm.delay_margin_s if dm else nan,
            "delay_margin_crossover_rad_s": dm.w if dm else nan,
            "Ms": self.Ms,
            "w_Ms_rad_s": self.w_Ms,
            "Mt": self.Mt,
            "w_Mt_rad_s": self.w_Mt,
            "bandwidth_rad_s": self.bandwidth,
            "n_gain_crossings": len(self.gain_crossings),
            "n_phase_crossings": len(self.phase_crossings),
        }

    def rows(self) -> list[dict[str, Any]]:
        """One row per crossing, sorted by frequency (the margins table)."""
        rows = [c.as_dict() for c in self.gain_crossings] + [c.as_dict() for c in self.phase_crossings]
        return [{"variant": self.variant, **r} for r in sorted(rows, key=lambda r: r["frequency_rad_s"])]


def margin_grid_size(w_range: tuple[float, float], delay: float, per_decade: int = 400) -> int:
    """Grid points for ``w_range``: ``per_decade`` per decade, and dense enough that a dead time ``delay``
    turns the phase by less than 0.5 rad between neighbours (so no phase crossing is stepped over)."""
    lo, hi = w_range
    span = math.log(hi / lo)
    with np.errstate(over="ignore"):
        n = per_decade * span / math.log(10.0) + span * float(np.float64(hi) * delay) / 0.5
    return int(min(max(2000, math.ceil(min(n, MAX_GRID))), MAX_GRID))


#: the densest margin grid
MAX_GRID = 400_000


def resolved_band_top(lo: float, delay: float, per_decade: int = 400) -> float:
    """The highest frequency up to which a :data:`MAX_GRID` grid from ``lo`` still resolves the dead time
    ``delay`` (0.5 rad of its phase between neighbours, :func:`margin_grid_size`): beyond it phase
    crossings would be stepped over or aliased. Infinite without a delay."""
    if delay <= 0:
        return math.inf
    hi = 10.0 * lo
    while margin_grid_size((lo, hi * 2.0), delay, per_decade) < MAX_GRID and hi < 1e12:
        hi *= 2.0
    return hi


def _phase_crossings(L: LoopGain, w: np.ndarray, z: np.ndarray) -> list[PhaseCrossing]:
    with np.errstate(invalid="ignore"):
        phi = np.angle(-z)
    ok = np.isfinite(z)
    p0, p1 = phi[:-1], phi[1:]
    idx = np.nonzero(ok[:-1] & ok[1:] & (np.sign(p0) != np.sign(p1)) & (np.abs(p1 - p0) < np.pi))[0]
    idx = idx[phi[idx + 1] != 0.0][:MAX_CROSSINGS]  # a root on a grid point: the next interval's left end

    def f(x: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return np.angle(-np.asarray(L(x), dtype=complex))

    roots = refine_roots(f, w[idx], w[idx + 1])  # phi[i] == 0: the left end itself
    L0s = np.asarray(L(roots), dtype=complex) if roots.size else np.zeros(0, complex)
    out = []
    for w0, L0 in zip(roots, L0s, strict=True):
        L0 = complex(L0)
        if L0.real < 0 and abs(L0.imag) <= 1e-6 * abs(L0):
            out.append(PhaseCrossing(float(w0), 1.0 / abs(L0) if L0 != 0 else math.inf, L0))
    return out


def _peak(f: Callable[[np.ndarray], np.ndarray], w: np.ndarray, vals: np.ndarray) -> tuple[float, float]:
    """Maximum of ``f`` near the largest grid value, polished in log w between the neighbours."""
    finite = np.isfinite(vals)
    if not np.any(finite):
        return math.nan, math.nan
    k = int(np.nanargmax(np.where(finite, vals, -np.inf)))
    a, b = math.log(w[max(k - 1, 0)]), math.log(w[min(k + 1, w.size - 1)])
    if b <= a:
        return float(vals[k]), float(w[k])
    res = scipy.optimize.minimize_scalar(
        lambda x: -float(f(np.array([math.exp(x)]))[0]), bounds=(a, b), method="bounded",
        options={"xatol": 1e-12},
    )  # fmt: skip
    if -res.fun >= vals[k]:
        return float(-res.fun), float(math.exp(res.x))
    return float(vals[k]), float(w[k])


def loop_margins(
    L: LoopGain, w_range: tuple[float, float], *, variant: str = "", delay: float = 0.0, n: int | None = None
) -> Margins:
    """Every gain and phase crossing of ``L`` in ``w_range``, Ms, Mt and the bandwidth (module docstring).

    ``delay`` (s, the loop's dead time) sets the grid density (:func:`margin_grid_size`) unless ``n`` is
    given."""
    lo, hi = float(w_range[0]), float(w_range[1])
    if not 0 < lo < hi:
        raise ValueError(f"w_range must satisfy 0 < low < high, got {w_range!r}")
    n = margin_grid_size((lo, hi), delay) if n is None else int(n)
    w = np.geomspace(lo, hi, n)
    z = np.asarray(L(w), dtype=complex)
    m = Margins(variant, (lo, hi))
    for wc, falling in gain_crossovers(L, lo, hi, n):
        Lc = complex(L(np.array([wc]))[0])
        pm = float(np.remainder(np.degrees(np.angle(Lc)), 360.0) - 180.0)
        dm = math.radians(float(np.remainder(pm, 360.0))) / wc
        m.gain_crossings.append(GainCrossing(float(wc), pm, dm, falling, Lc))
    m.phase_crossings = _phase_crossings(L, w, z)

    def S(x: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.abs(1.0 / (1.0 + np.asarray(L(x), dtype=complex)))

    def T(x: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            Lx = np.asarray(L(x), dtype=complex)
            return np.abs(Lx / (1.0 + Lx))

    m.Ms, m.w_Ms = _peak(S, w, S(w))
    Tw = T(w)
    m.Mt, m.w_Mt = _peak(T, w, Tw)
    if np.isfinite(Tw[0]) and Tw[0] > 0:
        level = Tw[0] / math.sqrt(2.0)
        below = np.nonzero(Tw < level)[0]
        if below.size and below[0] > 0:
            k = int(below[0])
            m.bandwidth = float(
                scipy.optimize.brentq(
                    lambda x: float(T(np.array([x]))[0]) - level, w[k - 1], w[k], xtol=1e-14
                )
            )
    return m


def sampled_loop_gain(plant: Plant, ctrl: Controller) -> LoopGain | None:
    """``w -> C(z) G(z)``, ``z = e^{jwT}``, for a sampled controller (``ctrl.sampled``): its
    ``frequency_response`` (the z-domain ``C(e^{jwT})``) and the plant as it sees it
    (:func:`fopidlab.analysis.stability.sampled_plant`); None when the dead time is not a multiple of T."""
    T = float(cast("DiscreteFOPID", ctrl).T)  # a sampled controller
    gz = sampled_plant(plant, T)
    if gz is None:
        return None
    gn, gd = gz

    def L(w: Any) -> np.ndarray:
        arr = np.asarray(w, dtype=float)
        z = np.exp(1j * arr * T)
        with np.errstate(divide="ignore", invalid="ignore"):
            return ctrl.frequency_response(arr) * np.polyval(gn, z) / np.polyval(gd, z)

    return L
