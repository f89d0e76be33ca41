"""``study: diagnose`` -- model-discrepancy diagnosis of a measured record (:mod:`fopidlab.diagnosis`).

A config with ``study: diagnose`` is the nominal model (``plant``, optional ``nonlinearity``, optional
``controller``: then the record is closed loop) plus a ``diagnose`` section::

    diagnose:
      data: ../shared/realdata/apm_heater_multistep/data.csv   # required here (the CLI's --data overrides)
      columns: {t: time, u: voltage, y: temperature}          # role -> CSV column (default t, u, y, r)
      y_offset: 73.09766      # subtracted from y (and r): a number or "initial" (the output before the
      u_offset: 0             #   first input change); u_offset is subtracted from u
      t_range: [0, 850]       # optional crop [s]
      hold: zoh               # zoh (held input, default) | foh (piecewise-linear input)
      split: blocks           # blocks (alternate fit / held-out blocks, default) | time (fit_fraction first)
      blocks: 16
      alpha: 1.0e-3           # significance level of the held-out F test
      min_improvement: 0.05   # minimum relative reduction of the held-out SSE to name a cause
      extensions: [dead_time, lag, gain, offset, backlash, dead_zone, saturation, quantization]
      max_effects: 2          # forward selection up to this many effects
      substeps: 10            # closed loop: simulation steps per sample
      grid: 33                # grid points per extension before zooming
      retune: {cost: ITAE, algorithm: PSO, agents: 12, iterations: 15, repeats: 1, bounds: {kp: [0, 100]}}
      target:                 # instead of data: published step numbers to reproduce (spec matching)
        overshoot_pct: 3.32
        settling_time: 13668
        extensions: [dead_time, lag, gain]
        pairs: [[dead_time, lag]]

A relative ``data`` path is taken from the working directory, else from the config's folder. Outputs in the
run folder: ``diagnosis.json``, ``report.md``, ``extended_model.yaml`` (loadable by ``fopidlab simulate`` /
``fopidlab run``), ``compare.png``, ``residuals.png``, ``candidates.png`` and, for a re-tuned controller,
the tuning study's files under ``retune/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fopidlab.config import Config, register_study
from fopidlab.diagnosis import (
    DiagnosisSettings,
    compact_summary,
    parse_diagnose_section,
    resolve_data_path,
    run_diagnosis,
    run_spec_match,
)
from fopidlab.errors import ConfigError
from fopidlab.studies import register_runner

__all__ = ["diagnose_runner"]

register_study("diagnose", {"diagnose": parse_diagnose_section})


def diagnose_runner(config: Config, out_dir: Path, jobs: int, quick: bool) -> dict[str, Any]:
    """``study: diagnose``: diagnose the config's model against ``diagnose.data`` (``jobs`` is not used;
    ``quick`` coarsens the grids and the re-tuning budget)."""
    settings: DiagnosisSettings = config.sections.get("diagnose") or DiagnosisSettings()
    if settings.target is not None and settings.data is None:
        return compact_summary(
            run_spec_match(config.loop, config.settings, settings, out_dir, config.name, quick=quick)
        )
    if settings.data is None:
        raise ConfigError(f"{config.source or 'config'}: diagnose.data: required for study 'diagnose'")
    base = config.source.parent if config.source is not None else None
    data = resolve_data_path(settings.data, base)
    return compact_summary(run_diagnosis(config.loop, settings, data, out_dir, config.name, quick=quick))


register_runner("diagnose", diagnose_runner)
