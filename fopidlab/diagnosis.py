"""Model-discrepancy diagnosis: what a simulation gets wrong on measured data, why, what fixing it gains.

Given a nominal model (the config schema's ``plant``, optional ``nonlinearity`` and ``controller``) and a
measured record, :func:`diagnose`

1. simulates the nominal model on the record's own input (open loop: the measured ``u`` drives the plant;
   closed loop: the model's controller closes the loop on the measured reference ``r``) and compares it with
   the measured output: NRMSE fit as MATLAB's ``compare``, RMSE, step characteristics or the steady
   oscillation, and MATLAB-``resid``-style residual tests;
2. fits every extension of a catalogue (:data:`EXTENSIONS`: dead time, extra first-order lag, gain error,
   output offset, backlash, dead zone, actuator saturation, input quantization), each one or two scalar
   parameters, on the *fit* part of the record and scores it on the *held-out* part;
3. names a cause only when its held-out improvement is significant (an F test on the held-out squared errors
   with an effective sample size corrected for the residuals' autocorrelation, *and* a minimum relative
   reduction, *and* a size the record resolves: :func:`resolvable`), else ``none``. Ties within 2 % go to
   the more parsimonious explanation (:data:`PARSIMONY`); static input nonlinearities are not tried on a
   two-level input, where each is a gain error. A second effect is added by forward selection with a beam
   (every extension on top of each of the 3 best single effects, the best pairs refined jointly by
   Nelder-Mead) and the same test; when no single effect is significant, pairs are still tried (two effects
   that only show together);
4. builds the extended model (the nominal model plus the effects found, :func:`extended_loop`) that
   ``fopidlab simulate`` and ``fopidlab run`` load, and, for closed-loop data, re-tunes the controller on it
   (:func:`retune_on`, through the tuning study).

Without a record, ``diagnose.target`` (measured overshoot and settling time) makes :func:`match_step_specs`
scan the extensions for the step response that shows them (Sousa & Barreto's incubator, docs/case-studies.md).

Simulation of the record, and the choices made there (one place):

* **Open loop**: the plant is discretized *exactly* at the data's sample time ``dt`` for a **zero-order-hold**
  input (``hold: zoh``, the default: a digital actuator holds each command for one sample); a dead time
  ``L = (D + f) dt`` with fractional part ``f`` is exact as well (the held input switches inside the sample,
  the modified z-transform: two input matrices, :func:`discretize`). ``hold: foh`` treats the input as
  piecewise linear between samples instead (a smooth analogue input), with the delayed input interpolated
  linearly. The input nonlinearity chain acts on the held samples (exact for a held input), through the
  library's single operator definition :func:`fopidlab.models.nonlinearities.nl_step_scalar`. Every candidate
  model has its own discretized matrices, so a whole parameter grid is one compiled call
  (:func:`_open_loop_kernel`). The record starts at rest: zero state, zero input before the first sample.
* **Closed loop**, continuous controller: :func:`simulate_closed_loop`, a batched kernel (every candidate its
  own plant, dead time and nonlinearity chain; one controller) with the discretization of
  :func:`fopidlab.sim.engine.simulate` -- exact FOH modes, the reference through the ZOH gain, the dead time
  as an interpolated input history, the same start-transient sub-stepping -- at ``dt / substeps``; for a
  single reference step it equals ``simulate`` to round-off (tested), so the extended model runs here as
  ``fopidlab simulate`` runs it. The reference may change several times (a later step's derivative kick is
  then resolved at the base step only). A *sampled* controller (``discrete_fopid``) goes through
  :func:`fopidlab.sim.engine.simulate` (its sampled kernel), one call per plant variant, and needs a single
  reference step. The simulation starts at the first reference change, at rest at the output offset.

Deviation variables: ``y - y_offset`` and ``u - u_offset`` (a number, or ``initial``: the mean output before
the first input change); the reference is taken relative to ``y_offset`` too.

Fit / held-out split (``split: blocks``, default): the record is cut into ``blocks`` contiguous blocks (16)
and alternate blocks are fitted and held out. Why not "first part / rest": a single-step record carries its
information in the transient at its start, so a time split would hold out only the steady state, where dead
time, lag and gain errors leave almost no trace. The simulation always runs over the whole record (it is a
simulation-error model); only the squared errors are counted on one part or the other. ``split: time`` fits
the first ``fit_fraction`` and holds out the rest (for long multi-step records).

Significance (why this test): under the null hypothesis (nominal model right, white noise) a 1-parameter
extension fitted elsewhere lowers the held-out SSE by O(1/N) only, so ``F = (SSE0 - SSE1) / (SSE1 / (N_eff -
1))`` is F(1, N_eff - 1)-distributed at most; ``N_eff = N_heldout / (1 + 2 sum rho_k)`` (the integrated
autocorrelation time of the candidate's residuals, summed while significant) keeps the test honest on
coloured residuals. ``alpha`` (1e-3) and ``min_improvement`` (5 % lower held-out SSE) were calibrated on null
cases (tests/test_diagnosis.py): no false alarm in any seeded null case, none missed in 124 hidden-effect
cases (docs/case-studies.md, "Validation").
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numba
import numpy as np
import scipy.linalg
import scipy.stats

from fopidlab.errors import ConfigError
from fopidlab.models.controllers import NoController
from fopidlab.models.nonlinearities import (
    N_PARAMS,
    Backlash,
    DeadZone,
    Nonlinearity,
    Quantizer,
    Saturation,
    nl_step_scalar,
)
from fopidlab.models.plants import ArxPlant, DcMotorPlant, Plant, TransferFunctionPlant
from fopidlab.sim.engine import Loop, SimulationSettings, foh_matrices, mode_coefficients, phi12, simulate
from fopidlab.sim.specs import step_info

__all__ = [
    "CAUSES",
    "EXTENSIONS",
    "Data",
    "Diagnosis",
    "DiagnosisSettings",
    "Extension",
    "ModelSimulator",
    "cross_correlation",
    "diagnose",
    "discretize",
    "extended_loop",
    "load_data",
    "loop_to_dict",
    "nrmse_fit",
    "parse_diagnose_section",
    "residual_tests",
    "run_diagnosis",
    "simulate_open_loop",
]

CAUSES = ("none", "dead_time", "lag", "gain", "offset", "backlash", "dead_zone", "saturation", "quantization")

MIN_SAMPLES = 50
JITTER_TOL = 0.05  # sample-time jitter tolerated (relative to the median step) before "irregular time"
BOUND_99 = 2.58  # 99 % two-sided normal quantile, as MATLAB's resid draws its confidence band


# --------------------------------------------------------------------------------------------------------
# BLAS threads
# --------------------------------------------------------------------------------------------------------

_BLAS_SYMBOLS = ("scipy_openblas_", "scipy_openblas_64_", "openblas_")
_BLAS_SUFFIXES = ("", "64_", "_")


def _openblas_handles() -> list[tuple[Any, Any]]:
    """(get, set) num-threads functions of every OpenBLAS loaded in this process (numpy's and scipy's wheels
    bundle their own), found through /proc/self/maps; empty elsewhere."""
    import ctypes

    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "openblas" in ln.split()[-1].lower()})
    except OSError:
        return []
    out = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for pre in _BLAS_SYMBOLS:
            for suf in _BLAS_SUFFIXES:
                get, put = f"{pre}get_num_threads{suf}", f"{pre}set_num_threads{suf}"
                if hasattr(lib, get) and hasattr(lib, put):
                    out.append((getattr(lib, get), getattr(lib, put)))
                    break
            else:
                continue
            break
    return out


class single_thread_blas:
    """Context manager: OpenBLAS on one thread while a diagnosis runs.

    Why: the diagnosis calls matrix exponentials and products of 2 x 2 to 6 x 6 matrices thousands of times;
    a multithreaded BLAS gains nothing on them and, on a loaded machine, its thread hand-offs made each
    ``expm`` 10-100 times slower (measured: a spec-matching scan 5.4 s -> 0.7 s). Restores the previous
    setting on exit; a no-op where no OpenBLAS is found (threadpoolctl would do the same, but is not a
    dependency)."""

    def __enter__(self) -> single_thread_blas:
        self._saved = []
        for get, put in _openblas_handles():
            try:
                n = int(get())
                put(1)
                self._saved.append((put, n))
            except (OSError, ValueError, TypeError):
                pass
        return self

    def __exit__(self, *exc: object) -> None:
        for put, n in self._saved:
            put(n)


def _one_blas_thread(func: Any) -> Any:
    """Run ``func`` inside :class:`single_thread_blas`."""
    import functools

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with single_thread_blas():
            return func(*args, **kwargs)

    return wrapper


# --------------------------------------------------------------------------------------------------------
# settings
# --------------------------------------------------------------------------------------------------------


@dataclass
class RetuneSettings:
    """Re-tuning of the controller on the extended model (closed-loop data only)."""

    enabled: bool = True
    cost: str = "ITAE"
    algorithm: str = "PSO"
    agents: int = 12
    iterations: int = 15
    repeats: int = 1
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    t_final: float | None = None  # default: the record's length after the step


@dataclass
class SpecTarget:
    """Measured step characteristics to reproduce when no record exists (only the published numbers)."""

    overshoot_pct: float
    settling_time: float
    extensions: tuple[str, ...] = ("dead_time", "lag", "gain")
    pairs: tuple[tuple[str, str], ...] = (("dead_time", "lag"),)
    grid: int = 41


@dataclass
class DiagnosisSettings:
    """Options of a diagnosis (the ``diagnose`` section of a config or model file)."""

    data: str | None = None
    columns: dict[str, str] = field(default_factory=dict)  # role (t, u, y, r) -> column name
    y_offset: float | str = 0.0  # number or "initial"
    u_offset: float = 0.0
    t_range: tuple[float, float] | None = None
    hold: str = "zoh"
    split: str = "blocks"
    blocks: int = 16
    fit_fraction: float = 0.6
    max_lag: int = 25
    alpha: float = 1e-3
    min_improvement: float = 0.05
    extensions: tuple[str, ...] = ()  # empty = the whole catalogue
    max_effects: int = 2
    beam: int = 3
    despike: float = 0.0  # > 0: replace output samples further than this many MADs from a running median
    substeps: int = 10
    grid: int = 33
    retune: RetuneSettings = field(default_factory=RetuneSettings)
    target: SpecTarget | None = None  # spec matching instead of a record (no data)


_SECTION_KEYS = tuple(f.name for f in dataclasses.fields(DiagnosisSettings))
_RETUNE_KEYS = tuple(f.name for f in dataclasses.fields(RetuneSettings))


def _num(value: Any, path: str, *, lo: float | None = None, strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{path}: must be a finite number, got {value!r}")
    if lo is not None and (value < lo or (strict and value == lo)):
        raise ConfigError(f"{path}: must be {'>' if strict else '>='} {lo:g}, got {value!r}")
    return float(value)


def _int(value: Any, path: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ConfigError(f"{path}: must be an integer >= {lo}, got {value!r}")
    return int(value)


def parse_diagnose_section(value: Any, path: str = "diagnose") -> DiagnosisSettings:
    """The ``diagnose`` section (a mapping) -> :class:`DiagnosisSettings`; errors name the field."""
    if value is None:
        return DiagnosisSettings()
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: must be a mapping, got {value!r}")
    s = DiagnosisSettings()
    for key, v in value.items():
        p = f"{path}.{key}"
        if key not in _SECTION_KEYS:
            raise ConfigError(f"{p}: unknown key (allowed: {', '.join(_SECTION_KEYS)})")
        if key == "data":
            if not isinstance(v, str) or not v:
                raise ConfigError(f"{p}: must be a file path, got {v!r}")
            s.data = v
        elif key == "columns":
            if not isinstance(v, dict):
                raise ConfigError(f"{p}: must be a mapping role -> column name (roles t, u, y, r)")
            for role, name in v.items():
                if role not in ("t", "u", "y", "r"):
                    raise ConfigError(f"{p}.{role}: unknown role (allowed: t, u, y, r)")
                if not isinstance(name, str):
                    raise ConfigError(f"{p}.{role}: must be a column name, got {name!r}")
            s.columns = {str(k): str(n) for k, n in v.items()}
        elif key == "y_offset":
            s.y_offset = v if v == "initial" else _num(v, p)
        elif key == "u_offset":
            s.u_offset = _num(v, p)
        elif key == "t_range":
            if not isinstance(v, list) or len(v) != 2:
                raise ConfigError(f"{p}: must be [t_start, t_end]")
            a, b = _num(v[0], f"{p}[0]"), _num(v[1], f"{p}[1]")
            if not a < b:
                raise ConfigError(f"{p}: t_start must be < t_end, got {v!r}")
            s.t_range = (a, b)
        elif key == "hold":
            if v not in ("zoh", "foh"):
                raise ConfigError(f"{p}: must be zoh or foh, got {v!r}")
            s.hold = v
        elif key == "split":
            if v not in ("blocks", "time"):
                raise ConfigError(f"{p}: must be blocks or time, got {v!r}")
            s.split = v
        elif key in ("blocks", "max_lag", "substeps", "grid", "beam"):
            setattr(s, key, _int(v, p, {"blocks": 2, "max_lag": 1, "substeps": 1, "grid": 5, "beam": 1}[key]))
        elif key == "max_effects":
            s.max_effects = _int(v, p, 0)
        elif key == "fit_fraction":
            s.fit_fraction = _num(v, p, lo=0.0, strict=True)
            if s.fit_fraction >= 1.0:
                raise ConfigError(f"{p}: must be < 1, got {v!r}")
        elif key == "alpha":
            s.alpha = _num(v, p, lo=0.0, strict=True)
        elif key == "despike":
            s.despike = _num(v, p, lo=0.0)
        elif key == "min_improvement":
            s.min_improvement = _num(v, p, lo=0.0)
        elif key == "extensions":
            if not isinstance(v, list) or not v:
                raise ConfigError(f"{p}: must be a non-empty list of {', '.join(EXTENSIONS)}")
            for i, name in enumerate(v):
                if name not in EXTENSIONS:
                    raise ConfigError(
                        f"{p}[{i}]: unknown extension {name!r} (one of {', '.join(EXTENSIONS)})"
                    )
            s.extensions = tuple(v)
        elif key == "retune":
            s.retune = _parse_retune(v, p)
        elif key == "target":
            s.target = _parse_target(v, p)
    return s


def _parse_target(v: Any, p: str) -> SpecTarget:
    keys = ("overshoot_pct", "settling_time", "extensions", "pairs", "grid")
    if not isinstance(v, dict):
        raise ConfigError(f"{p}: must be a mapping ({', '.join(keys)})")
    for key in v:
        if key not in keys:
            raise ConfigError(f"{p}.{key}: unknown key (allowed: {', '.join(keys)})")
    for key in ("overshoot_pct", "settling_time"):
        if key not in v:
            raise ConfigError(f"{p}.{key}: required")
    t = SpecTarget(
        overshoot_pct=_num(v["overshoot_pct"], f"{p}.overshoot_pct", lo=0.0),
        settling_time=_num(v["settling_time"], f"{p}.settling_time", lo=0.0, strict=True),
    )
    allowed = ("dead_time", "lag", "gain", "backlash", "dead_zone", "saturation", "quantization")
    if "extensions" in v:
        ex = v["extensions"]
        if not isinstance(ex, list) or not ex or any(e not in allowed for e in ex):
            raise ConfigError(f"{p}.extensions: must be a non-empty list of {', '.join(allowed)}")
        t.extensions = tuple(ex)
    if "pairs" in v:
        pr = v["pairs"]
        if not isinstance(pr, list) or any(
            not isinstance(x, list) or len(x) != 2 or any(e not in allowed for e in x) or x[0] == x[1]
            for x in pr
        ):
            raise ConfigError(f"{p}.pairs: must be a list of [extension, extension] pairs")
        t.pairs = tuple((str(a), str(b)) for a, b in pr)
    if "grid" in v:
        t.grid = _int(v["grid"], f"{p}.grid", 5)
    return t


def _parse_retune(v: Any, p: str) -> RetuneSettings:
    r = RetuneSettings()
    if isinstance(v, bool):
        r.enabled = v
        return r
    if not isinstance(v, dict):
        raise ConfigError(f"{p}: must be true, false or a mapping ({', '.join(_RETUNE_KEYS)})")
    for key, val in v.items():
        q = f"{p}.{key}"
        if key not in _RETUNE_KEYS:
            raise ConfigError(f"{q}: unknown key (allowed: {', '.join(_RETUNE_KEYS)})")
        if key == "enabled":
            if not isinstance(val, bool):
                raise ConfigError(f"{q}: must be true or false")
            r.enabled = val
        elif key in ("cost", "algorithm"):
            if not isinstance(val, str):
                raise ConfigError(f"{q}: must be a name, got {val!r}")
            setattr(r, key, val)
        elif key in ("agents", "iterations", "repeats"):
            setattr(r, key, _int(val, q, 2 if key == "agents" else 1))
        elif key == "t_final":
            r.t_final = _num(val, q, lo=0.0, strict=True)
        elif key == "bounds":
            if not isinstance(val, dict):
                raise ConfigError(f"{q}: must be a mapping parameter -> [low, high]")
            for name, b in val.items():
                if not isinstance(b, list) or len(b) != 2:
                    raise ConfigError(f"{q}.{name}: must be [low, high]")
                lo, hi = _num(b[0], f"{q}.{name}[0]"), _num(b[1], f"{q}.{name}[1]")
                if not lo < hi:
                    raise ConfigError(f"{q}.{name}: low must be < high, got {b!r}")
                r.bounds[str(name)] = (lo, hi)
    return r


# --------------------------------------------------------------------------------------------------------
# data
# --------------------------------------------------------------------------------------------------------


@dataclass
class Data:
    """A measured record on a uniform grid, in deviation variables (offsets removed)."""

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray | None  # plant input (open loop) or measured controller output (closed loop), if given
    r: np.ndarray | None  # reference (closed loop)
    dt: float
    kind: str  # "open" | "closed"
    y_offset: float
    u_offset: float
    source: str = "<data>"
    jitter: float = 0.0  # max |dt_k - dt| / dt of the raw time column
    resampled: bool = False
    outliers: int = 0  # output samples replaced by the running median (``despike``)

    @property
    def n(self) -> int:
        return int(self.t.size)

    @property
    def input(self) -> np.ndarray:
        """The signal the residual cross-correlation uses: u where measured, else the reference."""
        if self.u is not None:
            return self.u
        assert self.r is not None
        return self.r


def load_data(path: str | Path, kind: str, settings: DiagnosisSettings | None = None) -> Data:
    """Read and validate a CSV record; every problem is one :class:`ConfigError` line.

    ``kind`` is ``open`` (needs t, u, y) or ``closed`` (needs t, r, y; u optional). A header row is required;
    extra columns are ignored. Time must be numeric, strictly increasing and regular (jitter up to
    :data:`JITTER_TOL` of the median step is tolerated: the record is then interpolated onto the uniform grid,
    the input by holding its last value so its steps stay steps).
    """
    import pandas as pd

    s = settings or DiagnosisSettings()
    p = Path(path)
    label = str(path)
    if not p.exists():
        raise ConfigError(f"{label}: no such data file")
    if p.is_dir():
        raise ConfigError(f"{label}: is a directory, not a CSV file")
    try:
        df = pd.read_csv(p, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{label}: not a readable CSV file ({' '.join(str(exc).split())})") from None
    df.columns = [str(c).strip() for c in df.columns]
    roles = {"t": "t", "u": "u", "y": "y", "r": "r", **s.columns}
    need = ("t", "u", "y") if kind == "open" else ("t", "r", "y")
    missing = [f"{role} (column {roles[role]!r})" for role in need if roles[role] not in df.columns]
    if missing:
        what = (
            "open-loop data (no controller in the model) need t, u, y"
            if kind == "open"
            else ("closed-loop data (the model has a controller) need t, r, y")
        )
        raise ConfigError(
            f"{label}: missing column(s) {', '.join(missing)}: {what}; the header has {', '.join(df.columns)}"
        )
    cols: dict[str, np.ndarray] = {}
    optional = ("u",) if kind == "closed" else ()
    for role in (*need, *optional):
        name = roles[role]
        if name not in df.columns:
            continue
        col = pd.to_numeric(df[name], errors="coerce")
        bad = np.flatnonzero(col.isna().to_numpy())
        if bad.size:
            i = int(bad[0])
            raw = df[name].iloc[i]
            kind_txt = "a missing value (NaN)" if pd.isna(raw) else f"a non-numeric value {str(raw)!r}"
            raise ConfigError(f"{label}: column {name!r} has {kind_txt} at data row {i + 1}")
        arr = col.to_numpy(dtype=float)
        if not np.all(np.isfinite(arr)):
            i = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise ConfigError(f"{label}: column {name!r} has a non-finite value at data row {i + 1}")
        cols[role] = arr
    t = cols["t"]
    if t.size < MIN_SAMPLES:
        raise ConfigError(f"{label}: too few samples ({t.size}); at least {MIN_SAMPLES} are needed")
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        raise ConfigError(
            f"{label}: time column {roles['t']!r} is not strictly increasing "
            f"(row {i + 2}: {t[i + 1]!r} after "
            f"{t[i]!r})"
        )
    med = float(np.median(d))
    jitter = float(np.max(np.abs(d - med)) / med)
    if jitter > JITTER_TOL:
        i = int(np.argmax(np.abs(d - med)))
        raise ConfigError(
            f"{label}: irregular time: step {d[i]:.6g} at data row {i + 2} against the median {med:.6g} "
            f"(tolerance {100 * JITTER_TOL:g} %); resample the record onto a uniform grid"
        )
    if s.t_range is not None:
        keep = (t >= s.t_range[0] - 1e-9 * med) & (t <= s.t_range[1] + 1e-9 * med)
        for role in cols:
            cols[role] = cols[role][keep]
        t = cols["t"]
        if t.size < MIN_SAMPLES:
            raise ConfigError(
                f"{label}: too few samples ({t.size}) in t_range {list(s.t_range)}; at least {MIN_SAMPLES}"
            )
    n = t.size
    dt = float((t[-1] - t[0]) / (n - 1))
    resampled = jitter > 1e-9
    tu = t[0] + dt * np.arange(n)
    if resampled:
        for role in list(cols):
            if role == "t":
                continue
            if role in ("u", "r"):  # hold the last value: steps stay steps
                idx = np.clip(np.searchsorted(t, tu + 1e-9 * dt, side="right") - 1, 0, n - 1)
                cols[role] = cols[role][idx]
            else:
                cols[role] = np.interp(tu, t, cols[role])
    y = cols["y"]
    u = cols.get("u")
    r = cols.get("r")
    n_out = 0
    if s.despike > 0:
        y, n_out = _despike(y, s.despike)
    if isinstance(s.y_offset, str):  # "initial": the output before the first input change
        drive = u if kind == "open" else r
        assert drive is not None
        changes = np.flatnonzero(np.abs(np.diff(drive)) > 0)
        n0 = int(changes[0]) + 1 if changes.size else 1
        n0 = max(1, min(n0, max(1, n // 20)))
        y_off = float(np.mean(y[:n0]))
    else:
        y_off = float(s.y_offset)
    u_off = float(s.u_offset)
    return Data(
        t=tu - tu[0],
        y=y - y_off,
        u=None if u is None else u - u_off,
        r=None if r is None else r - y_off,
        dt=dt,
        kind=kind,
        y_offset=y_off,
        u_offset=u_off,
        source=label,
        jitter=jitter,
        resampled=resampled,
        outliers=n_out,
    )


def _despike(y: np.ndarray, k: float, half: int = 3) -> tuple[np.ndarray, int]:
    """Replace dropouts: samples further than ``k`` robust standard deviations (1.4826 MAD of the deviations,
    or 1.2533 x their mean absolute value when the MAD is 0) from the running median of 2 half + 1 samples
    are set to that median. Why: a sensor dropout (TCLab's single-sample dips of several degC) is not model
    error, yet one of them outweighs hundreds of samples in a squared-error fit."""
    n = y.size
    pad = np.concatenate([np.full(half, y[0]), y, np.full(half, y[-1])])
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1)
    med = np.median(win, axis=1)[:n]
    dev = y - med
    mad = 1.4826 * float(np.median(np.abs(dev - np.median(dev))))
    if mad == 0.0:  # a quantized sensor often equals its running median: fall back to the mean deviation
        mad = 1.2533 * float(np.mean(np.abs(dev)))
    if mad == 0.0:
        return y, 0
    bad = np.abs(dev) > k * mad
    out = y.copy()
    out[bad] = med[bad]
    return out, int(bad.sum())


# --------------------------------------------------------------------------------------------------------
# model extensions
# --------------------------------------------------------------------------------------------------------


@dataclass
class Context:
    """What the extensions' parameter ranges are scaled by."""

    dt: float
    T: float  # record length
    u_scale: float  # typical magnitude of the actuator-side signal (99.5th percentile of |u|)
    y_scale: float = 1.0  # standard deviation of the measured output
    u_typical: float = 1.0  # median |u|: the level the actuator mostly works at


#: Smallest effect a record resolves (below it an extension is reported but never named): a dead time or lag
#: of a quarter sample, a 2 % gain error, an offset of 1 % of the output's spread, a backlash, dead zone or
#: quantization step of 2 % of the actuator's typical (median) level,
#: a saturation limit at least 2 % below its peak. Why: a
#: nominal loop with a quantizer (Sousa & Barreto's A/D converter) responds discontinuously to its parameters,
#: and a sub-resolution "effect" can shift a quantization limit cycle into a lucky phase with the noise.
def resolvable(name: str, value: float, ctx: Context) -> bool:
    if not math.isfinite(value):
        return False
    if name in ("dead_time", "lag"):
        return value >= 0.25 * ctx.dt
    if name == "gain":
        return value > 0 and abs(math.log(value)) >= 0.02
    if name == "offset":
        return abs(value) >= 0.01 * ctx.y_scale
    if name == "saturation":
        return value <= 0.98 * ctx.u_scale
    return value >= 0.02 * ctx.u_typical


class Extension(ABC):
    """One model extension: a named scalar parameter, its range, and how it changes the model.

    ``neutral`` is the parameter value at which the extension leaves the model unchanged (the nominal).
    """

    name: ClassVar[str]
    label: ClassVar[str]
    unit: ClassVar[str]
    neutral: ClassVar[float] = 0.0
    log_grid: ClassVar[bool] = False
    description: ClassVar[str]

    @abstractmethod
    def bounds(self, ctx: Context) -> tuple[float, float]:
        """Search interval of the parameter."""

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        lo, hi = self.bounds(ctx)
        if self.log_grid:
            g = np.geomspace(lo, hi, n)
        else:
            g = np.linspace(lo, hi, n)
        return np.unique(np.concatenate([g, [self.neutral]]))


class DeadTime(Extension):
    name = "dead_time"
    label = "additional dead time L"
    unit = "s"
    description = "a transport delay the model does not have (the response starts later than simulated)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 0.2 * ctx.T

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        """0 and a geometric grid from a quarter sample to a fifth of the record: dead times of a fraction of
        a sample and of hundreds of samples are both bracketed, and the zoom refines within the bracket."""
        return np.concatenate([[0.0], np.geomspace(0.25 * ctx.dt, 0.2 * ctx.T, n - 1)])


class Lag(Extension):
    name = "lag"
    label = "extra first-order lag time constant"
    unit = "s"
    log_grid = True
    description = "an unmodelled first-order lag 1/(tau s + 1) (sensor or actuator dynamics)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.25 * ctx.dt, 0.2 * ctx.T

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        return np.concatenate([[0.0], super().grid(ctx, n)])


class Gain(Extension):
    name = "gain"
    label = "gain factor"
    unit = "x"
    neutral = 1.0
    log_grid = True
    description = "a static gain error (the plant is more or less sensitive than modelled)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.25, 4.0


class Offset(Extension):
    name = "offset"
    label = "output offset"
    unit = "output units"
    description = "a constant bias of the measured output (sensor offset, wrong operating point)"

    def bounds(self, ctx: Context) -> tuple[float, float]:  # fitted in closed form, the range is nominal
        return -math.inf, math.inf


class BacklashExt(Extension):
    name = "backlash"
    label = "backlash half-width H"
    unit = "input units"
    description = "play in the actuator or gears (the output holds while the input reverses)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 0.5 * ctx.u_scale


class DeadZoneExt(Extension):
    name = "dead_zone"
    label = "dead-zone half-width"
    unit = "input units"
    description = "an input dead band (small commands do not move the plant: static friction, driver offset)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 0.9 * ctx.u_scale


class SaturationExt(Extension):
    name = "saturation"
    label = "actuator limit (symmetric)"
    unit = "input units"
    description = "actuator saturation (large commands are clipped)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.05 * ctx.u_scale, 1.05 * ctx.u_scale

    def grid(self, ctx: Context, n: int) -> np.ndarray:
        lo, hi = self.bounds(ctx)
        return np.linspace(lo, hi, n)


class QuantizationExt(Extension):
    name = "quantization"
    label = "input quantization step"
    unit = "input units"
    description = "a coarse actuator resolution (the command moves in steps)"

    def bounds(self, ctx: Context) -> tuple[float, float]:
        return 0.0, 0.5 * ctx.u_scale


EXTENSIONS: dict[str, Extension] = {
    e.name: e
    for e in (
        DeadTime(),
        Lag(),
        Gain(),
        Offset(),
        BacklashExt(),
        DeadZoneExt(),
        SaturationExt(),
        QuantizationExt(),
    )
}


def _neutral(name: str, ctx: Context | None = None) -> float:
    if name == "saturation":
        return math.inf
    return EXTENSIONS[name].neutral


def _plant_with_gain(plant: Plant, g: float) -> Plant:
    if g == 1.0:
        return plant
    if isinstance(plant, TransferFunctionPlant):
        return TransferFunctionPlant(num=[g * c for c in plant.num], den=list(plant.den), delay=plant.delay)
    if isinstance(plant, DcMotorPlant):
        return dataclasses.replace(plant, K_A=plant.K_A * g)
    if isinstance(plant, ArxPlant):
        return ArxPlant(
            a=list(plant.a), b=[g * c for c in plant.b], ts=plant.ts, delay_samples=plant.delay_samples
        )
    num, den = plant.transfer_function()
    return TransferFunctionPlant(num=list(g * num), den=list(den), delay=plant.delay)


def _plant_with_delay(plant: Plant, extra: float) -> Plant:
    if extra == 0.0:
        return plant
    if isinstance(plant, (TransferFunctionPlant, DcMotorPlant)):
        return dataclasses.replace(plant, delay=plant.delay + extra)
    if isinstance(plant, ArxPlant):
        k = extra / plant.ts
        if abs(k - round(k)) < 1e-9:
            return ArxPlant(
                a=list(plant.a),
                b=list(plant.b),
                ts=plant.ts,
                delay_samples=plant.delay_samples + int(round(k)),
            )
    num, den = plant.transfer_function()
    return TransferFunctionPlant(
        num=[float(c) for c in num], den=[float(c) for c in den], delay=plant.delay + extra
    )


def _plant_with_lag(plant: Plant, tau: float) -> Plant:
    if tau == 0.0:
        return plant
    num, den = plant.transfer_function()
    den2 = np.convolve(den, [tau, 1.0])
    lead = den2[0]
    den2 = den2 / lead
    num2 = np.asarray(num) / lead
    return TransferFunctionPlant(
        num=[float(c) for c in num2], den=[float(c) for c in den2], delay=plant.delay
    )


def extended_loop(
    nominal: Loop, effects: dict[str, float], *, gain_in_plant: bool = True
) -> tuple[Loop, float]:
    """The nominal loop with ``effects`` (extension name -> parameter) applied; returns (loop, output offset).

    Order of the actuator chain: saturation and quantization act on the controller's command first (the
    actuator's limits and resolution), then the nominal model's own nonlinearities, then dead zone and
    backlash (in the drive train, next to the plant). An extension of a kind the nominal chain already has
    re-estimates that element's parameter instead of adding a second one. The gain error multiplies the
    plant (``gain_in_plant``; batched, it is a dead zone of width 0 and slope g at the
    end of the chain, which is the same operator for a linear plant).
    """
    plant = nominal.plant
    if "dead_time" in effects:
        plant = _plant_with_delay(plant, float(effects["dead_time"]))
    if "gain" in effects and gain_in_plant:
        plant = _plant_with_gain(plant, float(effects["gain"]))
    if "lag" in effects:
        plant = _plant_with_lag(plant, float(effects["lag"]))
    nls: list[Nonlinearity] = list(nominal.nonlinearities)
    kinds = {type(nl): i for i, nl in enumerate(nls)}

    def put(nl: Nonlinearity, front: bool) -> None:
        if type(nl) in kinds:
            nls[kinds[type(nl)]] = nl
        elif front:
            nls.insert(0, nl)
        else:
            nls.append(nl)

    if "quantization" in effects and effects["quantization"] > 0:
        put(Quantizer(step=float(effects["quantization"])), True)
    if "saturation" in effects and math.isfinite(effects["saturation"]):
        put(Saturation(limit=float(effects["saturation"])), True)
    if "dead_zone" in effects:
        put(DeadZone(width=float(effects["dead_zone"]), k=1.0), False)
    if "backlash" in effects:
        put(Backlash(H=float(effects["backlash"]), k=1.0), False)
    if "gain" in effects and not gain_in_plant:
        nls.append(DeadZone(width=0.0, k=float(effects["gain"])))
    offset = float(effects.get("offset", 0.0))
    return Loop(plant=plant, controller=nominal.controller, nonlinearities=nls), offset


# --------------------------------------------------------------------------------------------------------
# open-loop simulation
# --------------------------------------------------------------------------------------------------------


def _gamma(A: np.ndarray, B: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A tau}, int_0^tau e^{A s} ds B) by one matrix exponential of the augmented matrix."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A * tau
    M[:n, n] = B[:, 0] * tau
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n]


def discretize(plant: Plant, h: float, hold: str = "zoh") -> tuple[np.ndarray, ...]:
    """Exact discretization at step ``h`` including the plant's dead time.

    Returns ``Phi (n, n), G (3, n), C (n,), H (3,), D`` with ``x[k+1] = Phi x[k] + sum_j G[j] v[k-D-1+j]`` and
    ``y[k] = C x[k] + sum_j H[j] v[k-D-1+j]``, where ``L = (D + f) h``. ZOH: the delayed held input switches
    from ``v[k-D-1]`` to ``v[k-D]`` at ``f h`` into the sample (``G[0] = e^{A(1-f)h} Gamma(f h)``,
    ``G[1] = Gamma((1-f) h)``). FOH: the delayed input is the linear interpolation of the samples, and the
    ramp-invariant pair (G0, G1) of :func:`fopidlab.sim.engine.foh_matrices` is spread over three samples.
    """
    return _discretize(*_ss_phi(plant, h), float(plant.delay), h, hold)


_SS_CACHE: dict[tuple[str, float], tuple[np.ndarray, ...]] = {}


def _ss_phi(plant: Plant, h: float) -> tuple[Any, ...]:
    """(A, B, C, D, Phi, Gamma(h), modal) of the delay-free plant, cached: a dead-time grid reuses one
    realization. ``modal`` = (eigenvalues, V, V^-1 B) when A is diagonalizable with a well-conditioned
    eigenbasis (then Gamma(tau) for any tau costs a few flops instead of a matrix exponential), else None."""
    key = (_plant_key(plant, with_delay=False), h)
    hit = _SS_CACHE.get(key)
    if hit is None:
        A, B, C, Dm = plant.state_space()
        modal = None
        if A.size:
            Phi, Gh = _gamma(A, B, h)
            lam, V = np.linalg.eig(A)
            if np.linalg.cond(V) < 1e6:
                modal = (lam, V, np.linalg.solve(V, B[:, 0].astype(complex)))
        else:
            Phi, Gh = np.zeros((0, 0)), np.zeros(0)
        if len(_SS_CACHE) > 256:
            _SS_CACHE.clear()
        hit = _SS_CACHE[key] = (A, B, C, Dm, Phi, Gh, modal)
    return hit


def _gamma_tau(A: np.ndarray, B: np.ndarray, modal: Any, tau: float) -> np.ndarray:
    """Gamma(tau) = int_0^tau e^{A s} ds B, modally when possible: V diag(tau phi1(lambda tau)) V^-1 B with
    phi1(z) = (e^z - 1)/z (its series near 0, so an integrator's lambda = 0 is exact)."""
    if modal is None:
        return _gamma(A, B, tau)[1]
    lam, V, W = modal
    z = lam * tau
    small = np.abs(z) < 1e-3
    zs = np.where(small, 1.0, z)
    phi1 = np.where(small, 1.0 + z / 2.0 + z * z / 6.0 + z**3 / 24.0, np.expm1(zs) / zs)
    return np.real(V @ (tau * phi1 * W))


def _discretize(A, B, C, Dm, Phi, Gh, modal, L: float, h: float, hold: str) -> tuple[np.ndarray, ...]:
    n = A.shape[0]
    Dd = float(Dm.ravel()[0]) if Dm.size else 0.0
    Dint = int(math.floor(L / h + 1e-9))
    f = L / h - Dint
    if f < 1e-9:
        f = 0.0
    G = np.zeros((3, n))
    H = np.zeros(3)
    if n == 0:
        pass
    elif hold == "zoh":
        # Gamma(h) = Gamma((1-f) h) + e^{A(1-f)h} Gamma(f h): the first-part matrix is the difference
        G[1] = _gamma_tau(A, B, modal, (1.0 - f) * h) if f > 0 else Gh
        G[0] = Gh - G[1]
    else:
        _, G0, G1 = foh_matrices(A, B, h)
        G0, G1 = G0[:, 0], G1[:, 0]
        G[0] = f * G0
        G[1] = (1.0 - f) * G0 + f * G1
        G[2] = (1.0 - f) * G1
    if hold == "zoh":
        H[0 if f > 0 else 1] = Dd
    else:
        H[0], H[1] = f * Dd, (1.0 - f) * Dd
    return Phi, G, C.ravel().copy(), H, Dint


@numba.njit(cache=True)
def _open_loop_kernel(u, codes, prm, Phi, G, C, H, Dint, y_out, v_out):  # pragma: no cover - compiled
    """Every candidate p: input chain (codes[p], prm[p]) on the samples of u, then the exact recursion."""
    P, N = y_out.shape
    S = codes.shape[1]
    n = Phi.shape[1]
    st = np.zeros(S)
    x = np.zeros(n)
    xn = np.zeros(n)
    for p in range(P):
        for s in range(S):
            st[s] = 0.0
        for k in range(N):
            val = u[k]
            for s in range(S):
                val, st[s] = nl_step_scalar(codes[p, s], prm[p, s, 0], prm[p, s, 1], val, st[s])
            v_out[p, k] = val
        for i in range(n):
            x[i] = 0.0
        D = Dint[p]
        for k in range(N):
            w0 = 0.0
            w1 = 0.0
            w2 = 0.0
            j = k - D - 1
            if j >= 0:
                w0 = v_out[p, min(j, N - 1)]
            if j + 1 >= 0:
                w1 = v_out[p, min(j + 1, N - 1)]
            if j + 2 >= 0:
                w2 = v_out[p, min(j + 2, N - 1)]
            yy = H[p, 0] * w0 + H[p, 1] * w1 + H[p, 2] * w2
            for i in range(n):
                yy += C[p, i] * x[i]
            y_out[p, k] = yy
            for i in range(n):
                acc = G[p, 0, i] * w0 + G[p, 1, i] * w1 + G[p, 2, i] * w2
                for l in range(n):
                    acc += Phi[p, i, l] * x[l]
                xn[i] = acc
            for i in range(n):
                x[i] = xn[i]


def simulate_open_loop(loops: Sequence[Loop], u: np.ndarray, dt: float, hold: str = "zoh") -> np.ndarray:
    """Outputs (P, N) of each loop's plant + nonlinearity chain driven by the sampled input ``u`` (no
    controller), all candidates in one compiled call."""
    u = np.ascontiguousarray(u, dtype=float)
    P, N = len(loops), u.size
    cache: dict[str, tuple[np.ndarray, ...]] = {}
    mats = []
    for lp in loops:
        key = _plant_key(lp.plant)
        if key not in cache:
            cache[key] = discretize(lp.plant, dt, hold)
        mats.append(cache[key])
    n = max(1, max(m[0].shape[0] for m in mats))
    S = max(1, max(len(lp.nonlinearities) for lp in loops))
    Phi = np.zeros((P, n, n))
    G = np.zeros((P, 3, n))
    C = np.zeros((P, n))
    H = np.zeros((P, 3))
    Dint = np.zeros(P, dtype=np.int64)
    codes = np.zeros((P, S), dtype=np.int64)
    prm = np.zeros((P, S, 2))
    for p, (lp, (Ph, Gp, Cp, Hp, Dp)) in enumerate(zip(loops, mats, strict=True)):
        m = Ph.shape[0]
        Phi[p, :m, :m] = Ph
        G[p, :, :m] = Gp
        C[p, :m] = Cp
        H[p] = Hp
        Dint[p] = Dp
        for s, nl in enumerate(lp.nonlinearities):
            codes[p, s] = nl.code
            prm[p, s] = nl.params()[:2]
    y = np.zeros((P, N))
    v = np.zeros((P, N))
    _open_loop_kernel(u, codes, prm, Phi, G, C, H, Dint, y, v)
    return y


def _plant_key(plant: Plant, with_delay: bool = True) -> str:
    num, den = plant.transfer_function()
    key = f"{type(plant).__name__}|{np.asarray(num).tobytes().hex()}|{np.asarray(den).tobytes().hex()}"
    return f"{key}|{plant.delay!r}" if with_delay else key


# --------------------------------------------------------------------------------------------------------
# the model simulator on a record
# --------------------------------------------------------------------------------------------------------


@dataclass
class StepInfo:
    """Where a closed-loop record's simulation starts (the first reference change, or 0 when the reference is
    already away from the output offset at the first sample) and the reference level after that change."""

    index: int
    amplitude: float
    n_changes: int


def reference_step(data: Data) -> StepInfo:
    """The start of the closed-loop simulation and the (first) reference step of the record."""
    assert data.r is not None
    r = data.r
    scale = max(1.0, float(np.max(np.abs(r))))
    changes = np.flatnonzero(np.abs(np.diff(r)) > 1e-9 * scale)
    if abs(r[0]) > 1e-6 * scale or changes.size == 0:
        i0 = 0
    else:
        i0 = int(changes[0]) + 1
    return StepInfo(i0, float(r[i0]), int(changes.size))


@numba.njit(cache=True)
def _closed_loop_kernel(
    r,
    rec_every,
    stage_M,
    stage_n,
    h_s,
    Phi_s,
    G0_s,
    G1_s,
    C,
    Dp,
    L,
    ma_s,
    mbr_s,
    mby0_s,
    mby1_s,
    d_e,
    d_y,
    codes,
    prm,
    y_out,
    u_out,
    v_hist,
    t_hist,
):  # pragma: no cover - compiled
    """Every candidate p (own plant matrices per stage, own dead time, own nonlinearity chain) in the loop
    with one controller (modes ``m*_s``, direct terms ``d_e``, ``d_y``), driven by the piecewise-constant
    reference ``r`` (one value per record sample). Same discretization as :mod:`fopidlab.sim.engine`: FOH
    for plant and controller modes, the reference through the exact ZOH gain, the dead time as a history of
    the plant input read with linear interpolation (zero before t = 0; at the jump at t = 0 a step ending
    there uses the left limit, a step starting there the right one; a dead time shorter than the step holds
    the latest sample)."""
    P, N = y_out.shape
    n = Phi_s.shape[2]
    Mm = ma_s.shape[1]
    S = codes.shape[1]
    nst = stage_M.shape[0]
    st = np.zeros(S)
    x = np.zeros(n)
    xn = np.zeros(n)
    xm = np.zeros(Mm, dtype=np.complex128)
    dyt = d_e + d_y
    for p in range(P):
        for i in range(n):
            x[i] = 0.0
        for m in range(Mm):
            xm[m] = 0.0
        for s in range(S):
            st[s] = 0.0
        Lp = L[p]
        y = 0.0
        uu = d_e * r[0]
        val = uu
        for s in range(S):
            val, st[s] = nl_step_scalar(codes[p, s], prm[p, s, 0], prm[p, s, 1], val, st[s])
        v_hist[0] = val
        t_hist[0] = 0.0
        nh = 1
        ptr = 0
        y_out[p, 0] = 0.0
        u_out[p, 0] = uu
        coarse = 0
        t = 0.0
        alive = True
        for q in range(nst):
            h = h_s[q]
            Mq = stage_M[q]
            for _kc in range(stage_n[q]):
                k_rec = coarse // rec_every  # record sample whose interval we are in
                rk = r[min(k_rec, N - 1)]
                for sub in range(Mq):
                    t_new = t + h
                    # delayed plant inputs at t - L and t_new - L
                    ta = t - Lp
                    tb = t_new - Lp
                    if ta < -1e-9 * h:
                        w0 = 0.0
                    else:
                        while ptr + 1 < nh and t_hist[ptr + 1] <= ta:
                            ptr += 1
                        if ptr + 1 < nh:
                            fr = (ta - t_hist[ptr]) / (t_hist[ptr + 1] - t_hist[ptr])
                            w0 = (1.0 - fr) * v_hist[ptr] + fr * v_hist[ptr + 1]
                        else:
                            w0 = v_hist[nh - 1]
                    if tb <= 1e-9 * h:
                        w1 = 0.0
                    elif tb >= t_hist[nh - 1]:
                        w1 = v_hist[nh - 1]
                    else:
                        j = ptr
                        while j + 1 < nh and t_hist[j + 1] <= tb:
                            j += 1
                        fr = (tb - t_hist[j]) / (t_hist[j + 1] - t_hist[j])
                        w1 = (1.0 - fr) * v_hist[j] + fr * v_hist[j + 1]
                    ynew = Dp[p] * w1
                    for i in range(n):
                        acc = G0_s[q, p, i] * w0 + G1_s[q, p, i] * w1
                        for l in range(n):
                            acc += Phi_s[q, p, i, l] * x[l]
                        xn[i] = acc
                    for i in range(n):
                        x[i] = xn[i]
                        ynew += C[p, i] * xn[i]
                    # reference value at t_new (right-continuous): the next record interval if we reach it
                    k_next = (coarse + (1 if sub == Mq - 1 else 0)) // rec_every
                    r_new = r[min(k_next, N - 1)]
                    uu = d_e * r_new - dyt * ynew
                    for m in range(Mm):
                        xm[m] = ma_s[q, m] * xm[m] + mbr_s[q, m] * rk + mby0_s[q, m] * y + mby1_s[q, m] * ynew
                        uu += xm[m].real
                    val = uu
                    for s in range(S):
                        val, st[s] = nl_step_scalar(codes[p, s], prm[p, s, 0], prm[p, s, 1], val, st[s])
                    v_hist[nh] = val
                    t_hist[nh] = t_new
                    nh += 1
                    t = t_new
                    y = ynew
                coarse += 1
                if coarse % rec_every == 0:
                    kk = coarse // rec_every
                    if kk < N:
                        y_out[p, kk] = y
                        u_out[p, kk] = uu
                if not (abs(y) < 1e8):
                    alive = False
                    break
            if not alive:
                break
        if not alive:
            for kk in range(N):
                y_out[p, kk] = np.nan


_FOH_CACHE: dict[tuple[str, float], tuple[np.ndarray, ...]] = {}


def _mode_coefficients(modes: Any, h: float) -> tuple[np.ndarray, ...]:
    """Per controller mode (a, b_r, b_y0, b_y1) with x[k+1] = a x[k] + b_r r + b_y0 y[k] + b_y1 y[k+1]: the
    exact step for a piecewise-linear y (FOH) and a piecewise-constant r (ZOH) of
    :func:`fopidlab.sim.engine.mode_coefficients`, which gives it in the shifted form g = a b1 + b0."""
    a, g, b_r, b1 = mode_coefficients(modes, h)
    return a, b_r, g - a * b1, b1


def _foh(A: np.ndarray, B: np.ndarray, modal: Any, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact FOH (ramp-invariant) matrices Phi, G0, G1 at step h, as :func:`fopidlab.sim.engine.foh_matrices`,
    modally when the eigenbasis is well conditioned: G1 = V diag(h phi2(lambda h)) V^-1 B and
    G0 = V diag(h phi1(lambda h)) V^-1 B - G1 (phi1, phi2 of fopidlab.sim.engine)."""
    if modal is None:
        Phi, G0, G1 = foh_matrices(A, B, h)
        return Phi, G0[:, 0], G1[:, 0]
    lam, V, W = modal
    phi1, phi2 = phi12(lam * h)
    Vinv = np.linalg.inv(V)
    Phi = np.real((V * np.exp(lam * h)[None, :]) @ Vinv)
    g1 = np.real(V @ (h * phi2 * W))
    g0 = np.real(V @ (h * phi1 * W)) - g1
    return Phi, g0, g1


def simulate_closed_loop(
    loops: Sequence[Loop], r: np.ndarray, dt: float, substeps: int
) -> tuple[np.ndarray, np.ndarray]:
    """(y, u), each (P, N): every loop (one shared controller, own plant and nonlinearities) on the record's
    reference ``r`` (piecewise constant, one value per sample of step ``dt``), simulated at ``dt / substeps``
    with the start-transient sub-stepping schedule of :func:`fopidlab.sim.engine.stage_schedule`. For a
    single reference step this is the computation :func:`fopidlab.sim.engine.simulate` does (tests check the
    agreement); a later reference step is resolved at the base step only (its derivative kick is spread over
    one step of ``dt / substeps``)."""
    from fopidlab.sim.engine import stage_schedule, start_level

    r = np.ascontiguousarray(r, dtype=float)
    P, N = len(loops), r.size
    ctrl = loops[0].controller
    modes = ctrl.population_modes(ctrl.theta()[None, :])
    keep = modes.c[0] != 0
    h0 = dt / substeps
    L = np.array([float(lp.plant.delay) for lp in loops])
    st0 = SimulationSettings(t_final=(N - 1) * dt, dt=h0)
    sched = stage_schedule(int(start_level(modes, st0)[0]), float(L.max()), st0)
    stage_M = np.array([m for m, _ in sched], dtype=np.int64)
    stage_n = np.array([k for _, k in sched], dtype=np.int64)
    h_s = h0 / stage_M
    nst = len(sched)
    ss = [_ss_phi(lp.plant, h0) for lp in loops]
    n = max(1, max(m[0].shape[0] for m in ss))
    Phi_s = np.zeros((nst, P, n, n))
    G0_s = np.zeros((nst, P, n))
    G1_s = np.zeros((nst, P, n))
    C = np.zeros((P, n))
    Dp = np.zeros(P)
    for p, (lp, (A, B, Cc, Dm, _, _, modal)) in enumerate(zip(loops, ss, strict=True)):
        m = A.shape[0]
        C[p, :m] = Cc.ravel()
        Dp[p] = float(Dm.ravel()[0]) if Dm.size else 0.0
        key0 = _plant_key(lp.plant, with_delay=False)
        for q in range(nst):
            if m == 0:
                continue
            hq = float(h_s[q])
            hit = _FOH_CACHE.get((key0, hq))
            if hit is None:
                if len(_FOH_CACHE) > 4096:
                    _FOH_CACHE.clear()
                hit = _FOH_CACHE[(key0, hq)] = _foh(A, B, modal, hq)
            Phi_s[q, p, :m, :m] = hit[0]
            G0_s[q, p, :m] = hit[1]
            G1_s[q, p, :m] = hit[2]
    ma, mbr, mby0, mby1 = [], [], [], []
    for q in range(nst):
        a, b_r, b_y0, b_y1 = _mode_coefficients(modes, float(h_s[q]))
        (
            ma.append(a[0, keep]),
            mbr.append(b_r[0, keep]),
            mby0.append(b_y0[0, keep]),
            mby1.append(b_y1[0, keep]),
        )
    S = max(1, max(len(lp.nonlinearities) for lp in loops))
    codes = np.zeros((P, S), dtype=np.int64)
    prm = np.zeros((P, S, 2))
    for p, lp in enumerate(loops):
        for s_, nl in enumerate(lp.nonlinearities):
            codes[p, s_] = nl.code
            prm[p, s_] = nl.params()[:2]
    total = int(np.sum(stage_M * stage_n)) + 2
    y = np.zeros((P, N))
    u = np.zeros((P, N))
    cplx = np.complex128
    _closed_loop_kernel(
        r,
        int(substeps),
        stage_M,
        stage_n,
        h_s,
        Phi_s,
        G0_s,
        G1_s,
        C,
        Dp,
        L,
        np.array(ma, dtype=cplx).reshape(nst, -1),
        np.array(mbr, dtype=cplx).reshape(nst, -1),
        np.array(mby0, dtype=cplx).reshape(nst, -1),
        np.array(mby1, dtype=cplx).reshape(nst, -1),
        float(modes.d_e[0]),
        float(modes.d_y[0]),
        codes,
        prm,
        y,
        u,
        np.zeros(total),
        np.zeros(total),
    )
    return y, u


class ModelSimulator:
    """Simulates candidate models (effect sets) on one record: predictions of y (and u) at its samples."""

    def __init__(self, nominal: Loop, data: Data, settings: DiagnosisSettings) -> None:
        if isinstance(nominal.plant, ArxPlant):  # its continuous equivalent once (a matrix logarithm)
            num, den = nominal.plant.transfer_function()
            plant = TransferFunctionPlant(
                num=[float(c) for c in num], den=[float(c) for c in den], delay=nominal.plant.delay
            )
            nominal = Loop(plant, nominal.controller, list(nominal.nonlinearities))
        self.nominal = nominal
        self.data = data
        self.settings = settings
        self.closed = data.kind == "closed"
        self.n_calls = 0
        if self.closed:
            self.step = reference_step(data)
        u_nom = self._u_nominal()
        mag = np.abs(u_nom[np.isfinite(u_nom)])
        u_scale = float(np.percentile(mag, 99.5)) if mag.size else 1.0
        u_typ = float(np.median(mag)) if mag.size else 1.0
        self.ctx = Context(
            dt=data.dt,
            T=float(data.t[-1]),
            u_scale=u_scale if u_scale > 0 else 1.0,
            y_scale=float(np.std(data.y)) or 1.0,
            u_typical=u_typ if u_typ > 0 else u_scale or 1.0,
        )

    def _u_nominal(self) -> np.ndarray:
        if not self.closed:
            assert self.data.u is not None
            return self.data.u
        _, u = self.run([{}], want_u=True)
        return u[0]

    def run(self, effect_sets: Sequence[dict[str, float]], want_u: bool = False) -> tuple[np.ndarray, Any]:
        """(y (P, N), u (P, N) or None) for each effect set (a dict extension -> parameter)."""
        self.n_calls += 1
        loops, offsets = [], []
        for eff in effect_sets:
            lp, off = extended_loop(self.nominal, eff, gain_in_plant=False)
            loops.append(lp)
            offsets.append(off)
        off = np.asarray(offsets)[:, None]
        d = self.data
        if not self.closed:
            assert d.u is not None
            return simulate_open_loop(loops, d.u, d.dt, self.settings.hold) + off, None
        assert d.r is not None
        i0 = self.step.index
        y = np.zeros((len(loops), d.n))
        u = np.zeros((len(loops), d.n))
        if getattr(self.nominal.controller, "sampled", False):
            yy, uu = self._sampled(loops)
        else:
            yy, uu = simulate_closed_loop(loops, d.r[i0:], d.dt, self.settings.substeps)
        y[:, i0:] = yy
        u[:, i0:] = uu
        return y + off, (u if want_u else None)

    def _sampled(self, loops: list[Loop]) -> tuple[np.ndarray, np.ndarray]:
        """A sampled (discrete-time) controller: :func:`fopidlab.sim.engine.simulate` (its sampled kernel),
        one call per plant variant, the nonlinearity parameters batched. Its reference is one step."""
        d, st = self.data, self.step
        if st.n_changes > (0 if st.index == 0 else 1):
            raise ConfigError(
                f"{d.source}: the reference changes {st.n_changes} times; with a sampled controller the "
                "closed-loop diagnosis simulates a single reference step"
            )
        n_after = d.n - st.index
        h = d.dt / self.settings.substeps
        settings = SimulationSettings(
            t_final=(n_after - 1) * d.dt, dt=h, reference="step", amplitude=st.amplitude
        )
        P = len(loops)
        y = np.zeros((P, n_after))
        u = np.zeros((P, n_after))
        groups: dict[tuple, list[int]] = {}
        for i, lp in enumerate(loops):
            groups.setdefault((_plant_key(lp.plant), tuple(nl.code for nl in lp.nonlinearities)), []).append(
                i
            )
        for idx in groups.values():
            lp = loops[idx[0]]
            S = len(lp.nonlinearities)
            nl_params = None
            if S:
                nl_params = np.zeros((S, len(idx), N_PARAMS))
                for j, i in enumerate(idx):
                    for s_, nl in enumerate(loops[i].nonlinearities):
                        nl_params[s_, j] = nl.params()
            thetas = np.repeat(lp.controller.theta()[None, :], len(idx), axis=0)
            out = simulate(lp, thetas, settings, full=True, nl_params=nl_params)
            tt = d.t[st.index :] - d.t[st.index]
            pos = np.searchsorted(out.t_rec, tt - 1e-6 * h)
            pos = np.clip(pos, 0, out.t_rec.size - 1)
            yy = out.y_rec[:, pos]
            yy = np.where((out.status != 0)[:, None], np.nan, yy)
            y[idx] = yy
            if out.u_rec is not None:
                u[idx] = out.u_rec[:, pos]
        return y, u


# --------------------------------------------------------------------------------------------------------
# metrics and residual analysis
# --------------------------------------------------------------------------------------------------------


def nrmse_fit(y: np.ndarray, yhat: np.ndarray) -> float:
    """MATLAB ``compare`` fit in percent: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``."""
    den = float(np.linalg.norm(y - np.mean(y)))
    if not np.all(np.isfinite(yhat)):
        return -math.inf
    if den == 0.0:
        return math.nan
    return 100.0 * (1.0 - float(np.linalg.norm(y - yhat)) / den)


def cross_correlation(e: np.ndarray, u: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised cross-correlation ``R_eu(k) = sum_t e(t) u(t-k) / sqrt(sum e^2 sum u^2)``, k = -K..K
    (means removed): positive k relates the residual to *past* inputs (unmodelled input dynamics), negative
    k to *future* inputs (feedback from the output to the input, as in closed loop)."""
    e = e - e.mean()
    u = u - u.mean()
    N = e.size
    den = math.sqrt(float(np.dot(e, e)) * float(np.dot(u, u)))
    out = np.zeros(2 * max_lag + 1)
    if den == 0.0:
        return out
    for i, k in enumerate(range(-max_lag, max_lag + 1)):
        if k >= 0:
            out[i] = float(np.dot(e[k:], u[: N - k])) / den
        else:
            out[i] = float(np.dot(e[: N + k], u[-k:])) / den
    return out


def autocorrelation(e: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised autocorrelation of ``e`` at lags 0..K (mean removed), as MATLAB's ``resid``."""
    e = e - e.mean()
    den = float(np.dot(e, e))
    if den == 0.0:
        return np.zeros(max_lag + 1)
    return np.array([float(np.dot(e[k:], e[: e.size - k])) / den for k in range(max_lag + 1)])


def _tau_int(e: np.ndarray, max_lag: int) -> float:
    """Integrated autocorrelation time 1 + 2 sum rho_k, summed while rho_k stays above the 99 % bound."""
    rho = autocorrelation(e, max_lag)
    bound = BOUND_99 / math.sqrt(max(e.size, 1))
    tot = 1.0
    for k in range(1, rho.size):
        if rho[k] <= bound:
            break
        tot += 2.0 * rho[k]
    return tot


def residual_tests(e: np.ndarray, u: np.ndarray, max_lag: int, kind: str) -> dict[str, Any]:
    """MATLAB-``resid``-style tests: residual autocorrelation (lags 1..K) and input-residual
    cross-correlation (lags -K..K) against the 99 % band ``2.58 / sqrt(N)``, and what the pattern suggests.
    """
    N = e.size
    K = int(min(max_lag, max(1, N // 4)))
    acf = autocorrelation(e, K)
    ccf = cross_correlation(e, u, K)
    bound = BOUND_99 / math.sqrt(N)
    lags = np.arange(-K, K + 1)
    acf_out = [int(k) for k in range(1, K + 1) if abs(acf[k]) > bound]
    ccf_out = [int(k) for k, c in zip(lags, ccf, strict=True) if abs(c) > bound]
    pos = ccf[lags > 0]
    uabs = np.abs(u - np.median(u))
    ccf_abs = cross_correlation(e, uabs, K)
    level_dep = bool(np.max(np.abs(ccf_abs)) > bound and np.max(np.abs(ccf_abs)) > np.max(np.abs(ccf)))
    hints: list[str] = []
    white = not acf_out
    independent = not [k for k in ccf_out if k >= 0]
    if white and independent:
        hints.append(
            "residuals are white and uncorrelated with past inputs: the model explains the data up to noise"
        )
    if not independent:
        kpk = int(lags[np.argmax(np.abs(ccf))])
        sign = "negative" if ccf[np.argmax(np.abs(ccf))] < 0 else "positive"
        short = pos[: max(1, K // 5)]
        if np.max(np.abs(short)) > bound and np.max(np.abs(pos[K // 2 :])) < 0.5 * np.max(np.abs(short)):
            hints.append(
                f"the residual correlates with recent inputs only (peak at lag {kpk}, {sign}): the timing of "
                "the response is wrong - a missing dead time or an extra lag"
            )
        else:
            hints.append(
                f"the residual correlates with inputs over many lags "
                f"(peak at lag {kpk}, {sign}): the model's "
                "gain or slow dynamics are wrong (gain error, extra lag, or an input nonlinearity)"
            )
    if level_dep:
        hints.append(
            "the residual depends on the input's level more than on its value (correlation with |u|): a "
            "level-dependent actuator effect - dead zone, saturation or quantization"
        )
    if not white and independent:
        hints.append(
            "the residual is coloured but not explained by the input: an output offset, a disturbance or "
            "coloured measurement noise"
        )
    if [k for k in ccf_out if k < 0]:
        hints.append(
            "correlation with future inputs (negative lags)"
            + (
                ": expected in closed loop (the controller reacts to the output)"
                if kind == "closed"
                else ": feedback in the data, or an input so autocorrelated (long steps) that the "
                "correlation spreads to both sides (MATLAB's resid has the same caveat)"
            )
        )
    return {
        "n": int(N),
        "max_lag": K,
        "bound_99": float(bound),
        "autocorrelation": [float(v) for v in acf],
        "cross_correlation": [float(v) for v in ccf],
        "cross_correlation_lags": [int(k) for k in lags],
        "autocorrelation_outside": acf_out,
        "cross_correlation_outside": ccf_out,
        "white": bool(white),
        "independent_of_past_input": bool(independent),
        "level_dependent": level_dep,
        "suggestions": hints,
    }


def _step_metrics(t: np.ndarray, y: np.ndarray, amplitude: float, t0: float, y_final: float | None) -> dict:
    sel = t >= t0
    specs = step_info(t[sel] - t0, y[sel], reference=amplitude, y_final=y_final)
    row = specs.row(0)
    keys = ("overshoot_pct", "rise_time", "settling_time", "peak", "peak_time", "y_final")
    return {k: (float(row[k]) if math.isfinite(row[k]) else None) for k in keys}


def _oscillation_metrics(t: np.ndarray, y: np.ndarray) -> dict | None:
    from fopidlab.sim.response import measure_oscillation

    osc = measure_oscillation(t, y, settle_fraction=0.5)
    if not math.isfinite(osc["frequency"]):
        return None
    return {
        "amplitude": float(osc["amplitude"]),
        "frequency": float(osc["frequency"]),
        "period": float(osc["period"]),
        "mean": float(osc["mean"]),
    }


# --------------------------------------------------------------------------------------------------------
# fitting, scoring and selection
# --------------------------------------------------------------------------------------------------------


@dataclass
class Candidate:
    effects: dict[str, float]
    sse_fit: float
    sse_hold: float
    fit_hold: float
    f_stat: float = math.nan
    p_value: float = math.nan
    rel_improvement: float = math.nan
    n_eff: float = math.nan
    bic: float = math.nan
    significant: bool = False
    base: tuple[str, ...] = ()
    resolvable: bool = True

    def to_dict(self) -> dict[str, Any]:
        def f(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {
            "extension": [k for k in self.effects if k not in self.base],
            "on_top_of": list(self.base),
            "parameters": {k: f(v) for k, v in self.effects.items()},
            "fit_heldout": f(self.fit_hold),
            "sse_fit": f(self.sse_fit),
            "sse_heldout": f(self.sse_hold),
            "relative_improvement": f(self.rel_improvement),
            "f_statistic": f(self.f_stat),
            "p_value": f(self.p_value),
            "n_eff": f(self.n_eff),
            "bic_heldout": f(self.bic),
            "resolvable": bool(self.resolvable),
            "significant": bool(self.significant),
        }


class Fitter:
    """Fits extension parameters on the fit mask and scores models on the held-out mask."""

    def __init__(self, sim: ModelSimulator, settings: DiagnosisSettings) -> None:
        self.sim = sim
        self.s = settings
        self.y = sim.data.y
        n = self.y.size
        if settings.split == "time":
            cut = int(round(settings.fit_fraction * n))
            self.fit_mask = np.arange(n) < cut
        else:
            block = np.minimum((np.arange(n) * settings.blocks) // n, settings.blocks - 1)
            self.fit_mask = block % 2 == 0
        self.hold_mask = ~self.fit_mask

    def sse(self, yhat: np.ndarray, mask: np.ndarray) -> np.ndarray:
        e = (self.y[None, :] - yhat)[:, mask]
        out = np.sum(e * e, axis=1)
        return np.where(np.isfinite(out), out, np.inf)

    def _offset_closed_form(self, effects_list: list[dict[str, float]]) -> list[dict[str, float]]:
        """Offset is linear: its least-squares value on the fit mask given the other effects."""
        if not any("offset" in e for e in effects_list):
            return effects_list
        base = [{k: v for k, v in e.items() if k != "offset"} for e in effects_list]
        yh, _ = self.sim.run(base)
        out = []
        for e, b, row in zip(effects_list, base, yh, strict=True):
            if "offset" in e:
                c = float(np.mean((self.y - row)[self.fit_mask])) if np.all(np.isfinite(row)) else 0.0
                b = {**b, "offset": c}
            out.append(b if "offset" in e else e)
        return out

    def evaluate(self, effects_list: list[dict[str, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        yh, _ = self.sim.run(effects_list)
        return self.sse(yh, self.fit_mask), self.sse(yh, self.hold_mask), yh

    def fit_one(self, base: dict[str, float], name: str, rounds: int = 3) -> dict[str, float]:
        """Best value of extension ``name`` on top of ``base``: a grid over its whole range, then zooming into
        the bracket around the best grid point (each round one batched simulation)."""
        if name == "offset":
            return self._offset_closed_form([{**base, "offset": 0.0}])[0]
        ext = EXTENSIONS[name]
        grid = np.sort(np.unique(ext.grid(self.sim.ctx, self.s.grid)))
        best = self._search(base, name, grid)
        best = self._zoom(base, name, grid, best, rounds)
        _, hi_b = ext.bounds(self.sim.ctx)
        if name == "saturation" and best >= 0.999 * hi_b:
            best = math.inf
        return {**base, name: float(best)}

    def _zoom(self, base: dict[str, float], name: str, grid: np.ndarray, best: float, rounds: int) -> float:
        for _ in range(rounds):
            g = np.sort(np.unique(grid))
            i = int(np.argmin(np.abs(g - best)))
            a = g[max(i - 1, 0)]
            b = g[min(i + 1, g.size - 1)]
            if not b > a:
                break
            grid = np.linspace(a, b, 9)
            best = self._search(base, name, grid, incumbent=best)
            grid = np.concatenate([grid, [best]])
        return best

    def _search(
        self, base: dict[str, float], name: str, grid: np.ndarray, incumbent: float | None = None
    ) -> float:
        vals = list(grid) + ([incumbent] if incumbent is not None else [])
        cands = self._offset_closed_form([{**base, name: float(v)} for v in vals])
        sse_fit, _, _ = self.evaluate(cands)
        return float(vals[int(np.argmin(sse_fit))]) if np.any(np.isfinite(sse_fit)) else float(vals[0])

    def refine(self, effects: dict[str, float], max_evals: int = 150) -> dict[str, float]:
        """Joint local refinement of several effects' parameters: Nelder-Mead on the parameters scaled by
        their magnitude (each evaluation one simulation). Why not coordinate descent: two effects can trade
        off along a narrow curved valley (a dead zone against a dead time on an integrating plant), where
        one-at-a-time searches stall; the simplex follows the valley."""
        import scipy.optimize

        names = [k for k, v in effects.items() if k != "offset" and math.isfinite(v)]
        if not names:
            return self._offset_closed_form([dict(effects)])[0] if "offset" in effects else dict(effects)
        scale = {}
        for k in names:
            g = np.sort(np.unique(EXTENSIONS[k].grid(self.sim.ctx, self.s.grid)))
            first = float(g[g > 0][0]) if np.any(g > 0) else 1.0
            scale[k] = abs(effects[k]) if effects[k] != 0 else first
        floor = {k: (1e-9 if k in ("gain", "saturation") else 0.0) for k in names}

        def make(x: np.ndarray) -> dict[str, float]:
            c = dict(effects)
            for k, xi in zip(names, x, strict=True):
                c[k] = max(floor[k], float(xi) * scale[k])
            return self._offset_closed_form([c])[0]

        def f(x: np.ndarray) -> float:
            sse = float(self.evaluate([make(x)])[0][0])
            return sse if math.isfinite(sse) else 1e300

        x0 = np.array([effects[k] / scale[k] for k in names])
        simplex = [x0] + [x0 + 0.1 * np.eye(len(names))[i] for i in range(len(names))]
        res = scipy.optimize.minimize(
            f,
            x0,
            method="Nelder-Mead",
            options={"initial_simplex": np.array(simplex), "xatol": 1e-4, "fatol": 0.0, "maxfev": max_evals},
        )
        best = make(res.x) if res.fun <= f(x0) else make(x0)
        return {k: best[k] for k in effects}

    def score(
        self, effects: dict[str, float], ref_sse: float, base: tuple[str, ...] = (), k: int = 1
    ) -> Candidate:
        sse_fit, sse_hold, yh = self.evaluate([effects])
        s1 = float(sse_hold[0])
        yhat = yh[0]
        fit = (
            nrmse_fit(self.y[self.hold_mask], yhat[self.hold_mask])
            if np.all(np.isfinite(yhat))
            else -math.inf
        )
        c = Candidate(effects=dict(effects), sse_fit=float(sse_fit[0]), sse_hold=s1, fit_hold=fit, base=base)
        n_h = int(self.hold_mask.sum())
        if np.all(np.isfinite(yhat)):
            e = (self.y - yhat)[self.hold_mask]
            n_eff = max(float(k) + 2.0, n_h / _tau_int(e, self.s.max_lag))
        else:
            n_eff = float(n_h)
        c.n_eff = n_eff
        if math.isfinite(s1) and s1 > 0 and math.isfinite(ref_sse):
            c.rel_improvement = (ref_sse - s1) / ref_sse
            c.f_stat = ((ref_sse - s1) / k) / (s1 / (n_eff - k))
            c.p_value = float(scipy.stats.f.sf(c.f_stat, k, n_eff - k)) if c.f_stat > 0 else 1.0
            c.bic = n_eff * math.log(s1 / n_h) + (len(effects)) * math.log(n_eff)
            c.significant = bool(c.p_value < self.s.alpha and c.rel_improvement >= self.s.min_improvement)
            c.resolvable = all(resolvable(n, v, self.sim.ctx) for n, v in effects.items())
            c.significant = c.significant and c.resolvable
        elif math.isfinite(s1) and s1 == 0.0:
            c.rel_improvement, c.p_value, c.significant = 1.0, 0.0, True
        return c


@dataclass
class Diagnosis:
    """The result of :func:`diagnose` (plain data plus the predictions for figures)."""

    cause: str | list[str]
    parameters: dict[str, float]
    fit_before: float
    fit_after: float
    candidates: list[Candidate]
    residual_nominal: dict[str, Any]
    residual_extended: dict[str, Any]
    metrics: dict[str, Any]
    y_nominal: np.ndarray
    y_extended: np.ndarray
    u_nominal: np.ndarray | None
    u_extended: np.ndarray | None
    extended: Loop
    offset: float
    hold_mask: np.ndarray
    data: Data
    nominal: Loop
    settings: DiagnosisSettings
    steps: list[str] = field(default_factory=list)
    retune: dict[str, Any] | None = None

    @property
    def gain(self) -> float:
        return self.fit_after - self.fit_before

    @property
    def effects(self) -> dict[str, float]:
        return dict(self.parameters)


def _sanitize(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


@_one_blas_thread
def diagnose(nominal: Loop, data: Data, settings: DiagnosisSettings | None = None) -> Diagnosis:
    """Diagnose the discrepancy between ``nominal`` and ``data`` (see the module docstring)."""
    s = settings or DiagnosisSettings()
    sim = ModelSimulator(nominal, data, s)
    fitter = Fitter(sim, s)
    names = list(s.extensions or EXTENSIONS)
    steps: list[str] = []
    skipped = _unidentifiable(data, names)
    if skipped:
        names = [n for n in names if n not in skipped]
        steps.append(
            f"not tried: {', '.join(skipped)} -- the input takes at most two levels, on which every static "
            "input nonlinearity acts as a gain error (not identifiable from this record)"
        )
    _, sse_hold0, yh0 = fitter.evaluate([{}])
    if not np.all(np.isfinite(yh0[0])):
        raise ConfigError(
            "the nominal model's simulation of the record diverged; check the model and the data"
        )
    ref0 = float(sse_hold0[0])
    candidates: list[Candidate] = []
    # stage 1: every extension alone
    stage1 = []
    for name in names:
        eff = fitter.fit_one({}, name)
        c = fitter.score(eff, ref0)
        candidates.append(c)
        stage1.append(c)
    chosen: Candidate | None = None
    sig = [c for c in stage1 if c.significant]
    if sig and s.max_effects >= 1:
        chosen = _pick(sig)
        steps.append(
            f"best single extension: {next(iter(chosen.effects))} "
            f"(held-out SSE -{100 * chosen.rel_improvement:.1f} %,"
            f" p = {chosen.p_value:.2g})"
        )
    else:
        steps.append("no single extension improves the held-out fit significantly")
        if s.max_effects >= 2:
            pair = _pairs_without_single(fitter, stage1, names, ref0, s, candidates)
            if pair is not None:
                steps.append(
                    f"but a pair does: {' + '.join(pair.effects)} "
                    f"(held-out SSE -{100 * pair.rel_improvement:.1f} %, "
                    f"p = {pair.p_value:.2g}, 2 parameters): effects that only show together"
                )
                chosen = pair
    # stage 2: forward selection of a second effect with a beam: every extension is added to each of the
    # ``beam`` best significant single effects (a wrong first pick -- a lag standing in for dead time plus
    # backlash -- is not a trap), and the best pair is tested against the best single effect.
    if chosen is not None and s.max_effects >= 2 and len(chosen.effects) == 1:
        first = next(iter(chosen.effects))
        stage2 = []
        seen: set[frozenset[str]] = set()
        prelim: list[tuple[float, dict[str, float], str]] = []
        heads = [c for c in sorted(sig, key=lambda c: c.sse_hold) if c.sse_hold <= 5.0 * chosen.sse_hold]
        for single in heads[: s.beam]:
            head = next(iter(single.effects))
            for name in names:
                if name == head or frozenset((head, name)) in seen:
                    continue
                seen.add(frozenset((head, name)))
                eff = fitter.fit_one(dict(single.effects), name)
                prelim.append((float(fitter.evaluate([eff])[0][0]), eff, head))
        # the pairs that fit best are refined jointly (the others keep their one-dimensional fit)
        prelim.sort(key=lambda t: t[0])
        for rank, (sse_fit, eff, head) in enumerate(prelim):
            # a pair whose one-dimensional fit is not even half-way to a significant reduction is left as is
            if rank < 3 and sse_fit < chosen.sse_fit * (1.0 - 0.5 * s.min_improvement):
                eff = fitter.refine(eff)
            c = fitter.score(eff, chosen.sse_hold, base=(first,) if head == first else (head,))
            candidates.append(c)
            stage2.append(c)
        sig2 = [c for c in stage2 if c.significant]
        if sig2:
            pair = _pick(sig2)
            names2 = list(pair.effects)
            steps.append(
                f"second effect: {' + '.join(names2)} together "
                f"(held-out SSE -{100 * pair.rel_improvement:.1f} % "
                f"below {first} alone, p = {pair.p_value:.2g})"
            )
            chosen = pair
        else:
            steps.append(f"no second effect improves on {first} significantly")
    effects = dict(chosen.effects) if chosen is not None else {}
    # order the effects by selection, report
    y_ext, u_ext = sim.run([effects], want_u=True)
    y_nom, u_nom = sim.run([{}], want_u=True)
    y_ext, y_nom = y_ext[0], y_nom[0]
    hold = fitter.hold_mask
    fit_before = nrmse_fit(data.y[hold], y_nom[hold])
    fit_after = nrmse_fit(data.y[hold], y_ext[hold]) if effects else fit_before
    cause: str | list[str]
    if not effects:
        cause = "none"
    elif len(effects) == 1:
        cause = next(iter(effects))
    else:
        cause = list(effects)
    inp = data.input
    res_nom = residual_tests(data.y - y_nom, inp, s.max_lag, data.kind)
    res_ext = residual_tests(data.y - y_ext, inp, s.max_lag, data.kind)
    metrics = _metrics(data, sim, y_nom, y_ext, fitter, u_nom, u_ext)
    ext_loop, offset = extended_loop(nominal, effects, gain_in_plant=True)
    return Diagnosis(
        cause=cause,
        parameters={k: float(v) for k, v in effects.items()},
        fit_before=fit_before,
        fit_after=fit_after,
        candidates=candidates,
        residual_nominal=res_nom,
        residual_extended=res_ext,
        metrics=metrics,
        y_nominal=y_nom,
        y_extended=y_ext,
        u_nominal=None if u_nom is None else u_nom[0],
        u_extended=None if u_ext is None else u_ext[0],
        extended=ext_loop,
        offset=offset,
        hold_mask=hold,
        data=data,
        nominal=nominal,
        settings=s,
        steps=steps,
    )


def _pairs_without_single(
    fitter: Fitter,
    stage1: list[Candidate],
    names: list[str],
    ref0: float,
    s: DiagnosisSettings,
    candidates: list[Candidate],
) -> Candidate | None:
    """Look-ahead for two effects neither of which is significant alone (a dead zone plus a dead time in a
    loop: each alone explains part of the error but leaves a coloured residual, together they explain it).
    Pairs are grown from the ``beam`` singles that improved most, fitted and refined like stage 2, and
    tested against the nominal model with 2 parameters."""
    heads = [c for c in sorted(stage1, key=lambda c: c.sse_hold) if c.rel_improvement > 0][: s.beam]
    prelim: list[tuple[float, dict[str, float], str]] = []
    seen: set[frozenset[str]] = set()
    for single in heads:
        head = next(iter(single.effects))
        for name in names:
            if name == head or frozenset((head, name)) in seen:
                continue
            seen.add(frozenset((head, name)))
            eff = fitter.fit_one(dict(single.effects), name)
            prelim.append((float(fitter.evaluate([eff])[0][0]), eff, head))
    if not prelim:
        return None
    prelim.sort(key=lambda t: t[0])
    sse_fit0 = float(fitter.evaluate([{}])[0][0])
    pairs = []
    for rank, (sse_fit, eff, _head) in enumerate(prelim):
        if sse_fit >= sse_fit0 * (1.0 - s.min_improvement):
            break  # sorted: the rest improve the fit even less
        if rank < 3:
            eff = fitter.refine(eff)
        c = fitter.score(eff, ref0, base=(), k=2)
        candidates.append(c)
        pairs.append(c)
    sig = [c for c in pairs if c.significant]
    return _pick(sig) if sig else None


#: Tie-break among candidates that explain the held-out data equally well (held-out SSE within
#: :data:`TIE_TOLERANCE` of the best): the simpler, more common explanation first.
PARSIMONY = ("gain", "offset", "dead_time", "lag", "dead_zone", "saturation", "backlash", "quantization")
TIE_TOLERANCE = 0.02


def _pick(cands: list[Candidate]) -> Candidate:
    """The best significant candidate; among those within 2 % of the best held-out SSE, the most parsimonious
    (a gain error before an input quantizer that mimics it on a two-level input, ...)."""
    best = min(c.sse_hold for c in cands)
    close = [c for c in cands if c.sse_hold <= best * (1.0 + TIE_TOLERANCE)]

    def rank(c: Candidate) -> int:
        new = [k for k in c.effects if k not in c.base]
        return PARSIMONY.index(new[0]) if new and new[0] in PARSIMONY else len(PARSIMONY)

    return min(close, key=rank)


def _unidentifiable(data: Data, names: list[str]) -> list[str]:
    """Static input nonlinearities cannot be told from a gain error when an open-loop input takes at most two
    distinct levels (a single step, or a PRBS): then each maps every level to a scaled copy of itself."""
    if data.kind != "open" or data.u is None:
        return []
    levels = np.unique(np.round(data.u, 12))
    if levels.size > 2:
        return []
    return [n for n in ("backlash", "dead_zone", "saturation", "quantization") if n in names]


def _is_step_like(data: Data) -> bool:
    if data.kind == "closed":
        return True
    assert data.u is not None
    changes = np.flatnonzero(np.abs(np.diff(data.u)) > 0)
    return changes.size == 1 or (changes.size == 0 and data.u[0] != 0)


def _metrics(
    data: Data,
    sim: ModelSimulator,
    y_nom: np.ndarray,
    y_ext: np.ndarray,
    fitter: Fitter,
    u_nom: Any,
    u_ext: Any,
) -> dict[str, Any]:
    y = data.y
    out: dict[str, Any] = {}
    for label, mask in (
        ("all", np.ones(y.size, bool)),
        ("heldout", fitter.hold_mask),
        ("fit", fitter.fit_mask),
    ):
        out[label] = {
            "fit_nominal": _sanitize(nrmse_fit(y[mask], y_nom[mask])),
            "fit_extended": _sanitize(nrmse_fit(y[mask], y_ext[mask])),
            "rmse_nominal": float(np.sqrt(np.mean((y - y_nom)[mask] ** 2))),
            "rmse_extended": float(np.sqrt(np.mean((y - y_ext)[mask] ** 2))),
        }
    if _is_step_like(data):
        if data.kind == "closed":
            i0, amp = sim.step.index, sim.step.amplitude
        else:
            assert data.u is not None
            ch = np.flatnonzero(np.abs(np.diff(data.u)) > 0)
            i0 = int(ch[0]) + 1 if ch.size else 0
            amp = float(np.mean(y[-max(1, y.size // 20) :]))
        t0 = float(data.t[i0])
        tail = max(1, y.size // 20)
        yf_meas = float(np.mean(y[-tail:]))
        step = {
            "measured": _step_metrics(data.t, y, amp, t0, yf_meas),
            "nominal": _step_metrics(data.t, y_nom, amp, t0, None),
            "extended": _step_metrics(data.t, y_ext, amp, t0, None),
            "step_time": t0,
            "amplitude": amp,
        }
        out["step"] = step
    osc = _oscillation_metrics(data.t, y)
    if osc is not None:
        resid_rms = float(np.sqrt(np.mean((y - y_ext) ** 2)))
        if osc["amplitude"] > 3.0 * resid_rms or data.kind == "closed":
            out["oscillation"] = {
                "measured": osc,
                "nominal": _oscillation_metrics(data.t, y_nom),
                "extended": _oscillation_metrics(data.t, y_ext),
            }
    if data.kind == "closed" and data.u is not None and u_nom is not None and u_ext is not None:
        out["u"] = {
            "rmse_nominal": float(np.sqrt(np.mean((data.u - u_nom[0]) ** 2))),
            "rmse_extended": float(np.sqrt(np.mean((data.u - u_ext[0]) ** 2))),
        }
    return out


# --------------------------------------------------------------------------------------------------------
# re-tuning on the extended model
# --------------------------------------------------------------------------------------------------------


def _default_bounds(names: Sequence[str], theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gains in [0, 3 x nominal] (or [0, 3 x the largest gain] for a zero gain), orders within +-0.5."""
    gains = [abs(float(v)) for n, v in zip(names, theta, strict=True) if n not in ("lam", "mu")]
    top = max(gains) if gains and max(gains) > 0 else 1.0
    lo, hi = [], []
    for n, v in zip(names, theta, strict=True):
        if n in ("lam", "mu"):
            lo.append(max(0.0, float(v) - 0.5))
            hi.append(min(2.0, float(v) + 0.5) if float(v) + 0.5 > 1e-6 else 1.0)
        else:
            lo.append(0.0)
            hi.append(3.0 * abs(float(v)) if v != 0 else 3.0 * top)
    return np.array(lo), np.array(hi)


def retune_controller(
    diag: Diagnosis, out_dir: Path | None = None, name: str = "model"
) -> dict[str, Any] | None:
    """Re-tune the nominal controller on the extended model of a closed-loop record (see :func:`retune_on`),
    over the record's horizon after the reference step."""
    r = diag.settings.retune
    if not r.enabled or diag.data.kind != "closed" or not diag.parameters:
        return None
    d = diag.data
    step = reference_step(d)
    dt = d.dt / diag.settings.substeps
    T = r.t_final if r.t_final is not None else float(d.t[-1] - d.t[step.index])
    T = max(2 * dt, round(T / dt) * dt)
    sim = SimulationSettings(t_final=T, dt=dt, reference="step", amplitude=step.amplitude)
    return retune_on(diag.nominal, diag.extended, r, sim, out_dir, name)


@_one_blas_thread
def retune_on(
    nominal: Loop, extended: Loop, r: RetuneSettings, sim: SimulationSettings, out_dir: Path | None, name: str
) -> dict[str, Any] | None:
    """Re-tune the nominal controller's parameters on the extended model.

    Runs the tuning study (:func:`fopidlab.studies.tuning.run_tuning`, the ``study: tuning`` runner) on a
    config built from the extended loop and the step ``sim``: ``retune.algorithm`` (default PSO) minimising
    ``retune.cost`` (default ITAE), in ``retune.bounds`` (default: gains in [0, 3 x nominal], orders within
    +-0.5 of the nominal ones), its files under ``DIR/retune/``. The nominal parameters stay the incumbent:
    the result is never worse than keeping them. Returns both controllers' parameters, costs and predicted
    step characteristics on the extended (and the nominal) model. A step-characteristics cost (J_RT, ZLG)
    is minimised by the same population search directly, with set-point step specs (see the comment).
    """
    import pandas as pd

    from fopidlab.config import config_from_dict
    from fopidlab.studies.tuning import run_tuning
    from fopidlab.tuning.costs import get_cost

    ctrl = nominal.controller
    if not r.enabled or isinstance(ctrl, NoController):
        return None
    names = list(ctrl.param_names)
    theta0 = np.asarray(ctrl.theta(), dtype=float)
    lo, hi = _default_bounds(names, theta0)
    for i, n in enumerate(names):
        if n in r.bounds:
            lo[i], hi[i] = r.bounds[n]
    lo = np.minimum(lo, theta0)
    hi = np.maximum(hi, theta0)
    doc = {
        "name": f"{name}_retune",
        "study": "tuning",
        **loop_to_dict(extended),
        "simulation": {
            "t_final": sim.t_final,
            "dt": sim.dt,
            "reference": "step",
            "amplitude": sim.amplitude,
            "initial_output": sim.initial_output,
        },
        "tuning": {
            "optimizers": [r.algorithm],
            "costs": [{r.cost: {"penalty": 1e30}}],
            "repeats": r.repeats,
            "agents": r.agents,
            "iterations": r.iterations,
            "bounds": {"retune": {n: [float(a), float(b)] for n, a, b in zip(names, lo, hi, strict=True)}},
        },
    }
    try:
        cfg = config_from_dict(_jsonable(doc), None, default_name=f"{name}_retune")
        cost = get_cost(r.cost, penalty=1e30)
    except (ConfigError, KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"diagnose.retune: {exc}") from None
    loop = cfg.loop
    where: Path | None = None
    if cost.needs_specs:
        # A step-characteristics cost (J_RT, ZLG) is evaluated with yfinal = the set point (see _spec_of):
        # with the last sample instead, a loop that does not track "settles" at once and wins
        # (docs/reproduction.md). The tuning study's costs use the last sample, so it is not used for them.
        from fopidlab.studies.tuning import run_key, seed_of
        from fopidlab.tuning.optimizers import get_optimizer

        def f(th: np.ndarray) -> np.ndarray:
            out = simulate(loop, th, sim)
            return np.asarray(cost(out, _setpoint_specs(out, sim)), dtype=float)

        opt = get_optimizer(r.algorithm, n_agents=r.agents, n_iter=r.iterations)
        rngs = [
            np.random.default_rng(seed_of(run_key(study=f"{name}_retune", cost=r.cost, repeat=k)))
            for k in range(r.repeats)
        ]
        res = opt.minimize_many(f, lo, hi, rngs)
        import pandas as pd

        df = pd.DataFrame(
            [
                {"status": "ok", "best_cost": x.best_cost, **dict(zip(names, x.best_x, strict=True))}
                for x in res
            ]
        )
        c0 = float(f(theta0[None, :])[0])
    else:  # the tuning study's result; its files (and resumable parts) under DIR/retune/ when written
        where = Path(out_dir) / "retune" if out_dir is not None else None
        df = run_tuning(cfg, where, jobs=1, figures=False).results
    if not cost.needs_specs:
        c0 = float(np.asarray(cost(simulate(loop, theta0[None, :], sim)))[0])
    ok = df[df["status"] == "ok"]
    best = theta0.copy()
    if not ok.empty:
        row = ok.iloc[int(np.argmin(ok["best_cost"].to_numpy(float)))]
        cand = np.array([float(row[n]) for n in names])
        if float(row["best_cost"]) < c0:
            best = cand
    both = np.vstack([theta0, best])
    out_ext = simulate(loop, both, sim)
    costs = np.asarray(
        cost(out_ext, _setpoint_specs(out_ext, sim) if cost.needs_specs else None), dtype=float
    )
    out_nom = simulate(nominal, both, sim)

    def specs(out: Any, i: int) -> dict[str, float | None]:
        o, t = _spec_of(out, i, sim)
        return {"overshoot_pct": _sanitize(o), "settling_time": _sanitize(t)}

    return {
        "runner": "population search, set-point step specs" if cost.needs_specs else "tuning study",
        "cost": r.cost,
        "algorithm": r.algorithm,
        "agents": r.agents,
        "iterations": r.iterations,
        "repeats": r.repeats,
        "horizon": sim.t_final,
        "study_output": None if where is None else str(where),
        "parameters": names,
        "bounds": {n: [float(a), float(b)] for n, a, b in zip(names, lo, hi, strict=True)},
        "nominal_controller": {n: float(v) for n, v in zip(names, theta0, strict=True)},
        "retuned_controller": {n: float(v) for n, v in zip(names, best, strict=True)},
        "cost_nominal_controller": float(costs[0]) if costs[0] < 1e30 else None,
        "cost_retuned_controller": float(costs[1]) if costs[1] < 1e30 else None,
        "on_extended_model": {
            "nominal_controller": specs(out_ext, 0),
            "retuned_controller": specs(out_ext, 1),
        },
        "on_nominal_model": {
            "nominal_controller": specs(out_nom, 0),
            "retuned_controller": specs(out_nom, 1),
        },
    }


# --------------------------------------------------------------------------------------------------------
# export
# --------------------------------------------------------------------------------------------------------


def _plain(v: Any) -> Any:
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, list):
        return [_plain(x) for x in v]
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v) if f.init}
    return v


def loop_to_dict(loop: Loop) -> dict[str, Any]:
    """The loop as config-schema sections (``plant``, ``nonlinearity``, ``controller``), loadable again."""
    p = loop.plant
    plant = {"type": p.type_name}
    for f in dataclasses.fields(p):  # type: ignore[arg-type]
        if f.init:
            plant[f.name] = _plain(getattr(p, f.name))
    out: dict[str, Any] = {"plant": plant}
    if loop.nonlinearities:
        out["nonlinearity"] = [{k: _plain(v) for k, v in nl.to_dict().items()} for nl in loop.nonlinearities]
    c = loop.controller
    if not isinstance(c, NoController):
        ctrl = {"type": c.type_name}
        for f in dataclasses.fields(c):  # type: ignore[arg-type]
            if f.init:
                ctrl[f.name] = _plain(getattr(c, f.name))
        out["controller"] = ctrl
    return out


def extended_model_document(diag: Diagnosis, name: str) -> dict[str, Any]:
    """``extended_model.yaml``'s content: the extended loop and a simulation section matching the record."""
    d = diag.data
    doc: dict[str, Any] = {"name": f"{name}_extended"}
    effects = ", ".join(f"{k} = {v:.6g}" for k, v in diag.parameters.items()) or "none"
    desc = f"nominal model of {name} extended by fopidlab diagnose ({effects})"
    if diag.offset:
        desc += f"; the measured output carries an offset of {diag.offset:.6g} (not part of the loop)"
    doc["description"] = desc
    doc["study"] = "simulate"
    doc.update(loop_to_dict(diag.extended))
    if d.kind == "closed":
        st = reference_step(d)
        dt = d.dt / diag.settings.substeps
        doc["simulation"] = {
            "t_final": float(d.t[-1] - d.t[st.index]),
            "dt": dt,
            "reference": "step",
            "amplitude": st.amplitude,
        }
    else:
        doc["simulation"] = {"t_final": float(d.t[-1]), "dt": d.dt / diag.settings.substeps}
    return doc


# --------------------------------------------------------------------------------------------------------
# outputs: diagnosis.json, report.md, figures
# --------------------------------------------------------------------------------------------------------


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, Path):
        return str(v)
    return v


def diagnosis_summary(diag: Diagnosis, name: str) -> dict[str, Any]:
    d = diag.data
    return {
        "study": "diagnose",
        "name": name,
        "cause": diag.cause,
        "parameters": diag.parameters,
        "fit_before": diag.fit_before,
        "fit_after": diag.fit_after,
        "gain": diag.gain,
        "output_offset": diag.offset,
        "candidates": [c.to_dict() for c in diag.candidates],
        "residual_tests": {"nominal": diag.residual_nominal, "extended": diag.residual_extended},
        "metrics": diag.metrics,
        "selection": diag.steps,
        "retune": diag.retune,
        "data": {
            "source": d.source,
            "kind": d.kind,
            "samples": d.n,
            "dt": d.dt,
            "duration": float(d.t[-1]),
            "y_offset": d.y_offset,
            "u_offset": d.u_offset,
            "time_jitter": d.jitter,
            "resampled": d.resampled,
            "outliers_replaced": d.outliers,
            "heldout_samples": int(diag.hold_mask.sum()),
        },
        "settings": {
            "hold": diag.settings.hold,
            "split": diag.settings.split,
            "blocks": diag.settings.blocks,
            "alpha": diag.settings.alpha,
            "min_improvement": diag.settings.min_improvement,
            "max_effects": diag.settings.max_effects,
            "substeps": diag.settings.substeps,
            "extensions": list(diag.settings.extensions or EXTENSIONS),
        },
        "nominal_model": loop_to_dict(diag.nominal),
        "extended_model": loop_to_dict(diag.extended),
    }


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade(ax: Any, t: np.ndarray, mask: np.ndarray) -> None:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t[a], t[min(b, t.size - 1)], color="0.92", lw=0)


def plot_compare(diag: Diagnosis, path: Path, title: str) -> None:
    plt = _plt()
    d = diag.data
    fig, (ax1, ax2) = plt.subplots(
        2, 1, sharex=True, figsize=(9, 6.5), constrained_layout=True, gridspec_kw={"height_ratios": [2.2, 1]}
    )
    _shade(ax1, d.t, diag.hold_mask)
    y0 = d.y_offset
    ax1.plot(d.t, d.y + y0, color="0.2", lw=0.8, label="measured")
    ax1.plot(d.t, diag.y_nominal + y0, lw=1.3, label=f"nominal (held-out fit {diag.fit_before:.1f} %)")
    if diag.parameters:
        ax1.plot(
            d.t,
            diag.y_extended + y0,
            lw=1.3,
            ls="--",
            label=f"extended: {_cause_text(diag)} (fit {diag.fit_after:.1f} %)",
        )
    ax1.set_ylabel("y")
    ax1.set_title(title + "  (shaded: held-out samples)")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(True, alpha=0.3)
    if d.kind == "open":
        assert d.u is not None
        ax2.step(d.t, d.u + d.u_offset, where="post", lw=1, label="u (measured input)")
    else:
        assert d.r is not None
        ax2.plot(d.t, d.r + y0, "k--", lw=1, label="r")
        if d.u is not None:
            ax2.plot(d.t, d.u + d.u_offset, lw=0.8, label="u measured")
        if diag.u_nominal is not None:
            ax2.plot(d.t, diag.u_nominal + d.u_offset, lw=0.8, label="u nominal")
    ax2.set_xlabel("t [s]")
    ax2.legend(loc="best", fontsize=8)
    ax2.grid(True, alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_residuals(diag: Diagnosis, path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(9, 6), constrained_layout=True, sharey="row")
    for j, (label, rt) in enumerate(
        (("nominal", diag.residual_nominal), ("extended", diag.residual_extended))
    ):
        b = rt["bound_99"]
        K = rt["max_lag"]
        ax = axes[0, j]
        ax.stem(np.arange(1, K + 1), rt["autocorrelation"][1:], basefmt=" ")
        ax.axhspan(-b, b, color="tab:blue", alpha=0.12)
        ax.set_title(f"{label}: residual autocorrelation")
        ax.grid(True, alpha=0.3)
        ax = axes[1, j]
        ax.stem(rt["cross_correlation_lags"], rt["cross_correlation"], basefmt=" ")
        ax.axhspan(-b, b, color="tab:blue", alpha=0.12)
        ax.set_title(f"{label}: cross-correlation with the input (99 % band)")
        ax.set_xlabel("lag [samples]")
        ax.grid(True, alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_candidates(diag: Diagnosis, path: Path) -> None:
    plt = _plt()
    first = [c for c in diag.candidates if not c.base]
    labels = [c.to_dict()["extension"][0] for c in first]
    fits = [c.fit_hold if math.isfinite(c.fit_hold) else np.nan for c in first]
    colors = ["tab:green" if c.significant else "tab:gray" for c in first]
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    ax.barh(labels, fits, color=colors)
    ax.axvline(diag.fit_before, color="k", ls="--", lw=1, label=f"nominal {diag.fit_before:.1f} %")
    lo = np.nanmin([*fits, diag.fit_before])
    ax.set_xlim(max(-100.0, lo - 0.1 * (100 - lo) - 1), 100)
    ax.set_xlabel("held-out fit [%] (green: significant)")
    ax.legend(loc="lower left", fontsize=8)
    ax.grid(True, axis="x", alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _cause_text(diag: Diagnosis) -> str:
    if not diag.parameters:
        return "none"
    return " + ".join(f"{k} {_fmt_param(k, v)}" for k, v in diag.parameters.items())


def _fmt_param(name: str, v: float) -> str:
    if name in ("dead_time", "lag"):
        return f"{v:.4g} s"
    if name == "gain":
        return f"x{v:.4g}"
    return f"{v:.4g}"


def _g(v: Any, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def report_markdown(diag: Diagnosis, summary: dict[str, Any], name: str) -> str:
    d = diag.data
    L: list[str] = [f"# Model-discrepancy diagnosis: {name}", ""]
    L.append(
        f"Data: `{d.source}`, {d.n} samples every {d.dt:.6g} s ({d.t[-1]:.6g} s), "
        f"{'open loop (the measured input drives the model)' if d.kind == 'open' else 'closed loop (the model' + chr(39) + 's controller closes the loop on the measured reference)'}; "  # noqa: E501
        f"output offset {d.y_offset:.6g} removed, input offset {d.u_offset:.6g}"
        + (f"; {d.outliers} output dropouts replaced by the running median" if d.outliers else "")
        + ". "
        f"Fit on alternate blocks, scored on the other {int(diag.hold_mask.sum())} samples (held out)."
    )
    L.append("")
    L.append("## Finding")
    L.append("")
    if not diag.parameters:
        L.append(
            "**Cause: none.** No extension of the catalogue improves the held-out fit "
            "significantly: the nominal "
            f"model explains the record up to noise (held-out fit {diag.fit_before:.2f} %)."
        )
    else:
        parts = [f"{k} ({EXTENSIONS[k].label} = {_fmt_param(k, v)})" for k, v in diag.parameters.items()]
        L.append(f"**Cause: {' and '.join(parts)}.**")
        L.append("")
        for k in diag.parameters:
            L.append(f"- {k}: {EXTENSIONS[k].description}.")
        L.append("")
        L.append(
            f"Held-out fit (NRMSE, as MATLAB's `compare`): {diag.fit_before:.2f} % nominal -> "
            f"{diag.fit_after:.2f} % "
            f"extended, a gain of {diag.gain:+.2f} points."
        )
    L.append("")
    for line in diag.steps:
        L.append(f"- {line}")
    L.append("")
    L.append("## What the nominal simulation gets wrong")
    L.append("")
    m = diag.metrics
    L.append("| samples | fit nominal [%] | fit extended [%] | RMSE nominal | RMSE extended |")
    L.append("|---|---|---|---|---|")
    for key in ("fit", "heldout", "all"):
        r = m[key]
        L.append(
            f"| {key} | {_g(r['fit_nominal'])} | {_g(r['fit_extended'])} | {_g(r['rmse_nominal'])} | "
            f"{_g(r['rmse_extended'])} |"
        )
    if "step" in m:
        st = m["step"]
        L.append("")
        L.append("| step response | overshoot [%] | rise time [s] | settling time (2 %) [s] |")
        L.append("|---|---|---|---|")
        for key in ("measured", "nominal", "extended"):
            r = st[key]
            L.append(
                f"| {key} | {_g(r['overshoot_pct'])} | {_g(r['rise_time'])} | {_g(r['settling_time'])} |"
            )
    if "oscillation" in m:
        L.append("")
        L.append("| steady oscillation | amplitude | frequency [rad/s] |")
        L.append("|---|---|---|")
        for key in ("measured", "nominal", "extended"):
            r = m["oscillation"][key]
            L.append(
                f"| {key} | {_g(r['amplitude']) if r else 'none'} | {_g(r['frequency']) if r else 'none'} |"
            )
    L.append("")
    L.append("## Residual analysis (as MATLAB's `resid`)")
    L.append("")
    for label, rt in (("nominal", diag.residual_nominal), ("extended", diag.residual_extended)):
        L.append(
            f"- {label} model: autocorrelation outside the 99 % band (+-{rt['bound_99']:.3g}) at "
            f"{len(rt['autocorrelation_outside'])} of {rt['max_lag']} lags; "
            f"cross-correlation with the input at "
            f"{len(rt['cross_correlation_outside'])} of {2 * rt['max_lag'] + 1} lags."
        )
        for h in rt["suggestions"]:
            L.append(f"  - {h}")
    L.append("")
    L.append("## Candidates (each fitted on the fit blocks, scored on the held-out blocks)")
    L.append("")
    L.append(
        "| extension | on top of | parameter(s) | held-out fit [%] | SSE reduction | p-value | significant |"
    )
    L.append("|---|---|---|---|---|---|---|")
    for c in diag.candidates:
        dct = c.to_dict()
        params = ", ".join(f"{k} = {_g(v)}" for k, v in dct["parameters"].items())
        red = f"{100 * c.rel_improvement:.1f} %" if math.isfinite(c.rel_improvement) else "n/a"
        L.append(
            f"| {', '.join(dct['extension'])} | {', '.join(dct['on_top_of']) or '-'} | {params} | "
            f"{_g(c.fit_hold)} | {red} | {_g(c.p_value, 2)} | {'yes' if c.significant else 'no'} |"
        )
    if diag.retune:
        rt = diag.retune
        L.append("")
        L.append("## Controller re-tuned on the extended model")
        L.append("")
        L.append(
            f"{rt['runner'].capitalize()} ({rt['algorithm']}, {rt['agents']} agents x "
            f"{rt['iterations']} iterations x "
            f"{rt['repeats']} run(s)) minimising {rt['cost']} of the extended model's step response over "
            f"{rt['horizon']:.6g} s."
        )
        L.append("")
        L.append("| controller | " + " | ".join(rt["parameters"]) + " | overshoot [%] | settling [s] |")
        L.append("|---|" + "---|" * (len(rt["parameters"]) + 2))
        for key in ("nominal_controller", "retuned_controller"):
            vals = " | ".join(_g(rt[key][p], 5) for p in rt["parameters"])
            sp = rt["on_extended_model"][key]
            L.append(
                f"| {key.replace('_', ' ')} | {vals} | "
                f"{_g(sp['overshoot_pct'])} | {_g(sp['settling_time'])} |"
            )
        L.append("")
        L.append("(overshoot and settling time predicted on the extended model)")
    L.append("")
    L.append(
        "Files: `diagnosis.json`, `extended_model.yaml`, `compare.png`, `residuals.png`, `candidates.png`."
    )
    return "\n".join(L) + "\n"


def write_outputs(diag: Diagnosis, out_dir: Path, name: str) -> dict[str, Any]:
    """Write diagnosis.json, extended_model.yaml, report.md and the figures; return the summary."""
    import yaml

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = diagnosis_summary(diag, name)
    files = {
        k: out_dir / v
        for k, v in (
            ("json", "diagnosis.json"),
            ("yaml", "extended_model.yaml"),
            ("report", "report.md"),
            ("compare", "compare.png"),
            ("residuals", "residuals.png"),
            ("candidates", "candidates.png"),
        )
    }
    summary["files"] = [str(p) for p in files.values()]
    doc = extended_model_document(diag, name)
    header = (
        f"# Extended model written by `fopidlab diagnose` from {diag.data.source}.\n"
        f"# Cause: {diag.cause}; parameters: {json.dumps(_jsonable(diag.parameters))}.\n"
        f"# Held-out fit {diag.fit_before:.2f} % -> {diag.fit_after:.2f} %.\n"
    )
    if diag.offset:
        header += f"# Output offset {diag.offset:.6g}: a measurement bias, not part of the loop below.\n"
    files["yaml"].write_text(header + yaml.safe_dump(_jsonable(doc), sort_keys=False))
    files["json"].write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    files["report"].write_text(report_markdown(diag, summary, name))
    plot_compare(diag, files["compare"], name)
    plot_residuals(diag, files["residuals"])
    plot_candidates(diag, files["candidates"])
    return _jsonable(summary)


# --------------------------------------------------------------------------------------------------------
# entry points
# --------------------------------------------------------------------------------------------------------

MODEL_KEYS = ("name", "description", "study", "plant", "nonlinearity", "controller", "simulation", "diagnose")


def load_model(path: str | Path) -> tuple[Loop, DiagnosisSettings, str]:
    """MODEL.yaml -> (nominal loop, diagnose settings, name): the config schema's plant / nonlinearity /
    controller, plus an optional ``diagnose`` section (columns, offsets, options)."""
    from fopidlab.config import _locate, loop_from_dict, parse_yaml

    p = Path(path)
    label = str(path)
    if not p.exists():
        raise ConfigError(f"{label}: no such model file")
    if p.is_dir():
        raise ConfigError(f"{label}: is a directory, not a model file")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{label}: cannot be read ({exc})") from None
    doc = parse_yaml(text, label)
    if not isinstance(doc, dict):
        raise ConfigError(f"{label}: expected a mapping with at least a 'plant' section")
    for key in doc:
        if key not in MODEL_KEYS:
            raise ConfigError(
                _locate(
                    f"{key}: unknown top-level key for a model (allowed: {', '.join(MODEL_KEYS)})", doc, label
                )
            )
    loop = loop_from_dict(doc, label)
    try:
        settings = parse_diagnose_section(doc.get("diagnose"))
    except ConfigError as exc:
        raise ConfigError(_locate(str(exc), doc, label)) from None
    name = doc.get("name", p.stem)
    return loop, settings, str(name)


def resolve_data_path(data: str | Path, base: Path | None) -> Path:
    """A data path as given (absolute, or relative to the working directory), else relative to ``base`` (the
    config's folder)."""
    p = Path(data)
    if p.is_absolute() or p.exists() or base is None:
        return p
    alt = base / p
    return alt if alt.exists() else p


@_one_blas_thread
def run_diagnosis(
    nominal: Loop,
    settings: DiagnosisSettings,
    data_path: str | Path,
    out_dir: str | Path,
    name: str,
    *,
    quick: bool = False,
) -> dict[str, Any]:
    """Load the record, diagnose, re-tune (closed loop with a controller), write every output."""
    kind = "open" if isinstance(nominal.controller, NoController) else "closed"
    s = copy.deepcopy(settings)
    if quick:
        s.grid = min(s.grid, 17)
        s.retune.agents = min(s.retune.agents, 6)
        s.retune.iterations = min(s.retune.iterations, 5)
    data = load_data(data_path, kind, s)
    diag = diagnose(nominal, data, s)
    diag.retune = retune_controller(diag, Path(out_dir), name)
    return write_outputs(diag, Path(out_dir), name)


def compact_summary(summary: dict[str, Any]) -> dict[str, Any]:
    """The headline of a diagnosis (what ``fopidlab run`` prints; the full record is diagnosis.json)."""
    out: dict[str, Any] = {
        "study": "diagnose",
        "name": summary["name"],
        "cause": summary["cause"] if isinstance(summary["cause"], str) else " + ".join(summary["cause"]),
        "parameters": summary["parameters"],
        "fit_before": summary["fit_before"],
        "fit_after": summary["fit_after"],
        "gain": summary["gain"],
    }
    if summary.get("mode") == "spec_match":
        out.pop("fit_before"), out.pop("fit_after"), out.pop("gain")
        b = summary["best"] or {}
        out["target"] = summary["target"]
        out["nominal"] = summary["nominal"]
        out["extended"] = {"overshoot_pct": b.get("overshoot_pct"), "settling_time": b.get("settling_time")}
    rt = summary.get("retune")
    if rt:
        out["retuned_controller"] = rt["retuned_controller"]
        out["retuned_on_extended"] = rt["on_extended_model"]["retuned_controller"]
    out["files"] = ", ".join(summary["files"])
    return out


def format_summary(summary: dict[str, Any]) -> list[str]:
    """Human-readable lines for a diagnosis summary (the CLI prints them)."""
    cause = summary["cause"]
    cause_txt = cause if isinstance(cause, str) else " + ".join(cause)
    d = summary["data"]
    lines = [
        f"{summary['name']}: {d['kind']}-loop record {d['source']} "
        f"({d['samples']} samples, dt {_g(d['dt'])} s)",
        f"  cause: {cause_txt}"
        + (
            f" ({', '.join(f'{k} = {_g(v, 5)}' for k, v in summary['parameters'].items())})"
            if summary["parameters"]
            else ""
        ),
        f"  held-out fit {_g(summary['fit_before'], 5)} % -> {_g(summary['fit_after'], 5)} % "
        f"(gain {_g(summary['gain'], 4)} points)",
    ]
    st = summary["metrics"].get("step")
    if st:
        parts = []
        for key in ("measured", "nominal", "extended"):
            r = st[key]
            parts.append(f"{key} {_g(r['overshoot_pct'])} % / {_g(r['settling_time'])} s")
        lines.append("  overshoot / settling: " + "; ".join(parts))
    for s in summary["selection"]:
        lines.append(f"  {s}")
    rt = summary.get("retune")
    if rt:
        sp0 = rt["on_extended_model"]["nominal_controller"]
        sp1 = rt["on_extended_model"]["retuned_controller"]
        gains = ", ".join(f"{k} = {_g(v, 5)}" for k, v in rt["retuned_controller"].items())
        lines.append(
            f"  re-tuned on the extended model ({rt['algorithm']}, {rt['cost']}): {gains}; "
            f"predicted overshoot "
            f"{_g(sp0['overshoot_pct'])} -> {_g(sp1['overshoot_pct'])} %"
            f", settling {_g(sp0['settling_time'])} -> "
            f"{_g(sp1['settling_time'])} s"
        )
    lines.append(f"  wrote {', '.join(summary['files'])}")
    return lines


# --------------------------------------------------------------------------------------------------------
# spec matching: which effect reproduces published step characteristics (no record available)
# --------------------------------------------------------------------------------------------------------


def _spec_of(out: Any, i: int, settings: SimulationSettings) -> tuple[float, float]:
    """(overshoot %, 2 % settling time) of candidate ``i``: MATLAB ``stepinfo(y, t, yfinal)`` with
    ``yfinal`` =
    the set point (integral action makes it the steady state; a quantizer's limit cycle makes the last sample
    a poor stand-in) and MATLAB's default ``yinit = 0`` -- the convention with which the reproduction
    (docs/reproduction.md) matches Sousa & Barreto's Table I."""
    if out.status[i] != 0:
        return math.nan, math.nan
    sp = _setpoint_specs(out, settings)
    return float(sp.overshoot_pct[i]), float(sp.settling_time[i])


def _setpoint_specs(out: Any, settings: SimulationSettings) -> Any:
    target = settings.r
    sp = step_info(
        out.t_rec, out.y_rec, y_final=target, reference=target, peak=out.y_peak, peak_time=out.t_peak
    )
    sp.steady_state_error = target - out.y_rec[:, -1]
    return sp


def _spec_distance(os_: float, ts: float, target: SpecTarget) -> float:
    if not (math.isfinite(os_) and math.isfinite(ts)):
        return math.inf
    return math.hypot(
        (os_ - target.overshoot_pct) / max(target.overshoot_pct, 1e-9),
        (ts - target.settling_time) / target.settling_time,
    )


def _spec_eval(
    nominal: Loop, effects: list[dict[str, float]], settings: SimulationSettings
) -> list[tuple[float, float]]:
    """Step characteristics of each effect set (one simulation per plant variant, nonlinearities batched)."""
    loops = [extended_loop(nominal, e, gain_in_plant=False)[0] for e in effects]
    out_specs: list[tuple[float, float]] = [(math.nan, math.nan)] * len(loops)
    groups: dict[tuple, list[int]] = {}
    for i, lp in enumerate(loops):
        groups.setdefault((_plant_key(lp.plant), tuple(nl.code for nl in lp.nonlinearities)), []).append(i)
    for idx in groups.values():
        lp = loops[idx[0]]
        S = len(lp.nonlinearities)
        nl_params = None
        if S:
            nl_params = np.zeros((S, len(idx), N_PARAMS))
            for j, i in enumerate(idx):
                for s_, nl in enumerate(loops[i].nonlinearities):
                    nl_params[s_, j] = nl.params()
        thetas = np.repeat(lp.controller.theta()[None, :], len(idx), axis=0)
        out = simulate(lp, thetas, settings, nl_params=nl_params)
        for j, i in enumerate(idx):
            out_specs[i] = _spec_of(out, j, settings)
    return out_specs


@_one_blas_thread
def match_step_specs(nominal: Loop, settings: SimulationSettings, target: SpecTarget) -> dict[str, Any]:
    """Which effect (and size) makes the nominal loop's step response show the measured overshoot and
    settling time? Every extension in ``target.extensions`` is scanned over its range (a grid, then two
    zooms around the closest point; distance = the relative errors of both numbers, in quadrature), and
    every pair in ``target.pairs`` on a coarse 2-D grid with a local zoom. Returns the scans and the best
    single effect and pair."""
    if isinstance(nominal.plant, ArxPlant):
        num, den = nominal.plant.transfer_function()
        nominal = Loop(
            TransferFunctionPlant(
                num=[float(c) for c in num], den=[float(c) for c in den], delay=nominal.plant.delay
            ),
            nominal.controller,
            list(nominal.nonlinearities),
        )
    s = copy.copy(settings)
    s.t_final = max(s.t_final, 2.0 * target.settling_time)
    s.t_final = round(s.t_final / s.dt) * s.dt
    base = simulate(nominal, None, s, full=True)
    os0, ts0 = _spec_of(base, 0, s)
    u = base.u_rec[0] if base.u_rec is not None else np.ones(1)
    mag = np.abs(u[np.isfinite(u)])
    u_scale = float(np.percentile(mag, 99.5)) if mag.size and np.percentile(mag, 99.5) > 0 else 1.0
    h = float(getattr(nominal.controller, "T", s.dt))
    ctx = Context(dt=h, T=s.t_final, u_scale=u_scale)
    scans: dict[str, Any] = {}
    singles = []
    for name in target.extensions:
        ext = EXTENSIONS[name]
        grid = np.sort(np.unique(ext.grid(ctx, target.grid)))
        if name == "gain":
            grid = np.sort(np.unique(np.concatenate([grid, np.linspace(0.5, 2.0, target.grid)])))
        pts: list[tuple[float, float, float, float]] = []

        def run(vals: np.ndarray, name: str = name, pts: list = pts) -> None:
            sp = _spec_eval(nominal, [{name: float(v)} for v in vals], s)
            for v, (o, t_) in zip(vals, sp, strict=True):
                pts.append((float(v), o, t_, _spec_distance(o, t_, target)))

        run(grid)
        for _ in range(2):
            best = min(pts, key=lambda p: p[3])
            g = np.sort(np.unique([p[0] for p in pts]))
            i = int(np.argmin(np.abs(g - best[0])))
            a, b = g[max(i - 1, 0)], g[min(i + 1, g.size - 1)]
            if b > a:
                run(np.linspace(a, b, 11)[1:-1])
        pts.sort()
        best = min(pts, key=lambda p: p[3])
        scans[name] = [
            {
                "value": p[0],
                "overshoot_pct": _sanitize(p[1]),
                "settling_time": _sanitize(p[2]),
                "distance": _sanitize(p[3]),
            }
            for p in pts
        ]
        singles.append(
            {
                "effects": {name: best[0]},
                "overshoot_pct": best[1],
                "settling_time": best[2],
                "distance": best[3],
            }
        )
    pairs = []
    for a_name, b_name in target.pairs:
        n2 = max(11, target.grid // 2)
        ga = np.sort(np.unique(EXTENSIONS[a_name].grid(ctx, n2)))
        gb = np.sort(np.unique(EXTENSIONS[b_name].grid(ctx, n2)))
        if "gain" in (a_name, b_name):  # the gain's geometric grid is coarse near 1
            g = np.sort(
                np.unique(np.concatenate([EXTENSIONS["gain"].grid(ctx, n2), np.linspace(0.5, 2.0, n2)]))
            )
            ga, gb = (g, gb) if a_name == "gain" else (ga, g)
        combos = [{a_name: float(x), b_name: float(y)} for x in ga for y in gb]
        sp = _spec_eval(nominal, combos, s)
        res = [(c, o, t_, _spec_distance(o, t_, target)) for c, (o, t_) in zip(combos, sp, strict=True)]
        for _ in range(3):
            c0 = min(res, key=lambda r: r[3])[0]
            loc = []
            for g, nm in ((ga, a_name), (gb, b_name)):
                i = int(np.argmin(np.abs(g - c0[nm])))
                loc.append(np.linspace(g[max(i - 1, 0)], g[min(i + 1, g.size - 1)], 7))
            ga, gb = loc
            combos = [{a_name: float(x), b_name: float(y)} for x in ga for y in gb]
            sp = _spec_eval(nominal, combos, s)
            res += [(c, o, t_, _spec_distance(o, t_, target)) for c, (o, t_) in zip(combos, sp, strict=True)]
        c, o, t_, d = min(res, key=lambda r: r[3])
        pairs.append({"effects": c, "overshoot_pct": o, "settling_time": t_, "distance": d})
    everything = singles + pairs
    best = min(everything, key=lambda r: r["distance"]) if everything else None
    return {
        "target": {"overshoot_pct": target.overshoot_pct, "settling_time": target.settling_time},
        "nominal": {"overshoot_pct": _sanitize(os0), "settling_time": _sanitize(ts0)},
        "horizon": s.t_final,
        "singles": [_jsonable(x) for x in singles],
        "pairs": [_jsonable(x) for x in pairs],
        "best": _jsonable(best),
        "scans": scans,
        "settings": s,
    }


def _spec_names(effects: dict[str, float]) -> str | list[str]:
    if not effects:
        return "none"
    return next(iter(effects)) if len(effects) == 1 else list(effects)


@_one_blas_thread
def run_spec_match(
    nominal: Loop,
    sim: SimulationSettings,
    settings: DiagnosisSettings,
    out_dir: str | Path,
    name: str,
    *,
    quick: bool = False,
) -> dict[str, Any]:
    """``diagnose.target`` without a record: which extension reproduces the measured overshoot and settling
    time (:func:`match_step_specs`), the extended model, and the controller re-tuned on it. Writes
    diagnosis.json, report.md, extended_model.yaml, spec_match.png, scans.png (and retune/)."""
    import yaml

    assert settings.target is not None
    target = copy.deepcopy(settings.target)
    r = copy.deepcopy(settings.retune)
    if quick:
        target.grid = min(target.grid, 17)
        r.agents, r.iterations = min(r.agents, 6), min(r.iterations, 5)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    res = match_step_specs(nominal, sim, target)
    s = res.pop("settings")
    best = res["best"]
    effects = dict(best["effects"]) if best else {}
    extended, _ = extended_loop(nominal, effects)
    retune = retune_on(nominal, extended, r, s, out_dir, name) if effects else None
    summary: dict[str, Any] = {
        "study": "diagnose",
        "mode": "spec_match",
        "name": name,
        "cause": _spec_names(effects),
        "parameters": effects,
        "fit_before": None,
        "fit_after": None,
        "gain": None,
        **res,
        "candidates": res["singles"] + res["pairs"],
        "residual_tests": None,
        "retune": retune,
        "nominal_model": loop_to_dict(nominal),
        "extended_model": loop_to_dict(extended),
    }
    files = [
        out_dir / n
        for n in ("diagnosis.json", "report.md", "extended_model.yaml", "spec_match.png", "scans.png")
    ]
    summary["files"] = [str(p) for p in files]
    doc = {
        "name": f"{name}_extended",
        "description": f"{name}: nominal loop extended by {effects}",
        "study": "simulate",
        **loop_to_dict(extended),
        "simulation": {
            "t_final": s.t_final,
            "dt": s.dt,
            "reference": "step",
            "amplitude": s.amplitude,
            "initial_output": s.initial_output,
        },
    }
    files[2].write_text(
        f"# Extended model written by `fopidlab diagnose` (spec matching): {effects}\n"
        + yaml.safe_dump(_jsonable(doc), sort_keys=False)
    )
    files[0].write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    files[1].write_text(_spec_report(summary, name))
    _plot_spec_match(nominal, extended, retune, s, files[3], name)
    _plot_scans(res, files[4])
    return _jsonable(summary)


def _spec_report(summary: dict[str, Any], name: str) -> str:
    t, n, b = summary["target"], summary["nominal"], summary["best"]
    L = [f"# Which effect reproduces the measured step response: {name}", ""]
    L.append(
        f"Measured: overshoot {_g(t['overshoot_pct'])} %, settling time {_g(t['settling_time'])} s. "
        f"Nominal model: {_g(n['overshoot_pct'])} %, {_g(n['settling_time'])} s (horizon "
        f"{_g(summary['horizon'])} s; 2 % band around the set point, MATLAB stepinfo)."
    )
    L.append("")
    L.append("| extension | parameter(s) | overshoot [%] | settling [s] | distance |")
    L.append("|---|---|---|---|---|")
    for c in summary["candidates"]:
        params = ", ".join(f"{k} = {_g(v, 5)}" for k, v in c["effects"].items())
        L.append(
            f"| {' + '.join(c['effects'])} | {params} | {_g(c['overshoot_pct'])} "
            f"| {_g(c['settling_time'])} | "
            f"{_g(c['distance'], 3)} |"
        )
    L.append("")
    L.append(
        "distance = sqrt((overshoot error / measured overshoot)^2 + (settling error / measured settling)^2)"
    )
    if b:
        L.append("")
        L.append(
            f"**Closest: {' + '.join(f'{k} = {_g(v, 5)}' for k, v in b['effects'].items())}** "
            f"({_g(b['overshoot_pct'])} %, {_g(b['settling_time'])} s)."
        )
    rt = summary.get("retune")
    if rt:
        e0, e1 = rt["on_extended_model"]["nominal_controller"], rt["on_extended_model"]["retuned_controller"]
        L.append("")
        L.append(
            f"Re-tuned on the extended model ({rt['runner']}, {rt['algorithm']}, {rt['agents']} x "
            f"{rt['iterations']}, {rt['cost']}): "
            + ", ".join(f"{k} = {_g(v, 5)}" for k, v in rt["retuned_controller"].items())
            + f"; predicted overshoot {_g(e0['overshoot_pct'])} -> {_g(e1['overshoot_pct'])} %, settling "
            f"{_g(e0['settling_time'])} -> {_g(e1['settling_time'])} s."
        )
    return "\n".join(L) + "\n"


def _plot_spec_match(
    nominal: Loop, extended: Loop, retune: dict | None, s: SimulationSettings, path: Path, title: str
) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 5), constrained_layout=True)
    out = simulate(nominal, None, s, full=True)
    ax.plot(out.t_rec, out.y_rec[0], lw=1.2, label="nominal model, nominal controller")
    out = simulate(extended, None, s, full=True)
    ax.plot(out.t_rec, out.y_rec[0], lw=1.2, label="extended model, nominal controller")
    if retune:
        th = np.array([list(retune["retuned_controller"].values())])
        out = simulate(extended, th, s, full=True)
        ax.plot(out.t_rec, out.y_rec[0], lw=1.2, ls="--", label="extended model, re-tuned controller")
    ax.axhline(s.r, color="k", lw=0.8, ls=":")
    ax.axhspan(
        s.r - 0.02 * abs(s.r - s.initial_output), s.r + 0.02 * abs(s.r - s.initial_output), color="0.9", lw=0
    )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("y")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_scans(res: dict[str, Any], path: Path) -> None:
    plt = _plt()
    names = list(res["scans"])
    fig, axes = plt.subplots(
        2, max(1, len(names)), figsize=(4 * max(1, len(names)), 6), constrained_layout=True, squeeze=False
    )
    t = res["target"]
    for j, nme in enumerate(names):
        pts = res["scans"][nme]
        x = np.array([p["value"] for p in pts])
        os_ = np.array([np.nan if p["overshoot_pct"] is None else p["overshoot_pct"] for p in pts])
        ts = np.array([np.nan if p["settling_time"] is None else p["settling_time"] for p in pts])
        axes[0, j].plot(x, os_, ".-", lw=0.8)
        axes[0, j].axhline(t["overshoot_pct"], color="r", ls="--", lw=0.8)
        axes[0, j].set_title(nme)
        axes[0, j].set_ylabel("overshoot [%]")
        axes[1, j].plot(x, ts, ".-", lw=0.8)
        axes[1, j].axhline(t["settling_time"], color="r", ls="--", lw=0.8)
        axes[1, j].set_ylabel("settling time [s]")
        axes[1, j].set_xlabel(EXTENSIONS[nme].label)
        for ax in axes[:, j]:
            ax.grid(True, alpha=0.3)
            if nme in ("dead_time", "lag") and np.any(x > 0):
                ax.set_xscale("symlog", linthresh=float(np.min(x[x > 0])))
    fig.savefig(path, dpi=110)
    plt.close(fig)
