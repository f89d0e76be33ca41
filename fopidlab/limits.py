"""Size limits: what keeps a careless (or hostile) input from exhausting the machine's memory or time.

Every limit has a generous default (well above the largest paper reproduction) and can be raised for a
deliberately large run by an environment variable ``FOPIDLAB_MAX_<NAME>`` (``FOPIDLAB_MAX_STEPS=5e8``).
The environment, not the config, holds them on purpose: a document cannot raise its own limits, and the
YAML limits apply before the document is read. A refusal is a one-line :class:`ConfigError` that names the
field, the size it asked for, the limit and the variable that raises it. See docs/errors.md.

============================  ==============  ============================================================
limit (``FOPIDLAB_MAX_...``)  default         what it bounds
============================  ==============  ============================================================
``DOCUMENT_BYTES``            1 MiB           a YAML config or model file, read before it is parsed
``YAML_NODES``                100 000         the document's nodes after alias expansion (alias bombs)
``STEPS``                     10^8            ``t_final / dt``: simulation time steps (run time)
``RECORD_SAMPLES``            2 x 10^7        candidates x time steps kept in a full record (~0.5 GB)
``DELAY_SAMPLES``             5 x 10^7        the dead-time ring buffer: ``delay / dt`` x sub-steps x
                                              candidates per block (~0.8 GB)
``SUBSTEPS``                  4096            ``simulation.substeps``
``ORDER``                     100             plant polynomial degree / ARX order, Oustaloup ``N``,
                                              discrete FOPID memory ``M``
============================  ==============  ============================================================
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields

from fopidlab.errors import ConfigError, brief

__all__ = ["ENV_PREFIX", "Limits", "check_simulation", "current", "raise_hint", "refuse"]

ENV_PREFIX = "FOPIDLAB_MAX_"

#: candidates simulated together in one kernel block (the engine's ``block``): the delay buffer's width
BLOCK = 256


@dataclass(frozen=True)
class Limits:
    """The size limits (see the module docstring); :func:`current` reads them with the environment applied."""

    document_bytes: int = 1 << 20
    yaml_nodes: int = 100_000
    steps: int = 100_000_000
    record_samples: int = 20_000_000
    delay_samples: int = 50_000_000
    substeps: int = 4096
    order: int = 100


def env_name(limit: str) -> str:
    """``steps`` -> ``FOPIDLAB_MAX_STEPS``."""
    return ENV_PREFIX + limit.upper()


def current() -> Limits:
    """The limits in force: the defaults, each replaced by its ``FOPIDLAB_MAX_*`` variable when set."""
    values = {}
    for f in fields(Limits):
        raw = os.environ.get(env_name(f.name))
        if raw is None or not raw.strip():
            continue
        try:
            value = float(raw)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value >= 1 and value == int(value)):
            raise ConfigError(f"{env_name(f.name)}: must be a whole number >= 1, got {raw.strip()[:40]!r}")
        values[f.name] = int(value)
    return Limits(**values)


def _g(x: float) -> str:
    return f"{x:.3g}" if abs(x) >= 1e5 else f"{x:g}"


def raise_hint(limit: str) -> str:
    """``set FOPIDLAB_MAX_STEPS to raise it``."""
    return f"set {env_name(limit)} to raise it"


def refuse(field: str, what: str, limit: str, limits: Limits) -> ConfigError:
    """The refusal ``<field>: <what>, above the limit of <N> (set FOPIDLAB_MAX_<LIMIT> to raise it)``, the
    field first so that the config loader adds its line; ``what`` ends with the size asked for."""
    return ConfigError(
        f"{field}: {what}, above the limit of {_g(getattr(limits, limit))} ({raise_hint(limit)})"
    )


def check_simulation(
    t_final: float,
    dt: float,
    *,
    delay: float = 0.0,
    substeps: int = 1,
    candidates: int = 1,
    full: bool = True,
    delay_field: str = "plant.delay",
    limits: Limits | None = None,
) -> None:
    """Refuse a simulation whose time steps, full record or dead-time buffer exceed the limits.

    ``substeps`` is the finest sub-stepping of the start phase (the buffer holds the delay at that
    resolution), ``candidates`` the population size, ``full`` whether every step is recorded, ``delay_field``
    the config field of the dead time. Cheap: arithmetic on the settings, called before anything is
    allocated.
    """
    lim = limits if limits is not None else current()
    steps = t_final / dt
    at = f"{_g(t_final)} s at dt = {_g(dt)} s"
    if not steps <= lim.steps:  # also catches inf / nan
        raise refuse("simulation", f"t_final {at} is {_g(steps)} time steps", "steps", lim)
    if substeps > lim.substeps:
        raise refuse("simulation.substeps", f"{brief(substeps)} sub-steps per step", "substeps", lim)
    if full and candidates * (steps + 1) > lim.record_samples:
        n = candidates * (steps + 1)
        record = f"t_final {at} records {candidates} x {_g(steps + 1)} = {_g(n)} samples"
        raise refuse("simulation", record, "record_samples", lim)
    width = min(max(1, candidates), BLOCK)
    M = max(1, substeps)
    ring = (delay / dt) * M * width
    if not ring <= lim.delay_samples:
        what = f"a dead time of {_g(delay)} s at dt = {_g(dt)} s is {_g(delay / dt)} buffered steps"
        if M > 1 or width > 1:
            what += f" x {M} sub-steps x {width} candidates = {_g(ring)} samples"
        raise refuse(delay_field, what, "delay_samples", lim)
