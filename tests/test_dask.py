"""The tuning study on a dask cluster (fopidlab.studies.backends): same results as a local run, no run lost
or duplicated when a worker dies mid-study, and the ``runner`` section / ``--backend`` options checked like
every config field. The cluster is a real one on loopback: 2 worker processes of 1 thread each."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import time
from pathlib import Path

import pandas as pd
import pytest
from conftest import REPO
from typer.testing import CliRunner

from fopidlab.cli import app
from fopidlab.config import config_from_dict, load_config, parse_yaml
from fopidlab.errors import ConfigError
from fopidlab.studies import backends
from fopidlab.studies.backends import RunnerSpec, parse_runner, with_runner
from fopidlab.studies.tuning_study import expand_groups, run_tuning

# distributed (the optional extra fopidlab[dask]; the config and CLI checks below run without it) is imported
# by the tests that use it, not here: its ~1 s import would run on every pytest-xdist worker at collection
HAVE_DISTRIBUTED = importlib.util.find_spec("distributed") is not None

# module-scoped fixtures: under pytest-xdist (`make test`: -n 2 --dist loadgroup) the module stays on one
# worker, so they are built once
pytestmark = pytest.mark.xdist_group("test_dask")
needs_distributed = pytest.mark.skipif(
    not HAVE_DISTRIBUTED, reason="distributed is not installed (pip install '.[dask]')"
)

ROOT = REPO

PID_CONFIG = ROOT / "configs" / "backlash_pid.yaml"


def small_config():
    """configs/backlash_pid.yaml cut to 6 groups of 2 repeats x 10 agents x 10 iterations over 10 s: long
    enough (about 0.1-0.5 s a group) for a worker to be killed while it computes one."""
    doc = parse_yaml(PID_CONFIG.read_text())
    doc["name"] = "daskkill"
    doc["tuning"].update(
        optimizers=["PSO", "GWO", "WOA"], costs=["ISE", "ITAE"], tables={"statistics": {"k75": "table06"}},
        quick={"repeats": 2, "agents": 10, "iterations": 10, "t_final": 10},
    )  # fmt: skip
    return config_from_dict(doc, "daskkill.yaml")


@pytest.fixture(scope="module")
def cluster():
    import distributed

    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as c:
        yield c


def _same_results(local: Path, remote: Path) -> None:
    """Every column of results.csv but the measured wall time, the convergence and the tables: identical."""
    a, b = (pd.read_csv(d / "results.csv").drop(columns=["wall_s"]) for d in (local, remote))
    pd.testing.assert_frame_equal(a, b)
    for name in ("convergence.csv", *(p.name for p in local.glob("table*.csv"))):
        assert (local / name).read_bytes() == (remote / name).read_bytes(), name


@needs_distributed
def test_quick_pid_study_on_dask_equals_the_local_run(cluster, tmp_path):
    """configs/backlash_pid.yaml --quick on the cluster == run_tuning --jobs 1 here."""
    run_tuning(load_config(PID_CONFIG), tmp_path / "local", jobs=1, quick=True, figures=False)
    out = tmp_path / "dask"
    remote = with_runner(load_config(PID_CONFIG), "dask", cluster.scheduler_address)
    summary = run_tuning(remote, out, quick=True, figures=False).summary
    assert summary["groups"] == "25 (0 reused from parts/, 25 computed)"
    _same_results(tmp_path / "local" / "quick", out / "quick")
    man = json.loads((out / "quick" / "manifest.json").read_text())
    assert man["runner"] == {"backend": "dask", "scheduler": cluster.scheduler_address}
    # the driver wrote the parts: a rerun on the local backend reuses all of them
    again = run_tuning(load_config(PID_CONFIG), out, jobs=1, quick=True, figures=False).summary
    assert again["groups"] == "25 (25 reused from parts/, 0 computed)"
    _same_results(tmp_path / "local" / "quick", out / "quick")


@needs_distributed
def test_a_worker_killed_mid_study_loses_and_duplicates_no_run(cluster, tmp_path):
    """SIGKILL the worker computing a group as soon as the first group is back: the scheduler reruns its
    tasks on the other worker (their transition story shows a second 'processing'), and the results equal
    the local run's, every run exactly once."""
    import distributed

    cfg = small_config()
    run_tuning(cfg, tmp_path / "local", jobs=1, quick=True, figures=False)
    with distributed.Client(cluster.scheduler_address, set_as_default=False) as client:
        client.wait_for_workers(2, timeout=60)
        pids = client.run(os.getpid)
        killed: dict[str, object] = {}

        def kill_a_busy_worker(done: int, total: int, label: str) -> None:
            if done != 1 or killed:
                return
            deadline = time.monotonic() + 10
            while not (busy := {w: keys for w, keys in client.processing().items() if keys}):
                assert time.monotonic() < deadline, "no group in flight after the first one came back"
                time.sleep(0.01)
            victim, keys = next(iter(busy.items()))
            os.kill(pids[victim], signal.SIGKILL)
            killed.update(worker=victim, keys=list(keys))

        remote = with_runner(cfg, "dask", cluster.scheduler_address)
        summary = run_tuning(
            remote, tmp_path / "dask", quick=True, figures=False, progress=kill_a_busy_worker
        ).summary

        def stories(dask_scheduler, keys):
            return {k: [(start, finish) for _, start, finish, *_ in dask_scheduler.story(k)] for k in keys}

        story = client.run_on_scheduler(stories, keys=killed["keys"])
    assert summary["groups"] == "6 (0 reused from parts/, 6 computed)"
    df = pd.read_csv(tmp_path / "dask" / "quick" / "results.csv")
    assert len(df) == 12 and df["run_id"].is_unique and (df["status"] == "ok").all()
    _same_results(tmp_path / "local" / "quick", tmp_path / "dask" / "quick")
    # every key of the victim went to a worker twice; it may have finished on the victim too (a group done
    # between the pick and the kill: its result died with the worker and was computed again), which is why
    # the exactly-once guarantee is the results table's, checked above, not the task story's
    for key, transitions in story.items():
        assert sum(finish == "processing" for _, finish in transitions) >= 2, (key, transitions)
        assert sum(finish == "memory" for _, finish in transitions) >= 1, (key, transitions)


def test_runner_section_is_checked_like_every_field(tmp_path):
    base = PID_CONFIG.read_text()
    line = base.count("\n") + 1  # the runner section goes at the end
    path = tmp_path / "r.yaml"
    cases = [
        ("runner: {backend: dask, workers: 3}", rf"r\.yaml:{line}: runner\.workers: unknown key"),
        ("runner: {backend: spark}", r"runner\.backend: must be one of local, dask, got 'spark'"),
        ("runner: {backend: dask}", rf"r\.yaml:{line}: runner\.scheduler: required with backend dask"),
        ("runner: {scheduler: tcp://h:1}", r"runner\.scheduler: applies to backend dask only"),
        ("runner: {backend: dask, scheduler: h:1}", r"runner\.scheduler: must be a scheduler address"),
        ("runner: {backend: 3}", r"runner\.backend: must be a string, got 3"),
    ]  # fmt: skip
    for section, message in cases:
        path.write_text(base + section + "\n")
        with pytest.raises(ConfigError, match=message):
            load_config(path)
    path.write_text(base + "runner: {backend: dask, scheduler: 'tcp://10.0.0.5:8786'}\n")
    cfg = load_config(path)
    assert cfg.sections["runner"].describe() == {"backend": "dask", "scheduler": "tcp://10.0.0.5:8786"}
    assert parse_runner(None) == RunnerSpec()
    # the options override the section; --scheduler alone means dask; errors name the option
    assert with_runner(cfg, "local", None).sections["runner"].describe()["backend"] == "local"
    plain = load_config(PID_CONFIG)
    assert with_runner(plain, None, "tcp://h:2").sections["runner"].describe() == {
        "backend": "dask", "scheduler": "tcp://h:2"
    }  # fmt: skip
    with pytest.raises(ConfigError, match=r"^--scheduler: required with backend dask"):
        with_runner(plain, "dask", None)
    # the groups (and so the parts' hashes) do not depend on where they run
    hashes = [[g.spec_hash for g in expand_groups(c, True)] for c in (cfg, plain)]
    assert hashes[0] == hashes[1]


def test_backend_options_reach_the_runner_and_errors_are_one_line(tmp_path):
    def run(config: Path, *options: str):
        return CliRunner().invoke(app, ["run", str(config), "--out", str(tmp_path), *options])

    res = run(ROOT / "configs" / "backlash_open_loop.yaml", "--backend", "dask")
    assert res.exit_code == 2
    assert "fopidlab: error: --backend/--scheduler: study 'simulate' has no parallel work" in res.output
    res = run(PID_CONFIG, "--quick", "--scheduler", "localhost:8786")
    assert res.exit_code == 2
    assert (
        res.output.strip() == "fopidlab: error: --scheduler: must be a scheduler address like tcp://HOST:PORT"
    )


@needs_distributed
def test_an_unreachable_scheduler_is_a_user_error(tmp_path, monkeypatch):
    monkeypatch.setattr(backends, "CONNECT_TIMEOUT_S", 1)
    res = CliRunner().invoke(
        app, ["run", str(PID_CONFIG), "--quick", "--out", str(tmp_path), "--scheduler", "tcp://127.0.0.1:9"]
    )
    assert res.exit_code == 2
    assert res.output.startswith("fopidlab: error: --scheduler: cannot connect to tcp://127.0.0.1:9 (")
