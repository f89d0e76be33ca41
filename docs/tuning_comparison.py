"""Markdown side-by-side of a tuning run's tables and Dakua & Pati's Tables 6-10 (for docs/reproduction.md).

Usage: ``.venv/bin/python docs/tuning_comparison.py RUN_DIR [RUN_DIR ...]`` with the folders of
``fopidlab run configs/backlash_pid.yaml`` and/or ``configs/backlash_fopid.yaml`` (or their ``variants/``).
The paper's values come from ``fopidlab/reference/dakua_pati_tuning.json`` (transcribed, with citations).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
REF = json.loads((ROOT / "fopidlab" / "reference" / "dakua_pati_tuning.json").read_text())
OPT = REF["columns"]
STATS_OF = {"table06": "table06", "table08": "table08", "table09": "table09"}


def g(x: float, d: int = 4) -> str:
    return "" if pd.isna(x) else f"{x:.{d}g}"


def statistics(run: Path, stem: str) -> list[str]:
    ours = pd.read_csv(run / f"{stem}.csv")
    paper = REF[stem]["rows"]
    out = [f"**{stem}** ({REF[stem]['source']}): ours / paper, mean and min over 10 repeats", ""]
    out.append("| cost | stat | " + " | ".join(OPT) + " |")
    out.append("| --- | --- | " + " | ".join("---" for _ in OPT) + " |")
    for cost in dict.fromkeys(ours["cost"]):
        if cost not in paper:
            continue
        for stat in ("mean", "min"):
            row = ours[(ours["cost"] == cost) & (ours["statistic"] == stat)].iloc[0]
            cells = [f"{g(row[o])} / {g(paper[cost][stat][i])}" for i, o in enumerate(OPT)]
            out.append(f"| {cost} | {stat} | " + " | ".join(cells) + " |")
    return [*out, ""]


def best(run: Path, stem: str) -> list[str]:
    ours = pd.read_csv(run / f"{stem}.csv")
    paper = REF[stem]["rows"]
    names = [n for n in ("kp", "ki", "kd", "lam", "mu") if n in ours.columns]
    out = [f"**{stem}** ({REF[stem]['source']}): ours / paper", ""]
    out.append("| row | J | optimiser | " + " | ".join(names) + " | Tr [s] | Ts [s] | Mp [%] |")
    out.append("| --- | --- | --- | " + " | ".join("---" for _ in names) + " | --- | --- | --- |")
    for r in ours.to_dict("records"):
        p = paper.get(r["row"], {})
        pj = p.get("J")
        if pj is None and stem == "table10":  # Table 10 prints no J: the minimum of Table 8 / 9
            t = REF["table08" if r["row"].endswith("-1") else "table09"]["rows"].get(r["cost"])
            pj = min(t["min"]) if t else None
        cells = [f"{g(r[n])} / {g(p.get(n, float('nan')))}" for n in names]
        specs = [f"{g(r[k])} / {g(p.get(k, float('nan')))}" for k in ("Tr", "Ts", "Mp")]
        j = f"{g(r['best_cost'])} / {g(pj) if pj is not None else ''}"
        out.append(f"| {r['row']} | {j} | {r['optimizer']} | " + " | ".join(cells + specs) + " |")
    return [*out, ""]


def main(runs: list[str]) -> None:
    for run in map(Path, runs):
        print(f"### {run.name}\n")
        for stem in ("table06", "table08", "table09"):
            if (run / f"{stem}.csv").exists():
                print("\n".join(statistics(run, stem)))
        for stem in ("table07", "table10"):
            if (run / f"{stem}.csv").exists():
                print("\n".join(best(run, stem)))


if __name__ == "__main__":
    main(sys.argv[1:])
