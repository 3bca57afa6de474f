"""Dask worker plugin of the campaign runner (imports distributed; loaded only for Dask)."""

from __future__ import annotations

import os

from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["ShipLibrary"]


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
        import hashlib
        import tempfile
        from pathlib import Path

        from capture_ctrl_core.fsutil import atomic_write

        digest = hashlib.sha256(b"".join(self.files[k] for k in sorted(self.files))).hexdigest()[:16]
        d = Path(tempfile.gettempdir()) / f"capture_ctrl-{digest}"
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
        import shutil

        d = getattr(self, "_dir", None)
        if d is not None:
            shutil.rmtree(d, ignore_errors=True)
