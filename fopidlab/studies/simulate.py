"""``study: simulate`` — one simulation of the config's loop with the full record. Writes

* ``response.csv``: columns ``t, r, e, u, v, y`` (r reference, e = r - y error, u controller output, v the
  nonlinearity's output = the plant's input before the dead time, y plant output). A long record is
  decimated to at most :data:`MAX_CSV_ROWS` rows (every k-th sample, k reported in the summary) unless a
  stride is given;
* ``response.png``: y and r on top, u and v below;
* ``summary.json``: the summary (:func:`fopidlab.sim.response.response_summary` plus file names and the
stride).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from fopidlab.config import Config
from fopidlab.errors import ConfigError
from fopidlab.sim.engine import Loop, simulate
from fopidlab.sim.response import response_summary, response_table
from fopidlab.studies import register_runner

__all__ = ["MAX_CSV_ROWS", "describe_loop", "simulate_study"]

MAX_CSV_ROWS = 100_001
CSV_COLUMNS = ("t", "r", "e", "u", "v", "y")


def describe_loop(loop: Loop) -> dict[str, Any]:
    """Plain-data description of a loop (types and parameters), for summaries."""

    def params(obj: Any) -> dict[str, Any]:
        d = {}
        for k, v in vars(obj).items():
            if k.startswith("_"):
                continue
            if hasattr(v, "__dataclass_fields__"):
                v = params(v)
            elif isinstance(v, tuple):
                v = list(v)
            d[k] = v
        return d

    return {
        "plant": {"type": loop.plant.type_name, **params(loop.plant)},
        "nonlinearity": [nl.to_dict() for nl in loop.nonlinearities],
        "controller": {"type": loop.controller.type_name, **params(loop.controller)},
    }


def _plot(table: dict[str, np.ndarray], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6), constrained_layout=True)
    t = table["t"]
    ax1.plot(t, table["r"], "k--", lw=1, label="r")
    ax1.plot(t, table["y"], lw=1.2, label="y")
    ax1.set_ylabel("output")
    ax1.legend(loc="best")
    ax1.grid(True, alpha=0.3)
    ax1.set_title(title)
    ax2.plot(t, table["u"], lw=1, label="u (controller)")
    ax2.plot(t, table["v"], lw=1, label="v (after nonlinearity)")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("plant input")
    # A derivative kick (kd * N_F at a step) dwarfs the rest of u: then a symmetric log scale shows both.
    mag = np.abs(np.concatenate([table["u"], table["v"]]))
    mag = mag[np.isfinite(mag)]
    typical = float(np.percentile(mag, 99)) if mag.size else 0.0
    if typical > 0.0 and mag.max() > 50.0 * typical:
        ax2.set_yscale("symlog", linthresh=typical)
        ax2.set_ylabel("plant input (symlog)")
    ax2.legend(loc="best")
    ax2.grid(True, alpha=0.3)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def simulate_study(config: Config, out_dir: Path, *, csv_every: int | None = None) -> dict[str, Any]:
    """Simulate ``config``'s loop once (full record), write response.csv / response.png / summary.json under
    ``out_dir`` and return the summary dict."""
    if csv_every is not None and (
        isinstance(csv_every, bool) or not isinstance(csv_every, int) or csv_every < 1
    ):
        raise ConfigError(f"--every: must be an integer >= 1, got {csv_every!r}")
    outcome = simulate(config.loop, settings=config.settings, full=True)
    table = response_table(outcome)
    n = table["t"].size
    stride = csv_every or max(1, math.ceil((n - 1) / (MAX_CSV_ROWS - 1)))
    sub = {k: v[::stride] for k, v in table.items()}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "response.csv"
    png_path = out_dir / "response.png"
    json_path = out_dir / "summary.json"
    np.savetxt(
        csv_path, np.column_stack([sub[c] for c in CSV_COLUMNS]), delimiter=",", fmt="%.10g",
        header=",".join(CSV_COLUMNS), comments="",
    )  # fmt: skip
    _plot(sub, png_path, f"{config.name}: {describe_loop(config.loop)['controller']['type']} controller")
    s = config.settings
    summary: dict[str, Any] = {
        "study": "simulate",
        "name": config.name,
        "config": str(config.source) if config.source is not None else None,
        "settings": {
            "t_final": s.t_final,
            "dt": s.dt,
            "reference": s.reference,
            "amplitude": s.amplitude,
            "initial_output": s.initial_output,
        },  # fmt: skip
        "loop": describe_loop(config.loop),
        **response_summary(outcome, s),
        "csv_stride": stride,
        "csv_rows": int(sub["t"].size),
        "files": [str(csv_path), str(png_path), str(json_path)],
    }
    json_path.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    return summary


def _simulate_runner(config: Config, out_dir: Path, jobs: int, quick: bool) -> dict[str, Any]:
    """``study: simulate``: one simulation (``jobs`` and ``quick`` do not apply)."""
    return simulate_study(config, out_dir)


register_runner("simulate", _simulate_runner)
