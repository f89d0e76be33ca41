"""Where the kernel's time goes (docs/performance.md): the bench loops with parts removed, interleaved
rounds, best of 3.

    .venv/bin/python docs/performance.py [P [t_final]]      # from the repository root; default 512, 5 s
"""

from __future__ import annotations

import sys
import time

import numpy as np

from fopidlab.models.controllers import FOPID, PID
from fopidlab.models.nonlinearities import Backlash
from fopidlab.models.plants import DcMotorPlant
from fopidlab.sim.engine import Loop, SimulationSettings, simulate

P = int(sys.argv[1]) if len(sys.argv) > 1 else 512
T = float(sys.argv[2]) if len(sys.argv) > 2 else 5.0
rng = np.random.default_rng(0)
thp = rng.uniform(0, 75, (P, 3))
thf = np.column_stack([rng.uniform(0, 75, (P, 3)), rng.uniform(0, 1, (P, 2))])
bl = [Backlash(H=0.05, k=1.0)]
pidc = PID(N_F=1000.0, derivative_on="measurement")
fopc = FOPID(N_F=1000.0, derivative_on="error")
thP = thp.copy()
thP[:, 1:] = 0.0  # P only: no modes, no sub-steps
cases = {
    "pid": (Loop(DcMotorPlant(), pidc, bl), thp),
    "pid_no_backlash": (Loop(DcMotorPlant(), pidc), thp),
    "p_only (no modes, no substeps)": (Loop(DcMotorPlant(), pidc, bl), thP),
    "fopid": (Loop(DcMotorPlant(), fopc, bl), thf),
    "fopid_no_backlash": (Loop(DcMotorPlant(), fopc), thf),
}
s = SimulationSettings(t_final=T)
for lp, th in cases.values():
    simulate(lp, th[:2], SimulationSettings(t_final=0.01))
best = {k: 1e9 for k in cases}
for _ in range(3):
    for k, (lp, th) in cases.items():
        t0 = time.perf_counter()
        simulate(lp, th, s)
        best[k] = min(best[k], time.perf_counter() - t0)
modes = fopc.population_modes(thf)
n_modes = int((modes.c != 0).sum(axis=1).max())
n_cplx = int(((modes.c != 0) & (np.abs(modes.poles.imag) > 0)).sum(axis=1).max())
print(f"fopid modes per candidate: {n_modes} ({n_cplx} complex)")
for k in cases:
    ns = best[k] / P / (T / 1e-3) * 1e9
    print(f"{k:32s} {P / best[k]:8.0f} sims/s  {ns:6.1f} ns per candidate-step (steps of dt)")
