"""Provenance of a run folder: which fopidlab (version, commit), on which machine, how long, which seeds.

Every run folder written through :func:`fopidlab.io.run_folder` (``simulate``, ``analyze``, ``diagnose``,
``run`` of any study, sweeps included) gets one small ``provenance.json`` when its last file is in place,
so a report (:mod:`fopidlab.runreport`) can say where each number came from, not only for a tuning run
(whose ``manifest.json`` keeps its own, richer record). Only the standard library: the CLI imports it.
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["PROVENANCE_NAME", "git_describe", "provenance"]

#: the provenance file of a run folder
PROVENANCE_NAME = "provenance.json"


@functools.lru_cache(maxsize=1)
def git_describe() -> str | None:
    """``git describe --always --dirty --tags`` of the source tree fopidlab runs from; None when it is not a
    git checkout (an installed package) or git is missing (asked once per process: it costs a subprocess)."""
    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():  # a directory in a clone, a file in a worktree
        return None
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"], cwd=root, capture_output=True, text=True,
            timeout=10, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return out or None


def _version() -> str | None:
    try:
        return metadata.version("fopidlab")
    except metadata.PackageNotFoundError:
        return None


def provenance(
    *, started: float, finished: float, wall_s: float, seeds: Any = None, command: list[str] | None = None
) -> dict[str, Any]:
    """The provenance record (plain JSON data). ``started`` / ``finished`` are epoch seconds (written as UTC
    ISO times), ``wall_s`` the run's wall time, ``seeds`` whatever seeds the run used (None: deterministic);
    the keys follow a tuning manifest's (``versions``, ``git``, ``machine``) so one reader serves both."""
    describe = git_describe()

    def iso(t: float) -> str:
        return datetime.fromtimestamp(t, timezone.utc).isoformat(timespec="seconds")

    return {
        "versions": {"fopidlab": _version(), "python": sys.version.split()[0]},
        "git": {"commit": describe, "dirty": None if describe is None else describe.endswith("-dirty")},
        "seeds": seeds,
        "wall_s": round(float(wall_s), 3),
        "started": iso(started),
        "finished": iso(finished),
        "machine": {
            "platform": platform.platform(),
            "machine": platform.machine(),
            "cpu_count": os.cpu_count(),
            "node": platform.node(),
        },
        "command": command if command is not None else list(sys.argv),
    }
