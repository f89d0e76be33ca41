"""The few facts per run folder that the side-by-side comparison lines up (label -> text)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fopidlab.runreport.collect import RunFolder

__all__ = ["headline"]


def _g(value: Any, digits: int = 4) -> str:
    try:
        x = float(value)
    except (TypeError, ValueError):
        return "-" if value is None else str(value)
    return f"{x:.{digits}g}" if math.isfinite(x) else "-"


def headline(run: RunFolder) -> dict[str, str]:
    """Kind, name, provenance basics and the run's headline numbers, by kind."""
    m, t = run.marker, run.tables
    out = {"kind": run.kind, "name": run.name, "folder": str(run.path)}
    out["wall time"] = run.provenance.get("wall time", "not recorded")
    out["commit"] = run.provenance.get("commit", "not recorded")[:12]
    if run.kind == "tuning" and "results" in t:
        res = t["results"]
        out["runs"] = str(len(res))
        if {"optimizer", "best_cost"} <= set(res.columns):
            best = res.groupby("optimizer")["best_cost"].agg(["mean", "min"])
            for opt, row in best.iterrows():
                out[f"{opt} cost mean / min"] = f"{_g(row['mean'])} / {_g(row['min'])}"
    elif run.kind == "analyze":
        for s in m.get("margins", []):
            out[f"[{s['variant']}] PM / GM"] = (
                f"{_g(s.get('phase_margin_deg'))} deg / {_g(s.get('gain_margin_db'))} dB"
            )
        for variant, cycles in (m.get("limit_cycles") or {}).items():
            stable = [c for c in cycles if c.get("stable")]
            out[f"[{variant}] stable cycles"] = (
                ", ".join(f"X {_g(c['amplitude'])} at {_g(c['frequency_rad_s'])} rad/s" for c in stable)
                or "none"
            )
    elif run.kind == "sweep":
        out["points"] = _g(m.get("points"))
        out["axes"] = ", ".join(f"{k} ({len(v)})" for k, v in (m.get("axes") or {}).items())
    elif run.kind == "diagnose":
        out["cause"] = str(m.get("cause"))
        out["fit before / after"] = f"{_g(m.get('fit_before'))} % / {_g(m.get('fit_after'))} %"
        out["parameters"] = ", ".join(f"{k} {_g(v)}" for k, v in (m.get("parameters") or {}).items())
    elif run.kind == "simulate":
        out["final value / peak"] = f"{_g(m.get('y_final'))} / {_g(m.get('y_peak'))}"
        out["IAE / ITAE"] = f"{_g(m.get('iae'))} / {_g(m.get('itae'))}"
    elif run.kind == "loop_shaping":
        out["design X"] = _g(m.get("design_X"))
        for name, s in (m.get("tables") or {}).items():
            if isinstance(s, dict):
                done, rows = s.get("our_rows_converged"), s.get("our_rows")
                out[name] = f"PM {_g(s.get('phase_margin'))}: {done}/{rows} converged"
    out["tables"] = str(len(t))
    return out
