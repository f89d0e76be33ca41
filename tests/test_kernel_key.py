"""The engine's compiled functions and their disk-cache key (fopidlab/sim/kernel_key.py).

Numba checks a cached function against its own file only, and compiles a callee from another module into
its caller: a cached caller kept an old callee after the callee's file changed (``tile_run`` kept the old
``_tile_steps`` after kernel_tile_steps.py was regenerated; docs/performance.md, round 18). Every cached
function of the engine therefore carries the digest of every source the engine compiles from. These tests
check that every such function carries it and that every module whose compiled functions the engine calls
is among those sources, so that a new helper module cannot bring the stale cache back.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from types import ModuleType

import pytest
from numba.core.extending import _Intrinsic
from numba.core.registry import CPUDispatcher

from fopidlab.sim import kernel_key

ENGINE = [
    importlib.import_module(f"fopidlab.sim.{p.stem}")
    for p in kernel_key.KERNEL_SOURCES
    if p.parent.name == "sim" and p.stem.startswith("kernel") and p.stem != "kernel_key"
]


def _cached(obj: object) -> bool:
    return isinstance(obj, CPUDispatcher) and type(obj._cache).__name__ != "NullCache"


def _defined_here(module: ModuleType, obj: CPUDispatcher) -> bool:
    return obj.py_func.__module__ == module.__name__


def test_the_engine_modules_are_found() -> None:
    names = {m.__name__.rsplit(".", 1)[1] for m in ENGINE}
    expected = {"kernel", "kernel_steps", "kernel_ring", "kernel_chunk", "kernel_tile", "kernel_tile_steps"}
    assert expected <= names


@pytest.mark.parametrize("module", ENGINE, ids=lambda m: m.__name__)
def test_every_cached_engine_function_carries_the_digest(module: ModuleType) -> None:
    own = [obj for obj in vars(module).values() if _cached(obj) and _defined_here(module, obj)]
    assert own, module.__name__
    for obj in own:
        assert obj.py_func.__qualname__.endswith(f"__{kernel_key.DIGEST}"), obj.py_func.__qualname__


def test_every_compiled_callee_is_a_kernel_source() -> None:
    """A compiled function or intrinsic an engine module reaches (its globals) is defined in a file of
    KERNEL_SOURCES: an edit of it changes the digest."""
    sources = {p.resolve() for p in kernel_key.KERNEL_SOURCES}
    seen = set()
    for module in ENGINE:
        for obj in vars(module).values():
            if isinstance(obj, CPUDispatcher):
                where = obj.py_func.__module__
            elif isinstance(obj, _Intrinsic):
                where = obj._defn.__module__
            else:
                continue
            seen.add(where)
            path = Path(sys.modules[where].__file__ or "").resolve()
            assert path in sources, (module.__name__, where)
    # (what the engine reaches: its own modules, the explicit FMA and the nonlinearities' operators)
    assert {"fopidlab.sim.slp", "fopidlab.models.nonlinearities"} <= seen


def test_the_digest_follows_every_source(tmp_path: Path) -> None:
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    before = kernel_key.digest([a, b])
    assert kernel_key.digest([a, b]) == before
    b.write_text("y = 3\n")
    assert kernel_key.digest([a, b]) != before
    assert len(before) == 12 and kernel_key.DIGEST == kernel_key.digest(kernel_key.KERNEL_SOURCES)
