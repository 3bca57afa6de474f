"""Atomic file writes and the clean-up of what an interrupted writer left behind.

Every file the project writes (C sources, libraries, manifests, results, configs) is
written to a temporary name beside its target and renamed onto it, so that a reader
never sees half a file. Temporary names carry the writer's process id,
``.<name>.<pid>.<random><suffix>.tmp``, so that a later run can tell the leftovers of a
killed writer (its pid no longer alive) from the files of a writer still at work.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

__all__ = ["atomic_path", "atomic_write", "clean_stale_temporaries", "pid_alive"]

_TMP = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[^.]+(?P<suffix>\..*)?\.tmp$")


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists (on this machine).

    Parameters
    ----------
    pid : int
        A process id.
    """
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


class atomic_path:
    """Context manager yielding a temporary path beside ``path``, renamed onto it on success.

    On any exception (including ``KeyboardInterrupt``) the temporary file is removed and
    the target is left as it was.

    Parameters
    ----------
    path : path
        The file to write. Its folder must exist unless ``make_parents`` is true.
    make_parents : bool
        Create missing parent folders.
    """

    def __init__(self, path: str | Path, make_parents: bool = False):
        self.path = Path(path)
        self.make_parents = make_parents

    def __enter__(self) -> Path:
        if self.make_parents:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            dir=self.path.parent, prefix=f".{self.path.name}.{os.getpid()}.", suffix=self.path.suffix + ".tmp"
        )
        os.close(fd)
        self.tmp = Path(tmp)
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            os.chmod(self.tmp, 0o644)
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)


def atomic_write(path: str | Path, data: str | bytes, make_parents: bool = False) -> None:
    """Write ``data`` (text or bytes) to ``path`` atomically (see :class:`atomic_path`).

    Parameters
    ----------
    path : path
        The file.
    data : str or bytes
        The content.
    make_parents : bool
        Create missing folders.
    """
    with atomic_path(path, make_parents) as tmp:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data)


def clean_stale_temporaries(folder: str | Path, target: str | None = None) -> list[Path]:
    """Remove temporaries in ``folder`` whose writer process is gone; return them.

    Parameters
    ----------
    folder : path
        Where to look (not recursive).
    target : str, optional
        Only temporaries of the file of this name (default: every temporary).
    """
    removed: list[Path] = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for p in entries:
        m = _TMP.match(p.name)
        if m is None or (target is not None and m["name"] != target) or pid_alive(int(m["pid"])):
            continue
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            removed.append(p)
        except OSError:
            pass
    return removed
