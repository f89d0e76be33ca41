"""fopidlab: a command-line lab for fractional-order PID (PI^lambda D^mu) control research.

The Python API (docs/api.md) is :mod:`fopidlab.api`, re-exported here on first use (``fl.Loop``,
``fl.PID``, ``fl.simulate``, ``fl.analyze``, ...): importing the package stays cheap, so
``fopidlab --help`` does not load the numerics.
"""

from __future__ import annotations

import importlib

from fopidlab.version import __version__

#: the names of :mod:`fopidlab.api` available as ``fopidlab.<name>`` (its ``__all__``; a test compares)
API = (
    # domain objects
    "Loop", "SimulationSettings", "Excitation", "Signal", "Noise",
    "Plant", "TransferFunctionPlant", "DcMotorPlant", "ArxPlant",
    "FractionalPlant", "FractionalTransferFunctionPlant", "FopdtAlphaPlant",
    "Controller", "NoController", "PID", "FOPID", "DiscreteFOPID", "Approximation", "AntiWindup",
    "Nonlinearity", "Backlash", "Saturation", "DeadZone", "Relay", "Quantizer",
    "Config", "AnalyzeOptions",
    # results
    "Result", "SimulateResult", "AnalyzeStudyResult", "FrequencyResponse", "TimeResponse", "MarginsResult",
    "LimitCyclesResult",
    # functions
    "analyze", "bench", "diagnose", "frequency_response", "from_control", "identify", "incubator",
    "limit_cycles", "load", "loop_shaping", "margins", "realize", "report", "run", "simulate", "stability",
    "stats", "to_control", "tune",
)  # fmt: skip

__all__ = ["API", "__version__", *API]


def __getattr__(name: str) -> object:
    """``fopidlab.simulate`` and the other API names, imported from :mod:`fopidlab.api` on first use."""
    if name in API:
        return getattr(importlib.import_module("fopidlab.api"), name)
    raise AttributeError(f"module 'fopidlab' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *API})
