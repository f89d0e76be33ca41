"""The schema documents itself (``fopidlab schema``, :mod:`fopidlab.schema`): :func:`schema_sections` lists
every section from the declarations the validators use -- a plug-in class's fields (their annotations and
defaults) with the one-line meanings of its ``param_docs``, :data:`COMMON_KEYS` and :data:`SIMULATION_KEYS`
with :data:`COMMON_DOCS` and :data:`SIMULATION_DOCS`, and each study section as its module documents it
beside its parser (:func:`document_section`). A key added to a declaration is listed at once (with an empty
meaning until documented, which the tests refuse); the README's schema section is regenerated with
``fopidlab schema --readme README.md``."""

from __future__ import annotations

import dataclasses
import inspect
import math
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import yaml

from fopidlab.configuration.builders import REFERENCES, SIMULATION_KEYS
from fopidlab.configuration.registry import COMMON_KEYS, DEFAULT_STUDY, STUDY_SECTIONS, known_studies
from fopidlab.configuration.sweep_spec import SWEEP_KEYS
from fopidlab.models import controllers as _controllers
from fopidlab.models import nonlinearities as _nonlinearities
from fopidlab.models import plants as _plants
from fopidlab.sim import engine as _simulation
from fopidlab.sim.engine import SimulationSettings

# the library defaults a config falls back to (documented in the README's defaults table)
DEFAULTS = {
    "simulation.t_final": _simulation.DEFAULT_T_FINAL,
    "simulation.dt": _simulation.DEFAULT_DT,
    "simulation.amplitude": _simulation.DEFAULT_AMPLITUDE,
    "simulation.reference": SimulationSettings().reference,
    "simulation.initial_output": SimulationSettings().initial_output,
}


# --------------------------------------------------------------------------------------------------------
# the schema documents itself (``fopidlab schema``, the README's schema section: fopidlab.schema)
# --------------------------------------------------------------------------------------------------------

KeyDoc = str | tuple[str, str] | tuple[str, Any, str]
"""A key's documentation, written where the key is declared: its one-line meaning; ``(type, meaning)`` where
the declaration's annotation does not say what a user writes (``"error | measurement"`` for a ``str``);
``(type, default, meaning)`` for a key whose declaration has neither (a name in a tuple of allowed keys)."""

#: the default shown for a key without one
REQUIRED = "required"


@dataclass(frozen=True)
class SchemaKey:
    """One documented key: ``fopidlab schema`` prints these rows."""

    section: str
    key: str
    type: str
    default: str
    meaning: str


@dataclass(frozen=True)
class SchemaSection:
    """A documented section: its keys and the studies that accept it (empty: every study)."""

    name: str
    meaning: str
    keys: tuple[SchemaKey, ...]
    studies: tuple[str, ...] = ()


_NO_VALUE: Any = dataclasses.MISSING
_TYPE_WORDS = {float: "number", int: "integer", str: "string", bool: "boolean", dict: "mapping"}


def type_label(tp: Any) -> str:
    """What a user writes for the annotation ``tp``: ``number``, ``[number, ...]``, ``integer or null`` ...
    ("" for an annotation that says nothing, e.g. ``Any``: the key's documentation must then give it)."""
    if tp in _TYPE_WORDS:
        return _TYPE_WORDS[tp]
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        members = [type_label(a) for a in args if a is not type(None)]
        label = " or ".join(members)
        return f"{label} or null" if type(None) in args else label
    if origin is typing.Literal:
        return " | ".join(str(a) for a in args)
    if origin in (list, tuple):
        if origin is tuple and args and args[-1] is not Ellipsis:
            return "[" + ", ".join(type_label(a) for a in args) + "]"
        return f"[{type_label(args[0]) if args else ''}, ...]"
    if origin is dict or (isinstance(tp, type) and dataclasses.is_dataclass(tp)):
        return "mapping"
    return ""


def default_label(value: Any) -> str:
    """A default as YAML would spell it (``required`` for none; a string default is printed as is, so a
    documentation may say ``the file's stem``)."""
    if value is _NO_VALUE:
        return REQUIRED
    if isinstance(value, str):
        return value
    if isinstance(value, float) and math.isinf(value):
        return ".inf" if value > 0 else "-.inf"
    if isinstance(value, (list, tuple, dict, bool)) or value is None or dataclasses.is_dataclass(value):
        text = yaml.safe_dump(_plain_value(value), default_flow_style=True, sort_keys=False, width=10_000)
        return text.strip().removesuffix("\n...")
    return repr(value)


def _plain_value(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _plain_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain_value(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain_value(getattr(value, f.name)) for f in dataclasses.fields(value) if f.init}
    return value


def _split_doc(doc: KeyDoc) -> tuple[str | None, Any, str]:
    """(type or None, default or _NO_VALUE, meaning) of a :data:`KeyDoc`."""
    if isinstance(doc, str):
        return None, _NO_VALUE, doc
    if len(doc) == 2:
        return doc[0], _NO_VALUE, doc[1]
    return doc[0], doc[1], doc[2]


def schema_keys(
    section: str,
    names: typing.Iterable[str],
    docs: typing.Mapping[str, KeyDoc],
    *,
    types: typing.Mapping[str, Any] | None = None,
    defaults: typing.Mapping[str, Any] | None = None,
) -> list[SchemaKey]:
    """The rows of the keys a validator accepts (``names``, its own list of allowed keys): the type and the
    default from the declaration where it has them (``types``: annotations, ``defaults``), else from the
    documentation ``docs``; a key without documentation gets an empty meaning (tests refuse it). A key's
    sub-keys documented as ``"key.sub"`` in ``docs`` follow it (a section inside the section)."""
    types, defaults = types or {}, defaults or {}
    rows = []
    for name in names:
        doc_type, doc_default, meaning = _split_doc(docs.get(name, ""))
        label = doc_type if doc_type is not None else type_label(types.get(name, Any))
        default = doc_default if doc_default is not _NO_VALUE else defaults.get(name, _NO_VALUE)
        rows.append(SchemaKey(section, name, label, default_label(default), meaning))
        subs = [k for k in docs if k.startswith(f"{name}.")]
        rows.extend(schema_keys(section, subs, docs) if subs else [])
    return rows


def value_type_label(value: Any) -> str:
    """The type of a default value, for a section whose declaration is a mapping of defaults ("" where the
    value does not tell: None, an empty list)."""
    if isinstance(value, (bool, int, float, str, dict)):
        return _TYPE_WORDS[type(value)]
    if isinstance(value, (list, tuple)) and value:
        items = {value_type_label(v) for v in value}
        return f"[{items.pop()}, ...]" if len(items) == 1 else "list"
    return ""


def defaults_keys(
    section: str, defaults: typing.Mapping[str, Any], docs: typing.Mapping[str, KeyDoc]
) -> list[SchemaKey]:
    """Rows of a section declared as a mapping key -> default (the parser's own list of allowed keys): the
    type from the default's value unless the documentation gives it."""
    types = {k: value_type_label(v) for k, v in defaults.items()}
    rows = schema_keys(section, defaults, docs, defaults=defaults)
    return [r if r.type else dataclasses.replace(r, type=types[r.key]) for r in rows]


def _field_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return _NO_VALUE


def dataclass_keys(
    section: str,
    cls: type,
    docs: typing.Mapping[str, KeyDoc] | None = None,
    *,
    names: typing.Iterable[str] | None = None,
    defaults: typing.Mapping[str, Any] | None = None,
    prefix: str = "",
) -> list[SchemaKey]:
    """Rows of a dataclass-backed section (or plug-in): names, annotations and defaults from its fields,
    meanings from ``docs`` (default: the class's ``param_docs``). A field that is itself a dataclass (a
    FOPID's ``approximation``) adds its own keys under ``field.key``. ``names`` (default: the init fields)
    are the keys the validator accepts, e.g. a nonlinearity's constructor arguments, and ``defaults``
    overrides the fields' defaults (a constructor's own)."""
    docs = getattr(cls, "param_docs", {}) if docs is None else docs
    hints = typing.get_type_hints(cls)
    fields_ = {f.name: f for f in dataclasses.fields(cls)}
    keys = list(names) if names is not None else [f.name for f in fields_.values() if f.init]
    defaults = {**{k: _field_default(fields_[k]) for k in keys if k in fields_}, **(defaults or {})}
    rows = []
    for key in keys:
        (row,) = schema_keys(section, [key], docs, types=hints, defaults=defaults)
        rows.append(dataclasses.replace(row, key=prefix + key))
        nested = hints.get(key)
        members = [a for a in typing.get_args(nested) if a is not type(None)] or [nested]
        sub = [m for m in members if isinstance(m, type) and dataclasses.is_dataclass(m)]
        if sub:
            rows.extend(dataclass_keys(section, sub[0], prefix=f"{prefix}{key}."))
    return rows


#: section name -> (meaning, rows(section name) -> keys): the studies' sections, documented by the module
#: that parses them (:func:`document_section`); :func:`schema_sections` lists them
SECTION_DOCS: dict[str, tuple[str, Callable[[str], list[SchemaKey]]]] = {}


def document_section(name: str, meaning: str, keys: Callable[[str], list[SchemaKey]]) -> None:
    """Document a study's section beside its parser: ``keys(name)`` builds the rows when the schema is
    listed (so keys registered later, e.g. plug-ins, are included), from the parser's own list of keys."""
    SECTION_DOCS[name] = (meaning, keys)


COMMON_DOCS: dict[str, KeyDoc] = {
    "name": ("string", "the file's stem", "the run's name: output folder runs/<name>/"),
    "description": ("string", "", "free text"),
    "study": ("string", DEFAULT_STUDY, "what `fopidlab run` does (the sections below name the studies)"),
    "plant": ("mapping", REQUIRED, "the plant: `type` and its keys (sections `plant type: ...`)"),
    "nonlinearity": (
        "mapping or list",
        "null",
        "nonlinearities between controller and plant, in list order (sections `nonlinearity type: ...`)",
    ),
    "controller": (
        "mapping",
        "type: none",
        "the controller: `type` and its keys (sections `controller type: ...`)",
    ),
    "simulation": ("mapping", "{}", "horizon, step, reference (section `simulation`)"),
    "sweep": (
        "mapping",
        "null",
        "the study at every point of a grid / zip over paths (section `sweep`)",
    ),
}

#: the ``sweep`` section's documentation (``fopidlab schema sweep``)
SWEEP_DOCS: dict[str, KeyDoc] = {
    "grid": ("{path: [values]}", "{}", "paths crossed (every combination, the first outermost)"),
    "zip": (
        "{path: [values]}",
        "{}",
        "paths whose equal-length lists go side by side",
    ),
    "each": (
        "{path: [values]}",
        "{}",
        "paths varied one at a time (the others at the config's values); coordinates `parameter`, `value`",
    ),
    "names": (
        "{path: [labels]}",
        "{}",
        "a label per value, for mapping values (a controller)",
    ),
    "tables": (
        "{name: {from, where, columns, digits, reference}}",
        "{}",
        "derived tables: rows of the long table `from` matching `where`, `columns` {new: source}, `digits`, "
        "and `reference` {file, table, match, values} beside ours",
    ),
}

SIMULATION_DOCS: dict[str, KeyDoc] = {
    "t_final": "simulated horizon, s (> 0)",
    "dt": "time step, s (> 0; linear blocks are discretized exactly)",
    "reference": (
        " | ".join(REFERENCES) + " | mapping",
        "the reference: a step of `amplitude` at t = 0, none, a unit ramp; {type: step, amplitude, time}, "
        "{type: ramp, slope, time}, {csv: FILE, column: r, time_column: t, hold: linear | step}",
    ),
    "disturbances": (
        "list of mappings",
        "[]",
        "steps {at: input | output, time, amplitude}: a load at the plant input (after the dead time) or a "
        "step added to y",
    ),
    "noise": (
        "mapping",
        "null",
        "{std, seed}: Gaussian measurement noise on the fed-back y (default_rng(seed))",
    ),
    "amplitude": "step size of the reference",
    "initial_output": "y(0): the plant starts at rest at this output (zero-input experiments)",
    "substeps": "fine-phase sub-steps per dt at the start of the run; 0 = automatic",
}


def _plugin_keys(section: str, cls: type) -> list[SchemaKey]:
    """A plug-in's keys as its loader reads them: a nonlinearity's constructor arguments (with their
    defaults: Saturation's ``lower``/``upper`` or ``limit``), a plant's or controller's init fields."""
    if cls in _nonlinearities.REGISTRY.values():
        allowed, _required_keys = _nonlinearities._config_keys(cls)
        signature = inspect.signature(cls).parameters
        defaults = {
            k: signature[k].default for k in allowed if signature[k].default is not inspect.Parameter.empty
        }
        return dataclass_keys(section, cls, names=allowed, defaults=defaults)
    return dataclass_keys(section, cls)


def core_sections() -> list[SchemaSection]:
    """The sections every study accepts: the top level, each registered plant, nonlinearity and controller
    type (its keys are its class's fields: a new plug-in appears here by being registered) and
    ``simulation``."""
    settings = {f.name: f for f in dataclasses.fields(SimulationSettings)}
    out = [
        SchemaSection(
            "top level",
            "the keys of a config file",
            tuple(schema_keys("top level", COMMON_KEYS, COMMON_DOCS)),
        ),
    ]
    for what, registry in (
        ("plant", _plants.REGISTRY),
        ("nonlinearity", _nonlinearities.REGISTRY),
        ("controller", _controllers.REGISTRY),
    ):
        for kind, cls in registry.items():
            name = f"{what} type: {kind}"
            meaning = (cls.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
            out.append(SchemaSection(name, meaning, tuple(_plugin_keys(name, cls))))
    sim_keys = schema_keys(
        "simulation", SIMULATION_KEYS, SIMULATION_DOCS,
        types=typing.get_type_hints(SimulationSettings),
        defaults={k: _field_default(f) for k, f in settings.items()},
    )  # fmt: skip
    out.append(SchemaSection("simulation", "simulation settings (every key has a default)", tuple(sim_keys)))
    meaning = "the config's study at every point of a grid / zip over config paths (README, Sweeps)"
    out.append(SchemaSection("sweep", meaning, tuple(schema_keys("sweep", SWEEP_KEYS, SWEEP_DOCS))))
    return out


def schema_sections() -> list[SchemaSection]:
    """Every section of the schema: :func:`core_sections`, then each study's sections (every study module
    imported, so each has documented its sections with :func:`document_section`). A section no module
    documented is listed with an empty meaning and no keys (tests refuse it)."""
    studies = known_studies()
    out = core_sections()
    seen: list[str] = []
    for study in studies:
        for section in STUDY_SECTIONS[study]:
            if section not in seen:
                seen.append(section)
    for section in seen:
        meaning, keys = SECTION_DOCS.get(section, ("", lambda _name: []))
        users = tuple(s for s in studies if section in STUDY_SECTIONS[s])
        out.append(SchemaSection(section, meaning, tuple(keys(section)), users))
    for section, (meaning, keys) in SECTION_DOCS.items():  # a documented section every study accepts
        if section not in seen:
            out.append(SchemaSection(section, meaning, tuple(keys(section))))
    return out
