"""The Stribeck curve in the diagnosis (issue 18, item 2: "and Stribeck, where the data support it"): tried
on top of Coulomb friction, kept only when it beats Coulomb significantly. Records: the friction stage of
the mechanism sweep (:func:`benchmarks.diagnosis_sweep.friction_stage`: 1 / (2 s + 0.5), dt 0.1 s, 300
samples, an engine-free Euler integration with the breakaway rule, :func:`stage_oracle`)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.diagnosis_sweep import friction_closed, friction_stage
from fopidlab.diagnosis import diagnose
from fopidlab.diagnosis.fit import Fitter
from fopidlab.diagnosis.identifiability import tried_extensions
from fopidlab.diagnosis.replay import ModelSimulator
from fopidlab.diagnosis.settings import DiagnosisSettings, RefitSettings

#: the Coulomb curve's closest shapes and the Stribeck companion
NAMES = ("friction", "stribeck", "gain", "dead_zone", "backlash")


def _settings(names: tuple[str, ...] = NAMES) -> DiagnosisSettings:
    return DiagnosisSettings(extensions=names, refit=RefitSettings(enabled=False))


@pytest.mark.parametrize("seed,noise", [(30, 0.01), (31, 0.03), (32, 0.03)])
def test_stribeck_is_named_and_fc_fs_vs_recovered(seed, noise):
    """A Stribeck curve (Fc in [0.8, 1.5], Fs = Fc x [1.4, 1.8], vs in [0.3, 0.8], drawn by the sweep's
    generator), noise 1 % / 3 %: named as friction + its Stribeck parameters, Fc, Fs and vs each within
    10 % of the truth the record was simulated with. Seed 32 at 3 % is the round-4 sweep's miss (Fs 21.7 %,
    vs 35 % off when the curve was sized on the fit blocks: docs/diagnosis.md, "Stribeck friction")."""
    case = friction_stage("stribeck", seed, noise, 300)
    d = diagnose(case.nominal, case.data, _settings())
    p, t = d.parameters, case.truth
    assert d.verdict == "cause" and set(p) == {"friction", "stribeck", "stribeck_velocity"}, d.steps
    assert abs(p["friction"] / t["friction"] - 1.0) <= 0.10
    fs, fs_true = p["friction"] + p["stribeck"], t["friction"] + t["stribeck"]
    assert abs(fs / fs_true - 1.0) <= 0.10
    assert abs(p["stribeck_velocity"] / t["stribeck_velocity"] - 1.0) <= 0.10


@pytest.mark.parametrize("seed,noise", [(30, 0.01), (32, 0.03)])
def test_pure_coulomb_record_claims_no_stribeck(seed, noise):
    """The same stage with Coulomb friction only: plain friction is reported (the Stribeck curve does not
    beat it by the F test with its two parameters), Fc within 10 %."""
    case = friction_stage("friction", seed, noise, 300)
    d = diagnose(case.nominal, case.data, _settings())
    assert d.verdict == "cause" and set(d.parameters) == {"friction"}, d.steps
    assert abs(d.parameters["friction"] / case.truth["friction"] - 1.0) <= 0.10


def test_stribeck_is_a_companion_never_tried_alone():
    """The companions are not stage-one candidates (tried_extensions drops them without a note); without
    ``stribeck`` in the catalogue a Stribeck record is reported as Coulomb friction."""
    names, notes = tried_extensions(["friction", "stribeck", "stribeck_velocity", "gain"], "open")
    assert names == ["friction", "gain"] and notes == []
    case = friction_stage("stribeck", 30, 0.01, 300)
    d = diagnose(case.nominal, case.data, _settings(("friction", "gain")))
    assert set(d.parameters) == {"friction"}, d.steps


def test_stribeck_closed_loop_record_sized_on_the_whole_record():
    """The Stribeck curve in the digital PI velocity loop (:func:`friction_closed`, seed 30, noise 3 %),
    diagnosed directly: Fc, Fs and vs within 10 % of the generator's truth. Sized on the fit blocks, the
    round-4 sweep had Fc 12.8 % and vs 26 % off: the fit blocks' two minima along the ridge have nearly
    the same SSE; the whole record tells them apart."""
    case = friction_closed("stribeck_closed", 30, 0.03, 300)
    s = DiagnosisSettings(extensions=NAMES, refit=RefitSettings(enabled=False), closed_loop="direct")
    d = diagnose(case.nominal, case.data, s)
    p, t = d.parameters, case.truth
    assert d.verdict == "cause" and set(p) == {"friction", "stribeck", "stribeck_velocity"}, d.steps
    for k in ("friction", "stribeck_velocity"):
        assert abs(p[k] / t[k] - 1.0) <= 0.10, (k, p[k], t[k])
    fs, fs_true = p["friction"] + p["stribeck"], t["friction"] + t["stribeck"]
    assert abs(fs / fs_true - 1.0) <= 0.10


def test_whole_record_fitter_counts_every_sample():
    """:meth:`Fitter.on_whole_record` sums the squared errors of every sample: its SSE is the fit and the
    held-out SSEs of the fitter it was made from added (the same simulation), and it leaves that fitter's
    split alone."""
    case = friction_stage("stribeck", 32, 0.03, 300)
    s = _settings()
    f = Fitter(ModelSimulator(case.nominal, case.data, s), s)
    whole = f.on_whole_record()
    sf, sh, yh = f.evaluate([case.truth])
    sw, _, _ = whole.evaluate([case.truth])
    assert whole.fit_mask.all() and not whole.hold_mask.any() and 0 < f.fit_mask.sum() < f.y.size
    assert np.isclose(sw[0], sf[0] + sh[0], rtol=1e-12)
    assert np.isclose(sw[0], float(np.sum((case.data.y - yh[0]) ** 2)), rtol=1e-12)
