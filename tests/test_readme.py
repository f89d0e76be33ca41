"""Every README command works as written (issue 11, acceptance): each ``fopidlab COMMAND`` of the command
table exists (its ``--help`` runs), the cheap ones run as written, every ``configs/*.yaml`` the README names
exists and loads (but the error message's example configs/x.yaml), its YAML example is a valid config, and
every ``make`` target it names is in the Makefile."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from fopidlab.cli import app
from fopidlab.config import config_from_dict, load_config

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")
runner = CliRunner()

#: the commands of the README's table: ``| `fopidlab NAME ...` |``
COMMANDS = sorted(set(re.findall(r"^\| `fopidlab ([a-z]+)", README, re.M)))


def test_the_table_lists_the_commands():
    assert {"simulate", "run", "analyze", "realize", "schema", "stability"} <= set(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_listed_command_has_help(command):
    res = runner.invoke(app, [command, "--help"])
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize(
    "argv",
    [
        ["--version"],
        ["schema"],
        ["schema", "tuning", "--markdown"],
        ["stability", "configs/pid_eq58.yaml"],
        ["simulate", "configs/pid_eq58.yaml", "--out", "{out}"],
        ["realize", "configs/fopid_eq59.yaml", "--out", "{out}"],
    ],
)
def test_cheap_commands_run_as_written(argv, monkeypatch, tmp_path):
    monkeypatch.chdir(ROOT)
    res = runner.invoke(app, [a.format(out=tmp_path) for a in argv])
    assert res.exit_code == 0, res.output


def test_named_configs_exist_and_load():
    named = sorted(set(re.findall(r"configs/[A-Za-z0-9_]+\.yaml", README)) - {"configs/x.yaml"})
    assert len(named) >= 5
    for path in named:
        load_config(ROOT / path)


def test_yaml_examples_are_valid_configs():
    """Every YAML block of the README with a plant (the schema example, the tuning example) loads."""
    blocks = [yaml.safe_load(b) for b in re.findall(r"```yaml\n(.*?)```", README, re.S)]
    configs = [config_from_dict(b) for b in blocks if isinstance(b, dict) and "plant" in b]
    assert len(configs) >= 1
    schema_example = configs[[b.get("study", "simulate") for b in blocks if "plant" in b].index("simulate")]
    assert schema_example.loop.controller.type_name == "fopid"
    assert schema_example.loop.nonlinearities[0].type_name == "backlash"


def test_make_targets_exist():
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    targets = set(re.findall(r"`make ([a-z]+)", README)) | set(re.findall(r"^make ([a-z]+)", README, re.M))
    assert {"run", "test"} <= targets
    for t in targets:
        assert re.search(rf"^{t}:", makefile, re.M), t
