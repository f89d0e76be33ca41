"""The diagnosis' own noise model (issue 18 item 1) and the mechanisms it added (item 2).

Noise model: ARMA coefficients recovered from sequences filtered through known polynomials (the polynomials
are the reference, scipy's ``lfilter`` the generator); resid's rule that a coloured disturbance is the noise
model's business; the coloured-noise calibration cases of :mod:`benchmarks.diagnosis_sweep` (AR(1) up to
0.95, ARMA(2,1)): no cause on null records, a dead time within one sample on 300-sample records. The full
calibration (56 null records, 56 dead-time records) is ``test_coloured_noise_calibration`` (slow).

Mechanisms: each hidden behind the linear first-order model
(:func:`benchmarks.diagnosis_sweep.mechanism_open`,
records simulated by scipy's ``lsim`` with the mechanism applied outside it), recovered within 10 % of its
drawn size. The fast versions search the mechanism among the catalogue entries closest to it (the whole
catalogue: ``test_mechanism_sweep``, slow).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
import scipy.signal

import fopidlab.diagnosis.noise as noise
from benchmarks.diagnosis_sweep import (
    coloured_cases,
    coloured_sweep,
    first_order_open,
    judge,
    mechanism_open,
    mechanism_sweep,
)
from fopidlab.diagnosis import DiagnosisSettings, diagnose
from fopidlab.diagnosis.extensions import _play, rate_limited
from fopidlab.diagnosis.fit import Fitter, prediction_error_estimate, remaining_structure
from fopidlab.diagnosis.noise import NoiseModel, fit_noise_model, prewhiten
from fopidlab.diagnosis.replay import ModelSimulator
from fopidlab.diagnosis.settings import RefitSettings

MASK = (np.arange(2000) * 16 // 2000) % 2 == 0


@pytest.mark.parametrize(
    "a, c, order",
    [([1.0, -0.95], [1.0], (1, 0)), ([1.0, -1.2, 0.5], [1.0, 0.4], (2, 1)), ([1.0], [1.0], (0, 0))],
)
def test_noise_model_recovers_the_generating_polynomials(a, c, order):
    """v = C / A w with w white (seeded): BIC picks the generating order on 1000 fit samples and the
    coefficients come back within 0.08 (their standard errors are ~0.01-0.03 at this length)."""
    rng = np.random.default_rng(7)
    v = scipy.signal.lfilter(c, a, rng.normal(size=2000))
    nm = fit_noise_model(v, MASK)
    assert nm.order == order
    assert np.allclose(nm.a, a, atol=0.08) and np.allclose(nm.c, c, atol=0.08)
    w = nm.whiten(v)
    assert abs(np.var(w[~MASK]) - 1.0) < 0.15  # the one-step errors are the unit innovations


def test_prewhitened_errors_of_the_right_model_are_white_and_scale_free():
    """Prewhitening AR(1) 0.95 noise: the held-out one-step errors' lag-1 autocorrelation is within the
    99 % band (2.58 / sqrt(1000)), while the raw noise's is ~0.95."""
    rng = np.random.default_rng(3)
    v = scipy.signal.lfilter([1.0], [1.0, -0.95], rng.normal(size=2000))
    w = prewhiten(v, MASK, ~MASK).w[~MASK]
    r1 = float(np.corrcoef(w[1:], w[:-1])[0, 1])
    assert abs(r1) < 2.58 / math.sqrt(w.size)
    assert float(np.corrcoef(v[1:], v[:-1])[0, 1]) > 0.85


def test_remaining_structure_sees_a_resonance_the_noise_model_half_whitens():
    """An unmodelled resonance (0.5 rad/s, damping 0.1) behind the first-order model: the nominal's noise
    model takes its poles, but the prewhitened generic output-error correction still predicts the held-out
    errors (p < alpha); on the null record it does not."""
    s = DiagnosisSettings()
    for hidden, expected in (("resonance", True), ("none", False)):
        c = first_order_open(hidden, 10, 0.03, 300)
        f = Fitter(ModelSimulator(c.nominal, c.data, s), s)
        yh = f.sim.run([{}])[0][0]
        assert remaining_structure(f, yh, c.data.input, s)["predictable"] is expected


@pytest.mark.parametrize("colour", ["ar1_0.95", "arma21"])
def test_coloured_null_record_names_no_cause(colour):
    """A null record of 300 samples with coloured noise of 10 % of the output's spread: no cause; the
    nominal's noise model is coloured (reported), the verdict ``none``. The catalogue entries a slow
    disturbance can mimic are searched (the whole catalogue: ``test_coloured_noise_calibration``)."""
    case = next(coloured_cases((20,), colours=(colour,), noises=(0.1,), hidden=("none",)))
    slow = ("dead_time", "lag", "gain", "offset", "sensor_drift", "sensor_lag")  # what coloured noise mimics
    d = diagnose(
        case.nominal, case.data, DiagnosisSettings(extensions=slow, refit=RefitSettings(enabled=False))
    )
    assert d.verdict == "none" and not d.parameters
    assert d.residual_nominal["noise_model"]["ar_order"] >= 1


def test_dead_time_in_ar1_095_noise_on_300_samples_within_one_sample():
    """The issue's short record: a dead time (1-4 s, dt 0.5 s) behind the first-order model, AR(1) 0.95
    noise of 10 % of the output's spread: named, within one sample."""
    case = next(coloured_cases((21,), colours=("ar1_0.95",), noises=(0.1,), hidden=("dead_time",)))
    d = diagnose(case.nominal, case.data)
    row = judge(case, d)
    assert d.verdict == "cause" and "dead_time" in d.parameters, d.steps
    assert row.errors["dead_time"] <= 1.0


@pytest.mark.parametrize(
    "seed, colour, noise",
    [(24, "ar1_0.8", 0.1), (25, "ar1_0.8", 0.1), (26, "ar1_0.95", 0.1), (23, "ar1_0.95", 0.1)],
)
def test_dead_time_in_coloured_noise_is_named_alone(seed, colour, noise):
    """Four records of the coloured calibration (docs/diagnosis.md) that named a spurious second effect, a
    lag or no cause before issue 18's nested second-effect test, likelihood pick and prediction-error
    sizes: the dead time alone, within one sample. Seed 24: dead time + a rate limit at p = 3.2e-4 against
    the dead time alone (now below alpha / m for none of the m second effects tried); seed 25: a lag of
    1.52 s (its held-out output-error SSE 12 % below the dead time's, its prewhitened one 2.3 % above);
    seed 26: dead time + a quantizer tested against a rate limit (p = 2.9e-8), where the quantizer added
    nothing to the dead time; seed 23: `unexplained`, the dead time fitted 0.69 sample short by output
    error and the static input correction still predicting that misfit."""
    case = next(coloured_cases((seed,), colours=(colour,), noises=(noise,), hidden=("dead_time",)))
    d = diagnose(case.nominal, case.data)
    row = judge(case, d)
    assert d.verdict == "cause" and set(d.parameters) == {"dead_time"}, d.steps
    assert row.errors["dead_time"] <= 1.0


def test_prediction_error_size_under_slow_noise():
    """The coloured calibration's dead-time record of seed 23 (AR(1) 0.95, 10 %, 300 samples; the truth is
    the generator's): the output-error fit of the dead time on the fit blocks is 0.69 sample short, the
    prediction-error estimate under that fit's own AR(1) noise model (:func:`prediction_error_estimate`)
    within 0.2 sample, and it lowers the held-out prewhitened SSE. With a white noise model the two
    criteria are one: nothing changes."""
    case = next(coloured_cases((23,), colours=("ar1_0.95",), noises=(0.1,), hidden=("dead_time",)))
    s = DiagnosisSettings()
    f = Fitter(ModelSimulator(case.nominal, case.data, s), s)
    ref0 = f.score({}, (math.inf, math.inf, None)).ref
    oe = f.score(f.fit_one({}, "dead_time"), ref0)
    truth, dt = case.truth["dead_time"], case.data.dt
    assert abs(oe.effects["dead_time"] - truth) / dt > 0.5 and not oe.noise.white
    pe, note = prediction_error_estimate(f, oe)
    assert abs(pe["dead_time"] - truth) / dt < 0.2 and note.startswith("sizes estimated by prediction")
    assert f.score(pe, ref0).sse_white < oe.sse_white
    white = dataclasses.replace(oe, noise=NoiseModel(sigma2=1.0))
    assert prediction_error_estimate(f, white) == (oe.effects, "")


@functools.cache
def coloured_rows() -> tuple:
    """The coloured-noise sweep once per session (352 s CPU): 7 seeds x AR(1) 0.5 / 0.8 / 0.95, ARMA(2,1) x
    noise 3 %, 10 %, 300 samples, null and dead-time records (benchmarks/diagnosis_sweep.py)."""
    return tuple(coloured_sweep())


@pytest.mark.slow
def test_coloured_noise_calibration():
    """56 null records with coloured noise: at most 1 % false causes (issue 18 acceptance; none of 56)."""
    null = [r for r in coloured_rows() if r.case.hidden == "none"]
    assert len(null) >= 50
    assert sum(r.verdict == "cause" for r in null) <= 0.01 * len(null)


@pytest.mark.slow
def test_coloured_noise_delay_records_named_within_one_sample():
    """The 56 dead-time records of the same sweep: each names the dead time alone, within one sample
    (docs/diagnosis.md, "The verdict statistics, round 4": 56 of 56; round 3 named a second effect on 4 and
    a lag on 1, the strict xfail this test was)."""
    delay = [r for r in coloured_rows() if r.case.hidden == "dead_time"]
    assert len(delay) >= 50
    assert all(set(r.parameters) == {"dead_time"} for r in delay), [r.found for r in delay if not r.right]
    assert all(r.right and r.errors["dead_time"] <= 1.0 for r in delay)


def test_mechanism_operators_match_their_definitions():
    """The rate limiter and the play operator against hand-worked sequences: a unit step limited to 0.25
    per sample ramps 0.25, 0.5, 0.75, 1; a play of half-width 0.5 holds 0 until the input passes 0.5 and
    holds 1.5 on the way down until the input passes 1."""
    assert np.allclose(rate_limited(np.ones(5), 0.5, 0.5), [0.25, 0.5, 0.75, 1.0, 1.0])
    x = np.array([0.0, 0.4, 1.0, 2.0, 1.8, 1.2, 0.5])
    assert np.allclose(_play(x[None, :], np.array([[0.5]]))[0], [0.0, 0.0, 0.5, 1.5, 1.5, 1.5, 1.0])


#: each mechanism with the catalogue entries that mimic it most (the fast tests' search)
CONFUSERS = {
    "sensor_fold": ("gain", "offset", "output_map", "sensor_clip"),
    "sensor_hysteresis": ("dead_time", "lag", "backlash", "sensor_lag"),
    "sensor_drift": ("offset", "gain", "lag"),
    "rate_limit": ("dead_time", "lag", "sensor_lag", "backlash"),
    # the combinations of two of issue 18 (both effects searched as a pair by the forward selection)
    "friction+offset": ("gain", "dead_zone"),
    "dead_time+saturation": ("lag", "gain", "dead_zone"),
}


def relative_errors(case, d) -> dict[str, float]:
    """Each hidden parameter's relative error (the dead time too: "within 10 % of its size")."""
    return {k: abs(d.parameters[k] - v) / abs(v) for k, v in case.truth.items() if k in d.parameters}


@pytest.mark.parametrize("hidden", list(CONFUSERS))
def test_mechanism_is_named_within_ten_percent(hidden):
    """Each new mechanism hidden behind the first-order model (600 samples; the friction stage 300),
    noise 3 %: named among its closest catalogue shapes, its size within 10 %; a combination of two named
    as the pair, each size within 10 %."""
    case = mechanism_open(hidden, 30, 0.03, 300 if hidden.startswith("friction") else 600)
    names = tuple(hidden.split("+"))
    s = DiagnosisSettings(extensions=(*names, *CONFUSERS[hidden]), refit=RefitSettings(enabled=False))
    d = diagnose(case.nominal, case.data, s)
    assert d.verdict == "cause" and set(d.parameters) == set(names), d.steps
    errors = relative_errors(case, d)
    assert set(errors) == set(names) and all(e <= 0.10 for e in errors.values()), errors


def test_pair_with_no_single_effect_significant_is_found_behind_weaker_heads():
    """Friction + a sensor offset of one output standard deviation (the friction stage, seed 31, noise 1 %:
    the mechanism sweep's miss of round 3, docs/diagnosis.md): no single effect is significant, friction
    alone (0.63 N for 1.29 N) ranks fifth of six singles by held-out SSE, so a look-ahead grown from the 3
    best (saturation, gain, quantizer) never tries it; grown from 2 x beam heads with each head's best pair
    refined, the pair is named, each size within 1 % (friction 1.2874 for 1.2855, offset -1.0834 for
    -1.0821)."""
    case = mechanism_open("friction+offset", 31, 0.01, 300)
    catalogue = ("saturation", "gain", "quantization", "dead_zone", "friction", "offset")
    d = diagnose(
        case.nominal, case.data, DiagnosisSettings(extensions=catalogue, refit=RefitSettings(enabled=False))
    )
    assert d.verdict == "cause" and set(d.parameters) == {"friction", "offset"}, d.steps
    assert all(e <= 0.01 for e in relative_errors(case, d).values()), relative_errors(case, d)


@pytest.mark.parametrize(
    "hidden, seed, catalogue",
    [
        # friction alone is the best of the whole catalogue's singles by held-out output-error SSE (-94 %)
        # but p = 1 by the prewhitened test; a gain is chosen, and dead zone + sensor fold was named
        ("friction+offset", 31, ("gain", "dead_zone", "sensor_fold", "friction", "offset", "saturation")),
        # the chosen single (the dead time, by its prewhitened loss) is 13th of 17 by output-error SSE and
        # was no head, nor the saturation (7th): gain + dead time was named
        ("dead_time+saturation", 32, ("dead_time", "saturation", "gain", "sensor_clip", "sensor_hysteresis")),
        # friction is chosen; with a dead zone added as a head, its pairs took the refinement places and
        # friction + offset (2nd on the friction head) kept its one-dimensional fit: friction alone was named
        ("friction+offset", 30, ("friction", "offset", "dead_zone", "sensor_clip", "gain")),
    ],
)
def test_second_effect_is_grown_on_the_chosen_and_the_best_output_error_singles(hidden, seed, catalogue):
    """The round-4 mechanism sweep's two misses (seeds 31 and 32) and the record that the wider beam first
    broke (seed 30; benchmarks/diagnosis_sweep.mechanism_open, noise 3 %, the generator's drawn sizes the
    truth): with the second effect grown on the chosen single effect and on the singles of lower held-out
    output-error SSE, significant alone or not (``choice._stage2_heads``), and each head's best pairs
    refined (``choice._ranked_on_head``), the pair is named, each size within 1 % (measured: friction
    1.8228 for 1.8173, offset 0.4516 for 0.4513; dead time 3.3979 s for 3.4055 s, saturation 0.6052 for
    0.6062; friction 1.1247 for 1.1214, offset -0.6587 for -0.6576). Each reduced catalogue holds the wrong
    answer the code gave before (checked: each case fails there); the whole catalogue is
    ``test_mechanism_sweep`` (slow)."""
    case = mechanism_open(hidden, seed, 0.03, 300 if hidden.startswith("friction") else 600)
    s = DiagnosisSettings(extensions=catalogue, refit=RefitSettings(enabled=False))
    d = diagnose(case.nominal, case.data, s)
    assert d.verdict == "cause" and set(d.parameters) == set(case.truth), d.steps
    errors = relative_errors(case, d)
    assert set(errors) == set(case.truth) and all(e <= 0.01 for e in errors.values()), errors


@pytest.mark.slow
def test_mechanism_sweep():
    """Every new mechanism (sensor fold, play, drift, rate limit, Coulomb friction, a Stribeck curve, both
    in a closed loop diagnosed directly) and the combinations friction + offset, dead time + saturation
    x 3 seeds x noise 1 %, 3 %, the whole catalogue: named, each size within 10 %."""
    rows = list(mechanism_sweep())
    assert all(r.right for r in rows), [(r.case.data.source, r.found) for r in rows if not r.right]
    # the judge's relative errors (a Stribeck curve's ``stribeck`` is its static level Fs = Fc + (Fs - Fc))
    errors = [
        r.errors[k] if k == "stribeck" else abs(r.parameters[k] - v) / abs(v)
        for r in rows
        for k, v in r.case.truth.items()
        if k in r.parameters
    ]
    assert len(errors) == sum(len(r.case.truth) for r in rows) and max(errors) <= 0.10


# --------------------------------------------------------------------------------------------------------
# the noise model's block-matrix fit against the per-block loops it replaced (fopidlab/diagnosis/noise.py)
# --------------------------------------------------------------------------------------------------------

# the per-block loops as they were (fopidlab/diagnosis/noise.py before _Pieces), verbatim but for the names

def _old_ar_ls(pieces: list[np.ndarray], p: int) -> np.ndarray:
    """AR(p) by least squares on rows whose lags lie in the same piece: [1, a1..ap]."""
    X, t = [], []
    for v in pieces:
        if v.size > p + 1:
            X.append(np.column_stack([-v[p - k : v.size - k] for k in range(1, p + 1)]))
            t.append(v[p:])
    if not X:
        return np.ones(1)
    theta, *_ = np.linalg.lstsq(np.vstack(X), np.concatenate(t), rcond=None)
    return noise._contract(np.concatenate([[1.0], theta]))


def _old_css(pieces: list[np.ndarray], a: np.ndarray, c: np.ndarray, burn: int) -> np.ndarray:
    """The prewhitened errors of every piece (its first ``burn`` samples left out)."""
    return np.concatenate([scipy.signal.lfilter(a, c, v)[burn:] for v in pieces if v.size > burn])


def _old_fit_noise_model(
    v: np.ndarray, mask: np.ndarray, orders: tuple[tuple[int, int], ...] = noise.ORDERS
) -> NoiseModel:
    """The noise model of the output error ``v`` on the samples of ``mask`` (each run of it a segment), the
    order by BIC (on the conditional sum of squares, the first 3 samples of each segment left out for all
    orders so the BICs compare the same samples). AR orders by least squares; ARMA by the conditional sum of
    squares by the iterated Hannan-Rissanen regression."""
    v = np.asarray(v, dtype=float)
    pieces = [v[s] for s in noise.segments(mask)]
    burn = max(max(p, q) for p, q in orders)
    n = sum(max(0, x.size - burn) for x in pieces)
    if n < 10 * (burn + 2) or not np.all(np.isfinite(v)):
        s2 = float(np.mean(v[mask] ** 2)) if np.all(np.isfinite(v)) and mask.any() else math.nan
        return noise.NoiseModel(sigma2=s2)
    best = None
    for p, q in orders:
        a = _old_ar_ls(pieces, p) if p else np.ones(1)
        c = np.ones(1)
        if q:
            a, c = _old_arma(pieces, p, q, burn)
        w = _old_css(pieces, a, c, burn)
        s2 = float(np.mean(w * w))
        if not (math.isfinite(s2) and s2 > 0):
            continue
        bic = n * math.log(s2) + (p + q) * math.log(n)
        if best is None or bic < best.bic:
            best = noise.NoiseModel(tuple(float(x) for x in a), tuple(float(x) for x in c), s2, bic)
    return best if best is not None else noise.NoiseModel(sigma2=float(np.mean(v[mask] ** 2)))


def _old_arma(pieces: list[np.ndarray], p: int, q: int, burn: int) -> tuple[np.ndarray, np.ndarray]:
    """ARMA(p, q) by the iterated Hannan-Rissanen regression: a long AR's one-step errors stand for the
    innovations, the ARMA regression on them is solved by least squares, and twice more with the innovations
    of the ARMA just found (Hannan & Kavalieris' refinement, which approaches the conditional least-squares
    fit without a nonlinear search; roots kept inside the circle)."""
    a = _old_ar_ls(pieces, 10)
    c = np.ones(1)
    m = max(p, q) + 10
    theta = np.zeros(p + q)
    for _ in range(3):
        X, t = [], []
        for v in pieces:
            if v.size > m + 1:
                eps = scipy.signal.lfilter(a, c, v)
                cols = [-v[m - k : v.size - k] for k in range(1, p + 1)]
                cols += [eps[m - k : v.size - k] for k in range(1, q + 1)]
                X.append(np.column_stack(cols))
                t.append(v[m:])
        if not X:
            break
        theta, *_ = np.linalg.lstsq(np.vstack(X), np.concatenate(t), rcond=None)
        a = noise._contract(np.concatenate([[1.0], theta[:p]]))
        c = noise._contract(np.concatenate([[1.0], theta[p:]]))
    return a, c


@pytest.mark.parametrize("seed", range(12))
def test_block_matrix_noise_fit_is_the_per_block_loops_bit_for_bit(seed):
    """fit_noise_model on the fit blocks as one zero-padded matrix (regressions by index, lfilter over its
    rows) against the per-block loops it replaced: the same model (coefficients, sigma2, BIC) bit for bit,
    on seeded output errors (white, AR(2), ARMA(1,1), a slow drift) under masks of 1-40 blocks of 2-400
    samples (blocks shorter than every filter, and than the AR(10) start, included)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(300, 2500))
    w = rng.normal(size=n)
    kind = seed % 4
    if kind == 1:
        v = scipy.signal.lfilter([1.0], [1.0, -1.2, 0.5], w)
    elif kind == 2:
        v = scipy.signal.lfilter([1.0, 0.6], [1.0, -0.8], w)
    elif kind == 3:
        v = 0.1 * w + np.cumsum(rng.normal(size=n)) * 0.05
    else:
        v = w
    for _ in range(4):
        mask = np.zeros(n, dtype=bool)
        i = 0
        while i < n:
            on = int(rng.integers(2, 400)) if rng.random() < 0.7 else int(rng.integers(2, 12))
            mask[i : i + on] = rng.random() < 0.6
            i += on + int(rng.integers(1, 60))
        got = noise.fit_noise_model(v, mask)
        want = _old_fit_noise_model(v, mask)
        assert dataclasses.astuple(got) == dataclasses.astuple(want) or (
            repr(dataclasses.astuple(got)) == repr(dataclasses.astuple(want))
        ), (seed, got, want)
