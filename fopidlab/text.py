"""Numbers and summaries as text for people: what the results' ``summary_lines`` and the CLI print.

Only the standard library, so the command line can import it without loading the numerics.
"""

from __future__ import annotations

import math
import os
from typing import Any

__all__ = ["files_line", "fmt", "plain_lines"]


def fmt(value: Any, digits: int = 5) -> str:
    """A number for people: ``digits`` significant digits, ``n/a`` for None or a non-finite value."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def files_line(paths: list[str]) -> str:
    """The files a run wrote, for people: the folder once, then the names relative to it (``in runs/x/:
    results.csv, best.csv, figures/a.png``), not a Python list."""
    paths = [str(p) for p in paths]
    if not paths:
        return "none"
    try:
        folder = os.path.commonpath([os.path.dirname(p) or "." for p in paths])
    except ValueError:  # absolute and relative paths mixed: no common folder to name
        return ", ".join(paths)
    names = [os.path.relpath(p, folder) for p in paths]
    return ", ".join(names) if folder in ("", ".") else f"in {folder}{os.sep}: {', '.join(names)}"


def plain_lines(summary: dict[str, Any], indent: str = "") -> list[str]:
    """A nested summary dict as indented ``key: value`` lines (``files``, a list of paths, as
    :func:`files_line`)."""
    lines = []
    for key, value in summary.items():
        if key == "files" and isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
            text = files_line(list(value))
            lines.append(f"{indent}{key} {text}" if text.startswith("in ") else f"{indent}{key}: {text}")
        elif isinstance(value, dict):
            lines.append(f"{indent}{key}:")
            lines.extend(plain_lines(value, indent + "  "))
        else:
            lines.append(f"{indent}{key}: {fmt(value) if isinstance(value, float) else value}")
    return lines
