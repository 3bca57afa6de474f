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
    "check_scheduler",
    "library_files",
    "probe_scheduler",
    "run_campaign",
    "run_job",
]

T = TypeVar("T")
BACKENDS = ("serial", "processes", "dask")
_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://[^\s/:]+(:\d{1,5})?/?$")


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


def check_scheduler(address: str) -> str:
    """Refuse a string that is not a Dask scheduler address (``tcp://host:port``).

    Parameters
    ----------
    address : str
        What ``--scheduler`` was given.

    Raises
    ------
    ConfigError
    """
    if not _ADDRESS.match(address):
        raise ConfigError(f"--scheduler {address!r} is not a Dask scheduler address such as tcp://host:8786")
    return address


def probe_scheduler(address: str) -> None:
    """Refuse a scheduler address that is malformed or does not answer within 10 s.

    Parameters
    ----------
    address : str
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


def _dask_client(scheduler: str | None, workers: int | None):
    from dask.distributed import Client, LocalCluster

    if logging.getLogger().getEffectiveLevel() >= logging.WARNING:  # a lost scheduler is our one-line error
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
    if scheduler is not None:
        check_scheduler(scheduler)
        if scheduler.startswith("tcp://"):
            _handshake(scheduler)
        try:
            return Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: cannot reach a Dask scheduler there within 10 s "
                              f"({type(exc).__name__})") from None  # fmt: skip
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.WARNING)  # fmt: skip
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
        with socket.create_connection((host or "localhost", int(port or 8786)), timeout=timeout) as sock:
            head = b""
            while len(head) < 8:
                part = sock.recv(8 - len(head))
                if not part:
                    break
                head += part
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--scheduler {address}: cannot reach a Dask scheduler there within {timeout:g} s "
                          f"({type(exc).__name__})") from None  # fmt: skip
    n = struct.unpack("<Q", head)[0] if len(head) == 8 else None
    if n is None or not 0 < n <= HANDSHAKE_LIMIT:
        said = "closed the connection" if n is None else f"sent a first message of {n} bytes"
        raise ConfigError(f"--scheduler {address}: the server there does not answer as a Dask scheduler (it {said}; "
                          f"a scheduler's handshake is at most {HANDSHAKE_LIMIT // 2**20} MiB)")  # fmt: skip


def run_campaign(tasks: Sequence[T], fn: Callable[[T], Any], backend: str = "serial", workers: int | None = None,
                 scheduler: str | None = None, progress: bool = False,
                 on_done: Callable[[T, Any, str | None], None] | None = None,
                 ship: dict[str, bytes] | None = None) -> list[tuple[T, Any, str | None]]:  # fmt: skip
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
    scheduler : str, optional
        Address of an existing Dask scheduler (``"dask"`` only).
    progress : bool
        Show a progress bar.
    on_done : callable, optional
        ``on_done(task, value, error)`` as each task finishes; ``error`` is a string
        when ``fn`` raised (``value`` is then None).
    ship : dict, optional
        ``dask`` only: files of a compiled library (:func:`library_files`) installed on
        every worker (:class:`capture_ctrl._dask.ShipLibrary`), so that workers need no compiler.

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
    bar = None
    if progress and tasks:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="run", desc="campaign")

    def finish(i: int, value: Any, error: str | None) -> None:
        done[i] = (tasks[i], value, error)
        if on_done is not None:
            on_done(tasks[i], value, error)
        if bar is not None:
            bar.update(1)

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
