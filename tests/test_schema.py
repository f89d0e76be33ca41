"""The schema documents itself (issue 11 item 7): ``fopidlab schema`` lists, for every section, exactly the
keys its validator accepts, with the defaults the loader really uses, a type and a meaning each; the README's
schema section is its output."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from fopidlab import config
from fopidlab.cli import app
from fopidlab.config import (
    STUDY_SECTIONS,
    known_studies,
    loop_from_dict,
    schema_sections,
    settings_from_dict,
)
from fopidlab.errors import ConfigError
from fopidlab.models import controllers, nonlinearities, plants
from fopidlab.schema import BEGIN, END, readme_with_schema, schema

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
ALLOWED = re.compile(r"\(allowed: ([^)]*)\)")

runner = CliRunner()


def _top_keys(section: str) -> list[str]:
    """The schema's keys of a section without the nested ones (``quick.repeats``)."""
    (sec,) = [s for s in schema_sections() if s.name == section]
    return [k.key for k in sec.keys if "." not in k.key]


def _allowed(exc: pytest.ExceptionInfo) -> list[str]:
    """The allowed keys a validator lists in its unknown-key message."""
    m = ALLOWED.search(str(exc.value))
    assert m, str(exc.value)
    return [k for k in m.group(1).split(", ") if k != "type"]


def test_readme_schema_section_is_the_generated_one():
    text = README.read_text(encoding="utf-8")
    assert BEGIN in text and END in text
    assert readme_with_schema(text) == text, "run: fopidlab schema --readme README.md"


def test_every_key_and_section_is_documented():
    known_studies()
    sections = schema_sections()
    names = [s.name for s in sections]
    for study, extra in STUDY_SECTIONS.items():
        for section in extra:
            assert section in names, (study, section)
    missing = [
        f"{s.name}: {k.key} ({'type' if not k.type else 'meaning'})"
        for s in sections
        for k in s.keys
        if not k.type or not k.meaning.strip()
    ]
    assert not missing, missing
    assert all(s.meaning for s in sections), [s.name for s in sections if not s.meaning]
    assert all(s.keys for s in sections if s.name != "controller type: none")


@pytest.mark.parametrize("kind", list(plants.REGISTRY))
def test_plant_keys_are_the_loaders(kind):
    with pytest.raises(ConfigError) as exc:
        loop_from_dict({"plant": {"type": kind, "no_such_key": 1}})
    assert _allowed(exc) == _top_keys(f"plant type: {kind}")


@pytest.mark.parametrize("kind", list(controllers.REGISTRY))
def test_controller_keys_are_the_loaders(kind):
    with pytest.raises(ConfigError) as exc:
        loop_from_dict({"plant": {"type": "dc_motor"}, "controller": {"type": kind, "no_such_key": 1}})
    assert _allowed(exc) == _top_keys(f"controller type: {kind}")


@pytest.mark.parametrize("kind", list(nonlinearities.REGISTRY))
def test_nonlinearity_keys_are_the_loaders(kind):
    with pytest.raises(ConfigError) as exc:
        loop_from_dict({"plant": {"type": "dc_motor"}, "nonlinearity": {"type": kind, "no_such_key": 1}})
    assert _allowed(exc) == _top_keys(f"nonlinearity type: {kind}")


def test_simulation_keys_and_defaults_are_the_loaders():
    with pytest.raises(ConfigError) as exc:
        settings_from_dict({"no_such_key": 1})
    assert _allowed(exc) == _top_keys("simulation")
    loaded = settings_from_dict(None)
    (sec,) = [s for s in schema_sections() if s.name == "simulation"]
    for k in sec.keys:
        assert yaml.safe_load(k.default) == getattr(loaded, k.key), k


def test_study_section_keys_are_the_parsers():
    known_studies()
    checked = 0
    for extra in STUDY_SECTIONS.values():
        for section, parser in extra.items():
            with pytest.raises(ConfigError) as exc:
                parser({"no_such_key": 1}, section)
            assert _allowed(exc) == _top_keys(section), section
            checked += 1
    assert checked >= 6  # tuning, runner, limit_cycle, loop_shaping, incubator, diagnose


def test_plugin_defaults_are_the_constructors():
    """A default printed for a plug-in key is the value the class takes when the key is left out."""
    for kind, cls in controllers.REGISTRY.items():
        (sec,) = [s for s in schema_sections() if s.name == f"controller type: {kind}"]
        required = {k.key: 0.1 for k in sec.keys if k.default == config.REQUIRED}
        built = cls(**required)
        for k in sec.keys:
            if "." in k.key or k.key in required or k.key == "approximation":
                continue
            assert yaml.safe_load(k.default) == getattr(built, k.key), (kind, k)
    pid = [s for s in schema_sections() if s.name == "controller type: fopid"][0]
    band = [k for k in pid.keys if k.key == "approximation.band"][0]
    assert yaml.safe_load(band.default) == list(controllers.FOPID().approximation.band)


def test_tuning_defaults_are_the_parsers():
    from fopidlab.studies.tuning_study import parse_tuning

    spec = parse_tuning(
        {"optimizers": ["PSO"], "costs": ["IAE"], "bounds": {"b": {"kp": [0, 1], "ki": [0, 1], "kd": [0, 1]}}}
    )
    rows = {k.key: k for k in schema("tuning").rows()}
    for key in ("repeats", "agents", "iterations"):
        assert yaml.safe_load(rows[key].default) == getattr(spec, key)
    for key in ("repeats", "agents", "iterations", "t_final"):
        assert yaml.safe_load(rows[f"quick.{key}"].default) == getattr(spec.quick, key)
    assert rows["optimizers"].default == rows["bounds"].default == config.REQUIRED


def test_a_new_key_appears_by_being_declared(monkeypatch):
    """Adding a key where the validator declares it lists it at once (undocumented until it gets a meaning,
    which :func:`test_every_key_and_section_is_documented` demands)."""
    from fopidlab.configuration import keydocs  # the module whose schema listing reads SIMULATION_KEYS

    monkeypatch.setattr(keydocs, "SIMULATION_KEYS", (*config.SIMULATION_KEYS, "jitter"))
    rows = {k.key: k for k in schema("simulation").rows()}
    assert "jitter" in rows and rows["jitter"].meaning == ""
    monkeypatch.setitem(config.SIMULATION_DOCS, "jitter", ("mapping", "null", "sampling jitter"))
    assert schema("simulation").rows()[-1].meaning == "sampling jitter"


def test_a_new_section_and_sub_keys_appear_by_being_documented(monkeypatch):
    """A section every study accepts (a future ``sweep``) is listed once documented, its ``key.sub`` docs
    right after their key."""
    docs = {"grid": ("mapping", "{}", "the grid"), "grid.mode": ("grid | zip", "grid", "how axes combine")}
    monkeypatch.setitem(
        config.SECTION_DOCS, "sweep_x", ("a sweep", lambda s: config.schema_keys(s, ["grid"], docs))
    )
    (sec,) = schema("sweep_x").sections
    assert sec.studies == () and [(k.key, k.type, k.default) for k in sec.keys] == [
        ("grid", "mapping", "{}"),
        ("grid.mode", "grid | zip", "grid"),
    ]


def test_section_selection():
    assert [s.name for s in schema("plant").sections] == [f"plant type: {k}" for k in plants.REGISTRY]
    assert [s.name for s in schema("relay").sections] == ["nonlinearity type: relay"]
    with pytest.raises(ConfigError, match="no section 'nope'"):
        schema("nope")


def test_cli_schema():
    res = runner.invoke(app, ["schema", "tuning"])
    assert res.exit_code == 0, res.output
    for key in ("optimizers", "costs", "bounds", "quick.t_final", "compare"):
        assert re.search(rf"^\s+{re.escape(key)}\s", res.output, re.M), key
    res = runner.invoke(app, ["schema", "--markdown"])
    assert res.exit_code == 0 and res.output == schema().markdown()
    res = runner.invoke(app, ["schema", "nope"])
    assert res.exit_code == 2 and res.output.count("\n") == 1
    assert res.output.startswith("fopidlab: error: schema: no section 'nope'")


def test_cli_readme_update(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{BEGIN}\nstale\n{END}\n\nafter\n", encoding="utf-8")
    res = runner.invoke(app, ["schema", "--readme", str(readme)])
    assert res.exit_code == 0, res.output
    text = readme.read_text(encoding="utf-8")
    assert "stale" not in text and text.endswith(f"{END}\n\nafter\n") and "#### `tuning`" in text
    res = runner.invoke(app, ["schema", "--readme", str(readme)])
    assert "already up to date" in res.output
    readme.write_text("no markers\n", encoding="utf-8")
    res = runner.invoke(app, ["schema", "--readme", str(readme)])
    assert res.exit_code == 2 and "markers" in res.output
