"""The tuning study on a dask cluster (fopidlab.studies.backends): same results as a local run, no run lost
or duplicated when a worker dies mid-study, and the ``runner`` section / ``--backend`` options checked like
every config field. The cluster is a real one on loopback: 2 worker processes of 1 thread each."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from fopidlab.cli import app
from fopidlab.config import config_from_dict, load_config, parse_yaml
from fopidlab.errors import ConfigError
from fopidlab.studies.backends import RunnerSpec, parse_runner, with_runner
from fopidlab.studies.tuning import expand_groups, run_tuning

distributed = pytest.importorskip(
    "distributed", reason="distributed is not installed (pip install '.[dask]')"
)

ROOT = Path(__file__).resolve().parents[1]

# 6 groups of 2 repeats x 10 agents x 10 iterations over 10 s: long enough (about 0.1-0.5 s a group) for a
# worker to be killed while it computes one
SMALL = """
name: daskkill
study: tuning
plant: {type: dc_motor, delay: 0.01}
nonlinearity: {type: backlash, H: 0.05, k: 1}
controller: {type: pid, N_F: 1000, derivative_on: measurement}
simulation: {t_final: 10}
tuning:
  optimizers: [PSO, GWO, WOA]
  costs: [ISE, ITAE]
  bounds: {k75: {kp: [0, 75], ki: [0, 75], kd: [0, 75]}}
  tables: {statistics: {k75: table06}}
  quick: {repeats: 2, agents: 10, iterations: 10, t_final: 10}
"""


@pytest.fixture(scope="module")
def cluster():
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


def test_quick_pid_study_on_dask_equals_the_local_run(cluster, tmp_path):
    """configs/backlash_pid.yaml --quick through the CLI on the cluster == run_tuning --jobs 1 here."""
    cfg_path = ROOT / "configs" / "backlash_pid.yaml"
    run_tuning(load_config(cfg_path), tmp_path / "local", jobs=1, quick=True, figures=False)
    out = tmp_path / "dask"
    res = CliRunner().invoke(
        app,
        ["run", str(cfg_path), "--quick", "--out", str(out), "--backend", "dask", "--scheduler",
         cluster.scheduler_address],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "25 (0 reused from parts/, 25 computed)" in res.output
    _same_results(tmp_path / "local" / "quick", out / "quick")
    man = json.loads((out / "quick" / "manifest.json").read_text())
    assert man["runner"] == {"backend": "dask", "scheduler": cluster.scheduler_address}
    # the driver wrote the parts: a rerun on the local backend reuses all of them
    again = run_tuning(load_config(cfg_path), out, jobs=1, quick=True, figures=False)
    assert again["groups"] == "25 (25 reused from parts/, 0 computed)"
    _same_results(tmp_path / "local" / "quick", out / "quick")


def test_a_worker_killed_mid_study_loses_and_duplicates_no_run(cluster, tmp_path):
    """SIGKILL the worker computing a group as soon as the first group is back: the scheduler reruns its
    tasks on the other worker (their transition story shows a second 'processing' and one 'memory'), and
    the results equal the local run's, every run exactly once."""
    cfg = config_from_dict(parse_yaml(SMALL), tmp_path / "daskkill.yaml")
    run_tuning(cfg, tmp_path / "local", jobs=1, quick=True, figures=False)
    with distributed.Client(cluster.scheduler_address, set_as_default=False) as client:
        client.wait_for_workers(2, timeout=60)
        pids = client.run(os.getpid)
        killed: dict[str, object] = {}

        def kill_a_busy_worker(done: int, total: int, label: str) -> None:
            if done != 1 or killed:
                return
            busy = {w: keys for w, keys in client.processing().items() if keys}
            assert busy, "no group in flight when the first one came back"
            victim, keys = next(iter(busy.items()))
            os.kill(pids[victim], signal.SIGKILL)
            killed.update(worker=victim, keys=list(keys))

        remote = with_runner(cfg, "dask", cluster.scheduler_address)
        summary = run_tuning(
            remote, tmp_path / "dask", quick=True, figures=False, progress=kill_a_busy_worker
        )

        def stories(dask_scheduler, keys):
            return {k: [(start, finish) for _, start, finish, *_ in dask_scheduler.story(k)] for k in keys}

        story = client.run_on_scheduler(stories, keys=killed["keys"])
    assert summary["groups"] == "6 (0 reused from parts/, 6 computed)"
    df = pd.read_csv(tmp_path / "dask" / "quick" / "results.csv")
    assert len(df) == 12 and df["run_id"].is_unique and (df["status"] == "ok").all()
    _same_results(tmp_path / "local" / "quick", tmp_path / "dask" / "quick")
    for key, transitions in story.items():
        assert sum(finish == "processing" for _, finish in transitions) >= 2, (key, transitions)
        assert sum(finish == "memory" for _, finish in transitions) == 1, (key, transitions)


def test_runner_section_is_checked_like_every_field(tmp_path):
    base = SMALL
    path = tmp_path / "r.yaml"
    cases = [
        ("runner: {backend: dask, workers: 3}", r"r\.yaml:14: runner\.workers: unknown key"),
        ("runner: {backend: spark}", r"r\.yaml:14: runner\.backend: must be one of local, dask, got 'spark'"),
        ("runner: {backend: dask}", r"r\.yaml:14: runner\.scheduler: required with backend dask"),
        ("runner: {scheduler: tcp://h:1}", r"runner\.scheduler: applies to backend dask only"),
        ("runner: {backend: dask, scheduler: h:1}", r"runner\.scheduler: must be a scheduler address"),
        ("runner: {backend: 3}", r"runner\.backend: must be a string, got 3"),
    ]  # fmt: skip
    for line, message in cases:
        path.write_text(base + line + "\n")
        with pytest.raises(ConfigError, match=message):
            load_config(path)
    path.write_text(base + "runner: {backend: dask, scheduler: 'tcp://10.0.0.5:8786'}\n")
    cfg = load_config(path)
    assert cfg.sections["runner"].describe() == {"backend": "dask", "scheduler": "tcp://10.0.0.5:8786"}
    assert parse_runner(None) == RunnerSpec()
    # the options override the section; --scheduler alone means dask; errors name the option
    assert with_runner(cfg, "local", None).sections["runner"].describe()["backend"] == "local"
    plain = config_from_dict(parse_yaml(SMALL))
    assert with_runner(plain, None, "tcp://h:2").sections["runner"].describe() == {
        "backend": "dask", "scheduler": "tcp://h:2"
    }  # fmt: skip
    with pytest.raises(ConfigError, match=r"^--scheduler: required with backend dask"):
        with_runner(plain, "dask", None)
    # the groups (and so the parts' hashes) do not depend on where they run
    hashes = [[g.spec_hash for g in expand_groups(c, True)] for c in (cfg, plain)]
    assert hashes[0] == hashes[1]


def test_backend_option_on_a_study_without_parallel_work_is_a_user_error(tmp_path):
    res = CliRunner().invoke(
        app, ["run", str(ROOT / "configs" / "backlash_open_loop.yaml"), "--backend", "dask", "--out",
              str(tmp_path)]
    )  # fmt: skip
    assert res.exit_code == 2
    assert "fopidlab: error: --backend/--scheduler: study 'simulate' has no parallel work" in res.output
