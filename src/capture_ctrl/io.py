"""File input and output: TOML read and write, atomic writes, output-path checks.

Parsing is TOML only (``tomli``, TOML 1.1: an inline table may span lines, as the link
tables of a spatial robot do; the standard library's ``tomllib`` of Python 3.11 reads
TOML 1.0 only): no eval, no pickle. Every write goes through
:class:`atomic_path` (a temporary file renamed into place), so a reader never sees a
half-written file and an interrupted writer leaves nothing but a temporary that the
next run removes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import tomli

from capture_ctrl_core.fsutil import atomic_path, atomic_write, clean_stale_temporaries

from .errors import ConfigError

__all__ = ["atomic_path", "atomic_write", "check_output_file", "read_toml", "toml_value", "write_toml_tables"]


def read_toml(path: str | Path) -> dict:
    """Parse a TOML file.

    Parameters
    ----------
    path : path
        The file.

    Raises
    ------
    ConfigError
        The file is missing, unreadable, not UTF-8 text or not valid TOML.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return tomli.load(f)
    except FileNotFoundError:
        from .examples import catalogue

        ex = catalogue().get(path.stem)
        hint = f" (the example {path.stem!r} ships with the package: give its name, --config {path.stem})" if ex else ""
        raise ConfigError(f"config file {path} does not exist{hint}") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path} is a folder") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {path} is not UTF-8 text (byte {exc.start}); save it as UTF-8 TOML") from None
    except tomli.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
    except (OSError, RecursionError) as exc:
        raise ConfigError(f"config file {path} cannot be read: {type(exc).__name__}") from None


_ESCAPES = {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\r": "\\r", "\t": "\\t", "\b": "\\b", "\f": "\\f"}


def _is_control(c: str) -> bool:  # what a TOML basic string must escape (U+0000-001F, U+007F)
    return ord(c) < 0x20 or ord(c) == 0x7F


def toml_value(v: Any) -> str:
    """One value as TOML text.

    Parameters
    ----------
    v : bool, int, float, str, list or dict
        The value (a dict with bare-word keys as an inline table).

    Raises
    ------
    ConfigError
        For a value TOML cannot hold here (non-finite float, other types).
    """
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + "".join(_ESCAPES.get(c) or (f"\\u{ord(c):04x}" if _is_control(c) else c) for c in v) + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        x = float(v)
        if not math.isfinite(x):
            raise ConfigError(f"cannot write non-finite value {x} to TOML")
        return repr(x)
    raise ConfigError(f"cannot write a {type(v).__name__} to TOML")


def write_toml_tables(path: str | Path, tables: Mapping[str, Mapping[str, Any]],
                      comment: Callable[[str, str], str] | None = None, title: str = "capture_ctrl",
                      head: str = "") -> None:  # fmt: skip
    """Write ``{table: {key: value}}`` as TOML, atomically.

    Parameters
    ----------
    path : path
        The file; its folder must exist.
    tables : mapping
        Tables in order. A key whose value is a mapping becomes a sub-table line
        ``key = {...}``.
    comment : callable, optional
        ``comment(table, key)`` returns a trailing comment (without ``#``) or ``""``.
    title : str
        First comment line.
    head : str
        TOML text written before the tables (e.g. a ``[robot]`` description).
    """
    lines = [f"# {title}", "# Units SI, angles in rad. Source: the paper's section/equation, or why chosen.", ""]
    if head:
        lines += [head.rstrip(), ""]
    for table, body in tables.items():
        lines.append(f"[{table}]")
        for key, v in body.items():
            note = comment(table, key) if comment else ""
            lines.append(f"{key} = {toml_value(v)}" + (f"  # {note}" if note else ""))
        lines.append("")
    atomic_write(path, "\n".join(lines))


def check_output_file(path: str | Path, force: bool = False, flag: str = "--force") -> Path:
    """Refuse an output file that could not be written, before any work is done.

    The folder must exist and be writable, the path must not be a folder, and an existing
    file needs ``force``. Temporaries left there by a killed writer of the same file are
    removed.

    Parameters
    ----------
    path : path
        The file to be written.
    force : bool
        Allow overwriting an existing file.
    flag : str
        How the caller allows it, for the message (``--force`` on the command line,
        ``force=True`` in Python).

    Raises
    ------
    ConfigError
        Naming the path and the rule it breaks.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise ConfigError(f"cannot write {path}: folder {parent} does not exist")
    if not parent.is_dir():
        raise ConfigError(f"cannot write {path}: {parent} is not a folder")
    if path.is_dir():
        raise ConfigError(f"cannot write {path}: it is a folder")
    if path.exists() and not force:
        raise ConfigError(f"output file {path} exists; pass {flag} to overwrite it")
    try:
        with atomic_path(path) as tmp:
            tmp.write_bytes(b"")
            raise _Probe
    except _Probe:
        pass
    except OSError as exc:
        raise ConfigError(f"cannot write {path}: {exc.strerror or exc}") from None
    clean_stale_temporaries(parent, path.name)
    return path


def check_output_folder(path: str | Path) -> Path:
    """Create the output folder ``path`` if needed and check that it is writable.

    Raises
    ------
    ConfigError
        It cannot be created or written.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create the output folder {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK):
        raise ConfigError(f"cannot write into the output folder {path}")
    return path


class _Probe(Exception):
    """Abort the probe write (the temporary is removed, the target untouched)."""
