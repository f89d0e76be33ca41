"""Fuzzing the config loader and the data loader (issue 13): generated documents either load or raise a
:class:`ConfigError` (one line at the CLI), never another exception, in bounded time and memory.

Derandomized (the same examples on every run, so CI is stable) and sized to run in well under a minute;
raise ``FUZZ_EXAMPLES`` locally for a longer search (``FUZZ_EXAMPLES=5000 pytest tests/test_fuzz.py``).
"""

from __future__ import annotations

import math
import os
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import yaml

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from fopidlab.config import COMMON_KEYS, STUDY_SECTIONS, config_from_dict, parse_yaml  # noqa: E402
from fopidlab.diagnosis.data import load_data  # noqa: E402
from fopidlab.errors import ConfigError  # noqa: E402
from fopidlab.models import controllers, nonlinearities, plants  # noqa: E402
from fopidlab.sysid.arx import read_io_csv  # noqa: E402

EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "150"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=3000,  # ms per example: a generated document must never start a long computation
    derandomize=not os.environ.get("FUZZ_RANDOM"),
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large],
)
#: the most memory one example may allocate (Python and numpy allocations, traced)
PEAK_BYTES = 200 * 2**20

FIELDS = sorted(
    {
        *COMMON_KEYS, *(k for sections in STUDY_SECTIONS.values() for k in sections), "type", "num", "den",
        "a", "b", "ts", "delay", "delay_samples", "kp", "ki", "kd", "lam", "mu", "N_F", "derivative_on",
        "approximation", "N", "band", "method", "T", "M", "wc", "H", "k", "limit", "lower", "upper", "width",
        "hysteresis", "step", "t_final", "dt", "reference", "amplitude", "initial_output", "substeps",
        "optimizers", "costs", "repeats", "agents", "iterations", "bounds", "tables", "quick", "statistics",
        "best", "data", "columns", "R_A", "L_A", "J", "B", "n",
    }
)  # fmt: skip
WORDS = sorted(
    {*plants.REGISTRY, *controllers.REGISTRY, *nonlinearities.REGISTRY, *STUDY_SECTIONS, "step", "zero",
     "error", "measurement", "oustaloup", "PSO", "ISE", "results", "../x", ""}
)  # fmt: skip

numbers = st.one_of(
    st.integers(min_value=-(10**6), max_value=10**6),
    st.integers(),  # arbitrarily long
    st.sampled_from([0, 1, 2, 10**309, -(10**400), 10**20]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e-15, 1e300, 1e7, -1.0, 0.5, 1e-3, 20.0, math.inf]),
)
#: st.text()'s default alphabet, every code point but the surrogates (category Cs), as a category filter:
#: the default (``codec="utf-8"``) makes hypothesis tabulate the codec over all 1.1 M code points (~1.5 s
#: CPU per process on a fresh clone); the same intervals, so the same derandomized examples
CHARS = st.characters(exclude_categories=["Cs"])
NAMES = st.text(alphabet=CHARS, max_size=6)
scalars = st.one_of(
    numbers, st.booleans(), st.none(), st.sampled_from(WORDS), st.text(alphabet=CHARS, max_size=20)
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=6),
        st.dictionaries(st.sampled_from(FIELDS), inner, max_size=6),
    ),
    max_leaves=40,
)
documents = st.dictionaries(st.sampled_from(FIELDS), values, max_size=8)

#: a plausible config to mutate: the fuzzer's documents start near valid ones
SEED = {
    "plant": {"type": "dc_motor", "delay": 0.01},
    "nonlinearity": {"type": "backlash", "H": 0.05, "k": 1},
    "controller": {"type": "fopid", "kp": 1, "ki": 1, "kd": 1, "lam": 0.5, "mu": 0.5},
    "simulation": {"t_final": 2, "dt": 1e-3},
}


def _load(text: str) -> None:
    """The contract under test: load or ConfigError, within the memory bound."""
    tracemalloc.start()
    try:
        try:
            config_from_dict(parse_yaml(text, "fuzz.yaml"), "fuzz.yaml")
        except ConfigError as exc:
            assert str(exc).strip(), "an empty message"
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < PEAK_BYTES, f"{peak / 2**20:.0f} MiB for one document"


@FUZZ
@given(documents)
def test_generated_documents_load_or_raise_config_error(doc):
    _load(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


@FUZZ
@given(
    st.dictionaries(
        st.sampled_from(sorted(SEED)), st.dictionaries(st.sampled_from(FIELDS), values, max_size=4)
    ),
    st.sampled_from(sorted(SEED)),
)
def test_mutated_configs_load_or_raise_config_error(patch, section):
    doc = {k: dict(v) for k, v in SEED.items()}
    for key, fields in patch.items():
        doc[key].update(fields)
    doc.pop(section, None) if section != "plant" else None
    _load(yaml.safe_dump(doc, sort_keys=False))


YAML_TEXT = st.text(alphabet=st.sampled_from(list("abkp:-[]{},&*!|>'\"#%@`\n 0123456789.e+")), max_size=200)


@FUZZ
@given(YAML_TEXT)
def test_raw_yaml_text_loads_or_raises_config_error(text):
    _load(text)


CSV_CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers().map(str),
    st.sampled_from(["", "x", "1e999", "-", "nan", "0x10", " 1 ", "1,5", '"2"']),
)  # fmt: skip
CSV_HEADERS = st.lists(st.sampled_from(["t", "u", "y", "r", "T", " u ", "x", "\ufefft", ""]), max_size=5)


@FUZZ
@given(CSV_HEADERS, st.lists(st.lists(CSV_CELLS, max_size=6), max_size=30), st.booleans(),
       st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)))  # fmt: skip
# found by CI's run: 'u' and ' u ' are one name once stripped (pandas then hands back a frame, not a column)
@example(header=["t", "u", "y", " u "], rows=[], bom=False, ts=None)
def test_generated_data_files_load_or_raise_config_error(header, rows, bom, ts):
    """identify's reader (``read_io_csv``) and diagnose's (``load_data``, open and closed loop)."""
    text = ("\ufeff" if bom else "") + ",".join(header) + "\n" + "".join(",".join(r) + "\n" for r in rows)
    path = Path(os.environ.get("TMPDIR", "/tmp")) / f"fopidlab-fuzz-{os.getpid()}.csv"
    path.write_text(text, encoding="utf-8")
    try:
        try:
            u, y, got_ts = read_io_csv(path, ts)
        except ConfigError as exc:
            assert str(exc).strip()
        else:
            assert u.shape == y.shape and u.size >= 2 and got_ts > 0 and math.isfinite(got_ts)
        for kind in ("open", "closed"):
            try:
                data = load_data(path, kind)
            except ConfigError as exc:
                assert str(exc).strip()
            else:
                assert data.t.size >= 50 and data.dt > 0 and np.all(np.isfinite(data.y))
    finally:
        path.unlink(missing_ok=True)


@FUZZ
@given(st.integers(min_value=0, max_value=120), st.lists(CSV_CELLS, min_size=3, max_size=3), st.booleans())
def test_near_valid_diagnosis_records_load_or_raise_config_error(n, bad_row, jitter):
    """Records near the loader's thresholds (50 samples, 1 % time jitter) with one generated bad row."""
    rows = [f"{k * 0.5 + (1e-3 * (k % 3) if jitter else 0.0)},{float(k > 5)},{0.01 * k}" for k in range(n)]
    rows.insert(n // 2, ",".join(bad_row))
    path = Path(os.environ.get("TMPDIR", "/tmp")) / f"fopidlab-fuzz-d-{os.getpid()}.csv"
    path.write_text("t,u,y\n" + "\n".join(rows) + "\n", encoding="utf-8")
    try:
        data = load_data(path, "open")
    except ConfigError as exc:
        assert str(exc).strip()
    else:
        assert data.t.size >= 50 and np.all(np.diff(data.t) > 0)
    finally:
        path.unlink(missing_ok=True)


# --------------------------------------------------------------------------------------------------------
# issue 22: the fuzzer also drives reference CSVs, analyze and sweeps (each example run, not only loaded)
# --------------------------------------------------------------------------------------------------------

#: examples of the fuzz tests that run a study per example (an analysis takes ~0.1-1 s)
RUN_EXAMPLES = max(10, EXAMPLES // 10)
FUZZ_RUN = settings(FUZZ, max_examples=RUN_EXAMPLES, deadline=30000)
SMALL_SIM = {"t_final": 0.05, "dt": 1e-3}
REF_CELLS = st.one_of(
    CSV_CELLS, st.sampled_from(["1e308", "-1e308", "1e300", "1e20", "0", "0.001", "0.0005", "0.05", "-1"]),
)  # fmt: skip


@FUZZ_RUN
@given(st.lists(st.tuples(REF_CELLS, REF_CELLS), max_size=12), st.sampled_from(["linear", "step", "x"]),
       st.booleans())  # fmt: skip
def test_generated_reference_csvs_simulate_or_raise_config_error(rows, hold, header):
    """A recorded reference: loads and simulates with a finite r, or is one ConfigError (it could overflow
    the linear hold's slope, or sit at a time beyond int64 steps)."""
    from fopidlab.sim.engine import simulate

    folder = Path(os.environ.get("TMPDIR", "/tmp"))
    path = folder / f"fopidlab-fuzz-ref-{os.getpid()}.csv"
    text = ("t,r\n" if header else "") + "".join(f"{a},{b}\n" for a, b in rows)
    path.write_text(text, encoding="utf-8")
    doc = {**SEED, "simulation": {**SMALL_SIM, "reference": {"csv": path.name, "hold": hold}}}
    try:
        try:
            cfg = config_from_dict(doc, folder / "fuzz.yaml")
        except ConfigError as exc:
            assert str(exc).strip()
            return
        out = simulate(cfg.loop, settings=cfg.settings, excitation=cfg.settings.inputs, full=True)
        assert out.r_rec is not None and np.all(np.isfinite(out.r_rec))
        # r as the signal says (an event beyond the horizon stays beyond it, not folded onto t = 0)
        sig = cfg.settings.inputs.r
        np.testing.assert_allclose(
            out.r_rec, sig.at(out.t_rec), rtol=1e-9, atol=1e-9 * max(1.0, sig.peak(1.0))
        )
    finally:
        path.unlink(missing_ok=True)


ANALYZE_NUMBERS = st.one_of(
    st.sampled_from([1e-300, 1e-12, 1e-3, 0.5, 1.0, 10.0, 1e3, 1e12, 1e300, 0, -1, math.inf, math.nan]),
    st.integers(min_value=-5, max_value=10**10),
)
ANALYZE_SECTION = st.fixed_dictionaries(
    {},
    optional={
        "w_range": st.lists(ANALYZE_NUMBERS, min_size=2, max_size=2),
        "X_range_over": st.lists(ANALYZE_NUMBERS, min_size=2, max_size=2),
        "n_X": ANALYZE_NUMBERS, "n_w": ANALYZE_NUMBERS,
        "graphical": st.booleans(),
    },
)  # fmt: skip
PLANTS = st.sampled_from([
    {"type": "dc_motor", "delay": 0.01},
    {"type": "transfer_function", "num": [1], "den": [1], "delay": 1},  # a pure dead time
    {"type": "transfer_function", "num": [2], "den": [10, 1], "delay": 0.5},
    {"type": "transfer_function", "num": [1], "den": [1, -1]},  # unstable
])  # fmt: skip


@FUZZ_RUN
@given(ANALYZE_SECTION, PLANTS, st.sampled_from([0.1, 1.0, 50.0]), st.booleans())
def test_generated_analyze_sections_analyze_or_raise_config_error(section, plant, kp, backlash):
    """``study: analyze`` with a generated ``analyze`` section: a result (finite or NaN margins, never a
    traceback), or one ConfigError, in bounded time (the FUZZ_RUN deadline)."""
    from fopidlab.analysis.loop_analysis import analyze_loop

    doc: dict = {
        "study": "analyze", "plant": plant, "controller": {"type": "pid", "kp": kp, "ki": 0.1, "kd": 0},
        "simulation": {"t_final": 2, "dt": 1e-2},
        "analyze": {**section, "figures": False, "simulate_cycle": False, "simulate_step": False,
                    "disturbance": False},
    }  # fmt: skip
    if backlash:
        doc["nonlinearity"] = {"type": "backlash", "H": 0.05, "k": 1}
    try:
        cfg = config_from_dict(doc, "fuzz.yaml")
    except ConfigError as exc:
        assert str(exc).strip()
        return
    res = analyze_loop(cfg, options=cfg.sections.get("analyze"))
    for m in res.margins:
        assert len(m.phase_crossings) <= 2000 and len(m.gain_crossings) <= 2000


SWEEP_VALUES = st.one_of(
    st.lists(st.one_of(numbers, st.sampled_from(WORDS), NAMES), max_size=4),
    scalars,
)
SWEEP_PATHS = st.sampled_from([
    "controller.kp", "controller.ki", "plant.delay", "nonlinearity.H", "simulation.t_final", "controller",
    "nope.x", "name", "sweep", "",
])  # fmt: skip
SWEEP_SECTION = st.fixed_dictionaries(
    {},
    optional={
        "grid": st.dictionaries(SWEEP_PATHS, SWEEP_VALUES, max_size=2),
        "zip": st.dictionaries(SWEEP_PATHS, SWEEP_VALUES, max_size=2),
        "names": st.dictionaries(SWEEP_PATHS, st.lists(NAMES, max_size=3), max_size=1),
        "tables": st.dictionaries(
            st.sampled_from(["t1", "response", "", "../x"]),
            st.fixed_dictionaries({"from": st.sampled_from(["response", "nope", 3])},
                                  optional={"where": st.dictionaries(SWEEP_PATHS, numbers, max_size=1),
                                            "columns": st.dictionaries(st.sampled_from(["a", "b"]),
                                                                       st.sampled_from(["t", "y", "zz"]),
                                                                       max_size=2)}),
            max_size=2,
        ),
    },
)  # fmt: skip


@FUZZ_RUN
@given(SWEEP_SECTION)
def test_generated_sweeps_run_or_raise_config_error(section):
    """A generated ``sweep`` section over a tiny simulate study: loads and runs (at most 4 points), or one
    ConfigError, at load or from the first point (``sweep.tables`` mistakes)."""
    from fopidlab.studies import run_study

    doc = {**SEED, "simulation": dict(SMALL_SIM), "sweep": section}
    try:
        cfg = config_from_dict(doc, "fuzz.yaml")
    except ConfigError as exc:
        assert str(exc).strip()
        return
    if len(cfg.sweep.points) > 4:
        return
    try:
        res = run_study(cfg)
    except ConfigError as exc:
        assert str(exc).strip()
        return
    assert "response" in res.tables
