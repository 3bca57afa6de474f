"""One runner for campaigns of independent runs, used by ``compare``, ``sweep`` and the
ablation benchmark.

A campaign is a list of tasks and a picklable function of one task. Backends:
``"serial"`` (this process, in order), ``"processes"`` (a local process pool) and
``"dask"`` (a Dask ``LocalCluster``, or an existing scheduler given by its address).
Every finished task is handed to ``on_done`` as soon as it returns, so a caller can
write it to disk before the next one finishes; a task that raises is reported to
``on_done`` with its error and the others go on. A run that the *cluster* loses (its
scheduler or every worker gone, a cancelled or killed task) is never a result: the
campaign raises :class:`CampaignIncomplete` after the others, so a rerun computes it.
"""

from __future__ import annotations

import logging
import os
import re
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, TypeVar

from .config import Config
from .errors import CampaignIncomplete, CaptureCtrlError, CodegenError, ConfigError
from .results import SimResult

__all__ = [
    "BACKENDS",
    "Job",
    "Outcome",
    "Progress",
    "Scheduler",
    "check_scheduler",
    "library_files",
    "probe_scheduler",
    "run_campaign",
    "run_job",
]

T = TypeVar("T")
BACKENDS = ("serial", "processes", "dask")
_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://([^\s/:]+)(:\d{1,5})?/?$")


@dataclass(frozen=True)
class Job:
    """One run of a campaign: an id and its configuration."""

    id: str
    config: Config


@dataclass
class Outcome:
    """What a run gave: its result (complete or partial), or why it could not start."""

    job: Job
    result: SimResult | None
    error: str | None
    wall_s: float
    pid: int


def run_job(job: Job) -> Outcome:
    """Run one job in this process; never raises for a user error (it is in ``error``).

    Parameters
    ----------
    job : Job

    Returns
    -------
    Outcome
    """
    from .model import load_model
    from .simulate import simulate

    t0 = time.perf_counter()
    try:
        model = load_model(job.config.robot)  # opened once per process, parameters are inputs
        result, error = simulate(job.config, model, check=False), None
    except CodegenError:  # the worker's library or compiler, not the run: raised, so never stored
        raise
    except CaptureCtrlError as exc:
        result, error = None, f"{type(exc).__name__}: {exc}"
    return Outcome(job=job, result=result, error=error, wall_s=time.perf_counter() - t0, pid=os.getpid())


@dataclass(frozen=True)
class Scheduler:
    """An existing Dask scheduler and how to reach it safely.

    A Dask worker runs the code (and the shared library) its clients send, so whoever can
    reach the scheduler can run code on the workers. A plain ``tcp://`` scheduler is
    therefore used only at an address of this machine (one a socket can be bound to)
    unless ``insecure`` says so; on a network, use
    ``tls://`` with a certificate authority and a client certificate and key
    (``distributed.security.Security``; scheduler and workers started with the same
    ``--tls-*`` options), or Dask's own ``distributed.comm.tls`` configuration.

    Attributes
    ----------
    address : str
        ``tcp://host:port`` or ``tls://host:port``.
    security : distributed.security.Security, optional
        For ``tls://``: the certificates (default: Dask's configuration).
    insecure : bool
        Allow a plain ``tcp://`` scheduler on another host.
    """

    address: str
    security: Any = None
    insecure: bool = False

    @classmethod
    def of(cls, spec: str | Scheduler) -> Scheduler:
        """``spec`` as a :class:`Scheduler` (an address alone: no TLS files, not insecure).

        Parameters
        ----------
        spec : str or Scheduler
        """
        return spec if isinstance(spec, Scheduler) else cls(spec)

    @classmethod
    def from_files(cls, address: str, ca_file: str | None = None, cert: str | None = None, key: str | None = None,
                   insecure: bool = False) -> Scheduler:  # fmt: skip
        """The scheduler at ``address``, reached with the TLS files given (``--tls-ca-file``,
        ``--tls-cert``, ``--tls-key``: all three, or none).

        Parameters
        ----------
        address : str
            ``tls://host:port`` (or ``tcp://``).
        ca_file, cert, key : str, optional
            PEM files: the certificate authority, this client's certificate and its key.
        insecure : bool
            Allow a plain ``tcp://`` scheduler on another host.

        Raises
        ------
        ConfigError
            Some TLS files but not all, or one that is not a readable file.
        """
        files = {"--tls-ca-file": ca_file, "--tls-cert": cert, "--tls-key": key}
        given = [k for k, v in files.items() if v]
        if not given:
            return cls(address, None, insecure)
        if len(given) != 3:
            missing = ", ".join(k for k in files if k not in given)
            raise ConfigError(f"{', '.join(given)} without {missing}: TLS needs the certificate authority, the client "
                              "certificate and its key")  # fmt: skip
        for flag, path in files.items():
            if not os.path.isfile(str(path)) or not os.access(str(path), os.R_OK):
                raise ConfigError(f"{flag} {path}: not a readable file")
        from distributed.security import Security

        return cls(address, Security(tls_ca_file=ca_file, tls_client_cert=cert, tls_client_key=key,
                                     require_encryption=True), insecure)  # fmt: skip


def _on_this_machine(host: str) -> bool:
    """Whether ``host`` is an address of this machine (a socket can be bound to it)."""
    import socket

    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except OSError:
        return False
    for family, kind, proto, _, addr in infos:
        try:
            with socket.socket(family, kind, proto) as sock:
                sock.bind((addr[0], 0))
        except OSError:
            return False
    return bool(infos)


def check_scheduler(scheduler: str | Scheduler) -> str:
    """Refuse a string that is not a Dask scheduler address (``tcp://host:port``), a plain
    ``tcp://`` scheduler on another host unless it is marked insecure, and ``tls://``
    without certificates.

    Parameters
    ----------
    scheduler : str or Scheduler
        What ``--scheduler`` (and the ``--tls-*``, ``--insecure`` options) gave.

    Raises
    ------
    ConfigError
    """
    sched = Scheduler.of(scheduler)
    address = sched.address
    m = _ADDRESS.match(address)
    if not m:
        raise ConfigError(f"--scheduler {address!r} is not a Dask scheduler address such as tcp://host:8786")
    local = m[1] != "tcp" or _on_this_machine(m[2])
    if m[1] == "tcp" and not local and not sched.insecure:
        raise ConfigError(f"--scheduler {address}: a plain tcp:// scheduler on another host lets anyone who reaches it "
                          "run code on its workers; use tls:// with --tls-ca-file, --tls-cert and --tls-key, or pass "
                          "--insecure on a network you trust (docs/reliability.md, 'Clusters')")  # fmt: skip
    if m[1] == "tls" and sched.security is None:
        from distributed.security import Security

        if getattr(Security(), "tls_ca_file", None) is None:
            raise ConfigError(f"--scheduler {address}: tls:// needs --tls-ca-file, --tls-cert and --tls-key (or Dask's "
                              "distributed.comm.tls configuration)")  # fmt: skip
    return address


def probe_scheduler(address: str | Scheduler) -> None:
    """Refuse a scheduler address that is malformed, unsafe (:func:`check_scheduler`), or
    does not answer as a Dask scheduler within 10 s.

    Parameters
    ----------
    address : str or Scheduler
        What ``--scheduler`` was given.

    Raises
    ------
    ConfigError
    """
    client, _ = _dask_client(address, None)
    _close_quietly(client, None)


def library_files(robots=None) -> dict[str, bytes]:
    """The files of the verified builds (manifest and library) of some robots, keyed by
    their path in a cache root (``<structure>/<file>``), to ship to remote workers.

    Parameters
    ----------
    robots : iterable of Robot or Params, optional
        The robots (default: the paper's); each structure is built first if needed.
    """
    from capture_ctrl_core.manifest import MANIFEST

    from .model import load_model

    files: dict[str, bytes] = {}
    for robot in robots or [None]:
        lib = load_model(robot).library
        slug = lib.directory.name
        files[f"{slug}/{MANIFEST}"] = (lib.directory / MANIFEST).read_bytes()
        files[f"{slug}/{lib.path.name}"] = lib.path.read_bytes()
    return files


def _dask_client(scheduler: str | Scheduler | None, workers: int | None):
    from dask.distributed import Client, LocalCluster

    if logging.getLogger().getEffectiveLevel() >= logging.WARNING:  # a lost scheduler is our one-line error
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
    if scheduler is not None:
        sched = Scheduler.of(scheduler)
        check_scheduler(sched)
        if sched.address.startswith("tcp://"):
            _handshake(sched.address)
        try:
            return Client(sched.address, timeout="10s", security=sched.security), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"--scheduler {sched.address}: cannot reach a Dask scheduler there within 10 s "
                              f"({type(exc).__name__}: {' '.join(str(exc).split())[:160]})") from None  # fmt: skip
    try:  # the dashboard on a free port where bokeh is there to draw it
        import bokeh  # noqa: F401

        dashboard: str | None = "127.0.0.1:0"
    except ImportError:
        dashboard = None
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                           dashboard_address=dashboard, silence_logs=logging.WARNING)  # fmt: skip
    return Client(cluster), cluster


#: The largest first message a Dask scheduler's handshake may claim [bytes] (a few kB in practice).
HANDSHAKE_LIMIT = 16 * 2**20


def _handshake(address: str, timeout: float = 10.0) -> None:
    """Read the first 8 bytes a Dask scheduler sends on connection (the length of its
    handshake, a little-endian uint64) with a timeout, and refuse a server that sends none,
    or claims more than :data:`HANDSHAKE_LIMIT`: Dask's own client would trust that length
    and try to allocate it."""
    import socket
    import struct

    host, _, port = address.removeprefix("tcp://").rstrip("/").rpartition(":")
    try:
        sock = socket.create_connection((host or "localhost", int(port or 8786)), timeout=timeout)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--scheduler {address}: cannot reach a Dask scheduler there within {timeout:g} s "
                          f"({type(exc).__name__})") from None  # fmt: skip
    head = b""
    with sock:
        try:
            while len(head) < 8:
                part = sock.recv(8 - len(head))
                if not part:
                    break
                head += part
        except OSError:  # a server that waits for the client to speak first: TLS, HTTP
            raise ConfigError(f"--scheduler {address}: the server there accepted the connection but sent no Dask "
                              f"handshake within {timeout:g} s (a tls:// scheduler? give tls:// and the --tls-* "
                              "files)") from None  # fmt: skip
    n = struct.unpack("<Q", head)[0] if len(head) == 8 else None
    if n is None or not 0 < n <= HANDSHAKE_LIMIT:
        said = "closed the connection" if n is None else f"sent a first message of {n} bytes"
        raise ConfigError(f"--scheduler {address}: the server there does not answer as a Dask scheduler (it {said}; "
                          f"a scheduler's handshake is at most {HANDSHAKE_LIMIT // 2**20} MiB)")  # fmt: skip


class Progress:
    """A campaign's progress: runs done of the total, failures, the time so far and an
    estimate of the rest; a tqdm bar on a terminal, else a line on ``stream`` at most every
    :attr:`every` seconds (and at the start and the end), which a log keeps.

    Parameters
    ----------
    total : int
        Runs to do.
    bar : bool
        A tqdm bar (a terminal) instead of lines.
    stream : file, optional
        Where lines go (default: standard error).
    what : str
        The first word of each line.
    """

    every = 10.0

    def __init__(self, total: int, bar: bool, stream=None, what: str = "campaign"):
        import sys

        self.total, self.what, self.stream = total, what, stream or sys.stderr
        self.done = self.failed = 0
        self.t0 = self.last = time.monotonic()
        self.bar = None
        if bar:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="run", desc=what)

    def say(self, text: str) -> None:
        """A line of its own (above the bar on a terminal).

        Parameters
        ----------
        text : str
        """
        if self.bar is not None:
            self.bar.write(f"{self.what}: {text}", file=self.stream)
        else:
            print(f"{self.what}: {text}", file=self.stream, flush=True)

    def update(self, failed: bool) -> None:
        """One run finished.

        Parameters
        ----------
        failed : bool
            Whether it raised.
        """
        self.done += 1
        self.failed += bool(failed)
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(failed=self.failed)
            return
        now = time.monotonic()
        if now - self.last >= self.every or self.done == self.total:
            self.last = now
            self.say(self.line(now))

    def line(self, now: float) -> str:
        """``12/24 runs (1 failed) in 33 s, about 33 s left``.

        Parameters
        ----------
        now : float
            ``time.monotonic()``.
        """
        spent = now - self.t0
        left = spent / self.done * (self.total - self.done) if self.done else float("nan")
        rest = f", about {left:.0f} s left" if self.done < self.total else ""
        return f"{self.done}/{self.total} runs ({self.failed} failed) in {spent:.0f} s{rest}"

    def close(self) -> None:
        """Close the bar."""
        if self.bar is not None:
            self.bar.close()


def run_campaign(tasks: Sequence[T], fn: Callable[[T], Any], backend: str = "serial", workers: int | None = None,
                 scheduler: str | Scheduler | None = None, progress: bool | str = False,
                 on_done: Callable[[T, Any, str | None], None] | None = None,
                 ship: dict[str, bytes] | None = None,
                 failed: Callable[[Any], bool] | None = None) -> list[tuple[T, Any, str | None]]:  # fmt: skip
    """Apply ``fn`` to every task on a backend; return ``(task, value, error)`` in task order.

    Parameters
    ----------
    tasks : sequence
        Picklable tasks (for the ``processes`` and ``dask`` backends).
    fn : callable
        A module-level function of one task.
    backend : str
        ``"serial"``, ``"processes"`` or ``"dask"``.
    workers : int, optional
        Worker processes (default: one per core); not used by ``"serial"`` or with a
        scheduler.
    scheduler : str or Scheduler, optional
        An existing Dask scheduler (``"dask"`` only; :class:`Scheduler` for TLS).
    progress : bool or str
        ``True`` or ``"bar"``: a progress bar; ``"lines"``: a line now and then on standard
        error (:class:`Progress`), with the Dask dashboard's address.
    on_done : callable, optional
        ``on_done(task, value, error)`` as each task finishes; ``error`` is a string
        when ``fn`` raised (``value`` is then None).
    ship : dict, optional
        ``dask`` only: files of a compiled library (:func:`library_files`) installed on
        every worker (:class:`capture_ctrl._dask.ShipLibrary`), so that workers need no compiler.
    failed : callable, optional
        ``failed(value)``: whether a run that returned counts as failed in the progress
        (one that raised always does).

    Raises
    ------
    ConfigError
        An unknown backend, a bad worker count, an unreachable scheduler.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"unknown campaign backend {backend!r}, known: {', '.join(BACKENDS)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError(f"--workers must be an integer >= 1, got {workers!r}")
    done: dict[int, tuple[T, Any, str | None]] = {}
    bar = Progress(len(tasks), bar=progress in (True, "bar")) if progress and tasks else None
    if bar is not None:
        bar.say(f"{len(tasks)} runs on the {backend} backend" + (f" at {Scheduler.of(scheduler).address}"
                                                                   if scheduler else ""))  # fmt: skip

    def finish(i: int, value: Any, error: str | None) -> None:
        done[i] = (tasks[i], value, error)
        if on_done is not None:
            on_done(tasks[i], value, error)
        if bar is not None:
            bar.update(error is not None or (failed is not None and bool(failed(value))))

    lost: list[tuple[int, str]] = []
    try:
        if backend == "serial":
            for i, task in enumerate(tasks):
                finish(i, fn(task), None)
        elif backend == "processes":
            with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
                futures = {pool.submit(fn, task): i for i, task in enumerate(tasks)}
                for fut in as_completed(futures):
                    _collect(fut, futures[fut], finish, lost)
        elif tasks:
            client, cluster = _dask_client(scheduler, workers)
            if bar is not None:
                link = getattr(client, "dashboard_link", None)
                bar.say(f"Dask dashboard {link}" if link else "no Dask dashboard (it needs bokeh >= 3.1)")
            try:
                if ship:
                    from ._dask import RemoveShippedLibrary, ShipLibrary, shipped_folder

                    client.register_plugin(ShipLibrary(ship))
                    client.register_plugin(RemoveShippedLibrary(shipped_folder(ship)))
                _run_dask(client, tasks, fn, finish, lost)
            finally:
                _close_quietly(client, cluster)
        if lost:
            reasons = sorted({why for _, why in lost})
            where = "the Dask cluster" if backend == "dask" else "the worker processes"
            raise CampaignIncomplete(
                f"{len(lost)} of {len(tasks)} runs were lost to {where} ({'; '.join(reasons)}); nothing "
                f"was stored for them ({len(done)} finished runs are kept): rerun the same command to compute "
                "the rest"
            )
    finally:
        if bar is not None:
            bar.close()
    return [done[i] for i in sorted(done)]


#: Seconds without a worker (or without an answer from the scheduler) before a campaign
#: gives up on its pending runs.
NO_WORKER_GRACE = 10.0

#: Exceptions of a Dask future that come from the cluster, not from the task.
_INFRASTRUCTURE = ("CancelledError", "FutureCancelledError", "KilledWorker", "CommClosedError", "TimeoutError",
                   "StreamClosedError", "FutureLostError")  # fmt: skip


def outside_the_run(exc: BaseException) -> bool:
    """Whether a task's exception came from outside the run (the cluster, the worker's files
    or library, memory): such a run is lost and computed again, never stored as a result."""
    return type(exc).__name__ in _INFRASTRUCTURE or isinstance(exc, (OSError, MemoryError, CodegenError))


def _run_dask(client, tasks: Sequence, fn: Callable, finish: Callable, lost: list) -> None:
    """Submit every task and collect them as they finish; a run the cluster lost (the
    scheduler gone, every worker gone for :data:`NO_WORKER_GRACE` s, a cancelled or killed
    task) goes to ``lost``, never to ``finish``."""
    from dask.distributed import wait

    futures = {client.submit(fn, task, pure=False): i for i, task in enumerate(tasks)}
    pending, trouble_since = set(futures), None
    while pending:
        try:
            done, pending = wait(pending, timeout=1.0, return_when="FIRST_COMPLETED")
        except Exception:  # the timeout, or a scheduler that is gone
            done = set()
        for fut in done:
            try:
                value = fut.result()
            except Exception as exc:
                if outside_the_run(exc) or fut.status == "cancelled":
                    lost.append((futures[fut], f"{type(exc).__name__}: {' '.join(str(exc).split())[:120]}"))
                else:  # the task raised: its result, recorded
                    finish(futures[fut], None, f"{type(exc).__name__}: {exc}")
            else:
                finish(futures[fut], value, None)
        if done:
            trouble_since = None
            continue
        problem = _cluster_problem(client)
        if problem is None:
            trouble_since = None
        elif trouble_since is None:
            trouble_since = time.monotonic()
        elif time.monotonic() - trouble_since >= NO_WORKER_GRACE:
            lost += [(futures[f], f"{problem} for {NO_WORKER_GRACE:g} s") for f in pending]
            try:
                client.cancel(list(pending))
            except Exception:
                pass
            return


def _cluster_problem(client) -> str | None:
    """Why the cluster cannot run anything now (no worker, no scheduler), or None."""
    try:
        n = len(client.nthreads())
    except Exception as exc:
        return f"the scheduler does not answer ({type(exc).__name__})"
    return None if n else "no worker is connected to the scheduler"


def _close_quietly(client, cluster) -> None:
    """Close the client (and a LocalCluster) without waiting long for a scheduler that is gone."""
    for closing in (lambda: client.close(timeout=5), lambda: cluster is not None and cluster.close(timeout=10)):
        try:
            closing()
        except Exception:
            pass


def _collect(fut, i: int, finish, lost: list) -> None:
    try:
        value = fut.result()
    except Exception as exc:  # a bug in one run: recorded, the others go on; a lost worker: not a result
        if outside_the_run(exc) or type(exc).__name__ == "BrokenProcessPool":
            lost.append((i, f"{type(exc).__name__}: {' '.join(str(exc).split())[:120]}"))
        else:
            finish(i, None, f"{type(exc).__name__}: {exc}")
    else:
        finish(i, value, None)
