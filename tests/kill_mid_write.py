"""SIGKILL a run's write at every file boundary (tests/test_defects2.py runs it in a subprocess).

For ``simulate``, ``analyze`` and ``diagnose``: compute an earlier run A and a new run B (another controller
gain / another record), write A into a folder the way the CLI does (``io.run_folder`` + ``result.write``),
then, for k = 1 .. N (N = the atomic file moves of B's full write), restore A's folder, fork a child that
writes B into it and SIGKILLs itself just before its k-th ``os.replace`` (a temporary file written and
fsynced, not yet moved: the worst moment), and record what the folder holds. Prints one JSON document:
command -> {kills: [{k, signal, incomplete, old_marker, new_files, tmp_files}], after_rerun: the
temporary and INCOMPLETE files left after a complete rewrite}. Forking after the computation
keeps each kill at a few milliseconds (the kernel's SIGKILL of a real process, not a Python exception).
The children and the final rerun do not lay out or render B's figures again: matplotlib's
``Figure.savefig`` hands them the bytes the probe write rendered, in the same order (the write path around
it -- temporary file, fsync, ``os.replace`` -- is the real one); rendering them in each of the ~24 children
was most of this script's CPU.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

import matplotlib.figure
import numpy as np

import fopidlab.io
from fopidlab.config import config_from_dict, parse_yaml
from fopidlab.io import INCOMPLETE_NAME, run_folder

LOOP = "plant: {type: transfer_function, num: [1], den: [1, 2, 1]}\nsimulation: {t_final: 4, dt: 0.01}\n"
ANALYZE = "study: analyze\nanalyze: {figures: false, simulate_cycle: false, disturbance: false}\n"
MARKERS = {"simulate": "summary.json", "analyze": "analysis.json", "diagnose": "diagnosis.json"}


def _config(kp: float, extra: str = ""):
    text = f"name: k{kp:g}\n{LOOP}controller: {{type: pid, kp: {kp}, ki: 1, kd: 0}}\n{extra}"
    return config_from_dict(parse_yaml(text, "cfg.yaml"), None)


def _results(command: str, work: Path):
    if command == "simulate":
        from fopidlab.studies.simulate import simulate_config

        return simulate_config(_config(1.0)), simulate_config(_config(3.0))
    if command == "analyze":
        from fopidlab.analysis.loop_analysis import analyze_loop

        a, b = _config(1.0, ANALYZE), _config(3.0, ANALYZE)
        return (analyze_loop(c, options=c.sections.get("analyze")) for c in (a, b))
    from fopidlab.diagnosis import load_model
    from fopidlab.studies.diagnose import diagnose_record

    model = work / "m.yaml"
    model.write_text("plant: {type: transfer_function, num: [1], den: [5, 1]}\n")
    loop, settings, name = load_model(model)
    out = []
    for gain in (1.0, 1.3):
        t = np.arange(80) * 0.5
        u = (t >= 5).astype(float)
        y = gain * (1 - np.exp(-np.maximum(t - 5, 0) / 5)) * (t >= 5)
        csv = work / f"d{gain}.csv"
        csv.write_text("t,u,y\n" + "".join(f"{a},{b},{c:.9g}\n" for a, b, c in zip(t, u, y, strict=True)))
        out.append(diagnose_record(loop, settings, csv, name, quick=True))
    return out


@contextlib.contextmanager
def _replayed(rendered: list[bytes]) -> Iterator[None]:
    """B's figures written as the probe rendered them, in the same order: ``Figure.savefig`` writes the
    recorded bytes and ``fopidlab.io`` does not lay the figure out for it (both were done for the probe)."""
    replayed = iter(rendered)

    def replaying(fig, fh, *args, **kwargs):
        fh.write(next(replayed))

    @contextlib.contextmanager
    def not_laid_out(fig, kwargs):
        yield

    saved = matplotlib.figure.Figure.savefig, fopidlab.io._laid_out_once
    matplotlib.figure.Figure.savefig, fopidlab.io._laid_out_once = replaying, not_laid_out
    try:
        yield
    finally:
        matplotlib.figure.Figure.savefig, fopidlab.io._laid_out_once = saved


def _write(result, folder: Path) -> None:
    with run_folder(folder):
        result.write(folder)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def main(work: Path) -> None:
    report = {}
    for command in MARKERS:
        old, new = _results(command, work)
        pristine, folder = work / f"{command}_A", work / command
        _write(old, pristine)
        a = _snapshot(pristine)
        replaces = [0]
        real = os.replace

        def counting(src, dst, _real=real, _n=replaces):
            _n[0] += 1
            return _real(src, dst)

        probe = work / f"{command}_B"
        shutil.copytree(pristine, probe)
        rendered: list[bytes] = []
        render = matplotlib.figure.Figure.savefig

        def recording(fig, fh, *args, _render=render, _out=rendered, **kwargs):
            buf = io.BytesIO()
            _render(fig, buf, *args, **kwargs)
            _out.append(buf.getvalue())
            fh.write(_out[-1])

        os.replace, matplotlib.figure.Figure.savefig = counting, recording
        _write(new, probe)
        os.replace, matplotlib.figure.Figure.savefig = real, render
        rows = []
        for k in range(1, replaces[0] + 1):
            shutil.rmtree(folder, ignore_errors=True)
            shutil.copytree(pristine, folder)
            pid = os.fork()
            if pid == 0:  # the child: write B, killed before its k-th move
                count = [0]

                def killing(src, dst, _real=real, _k=k, _count=count):
                    _count[0] += 1
                    if _count[0] == _k:
                        os.kill(os.getpid(), signal.SIGKILL)
                    return _real(src, dst)

                os.replace = killing
                try:
                    with _replayed(rendered):
                        _write(new, folder)
                finally:
                    os._exit(0)
            _, status = os.waitpid(pid, 0)
            now = _snapshot(folder)
            rows.append({
                "k": k,
                "signal": os.WTERMSIG(status) if os.WIFSIGNALED(status) else None,
                "incomplete": (folder / INCOMPLETE_NAME).exists(),
                "old_marker": now.get(MARKERS[command]) == a.get(MARKERS[command]),
                "new_files": sorted(n for n, b in now.items() if a.get(n) != b and not n.startswith(".")
                                    and "/." not in n and n != INCOMPLETE_NAME),
                "tmp_files": sorted(n for n in now if n.endswith(".tmp")),
            })  # fmt: skip
        with _replayed(rendered):
            _write(new, folder)  # the rerun after the last kill: cleans up, unmarks
        after = sorted(
            p.name for p in folder.rglob("*") if p.name.endswith(".tmp") or p.name == INCOMPLETE_NAME
        )
        report[command] = {"kills": rows, "after_rerun": after}
    json.dump(report, sys.stdout)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
