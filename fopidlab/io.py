"""File helpers shared by the studies and commands: atomic outputs and the run-folder lock.

Every output file is written atomically (a temporary file in the same folder, flushed and fsynced, then
``os.replace``): a reader, a crash or a SIGKILL sees the old file or the new one, never half of one. A run
folder is locked while a study writes into it, so that a second run into the same ``--out`` stops with a
clear message instead of deleting the first one's temporary files.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from fopidlab.errors import ConfigError

try:  # POSIX; elsewhere a run folder is not locked
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "INCOMPLETE_NAME",
    "LOCK_NAME",
    "atomic_open",
    "check_complete",
    "clean_temporary_files",
    "note_provenance",
    "atomic_write",
    "atomic_write_bytes",
    "run_folder",
    "run_folder_lock",
    "save_figure",
    "write_json",
    "write_rows_csv",
]


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", newline: str | None = None) -> Iterator[IO[Any]]:
    """``with atomic_open(p) as fh: ...`` writes ``fh`` to a temporary file next to ``p`` and moves it onto
    ``p`` when the block ends without an exception (the temporary file is removed otherwise). ``mode`` is
    ``"w"`` (UTF-8 text, ``newline`` as for :func:`open`) or ``"wb"``."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        text: dict[str, Any] = {"encoding": "utf-8", "newline": newline} if mode == "w" else {}
        with os.fdopen(fd, mode, **text) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; results are meant to be read by others
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader (or a crash) sees the old file or the new, never half."""
    with atomic_open(path, "w") as fh:
        fh.write(text)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """:func:`atomic_write` for bytes."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def write_json(
    path: Path, obj: Any, default: Callable[[Any], Any] | None = None, indent: int | None = 2,
    allow_nan: bool = True,
) -> None:  # fmt: skip
    """``obj`` as JSON with one trailing newline, atomically (``allow_nan=False``: strict JSON, a NaN or an
    infinity is a ValueError instead of the non-standard ``NaN`` / ``Infinity`` tokens)."""
    atomic_write(Path(path), json.dumps(obj, indent=indent, default=default, allow_nan=allow_nan) + "\n")


def save_figure(fig: Any, path: Path, **kwargs: Any) -> None:
    """``fig.savefig`` atomically (the format from the file suffix, as matplotlib would pick it), a raster
    figure laid out once (:func:`_laid_out_once`)."""
    path = Path(path)
    kwargs.setdefault("format", path.suffix.lstrip(".") or "png")
    with atomic_open(path, "wb") as fh, _laid_out_once(fig, kwargs):
        fig.savefig(fh, **kwargs)


#: the formats matplotlib renders with Agg (its renderer then measures text as the layout's did)
_RASTER_FORMATS = frozenset({"png", "jpg", "jpeg", "tif", "tiff", "webp", "raw", "rgba"})


@contextlib.contextmanager
def _laid_out_once(fig: Any, kwargs: dict[str, Any]) -> Iterator[None]:
    """The figure's layout engine run once, at the saving dpi, and off while ``savefig`` renders it.

    Why: for a figure with a layout engine (constrained layout, as every fopidlab figure has) ``savefig``
    first draws the whole figure with rendering disabled, to lay it out, and then lays it out again in the
    drawing itself: two passes over every artist and tick label for one picture. Running the engine once
    beforehand, with the renderer ``savefig`` would use (Agg at that dpi), gives the same positions, so the
    same file (tests/test_figures_layout.py compares the bytes), at ~10-20 % less CPU a figure. Vector
    formats (their renderers measure text at 72 dpi), ``bbox_inches`` saves and rcParams that would give
    the figure an engine back are left to matplotlib."""
    import matplotlib

    rc = matplotlib.rcParams
    engine = fig.get_layout_engine()
    if (
        engine is None
        or not fig.axes
        or str(kwargs.get("format", "png")).lower() not in _RASTER_FORMATS
        or kwargs.get("bbox_inches") is not None
        or rc["savefig.bbox"] == "tight"
        or rc["figure.autolayout"]
        or rc["figure.constrained_layout.use"]
    ):
        yield
        return
    dpi = kwargs.get("dpi") or rc["savefig.dpi"]
    saved_dpi = fig.dpi
    if dpi != "figure":
        fig.dpi = float(dpi)
    try:
        engine.execute(fig)
    finally:
        fig.dpi = saved_dpi
    fig.set_layout_engine(None)  # (no engine at all: a 'none' placeholder would still get the pre-draw)
    try:
        yield
    finally:
        fig.set_layout_engine(engine)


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


#: the lock file of a run folder (holds the pid of the process that writes into the folder)
LOCK_NAME = ".fopidlab.lock"


#: folders whose lock this process holds through :func:`run_folder` (a command's): a study that locks the
#: folder the command already locked enters it again instead of blocking on its own lock
_HELD: set[str] = set()


@contextlib.contextmanager
def run_folder_lock(folder: str | Path) -> Iterator[Path]:
    """Hold an exclusive lock on ``folder`` (created if missing) while the block runs.

    A second process that asks for the same folder gets a :class:`ConfigError` naming the holder's pid
    instead of waiting or interfering. The lock is an ``fcntl.flock`` on ``folder/.fopidlab.lock``: the
    kernel releases it when its holder exits, even by SIGKILL, so a stale lock file never blocks a rerun.
    Inside :func:`run_folder` of the same folder (the command's lock) it is entered again.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    if str(folder.resolve()) in _HELD or fcntl is None:  # the command holds it (or no advisory locks here)
        yield path
        return
    with _flock(folder, path):
        yield path


#: the file that marks a run folder as being written (removed when the run's last file is in place)
INCOMPLETE_NAME = "INCOMPLETE"


def check_complete(folder: str | Path, what: str = "RUN_DIR") -> None:
    """Refuse to read a run folder marked :data:`INCOMPLETE_NAME` (:func:`run_folder`): a run is writing it,
    or was killed doing so, and its files may be two runs' (the old marker beside new tables)."""
    if (Path(folder) / INCOMPLETE_NAME).exists():
        raise ConfigError(
            f"{what}: {folder} is marked {INCOMPLETE_NAME}: a run is writing it or was interrupted while "
            "doing so (its files may be two runs'); rerun the command, or wait for it to finish"
        )


def clean_temporary_files(folder: Path) -> int:
    """Remove the ``.<name>.*.tmp`` files an interrupted atomic write left under ``folder`` (call it only
    while holding the folder's lock: another run's files in flight look the same); return how many."""
    n = 0
    for stale in Path(folder).rglob(".*.tmp"):
        if stale.is_file():
            stale.unlink(missing_ok=True)
            n += 1
    return n


#: provenance fields (``seeds``) noted for a folder while :func:`run_folder` holds it, written at its end
_NOTES: dict[str, dict[str, Any]] = {}


def note_provenance(folder: str | Path, *, seeds: Any = None, wall_s: float | None = None) -> None:
    """Record the seeds (and, outside :func:`run_folder`, the wall time) of the run written into
    ``folder``. Inside :func:`run_folder` the fields are kept for the ``provenance.json`` it writes at its
    end (its own clock gives the wall time); outside (a result written from Python) ``provenance.json`` is
    written now. The one place a run folder's provenance is written: no study writes its own."""
    key = str(Path(folder).resolve())
    if key in _HELD:
        if seeds is not None:
            _NOTES.setdefault(key, {})["seeds"] = seeds
        return
    from fopidlab.provenance import PROVENANCE_NAME, provenance

    now = time.time()
    wall = 0.0 if wall_s is None else float(wall_s)
    record = provenance(started=now - wall, finished=now, wall_s=wall, seeds=seeds)
    write_json(Path(folder) / PROVENANCE_NAME, record, default=str)


@contextlib.contextmanager
def run_folder(folder: str | Path, started: float | None = None) -> Iterator[Path]:
    """Write a run into ``folder``: hold its lock (:func:`run_folder_lock`), remove the temporary files an
    earlier, killed run left, and keep an ``INCOMPLETE`` file in it until the block ends without an exception.
    A run killed while rewriting a folder that holds an earlier run so leaves the folder marked (the old
    run's ``summary.json`` beside half of the new run's tables is not mistaken for a finished run).

    Its last file is ``provenance.json`` (:mod:`fopidlab.provenance`: version, commit, machine, the wall time
    since ``started`` -- epoch seconds, default: entering the block -- and the seeds noted with
    :func:`note_provenance`); the previous run's is removed on entry (it would describe another run)."""
    t0 = time.time() if started is None else float(started)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    key = str(folder.resolve())
    if key in _HELD:  # nested in this process's own run of the folder
        yield folder
        return
    from fopidlab.provenance import PROVENANCE_NAME, provenance

    with run_folder_lock(folder):
        _HELD.add(key)
        _NOTES.pop(key, None)
        try:
            clean_temporary_files(folder)
            marker = folder / INCOMPLETE_NAME
            atomic_write(
                marker,
                f"fopidlab (pid {os.getpid()}) is writing this run; if no fopidlab run is, it was "
                "interrupted: "
                "the files here are not one run's, rerun the command\n",
            )
            (folder / PROVENANCE_NAME).unlink(missing_ok=True)
            yield folder
            now = time.time()
            seeds = _NOTES.get(key, {}).get("seeds")
            record = provenance(started=t0, finished=now, wall_s=now - t0, seeds=seeds)
            write_json(folder / PROVENANCE_NAME, record, default=str)
            marker.unlink(missing_ok=True)  # only after the block's last file (not on an exception)
        finally:
            _HELD.discard(key)
            _NOTES.pop(key, None)


@contextlib.contextmanager
def _flock(folder: Path, path: Path) -> Iterator[None]:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
            raise ConfigError(
                f"{folder}: another fopidlab run (pid {holder}) is writing into this folder; wait for it to "
                "finish or give another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        try:
            yield
        finally:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
