"""The config validation and describing-function helpers of the nonlinearity plug-ins
(:mod:`fopidlab.models.nonlinearities` re-exports them under their former private names): a parameter
rule names its field in its error, as the config schema asks."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

PREFIX = "nonlinearity"


def real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{PREFIX}.{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{PREFIX}.{name} must be finite, got {value!r}")
    return v


def nonneg(name: str, value: Any) -> float:
    v = real(name, value)
    if v < 0:
        raise ValueError(f"{PREFIX}.{name} must be >= 0, got {value!r}")
    return v


def pos(name: str, value: Any) -> float:
    v = real(name, value)
    if v <= 0:
        raise ValueError(f"{PREFIX}.{name} must be > 0, got {value!r}")
    return v


#: the parameter rules a class may declare in ``param_rules``
RULES: dict[str, Callable[[str, Any], float]] = {"real": real, "nonneg": nonneg, "pos": pos}


def amplitudes(X) -> tuple[np.ndarray, bool]:
    arr = np.asarray(X, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"describing function amplitudes X must be finite and > 0, got {X!r}")
    return arr, arr.ndim == 0


def asin_term(r: np.ndarray) -> np.ndarray:
    """f(r) = (2/pi) (asin r + r sqrt(1 - r^2)) for 0 <= r <= 1 (Gelb & Vander Velde 1968)."""
    r = np.clip(r, 0.0, 1.0)
    return (2.0 / np.pi) * (np.arcsin(r) + r * np.sqrt(1.0 - r * r))
