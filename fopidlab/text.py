"""Numbers and summaries as text for people: what the results' ``summary_lines`` and the CLI print.

Only the standard library, so the command line can import it without loading the numerics.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["fmt", "plain_lines"]


def fmt(value: Any, digits: int = 5) -> str:
    """A number for people: ``digits`` significant digits, ``n/a`` for None or a non-finite value."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def plain_lines(summary: dict[str, Any], indent: str = "") -> list[str]:
    """A nested summary dict as indented ``key: value`` lines."""
    lines = []
    for key, value in summary.items():
        if isinstance(value, dict):
            lines.append(f"{indent}{key}:")
            lines.extend(plain_lines(value, indent + "  "))
        else:
            lines.append(f"{indent}{key}: {fmt(value) if isinstance(value, float) else value}")
    return lines
