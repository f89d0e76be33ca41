"""The YAML config schema: a study's loop (plant, nonlinearities, controller) and simulation settings.

Schema (every key is checked; unknown keys are rejected at every level, and the message lists the allowed
ones)::

    name: backlash_open_loop        # optional, default: the file's stem (output folder runs/<name>/)
    description: "..."              # optional free text
    study: simulate                 # optional, one of STUDY_SECTIONS (default simulate)
    plant:                          # required; one of plants.REGISTRY
      type: dc_motor                #   dc_motor: R_A, L_A, K_A, K_B, K_T, K_PO, J, B, n, delay (Table 1)
                                    #   transfer_function: num, den (required), delay
                                    #   arx: a: [1, a1, a2], b: [b0, b1, b2], ts (required), delay_samples
    nonlinearity:                   # optional: one mapping or a list (applied in order, between controller
      type: backlash                #   and plant); one of nonlinearities.REGISTRY
      H: 0.05
      k: 1
    controller:                     # optional (default type: none); one of controllers.REGISTRY
      type: fopid                   #   none | pid: kp, ki, kd, N_F, derivative_on
      kp: 3.8581                    #   fopid: kp, ki, kd, lam, mu, N_F, derivative_on,
      ...                           #          approximation: {method: oustaloup, N: 5, band: [1e-3, 1e3]}
    simulation:                     # optional; defaults from fopidlab.sim.engine (t_final 20 s, dt 1e-3 s,
      t_final: 20                   #   unit step)
      dt: 1.0e-3
      reference: step               #   step | zero | ramp | {type: step, amplitude, time}
      amplitude: 1                  #   | {type: ramp, slope, time} | {csv: FILE, column: r, ...}
      initial_output: 0
      disturbances:                 #   steps: at input (the plant's input) or output
        - {at: input, time: 5, amplitude: 0.2}
      noise: {std: 0.01, seed: 1}   #   measurement noise on the fed-back y

The plant and controller keys are not listed here a second time: they are the constructor fields of the
registered classes (``dataclasses.fields`` and their type annotations), so registering a new kind (a future
``discrete_fopid``) makes it loadable with no change to this file. Value constraints (``N_F > 0``, a band
``0 < w_low < w_high``, ``H >= 0`` ...) are the library classes' own checks; this module checks types
(a bool is not a number; an int is accepted for a float), required and unknown keys, and turns every error
into one line naming the file, the line and the field::

    configs/x.yaml:12: plant.den: must be a non-empty list of numbers

Studies: :data:`STUDY_SECTIONS` maps a study name to the extra top-level sections it accepts (section name ->
parser ``(value, path) -> parsed``); the parsed sections end up in :attr:`Config.sections`. The studies
(``fopidlab/studies/<name>.py``) register themselves with :func:`register_study` when imported, and this
module imports ``study: <name>``'s module the first time a config names it (:func:`study_sections`): the
studies depend on this module, never the reverse, and a config loads whatever was imported before.

The schema documents itself (``fopidlab schema``, :mod:`fopidlab.schema`): :func:`schema_sections` lists
every section from the declarations the validators use -- a plug-in class's fields (their annotations and
defaults) with the one-line meanings of its ``param_docs``, :data:`COMMON_KEYS` and :data:`SIMULATION_KEYS`
with :data:`COMMON_DOCS` and :data:`SIMULATION_DOCS`, and each study section as its module documents it
beside its parser (:func:`document_section`). A key added to a declaration is listed at once (with an empty
meaning until documented, which the tests refuse); the README's schema section is regenerated with
``fopidlab schema --readme README.md``.

YAML: the loader is ``yaml.SafeLoader`` plus line tracking, duplicate-key rejection, YAML 1.2 numbers
(``1e-3`` is a number, ``010`` is 10, ``1:30`` is a string: not what PyYAML's YAML 1.1 resolvers make of
them) and the size limits of :mod:`fopidlab.limits` (document bytes, nodes after alias expansion).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import importlib
import inspect
import itertools
import math
import pkgutil
import re
import types
import typing
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fopidlab import limits as _limits
from fopidlab.errors import ConfigError, brief
from fopidlab.models import controllers as _controllers
from fopidlab.models import discrete as _discrete  # noqa: F401 (registers the discrete_fopid controller)
from fopidlab.models import nonlinearities as _nonlinearities
from fopidlab.models import plants as _plants
from fopidlab.sim import engine as _simulation
from fopidlab.sim import excitation as _excitation
from fopidlab.sim.engine import Loop, SimulationSettings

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
]

# --------------------------------------------------------------------------------------------------------
# YAML with line numbers
# --------------------------------------------------------------------------------------------------------


class LineDict(dict):
    """A mapping that remembers the (1-based) line of each of its keys and of itself."""

    line: int | None = None
    key_lines: dict[Any, int]

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.key_lines = {}


class LineList(list):
    """A sequence that remembers the (1-based) line of each item and of itself."""

    line: int | None = None
    item_lines: list[int]

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.item_lines = []


class _LineLoader(yaml.SafeLoader):
    """SafeLoader whose mappings and sequences record line numbers; duplicate keys are an error."""


def _construct_mapping(loader: _LineLoader, node: yaml.MappingNode) -> LineDict:
    loader.flatten_mapping(node)
    out = LineDict()
    out.line = node.start_mark.line + 1
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError as exc:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping",
                node.start_mark,
                "found an unhashable key",
                key_node.start_mark,
            ) from exc
        if key in out:
            raise ConfigError(
                f"{key_node.start_mark.line + 1}: duplicate key {key!r} "
                f"(first given on line {out.key_lines[key]})"
            )
        out[key] = loader.construct_object(value_node, deep=True)
        out.key_lines[key] = key_node.start_mark.line + 1
    return out


def _construct_sequence(loader: _LineLoader, node: yaml.SequenceNode) -> LineList:
    out = LineList(loader.construct_object(child, deep=True) for child in node.value)
    out.line = node.start_mark.line + 1
    out.item_lines = [child.start_mark.line + 1 for child in node.value]
    return out


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)

# Numbers as YAML 1.2 (core schema) reads them. PyYAML's YAML 1.1 resolvers read ``010`` as 8 (octal),
# ``1:30`` as 90 (base 60) and ``1e-3`` as a string; here ``010`` is 10, ``0o10`` 8, ``0x10`` 16, ``1:30``
# a string (so a number field says so) and ``1e-3`` a float. Underscores between digits are kept
# (``1_000``), as the loader always accepted them; ``.inf`` / ``.nan`` stay floats (then refused as
# non-finite where a finite number is needed).
_INT_TAG, _FLOAT_TAG = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"
_LineLoader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag not in (_INT_TAG, _FLOAT_TAG)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_DIGITS = r"[0-9](?:_?[0-9])*"
_INT_RE = re.compile(rf"^(?:[-+]?{_DIGITS}|0o[0-7]+|0x[0-9a-fA-F]+)$")
_FLOAT_RE = re.compile(
    rf"^(?:[-+]?(?:\.{_DIGITS}|{_DIGITS}\.(?:{_DIGITS})?|{_DIGITS})(?:[eE][-+]?[0-9]+)?"
    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
)
_LineLoader.add_implicit_resolver(_INT_TAG, _INT_RE, list("-+0123456789"))
_LineLoader.add_implicit_resolver(_FLOAT_TAG, _FLOAT_RE, list("-+0123456789."))

#: the longest integer literal read as a number (Python refuses to parse more than 4300 digits)
MAX_INT_DIGITS = 4300


def _construct_int(loader: _LineLoader, node: yaml.ScalarNode) -> int:
    text = loader.construct_scalar(node).replace("_", "")
    if text.startswith(("0o", "0x")):
        return int(text[2:], 8 if text[1] == "o" else 16)
    if len(text) > MAX_INT_DIGITS:
        raise ConfigError(f"{node.start_mark.line + 1}: an integer of {len(text)} digits is out of range")
    return int(text)  # decimal, leading zeros included: 010 is 10


def _construct_float(loader: _LineLoader, node: yaml.ScalarNode) -> float:
    text = loader.construct_scalar(node).replace("_", "").lower()
    if text.endswith("nan"):
        return math.nan
    if text.endswith("inf"):
        return -math.inf if text.startswith("-") else math.inf
    return float(text)


_LineLoader.add_constructor(_INT_TAG, _construct_int)
_LineLoader.add_constructor(_FLOAT_TAG, _construct_float)


def _expanded_size(root: yaml.Node, limit: int) -> None:
    """Refuse a document whose node tree, with every alias expanded, has more than ``limit`` nodes (a
    "billion laughs" alias bomb is a few hundred bytes that expand to 10^9 nodes), or an alias that refers to
    its own ancestor (a recursive document). Linear in the composed (unexpanded) graph."""
    sizes: dict[int, int] = {}
    on_path: set[int] = set()

    def size(node: yaml.Node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in on_path:
            raise ConfigError(f"{node.start_mark.line + 1}: a recursive alias (a node that contains itself)")
        total = 1
        if isinstance(node, (yaml.SequenceNode, yaml.MappingNode)):
            on_path.add(key)
            pairs = node.value if isinstance(node, yaml.MappingNode) else [(child,) for child in node.value]
            for child in (n for pair in pairs for n in pair):
                total += size(child)
                if total > limit:
                    break
            on_path.discard(key)
        sizes[key] = total
        return total

    if size(root) > limit:
        raise ConfigError(
            f"the document expands (its aliases included) to more than {limit} nodes, the limit "
            f"({_limits.raise_hint('yaml_nodes')})"
        )


def parse_yaml(text: str, source: str = "<config>") -> Any:
    """Parse YAML text into :class:`LineDict` / :class:`LineList` trees; syntax errors -> ConfigError.

    The document may not exceed the size limits of :mod:`fopidlab.limits` (bytes, nodes after alias
    expansion) and may not be nested deeper than Python's recursion allows.
    """
    limits = _limits.current()
    if len(text) > limits.document_bytes:
        raise _limits.refuse(source, f"{len(text)} characters", "document_bytes", limits)
    loader: _LineLoader | None = None
    try:
        loader = _LineLoader(text)  # inside the try: its reader refuses control characters (ReaderError)
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_size(node, limits.yaml_nodes)
        return loader.construct_document(node)
    except ConfigError as exc:  # duplicate key, long integer ... raised with its line
        raise ConfigError(f"{source}:{exc}" if str(exc)[:1].isdigit() else f"{source}: {exc}") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{source}:{mark.line + 1}" if mark is not None else source
        what = " ".join(str(p) for p in (exc.context, exc.problem) if p)
        col = f" (column {mark.column + 1})" if mark is not None else ""
        raise ConfigError(f"{where}: YAML syntax error: {what}{col}") from None
    except yaml.reader.ReaderError as exc:  # a control character (NUL, BEL ...): name its line and code
        line = text.count("\n", 0, exc.position) + 1
        raise ConfigError(
            f"{source}:{line}: YAML syntax error: the control character #x{exc.character:04x} is not allowed "
            "in a YAML document"
        ) from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: YAML error: {' '.join(str(exc).split())}") from None
    except RecursionError:
        raise ConfigError(f"{source}: the document is nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()


# --------------------------------------------------------------------------------------------------------
# error location
# --------------------------------------------------------------------------------------------------------

_FIELD_RE = re.compile(r"^([A-Za-z_]\w*(?:\[\d+\])*(?:\.[A-Za-z_]\w*(?:\[\d+\])*)*)(:?)(?:\s+(.*))?$", re.S)
_VERB_RE = re.compile(r"^(must|is|has|cannot|can't|should|needs|expects|unknown|requires)\b")
_TOKEN_RE = re.compile(r"([A-Za-z_]\w*)|\[(\d+)\]")


def _line_of(doc: Any, field_path: str) -> int | None:
    """Line of ``field_path`` (``controller.approximation.band``, ``nonlinearity[1].H``) in the parsed
    document: the deepest key or item along the path that exists (a missing key reports its parent)."""
    line = getattr(doc, "line", None)
    node = doc
    for name, index in _TOKEN_RE.findall(field_path):
        if name:
            if isinstance(node, LineDict) and name in node:
                line = node.key_lines.get(name, line)
                node = node[name]
            else:
                break
        else:
            i = int(index)
            if isinstance(node, LineList) and 0 <= i < len(node):
                line = node.item_lines[i]
                node = node[i]
            else:
                break
    return line


def _split_field(message: str) -> tuple[str | None, str]:
    """('plant.den', 'must be ...') from 'plant.den must be ...' or 'plant.den: must be ...'."""
    m = _FIELD_RE.match(message)
    if not m:
        return None, message
    name, colon, rest = m.group(1), m.group(2), m.group(3) or ""
    if colon or _VERB_RE.match(rest):
        return name, rest
    return None, message


#: a quoted value of more than 60 characters inside a message (a plug-in's ``{value!r}`` of a huge string)
_LONG_QUOTE_RE = re.compile(r"'([^']{60})[^']{20,}'")


def _locate(message: str, doc: Any, source: str | None) -> str:
    """'<source>:<line>: <field>: <what>' for an error message that starts with a field name; long quoted
    values in it are elided (``'xxxx...' (5000 characters)``)."""
    message = _LONG_QUOTE_RE.sub(lambda m: f"'{m.group(1)}...' ({len(m.group(0)) - 2} characters)", message)
    name, rest = _split_field(message)
    if name is None:
        line = getattr(doc, "line", None) if doc is not None else None
        body = message
    else:
        line = _line_of(doc, name) if doc is not None else None
        body = f"{name}: {rest}" if rest else name
    if source is None:
        return body if line is None else f"line {line}: {body}"
    return f"{source}:{line}: {body}" if line is not None else f"{source}: {body}"


# --------------------------------------------------------------------------------------------------------
# typed values
# --------------------------------------------------------------------------------------------------------


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, (dict, list)):
        return f"a {'mapping' if isinstance(value, dict) else 'list'}"
    return brief(value)


def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{path}: must be a number, got {_describe(value)}")
    try:
        x = float(value)
    except OverflowError:  # an integer beyond the float range (a 310-digit gain)
        x = math.inf
    if not math.isfinite(x):
        raise ConfigError(f"{path}: must be a finite number, got {brief(value)}")
    return x


def _integer(value: Any, path: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{path}: must be an integer, got {_describe(value)}")
    return int(value)


def _string(value: Any, path: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{path}: must be a string, got {_describe(value)}")
    return value


def _mapping(value: Any, path: str) -> dict:
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: must be a mapping (key: value lines), got {_describe(value)}")
    return value


def _check_keys(d: dict, allowed: typing.Iterable[str], path: str, what: str = "") -> None:
    allowed = list(allowed)
    for key in d:
        if key not in allowed:
            sub = f"{path}.{key}" if path else str(key)
            kind = f" for {what}" if what else ""
            raise ConfigError(f"{sub}: unknown key{kind} (allowed: {', '.join(allowed)})")


def section_mapping(value: Any, path: str, allowed: typing.Iterable[str]) -> dict:
    """A study's config section as a plain dict: absent means empty, anything but a mapping or an unknown
    key is a ConfigError naming the field (shared by the studies' section parsers)."""
    allowed = list(allowed)
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: must be a mapping (keys: {', '.join(allowed)})")
    _check_keys(value, allowed, path)
    return dict(value)


def _convert(value: Any, tp: Any, path: str) -> Any:
    """Check ``value`` against the type annotation ``tp`` (float, int, str, bool, list[...], tuple[...],
    X | None, Literal[...], a dataclass) and convert it (ints to floats, mappings to dataclasses)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is float:
        return _number(value, path)
    if tp is int:
        return _integer(value, path)
    if tp is str:
        return _string(value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: must be true or false, got {_describe(value)}")
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        members = [a for a in args if a is not type(None)]
        errors = []
        for member in members:
            try:
                return _convert(value, member, path)
            except ConfigError as exc:
                errors.append(exc)
        raise errors[0]
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{path}: must be one of {', '.join(map(repr, args))}, got {_describe(value)}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, list):
            raise ConfigError(f"{path}: must be a list, got {_describe(value)}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{path}: must be a list of {len(args)} items, got {len(value)}")
            return tuple(
                _convert(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True))
            )
        item = args[0] if args else Any
        items = [_convert(v, item, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _build_dataclass(tp, value, path)
    return value  # Any / unannotated: the class validates it


def _init_fields(cls: type) -> tuple[list[dataclasses.Field], dict[str, Any]]:
    hints = typing.get_type_hints(cls)
    return [f for f in dataclasses.fields(cls) if f.init], hints


def _required(f: dataclasses.Field) -> bool:
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


def _build_dataclass(cls: type, value: Any, path: str, *, skip: tuple[str, ...] = (), what: str = "") -> Any:
    d = _mapping(value, path)
    fields_, hints = _init_fields(cls)
    names = [f.name for f in fields_]
    _check_keys(d, [*skip, *names], path, what)
    kwargs = {}
    for f in fields_:
        if f.name in d:
            kwargs[f.name] = _convert(d[f.name], hints.get(f.name, Any), f"{path}.{f.name}")
        elif _required(f):
            kind = f" for {what}" if what else ""
            raise ConfigError(f"{path}.{f.name}: required{kind}")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _build_registered(registry: dict[str, type], value: Any, path: str, default: str | None = None) -> Any:
    """A ``{type: ..., field: ...}`` mapping -> an instance of ``registry[type]``."""
    d = _mapping(value, path)
    kinds = ", ".join(registry)
    if "type" not in d:
        if default is None:
            raise ConfigError(f"{path}.type: required (one of {kinds})")
        kind = default
    else:
        kind = d["type"]
        if not isinstance(kind, str) or kind not in registry:
            raise ConfigError(f"{path}.type: must be one of {kinds}, got {_describe(kind)}")
    return _build_dataclass(registry[kind], d, path, skip=("type",), what=f"type {kind!r}")


# --------------------------------------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------------------------------------


def _check_orders(value: Any, path: str) -> None:
    """Refuse a plant or controller whose size fields exceed the ``order`` limit (:mod:`fopidlab.limits`)
    before it is built: realizing a degree-10^5 polynomial or N = 10^4 Oustaloup pairs takes gigabytes."""
    if not isinstance(value, dict):
        return
    lim = _limits.current()
    for key in ("num", "den", "a", "b"):
        coefs = value.get(key)
        if isinstance(coefs, list) and len(coefs) - 1 > lim.order:
            raise _limits.refuse(f"{path}.{key}", f"{len(coefs)} coefficients (degree {len(coefs) - 1})",
                                 "order", lim)  # fmt: skip
    approx = value.get("approximation")
    N = approx.get("N") if isinstance(approx, dict) else None
    if isinstance(N, int) and not isinstance(N, bool) and N > lim.order:
        pairs = f"N = {brief(N)} ({brief(2 * N + 1)} pole-zero pairs)"
        raise _limits.refuse(f"{path}.approximation.N", pairs, "order", lim)
    M = value.get("M")
    if isinstance(M, int) and not isinstance(M, bool) and M > lim.order:
        raise _limits.refuse(f"{path}.M", f"a memory of M = {brief(M)} samples", "order", lim)


def _plant(value: Any) -> _plants.Plant:
    _check_orders(value, "plant")
    plant = _build_registered(_plants.REGISTRY, value, "plant")
    try:
        plant.state_space()
    except ConfigError:
        raise
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ConfigError(f"plant: cannot be realized ({exc})") from None
    return plant


def _nonlinearity_list(value: Any) -> list[_nonlinearities.Nonlinearity]:
    if value is None:
        return []
    if isinstance(value, dict):
        items, paths = [value], ["nonlinearity"]
    elif isinstance(value, list):
        items, paths = list(value), [f"nonlinearity[{i}]" for i in range(len(value))]
    else:
        raise ConfigError(f"nonlinearity: must be a mapping or a list of mappings, got {_describe(value)}")
    out = []
    for item, path in zip(items, paths, strict=True):
        _mapping(item, path)
        try:
            out.append(_nonlinearities.nonlinearity_from_dict(dict(item)))
        except ValueError as exc:
            msg = str(exc)
            if msg.startswith("nonlinearity"):
                msg = path + msg[len("nonlinearity") :]
            else:
                msg = f"{path}: {msg}"
            raise ConfigError(msg) from None
    return out


def _controller(value: Any) -> _controllers.Controller:
    if value is None:
        return _controllers.NoController()
    _check_orders(value, "controller")
    ctrl = _build_registered(_controllers.REGISTRY, value, "controller")
    try:
        ctrl.modal(ctrl.theta())
    except ConfigError:
        raise
    except (ValueError, ZeroDivisionError, np.linalg.LinAlgError) as exc:
        raise ConfigError(f"controller: cannot be realized ({exc})") from None
    return ctrl


#: keys of the ``simulation`` section (defaults: fopidlab.sim.engine.SimulationSettings)
SIMULATION_KEYS = (
    "t_final", "dt", "reference", "amplitude", "initial_output", "substeps", "disturbances", "noise",
)  # fmt: skip
REFERENCES = ("step", "zero", "ramp")
#: the keys of a mapping ``simulation.reference`` per kind (``csv`` is the kind of a mapping with ``csv:``)
REFERENCE_KEYS = {
    "step": ("type", "amplitude", "time"),
    "ramp": ("type", "slope", "time"),
    "csv": ("csv", "column", "time_column", "hold"),
}
DISTURBANCE_KEYS = ("at", "time", "amplitude")
NOISE_KEYS = ("std", "seed")


def settings_from_dict(value: Any, where: str | None = None, base: Path | None = None) -> SimulationSettings:
    """The ``simulation`` section -> :class:`SimulationSettings` (absent keys keep the library defaults).

    ``where`` (a file name) only serves the error messages of a mapping without line information; ``base``
    is the folder a ``reference: {csv: FILE}`` is relative to (default: the current one).
    """
    try:
        return _settings(value, base)
    except ConfigError as exc:
        raise ConfigError(_locate(str(exc), {"simulation": value}, where)) from None


def _read_reference_csv(d: dict, base: Path | None) -> _excitation.Signal:
    """``reference: {csv: FILE, column: r, time_column: t, hold: linear}``: a recorded reference, linear
    between its samples (``hold: linear``, the default: a sampled continuous signal, no jumps) or held from
    each sample to the next (``hold: step``). Every problem is one line naming the file."""
    path = Path(_string(d["csv"], "simulation.reference.csv"))
    if base is not None and not path.is_absolute():
        path = base / path
    column = _string(d.get("column", "r"), "simulation.reference.column")
    t_col = _string(d.get("time_column", "t"), "simulation.reference.time_column")
    hold = d.get("hold", "linear")
    if hold not in ("linear", "step"):
        raise ConfigError(f"simulation.reference.hold: must be linear or step, got {_describe(hold)}")
    where = f"simulation.reference.csv: {path}"
    if not path.is_file():
        raise ConfigError(f"{where}: no such file")
    lim = _limits.current()
    size, most = path.stat().st_size, 64 * lim.document_bytes  # a record of ~10^6 samples
    if size > most:
        raise ConfigError(f"{where}: a file of {size} bytes, more than the {most} a reference may have")
    ta, xa = _reference_columns(path, where, t_col, column)
    if np.any(np.diff(ta) <= 0):
        raise ConfigError(f"{where}: column {t_col!r} must be strictly increasing")
    if hold == "linear" and ta.size > 1:
        with np.errstate(over="ignore", invalid="ignore"):
            slope = np.diff(xa) / np.diff(ta)
        bad = np.flatnonzero(~np.isfinite(slope))
        if bad.size:  # e.g. -1e308 then 1e308 0.1 s later: finite samples, an infinite slope between
            i = int(bad[0])
            raise ConfigError(
                f"{where}: the linear hold between t = {ta[i]:g} and {ta[i + 1]:g} has an infinite slope "
                f"({column} {xa[i]:g} -> {xa[i + 1]:g}); scale the reference or use hold: step"
            )
    return _excitation.Signal.from_record(ta, xa, hold)


def _reference_columns(path: Path, where: str, t_col: str, column: str) -> tuple[np.ndarray, np.ndarray]:
    """The two columns of a reference CSV as float arrays: pandas' C reader for a sound file (a 60 MB file
    as Python lists of strings cost 1.5 GB and 22 s); a file it refuses, or one with a non-finite value, is
    read again row by row, streamed, for the message naming the line."""
    import pandas as pd

    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            header = [h.strip() for h in next(csv.reader(fh), [])]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(f"{where}: cannot be read ({exc})") from None
    if not header:
        raise ConfigError(f"{where}: the file is empty")
    for name in (t_col, column):
        if name not in header:
            raise ConfigError(f"{where}: no column {name!r} (columns: {', '.join(header)})")
    it, ix = header.index(t_col), header.index(column)
    try:
        df = pd.read_csv(path, encoding="utf-8-sig", usecols=[it, ix], dtype=float, header=0)
        cols = sorted({it, ix})
        ta = df.iloc[:, cols.index(it)].to_numpy(dtype=float)
        xa = df.iloc[:, cols.index(ix)].to_numpy(dtype=float)
        if ta.size and np.all(np.isfinite(ta)) and np.all(np.isfinite(xa)):
            return ta, xa
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError):
        pass
    return _reference_rows(path, where, t_col, column, it, ix)


def _reference_rows(
    path: Path, where: str, t_col: str, column: str, it: int, ix: int
) -> tuple[np.ndarray, np.ndarray]:
    """Row by row (streamed, not held as lists): the first bad row is one error with its line."""
    t, x = array("d"), array("d")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            next(reader, None)
            for line, row in enumerate(reader, start=2):
                if not any(c.strip() for c in row):
                    continue
                try:
                    tv, xv = float(row[it]), float(row[ix])
                except (IndexError, ValueError):
                    raise ConfigError(
                        f"{where}:{line}: not a number in column {t_col!r} or {column!r}"
                    ) from None
                if not (math.isfinite(tv) and math.isfinite(xv)):
                    raise ConfigError(
                        f"{where}:{line}: {t_col} = {tv}, {column} = {xv}: must be finite (no NaN)"
                    )
                t.append(tv)
                x.append(xv)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(f"{where}: cannot be read ({exc})") from None
    if not t:
        raise ConfigError(f"{where}: no data rows")
    return np.frombuffer(t, dtype=float).copy(), np.frombuffer(x, dtype=float).copy()


def _reference(value: Any, d: dict, base: Path | None) -> tuple[str, _excitation.Signal | None]:
    """``simulation.reference`` -> (its kind, the reference signal; None for the plain step at 0 and zero,
    which :class:`SimulationSettings` describes by itself)."""
    path = "simulation.reference"
    if not isinstance(value, dict):
        if value not in REFERENCES:
            kinds = ", ".join(REFERENCES)
            raise ConfigError(f"{path}: must be one of {kinds} or a mapping, got {_describe(value)}")
        return value, (_excitation.Signal.ramp(1.0) if value == "ramp" else None)
    kind = "csv" if "csv" in value else value.get("type")
    if kind not in ("step", "ramp", "csv"):
        raise ConfigError(f"{path}.type: must be step or ramp (or give csv: FILE), got {_describe(kind)}")
    _check_keys(value, REFERENCE_KEYS[kind], path, f"reference {kind!r}")
    if kind == "csv":
        return "csv", _read_reference_csv(value, base)
    t0 = _number(value.get("time", 0.0), f"{path}.time")
    if t0 < 0:
        raise ConfigError(f"{path}.time: must be >= 0, got {brief(t0)}")
    if kind == "ramp":
        return "ramp", _excitation.Signal.ramp(_number(value.get("slope", 1.0), f"{path}.slope"), t0)
    if "amplitude" in value and "amplitude" in d and value["amplitude"] != d["amplitude"]:
        raise ConfigError(f"{path}.amplitude: differs from simulation.amplitude (give one)")
    amp = value.get("amplitude", d.get("amplitude", _simulation.DEFAULT_AMPLITUDE))
    amp = _number(amp, f"{path}.amplitude")
    return "step", (_excitation.Signal.step(amp, t0) if t0 > 0 else None)


def _disturbances(value: Any) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """``simulation.disturbances``: a list of ``{at: input | output, time, amplitude}`` steps -> the input
    and the output steps."""
    if not isinstance(value, list):
        raise ConfigError(f"simulation.disturbances: must be a list of mappings, got {_describe(value)}")
    steps: dict[str, list[tuple[float, float]]] = {"input": [], "output": []}
    for i, item in enumerate(value):
        path = f"simulation.disturbances[{i}]"
        dd = _mapping(item, path)
        _check_keys(dd, DISTURBANCE_KEYS, path)
        for key in DISTURBANCE_KEYS:
            if key not in dd:
                raise ConfigError(f"{path}.{key}: required")
        at = dd["at"]
        if at not in steps:
            raise ConfigError(f"{path}.at: must be input or output, got {_describe(at)}")
        t = _number(dd["time"], f"{path}.time")
        if t < 0:
            raise ConfigError(f"{path}.time: must be >= 0, got {brief(t)}")
        steps[at].append((t, _number(dd["amplitude"], f"{path}.amplitude")))
    return steps["input"], steps["output"]


def _noise(value: Any) -> _excitation.Noise:
    d = _mapping(value, "simulation.noise")
    _check_keys(d, NOISE_KEYS, "simulation.noise")
    if "std" not in d:
        raise ConfigError("simulation.noise.std: required")
    std = _number(d["std"], "simulation.noise.std")
    if std < 0:
        raise ConfigError(f"simulation.noise.std: must be >= 0, got {brief(std)}")
    seed = _integer(d.get("seed", 0), "simulation.noise.seed")
    if seed < 0:
        raise ConfigError(f"simulation.noise.seed: must be >= 0, got {seed}")
    return _excitation.Noise(std, seed)


def _inputs(d: dict, base: Path | None, s: SimulationSettings) -> None:
    """The reference, disturbances and noise of the ``simulation`` section into ``s`` (``reference`` its
    kind; ``inputs`` the excitation when it is more than the plain step at 0 or zero reference). Event times
    must lie on the dt grid (checked here, not at the first simulation)."""
    kind, r = _reference(d["reference"], d, base) if "reference" in d else ("step", None)
    if kind == "step" and isinstance(d.get("reference"), dict) and "amplitude" in d["reference"]:
        s.amplitude = _number(d["reference"]["amplitude"], "simulation.reference.amplitude")
    s.reference = kind
    d_u, d_y = _disturbances(d["disturbances"]) if "disturbances" in d else ([], [])
    noise = _noise(d["noise"]) if "noise" in d else None
    if r is None and not d_u and not d_y and noise is None:
        return
    if r is None:
        r = _excitation.Signal.step(s.amplitude) if kind == "step" else _excitation.Signal()
    exc = _excitation.Excitation(
        r=r, d_u=_excitation.disturbance_signal(d_u), d_y=_excitation.disturbance_signal(d_y), noise=noise
    )
    n = int(round(s.t_final / s.dt))
    _check_event_times(d, kind, s)
    for key, sig in (("reference", exc.r), ("disturbances", exc.d_u), ("disturbances", exc.d_y)):
        try:
            sig.pieces_on_grid(s.dt, n)
        except ValueError as err:
            raise ConfigError(f"simulation.{key}: {err}") from None
    s.inputs = exc


def _check_event_times(d: dict, kind: str, s: SimulationSettings) -> None:
    """A step or ramp of the reference needs two samples of response in the record (its specs are measured
    from it); a disturbance must start within the horizon. Refused here, at load, not after the run."""
    ref = d.get("reference")
    if kind in ("step", "ramp") and isinstance(ref, dict):
        t0 = _number(ref.get("time", 0.0), "simulation.reference.time")
        if t0 > s.t_final - s.dt:
            raise ConfigError(
                f"simulation.reference.time: the {kind} at t = {t0:g} s leaves no response in the record "
                f"(t_final = {s.t_final:g} s, dt = {s.dt:g} s); give a time before t_final - dt"
            )
    for i, item in enumerate(d.get("disturbances") or []):
        t = _number(item["time"], f"simulation.disturbances[{i}].time")
        if t >= s.t_final:
            raise ConfigError(
                f"simulation.disturbances[{i}].time: {t:g} s is not before t_final = {s.t_final:g} s "
                "(the disturbance would never act)"
            )


def _settings(value: Any, base: Path | None = None) -> SimulationSettings:
    if value is None:
        return SimulationSettings()
    d = _mapping(value, "simulation")
    _check_keys(d, SIMULATION_KEYS, "simulation")
    kw: dict[str, Any] = {}
    for key in ("t_final", "dt", "amplitude", "initial_output"):
        if key in d:
            kw[key] = _number(d[key], f"simulation.{key}")
    for key in ("t_final", "dt"):
        if key in kw and kw[key] <= 0:
            raise ConfigError(f"simulation.{key}: must be > 0, got {brief(d[key])}")
    if "substeps" in d:
        kw["substeps"] = _integer(d["substeps"], "simulation.substeps")
        if kw["substeps"] < 0:
            raise ConfigError(f"simulation.substeps: must be >= 0 (0 = automatic), got {kw['substeps']}")
    s = SimulationSettings(**kw)
    _limits.check_simulation(s.t_final, s.dt, substeps=max(1, s.substeps))
    if round(s.t_final / s.dt) < 2:
        key = "t_final" if "t_final" in d else "dt"
        raise ConfigError(
            f"simulation.{key}: t_final must be at least two steps of dt ({s.t_final} < 2 * {s.dt})"
        )
    _inputs(d, base, s)
    return s


def check_sizes(loop: Loop, settings: SimulationSettings) -> None:
    """Refuse a loop and settings whose simulation would exceed the size limits (:mod:`fopidlab.limits`):
    the dead-time buffer of one full-record simulation. The engine checks again with the population."""
    arx = hasattr(loop.plant, "delay_samples")
    _limits.check_simulation(
        settings.t_final, settings.dt, delay=float(loop.plant.delay), substeps=max(1, settings.substeps),
        delay_field="plant.delay_samples" if arx else "plant.delay",
    )  # fmt: skip


def loop_from_dict(d: Any, where: str | None = None) -> Loop:
    """A mapping with ``plant`` (required), ``nonlinearity`` and ``controller`` (optional) -> :class:`Loop`.

    Other keys are ignored here (the caller checks the top level). ``where`` names the source in messages.
    """
    try:
        return _loop(_mapping(d, "config"))
    except ConfigError as exc:
        raise ConfigError(_locate(str(exc), d, where)) from None


def _loop(d: dict) -> Loop:
    if "plant" not in d:
        raise ConfigError(f"plant: required (a mapping with type: one of {', '.join(_plants.REGISTRY)})")
    plant = _plant(d["plant"])
    nls = _nonlinearity_list(d.get("nonlinearity"))
    ctrl = _controller(d.get("controller"))
    if getattr(ctrl, "anti_windup", None) is not None and not (
        nls and isinstance(nls[0], _nonlinearities.Saturation)
    ):
        raise ConfigError(
            "controller.anti_windup: needs a saturation right after the controller (the first nonlinearity)"
        )
    return Loop(plant=plant, controller=ctrl, nonlinearities=nls)


# --------------------------------------------------------------------------------------------------------
# studies and the top level
# --------------------------------------------------------------------------------------------------------

SectionParser = Callable[[Any, str], Any]
ConfigCheck = Callable[["Config"], None]

#: study name -> {extra top-level section name -> parser(value, path) -> parsed value}
STUDY_SECTIONS: dict[str, dict[str, SectionParser]] = {}
#: study name -> a check of the whole loaded config (its sections against the loop), run at load time
STUDY_CHECKS: dict[str, ConfigCheck] = {}
#: study name -> its own way to build the loop, given the config's (``study: diagnose`` keeps an ARX plant
#: that has no continuous equivalent, which it runs as a difference equation)
LoopBuilder = Callable[[dict, Callable[[dict], Loop]], Loop]
STUDY_LOOPS: dict[str, LoopBuilder] = {}
DEFAULT_STUDY = "simulate"

COMMON_KEYS = ("name", "description", "study", "plant", "nonlinearity", "controller", "simulation", "sweep")


def register_study(
    name: str,
    sections: dict[str, SectionParser] | None = None,
    check: ConfigCheck | None = None,
    loop: LoopBuilder | None = None,
) -> None:
    """Make ``study: <name>`` valid, with its extra top-level sections and their parsers.

    A parser receives the section's value (a :class:`LineDict` for a mapping) and its path, returns the
    parsed value (stored in :attr:`Config.sections`) and raises :class:`ConfigError` messages that start
    with the offending field (``tuning.iterations: must be ...``); the line is added for it. ``check``
    (optional) receives the built :class:`Config`, for what a section alone cannot tell (a bound against
    the controller's parameters, a horizon against ``simulation.dt``): its errors get their line too, so
    they surface when the config is loaded, not inside a worker. ``loop`` (optional) builds the study's
    loop from the document and the config's own builder (which it may call).
    """
    clash = set(sections or {}) & set(COMMON_KEYS)
    if clash:
        raise ValueError(f"study {name!r}: sections {sorted(clash)} are common keys")
    STUDY_SECTIONS[name] = dict(sections or {})
    if check is None:
        STUDY_CHECKS.pop(name, None)
    else:
        STUDY_CHECKS[name] = check
    if loop is None:
        STUDY_LOOPS.pop(name, None)
    else:
        STUDY_LOOPS[name] = loop


#: the package of the study plug-ins: ``study: NAME`` is the module ``STUDY_PACKAGE.NAME``, which registers
#: itself on import. The config loader imports it when it first meets the name (the studies import this
#: module, not the other way round), so loading a config never depends on what was imported before.
STUDY_PACKAGE = "fopidlab.studies"
_STUDY_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


def study_sections(name: str) -> dict[str, SectionParser] | None:
    """The sections of ``study: <name>`` (importing its module on first use), None for an unknown study."""
    if name not in STUDY_SECTIONS and _STUDY_NAME.match(name):
        module = f"{STUDY_PACKAGE}.{name}"
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
    return STUDY_SECTIONS.get(name)


def known_studies() -> list[str]:
    """Every study name: the registered ones and the modules of :data:`STUDY_PACKAGE` (each imported)."""
    package = importlib.import_module(STUDY_PACKAGE)
    for info in pkgutil.iter_modules(package.__path__):
        study_sections(info.name)
    return sorted(STUDY_SECTIONS)


@dataclass
class Config:
    """A loaded config: the raw document, the loop and settings built from it, and where it came from."""

    raw: dict
    name: str
    loop: Loop
    settings: SimulationSettings
    study: str = DEFAULT_STUDY
    description: str = ""
    source: Path | None = None
    sections: dict[str, Any] = field(default_factory=dict)
    sweep: Sweep | None = None


_BAD_NAME = re.compile(r"[/\\\x00]")


def plain_name(value: Any, path: str = "name") -> str:
    """A ``name:`` that becomes a file or folder name (``runs/<name>/``): a non-empty string that is a plain
    file name, so that ``../x`` or ``/tmp/x`` cannot write outside the run folder."""
    name = _string(value, path).strip()
    if not name or name in (".", "..") or _BAD_NAME.search(name):
        raise ConfigError(f"{path}: must be a non-empty string without path separators, got {brief(name)}")
    return name


def config_from_dict(
    doc: Any, source: str | Path | None = None, *, default_name: str | None = None
) -> Config:
    """Validate a parsed document (from :func:`parse_yaml` or a plain dict) and build the :class:`Config`."""
    label = str(source) if source is not None else None
    try:
        return _config(doc, label, default_name)
    except _LocatedError as exc:  # a sweep point's error, already placed at its line
        line = f"line {exc.line}" if exc.line is not None else None
        if label is not None:
            line = f"{label}:{exc.line}" if exc.line is not None else label
        raise ConfigError(f"{line}: {exc}" if line else str(exc)) from None
    except ConfigError as exc:
        raise ConfigError(_locate(str(exc), doc, label)) from None


def _config(doc: Any, label: str | None, default_name: str | None) -> Config:
    if doc is None:
        raise ConfigError("config: the file is empty; expected a mapping with at least a 'plant' section")
    d = _mapping(doc, "config")
    study = d.get("study", DEFAULT_STUDY)
    extra = study_sections(study) if isinstance(study, str) else None
    if extra is None:
        raise ConfigError(f"study: must be one of {', '.join(known_studies())}, got {_describe(study)}")
    allowed = [*COMMON_KEYS, *extra]
    for key in d:
        if key not in allowed:
            raise ConfigError(
                f"{key}: unknown top-level key for study {study!r} (allowed: {', '.join(allowed)})"
            )
    name = plain_name(d.get("name", default_name if default_name is not None else "config"))
    description = _string(d.get("description", ""), "description")
    loop = STUDY_LOOPS[study](d, _loop) if study in STUDY_LOOPS else _loop(d)
    settings = _settings(d.get("simulation"), Path(label).parent if label is not None else None)
    check_sizes(loop, settings)
    sections = {key: parser(d[key], key) for key, parser in extra.items() if key in d}
    source = Path(label) if label is not None else None
    sweep = _sweep(d, label, name) if "sweep" in d else None
    config = Config(
        raw=d, name=name, loop=loop, settings=settings, study=study, description=description, source=source,
        sections=sections, sweep=sweep,
    )  # fmt: skip
    check = STUDY_CHECKS.get(study)
    if check is not None:
        check(config)
    return config


# --------------------------------------------------------------------------------------------------------
# sweeps
# --------------------------------------------------------------------------------------------------------

#: keys of the ``sweep`` section
SWEEP_KEYS = ("grid", "zip", "each", "names", "tables")
#: keys of one derived table of ``sweep.tables``
SWEEP_TABLE_KEYS = ("from", "where", "columns", "digits", "reference")
#: keys of a derived table's ``reference`` (a paper's table beside ours)
SWEEP_REFERENCE_KEYS = ("file", "table", "match", "values")
#: top-level keys a sweep may not vary (they name the run, not a point of it)
_UNSWEPT = ("name", "description", "study", "sweep")


#: a config path: ``plant.delay``, ``nonlinearity[1].H``, ``controller``
_PATH_RE = re.compile(r"^[A-Za-z_]\w*(?:\[\d+\])*(?:\.[A-Za-z_]\w*(?:\[\d+\])*)*$")


class _LocatedError(ConfigError):
    """A sweep error whose line is known (the axis' value), not found from a field path."""

    def __init__(self, message: str, line: int | None) -> None:
        super().__init__(message)
        self.line = line


@dataclass
class SweepAxis:
    """One swept config path: its values, and the label of each value in tables and folder names (the value
    itself for a number or a string, ``names`` for a mapping such as a whole controller)."""

    path: str
    values: list[Any]
    labels: list[Any]
    zipped: bool
    #: an ``each`` axis: varied one at a time, every other ``each`` path at the config's own value
    alone: bool = False

    @property
    def kind(self) -> str:
        """The axis' section in ``sweep``: grid, zip or each."""
        return "each" if self.alone else "zip" if self.zipped else "grid"


@dataclass
class SweepPoint:
    """One point of a sweep: ``coordinates`` (path -> label, in axis order), its validated config and the
    document it was built from (the point's identity: what its cache key hashes)."""

    coordinates: dict[str, Any]
    config: Config
    document: dict


@dataclass
class Sweep:
    """A config's ``sweep`` section: the axes, every point (grid axes crossed, zip axes side by side, the
    grid outermost) and the derived tables (``name -> spec``, checked here, computed by the sweep study)."""

    axes: list[SweepAxis]
    points: list[SweepPoint]
    tables: dict[str, dict[str, Any]]


def _plain(value: Any) -> Any:
    """A parsed YAML value as plain dicts and lists (the point documents are hashed and copied)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def _set_path(doc: dict, path: str, value: Any) -> None:
    """Set ``path`` (``plant.delay``, ``nonlinearity[1].H``, ``controller``) in the plain document ``doc``."""
    tokens = _TOKEN_RE.findall(path)
    node: Any = doc
    for k, (name, index) in enumerate(tokens):
        last = k == len(tokens) - 1
        if name:
            if not isinstance(node, dict):
                raise ConfigError(f"{path}: {name!r} is not inside a mapping here")
            if last:
                node[name] = value
            else:
                if not isinstance(node.get(name), (dict, list)):
                    node[name] = {}
                node = node[name]
        else:
            i = int(index)
            if not isinstance(node, list) or not 0 <= i < len(node):
                raise ConfigError(f"{path}: no item [{i}] here")
            if last:
                node[i] = value
            else:
                node = node[i]


def _axis_label(value: Any, path: str, axis: str) -> Any:
    if isinstance(value, bool) or value is None:
        return str(value).lower()
    if isinstance(value, (int, float, str)):
        return value
    raise ConfigError(f"{path}: a mapping or list value needs its label in sweep.names.{axis}")


def _sweep_axes(d: dict) -> list[SweepAxis]:
    names = _mapping(d.get("names", {}), "sweep.names")
    axes: list[SweepAxis] = []
    zip_len = None
    for kind in ("grid", "zip", "each"):
        section = _mapping(d.get(kind, {}), f"sweep.{kind}")
        for path, values in section.items():
            where = f"sweep.{kind}.{path}"
            if not isinstance(path, str) or not _PATH_RE.match(path):
                raise ConfigError(f"sweep.{kind}: {brief(path)} is not a config path (like plant.delay)")
            top = path.split(".")[0].split("[")[0]
            if top in _UNSWEPT:
                raise ConfigError(f"{where}: {top!r} cannot be swept (it names the run, not a point)")
            if any(a.path == path for a in axes):
                raise ConfigError(f"{where}: swept twice")
            if not isinstance(values, list) or not values:
                raise ConfigError(f"{where}: must be a non-empty list of values, got {_describe(values)}")
            if kind == "zip":
                if zip_len is not None and len(values) != zip_len:
                    raise ConfigError(f"{where}: {len(values)} values, the other zip axes have {zip_len}")
                zip_len = len(values)
            if path in names:
                labels = names[path]
                if not isinstance(labels, list) or len(labels) != len(values):
                    raise ConfigError(f"sweep.names.{path}: must be a list of {len(values)} labels")
                labels = [_axis_label(x, f"sweep.names.{path}", path) for x in labels]
            else:
                labels = [_axis_label(x, where, path) for x in values]
            if len({str(x) for x in labels}) != len(labels):
                raise ConfigError(f"{where}: labels must be distinct, got {labels!r}")
            axes.append(SweepAxis(path, _plain(values), labels, kind == "zip", kind == "each"))
    for path in names:
        if not any(a.path == path for a in axes):
            raise ConfigError(f"sweep.names.{path}: not a swept path")
    if not axes:
        raise ConfigError("sweep: needs grid, zip or each with at least one path: [values]")
    return axes


def _sweep_tables(d: dict) -> dict[str, dict[str, Any]]:
    """The ``sweep.tables`` specs: ``name: {from, where, columns, digits, reference}`` (see the README)."""
    out = {}
    for tname, spec in _mapping(d.get("tables", {}), "sweep.tables").items():
        where = f"sweep.tables.{tname}"
        plain_name(tname, where)
        s = _mapping(spec, where)
        _check_keys(s, SWEEP_TABLE_KEYS, where)
        table = {
            "from": _string(s.get("from"), f"{where}.from"),
            "where": _plain(_mapping(s.get("where", {}), f"{where}.where")),
            "columns": _plain(_mapping(s.get("columns", {}), f"{where}.columns")),
            "digits": _integer(s.get("digits", 10), f"{where}.digits"),
            "reference": None,
        }
        for col, src in table["columns"].items():
            _string(src, f"{where}.columns.{col}")
        if not 1 <= table["digits"] <= 17:
            raise ConfigError(f"{where}.digits: must be in 1..17, got {table['digits']}")
        if "reference" in s:
            ref = _mapping(s["reference"], f"{where}.reference")
            _check_keys(ref, SWEEP_REFERENCE_KEYS, f"{where}.reference")
            table["reference"] = {
                "file": _string(ref.get("file"), f"{where}.reference.file"),
                "table": _string(ref.get("table"), f"{where}.reference.table"),
                "match": _convert(ref.get("match"), list[str], f"{where}.reference.match"),
                "values": _convert(ref.get("values"), list[str], f"{where}.reference.values"),
            }
        out[tname] = table
    return out


def _axis_line(doc: dict, kind: str, path: str, index: int | None) -> int | None:
    """The line of ``sweep.<kind>.<path>`` (its ``index``-th value when given) in the parsed document."""
    sweep = doc.get("sweep")
    section = sweep.get(kind) if isinstance(sweep, dict) else None
    line = getattr(section, "line", None)
    if isinstance(section, LineDict) and path in section:
        line = section.key_lines.get(path, line)
        values = section[path]
        if index is not None and isinstance(values, LineList) and index < len(values.item_lines):
            line = values.item_lines[index]
    return line


def _sweep(d: dict, label: str | None, name: str) -> Sweep:
    """Expand the ``sweep`` section into its points, each validated as a config of its own: an unknown path
    or a value the schema refuses at any point is one error naming the swept field and its line."""
    sec = _mapping(d["sweep"], "sweep")
    _check_keys(sec, SWEEP_KEYS, "sweep")
    axes = _sweep_axes(sec)
    tables = _sweep_tables(sec)
    grid = [a for a in axes if a.kind == "grid"]
    zipped = [a for a in axes if a.kind == "zip"]
    # one at a time: each value of each ``each`` axis alone (none when there is no such axis)
    alone = [[(a, i)] for a in axes if a.kind == "each" for i in range(len(a.values))] or [[]]
    n_zip = len(zipped[0].values) if zipped else 1
    n_points = math.prod(len(a.values) for a in grid) * n_zip * len(alone)
    if n_points > _SWEEP_MAX_POINTS:
        raise ConfigError(f"sweep: {n_points} points, more than {_SWEEP_MAX_POINTS}")
    combos = [
        [*g, *[(a, j) for a in zipped], *e]
        for g in itertools.product(*[[(a, i) for i in range(len(a.values))] for a in grid])
        for j in range(n_zip)
        for e in alone
    ]
    base = {k: _plain(v) for k, v in d.items() if k != "sweep"}
    points = []
    for combo in combos:
        doc = copy.deepcopy(base)
        for axis, i in combo:
            try:
                _set_path(doc, axis.path, copy.deepcopy(axis.values[i]))
            except ConfigError as exc:
                raise _LocatedError(
                    f"sweep.{axis.kind}.{axis.path}: {exc}", _axis_line(d, axis.kind, axis.path, None)
                ) from None
        try:
            cfg = _config(doc, label, name)
        except ConfigError as exc:
            axis, i = _culprit(combo, str(exc))
            at = ", ".join(f"{a.path} = {a.labels[j]}" for a, j in combo)
            raise _LocatedError(
                f"sweep.{axis.kind}.{axis.path}[{i}]: at the point {at}: {exc}",
                _axis_line(d, axis.kind, axis.path, i),
            ) from None
        points.append(SweepPoint(_coordinates(combo), cfg, doc))
    return Sweep(axes, points, tables)


#: the coordinates of a point's ``each`` axis: which path is varied, and its value's label
EACH_COORDINATES = ("parameter", "value")


def _coordinates(combo: list[tuple[SweepAxis, int]]) -> dict[str, Any]:
    """A point's coordinates: ``path: label`` per grid or zip axis, and for the ``each`` axis varied here
    ``parameter: path, value: label`` (the ``each`` paths differ from point to point, so they share two
    columns instead of one each)."""
    coords: dict[str, Any] = {}
    for a, i in combo:
        coords.update(dict(zip(EACH_COORDINATES, (a.path, a.labels[i]), strict=True)) if a.alone
                      else {a.path: a.labels[i]})  # fmt: skip
    return coords


def _culprit(combo: list[tuple[SweepAxis, int]], message: str) -> tuple[SweepAxis, int]:
    """The axis a point's error is about: the one whose path is the longest prefix of the message's field
    (``plant.delay: must be ...`` -> the ``plant.delay`` or ``plant`` axis), else the last axis."""
    field_name, _ = _split_field(message)
    best = None
    for axis, i in combo:
        if field_name is not None and (field_name == axis.path or field_name.startswith(axis.path + ".")
                                       or field_name.startswith(axis.path + "[")):  # fmt: skip
            if best is None or len(axis.path) > len(best[0].path):
                best = (axis, i)
    return best if best is not None else combo[-1]


#: the most points one sweep may have (each is a whole study)
_SWEEP_MAX_POINTS = 10_000


def read_document(path: str | Path, what: str = "config file") -> Any:
    """Read and parse a YAML file (a config, a model): missing files, directories, files over the size limit,
    non-UTF-8 text and YAML errors are one-line :class:`ConfigError`; a byte-order mark is ignored."""
    p = Path(path)
    label = str(path)
    if not p.exists():
        raise ConfigError(f"{label}: no such file")
    if p.is_dir():
        raise ConfigError(f"{label}: is a directory, not a {what}")
    try:
        lim = _limits.current()
        size = p.stat().st_size
        if size > lim.document_bytes:  # before reading it: a config is a few kB
            raise _limits.refuse(label, f"a file of {size} bytes", "document_bytes", lim)
        text = p.read_text(encoding="utf-8-sig")  # a byte-order mark is not part of the document
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{label}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise ConfigError(f"{label}: cannot be read ({exc.strerror})") from None
    return parse_yaml(text, label)


def load_config(path: str | Path) -> Config:
    """Read, parse and validate a YAML config file. Every problem is a one-line :class:`ConfigError`."""
    return config_from_dict(read_document(path), str(path), default_name=Path(path).stem)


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
