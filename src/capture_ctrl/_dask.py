"""Dask plugins of the campaign runner (imports distributed; loaded only for Dask)."""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

from distributed.diagnostics.plugin import NannyPlugin, WorkerPlugin

__all__ = ["RemoveShippedLibrary", "ShipLibrary", "remove_stale_copies", "shipped_folder", "worker_copy"]


def shipped_folder(files: dict[str, bytes]) -> str:
    """The name of the library ``files`` in ``$TMPDIR``; each worker writes its own copy
    (:func:`worker_copy`).

    Parameters
    ----------
    files : dict of str to bytes
        Path in the cache root -> content.
    """
    return "capture_ctrl-" + hashlib.sha256(b"".join(files[k] for k in sorted(files))).hexdigest()[:16]


class ShipLibrary(WorkerPlugin):
    """Dask worker plugin: installs the client's compiled library on every worker.

    A worker (also one that joins later) writes the files into a cache folder of its own
    and uses it, so it needs the installed package but neither SymPy's derivation nor a
    C compiler. The loader checks the copy as it checks any cache.

    Parameters
    ----------
    files : dict of str to bytes
        Path in the cache root -> content, from :func:`library_files`.
    """

    name = "capture-ctrl-library"

    def __init__(self, files: dict[str, bytes]):
        self.files = files

    def setup(self, worker=None) -> None:
        """Write the files into this worker's own cache root
        ``$TMPDIR/capture_ctrl-<sha>-<pid>/`` and point ``CAPTURE_CTRL_CACHE`` there.

        Workers on one host never share the folder: one that retires removes its own copy,
        not the library under the others. Copies left by workers that died are removed.

        Parameters
        ----------
        worker : distributed.Worker, optional
            The worker being set up (unused).
        """
        from capture_ctrl_core.fsutil import atomic_write

        folder = shipped_folder(self.files)
        remove_stale_copies(folder)
        d = worker_copy(folder, os.getpid())
        d.mkdir(parents=True, exist_ok=True)
        for name, data in self.files.items():
            if not (d / name).is_file() or (d / name).read_bytes() != data:
                atomic_write(d / name, data, make_parents=True)
        os.environ["CAPTURE_CTRL_CACHE"] = str(d)
        self._dir = d

    def teardown(self, worker=None) -> None:
        """Remove this worker's copy of the library when the worker closes.

        Parameters
        ----------
        worker : distributed.Worker, optional
            The worker closing (unused).
        """
        d = getattr(self, "_dir", None)
        if d is not None:
            shutil.rmtree(d, ignore_errors=True)


def worker_copy(folder: str, pid: int) -> Path:
    """The folder in ``$TMPDIR`` of the copy of ``folder`` (:func:`shipped_folder`) that the
    worker process ``pid`` uses."""
    return Path(tempfile.gettempdir()) / f"{folder}-{pid}"


def remove_stale_copies(folder: str) -> None:
    """Remove the copies of ``folder`` whose worker process is gone."""
    from capture_ctrl_core.fsutil import pid_alive

    for d in Path(tempfile.gettempdir()).glob(f"{folder}-*"):
        pid = d.name.rsplit("-", 1)[1]
        if pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(d, ignore_errors=True)


class RemoveShippedLibrary(NannyPlugin):
    """Dask nanny plugin: removes what :class:`ShipLibrary` wrote when the nanny closes.

    A nanny tears its plugins down before it stops its worker, and kills a worker that is
    slow to close (8 s) before the worker's own teardown has run, so the nanny removes its
    worker's copy too (:func:`worker_copy`).

    Parameters
    ----------
    folder : str
        The folder's name in ``$TMPDIR`` (:func:`shipped_folder`).
    """

    name = "capture-ctrl-library-cleanup"

    def __init__(self, folder: str):
        self.folder = folder

    def teardown(self, nanny=None) -> None:
        """Remove its worker's copy, and the copies of workers that died.

        Parameters
        ----------
        nanny : distributed.Nanny, optional
            The nanny closing.
        """
        pid = getattr(nanny, "pid", None)
        if pid:
            shutil.rmtree(worker_copy(self.folder, pid), ignore_errors=True)
        remove_stale_copies(self.folder)
