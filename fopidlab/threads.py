"""BLAS thread control: OpenBLAS on one thread while a small-matrix workload runs.

Why a module of its own: the diagnosis (and any other caller doing thousands of 2 x 2 to 6 x 6 matrix
exponentials) is slowed by a multithreaded BLAS on a loaded machine; the switch is process-wide and has
nothing to do with the diagnosis itself. threadpoolctl would do the same, but is not a dependency.
"""

from __future__ import annotations

import ctypes
import functools
from typing import Any

_BLAS_SYMBOLS = ("scipy_openblas_", "scipy_openblas_64_", "openblas_")

_BLAS_SUFFIXES = ("", "64_", "_")


def _openblas_handles() -> list[tuple[Any, Any]]:
    """(get, set) num-threads functions of every OpenBLAS loaded in this process (numpy's and scipy's wheels
    bundle their own), found through /proc/self/maps; empty elsewhere."""
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "openblas" in ln.split()[-1].lower()})
    except OSError:
        return []
    out = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for pre in _BLAS_SYMBOLS:
            for suf in _BLAS_SUFFIXES:
                get, put = f"{pre}get_num_threads{suf}", f"{pre}set_num_threads{suf}"
                if hasattr(lib, get) and hasattr(lib, put):
                    out.append((getattr(lib, get), getattr(lib, put)))
                    break
            else:
                continue
            break
    return out


class single_thread_blas:
    """Context manager: OpenBLAS on one thread while a diagnosis runs.

    Why: the diagnosis calls matrix exponentials and products of 2 x 2 to 6 x 6 matrices thousands of times;
    a multithreaded BLAS gains nothing on them and, on a loaded machine, its thread hand-offs made each
    ``expm`` 10-100 times slower (measured: a spec-matching scan 5.4 s -> 0.7 s). Restores the previous
    setting on exit; a no-op where no OpenBLAS is found (threadpoolctl would do the same, but is not a
    dependency)."""

    def __enter__(self) -> single_thread_blas:
        self._saved = []
        for get, put in _openblas_handles():
            try:
                n = int(get())
                put(1)
                self._saved.append((put, n))
            except (OSError, ValueError, TypeError):
                pass
        return self

    def __exit__(self, *exc: object) -> None:
        for put, n in self._saved:
            put(n)


def one_blas_thread(func: Any) -> Any:
    """Run ``func`` inside :class:`single_thread_blas`."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with single_thread_blas():
            return func(*args, **kwargs)

    return wrapper
