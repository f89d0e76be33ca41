"""The catch-all for a static nonlinearity the catalogue has no name for: a piecewise-linear map of the
input (Hammerstein, ``y = G f(u)``) or of the model's output (Wiener, ``y = g(G u)``), fitted jointly with
the linear part's gain (the map's slope carries it) on the fit blocks and scored on the held-out blocks.

Why piecewise-linear: with the knots fixed the map is a sum of hat functions, so ``G f(u) = sum_j c_j G
phi_j(u)`` is *linear* in the knot values: one engine simulation per hat function (open loop) and one least
squares give the best map of that resolution, with no search. Its held-out SSE reduction over the nominal
is the upper bound a named static effect is measured against ("friction explains 97 % of what any static
input map can"), and the map's shape is compared with the catalogue's static shapes (dead zone, saturation,
fold |x|, sign / friction-like jump at zero, quadratic; each fitted to the map over the range the record
covers) to say which it resembles and by how much (R^2 of the shape on the map).

Open-loop records only: in a loop the measured input is the controller's answer to the output, and a map
of it is no longer a model of the plant's input.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.optimize

from fopidlab.sim.engine import Loop, simulate_open_loop

#: knots of a map (at the signal's quantiles; the ends at its extremes)
KNOTS = 7

#: catalogue effects whose shape is a static map (a candidate of one of them is compared with the map)
STATIC_EFFECTS = (
    "gain",
    "offset",
    "dead_zone",
    "saturation",
    "quantization",
    "input_map",
    "output_map",
    "sensor_clip",
    "sensor_fold",
    "friction",
)


def hat_basis(x: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """(K, N): the piecewise-linear interpolation basis (hat functions) of the knots at the points ``x``
    (constant beyond the ends): ``f(x) = sum_j f(knot_j) phi_j(x)``."""
    eye = np.eye(knots.size)
    return np.stack([np.interp(x, knots, eye[j]) for j in range(knots.size)])


def place_knots(x: np.ndarray, k: int = KNOTS) -> np.ndarray:
    """``k`` knots at the quantiles of ``x`` (the ends its extremes), zero added where the signal changes
    sign (a jump or a kink at zero is where friction, a sign and a dead zone act); duplicates merged."""
    q = np.quantile(x, np.linspace(0.0, 1.0, k))
    if q[0] < 0.0 < q[-1]:
        q = np.concatenate([q, [0.0]])
    q = np.unique(q)
    keep = np.concatenate([[True], np.diff(q) > 1e-9 * max(1.0, float(np.ptp(q)))])
    return q[keep]


def _shapes(scale: float) -> dict[str, tuple[Callable[[np.ndarray, float], np.ndarray], np.ndarray]]:
    """One-parameter shape families ``h(x, p)`` (the map is fitted as ``a h(x, p) + b``) and the grid of p
    each is searched on first: each catalogue static shape, its parameter on the signal's scale."""
    pos = np.concatenate([[0.0], np.geomspace(0.01, 1.0, 40)]) * scale
    return {
        "linear (gain / offset)": (lambda x, p: x, np.zeros(1)),
        "dead zone": (lambda x, p: np.sign(x) * np.maximum(np.abs(x) - p, 0.0), pos),
        "saturation": (lambda x, p: np.clip(x, -p, p), pos[1:]),
        "fold |x - c|": (lambda x, p: np.abs(x - p), np.linspace(-1.0, 1.0, 41) * scale),
        "sign / friction-like jump at zero": (lambda x, p: x + p * np.sign(x), pos),
        "quadratic": (lambda x, p: x + p * x * x / scale, np.concatenate([-pos[:0:-1], pos])),
    }


def resemblance(xs: np.ndarray, fx: np.ndarray, scale: float) -> dict[str, float]:
    """R^2 of each catalogue shape (:func:`_shapes`, a scale and an offset free) fitted to the map values
    ``fx`` at the points ``xs``: its parameter on a grid, then Brent's bounded search between the best
    point's neighbours. 1 is the shape exactly."""
    ss = float(np.sum((fx - fx.mean()) ** 2))
    out: dict[str, float] = {}

    def sse(h: Callable[[np.ndarray, float], np.ndarray], p: float) -> float:
        X = np.column_stack([h(xs, float(p)), np.ones(xs.size)])
        theta, *_ = np.linalg.lstsq(X, fx, rcond=None)
        return float(np.sum((X @ theta - fx) ** 2))

    for name, (h, grid) in _shapes(scale).items():
        vals = [sse(h, p) for p in grid]
        i = int(np.argmin(vals))
        best = vals[i]
        if grid.size > 2:
            lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
            r = scipy.optimize.minimize_scalar(
                lambda p, h=h: sse(h, p), bounds=(lo, hi), method="bounded", options={"xatol": 1e-6 * scale}
            )
            best = min(best, float(r.fun))
        out[name] = 1.0 - best / ss if ss > 0 else 1.0
    return out


@dataclass
class StaticMap:
    """A fitted piecewise-linear map and how it compares with the nominal and the catalogue."""

    side: str  # "input" (Hammerstein) | "output" (Wiener)
    knots: np.ndarray
    values: np.ndarray
    offset: float
    sse_hold: float
    fit_hold: float
    rel_improvement: float  # held-out SSE reduction over the nominal
    resemblance: dict[str, float] = field(default_factory=dict)

    @property
    def shape(self) -> str:
        """The catalogue shape the map resembles most (a non-linear one when it fits within 1 % of R^2 of
        the linear one: a straight map resembles everything)."""
        lin = self.resemblance.get("linear (gain / offset)", 0.0)
        best = max(self.resemblance, key=lambda k: self.resemblance[k])
        return "linear (gain / offset)" if self.resemblance[best] - lin < 0.01 else best

    def to_dict(self) -> dict[str, Any]:
        return {
            "side": self.side,
            "knots": [float(x) for x in self.knots],
            "values": [float(x) for x in self.values],
            "offset": float(self.offset),
            "sse_heldout": float(self.sse_hold),
            "fit_heldout_pct": float(self.fit_hold),
            "sse_reduction": float(self.rel_improvement),
            "resembles": self.shape,
            "resemblance_r2": {k: float(v) for k, v in self.resemblance.items()},
        }


def _ls_map(
    cols: np.ndarray, y: np.ndarray, fit: np.ndarray, hold: np.ndarray
) -> tuple[np.ndarray, float, float, np.ndarray]:
    """Knot values and offset by least squares on the fit blocks: (values, offset, held-out SSE, yhat)."""
    X = np.column_stack([cols.T, np.ones(y.size)])
    ok = fit & np.all(np.isfinite(X), axis=1)
    theta, *_ = np.linalg.lstsq(X[ok], y[ok], rcond=None)
    yhat = X @ theta
    return theta[:-1], float(theta[-1]), float(np.sum((y - yhat)[hold] ** 2)), yhat


def _fit_pct(y: np.ndarray, yhat: np.ndarray) -> float:
    den = float(np.linalg.norm(y - np.mean(y)))
    return 100.0 * (1.0 - float(np.linalg.norm(y - yhat)) / den) if den > 0 else -math.inf


def fit_static_maps(
    nominal: Loop,
    u: np.ndarray,
    y: np.ndarray,
    y_nominal: np.ndarray,
    dt: float,
    hold: str,
    fit_mask: np.ndarray,
    hold_mask: np.ndarray,
    knots: int = KNOTS,
    segments: Sequence[slice] | None = None,
) -> list[StaticMap]:
    """The Hammerstein and the Wiener piecewise-linear maps of an open-loop record (module docstring); the
    Hammerstein one needs an input of at least three levels (on two every map is a gain and an offset)."""
    sse_nom = float(np.sum((y - y_nominal)[hold_mask] ** 2))
    out: list[StaticMap] = []
    sides: list[tuple[str, np.ndarray]] = []
    if np.unique(u).size >= 3:
        sides.append(("input", u))
    sides.append(("output", y_nominal))
    for side, x in sides:
        kn = place_knots(x, knots)
        phi = hat_basis(x, kn)
        if side == "input":
            cols = np.zeros_like(phi)
            for seg in segments or [slice(0, u.size)]:  # each record from rest
                sims = [simulate_open_loop([nominal], p, dt, hold).y[0] for p in phi[:, seg]]
                cols[:, seg] = np.stack(sims)
        else:
            cols = phi
        vals, off, sse, yhat = _ls_map(cols, y, fit_mask, hold_mask)
        xs = np.linspace(kn[0], kn[-1], 201)
        fx = np.interp(xs, kn, vals)
        scale = float(np.max(np.abs(kn))) or 1.0
        out.append(
            StaticMap(
                side=side,
                knots=kn,
                values=vals,
                offset=off,
                sse_hold=sse,
                fit_hold=_fit_pct(y[hold_mask], yhat[hold_mask]),
                rel_improvement=(sse_nom - sse) / sse_nom if sse_nom > 0 else 0.0,
                resemblance=resemblance(xs, fx, scale),
            )
        )
    return out


def explained_fraction(
    maps: Sequence[StaticMap], sse_nominal: float, candidates: Sequence[tuple[str, float]]
) -> dict[str, Any] | None:
    """How much of the best static map's held-out gain the best named static effect reaches: ``(SSE_nom -
    SSE_named) / (SSE_nom - SSE_map)`` (``candidates``: (effect name, held-out SSE) of the catalogue's
    single static-effect candidates). None when no map improves on the nominal."""
    if not maps:
        return None
    best = min(maps, key=lambda m: m.sse_hold)
    gain = sse_nominal - best.sse_hold
    if gain <= 0 or not candidates:
        return None
    name, sse = min(candidates, key=lambda c: c[1])
    return {
        "map_side": best.side,
        "map_resembles": best.shape,
        "named_effect": name,
        "fraction": float((sse_nominal - sse) / gain),
    }


def static_map_report(
    nominal: Loop,
    u: np.ndarray,
    y: np.ndarray,
    y_nominal: np.ndarray,
    dt: float,
    hold: str,
    fit_mask: np.ndarray,
    hold_mask: np.ndarray,
    candidates: Sequence[tuple[str, float]],
    segments: Sequence[slice] | None = None,
) -> dict[str, Any]:
    """What a diagnosis reports of the static maps (:func:`fit_static_maps`, :func:`explained_fraction`):
    plain data. ``candidates``: the single static-effect candidates on the model as given, (name, held-out
    SSE)."""
    maps = fit_static_maps(nominal, u, y, y_nominal, dt, hold, fit_mask, hold_mask, segments=segments)
    sse_nom = float(np.sum((y - y_nominal)[hold_mask] ** 2))
    named = [(n, s) for n, s in candidates if n in STATIC_EFFECTS and math.isfinite(s)]
    return {
        "maps": [m.to_dict() for m in maps],
        "explained": explained_fraction(maps, sse_nom, named),
    }
