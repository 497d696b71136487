"""Where independent jobs run: this machine's processes (``local``) or Ray tasks (``ray``).

A study is many independent jobs: the races of a tournament, the candidates of a checkpoint
selection, the training runs of a sweep. A backend runs a module-level function over a list of
argument tuples and yields ``(index, result)`` as each job ends, so that the caller writes each
result to disk at once (a stopped study resumes where it left off):

* :class:`LocalBackend` -- :func:`mjrace.eval.parallel.run_jobs`, spawned processes on this
  machine (``workers == 1``: in this process, in order). An exception in a job is raised; a
  worker process that dies stops the run with an error (the pool cannot tell whose job it
  was), the results yielded so far being on disk already.
* :class:`RayBackend` -- one Ray task per job, declaring the job's :class:`Resources` so that a
  cluster packs them onto its nodes. A job whose worker process or node is lost (killed, out of
  memory, a node gone) is run again up to ``max_retries`` times; if it is still lost, it is
  yielded as a :class:`JobFailure` and the other jobs go on. An exception raised *by the job*
  (bad input, a bug) is not retried -- it would fail the same way -- and is raised here, as
  with the local backend.

Workers import mjrace from their own installed package; nothing else of the driver's files is
assumed on them. Files a job reads (policy zips) go through :meth:`ship`: the Ray backend puts
their bytes in Ray's object store once, and each worker writes them to a cache in its temp
folder (``mjrace-shipped/<sha256>/<name>``) at first use; the local backend hands over the path.
Ray is imported only by :class:`RayBackend`, so mjrace works without it installed.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from mjrace.errors import ConfigError, MjraceError

#: Backend names (``--backend``).
BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Resources:
    """What one job needs of a node; Ray schedules a job only where these are free.

    Attributes:
        cpus: CPU cores a job keeps busy (a race: 1; a training run: one per environment
            process). Fractions are allowed on Ray.
    """

    cpus: float = 1.0

    def __post_init__(self) -> None:
        if not self.cpus > 0:
            raise ConfigError(f"a job's cpus must be > 0, got {self.cpus}")


@dataclass(frozen=True)
class JobFailure:
    """A job that could not be run: its worker was lost on every attempt.

    Attributes:
        index: the job's index in the list given to :meth:`Backend.run`.
        error: what happened, one line.
        attempts: how many times it was started.
    """

    index: int
    error: str
    attempts: int


@dataclass(frozen=True)
class BackendConfig:
    """Which backend runs the jobs, and how.

    Attributes:
        kind: ``local`` (this machine's processes) or ``ray``.
        address: Ray only: the cluster to join (``127.0.0.1:6379``, ``auto``,
            ``ray://head:10001``); ``None`` starts a private local Ray for this command and
            stops it at the end.
        workers: local only: processes side by side (1: in this process); ``None`` lets the
            caller choose (as many as the cores allow for its jobs).
        max_retries: Ray only: times a job whose worker was lost is started again.
        num_cpus: Ray only, when it starts its own local Ray: the CPUs it offers (``None``: all
            of this machine's).
        connect_timeout_s: Ray only: seconds to wait for a ``host:port`` address to accept a
            connection before giving up with an error (Ray itself would retry for minutes).
    """

    kind: str = "local"
    address: str | None = None
    workers: int | None = None
    max_retries: int = 2
    num_cpus: int | None = None
    connect_timeout_s: float = 5.0

    def __post_init__(self) -> None:
        if self.kind not in BACKENDS:
            raise ConfigError(f"unknown backend {self.kind!r}; valid backends: {', '.join(BACKENDS)}")
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")
        if self.max_retries < 0:
            raise ConfigError(f"retries must be >= 0, got {self.max_retries}")
        if not self.connect_timeout_s > 0:
            raise ConfigError(f"connect_timeout_s must be > 0, got {self.connect_timeout_s}")
        if self.kind == "local" and self.address is not None:
            raise ConfigError("--address names a Ray cluster: use it with --backend ray")
        if self.kind == "ray" and self.workers is not None:
            raise ConfigError("--workers sets the local backend's processes; on Ray the cluster's "
                              "CPUs and each job's resources decide how many jobs run at once")


@dataclass(frozen=True)
class SharedFile:
    """A file every worker reads at the same path (this machine, or a shared file system)."""

    path: str

    def local_path(self) -> str:
        return self.path


@dataclass(frozen=True)
class ShippedFile:
    """A file shipped through Ray's object store (``ref`` holds its bytes)."""

    name: str
    sha256: str
    ref: Any

    def local_path(self) -> str:
        """The file on this worker: written to the worker's cache at first use."""
        dest = Path(tempfile.gettempdir()) / "mjrace-shipped" / self.sha256 / self.name
        if not dest.exists():
            import ray

            data = ray.get(self.ref)
            dest.parent.mkdir(parents=True, exist_ok=True)
            tmp = dest.with_name(f"{dest.name}.{os.getpid()}.tmp")
            tmp.write_bytes(data)
            os.replace(tmp, dest)
        return str(dest)


FileRef = SharedFile | ShippedFile


ResourceSpec = Resources | Sequence[Resources] | None


def _per_job(resources: ResourceSpec, n: int) -> list[Resources]:
    """One :class:`Resources` per job (one for all, or one each; ``None``: the defaults)."""
    if resources is None or isinstance(resources, Resources):
        return [resources or Resources()] * n
    out = list(resources)
    if len(out) != n:
        raise ValueError(f"{len(out)} resources given for {n} jobs")
    return out


class Backend(Protocol):
    """Runs jobs; see the module docstring."""

    name: str

    def run(self, fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]],
            resources: ResourceSpec = None) -> Iterator[tuple[int, Any]]:
        """Yield ``(index, fn(*jobs[index]))`` (or ``(index, JobFailure)``) as each job ends;
        ``resources``: what every job needs, or one :class:`Resources` per job."""
        ...

    def ship(self, path: str | os.PathLike) -> FileRef:
        """A handle to the file at ``path`` that a job opens with ``.local_path()``."""
        ...

    def close(self) -> None:
        ...


class LocalBackend:
    """Jobs in spawned processes of this machine (:func:`mjrace.eval.parallel.run_jobs`).

    ``workers=None``: as many processes as the cores allow for the jobs' resources.
    """

    name = "local"

    def __init__(self, workers: int | None = 1) -> None:
        if workers is not None and workers < 1:
            raise ConfigError(f"workers must be >= 1, got {workers}")
        self.workers = workers

    def workers_for(self, resources: Resources) -> int:
        if self.workers is not None:
            return self.workers
        return max(1, int((os.cpu_count() or 1) // max(1.0, resources.cpus)))

    def run(self, fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]],
            resources: ResourceSpec = None) -> Iterator[tuple[int, Any]]:
        from concurrent.futures.process import BrokenProcessPool

        from mjrace.eval.parallel import run_jobs

        per = _per_job(resources, len(jobs))
        most = max(per, key=lambda r: r.cpus, default=Resources())
        try:
            yield from run_jobs(fn, jobs, self.workers_for(most))
        except BrokenProcessPool:
            # the pool cannot tell whose job killed it, nor go on without the process
            raise MjraceError("a worker process died (killed, or out of memory); the jobs that had "
                              "finished are saved: run the command again to continue") from None

    def ship(self, path: str | os.PathLike) -> FileRef:
        return SharedFile(str(path))

    def close(self) -> None:
        pass

    def __enter__(self) -> LocalBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _import_ray():
    try:
        import ray
    except ImportError:
        raise MjraceError("the ray backend needs Ray: pip install 'mjrace[ray]' "
                          "(or pip install 'ray>=2.60')") from None
    return ray


def _check_reachable(address: str, timeout_s: float) -> None:
    """A clear error, at once, when a ``host:port`` address accepts no connection."""
    import socket

    host, sep, port = address.rpartition(":")
    if not sep or "://" in address or not port.isdigit():
        return  # "auto", "ray://...": Ray resolves them
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise MjraceError(f"cannot reach the Ray cluster at {address!r} ({exc}); start it with "
                          f"`ray start --head --port {port}` or check the address") from None


class RayBackend:
    """Jobs as Ray tasks, on the cluster at ``address`` or on a Ray started here.

    A Ray already initialised in this process (``ray.init`` by the caller) is used as it is and
    left running; a Ray this backend starts or joins is shut down (this driver disconnected) by
    :meth:`close`.
    """

    name = "ray"

    def __init__(self, address: str | None = None, max_retries: int = 2, num_cpus: int | None = None,
                 connect_timeout_s: float = 5.0) -> None:
        if max_retries < 0:
            raise ConfigError(f"retries must be >= 0, got {max_retries}")
        self.address = address
        self.max_retries = max_retries
        self.num_cpus = num_cpus
        self.connect_timeout_s = connect_timeout_s
        self._ray: Any = None
        self._owned = False
        self._refs: dict[str, ShippedFile] = {}

    def start(self) -> Any:
        """Connect (once); returns the ``ray`` module."""
        if self._ray is not None:
            return self._ray
        ray = _import_ray()
        if not ray.is_initialized():
            import logging

            kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING}
            if self.address is None:
                # "local": always a Ray of our own, never a cluster found by chance on this machine
                kwargs.update(address="local", num_cpus=self.num_cpus)
            else:
                _check_reachable(self.address, self.connect_timeout_s)
                kwargs["address"] = self.address
            try:
                ray.init(**kwargs)
            except (ConnectionError, ValueError) as exc:
                raise MjraceError(f"cannot reach the Ray cluster at {self.address!r}: {exc}") from None
            self._owned = True
        self._ray = ray
        return ray

    def _check_fits(self, ray: Any, per: list[Resources]) -> None:
        """Warn when no node of the cluster has the CPUs a job asks for (Ray would wait for an
        autoscaler to add one)."""
        need = max(r.cpus for r in per)
        most = max((n.get("Resources", {}).get("CPU", 0.0) for n in ray.nodes() if n.get("Alive")), default=0.0)
        if need > most:
            print(f"mjrace: warning: a job asks for {need:g} CPUs but the largest node of the Ray "
                  f"cluster has {most:g}; it waits until a node that fits joins", file=sys.stderr)

    def run(self, fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]],
            resources: ResourceSpec = None) -> Iterator[tuple[int, Any]]:
        if not jobs:
            return
        per = _per_job(resources, len(jobs))
        ray = self.start()
        self._check_fits(ray, per)
        # max_retries covers system failures only (a dead worker or node); retry_exceptions off:
        # an exception raised by the job itself would fail again the same way.
        remote = ray.remote(max_retries=self.max_retries, retry_exceptions=False)(fn)
        index = {remote.options(num_cpus=r.cpus).remote(*args): i for (i, args), r in zip(enumerate(jobs), per)}
        pending = list(index)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    i = index[ref]
                    try:
                        value = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:
                        cause = getattr(exc, "cause", None)
                        if isinstance(cause, MjraceError):
                            raise cause from None  # a clean one-line error, as in one process
                        raise
                    except ray.exceptions.RayError as exc:
                        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                        yield i, JobFailure(i, f"{type(exc).__name__}: {first}", self.max_retries + 1)
                    else:
                        yield i, value
        finally:
            for ref in pending:  # stopped early (an error, a KeyboardInterrupt): cancel the rest
                ray.cancel(ref, force=True)

    def ship(self, path: str | os.PathLike) -> FileRef:
        """The file's bytes in the object store (once per content), for workers without the path."""
        ray = self.start()
        p = Path(path)
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise MjraceError(f"cannot read {str(p)!r} to send it to the Ray workers: {exc}") from None
        digest = hashlib.sha256(data).hexdigest()
        key = f"{digest}/{p.name}"
        if key not in self._refs:
            self._refs[key] = ShippedFile(name=p.name, sha256=digest, ref=ray.put(data))
        return self._refs[key]

    def close(self) -> None:
        self._refs.clear()
        if self._ray is not None and self._owned:
            self._ray.shutdown()
        self._ray = None
        self._owned = False

    def __enter__(self) -> RayBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_backend(cfg: BackendConfig | None = None, default_workers: int | None = 1) -> LocalBackend | RayBackend:
    """The backend ``cfg`` describes (``None``: the local one with ``default_workers``)."""
    cfg = cfg or BackendConfig()
    if cfg.kind == "ray":
        _import_ray()  # fail before any work starts when Ray is not installed
        if cfg.address is not None:  # fail before any work starts, not at the first job
            _check_reachable(cfg.address, cfg.connect_timeout_s)
        return RayBackend(cfg.address, cfg.max_retries, cfg.num_cpus, cfg.connect_timeout_s)
    return LocalBackend(cfg.workers if cfg.workers is not None else default_workers)


# ----------------------------------------------------------------------------------- command line


def add_backend_args(p: Any, workers_help: str = "processes side by side (local backend; default 1)") -> None:
    """``--backend``, ``--address``, ``--retries`` and ``--workers`` on an argparse parser."""
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="where the jobs run: this machine's processes (local, default) or Ray tasks (ray)")
    p.add_argument("--address", default=None,
                   help="Ray cluster to join (e.g. 127.0.0.1:6379 after `ray start --head`); "
                   "default with --backend ray: start a local Ray for this command")
    p.add_argument("--retries", type=int, default=2,
                   help="Ray: times a job whose worker was lost is started again (default 2)")
    p.add_argument("--workers", type=int, default=None, help=workers_help)


def backend_config(args: Any) -> BackendConfig:
    """The :class:`BackendConfig` of parsed :func:`add_backend_args` arguments."""
    return BackendConfig(kind=args.backend, address=args.address, workers=args.workers,
                         max_retries=args.retries)


def report_failures(what: str, failed: list[dict], again: str) -> None:
    """One stderr line per job that failed on every attempt, and how to retry them."""
    if not failed:
        return
    print(f"mjrace: {len(failed)} {what} failed on every attempt and {'was' if len(failed) == 1 else 'were'} "
          f"not recorded; {again}:", file=sys.stderr)
    for f in failed:
        print(f"  {f['id']}: {f['error']} ({f['attempts']} attempts)", file=sys.stderr)
