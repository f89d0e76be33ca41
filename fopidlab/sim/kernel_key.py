"""The disk-cache key of the engine's compiled functions.

Numba checks a cached function against its own source file only, and a function compiles the functions it
calls from other modules into its own code. So a cached function could keep an old copy of a helper after
the helper's file changed: ``tile_run``, cached against kernel_tile.py, kept the old ``_tile_steps`` after
tools/gen_kernel_tile.py rewrote kernel_tile_steps.py, and the kernel, recompiled, linked that copy: the
edit did not run, and the tile tests still passed, against the old tile (docs/performance.md, round 18).
Every cached function of the engine therefore carries, in its qualified name (which names its cache
files), a digest of every source the engine is compiled from (:func:`keyed`): an edit of any of them
recompiles each function that may have inlined it. (Before, only the kernel itself was keyed so.)
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeVar

_SIM = Path(__file__).resolve().parent

#: the sources of the engine's compiled code: the kernel's modules, loop.py's constants, the explicit FMA
#: (slp.py) and the builtin nonlinearities' operators (tests/test_kernel_key.py checks that every module
#: whose compiled functions the engine calls is here)
KERNEL_SOURCES: tuple[Path, ...] = (
    *sorted(_SIM.glob("kernel*.py")),
    _SIM / "loop.py",
    _SIM / "slp.py",
    _SIM.parent / "models" / "nonlinearities.py",
)


def digest(paths: Sequence[Path]) -> str:
    """12 hex digits of the SHA-256 of the files' bytes, in order."""
    return hashlib.sha256(b"".join(Path(p).read_bytes() for p in paths)).hexdigest()[:12]


#: the digest every cached engine function's qualified name ends with
DIGEST = digest(KERNEL_SOURCES)

F = TypeVar("F")


def keyed(fn: F) -> F:
    """``fn`` with :data:`DIGEST` appended to its qualified name (apply it under ``numba.njit``)."""
    target: Any = fn
    target.__qualname__ = f"{target.__qualname__}__{DIGEST}"
    return fn
