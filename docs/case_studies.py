"""Numbers of docs/case-studies.md that are not in the diagnose runs' own outputs: the data authors' published
models scored on the same held-out samples as fopidlab's nominal and extended models.

Run from the repository root after the four case-study runs (the recordings are read from ../shared/realdata):

    fopidlab run configs/diagnose_tclab.yaml       # etc., see docs/case-studies.md
    .venv/bin/python docs/case_studies.py

Every published model is transcribed from the recording's SOURCE.txt (which cites the authors' notebook):
TCLab's two-state fit (CpH, CpS, Ua, Ub), the DC motor notebook's dead band 4.5 V with the "overall"
33.3044/(0.2652 s + 1), and the README's model of another run (dead zone 3.5 V, delay 31.25 ms,
35.248/(0.283 s + 1)).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fopidlab.diagnosis import DiagnosisSettings, Fitter, ModelSimulator, load_data, load_model, nrmse_fit
from fopidlab.models.nonlinearities import DeadZone
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.engine import Loop

DATA = Path("../shared/realdata")


def heldout_fit(model: str, data: str, loop: Loop | None = None, effects: dict | None = None) -> float:
    nominal, settings, _ = load_model(model)
    settings = DiagnosisSettings(**{**settings.__dict__})
    d = load_data(data, "open", settings)
    sim = ModelSimulator(loop or nominal, d, settings)
    fitter = Fitter(sim, settings)
    y = sim.run([effects or {}])[0][0]
    return nrmse_fit(d.y[fitter.hold_mask], y[fitter.hold_mask])


def tclab_two_state() -> TransferFunctionPlant:
    """CpH dTH/dt = Ua (Tamb - TH) + Ub (TS - TH) + alpha P1 u ; CpS dTS/dt = Ub (TH - TS) ; T1 = TS."""
    CpH, CpS, Ua, Ub = 5.228060928587527, 1.9896637181582368, 0.041571036467889934, 0.21309424723032316
    gain = 0.00016 * 200.0
    num = [gain * Ub]
    den = np.polysub(np.polymul([CpH, Ua + Ub], [CpS, Ub]), [Ub * Ub])
    return TransferFunctionPlant(num=num, den=list(den))


def main() -> None:
    out: dict[str, dict[str, float]] = {}
    tc = "configs/models/tclab_first_order.yaml"
    two = tclab_two_state()
    num, den = two.transfer_function()
    poles = np.roots(den)
    out["tclab"] = {
        "two_state_gain": float(num[-1] / den[-1]),
        "two_state_time_constants": sorted(float(-1 / p.real) for p in poles),
        "fit_two_state_1s": heldout_fit(tc, str(DATA / "tclab_cbe30338/tclab-data-example.csv"), Loop(two)),
        "fit_two_state_10s": heldout_fit(tc, str(DATA / "tclab_cbe30338/Model_Data.csv"), Loop(two)),
    }
    dm = "configs/models/dcmotor_linear.yaml"
    run = str(DATA / "dcmotor_deadzone/run_minimal.csv")
    nb = TransferFunctionPlant(num=[33.3044], den=[0.2652, 1.0])
    readme = TransferFunctionPlant(num=[35.248], den=[0.283, 1.0], delay=0.03125)
    out["dcmotor"] = {
        "fit_notebook_deadband_4p5": heldout_fit(dm, run, Loop(nb, nonlinearities=[DeadZone(width=4.5)])),
        "fit_readme_other_run": heldout_fit(dm, run, Loop(readme, nonlinearities=[DeadZone(width=3.5)])),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
