"""The noise model every fit of the diagnosis carries (Box-Jenkins style): ``y = G u + H e``, ``H = C / A``.

Why: a simulation-error fit judged by white-noise statistics treats the colour of a real disturbance as lost
information (an "effective sample" of 25 of 144 held-out samples) and rejects a right re-fit because its
residual is not white. A prediction-error method (Ljung, *System Identification*, 2nd ed., ch. 7 and 16;
Box & Jenkins, ch. 11) instead gives the output error ``v = y - G u`` a low-order ARMA model and judges the
dynamics by its one-step prediction errors ``w = (A / C) v``, white when the noise model is right.

Here the deterministic part stays an output-error fit (consistent under coloured noise); for each fit the
noise model is chosen by BIC among AR(0..3) and ARMA(1..2, 1), fitted to the output error on the *fit*
blocks only (each contiguous block its own segment: no held-out sample enters it), and the held-out samples'
prewhitened errors are the likelihood a candidate is scored by (:meth:`NoiseModel.whiten` runs over the
whole record, so a held-out sample is predicted from its own past, fit and held-out alike, as a one-step
predictor is). MATLAB ``resid``'s input test then reads the prewhitened error: with ``w`` white and
independent of ``u`` its cross-correlation with ``u`` has variance ``1/N`` whatever the input's colour.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.signal

#: (AR order, MA order) of the noise models tried; the lowest BIC wins
ORDERS = ((0, 0), (1, 0), (2, 0), (3, 0), (1, 1), (2, 1))

#: largest root magnitude a noise model's polynomials may have (stationary AR, invertible MA)
MAX_ROOT = 0.995


@dataclass(frozen=True)
class NoiseModel:
    """ARMA(p, q) noise ``v = C(q) / A(q) w`` with ``w`` white of variance ``sigma2`` (on the fit blocks)."""

    a: tuple[float, ...] = (1.0,)
    c: tuple[float, ...] = (1.0,)
    sigma2: float = math.nan
    bic: float = math.nan

    @property
    def order(self) -> tuple[int, int]:
        return len(self.a) - 1, len(self.c) - 1

    @property
    def white(self) -> bool:
        return self.order == (0, 0)

    def whiten(self, v: np.ndarray) -> np.ndarray:
        """One-step prediction errors ``(A / C) v`` (the record starts at rest)."""
        if self.white:
            return np.asarray(v, dtype=float)
        return scipy.signal.lfilter(np.asarray(self.a), np.asarray(self.c), v, axis=-1)

    def describe(self) -> str:
        p, q = self.order
        if (p, q) == (0, 0):
            return "white"
        poles = np.roots(self.a) if p else np.array([])
        slow = max((abs(r) for r in poles), default=0.0)
        kind = f"AR({p})" if q == 0 else f"ARMA({p},{q})"
        return f"{kind} (largest pole {slow:.3g}, one-step error variance {self.sigma2:.3g})"

    def to_dict(self) -> dict[str, Any]:
        p, q = self.order
        return {
            "ar_order": p,
            "ma_order": q,
            "a": [float(x) for x in self.a],
            "c": [float(x) for x in self.c],
            "sigma2": float(self.sigma2) if math.isfinite(self.sigma2) else None,
            "bic": float(self.bic) if math.isfinite(self.bic) else None,
            "description": self.describe(),
        }


def segments(mask: np.ndarray) -> list[slice]:
    """The contiguous runs of ``mask``, as slices."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _contract(poly: np.ndarray) -> np.ndarray:
    """A monic polynomial with its roots pulled inside ``MAX_ROOT`` (reflected when outside the circle)."""
    if poly.size <= 1:
        return poly
    if poly.size == 2 and poly[0] != 0.0 and math.isfinite(poly[1] / poly[0]):
        if abs(-poly[1] / poly[0]) <= MAX_ROOT:  # (np.roots' one root, its companion matrix's only entry)
            return poly
    r = np.roots(poly)
    if np.all(np.abs(r) <= MAX_ROOT):
        return poly
    r = np.where(np.abs(r) > 1.0, 1.0 / np.conj(r), r)
    r = np.where(np.abs(r) > MAX_ROOT, MAX_ROOT * r / np.abs(r), r)
    return np.real(np.poly(r))


class _Pieces:
    """The fit blocks of a record (each a segment from rest), for regressions and filters over all of them at
    once: the blocks as the rows of one zero-padded matrix. Why: the noise model is fitted for every
    candidate a diagnosis scores (~2,600 fits over the test suite), and per-block numpy calls (~20 blocks,
    each an ``lfilter`` and a ``column_stack`` per order and iteration) were most of a fit. The rows, the
    regressions and the filtered samples are those of the per-block loops, in the same order, so every
    result is bit-identical to them (tests/test_diagnosis_noise.py holds the loops verbatim): ``lfilter``
    filters each row of a matrix as it filters that row alone, but for a moving-average filter longer than a
    block (numpy's convolution then orders its sums otherwise), where the blocks are filtered one by one."""

    def __init__(self, pieces: list[np.ndarray]) -> None:
        self.pieces = pieces
        self.lens = np.array([x.size for x in pieces], dtype=np.int64)
        self.padded = np.zeros((len(pieces), int(self.lens.max()) if pieces else 0))
        for i, x in enumerate(pieces):
            self.padded[i, : x.size] = x
        self._rows: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        #: AR(p) fits by order (:func:`_ar_ls`): every ARMA order starts from the same AR(10)
        self.ar: dict[int, np.ndarray] = {}

    def rows(self, lag: int, min_size: int) -> tuple[np.ndarray, np.ndarray]:
        """(block, sample) of every regression row of the blocks longer than ``min_size``: samples ``lag``
        on, block by block."""
        key = (lag, min_size)
        if key not in self._rows:
            keep = [i for i in range(len(self.pieces)) if self.lens[i] > min_size]
            bi = [np.full(int(self.lens[i]) - lag, i, dtype=np.int64) for i in keep]
            si = [np.arange(lag, int(self.lens[i]), dtype=np.int64) for i in keep]
            empty = np.zeros(0, dtype=np.int64)
            self._rows[key] = (np.concatenate(bi) if bi else empty, np.concatenate(si) if si else empty)
        return self._rows[key]

    def filtered(self, b: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``lfilter(b, a, block)`` of every block from rest, as the rows of the padded matrix."""
        if a.size == 1 and b.size >= int(self.lens.min()):  # (see the class docstring)
            out = np.zeros_like(self.padded)
            for i, x in enumerate(self.pieces):
                out[i, : x.size] = scipy.signal.lfilter(b, a, x)
            return out
        return scipy.signal.lfilter(b, a, self.padded, axis=-1)


def _ar_ls(blocks: _Pieces, p: int) -> np.ndarray:
    """AR(p) by least squares on rows whose lags lie in the same piece: [1, a1..ap] (once per order and
    blocks: read-only, shared by the ARMA orders that start from it)."""
    if p not in blocks.ar:
        bi, si = blocks.rows(p, p + 1)
        if not bi.size:
            a = np.ones(1)
        else:
            X = np.column_stack([-blocks.padded[bi, si - k] for k in range(1, p + 1)])
            theta, *_ = np.linalg.lstsq(X, blocks.padded[bi, si], rcond=None)
            a = _contract(np.concatenate([[1.0], theta]))
        a.setflags(write=False)
        blocks.ar[p] = a
    return blocks.ar[p]


def _css(blocks: _Pieces, a: np.ndarray, c: np.ndarray, burn: int) -> np.ndarray:
    """The prewhitened errors of every piece (its first ``burn`` samples left out)."""
    bi, si = blocks.rows(burn, burn)
    if a.size == 1 and c.size == 1 and a[0] == 1.0 and c[0] == 1.0:  # white: lfilter's output is its input
        return blocks.padded[bi, si]
    return blocks.filtered(a, c)[bi, si]


def fit_noise_model(
    v: np.ndarray, mask: np.ndarray, orders: tuple[tuple[int, int], ...] = ORDERS
) -> NoiseModel:
    """The noise model of the output error ``v`` on the samples of ``mask`` (each run of it a segment), the
    order by BIC (on the conditional sum of squares, the first 3 samples of each segment left out for all
    orders so the BICs compare the same samples). AR orders by least squares; ARMA by the conditional sum of
    squares by the iterated Hannan-Rissanen regression."""
    v = np.asarray(v, dtype=float)
    pieces = [v[s] for s in segments(mask)]
    burn = max(max(p, q) for p, q in orders)
    n = sum(max(0, x.size - burn) for x in pieces)
    if n < 10 * (burn + 2) or not np.all(np.isfinite(v)):
        s2 = float(np.mean(v[mask] ** 2)) if np.all(np.isfinite(v)) and mask.any() else math.nan
        return NoiseModel(sigma2=s2)
    blocks = _Pieces(pieces)
    best = None
    for p, q in orders:
        c = np.ones(1)
        if q:
            a, c = _arma(blocks, p, q)
        else:
            a = _ar_ls(blocks, p) if p else np.ones(1)
        w = _css(blocks, a, c, burn)
        s2 = float(np.mean(w * w))
        if not (math.isfinite(s2) and s2 > 0):
            continue
        bic = n * math.log(s2) + (p + q) * math.log(n)
        if best is None or bic < best.bic:
            best = NoiseModel(tuple(float(x) for x in a), tuple(float(x) for x in c), s2, bic)
    return best if best is not None else NoiseModel(sigma2=float(np.mean(v[mask] ** 2)))


def _arma(blocks: _Pieces, p: int, q: int) -> tuple[np.ndarray, np.ndarray]:
    """ARMA(p, q) by the iterated Hannan-Rissanen regression: a long AR's one-step errors stand for the
    innovations, the ARMA regression on them is solved by least squares, and twice more with the innovations
    of the ARMA just found (Hannan & Kavalieris' refinement, which approaches the conditional least-squares
    fit without a nonlinear search; roots kept inside the circle)."""
    a = _ar_ls(blocks, 10)
    c = np.ones(1)
    m = max(p, q) + 10
    bi, si = blocks.rows(m, m + 1)
    if not bi.size:
        return a, c
    X_ar = [-blocks.padded[bi, si - k] for k in range(1, p + 1)]
    target = blocks.padded[bi, si]
    for _ in range(3):
        eps = blocks.filtered(a, c)
        X = np.column_stack(X_ar + [eps[bi, si - k] for k in range(1, q + 1)])
        theta, *_ = np.linalg.lstsq(X, target, rcond=None)
        a = _contract(np.concatenate([[1.0], theta[:p]]))
        c = _contract(np.concatenate([[1.0], theta[p:]]))
    return a, c


@dataclass(frozen=True)
class Whitened:
    """A fit's output error, its noise model, and its prewhitened held-out sum of squares."""

    noise: NoiseModel
    w: np.ndarray
    sse_white: float


def prewhiten(v: np.ndarray, fit_mask: np.ndarray, hold_mask: np.ndarray) -> Whitened:
    """Noise model on the fit blocks, one-step errors over the record, their SSE on the held-out blocks."""
    if not np.all(np.isfinite(v)):
        return Whitened(NoiseModel(), np.full(v.shape, np.nan), math.inf)
    nm = fit_noise_model(v, fit_mask)
    w = nm.whiten(v)
    return Whitened(nm, w, float(np.sum(w[hold_mask] ** 2)))
