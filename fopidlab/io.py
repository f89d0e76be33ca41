"""Small file helpers shared by the studies."""

from __future__ import annotations

import csv
import io
import os
import tempfile
from pathlib import Path
from typing import Any


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader (or a crash) sees the old file or the new, never half."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; results are meant to be read by others
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def rows_csv(rows: list[dict[str, Any]], digits: int = 10) -> str:
    """Long-format rows (dicts, possibly with different keys) as CSV text: the columns are the union of the
    rows' keys in first-seen order, floats with ``digits`` significant digits."""
    columns: list[str] = []
    for r in rows:
        columns += [k for k in r if k not in columns]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.{digits}g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def write_rows_csv(path: Path, rows: list[dict[str, Any]], digits: int = 10) -> None:
    """:func:`rows_csv` written to ``path`` atomically."""
    atomic_write(Path(path), rows_csv(rows, digits))
