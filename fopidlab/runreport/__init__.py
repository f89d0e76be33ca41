"""``fopidlab report RUN_DIR [RUN_DIR ...]``: one self-contained HTML page of run folders.

Any folder a run writes (a tuning study with its statistics and convergence, a sweep, analyze, diagnose,
loop shaping, simulate) becomes a section: its headline, provenance (version, commit, seeds, wall time,
machine, as the folder recorded them), config, figures (inline SVG drawn from its tables, then its own
PNGs as embedded images) and tables. Several folders get a side-by-side comparison first: one column per
run, the headline facts in rows, and every table name that more than one run has, next to each other.

The page needs nothing but itself (no network, no external file); a short inline script counts its tables
and figures into ``<body data-tables data-figures>`` and logs a console error for an image that does not
decode, so a headless browser can check it (tests/test_report.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fopidlab.errors import ConfigError
from fopidlab.io import atomic_write
from fopidlab.runreport.collect import RunFolder, read_run
from fopidlab.runreport.html import render

__all__ = ["Report", "build_report", "read_run"]


@dataclass
class Report:
    """The page (``html``), the folders it shows (``runs``), what it holds (``summary``)."""

    html: str
    runs: list[RunFolder]
    summary: dict[str, Any] = field(default_factory=dict)
    files: list[str] = field(default_factory=list)

    def write(self, path: str | Path) -> list[str]:
        """Write the page to ``path`` (an .html file; a folder: ``report.html`` in it)."""
        p = Path(path)
        if p.is_dir():
            p = p / "report.html"
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(p, self.html)
        self.files = [str(p)]
        return self.files

    def summary_lines(self) -> list[str]:
        s = self.summary
        kinds = ", ".join(f"{r['name']} ({r['kind']})" for r in s["runs"])
        return [f"report of {len(s['runs'])} run(s): {kinds}; {s['tables']} tables, {s['figures']} figures"]


def build_report(run_dirs: list[str | Path]) -> Report:
    """Read each folder and render the page (ConfigError: no folder, or one that holds no run)."""
    if not run_dirs:
        raise ConfigError("RUN_DIR: give at least one run folder")
    runs = [read_run(d) for d in run_dirs]
    html, counts = render(runs)
    summary = {
        "runs": [{"name": r.name, "kind": r.kind, "folder": str(r.path)} for r in runs],
        **counts,
    }
    return Report(html=html, runs=runs, summary=summary)
