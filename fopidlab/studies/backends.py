"""Where a study's independent work units run: on this machine, or on the workers of a dask cluster.

A study with parallel work (``study: tuning``: its lockstep groups) accepts a ``runner`` section::

    runner:
      backend: dask                     # local (default): --jobs joblib (loky) processes on this machine
      scheduler: tcp://10.0.0.5:8786    # dask: the address of a running dask.distributed scheduler

and ``fopidlab run CONFIG --backend dask --scheduler tcp://HOST:PORT`` overrides it. The dask backend is
joblib's own (``joblib.parallel_config(backend="dask")`` with a :class:`distributed.Client`): the study code
is the same ``Parallel`` loop for both, only the pool differs, and dask's scheduler balances the load and
retries a task whose worker died. With dask, ``--jobs`` is not used: every worker thread of the cluster
takes tasks.

What travels: each task is sent as one cloudpickled blob (the work unit and the function, by reference to
the installed package), so the workers need the same fopidlab installed -- checked on connection -- and
nothing else (no shared file system). The results come back to the driver, which writes them (the tuning
study's ``parts/``): resume works the same on both backends.
"""

from __future__ import annotations

import pickle
import re
import socket
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

from fopidlab.configuration.document import Config
from fopidlab.configuration.fields import section_mapping
from fopidlab.configuration.keydocs import KeyDoc, document_section, schema_keys
from fopidlab.configuration.registry import STUDY_SECTIONS
from fopidlab.errors import ConfigError
from fopidlab.version import __version__

__all__ = ["BACKENDS", "RUNNER_KEYS", "RunnerSpec", "parse_runner", "with_runner", "map_unordered"]

BACKENDS = ("local", "dask")
RUNNER_KEYS = ("backend", "scheduler")
#: seconds to reach the scheduler, and to wait for a first worker, before giving up
CONNECT_TIMEOUT_S = 30
_ADDRESS_RE = re.compile(r"^tcp://(?P<host>\[[0-9a-fA-F:.]+\]|[A-Za-z0-9._-]+):(?P<port>[0-9]{1,5})$")
#: seconds a peer that accepted the connection has to greet: a dask scheduler sends its handshake at once
#: (distributed.comm.core's listener writes first); a silent peer or an HTTP server is not one
GREETING_WAIT_S = 5.0

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class RunnerSpec:
    """The parsed ``runner`` section. ``origin`` names the fields in error messages (config or CLI)."""

    backend: str = "local"
    scheduler: str | None = None
    origin: tuple[str, str] = field(default=("runner.backend", "runner.scheduler"), compare=False)

    def describe(self) -> dict[str, Any]:
        return {"backend": self.backend, "scheduler": self.scheduler}


def _checked(spec: RunnerSpec) -> RunnerSpec:
    backend_field, scheduler_field = spec.origin
    if spec.backend not in BACKENDS:
        raise ConfigError(f"{backend_field}: must be one of {', '.join(BACKENDS)}, got {spec.backend!r}")
    if spec.backend == "dask" and spec.scheduler is None:
        raise ConfigError(f"{scheduler_field}: required with backend dask (tcp://HOST:PORT)")
    if spec.backend == "local" and spec.scheduler is not None:
        raise ConfigError(f"{scheduler_field}: applies to backend dask only (the backend is local)")
    if spec.scheduler is not None:
        m = _ADDRESS_RE.match(spec.scheduler)
        if spec.scheduler.split("://")[0] in ("tls", "ucx", "inproc", "ws", "wss"):
            raise ConfigError(
                f"{scheduler_field}: only tcp://HOST:PORT is supported "
                f"(the {spec.scheduler.split('://')[0]}:// "
                "protocol needs security or transport settings fopidlab does not take), got "
                f"{spec.scheduler!r}"
            )
        if m is None or not 0 < int(m.group("port")) < 65536:
            raise ConfigError(f"{scheduler_field}: must be a scheduler address like tcp://HOST:PORT")
    return spec


def parse_runner(value: Any, path: str = "runner") -> RunnerSpec:
    """Parse and check the ``runner`` section (absent or empty: the local backend)."""
    d = section_mapping(value, path, RUNNER_KEYS)
    for key in RUNNER_KEYS:
        if key in d and not isinstance(d[key], str):
            raise ConfigError(f"{path}.{key}: must be a string, got {d[key]!r}")
    return _checked(
        RunnerSpec(d.get("backend", "local"), d.get("scheduler"), (f"{path}.backend", f"{path}.scheduler"))
    )


def with_runner(config: Config, backend: str | None, scheduler: str | None) -> Config:
    """``config`` with its runner section overridden by the ``--backend`` / ``--scheduler`` options.

    ``--scheduler`` alone keeps the config's backend, or means dask when the config names none.
    """
    if backend is None and scheduler is None:
        return config
    if "runner" not in STUDY_SECTIONS.get(config.study, {}):
        with_parallel = sorted(s for s, sections in STUDY_SECTIONS.items() if "runner" in sections)
        raise ConfigError(
            f"--backend/--scheduler: study {config.study!r} has no parallel work "
            f"(only {', '.join(with_parallel)})"
        )
    base: RunnerSpec = config.sections.get("runner") or RunnerSpec()
    if backend is None:
        backend = "dask" if "runner" not in config.sections else base.backend
    spec = RunnerSpec(
        backend=backend,
        scheduler=scheduler if scheduler is not None else (base.scheduler if backend == "dask" else None),
        origin=("--backend", "--scheduler"),
    )
    return replace(config, sections={**config.sections, "runner": _checked(spec)})


# --------------------------------------------------------------------------------------------------------
# execution
# --------------------------------------------------------------------------------------------------------


def _call_pickled(blob: bytes) -> Any:
    """Run ``func(item)`` from one pickled ``(func, item)`` (what a dask task carries, see map_unordered)."""
    func, item = pickle.loads(blob)
    return func(item)


def _worker_version() -> str:
    return __version__


def _probe(address: str, where: str) -> None:
    """Reach ``address`` with a plain socket first, within :data:`CONNECT_TIMEOUT_S`: a refused or unreachable
    port is one line at once (dask's client retried it for 30 s); a scheduler greets with its handshake, so
    a peer that stays silent (it hung dask's client for minutes, an HTTP server's reply was read as frame
    sizes: "out of memory") or greets with text (an SSH or mail server) is refused before any dask client
    exists (a half-built one waits 60 s in its ``__del__``)."""
    m = _ADDRESS_RE.match(address)
    assert m is not None  # _checked
    host, port = m.group("host").strip("[]"), int(m.group("port"))
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S) as sock:
            wait = min(GREETING_WAIT_S, float(CONNECT_TIMEOUT_S))
            sock.settimeout(wait)
            try:
                banner = sock.recv(64)
            except TimeoutError:
                raise ConfigError(
                    f"{where}: {address} accepted the connection but sent no dask handshake "
                    f"within {wait:g} s "
                    "(not a dask scheduler)"
                ) from None
            except OSError as exc:
                raise ConfigError(f"{where}: cannot connect to {address} ({exc.strerror or exc})") from None
    except TimeoutError:
        raise ConfigError(
            f"{where}: cannot connect to {address} (no answer within {CONNECT_TIMEOUT_S} s)"
        ) from None
    except OSError as exc:
        raise ConfigError(f"{where}: cannot connect to {address} ({exc.strerror or exc})") from None
    # a dask scheduler greets too, with its handshake: frames led by a little-endian 8-byte length (small);
    # a text banner read that way is a length of petabytes (what dask then tried to allocate)
    if not banner:
        raise ConfigError(f"{where}: {address} closed the connection at once (not a dask scheduler)")
    if not (len(banner) >= 8 and int.from_bytes(banner[:8], "little") < 1 << 24):
        text = banner.decode("ascii", "replace").split("\n")[0].strip()[:40]
        raise ConfigError(f"{where}: {address} is not a dask scheduler (it greets with {text!r})")


def _connect(Client: Any, address: str, where: str) -> Any:
    """``Client(address)`` under a hard deadline of twice :data:`CONNECT_TIMEOUT_S`: a peer that accepts and
    never answers (or an HTTP server) hung dask's handshake for minutes; any failure of the handshake (a
    reply parsed as frame sizes raised MemoryError) is one line."""
    box: dict[str, Any] = {}
    done = threading.Event()

    def work() -> None:
        try:
            box["client"] = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except BaseException as exc:  # reported below, in the calling thread
            box["error"] = (
                type(exc).__name__,
                str(exc),
                isinstance(exc, (OSError, TimeoutError, ValueError)),
            )
            done.set()
            # leaving this block frees the half-built client in this daemon thread: its __del__ waits out
            # dask's close timeout (60 s) and prints "Exception ignored in Client.__del__" here, after the
            # command has reported and exited, not in it
            return
        done.set()

    threading.Thread(target=work, name="fopidlab-dask-connect", daemon=True).start()
    if not done.wait(2 * CONNECT_TIMEOUT_S):
        raise ConfigError(
            f"{where}: {address} accepted the connection but did not answer as a dask scheduler within "
            f"{2 * CONNECT_TIMEOUT_S} s"
        )
    if "error" in box:
        name, text, connecting = box["error"]
        if connecting:
            raise ConfigError(f"{where}: cannot connect to {address} ({name}: {text})")
        raise ConfigError(f"{where}: {address} did not answer as a dask scheduler ({name})")
    return box["client"]


@contextmanager
def _dask_client(spec: RunnerSpec) -> Iterator[Any]:
    """A client of the scheduler, its workers checked to run this fopidlab; user errors as ConfigError."""
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError(
            f"{spec.origin[0]}: dask needs the optional dependency distributed (pip install 'fopidlab[dask]')"
        ) from None
    where = spec.origin[1]
    assert spec.scheduler is not None  # _checked: dask has an address
    _probe(spec.scheduler, where)
    client = _connect(Client, spec.scheduler, where)
    with client:
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
            versions = client.run(_worker_version)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"{where}: no usable worker at {spec.scheduler} ({exc})") from None
        except Exception as exc:
            why = f"{type(exc).__name__}: {exc}"
            raise ConfigError(
                f"{where}: the workers of {spec.scheduler} cannot run fopidlab ({why}); install it on them"
            ) from None
        other = sorted({v for v in versions.values() if v != __version__})
        if other:
            raise ConfigError(
                f"{where}: the workers run fopidlab {', '.join(other)}, this driver {__version__}: "
                "results would not be comparable"
            )
        yield client


def map_unordered(
    func: Callable[[T], R], items: Iterable[T], jobs: int = 1, runner: RunnerSpec | None = None
) -> Iterator[R]:
    """``func(item)`` for every item, yielded as they finish (any order) on the ``runner``'s backend.

    Local: in this process for ``jobs == 1``, else ``jobs`` loky processes. Dask: every worker thread of
    the cluster; each task carries ``(func, item)`` cloudpickled to bytes. (joblib's dask backend scatters
    an argument that dask sizes above 1 kB -- an array, a mapping -- to ONE worker; if that worker died,
    the tasks that need it could not be rerun elsewhere. Bytes are never scattered, so the scheduler can
    always retry a task whose worker died.) ``func`` runs once per
    item: the scheduler reruns a task only when its worker died before it returned.
    """
    from joblib import Parallel, delayed, parallel_config

    items = list(items)
    spec = runner or RunnerSpec()
    if not items:
        return
    if spec.backend == "local":
        n_jobs = max(1, min(int(jobs), len(items)))
        if n_jobs == 1:
            yield from (func(item) for item in items)
            return
        tasks = (delayed(func)(item) for item in items)
        yield from Parallel(n_jobs=n_jobs, backend="loky", return_as="generator_unordered")(tasks)
        return
    with _dask_client(spec) as client:
        import cloudpickle  # a dependency of distributed: functions of __main__ travel by value

        blobs = (cloudpickle.dumps((func, item)) for item in items)
        with parallel_config(backend="dask", client=client, wait_for_workers_timeout=CONNECT_TIMEOUT_S):
            parallel = Parallel(n_jobs=-1, batch_size=1, return_as="generator_unordered")
            yield from parallel(delayed(_call_pickled)(blob) for blob in blobs)


#: the ``runner`` section's documentation (``fopidlab schema runner``)
RUNNER_DOCS: dict[str, KeyDoc] = {
    "backend": (
        " | ".join(BACKENDS),
        "local",
        "where the groups of runs execute: --jobs workers, or a dask cluster",
    ),
    "scheduler": (
        "string or null",
        None,
        "the dask scheduler's address, tcp://HOST:PORT (backend dask only)",
    ),
}

document_section(
    "runner",
    "where a study's runs execute (docs/cluster.md)",
    lambda s: schema_keys(s, RUNNER_KEYS, RUNNER_DOCS),
)
