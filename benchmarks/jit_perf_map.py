"""Name the kernel's JIT code in ``perf``: a perf map of numba's compiled helpers, and replays to profile.

    .venv/bin/python -m benchmarks.jit_perf_map capture SCENARIO HIDDEN SEED NOISE N FILE
    perf record -e cpu-clock -o perf.data -- \
        .venv/bin/python -m benchmarks.jit_perf_map replay FILE [CALLS] [LANES]
    perf report -i perf.data --stdio --sort sym

``capture`` diagnoses one seeded record of :mod:`benchmarks.diagnosis_sweep` (``SCENARIO`` one of its case
functions, e.g. ``friction_stage stribeck 30 0.01 600`` or ``first_order_open dead_time 3 0.01 1200``)
and pickles the argument tuples of every kernel call the diagnosis makes (closed and open loop), as
:mod:`benchmarks.kernel_replay` does for the bench loops (its files replay here too). ``replay`` runs the
calls of ``FILE`` (only those of ``LANES`` candidates, if given) ``CALLS`` times after writing
``/tmp/perf-<pid>.map``, the file ``perf report`` reads to name addresses of anonymous executable memory:
every function of every numba library loaded in the process, the kernel's helpers included (numba
compiles each ``@njit`` helper into the caller's object as a weak symbol, so the map splits the kernel's
time by helper: ``kernel_steps:_plant_step3``, ``kernel_ring:_store_input``, ...).

numba writes no perf map of its own, and a kernel loaded from numba's cache cannot be inspected
(``inspect_asm`` is disabled for cached code). The map is read from the object code itself:
:func:`keep_objects` (called before any kernel is loaded) keeps each library's object bytes as numba hands
them to LLVM's JIT, ``nm`` lists their symbols with sizes, and one symbol's address
(``get_pointer_to_function``) gives the load address of the object's single code section. ``objdump -d``
of a kept object (``dump_objects``) is then the disassembly the samples' addresses fall in
(docs/performance.md, round 20).
"""

from __future__ import annotations

import copy
import os
import pickle
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

_KEPT: list[Any] = []


def keep_objects() -> None:
    """From now on keep every numba library's object code (``lib._kept_object``), which numba drops once it
    is loaded: call before the first kernel call (before numba's cache is read)."""
    import numba.core.codegen as codegen

    if getattr(codegen.CPUCodeLibrary, "_fopidlab_keeps", False):
        return
    original = codegen.CPUCodeLibrary._set_compiled_object

    def keeping(self: Any, value: bytes) -> None:
        self._kept_object = value
        _KEPT.append(self)
        original(self, value)

    codegen.CPUCodeLibrary._set_compiled_object = keeping
    codegen.CPUCodeLibrary._fopidlab_keeps = True


def _symbols(obj: bytes) -> list[tuple[int, int, str, str]]:
    """(offset, size, kind, name) of the functions (nm kinds T, t, W) of an object file's bytes."""
    with tempfile.NamedTemporaryFile(suffix=".o") as fh:
        fh.write(obj)
        fh.flush()
        out = subprocess.run(["nm", "-S", "--defined-only", fh.name], capture_output=True, text=True).stdout
    rows = []
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "TtW":
            rows.append((int(parts[0], 16), int(parts[1], 16), parts[2], parts[3]))
    return rows


def short_name(mangled: str) -> str:
    """``module:function`` of a numba-mangled name (``_ZN8fopidlab3sim12kernel_steps26_plant_step3__...``)."""
    rest = mangled.removeprefix("cfunc.")
    if not rest.startswith("_ZN"):
        return mangled[:80]
    rest, parts = rest[3:], []
    while (n := re.match(r"\d+", rest)) is not None:  # length-prefixed components, up to the function's
        k, width = int(n.group()), len(n.group())
        part = rest[width : width + k]
        parts.append(part.split("__")[0])
        if "__" in part:  # (numba appends __<uid> to the function's own component)
            break
        rest = rest[width + k :]
    parts = [p for p in parts if p != "cpython"]
    return ":".join(parts[-2:]) if len(parts) >= 2 else mangled[:80]


def write_perf_map(path: Path | None = None) -> int:
    """Write ``/tmp/perf-<pid>.map`` (or ``path``) for every kept library: its number of functions."""
    lines = []
    for lib in _KEPT:
        syms = _symbols(lib._kept_object)
        base = None
        for off, _size, kind, name in syms:
            if kind == "T":
                try:
                    ptr = lib.get_pointer_to_function(name)
                except Exception:  # (a symbol the execution engine does not export)
                    ptr = 0
                if ptr:
                    base = ptr - off
                    break
        if base is None:
            continue
        lines += [f"{base + off:x} {size:x} {short_name(name)}" for off, size, _k, name in syms if size]
    target = path or Path(f"/tmp/perf-{os.getpid()}.map")
    target.write_text("\n".join(lines) + "\n")
    return len(lines)


def dump_objects(folder: Path) -> list[Path]:
    """The kept object files under ``folder`` (``objdump -d`` them; a map line's address minus the
    library's base is the offset in its one code section)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, lib in enumerate(_KEPT):
        p = folder / f"lib{i}.o"
        p.write_bytes(lib._kept_object)
        paths.append(p)
    return paths


@contextmanager
def kernel_calls_recorded(calls: list[tuple[Any, ...]]) -> Iterator[None]:
    """Within the block every kernel call of the engine (closed loops and the open loop) runs as usual and
    a copy of its argument tuple, taken before the call, is appended to ``calls``
    (:func:`benchmarks.kernel_bench.kernel_calls`)."""
    from benchmarks.kernel_bench import kernel_calls

    def recording(kernel: Any, args: tuple[Any, ...]) -> Any:
        calls.append(copy.deepcopy(args))  # (before the call: a kernel writes some of its inputs)
        return kernel(*args)

    with kernel_calls(recording):
        yield


def capture(scenario: str, hidden: str, seed: int, noise: float, n: int, path: Path) -> int:
    """Pickle the kernel calls of one diagnosis of a :mod:`benchmarks.diagnosis_sweep` record to ``path``."""
    import benchmarks.diagnosis_sweep as sweep
    from fopidlab.diagnosis.selection import diagnose

    case = getattr(sweep, scenario)(hidden, seed, noise, n)
    calls: list[tuple[Any, ...]] = []
    with kernel_calls_recorded(calls):
        diagnose(case.nominal, case.data, case.settings)
    path.write_bytes(pickle.dumps(calls))
    return len(calls)


def replay(path: Path, calls: int, lanes: int | None = None) -> tuple[float, int]:
    """(ms of thread time a kernel call, calls replayed per round) over ``calls`` rounds of the captured
    calls (those of ``lanes`` candidates only, if given), after one untimed round and the perf map."""
    keep_objects()
    from benchmarks.kernel_replay import loaded

    pairs = loaded(path, lanes)
    if not pairs:
        raise SystemExit(f"no kernel call of {lanes} candidate(s) in {path}")
    write_perf_map()
    t = time.thread_time()
    for _ in range(calls):
        for kernel, args in pairs:
            kernel(*args)
    return 1e3 * (time.thread_time() - t) / (calls * len(pairs)), len(pairs)


def main(argv: list[str]) -> None:
    command, args = (argv[0], argv[1:]) if argv else ("", [])
    if command == "capture" and len(args) == 6:
        n = capture(args[0], args[1], int(args[2]), float(args[3]), int(args[4]), Path(args[5]))
        print(f"{n} kernel call(s) -> {args[5]}")
        return
    if command == "replay" and 1 <= len(args) <= 3:
        rounds = int(args[1]) if len(args) > 1 else 10
        ms, n = replay(Path(args[0]), rounds, int(args[2]) if len(args) > 2 else None)
        print(f"{n} call(s) a round, {ms:.3f} ms a call (perf map: /tmp/perf-{os.getpid()}.map)")
        return
    print(__doc__, file=sys.stderr)
    raise SystemExit(2)


if __name__ == "__main__":
    main(sys.argv[1:])
