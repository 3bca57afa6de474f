"""The staged, cached build: generate (SymPy -> CasADi -> C) -> build (C compiler) -> load.

- :func:`generate` derives the model, emits the C sources, the library's
  self-description (``describe.c``) and the kernels into the cache folder, with
  ``sources.json`` recording the build key and each source's SHA-256. It needs SymPy
  and CasADi, no compiler.
- :func:`build` compiles those sources into ``libccmodel_<key>_<token>.so`` and writes
  ``manifest.json``. It needs a C compiler, not SymPy.
- :func:`capture_ctrl_codegen.loader.load` opens a library after checking it; it never
  touches a compiler.

:func:`ensure_built` chains them and skips what is still valid: a cache whose library
loads and verifies is used as it is (a machine without a compiler can run everything);
sources that are still current are compiled without being generated again. Builds take
a file lock (two at once produce one build) and write every file under a temporary name
that is renamed into place; leftovers of a killed build are removed by the next one, and
the compiler and all its stages are killed with the process that started it
(:mod:`._compile_guard`).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from capture_ctrl_core import KERNELS, default_cache_dir
from capture_ctrl_core import manifest as mf
from capture_ctrl_core.errors import CodegenError
from capture_ctrl_core.fsutil import atomic_write, clean_stale_temporaries
from capture_ctrl_core.loader import Library, load
from capture_ctrl_core.structure import PAPER, Structure

from .integrators import ADAPTIVE_INTEGRATOR, INTEGRATOR

__all__ = ["BuildResult", "build", "default_cache_dir", "ensure_built", "find_compiler", "generate"]

SOURCES = "sources.json"

Log = Callable[[str], None]


def _quiet(msg: str) -> None:
    pass


def find_compiler() -> str:
    """The C compiler: ``$CC``, else ``cc``, ``gcc`` or ``clang`` on PATH.

    Raises
    ------
    CodegenError
        None of them is found.
    """
    candidates = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    raise CodegenError(
        f"no C compiler found (looked for {', '.join(candidates)} on PATH): "
        "install gcc or clang, or set CC to the compiler's path"
    )


def _compiler_version(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30, check=True)
    except (OSError, subprocess.SubprocessError) as exc:
        raise CodegenError(f"the C compiler {cc!r} does not run: {exc}") from exc
    return out.stdout.splitlines()[0].strip() if out.stdout else "unknown"


@dataclass
class BuildResult:
    """A usable, loaded library and how it came to be."""

    library: Library
    built: bool  # False when the cached build was reused
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def directory(self) -> Path:
        """The cache folder."""
        return self.library.directory

    @property
    def manifest(self) -> dict:
        """The verified manifest."""
        return self.library.manifest


def _prepare_dir(directory: Path) -> Path:
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CodegenError(f"cannot create the build cache {directory}: {exc}") from exc
    if not os.access(directory, os.W_OK):
        raise CodegenError(f"the build cache {directory} is not writable")
    return directory


def _replaceable(path: Path) -> None:
    """Make room for a file at ``path`` when a folder stands there (the cache is ours)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)


#: Longest estimated cold build that is started [s]; ``$CAPTURE_CTRL_BUILD_LIMIT`` overrides it.
BUILD_LIMIT = 300.0


def check_build_cost(structure: Structure) -> float:
    """The estimated cold build of ``structure`` [s], refused above the limit.

    Parameters
    ----------
    structure : Structure

    Raises
    ------
    CodegenError
        The estimate exceeds :data:`BUILD_LIMIT` (or ``$CAPTURE_CTRL_BUILD_LIMIT``).
    """
    estimate = structure.build_estimate()
    raw = os.environ.get("CAPTURE_CTRL_BUILD_LIMIT")
    try:
        limit = float(raw) if raw else BUILD_LIMIT
    except ValueError:
        limit = math.nan
    if not (math.isfinite(limit) and limit > 0):
        raise CodegenError(f"CAPTURE_CTRL_BUILD_LIMIT = {raw!r} must be a finite number of seconds > 0") from None
    if estimate > limit:
        took = f"{estimate / 60:.0f} min" if estimate >= 90 else f"{estimate:.0f} s"
        raise CodegenError(
            f"structure {structure.slug} ({structure.n} coordinates, arms of up to "
            f"{max(a.n_links for a in structure.arms)} links) would take about {took} to derive and "
            f"compile, more than the limit of {limit:g} s: use fewer or shorter arms, or set "
            "CAPTURE_CTRL_BUILD_LIMIT (seconds) to build it anyway"
        )
    return estimate


def generate(directory: str | Path, structure: Structure = PAPER, log: Log = _quiet) -> dict:
    """Stage 1: derive the model of ``structure`` and write its C sources into ``directory``.

    Parameters
    ----------
    directory : path
        The cache folder.
    structure : Structure
        The robot's structure (default: the paper's).
    log : callable
        Receives one line per step.

    Returns
    -------
    dict
        The content of ``sources.json``: the build key, the library's description and the
        SHA-256 of every source file written.
    """
    from . import derive, emit

    estimate = check_build_cost(structure)
    directory = _prepare_dir(Path(directory))
    key = mf.build_key(structure=structure)
    if estimate > 30:
        log(f"a cold build of {structure.slug}: about {estimate:.0f} s in all (derive, emit, compile)")
    t = time.perf_counter()
    if structure.spatial:  # kinematics over the tree in CasADi (codegen/spatial.py); no SymPy stage
        from . import spatial

        t_derive = 0.0
        funcs = spatial.build_functions(structure, prefix=mf.SYMBOL_PREFIX)
        q_names, guards, chain_guards = spatial_q_names(structure), [], []
        log(f"derive   (CasADi, tree)    {time.perf_counter() - t:6.2f} s")
    else:
        prims = derive.derive(structure)
        t_derive = time.perf_counter() - t
        log(f"derive   (SymPy)           {t_derive:6.2f} s")
        t = time.perf_counter()
        funcs = emit.build_functions(prims, prefix=mf.SYMBOL_PREFIX)
        q_names, guards = list(derive.q_names(structure)), emit.guard_names(structure)
        chain_guards = emit.chain_guard_names(structure)
    kernels = sorted(KERNELS.glob("*.c"))
    description = {
        "format": mf.FORMAT,
        "hash": key.digest,
        "structure": structure.as_json(),
        "symbol_prefix": mf.SYMBOL_PREFIX,
        "param_names": list(structure.param_names()),
        "q_names": q_names,
        "guard_names": guards,
        "chain_guard_names": chain_guards,
        "functions": {s.name: s.as_dict() for s in (emit.spec_of(f, mf.SYMBOL_PREFIX) for f in funcs)},
        "kernels": [k.name for k in kernels],
        "integrator": INTEGRATOR,  # the plant step's (capture_ctrl_codegen.integrators)
        "free_integrator": ADAPTIVE_INTEGRATOR,  # free_step's and dense's
    }
    # The controller's functions in units of their own (what an export copies); the other large
    # functions too (compiled at -O1, manifest.LARGE_CFLAGS); each kind balanced over N_UNITS
    # units by emitted size, largest first.
    controller = {mf.SYMBOL_PREFIX + n for n in mf.CONTROLLER_FUNCTIONS}
    units: dict[str, list] = {}
    bundles = _bundles(funcs)  # functions that call the same function share a unit: it is emitted once
    size = {b[0].name(): emitted_size(*b) for b in bundles}
    large = {f.name() for b in bundles if size[b[0].name()] > mf.LARGE_FUNCTION for f in b}
    kinds = [("model_ctrl", [b for b in bundles if b[0].name() in controller]),
             ("model_large", [b for b in bundles if b[0].name() not in controller and size[b[0].name()] >
                              mf.LARGE_FUNCTION]),
             ("model", [b for b in bundles if b[0].name() not in controller and size[b[0].name()] <=
                        mf.LARGE_FUNCTION])]  # fmt: skip
    for kind, members in kinds:
        groups: list[list] = [[] for _ in range(mf.N_UNITS)]
        load_ = [0] * mf.N_UNITS
        for b in sorted(members, key=lambda b: -size[b[0].name()]):
            i = load_.index(min(load_))
            groups[i] += b
            load_[i] += size[b[0].name()]
        units.update({f"{kind}_{i}.c": g for i, g in enumerate(groups) if g})
    files: dict[str, str] = {name: emit.c_source(g, mf.HEADER, unit=name[:-2]) for name, g in units.items()}
    files["describe.c"] = emit.describe_source(description, mf.HEADER)
    for k in [*kernels, *sorted(KERNELS.glob("*.h"))]:  # the kernels and their header (cc_kernels.h)
        files[k.name] = f"/* copied by `make generate` from core/kernels/{k.name}; do not edit */\n" + k.read_text()
    for name, text in files.items():
        _replaceable(directory / name)
        atomic_write(directory / name, text)
    record = {
        "comment": mf.HEADER,
        "description": description,
        "units": [*units, "describe.c"],
        "large_units": [u for u, g in units.items() if any(f.name() in large for f in g)],
        "controller_units": [u for u in units if u.startswith("model_ctrl_")],
        "kernel_units": [k.name for k in kernels],
        "source_sha256": {name: mf.sha256_file(directory / name) for name in files},
        "key": {"sources": key.sources, "settings": key.settings, "tools": key.tools},
        "timings": {"derive": t_derive, "emit": time.perf_counter() - t},
    }
    _replaceable(directory / SOURCES)
    atomic_write(directory / SOURCES, json.dumps(record, indent=1) + "\n")
    log(f"emit     (CasADi -> C)     {record['timings']['emit']:6.2f} s  ({len(funcs)} functions, "
        f"{sum(f.n_instructions() for f in funcs)} instructions)")  # fmt: skip
    return record


def _called(f) -> dict:
    """The functions an MX function calls, by name (each once)."""
    import casadi as ca

    called = {}
    if f.is_a("MXFunction"):
        for k in range(f.n_instructions()):
            if f.instruction_id(k) == ca.OP_CALL:
                g = f.instruction_MX(k).which_function()
                called[g.name()] = g
    return called


def emitted_size(*fs) -> int:
    """Instructions of the functions ``fs`` emitted in one unit: an MX function's C includes
    every function it calls, once per unit (the steps call the right-hand side once per
    stage and the projection once)."""
    called: dict = {}
    for f in fs:
        called.update(_called(f))
    return sum(f.n_instructions() for f in fs) + sum(emitted_size(g) for g in called.values())


def _bundles(funcs: list) -> list[list]:
    """``funcs`` grouped so that functions calling a common function are together (in their
    order), each other function alone."""
    groups: list[list] = []
    callees: list[set] = []
    for f in funcs:
        mine = set(_called(f))
        joined = [i for i, c in enumerate(callees) if c & mine]
        if not joined:
            groups.append([f])
            callees.append(mine)
            continue
        first = joined[0]
        groups[first].append(f)
        callees[first] |= mine
        for i in reversed(joined[1:]):
            groups[first] += groups.pop(i)
            callees[first] |= callees.pop(i)
    return groups


def spatial_q_names(structure: Structure) -> list[str]:
    """Names of q of a spatial structure: the base position and quaternion, then
    ``arm<k>_<j>`` per joint."""
    names = ["x0", "y0", "z0", "qx0", "qy0", "qz0", "qw0"]
    for k, arm in enumerate(structure.arms):
        names += [f"arm{k}_{j}" for j in range(arm.n_links)]
    return names


def read_sources(directory: Path, key: str | None = None) -> dict:
    """The ``sources.json`` of ``directory`` if its sources are present, intact and (when
    ``key`` is given) of that key.

    Raises
    ------
    CodegenError
        Naming what is missing or changed.
    """
    path = Path(directory) / SOURCES
    try:
        record = json.loads(path.read_text())
        description, shas = record["description"], dict(record["source_sha256"])
        units, kernels = list(record["units"]), list(record["kernel_units"])
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        raise CodegenError(f"{path} is missing or unreadable: run `capture-ctrl generate`") from None
    if key is not None and description.get("hash") != key:
        raise CodegenError(f"the C sources in {directory} were generated from another derivation")
    for name in dict.fromkeys(units + kernels + list(shas)):  # the header too
        p = Path(directory) / name
        if Path(name).name != name or not p.is_file() or mf.sha256_file(p) != shas.get(name):
            raise CodegenError(f"the C source {p} is missing or was changed since it was generated")
    return record


def _run(args: list[str]) -> None:
    """Run a compiler command; on Linux through :mod:`._compile_guard`, so that the driver
    and every stage it started die with this process, even when it is SIGKILLed."""
    cmd = [sys.executable, "-m", "capture_ctrl_codegen._compile_guard", *args] if sys.platform == "linux" else args
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise CodegenError(f"C compiler failed ({' '.join(args[:3])} ...):\n{r.stderr.strip()}")


def build(directory: str | Path, log: Log = _quiet) -> dict:
    """Stage 2: compile the generated sources of ``directory`` into a library.

    Parameters
    ----------
    directory : path
        A cache folder holding the output of :func:`generate`.
    log : callable
        Receives one line per step.

    Returns
    -------
    dict
        The manifest written beside the library.

    Raises
    ------
    CodegenError
        No compiler, missing or changed sources, or a compiler error.
    """
    directory = _prepare_dir(Path(directory))
    record = read_sources(directory)
    cc = find_compiler()
    t = time.perf_counter()
    description = record["description"]
    token = os.urandom(4).hex()
    lib = directory / f"libccmodel_{description['hash'][:16]}_{token}.so"
    units = [directory / u for u in record["units"]]
    kernels = [directory / k for k in record["kernel_units"]]
    tmpdir = Path(tempfile.mkdtemp(dir=directory, prefix=f".build.{os.getpid()}.", suffix=".tmp"))
    try:
        objs = [tmpdir / (u.stem + ".o") for u in units + kernels]
        large = {directory / u for u in record.get("large_units", [])}
        flags = {src: mf.KERNEL_CFLAGS if src in kernels else mf.LARGE_CFLAGS if src in large else mf.CFLAGS
                 for src in units + kernels}  # fmt: skip
        order = sorted(zip(units + kernels, objs), key=lambda so: -so[0].stat().st_size)  # longest first
        with ThreadPoolExecutor(max_workers=mf.N_UNITS) as pool:
            jobs = [pool.submit(_run, [cc, *flags[src], "-c", str(src), "-o", str(obj)]) for src, obj in order]
            for j in jobs:
                j.result()
        tmp_lib = tmpdir / lib.name
        _run([cc, "-shared", *map(str, objs), "-o", str(tmp_lib), "-lm"])
        os.replace(tmp_lib, lib)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    t_compile = time.perf_counter() - t
    log(f"compile  ({Path(cc).name} {' '.join(mf.CFLAGS)}; {len(large)} large units at "
        f"{mf.LARGE_CFLAGS[0]}) {t_compile:6.2f} s")  # fmt: skip
    manifest = {
        **description,
        "comment": mf.HEADER,
        "library": lib.name,
        "library_sha256": mf.sha256_file(lib),
        "machine": mf.machine(),
        "sources": record["key"]["sources"],
        "settings": record["key"]["settings"],
        "tools": {**record["key"]["tools"], "cc": _compiler_version(cc)},
        "timings": {**record["timings"], "compile": t_compile},
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    _replaceable(directory / mf.MANIFEST)
    atomic_write(directory / mf.MANIFEST, json.dumps(manifest, indent=1) + "\n")
    for old in directory.glob("libccmodel_*.so"):
        if old != lib:
            old.unlink(missing_ok=True)
    log(f"wrote {lib} and {mf.MANIFEST} (key {description['hash'][:12]})")
    return manifest


def ensure_built(directory: str | Path | None = None, force: bool = False, log: Log = _quiet,
                 structure: Structure = PAPER) -> BuildResult:  # fmt: skip
    """A loaded, verified library of ``structure`` from ``directory``, generated and built
    first if needed.

    Parameters
    ----------
    directory : path, optional
        Build cache folder of this structure; :func:`default_cache_dir` if omitted.
    force : bool
        Generate and build even if a valid build exists.
    log : callable, optional
        Receives one line per stage, and the reason before any build starts.
    structure : Structure
        The robot's structure (default: the paper's).

    Raises
    ------
    CodegenError
        The cache cannot be used and cannot be rebuilt (no compiler, compiler error).
    """
    t0 = time.perf_counter()
    directory = Path(directory or default_cache_dir(structure))
    clean_stale_temporaries(directory)  # only those of writers that are gone
    key = mf.build_key(structure=structure).digest
    timings: dict[str, float] = {}
    if not force:
        try:
            lib = load(directory, key)
            timings["check"] = time.perf_counter() - t0
            log(f"up to date: {lib.path} (key {key[:12]}, checked in {timings['check']:.3f} s)")
            return BuildResult(lib, built=False, timings=timings)
        except CodegenError as exc:
            reason = re.sub(r"; run `capture-ctrl generate[^`]*`( to rebuild)?", "", str(exc))  # it is running
            if not (directory / mf.MANIFEST).exists():  # nothing built yet: not an error to report
                log(f"building the compiled model: first build of {structure.slug} in {directory} (about "
                    f"{structure.build_estimate():.0f} s)")  # fmt: skip
            else:
                log(f"building the compiled model: {reason}")
    check_build_cost(structure)  # before anything is created
    from filelock import FileLock

    _prepare_dir(directory)
    lock = directory / ".build.lock"
    _replaceable(lock)
    with FileLock(str(lock)):
        clean_stale_temporaries(directory)
        for legacy in directory.glob(".tmp-build.*"):  # left by builds before format 2
            shutil.rmtree(legacy, ignore_errors=True)
        if not force:
            try:
                lib = load(directory, key)
                log(f"built meanwhile by another process: {lib.path}")
                return BuildResult(lib, built=False, timings=timings)
            except CodegenError:
                pass
        try:
            if force:
                raise CodegenError("forced")
            read_sources(directory, key)
        except CodegenError:
            record = generate(directory, structure, log)
            timings.update(record["timings"])
        manifest = build(directory, log)
        timings["compile"] = manifest["timings"]["compile"]
        return BuildResult(load(directory, key), built=True, timings=timings)


def main(argv: list[str] | None = None) -> int:
    """``python -m capture_ctrl_codegen [--out DIR] [--force] [--stage S]``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m capture_ctrl_codegen", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="build directory (default: generated/)")
    ap.add_argument("--force", action="store_true", help="rebuild even if the cached build is valid")
    ap.add_argument("--stage", choices=["all", "generate", "build", "load"], default="all",
                    help="run one stage alone (default: all, skipping what is valid)")  # fmt: skip
    ap.add_argument(
        "--structure", default=PAPER.slug, help="arms as links + g(rips)/f(ree), e.g. 4g-3g (default: %(default)s)"
    )
    args = ap.parse_args(argv)
    t = time.perf_counter()
    try:
        st = Structure.from_slug(args.structure)
        directory = args.out or default_cache_dir(st)
        if args.stage == "generate":
            generate(directory, st, print)
        elif args.stage == "build":
            build(directory, print)
        elif args.stage == "load":
            lib = load(directory, mf.build_key(structure=st).digest)
            print(f"verified {lib.path}")
        else:
            ensure_built(directory, force=args.force, log=print, structure=st)
    except CodegenError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"total {time.perf_counter() - t:.2f} s")
    return 0
