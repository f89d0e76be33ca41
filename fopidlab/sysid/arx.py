"""System identification of ARX models: PRBS excitation, least squares and RLS with forgetting.

Sousa & Barreto (S&B) section II: the ARX model (eq. 2, here with orders na, nb and an input delay d)

    y[k] = b_0 u[k-d] + ... + b_{nb-1} u[k-d-nb+1] - a_1 y[k-1] - ... - a_na y[k-na]

is written y[k] = theta^T x[k] with the regressors x[k] = [u[k-d] ... u[k-d-nb+1] -y[k-1] ... -y[k-na]]
(eq. 4) and theta = [b_0 ... b_{nb-1} a_1 ... a_na] (eq. 5). Recursive least squares with forgetting
factor phi minimizes sum phi^(n-k) eps^2[k] (eq. 6) by

    K[k] = P[k] x[k] / (phi + x[k]^T P[k] x[k])            (eq. 8)
    theta[k+1] = theta[k] + K[k] eps[k]                     (eq. 7, eps = y[k] - theta^T x[k])
    P[k+1] = (P[k] - K[k] x[k]^T P[k]) / phi                (eq. 9)

S&B identified the incubator (na = 2, nb = 3, d = 0, phi = 0.96, Ts = 1000 s) and report eq. 30 with
RMSE 0.0675. Their data are not published, so the tests recover a known ARX from generated PRBS data.

Quality measures (as MATLAB's ``compare`` and ``resid``): the NRMSE fit
100 (1 - ||y - y_hat|| / ||y - mean(y)||) % and the RMSE, both for the one-step-ahead prediction and for the
free-run simulation from the measured input; residual whiteness (autocorrelation at lags 1..L) and
independence from the input (cross-correlation at lags 0..L) against the 99 % band 2.58 / sqrt(N), computed
by :mod:`fopidlab.sysid.residuals` (the same statistics the diagnosis uses).

ZOH conversions between the ARX (discrete) and the continuous model (S&B eq. 30 <-> eq. 31):
:func:`~fopidlab.models.discretization.continuous_to_discrete_zoh` and
:func:`~fopidlab.models.discretization.discrete_to_continuous_zoh`, re-exported here.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fopidlab.errors import ConfigError
from fopidlab.io import atomic_open, atomic_write, write_json
from fopidlab.models.discretization import continuous_to_discrete_zoh, discrete_to_continuous_zoh
from fopidlab.models.plants import ArxPlant
from fopidlab.sysid.adequacy import check_exciting, check_magnitude, check_sample_count, check_varies
from fopidlab.sysid.residuals import nrmse_fit, residual_checks

__all__ = [
    "ArxModel",
    "prbs",
    "arx_regressors",
    "least_squares_arx",
    "rls_arx",
    "fit_metrics",
    "residual_checks",
    "continuous_to_discrete_zoh",
    "discrete_to_continuous_zoh",
    "read_io_csv",
    "ArxFit",
    "fit_arx",
    "identify",
]

#: Feedback taps (1-based register positions) of maximal-length Fibonacci LFSRs (Xilinx XAPP052, Table 3).
LFSR_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1), 3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4), 9: (9, 5),
    10: (10, 7), 11: (11, 9), 12: (12, 6, 4, 1), 13: (13, 4, 3, 1), 14: (14, 5, 3, 1), 15: (15, 14),
    16: (16, 15, 13, 4),
}  # fmt: skip


def prbs(
    n: int,
    rng: np.random.Generator,
    *,
    order: int = 7,
    hold: int = 1,
    levels: tuple[float, float] = (0.0, 1.0),
) -> np.ndarray:
    """A pseudo-random binary sequence of ``n`` samples (S&B sec. VI, after Aguirre): a maximal-length LFSR of
    ``order`` bits (period 2^order - 1 bits), each bit held ``hold`` samples, mapped to ``levels``.

    The register starts from a random nonzero state drawn from ``rng``."""
    if order not in LFSR_TAPS:
        raise ValueError(f"order must be one of {sorted(LFSR_TAPS)}, got {order!r}")
    if hold < 1 or n < 0:
        raise ValueError("hold must be >= 1 and n >= 0")
    state = [0] * order
    while not any(state):
        state = list(rng.integers(0, 2, order))
    taps = LFSR_TAPS[order]
    bits = np.empty(-(-n // hold), dtype=np.int8)
    for i in range(bits.size):
        bits[i] = state[-1]
        fb = 0
        for t in taps:
            fb ^= state[t - 1]
        state = [fb, *state[:-1]]
    lo, hi = levels
    return np.where(np.repeat(bits, hold)[:n] == 1, hi, lo).astype(float)


def _check_orders(na: int, nb: int, delay: int) -> None:
    for name, v, lo in (("--na", na, 0), ("--nb", nb, 1), ("--delay", delay, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ConfigError(f"{name}: must be an integer >= {lo}, got {v!r}")


def arx_regressors(u: np.ndarray, y: np.ndarray, na: int, nb: int, delay: int = 0) -> tuple[np.ndarray, int]:
    """(X, k0): rows x[k]^T of eq. 4 for k = k0 .. N-1, k0 = max(na, delay + nb - 1) (no unknown past)."""
    _check_orders(na, nb, delay)
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    k0 = max(na, delay + nb - 1)
    k = np.arange(k0, y.size)
    cols = [u[k - delay - i] for i in range(nb)] + [-y[k - i] for i in range(1, na + 1)]
    return np.column_stack(cols) if cols else np.zeros((k.size, 0)), k0


@dataclass
class ArxModel:
    """A(z^-1) y = z^-d B(z^-1) u: a = [1, a_1 .. a_na], b = [b_0 .. b_{nb-1}], sampled at ``ts``."""

    a: np.ndarray
    b: np.ndarray
    ts: float
    delay: int = 0

    @classmethod
    def from_theta(cls, theta: np.ndarray, na: int, nb: int, ts: float, delay: int = 0) -> ArxModel:
        theta = np.asarray(theta, dtype=float)
        return cls(np.concatenate([[1.0], theta[nb : nb + na]]), theta[:nb].copy(), float(ts), int(delay))

    @property
    def theta(self) -> np.ndarray:
        return np.concatenate([self.b, self.a[1:]])

    def predict(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One-step-ahead prediction from measured past outputs (the first samples are copied from y)."""
        X, k0 = arx_regressors(u, y, self.a.size - 1, self.b.size, self.delay)
        out = np.array(y, dtype=float)
        out[k0:] = X @ self.theta
        return out

    def simulate(self, u: np.ndarray, y_init: np.ndarray) -> np.ndarray:
        """Free-run simulation from the input alone (the first max(na, d + nb - 1) outputs: ``y_init``'s)."""
        u = np.asarray(u, dtype=float)
        na, nb = self.a.size - 1, self.b.size
        k0 = max(na, self.delay + nb - 1)
        y = np.zeros(u.size)
        y[:k0] = np.asarray(y_init, dtype=float)[:k0]
        for k in range(k0, u.size):
            y[k] = sum(self.b[i] * u[k - self.delay - i] for i in range(nb)) - sum(
                self.a[i] * y[k - i] for i in range(1, na + 1)
            )
        return y

    def plant_dict(self) -> dict[str, Any]:
        """The config's ``plant`` section for this model (``type: arx``)."""
        return {
            "type": "arx",
            "a": [float(x) for x in self.a],
            "b": [float(x) for x in self.b],
            "ts": self.ts,
            "delay_samples": self.delay,
        }

    def to_plant(self) -> ArxPlant:
        return ArxPlant(a=list(self.plant_dict()["a"]), b=list(self.plant_dict()["b"]), ts=self.ts,
                        delay_samples=self.delay)  # fmt: skip


def least_squares_arx(
    u: np.ndarray, y: np.ndarray, na: int, nb: int, delay: int = 0, ts: float = 1.0
) -> ArxModel:
    """Batch least squares of eq. 3 over all samples (the phi = 1, P0 -> inf limit of RLS)."""
    X, k0 = arx_regressors(u, y, na, nb, delay)
    if X.shape[0] < X.shape[1]:
        raise ConfigError(f"--data: {len(y)} samples are too few for {X.shape[1]} parameters")
    theta, *_ = np.linalg.lstsq(X, np.asarray(y, dtype=float)[k0:], rcond=None)
    return ArxModel.from_theta(theta, na, nb, ts, delay)


def rls_arx(
    u: np.ndarray,
    y: np.ndarray,
    na: int,
    nb: int,
    delay: int = 0,
    *,
    forgetting: float = 1.0,
    p0: float = 1e4,
    theta0: np.ndarray | None = None,
    ts: float = 1.0,
) -> tuple[ArxModel, np.ndarray]:
    """Recursive least squares with forgetting factor (S&B eqs. 6-9).

    Returns the final model and the estimate history (N - k0, n_params): row i is theta after sample k0 + i.
    P starts at p0 I and theta at ``theta0`` (zeros)."""
    if not (0.0 < forgetting <= 1.0):
        raise ConfigError(f"--forgetting: must lie in (0, 1], got {forgetting!r}")
    X, k0 = arx_regressors(u, y, na, nb, delay)
    yk = np.asarray(y, dtype=float)[k0:]
    n = X.shape[1]
    theta = np.zeros(n) if theta0 is None else np.array(theta0, dtype=float)
    P = np.eye(n) * p0
    hist = np.empty((X.shape[0], n))
    for i in range(X.shape[0]):
        x = X[i]
        Px = P @ x
        K = Px / (forgetting + x @ Px)  # eq. 8
        theta = theta + K * (yk[i] - theta @ x)  # eq. 7
        P = (P - np.outer(K, Px)) / forgetting  # eq. 9 (x^T P = (P x)^T, P symmetric)
        P = 0.5 * (P + P.T)
        hist[i] = theta
    return ArxModel.from_theta(theta, na, nb, ts, delay), hist


def fit_metrics(y: np.ndarray, y_hat: np.ndarray) -> dict[str, float]:
    """NRMSE fit in % (MATLAB ``compare``, :func:`fopidlab.sysid.residuals.nrmse_fit`) and the RMSE."""
    y = np.asarray(y, dtype=float)
    y_hat = np.asarray(y_hat, dtype=float)
    return {"fit_percent": nrmse_fit(y, y_hat), "rmse": float(np.sqrt(np.mean((y - y_hat) ** 2)))}


def read_io_csv(path: str | Path, ts: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """(u, y, ts) from a CSV file with a header naming ``u`` and ``y`` (and optionally ``t``, uniformly
    spaced: ts is its step; without ``t``, ``ts`` must be given)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"--data: {path}: no such file")
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:  # -sig: a byte-order mark is not the header
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"--data: {path}: cannot be read ({exc})") from None
    if not rows:
        raise ConfigError(f"--data: {path}: empty file")
    header = [h.strip().lower() for h in rows[0]]
    for col in ("u", "y"):
        if col not in header:
            got = ", ".join(header)
            raise ConfigError(f"--data: {path}: the header must name columns u and y (got {got})")
    try:
        data = np.array([[float(x) for x in r] for r in rows[1:] if r], dtype=float)
    except ValueError as exc:
        raise ConfigError(f"--data: {path}: non-numeric value ({exc})") from None
    if data.ndim != 2 or data.shape[1] != len(header) or not np.all(np.isfinite(data)):
        raise ConfigError(f"--data: {path}: every row needs {len(header)} finite numbers")
    u, y = data[:, header.index("u")], data[:, header.index("y")]
    if data.shape[0] < 2:
        raise ConfigError(f"--data: {path}: {data.shape[0]} data row(s); identification needs at least 2")
    if "t" in header:
        t = data[:, header.index("t")]
        dt = np.diff(t)
        if np.any(dt <= 0) or not np.allclose(dt, dt[0], rtol=1e-6):
            raise ConfigError(f"--data: {path}: column t must be uniformly increasing")
        ts_t = float(dt[0])
        if ts is not None and not math.isclose(ts, ts_t, rel_tol=1e-6):
            raise ConfigError(f"--ts: {ts} disagrees with the data's sampling period {ts_t}")
        ts = ts_t
    if ts is None or not ts > 0:
        raise ConfigError("--ts: give the sampling period (the data has no t column)")
    return u, y, float(ts)


def _check_identifiable(u: np.ndarray, y: np.ndarray, na: int, nb: int, delay: int, label: str) -> None:
    """Refuse a record that cannot determine an ARX(na, nb, delay) model (see :mod:`fopidlab.sysid.adequacy`):
    a constant input or output, fewer than 4 equations per parameter, an input not exciting of order nb."""
    check_magnitude(u, "the input u", label)
    check_magnitude(y, "the output y", label)
    check_varies(u, "the input u", label)
    check_varies(y, "the output y", label)
    check_sample_count(y.size - max(na, delay + nb - 1), na + nb, label)
    check_exciting(u, nb, "the input u", label)


@dataclass
class ArxFit:
    """An identification's report (plain data) and what its files are made of: the model and the record with
    its one-step predictions and free-run simulation."""

    report: dict[str, Any]
    model: ArxModel
    u: np.ndarray
    y: np.ndarray
    y_pred: np.ndarray
    y_sim: np.ndarray

    def write(self, out_dir: str | Path) -> list[str]:
        """Write ``model.yaml`` (a config ``plant`` section), ``comparison.csv`` and ``identification.json``
        (the report with ``files`` added) under ``out_dir``; return their paths."""
        report, o = self.report, self.report["orders"]
        method, forgetting = report["method"], report["forgetting"]
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        model_path = out / "model.yaml"
        header = (
            f"# ARX model identified by fopidlab identify ({method}, na={o['na']}, nb={o['nb']}, "
            f"delay={o['delay']}"
            + (f", forgetting={forgetting}" if method == "rls" else "")
            + f") from {report['data']}\n# simulation fit {report['simulation']['fit_percent']:.2f} %, "
            f"RMSE {report['simulation']['rmse']:.4g}; use as the 'plant' section of a config\n"
        )
        atomic_write(model_path, header + yaml.safe_dump({"plant": self.model.plant_dict()}, sort_keys=False))
        t = np.arange(self.y.size) * report["ts"]
        with atomic_open(out / "comparison.csv") as fh:
            np.savetxt(fh, np.column_stack([t, self.u, self.y, self.y_pred, self.y_sim]),
                       delimiter=",", header="t,u,y,y_pred,y_sim", comments="", fmt="%.10g")  # fmt: skip
        report["files"] = [str(model_path), str(out / "comparison.csv"), str(out / "identification.json")]
        write_json(out / "identification.json", report)
        return report["files"]


def fit_arx(
    data: str | Path,
    *,
    na: int = 2,
    nb: int = 3,
    delay: int = 0,
    forgetting: float = 1.0,
    method: str = "rls",
    ts: float | None = None,
    p0: float = 1e4,
) -> ArxFit:
    """Identify an ARX model from a CSV of input/output samples (nothing written; see :func:`identify`)."""
    if method not in ("rls", "ls"):
        raise ConfigError(f"--method: must be rls or ls, got {method!r}")
    u, y, ts = read_io_csv(data, ts)
    _check_identifiable(u, y, na, nb, delay, f"--data: {data}")
    ls = least_squares_arx(u, y, na, nb, delay, ts)
    if method == "rls":
        model, hist = rls_arx(u, y, na, nb, delay, forgetting=forgetting, p0=p0, ts=ts)
    else:
        model, hist = ls, None
    k0 = max(na, delay + nb - 1)
    y_pred = model.predict(u, y)
    y_sim = model.simulate(u, y)
    residuals = (y - y_pred)[k0:]
    report: dict[str, Any] = {
        "data": str(data),
        "samples": int(y.size),
        "ts": ts,
        "orders": {"na": na, "nb": nb, "delay": delay},
        "method": method,
        "forgetting": forgetting if method == "rls" else None,
        "a": [float(x) for x in model.a],
        "b": [float(x) for x in model.b],
        "least_squares": {"a": [float(x) for x in ls.a], "b": [float(x) for x in ls.b]},
        "prediction": fit_metrics(y[k0:], y_pred[k0:]),
        "simulation": fit_metrics(y[k0:], y_sim[k0:]),
        "residuals": residual_checks(residuals, u),
    }
    poles = np.roots(model.a)
    report["poles"] = [[float(p.real), float(p.imag)] for p in poles]
    report["stable"] = bool(np.all(np.abs(poles) < 1.0))
    dc = float(np.sum(model.b) / np.sum(model.a)) if np.sum(model.a) != 0 else math.inf
    report["dc_gain"] = dc
    try:
        num, den = discrete_to_continuous_zoh(*model.to_plant().discrete_transfer_function(), ts)
        report["continuous"] = {"num": [float(x) for x in num], "den": [float(x) for x in den]}
    except ConfigError as exc:
        report["continuous"] = {"error": str(exc)}
    if hist is not None:
        last = hist[-max(1, hist.shape[0] // 4) :]
        report["rls_spread_last_quarter"] = [float(x) for x in last.std(axis=0)]
    return ArxFit(report=report, model=model, u=u, y=y, y_pred=y_pred, y_sim=y_sim)


def identify(data: str | Path, *, out_dir: str | Path | None = None, **options: Any) -> dict[str, Any]:
    """Identify an ARX model from a CSV of input/output samples (``options``: those of :func:`fit_arx`);
    write ``model.yaml`` (a ``plant`` section, loadable in a config), ``identification.json`` and
    ``comparison.csv`` under ``out_dir``."""
    fit = fit_arx(data, **options)
    if out_dir is not None:
        fit.write(out_dir)
    return fit.report
