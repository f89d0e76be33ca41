"""A measured record, loaded and cleaned for the diagnosis.

Deviation variables: ``y - y_offset`` and ``u - u_offset`` (a number, or ``initial``: the mean output before
the first input change); the reference is taken relative to ``y_offset`` too. Sample-time jitter up to
:data:`JITTER_TOL` of the median step is interpolated onto the uniform grid, beyond it the record is
refused; isolated outliers can be replaced (:func:`_despike`). A closed-loop simulation starts at the first
reference change (:func:`reference_step`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from fopidlab.diagnosis.settings import DiagnosisSettings
from fopidlab.errors import ConfigError, brief
from fopidlab.sysid.adequacy import (
    check_constant_input_is_a_step,
    check_magnitude,
    check_sample_count,
    check_varies,
)

MIN_SAMPLES = 50
#: the longest record diagnosed: every candidate fit simulates it many times (10^7 rows reached 3.1 GB in
#: 13 s and then ran out of memory)
MAX_SAMPLES = 1_000_000

JITTER_TOL = 0.05  # sample-time jitter tolerated (relative to the median step) before "irregular time"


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
    #: where each record starts when several are given (:func:`combine_records`); () for one record
    starts: tuple[int, ...] = ()

    @property
    def segments(self) -> list[slice]:
        """The records' sample ranges (one slice for a single record): each is simulated from rest."""
        edges = [*(self.starts or (0,)), self.n]
        return [slice(a, b) for a, b in itertools.pairwise(edges)]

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
    s = settings or DiagnosisSettings()
    p = Path(path)
    label = str(path)
    if not p.exists():
        raise ConfigError(f"{label}: no such data file")
    if p.is_dir():
        raise ConfigError(f"{label}: is a directory, not a CSV file")
    try:
        df = pd.read_csv(p, skipinitialspace=True, encoding="utf-8-sig")  # a byte-order mark is no header
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{label}: not a readable CSV file ({' '.join(str(exc).split())})") from None
    df.columns = [str(c).strip() for c in df.columns]
    roles = {"t": "t", "u": "u", "y": "y", "r": "r", **s.columns}
    repeated = sorted({c for c in df.columns if list(df.columns).count(c) > 1} & set(roles.values()))
    if repeated:  # 'u' and ' u ' are one column once stripped: which one is the input is not ours to guess
        names = ", ".join(map(repr, repeated))
        raise ConfigError(f"{label}: the header names column(s) {names} more than once")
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
    if t.size > MAX_SAMPLES and s.t_range is None:
        raise ConfigError(
            f"{label}: {t.size} samples, more than the {MAX_SAMPLES} a diagnosis fits (each candidate "
            "simulates the whole record many times); decimate the record or give diagnose.t_range"
        )
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        raise ConfigError(
            f"{label}: time column {roles['t']!r} is not strictly increasing "
            f"(row {i + 2}: {brief(t[i + 1])} after "
            f"{brief(t[i])})"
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
        if t.size > MAX_SAMPLES:
            raise ConfigError(
                f"{label}: {t.size} samples in t_range {list(s.t_range)}, more than the {MAX_SAMPLES} a "
                "diagnosis fits; decimate the record or narrow t_range"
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


def combine_records(records: list[Data]) -> Data:
    """Several records of one process as one: the first the estimation record, the others the validation
    records (:func:`fopidlab.diagnosis.fit.fit_blocks` fits on the first and scores on the rest), each
    simulated from rest (:attr:`Data.segments`), each with its own offsets removed; closed-loop records
    each from their own first reference change (:func:`segment_steps`). One kind, one sample time."""
    if len(records) == 1:
        return records[0]
    first = records[0]
    for d in records[1:]:
        if d.kind != first.kind:
            raise ConfigError(
                f"{d.source}: a {d.kind}-loop record after a {first.kind}-loop one; several records "
                "need one kind"
            )
        if abs(d.dt - first.dt) > JITTER_TOL * first.dt:
            raise ConfigError(
                f"{d.source}: sampled every {d.dt:g} s, the first record every {first.dt:g} s; "
                "several records need one sample time"
            )
    starts, t, t0 = [], [], 0.0
    n = 0
    for d in records:
        starts.append(n)
        t.append(d.t + t0)
        t0 += d.n * first.dt
        n += d.n
    us = [d.u for d in records]
    rs = [d.r for d in records]
    return Data(
        t=np.concatenate(t),
        y=np.concatenate([d.y for d in records]),
        u=None if any(u is None for u in us) else np.concatenate([u for u in us if u is not None]),
        r=None if any(r is None for r in rs) else np.concatenate([r for r in rs if r is not None]),
        dt=first.dt,
        kind=first.kind,
        y_offset=first.y_offset,
        u_offset=first.u_offset,
        source=" + ".join(d.source for d in records),
        jitter=max(d.jitter for d in records),
        resampled=any(d.resampled for d in records),
        outliers=sum(d.outliers for d in records),
        starts=tuple(starts),
    )


def validate_record(data: Data, n_params: int) -> None:
    """Refuse a record that cannot support a diagnosis (one :class:`ConfigError` line, exit 2 at the CLI): a
    constant or all-zero output, an input (open loop) or reference (closed loop) that never leaves its offset,
    fewer than 4 samples per parameter of the nominal model and its two extensions. Why before fitting: on
    such a record every candidate's held-out score is noise or zero, and the selection would still name
    one."""
    label = data.source
    for what, x in (("the output y", data.y), ("the input u", data.u), ("the reference r", data.r)):
        if x is not None:
            check_magnitude(x, what, label)
    check_varies(data.y + data.y_offset, "the output y", label)
    if data.kind == "open":
        assert data.u is not None
        if not np.any(data.u):
            raise ConfigError(
                f"{label}: the input u never leaves its offset {data.u_offset:.6g}: the record does not "
                "excite the model (nothing to diagnose)"
            )
        check_constant_input_is_a_step(data.u, data.y, "the input u", label)
    else:
        assert data.r is not None
        if not np.any(data.r):
            raise ConfigError(
                f"{label}: the reference r never leaves the output offset {data.y_offset:.6g}: the record "
                "does not excite the loop (nothing to diagnose)"
            )
    check_sample_count(data.n, n_params, label)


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


@dataclass
class StepInfo:
    """Where a closed-loop record's simulation starts (the first reference change, or 0 when the reference is
    already away from the output offset at the first sample) and the reference level after that change."""

    index: int
    amplitude: float
    n_changes: int


def reference_step(data: Data) -> StepInfo:
    """The start of the closed-loop simulation and the (first) reference step of the record (of the first
    record, when several are combined)."""
    assert data.r is not None
    return _step_of(data.r[data.segments[0]])


def segment_steps(data: Data) -> list[tuple[slice, StepInfo]]:
    """Each record's sample range and its :func:`reference_step` (one entry for a single record): a
    closed-loop record is simulated from its own first reference change, at rest."""
    assert data.r is not None
    return [(seg, _step_of(data.r[seg])) for seg in data.segments]


def _step_of(r: np.ndarray) -> StepInfo:
    scale = max(1.0, float(np.max(np.abs(r))))
    changes = np.flatnonzero(np.abs(np.diff(r)) > 1e-9 * scale)
    if abs(r[0]) > 1e-6 * scale or changes.size == 0:
        i0 = 0
    else:
        i0 = int(changes[0]) + 1
    return StepInfo(i0, float(r[i0]), int(changes.size))
