"""Model-discrepancy diagnosis: what a simulation gets wrong on measured data, why, what fixing it gains.

Given a nominal model (the config schema's ``plant``, optional ``nonlinearity`` and ``controller``) and a
measured record, :func:`diagnose`

1. simulates the nominal model on the record's own input (open loop: the measured ``u`` drives the plant;
   closed loop: the model's controller closes the loop on the measured reference ``r``) and compares it with
   the measured output: NRMSE fit as MATLAB's ``compare``, RMSE, step characteristics or the steady
   oscillation, and MATLAB-``resid``-style residual tests;
2. fits every extension of a catalogue (:data:`EXTENSIONS`: dead time, extra first-order lag, gain error,
   output offset, backlash, dead zone, actuator saturation, input quantization, the sensor's range, lag and
   resolution, Wiener and Hammerstein level-dependent gains, Coulomb friction with its Stribeck
   refinement, ...), each one or two scalar parameters, on the *fit* part of the record and scores it on
   the *held-out* part;
3. names a cause only when its held-out improvement is significant, else ``none``; a second effect is added
   by forward selection with a beam;
4. builds the extended model (the nominal model plus the effects found, :func:`extended_loop`) that
   ``fopidlab simulate`` and ``fopidlab run`` load, and, for closed-loop data, re-tunes the controller on it
   (:func:`retune_on`, through the tuning study).

Without a record, ``diagnose.target`` (measured overshoot and settling time) makes :func:`match_step_specs`
scan the extensions for the step response that shows them (Sousa & Barreto's incubator, docs/case-studies.md).

The package, one module per step (each imports only the ones before it):

* :mod:`.extensions` -- the catalogue of effects and the extended loop;
* :mod:`.settings` -- the ``diagnose`` config section;
* :mod:`.data` -- loading and cleaning a record;
* :mod:`.replay` -- replaying a model on a record: the record simulators (open and closed loop) and
  :class:`ModelSimulator`; :mod:`.friction` and :mod:`.stribeck` -- friction through the engine's loop and
  the Stribeck curve tried on top of it; :mod:`.direct` -- a closed-loop record diagnosed from its measured
  controller output (``closed_loop: direct``);
* :mod:`.export` -- JSON-able values and the loop as config sections;
* :mod:`.identifiability` -- what a record cannot pin down (bounds, data-bounded sizes, inseparable pairs);
* :mod:`.fit` -- fitting the extensions (the fitter, the joint re-fit with the model's parameters);
* :mod:`.significance` -- the statistics that judge a fit (held-out test, remaining input-driven structure,
  noise-model check);
* :mod:`.selection` -- the selection of the cause and the verdict (:func:`diagnose`);
* :mod:`.choice` -- the pick among candidates, the nested F test, forward selection's second step;
* :mod:`.retune` -- re-tuning the controller on the extended model;
* :mod:`.report` -- diagnosis.json, report.md, extended_model.yaml, figures, the printed summary;
* :mod:`.specmatch` -- spec matching without a record;
* :mod:`.run` -- the entry points (:func:`load_model`, :func:`run_diagnosis`).

The seeded validation sweep is not library code: ``benchmarks/diagnosis_sweep.py`` (its cases and records)
and ``docs/diagnosis_sweep.py`` (the script that runs it, docs/case-studies.md).

The residual statistics live in :mod:`fopidlab.sysid.residuals` (shared with the ARX identification), the
BLAS thread switch in :mod:`fopidlab.threads`.
"""

from fopidlab.diagnosis import fractional_order as _fractional_order  # noqa: F401  (registers the extension)
from fopidlab.diagnosis.choice import PARSIMONY
from fopidlab.diagnosis.data import Data, StepInfo, load_data, reference_step
from fopidlab.diagnosis.export import loop_to_dict
from fopidlab.diagnosis.extensions import CAUSES, EXTENSIONS, Context, Extension, extended_loop, resolvable
from fopidlab.diagnosis.fit import Candidate, Fitter
from fopidlab.diagnosis.replay import ModelSimulator, simulate_closed_loop
from fopidlab.diagnosis.report import (
    compact_summary,
    diagnosis_summary,
    extended_model_document,
    format_summary,
    report_markdown,
    write_outputs,
)
from fopidlab.diagnosis.retune import retune_controller, retune_on, spec_of
from fopidlab.diagnosis.run import load_model, resolve_data_path, run_diagnosis
from fopidlab.diagnosis.selection import Diagnosis, diagnose
from fopidlab.diagnosis.settings import DiagnosisSettings, RetuneSettings, SpecTarget, parse_diagnose_section
from fopidlab.diagnosis.specmatch import match_step_specs, run_spec_match
from fopidlab.sysid.residuals import autocorrelation, cross_correlation, nrmse_fit, residual_tests

_spec_of = spec_of  # the name tests/test_diagnosis.py imports (from before the package split)

__all__ = [
    "CAUSES",
    "EXTENSIONS",
    "PARSIMONY",
    "Candidate",
    "Context",
    "Data",
    "Diagnosis",
    "DiagnosisSettings",
    "Extension",
    "Fitter",
    "ModelSimulator",
    "RetuneSettings",
    "SpecTarget",
    "StepInfo",
    "autocorrelation",
    "compact_summary",
    "cross_correlation",
    "diagnose",
    "diagnosis_summary",
    "extended_loop",
    "extended_model_document",
    "format_summary",
    "load_data",
    "load_model",
    "loop_to_dict",
    "match_step_specs",
    "nrmse_fit",
    "parse_diagnose_section",
    "reference_step",
    "report_markdown",
    "residual_tests",
    "resolvable",
    "resolve_data_path",
    "retune_controller",
    "retune_on",
    "run_diagnosis",
    "run_spec_match",
    "simulate_closed_loop",
    "spec_of",
    "write_outputs",
]
