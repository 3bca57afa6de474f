"""Stage 3 of the build: open a library from the cache after checking it (no compiler).

:func:`load` trusts nothing it has not checked: the manifest's schema, that it was made
from the current derivation (its key), for this machine, that the library file is the
one recorded (SHA-256), and, once opened, that the library describes itself exactly as
the manifest does (``cc_describe()``) and that every function's real port count, names
and shapes (CasADi's ``*_n_in``, ``*_name_in``, ``*_sparsity_in`` and the same for
outputs) are those of the manifest, from which the runtime sizes its buffers.
"""

from __future__ import annotations

import ctypes
import json
from dataclasses import dataclass
from pathlib import Path

from .errors import CodegenError
from .manifest import MANIFEST, describe, machine, read_manifest, sha256_file

__all__ = ["Library", "load", "verify"]

_c_ll = ctypes.c_longlong


@dataclass(frozen=True)
class Library:
    """A loaded, verified build: its folder, manifest and ctypes handle."""

    directory: Path
    manifest: dict
    handle: ctypes.CDLL

    @property
    def hash(self) -> str:
        """The build key of the library."""
        return self.manifest["hash"]

    @property
    def path(self) -> Path:
        """The library file."""
        return self.directory / self.manifest["library"]

    def symbol(self, name: str):
        """The C symbol ``name`` (a ctypes function).

        Parameters
        ----------
        name : str
            Symbol name.
        """
        return getattr(self.handle, name)


def _fail(directory: Path, what: str) -> CodegenError:
    return CodegenError(f"the build in {directory} is not usable: {what}; run `capture-ctrl generate` to rebuild")


def _check_ports(lib: ctypes.CDLL, symbol: str, spec: dict, directory: Path) -> None:
    for kind, ports in (("in", spec["inputs"]), ("out", spec["outputs"])):
        try:
            n = getattr(lib, f"{symbol}_n_{kind}")
            name = getattr(lib, f"{symbol}_name_{kind}")
            sparsity = getattr(lib, f"{symbol}_sparsity_{kind}")
        except AttributeError:
            raise _fail(directory, f"the library has no function {symbol}") from None
        n.restype, n.argtypes = _c_ll, []
        name.restype, name.argtypes = ctypes.c_char_p, [_c_ll]
        sparsity.restype, sparsity.argtypes = ctypes.POINTER(_c_ll), [_c_ll]
        if n() != len(ports):
            raise _fail(directory, f"{symbol} has {n()} {kind}puts, the manifest {len(ports)}")
        for i, (port, shape) in enumerate(ports):
            s = sparsity(i)
            real = (int(s[0]), int(s[1]))
            dense = int(s[2]) == 1
            if name(i).decode() != port or real != tuple(shape) or not dense:
                raise _fail(directory, f"{symbol} {kind}put {i} is {name(i).decode()} {real} in the library, "
                                       f"{port} {tuple(shape)} in the manifest")  # fmt: skip


def verify(lib: ctypes.CDLL, manifest: dict, directory: Path) -> None:
    """Check an opened library against its manifest (self-description and every port).

    Parameters
    ----------
    lib : ctypes.CDLL
        The opened library.
    manifest : dict
        Its manifest.
    directory : Path
        The cache folder, for messages.

    Raises
    ------
    CodegenError
        On the first difference.
    """
    try:
        fn = lib[manifest["symbol_prefix"] + "describe"]
    except AttributeError:
        raise _fail(directory, "the library has no describe function") from None
    fn.restype, fn.argtypes = ctypes.c_char_p, []
    try:
        reported = json.loads(fn().decode())
    except (ValueError, UnicodeDecodeError):
        raise _fail(directory, "the library's self-description is not JSON") from None
    expected = describe(manifest)
    if reported != expected:
        diff = sorted(k for k in set(reported) | set(expected) if reported.get(k) != expected.get(k))
        raise _fail(directory, f"{MANIFEST} differs from what the library reports about itself ({', '.join(diff)})")
    for name, spec in manifest["functions"].items():
        _check_ports(lib, manifest["symbol_prefix"] + name, spec, directory)


_LOADED: dict[tuple[str, str], Library] = {}


def load(directory: str | Path, key: str | None = None) -> Library:
    """Open the build in ``directory``; never compiles anything.

    Parameters
    ----------
    directory : path
        The build cache folder.
    key : str, optional
        The build key the library must have (the current derivation's); any key if
        omitted.

    Raises
    ------
    CodegenError
        Naming the first check that failed.
    """
    directory = Path(directory)
    manifest = read_manifest(directory)
    if key is not None and manifest["hash"] != key:
        raise _fail(directory, f"it was made from another derivation (key {manifest['hash'][:12]}, "
                               f"current {key[:12]})")  # fmt: skip
    if manifest["machine"] != machine():
        raise _fail(directory, f"it was built for {manifest['machine']}, this machine is {machine()}")
    path = directory / manifest["library"]
    if not path.is_file() or path.is_symlink():
        raise _fail(directory, f"{path.name} is missing or not a regular file")
    digest = sha256_file(path)
    if digest != manifest["library_sha256"]:
        raise _fail(directory, f"{path.name} does not match the SHA-256 in {MANIFEST}")
    cached = _LOADED.get((str(path.resolve()), digest))
    if cached is not None:
        return cached
    try:
        handle = ctypes.CDLL(str(path.resolve()))
    except OSError as exc:
        raise _fail(directory, f"{path.name} cannot be opened ({exc})") from None
    verify(handle, manifest, directory)
    lib = Library(directory=directory, manifest=manifest, handle=handle)
    _LOADED[(str(path.resolve()), digest)] = lib
    return lib
