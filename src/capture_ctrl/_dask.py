"""Dask plugins of the campaign runner (imports distributed; loaded only for Dask)."""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

from distributed.diagnostics.plugin import NannyPlugin, WorkerPlugin

__all__ = ["RemoveShippedLibrary", "ShipLibrary", "shipped_folder"]


def shipped_folder(files: dict[str, bytes]) -> str:
    """The name of the folder in ``$TMPDIR`` that :class:`ShipLibrary` writes ``files`` to.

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
        """Write the files into the cache root ``$TMPDIR/capture_ctrl-<sha>/`` and point
        ``CAPTURE_CTRL_CACHE`` there.

        Parameters
        ----------
        worker : distributed.Worker, optional
            The worker being set up (unused).
        """
        from capture_ctrl_core.fsutil import atomic_write

        d = Path(tempfile.gettempdir()) / shipped_folder(self.files)
        d.mkdir(parents=True, exist_ok=True)
        for name, data in self.files.items():
            if not (d / name).is_file() or (d / name).read_bytes() != data:
                atomic_write(d / name, data, make_parents=True)
        os.environ["CAPTURE_CTRL_CACHE"] = str(d)
        self._dir = d

    def teardown(self, worker=None) -> None:
        """Remove the received library when the worker closes.

        Parameters
        ----------
        worker : distributed.Worker, optional
            The worker closing (unused).
        """
        d = getattr(self, "_dir", None)
        if d is not None:
            shutil.rmtree(d, ignore_errors=True)


class RemoveShippedLibrary(NannyPlugin):
    """Dask nanny plugin: removes what :class:`ShipLibrary` wrote when the nanny closes.

    A nanny tears its plugins down before it stops its worker, and kills a worker that is
    slow to close (8 s) before the worker's own teardown has run, so the nanny removes the
    folder too.

    Parameters
    ----------
    folder : str
        The folder's name in ``$TMPDIR`` (:func:`shipped_folder`).
    """

    name = "capture-ctrl-library-cleanup"

    def __init__(self, folder: str):
        self.folder = folder

    def teardown(self, nanny=None) -> None:
        """Remove the folder.

        Parameters
        ----------
        nanny : distributed.Nanny, optional
            The nanny closing (unused).
        """
        shutil.rmtree(Path(tempfile.gettempdir()) / self.folder, ignore_errors=True)
