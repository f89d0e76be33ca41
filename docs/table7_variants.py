"""Which loop and cost definitions reproduce Dakua & Pati's printed cost values? (docs/reproduction.md)

The paper's Table 7 prints, per cost, the best PID and its cost value J; Table 10 the best FOPID (no J, but
the minima of Tables 8 and 9 are those rows' J). The step specifications of both tables reproduce on our
loops (derivative on the measurement for Table 7, on the error for Table 10), the printed J values do not.
This script evaluates the paper's own gains under the plausible variants of what the paper leaves unsaid and
prints J(variant) / J(paper) for each row:

* ``base``: our loop and definitions (20 s horizon, dt = 1 ms, exact FOH with the start sub-steps,
  integrals from t = 0, the step at t = 0, MATLAB stepinfo specifications for ZLG);
* ``step@1s``: the step applied at t = 1 s, as Simulink's Step block does by default ("Step time" 1), with
  the time weight of ITSE / ITAE taken from the simulation clock: ITSE' = ITSE + 1 * ISE,
  ITAE' = ITAE + 1 * IAE (exact: the error is zero before the step);
* ``T=10``, ``T=5``: shorter horizons;
* ``deriv-err`` / ``deriv-meas``: the derivative on the other signal;
* ``no-substeps``: a plain fixed step of 1 ms without the start sub-steps (a Simulink fixed-step run);
* ``H=0.025`` / ``H=0.1``: the other reading of the backlash width (total vs half width);
* ``ZLG-first-entry``: ZLG with the settling time taken as the *first* entry into the 2 % band (a naive
  settling time, which ignores a later excursion outside the band).

Run: ``.venv/bin/python docs/table7_variants.py`` (about a minute).
"""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np

from fopidlab.config import load_config
from fopidlab.sim.engine import SimulationSettings, simulate
from fopidlab.tuning.costs import outcome_specs, zlg_value

ROOT = Path(__file__).resolve().parents[1]
REF = json.loads((ROOT / "fopidlab" / "reference" / "dakua_pati_tuning.json").read_text())
COSTS = ("ISE", "IAE", "ITSE", "ITAE", "ZLG")


def first_entry(t: np.ndarray, y: np.ndarray, band: float = 0.02) -> np.ndarray:
    """First time each response is within ``band`` of its final value (not necessarily staying there)."""
    yf = y[:, -1:]
    inside = np.abs(y - yf) <= band * np.abs(yf)
    idx = np.argmax(inside, axis=1)
    return t[idx]


def evaluate(
    loop, thetas: np.ndarray, s: SimulationSettings, step_time: float = 0.0
) -> dict[str, np.ndarray]:
    out = simulate(loop, thetas, s, full=True)
    sp = outcome_specs(out)
    res = {
        "ISE": out.ise, "IAE": out.iae,
        "ITSE": out.itse + step_time * out.ise, "ITAE": out.itae + step_time * out.iae,
        "ZLG": zlg_value(sp.rise_time, sp.settling_time, sp.overshoot_pct, sp.steady_state_error),
        "ZLG-first-entry": zlg_value(sp.rise_time, first_entry(out.t_rec, out.y_rec), sp.overshoot_pct,
                                     sp.steady_state_error),
        "Tr": sp.rise_time, "Ts": sp.settling_time, "Mp": sp.overshoot_pct,
    }  # fmt: skip
    return res


def variants(config: str):
    cfg = load_config(ROOT / "configs" / config)
    base_s = copy.copy(cfg.settings)
    base_s.reference, base_s.initial_output = "step", 0.0
    other = "error" if cfg.loop.controller.derivative_on == "measurement" else "measurement"
    out = {"base": (cfg.loop, base_s, 0.0), "step@1s": (cfg.loop, base_s, 1.0)}
    for T in (10.0, 5.0):
        s = copy.copy(base_s)
        s.t_final = T
        out[f"T={T:g}"] = (cfg.loop, s, 0.0)
    loop = copy.deepcopy(cfg.loop)
    loop.controller.derivative_on = other
    out[f"deriv-{other[:4]}"] = (loop, base_s, 0.0)
    s = copy.copy(base_s)
    s.substeps = 1
    out["no-substeps"] = (cfg.loop, s, 0.0)
    for H in (0.025, 0.1):
        loop = copy.deepcopy(cfg.loop)
        loop.nonlinearities[0] = dataclasses.replace(loop.nonlinearities[0], H=H)
        out[f"H={H:g}"] = (loop, base_s, 0.0)
    return out


def table7() -> None:
    rows = REF["table07"]["rows"]
    th = np.array([[rows[c]["kp"], rows[c]["ki"], rows[c]["kd"]] for c in COSTS])
    paper = np.array([rows[c]["J"] for c in COSTS])
    print("Table 7 (PID, paper's gains per row): J(variant) / J(paper) for the row's own cost")
    print(f"{'variant':16s}" + "".join(f"{c:>9s}" for c in COSTS) + "   Tr(ISE row)  Mp(ISE row)")
    for name, (loop, s, t0) in variants("backlash_pid.yaml").items():
        r = evaluate(loop, th, s, t0)
        ratios = [r[c][i] / paper[i] for i, c in enumerate(COSTS)]
        print(
            f"{name:16s}"
            + "".join(f"{x:9.3f}" for x in ratios)
            + f"   {r['Tr'][0]:8.3f}     {r['Mp'][0]:8.3f}"
        )
        if name == "base":
            fe = r["ZLG-first-entry"][4] / paper[4]
            print(f"{'  ZLG first-entry':16s}{'':36s}{fe:9.3f}")


def table10() -> None:
    rows = REF["table10"]["rows"]
    labels = [f"{c}-{k}" for c in COSTS for k in (1, 2)]
    th = np.array([[rows[r][n] for n in ("kp", "ki", "kd", "lam", "mu")] for r in labels])
    t8, t9 = REF["table08"]["rows"], REF["table09"]["rows"]
    paper = np.array([min((t8 if r.endswith("1") else t9)[r[:-2]]["min"]) for r in labels])
    print(
        "\nTable 10 (FOPID, paper's gains per row): J(variant) / min of Table 8 (-1) or 9 (-2) for that cost"
    )
    print(f"{'variant':16s}" + "".join(f"{r:>8s}" for r in labels))
    for name, (loop, s, t0) in variants("backlash_fopid.yaml").items():
        r = evaluate(loop, th, s, t0)
        ratios = [r[lab[:-2]][i] / paper[i] for i, lab in enumerate(labels)]
        print(f"{name:16s}" + "".join(f"{x:8.3f}" for x in ratios))
        if name == "base":
            fe = [r["ZLG-first-entry"][i] / paper[i] for i in (8, 9)]
            print(f"{'  ZLG first-entry':16s}{'':64s}" + "".join(f"{x:8.3f}" for x in fe))


if __name__ == "__main__":
    table7()
    table10()
