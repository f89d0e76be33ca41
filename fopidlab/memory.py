"""The C allocator's freed memory kept for reuse (glibc's ``mallopt``), so that a simulation call does not
fault in fresh pages for what the previous call freed.

Why: every engine call allocates a few MiB that it frees on return (the kernel's plant-input histories, about
1 MiB each at 32 sub-steps per dt; the setup's coefficient arrays at every level). Above glibc's thresholds
such a block is returned to the system on ``free`` (unmapped, or trimmed off the heap's top) and the next
call's block is new memory again, each of its pages a fault on first touch: in a FOPID tuning study ~1,100
faults a call, 5 % of its CPU time as system time (docs/performance.md, round 13). With the blocks kept
the next call reuses them. The process keeps its peak heap (what it freed stays mapped, for its next
calls). Left alone: where the environment sets glibc's own malloc options (``MALLOC_*``,
``GLIBC_TUNABLES``), or ``FOPIDLAB_KEEP_FREED_MEMORY=0``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

#: glibc's ``mallopt`` parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: blocks up to this size come from the heap (glibc's maximum on 64-bit: 32 MiB), not from their own mapping
MMAP_THRESHOLD = 32 * 1024 * 1024
#: the heap's free top is returned to the system only beyond this
TRIM_THRESHOLD = 1024 * 1024 * 1024

_done = False


def keep_freed_memory() -> bool:
    """Set glibc's thresholds once per process (True where set; False on another C library, or where the
    environment says otherwise, see the module docstring)."""
    global _done
    if _done:
        return True
    env = os.environ
    if env.get("FOPIDLAB_KEEP_FREED_MEMORY") == "0":
        return False
    if any(k.startswith("MALLOC_") for k in env) or "malloc" in env.get("GLIBC_TUNABLES", ""):
        return False
    name = ctypes.util.find_library("c")
    if not name:
        return False
    try:
        libc = ctypes.CDLL(name)
        libc.gnu_get_libc_version  # noqa: B018 (glibc only: an AttributeError elsewhere)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    mapped = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD))
    _done = mapped and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _done
