"""The ``diagnose`` config section (model file or ``study: diagnose``): parsed and checked once, here.

Defaults and why: ``alpha`` (1e-3) and ``min_improvement`` (5 % lower held-out SSE) were calibrated on null
cases (tests/test_diagnosis.py): no false alarm in any seeded null case, none missed in 124 hidden-effect
cases (docs/case-studies.md, "Validation"). ``split: blocks`` with 16 blocks is the default fit / held-out
split (see :mod:`fopidlab.diagnosis.fit`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from fopidlab.diagnosis.extensions import EXTENSIONS
from fopidlab.errors import ConfigError, brief


@dataclass
class RetuneSettings:
    """Re-tuning of the controller on the extended model (closed-loop data only)."""

    param_docs: ClassVar[dict[str, Any]] = {
        "enabled": "re-tune at all (`retune: false` is short for enabled: false)",
        "cost": "the cost of the re-tuning (a tuning cost name)",
        "algorithm": "the optimizer (a tuning optimizer name)",
        "agents": "population size (>= 2)",
        "iterations": "iterations (>= 1)",
        "repeats": "independent runs, the best kept (>= 1)",
        "bounds": (
            "{param: [low, high]}",
            "search box per controller parameter; empty: around the current gains",
        ),
        "t_final": "simulated horizon, s; null: the record's length after the step",
    }

    enabled: bool = True
    cost: str = "ITAE"
    algorithm: str = "PSO"
    agents: int = 12
    iterations: int = 15
    repeats: int = 1
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    t_final: float | None = None  # default: the record's length after the step


@dataclass
class RefitSettings:
    """Re-fitting the nominal model's own parameters with every candidate (:mod:`fopidlab.diagnosis.refit`):
    ``fix`` names the parameters that stay as given (a transfer function's ``gain``, ``num[i]``, ``den[i]``,
    ``delay``; an ARX model's ``delay``, ``orders``), checked against the plant when the model is loaded."""

    param_docs: ClassVar[dict[str, Any]] = {
        "enabled": "re-fit at all (`refit: false` is short for enabled: false)",
        "fix": (
            "list of names",
            "parameters kept as given: gain, num[i], den[i], delay (transfer function); delay, orders (ARX)",
        ),
    }

    enabled: bool = True
    fix: tuple[str, ...] = ()


@dataclass
class SpecTarget:
    """Measured step characteristics to reproduce when no record exists (only the published numbers)."""

    param_docs: ClassVar[dict[str, Any]] = {
        "overshoot_pct": "measured overshoot, % (>= 0)",
        "settling_time": "measured settling time, s (> 0)",
        "extensions": "candidate model extensions to fit the two numbers with",
        "pairs": ("[[extension, extension], ...]", "pairs of extensions tried together"),
        "grid": "grid points per extension parameter (>= 5)",
    }

    overshoot_pct: float
    settling_time: float
    extensions: tuple[str, ...] = ("dead_time", "lag", "gain")
    pairs: tuple[tuple[str, str], ...] = (("dead_time", "lag"),)
    grid: int = 41


@dataclass
class DiagnosisSettings:
    """Options of a diagnosis (the ``diagnose`` section of a config or model file)."""

    param_docs: ClassVar[dict[str, Any]] = {
        "data": "CSV file of the measured record (relative to the config)",
        "columns": ("{t, u, y, r: column name}", "which CSV column holds each role"),
        "y_offset": ("number or initial", "subtracted from the measured output; initial: its first sample"),
        "u_offset": "subtracted from the measured input",
        "t_range": "[t_start, t_end], s: the part of the record used",
        "hold": ("zoh | foh", "how the measured input is held between samples"),
        "split": ("blocks | time", "fit / held-out split: interleaved blocks, or the first part in time"),
        "blocks": "number of blocks of the blocks split (>= 2)",
        "fit_fraction": "fraction of the record used to fit, in (0, 1)",
        "max_lag": "largest lag of the residual tests (>= 1)",
        "alpha": "significance level of the residual tests (calibrated on null cases)",
        "min_improvement": "an extension must lower the held-out SSE by this fraction",
        "extensions": ("[name, ...]", "the candidate causes tried (empty: the whole catalogue)"),
        "max_effects": "most extensions combined in one verdict (>= 0)",
        "beam": (
            "beam width: how many of the best single effects a second one is tried on "
            "(twice as many when no single effect is significant; >= 1)"
        ),
        "despike": "> 0: replace output samples further than this many MADs from a running median",
        "substeps": "simulation sub-steps per sample (>= 1)",
        "grid": "grid points per extension parameter (>= 5)",
        "retune": ("true, false or mapping", "re-tune the controller on the extended model (keys below)"),
        "refit": (
            "true, false or mapping",
            "re-estimate the nominal model's own parameters with every candidate (keys below)",
        ),
        "target": ("mapping or null", "step specs to match instead of a record (keys below)"),
        "closed_loop": (
            "simulate | direct",
            "a closed-loop record: replay the loop on the reference (simulate), or the plant on the measured "
            "controller output u (direct: friction, sensor effects and static maps tried too)",
        ),
    }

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
    refit: RefitSettings = field(default_factory=RefitSettings)
    target: SpecTarget | None = None  # spec matching instead of a record (no data)
    closed_loop: str = "simulate"  # simulate | direct (fopidlab.diagnosis.direct)


_SECTION_KEYS = tuple(f.name for f in dataclasses.fields(DiagnosisSettings))

_RETUNE_KEYS = tuple(f.name for f in dataclasses.fields(RetuneSettings))


def _num(value: Any, path: str, *, lo: float | None = None, strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{path}: must be a finite number, got {brief(value)}")
    if lo is not None and (value < lo or (strict and value == lo)):
        raise ConfigError(f"{path}: must be {'>' if strict else '>='} {lo:g}, got {brief(value)}")
    return float(value)


def _int(value: Any, path: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ConfigError(f"{path}: must be an integer >= {lo}, got {brief(value)}")
    return int(value)


def parse_diagnose_section(value: Any, path: str = "diagnose") -> DiagnosisSettings:
    """The ``diagnose`` section (a mapping) -> :class:`DiagnosisSettings`; errors name the field."""
    if value is None:
        return DiagnosisSettings()
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: must be a mapping, got {brief(value)}")
    s = DiagnosisSettings()
    for key, v in value.items():
        p = f"{path}.{key}"
        if key not in _SECTION_KEYS:
            raise ConfigError(f"{p}: unknown key (allowed: {', '.join(_SECTION_KEYS)})")
        if key == "data":
            if not isinstance(v, str) or not v:
                raise ConfigError(f"{p}: must be a file path, got {brief(v)}")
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
                raise ConfigError(f"{p}: t_start must be < t_end, got {brief(v)}")
            s.t_range = (a, b)
        elif key == "hold":
            if v not in ("zoh", "foh"):
                raise ConfigError(f"{p}: must be zoh or foh, got {brief(v)}")
            s.hold = v
        elif key == "closed_loop":
            if v not in ("simulate", "direct"):
                raise ConfigError(f"{p}: must be simulate or direct, got {brief(v)}")
            s.closed_loop = v
        elif key == "split":
            if v not in ("blocks", "time"):
                raise ConfigError(f"{p}: must be blocks or time, got {brief(v)}")
            s.split = v
        elif key in ("blocks", "max_lag", "substeps", "grid", "beam"):
            setattr(s, key, _int(v, p, {"blocks": 2, "max_lag": 1, "substeps": 1, "grid": 5, "beam": 1}[key]))
        elif key == "max_effects":
            s.max_effects = _int(v, p, 0)
        elif key == "fit_fraction":
            s.fit_fraction = _num(v, p, lo=0.0, strict=True)
            if s.fit_fraction >= 1.0:
                raise ConfigError(f"{p}: must be < 1, got {brief(v)}")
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
        elif key == "refit":
            s.refit = _parse_refit(v, p)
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


def _toggle_section(v: Any, p: str, obj: Any, keys: tuple[str, ...]) -> list[tuple[str, str, Any]]:
    """A section that is ``true``, ``false`` or a mapping of ``keys`` (``retune``, ``refit``): a boolean or
    the mapping's ``enabled`` sets ``obj.enabled``; returns the other (key, field path, value) items, an
    unknown key refused with the allowed ones."""
    if isinstance(v, bool):
        obj.enabled = v
        return []
    if not isinstance(v, dict):
        raise ConfigError(f"{p}: must be true, false or a mapping ({', '.join(keys)})")
    items = []
    for key, val in v.items():
        q = f"{p}.{key}"
        if key not in keys:
            raise ConfigError(f"{q}: unknown key (allowed: {', '.join(keys)})")
        if key != "enabled":
            items.append((key, q, val))
        elif not isinstance(val, bool):
            raise ConfigError(f"{q}: must be true or false")
        else:
            obj.enabled = val
    return items


def _parse_refit(v: Any, p: str) -> RefitSettings:
    """``refit: true | false | {enabled: bool, fix: [names]}``; the names are checked against the plant by
    :func:`fopidlab.diagnosis.refit.check_refit_names` (they depend on it)."""
    r = RefitSettings()
    for _key, q, val in _toggle_section(v, p, r, ("enabled", "fix")):
        if not isinstance(val, list) or any(not isinstance(x, str) or not x for x in val):
            raise ConfigError(f"{q}: must be a list of parameter names, got {brief(val)}")
        r.fix = tuple(val)
    return r


def _parse_retune(v: Any, p: str) -> RetuneSettings:
    r = RetuneSettings()
    for key, q, val in _toggle_section(v, p, r, _RETUNE_KEYS):
        if key in ("cost", "algorithm"):
            if not isinstance(val, str):
                raise ConfigError(f"{q}: must be a name, got {brief(val)}")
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
                    raise ConfigError(f"{q}.{name}: low must be < high, got {brief(b)}")
                r.bounds[str(name)] = (lo, hi)
    return r
