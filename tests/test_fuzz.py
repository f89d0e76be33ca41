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
from hypothesis import HealthCheck, given, settings  # noqa: E402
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
scalars = st.one_of(numbers, st.booleans(), st.none(), st.sampled_from(WORDS), st.text(max_size=20))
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
