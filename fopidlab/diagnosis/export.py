"""Plain values for the outputs: JSON-able conversion and the loop as config-schema sections.

Why one place: diagnosis.json, extended_model.yaml, the re-tuning config and the spec-matching summary all
write loops and numbers, and must write them the same way (non-finite numbers as ``null``, numpy scalars as
Python ones, a loop as sections that ``fopidlab simulate`` loads again).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from fopidlab.models.controllers import NoController
from fopidlab.sim.engine import Loop


def finite_or_none(v: Any) -> Any:
    """A non-finite float as ``None`` (JSON has no nan / inf), anything else unchanged."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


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
        for f in dataclasses.fields(c):
            if f.init:
                ctrl[f.name] = _plain(getattr(c, f.name))
        out["controller"] = ctrl
    return out


def jsonable(v: Any) -> Any:
    """``v`` with numpy values, tuples and paths made JSON- and YAML-safe, non-finite numbers as ``None``."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return [jsonable(x) for x in v.tolist()]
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
