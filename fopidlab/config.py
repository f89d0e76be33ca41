"""The YAML config, the public entry: every name of :mod:`fopidlab.configuration` that callers use, and
every study registered.

The code lives in the package :mod:`fopidlab.configuration`, one module per concern (its docstring has the
schema): the YAML loader (``yaml_lines``), typed fields (``fields``), the loop and settings builders
(``builders``), the study registry (``registry``), the sweep (``sweep_spec``), the loaded document
(``document``) and the schema's documentation (``keydocs``). This module re-exports them and imports
:mod:`fopidlab.studies` (each study registers its sections on import), so ``load_config`` here knows every
study whatever was imported before. Modules below the study layer (and the studies themselves) import
:mod:`fopidlab.configuration` directly: importing this module from there would be an import circle.
"""

from __future__ import annotations

from fopidlab.configuration.builders import (
    DISTURBANCE_KEYS,
    NOISE_KEYS,
    REFERENCE_KEYS,
    REFERENCES,
    SIMULATION_KEYS,
    check_sizes,
    loop_from_dict,
    settings_from_dict,
)
from fopidlab.configuration.document import Config, config_from_dict, load_config, read_document
from fopidlab.configuration.fields import plain_name, section_mapping
from fopidlab.configuration.keydocs import (
    COMMON_DOCS,
    DEFAULTS,
    REQUIRED,
    SECTION_DOCS,
    SIMULATION_DOCS,
    SWEEP_DOCS,
    KeyDoc,
    SchemaKey,
    SchemaSection,
    core_sections,
    dataclass_keys,
    default_label,
    defaults_keys,
    document_section,
    schema_keys,
    schema_sections,
    type_label,
    value_type_label,
)
from fopidlab.configuration.registry import (
    COMMON_KEYS,
    DEFAULT_STUDY,
    STUDY_CHECKS,
    STUDY_LOOPS,
    STUDY_SECTIONS,
    ConfigCheck,
    LoopBuilder,
    SectionParser,
    known_studies,
    register_study,
    study_sections,
)
from fopidlab.configuration.sweep_spec import (
    EACH_COORDINATES,
    SWEEP_KEYS,
    SWEEP_REFERENCE_KEYS,
    SWEEP_TABLE_KEYS,
    Sweep,
    SweepAxis,
    SweepPoint,
)
from fopidlab.configuration.yaml_lines import MAX_INT_DIGITS, LineDict, LineList, _locate, locate, parse_yaml

__all__ = [
    "Config",
    "LineDict",
    "LineList",
    "STUDY_CHECKS",
    "STUDY_SECTIONS",
    "config_from_dict",
    "load_config",
    "loop_from_dict",
    "parse_yaml",
    "plain_name",
    "read_document",
    "check_sizes",
    "register_study",
    "settings_from_dict",
    "study_sections",
    # the schema's documentation (fopidlab.schema prints it)
    "KeyDoc",
    "REQUIRED",
    "SchemaKey",
    "SchemaSection",
    "COMMON_DOCS",
    "SIMULATION_DOCS",
    "SECTION_DOCS",
    "core_sections",
    "dataclass_keys",
    "defaults_keys",
    "document_section",
    "schema_keys",
    "schema_sections",
    "_locate",  # diagnosis/run.py imports it (new code: locate); drop once it does not
    # the other public names of the old module (callers and tests import them)
    "DISTURBANCE_KEYS",
    "NOISE_KEYS",
    "REFERENCE_KEYS",
    "REFERENCES",
    "SIMULATION_KEYS",
    "section_mapping",
    "DEFAULTS",
    "SWEEP_DOCS",
    "default_label",
    "type_label",
    "value_type_label",
    "COMMON_KEYS",
    "DEFAULT_STUDY",
    "STUDY_LOOPS",
    "ConfigCheck",
    "LoopBuilder",
    "SectionParser",
    "known_studies",
    "EACH_COORDINATES",
    "SWEEP_KEYS",
    "SWEEP_REFERENCE_KEYS",
    "SWEEP_TABLE_KEYS",
    "Sweep",
    "SweepAxis",
    "SweepPoint",
    "MAX_INT_DIGITS",
    "locate",
]

import fopidlab.studies  # noqa: F401  (the study registry: every study registers itself)
