"""A multi-step (k-step-ahead) prediction-error check of the diagnosis' candidates (issue 18, round 4):
is there evidence for a cause on the TCLab 1 s record and the cascaded tanks that the one-step test
misses, and what do coloured null records give under the same criterion?

For each model the output error v gets its noise model H = C / A (fitted on the fit blocks,
fopidlab.diagnosis.noise), and its k-step-ahead prediction errors are F_k(q) H^-1(q) v, F_k the first k
terms of H's impulse response (Ljung, System Identification, 2nd ed., sec. 3.2): k = 1 is the diagnosis'
one-step test, k -> infinity the output error. Nominal and candidate are compared on the held-out blocks by
the Diebold-Mariano test (one-sided; the loss differential's variance by Newey-West with min(k - 1, 50)
lags), for the three candidates of lowest held-out output-error SSE.

    PYTHONPATH=. .venv/bin/python docs/diagnosis_kstep.py real   # TCLab 1 s (../shared/realdata), the tanks
    PYTHONPATH=. .venv/bin/python docs/diagnosis_kstep.py null   # null records, AR(1) 0.95 / 0.8, 10 %

The tanks are read from $FOPIDLAB_PUBLIC_RECORDS (default ../shared/realdata_public; docs/public_records.py).
"""

import math
import os
import sys
from pathlib import Path

import numpy as np
import scipy.signal
import scipy.stats

# run as a script, docs/ comes first on sys.path and its benchmarks.py would shadow benchmarks/
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.diagnosis_sweep import first_order_open
from fopidlab.diagnosis import DiagnosisSettings, diagnose, load_data, load_model
from fopidlab.diagnosis.data import combine_records
from fopidlab.diagnosis.fit import Fitter
from fopidlab.diagnosis.noise import fit_noise_model
from fopidlab.diagnosis.replay import ModelSimulator


def kstep(v, fit, k):
    nm = fit_noise_model(v, fit)
    w = nm.whiten(v)
    imp = np.zeros(k)
    imp[0] = 1.0
    h = scipy.signal.lfilter(np.asarray(nm.c), np.asarray(nm.a), imp)
    return scipy.signal.lfilter(h, [1.0], w)


def dm(e0, e1, hold, L):
    d = (e0**2 - e1**2)[hold]
    n = d.size
    dbar = d.mean()
    x = d - dbar
    g = [np.dot(x[j:], x[: n - j]) / n for j in range(L + 1)]
    var = g[0] + 2 * sum((1 - j / (L + 1)) * g[j] for j in range(1, L + 1))
    z = dbar / math.sqrt(max(var, 1e-300) / n)
    return z, float(scipy.stats.norm.sf(z)), dbar / np.mean((e0**2)[hold])


def analyse(nominal, data, s, label):
    d = diagnose(nominal, data, s)
    f = Fitter(ModelSimulator(nominal, data, s), s)
    y = data.y
    y0 = f.sim.run([{}])[0][0]
    cands = sorted(
        [c for c in d.candidates if (np.isfinite(c.sse_hold) and c.effects) or c.plant is not None],
        key=lambda c: c.sse_hold,
    )[:3]
    print(label, d.verdict, d.parameters)
    for c in cands:
        yc = (c.fitter or f).sim.run([c.effects])[0][0]
        out = []
        for k in (1, 5, 20, 50, 10**6):
            kk = min(k, y.size)
            e0 = kstep(y - y0, f.fit_mask, kk)
            e1 = kstep(y - yc, f.fit_mask, kk)
            _z, p, rel = dm(e0, e1, f.hold_mask, min(kk - 1, 50) if kk > 1 else 0)
            out.append(f"k{k if k < 10**6 else 'inf'}: rel {rel:+.2f} p {p:.2g}")
        print(
            "   ",
            c.label(),
            f"sse_rel {c.rel_improvement:.2f} p1 {c.p_value:.2g} |",
            "; ".join(out),
            flush=True,
        )


which = sys.argv[1]
if which == "real":
    P = Path(os.environ.get("FOPIDLAB_PUBLIC_RECORDS", "../shared/realdata_public"))
    for model, recs in [
        ("configs/diagnose_tclab.yaml", None),
        (
            "configs/models/tanks_arx221.yaml",
            ["public_cascaded_tanks/tanks_est.csv", "public_cascaded_tanks/tanks_val.csv"],
        ),
    ]:
        loop, s, _ = load_model(model)
        paths = [P / r for r in recs] if recs else [s.data]
        analyse(loop, combine_records([load_data(p, "open", s) for p in paths]), s, model)
else:
    for seed in (20, 21, 22):
        for colour in ("ar1_0.95", "ar1_0.8"):
            c = first_order_open("none", seed, 0.1, 300, colour=colour)
            analyse(c.nominal, c.data, DiagnosisSettings(), f"null {seed} {colour}")
