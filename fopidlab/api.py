"""The Python API (``import fopidlab as fl``): each command and study, a function returning a result object.

Each function is silent and writes nothing unless given an output folder (``out``); its result has
``summary`` (plain data), ``tables`` / ``to_frame()`` (DataFrames), ``write(out_dir)`` (the files the CLI
writes) and ``summary_lines()`` (what the CLI prints). A ``config`` argument is a loaded
:class:`~fopidlab.config.Config` or the path of a YAML config. See docs/api.md.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from fopidlab.config import Config, load_config
from fopidlab.diagnosis import load_model, resolve_data_path
from fopidlab.errors import ConfigError
from fopidlab.sim.engine import Loop, SimulationSettings
from fopidlab.studies import commands
from fopidlab.studies.base import Progress, Result, run_study
from fopidlab.studies.diagnose import DiagnoseResult, diagnose_record
from fopidlab.studies.incubator import IncubatorResult, run_incubator
from fopidlab.studies.loop_shaping import LoopShapingResult, run_loop_shaping
from fopidlab.studies.simulate import SimulateResult, simulate_config
from fopidlab.studies.tuning import TuningResult, run_tuning

__all__ = [
    "analyze", "bench", "diagnose", "identify", "incubator", "load", "loop_shaping", "realize", "run",
    "simulate", "stability", "stats", "tune",
]  # fmt: skip

ConfigLike = Config | str | Path


def load(path: str | Path) -> Config:
    """Read and validate a YAML config (any study)."""
    return load_config(path)


def _config(config: ConfigLike) -> Config:
    return config if isinstance(config, Config) else load_config(config)


def simulate(
    config: ConfigLike | Loop,
    settings: SimulationSettings | None = None,
    *,
    out: str | Path | None = None,
    csv_every: int | None = None,
    **overrides: Any,
) -> SimulateResult:
    """Simulate a config's loop (or a :class:`~fopidlab.sim.engine.Loop`) once, with the full record.

    ``settings`` replaces the config's simulation settings, keyword ``overrides`` (``t_final=5``,
    ``reference="zero"``, ...) change single fields of them.
    """
    if isinstance(config, Loop):
        cfg = Config(raw={}, name="loop", loop=config, settings=settings or SimulationSettings())
    else:
        cfg = _config(config)
        if settings is not None:
            cfg = dataclasses.replace(cfg, settings=settings)
    if overrides:
        try:
            cfg = dataclasses.replace(cfg, settings=dataclasses.replace(cfg.settings, **overrides))
        except TypeError as exc:
            raise ConfigError(f"simulate: {exc}") from None
    result = simulate_config(cfg, csv_every=csv_every)
    if out is not None:
        result.write(out)
    return result


def run(
    config: ConfigLike,
    out: str | Path | None = None,
    jobs: int = 1,
    quick: bool = False,
    progress: Progress | None = None,
) -> Result:
    """Run the study the config names (``study:``), like ``fopidlab run``; ``out`` given, write it there."""
    return run_study(_config(config), out, jobs=jobs, quick=quick, progress=progress)


def tune(
    config: ConfigLike,
    out: str | Path | None = None,
    jobs: int = 1,
    quick: bool = False,
    *,
    progress: Progress | None = None,
    figures: bool = True,
) -> TuningResult:
    """The tuning study of a ``study: tuning`` config (``out``: resumable, written there; ``out/quick``
    for ``quick``)."""
    return run_tuning(_config(config), out, jobs, quick, progress=progress, figures=figures)


def analyze(config: ConfigLike, out: str | Path | None = None, quick: bool = False) -> Result:
    """``study: analyze`` of a config: :class:`~fopidlab.studies.analyze.AnalyzeStudyResult` for one loop,
    a :class:`~fopidlab.studies.sweep.SweepResult` over its ``sweep:`` (Tables 2-4: limit_cycle.yaml)."""
    cfg = _config(config)
    if cfg.study != "analyze":
        raise ConfigError(f"study: fl.analyze needs study: analyze, got {cfg.study!r}")
    return run_study(cfg, out, quick=quick)


def loop_shaping(config: ConfigLike, out: str | Path | None = None, quick: bool = False) -> LoopShapingResult:
    """The loop-shaping study (Tables 11-17, robustness) of a ``study: loop_shaping`` config."""
    return run_loop_shaping(_config(config), out, quick=quick)


def incubator(config: ConfigLike, out: str | Path | None = None, quick: bool = False) -> IncubatorResult:
    """The incubator study (Sousa & Barreto Tables I-II) of a ``study: incubator`` config."""
    return run_incubator(_config(config), out, quick=quick)


def diagnose(
    model: str | Path,
    data: str | Path | None = None,
    out: str | Path | None = None,
    quick: bool = False,
) -> DiagnoseResult:
    """Diagnose the nominal model file ``model`` on the measured CSV ``data`` (default: the model's
    ``diagnose.data``), like ``fopidlab diagnose``."""
    loop, settings, name = load_model(model)
    if data is None:
        if settings.data is None:
            raise ConfigError("data: required (or diagnose.data in the model file)")
        data = resolve_data_path(settings.data, Path(model).parent)
    return diagnose_record(loop, settings, data, name, out_dir=out, quick=quick)


def identify(data: str | Path, out: str | Path | None = None, **options: Any) -> commands.IdentifyResult:
    """ARX identification of the CSV ``data`` (``na``, ``nb``, ``delay``, ``forgetting``, ``method``, ``ts``
    as ``fopidlab identify``)."""
    result = commands.identify(data, **options)
    if out is not None:
        result.write(out)
    return result


def realize(
    config: ConfigLike, out: str | Path | None = None, ts: float | None = None
) -> commands.RealizeResult:
    """The config's controller realized (transfer functions, state space, C code)."""
    result = commands.realize(_config(config), ts=ts)
    if out is not None:
        result.write(out)
    return result


def stability(config: ConfigLike, q: float = 0.01) -> commands.StabilityResult:
    """Matignon's stability test and the gain crossover of the config's loop."""
    return commands.stability(_config(config), q=q)


def stats(
    run_dir: str | Path, out: str | Path | None = None, alpha: float = 0.05, digits: int | None = 6
) -> commands.StatsResult:
    """Friedman / Wilcoxon-Holm statistics of a written tuning run (``out``: where to write stats.csv and
    stats_pairwise.csv; the CLI writes them into ``run_dir``)."""
    result = commands.stats(run_dir, alpha=alpha, digits=digits)
    if out is not None:
        result.write(out)
    return result


def bench(population: int = 1000, repeats: int = 1, seed: int = 0) -> commands.BenchResult:
    """Throughput of the simulation kernel on the paper's loops."""
    return commands.bench(population, repeats=repeats, seed=seed)
