"""The controller as a standalone C library (``capture-ctrl export-controller``).

:func:`export_controller` writes, into one folder, the generated C of the controller's
model and control law (``model_*.c``: eq. 31, 25, 34, 38, 47, as CasADi emitted them for
the robot), the network kernel (``rfnn_lowrank.c``: eq. 19-22 and 40 at bounded cost),
the reference and the memberships (``controller_parts.c``, which the compiled simulation
loop calls too), the period around them (``capture_controller.c/.h``, from
``export_c/``), the exported
values (``capture_controller_config.c/.h``), a replay of a closed-loop run of the same
configuration (``replay.bin``, ``replay.json``) and a ``Makefile`` whose ``check`` target
compiles it all and replays the run. See docs/export.md.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np

from capture_ctrl_core import KERNELS
from capture_ctrl_core.fsutil import clean_stale_temporaries
from capture_ctrl_core.layout import N_TASK, law_settings_fields, law_settings_layout

from .config import Config
from .errors import ConfigError
from .kinds import BUILTIN, controller_kind
from .rfnn import N_INPUTS, LowRankRFNN

__all__ = ["CAPACITY_EXTRA", "CAPACITY_MARGIN", "EXPORTED_CONTROLLERS", "export_controller"]

TEMPLATES = Path(__file__).parent / "export_c"
#: Controllers whose law is the generated ``control_law`` (``pd`` freezes its matrices).
EXPORTED_CONTROLLERS = tuple(k.name for k in BUILTIN if k.exportable)
#: The exported capacity is the recorded run's peak rank times this, plus a few vectors.
CAPACITY_MARGIN, CAPACITY_EXTRA = 1.25, 8


def _work_sizes(library, names) -> tuple[int, int, int, int]:
    """The largest (arg, res, iw, w) work sizes of the named generated functions."""
    sizes = np.zeros(4, dtype=int)
    for name in names:
        fn = library.symbol(library.manifest["symbol_prefix"] + name + "_work")
        sz = [ctypes.c_longlong() for _ in range(4)]
        fn(*[ctypes.byref(s) for s in sz])
        sizes = np.maximum(sizes, [s.value for s in sz])
    arg, res, iw, w = (int(max(s, 1)) for s in sizes)
    return arg, res, iw, w


def _c_array(values) -> str:
    return "{" + ", ".join(f"{float(v):.17g}" for v in np.ravel(values)) + "}"


def _spatial(config) -> bool:
    return getattr(config.robot, "dimension", 2) == 3


def _check_exportable(config: Config) -> None:
    c = config.controller
    kind = controller_kind(c.name)
    exported = EXPORTED_CONTROLLERS + (("pd",) if _spatial(config) else ())  # in 3D pd's law is the generated one
    if not (kind.exportable or (kind.law is not None and _spatial(config))):  # a user's law class too
        raise ConfigError(f"export-controller: controller.name = {c.name!r} cannot be exported; one of "
                          f"{', '.join(exported)} can")  # fmt: skip
    n_task = 12 if _spatial(config) else N_TASK
    if config.robot.structure.n_f < n_task:
        raise ConfigError(f"export-controller: this robot ({config.robot.structure.slug}) has "
                          f"{config.robot.structure.n_f} degrees of freedom, fewer than the {n_task} of the task X; "
                          "its controller cannot be built, nor exported")  # fmt: skip
    if c.model == "identified":
        raise ConfigError("export-controller: controller.model = 'identified' builds its model during the run; "
                          "export a config with the identified values written in instead")  # fmt: skip


#: What an export's Makefile builds beside the files it wrote (its objects, from each ``.c``).
BUILD_PRODUCTS = ("libcapture_controller.a", "replay")


def export_files(out: Path) -> set[str]:
    """The names an earlier export in ``out`` may hold: the files it recorded in
    ``replay.json`` (``files``), their objects and :data:`BUILD_PRODUCTS`.

    Raises
    ------
    ConfigError
        ``replay.json`` is unreadable or records no files (an export of before 0.6).
    """
    try:
        files = json.loads((out / "replay.json").read_text())["files"]
        if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
            raise TypeError
    except (OSError, ValueError, KeyError, TypeError):
        raise ConfigError(
            f"--out {out}: its replay.json does not list the files of the export (an export of an "
            "earlier version, or not one): remove the folder yourself or give another --out"
        ) from None
    return {*files, *(f[:-2] + ".o" for f in files if f.endswith(".c")), *BUILD_PRODUCTS}


def _check_replaceable(out: Path) -> None:
    """``--force`` replaces an earlier export only: never the working folder or one of its
    ancestors, never a folder without ``replay.json``, never one holding a file the export
    did not write (or its Makefile build)."""
    here, target = Path.cwd().resolve(), out.resolve()
    if target == here or target in here.parents:
        raise ConfigError(f"--out {out} is the working folder or one of its ancestors; --force replaces only an "
                          "earlier export folder")  # fmt: skip
    if not (out / "replay.json").is_file():
        raise ConfigError(f"--out {out} is not an earlier export (it has no replay.json); --force replaces only "
                          "an earlier export folder")  # fmt: skip
    ours = export_files(out)
    other = sorted(p.name for p in out.iterdir() if p.name not in ours or p.is_dir() or p.is_symlink())
    if other:
        raise ConfigError(
            f"--out {out} holds files that are not an export's ({', '.join(other[:3])}"
            f"{', ...' if len(other) > 3 else ''}); --force replaces only an earlier export folder"
        )


def over_tolerance(net: dict) -> str | None:
    """Why the recorded run's low-rank network (``meta["rfnn"]``) breaks its tolerance, or
    None when its certified bound is within it: the verdict is the bound's, whatever the
    count of saturated periods (a period counts when a basis is full, or when a residual
    at the rounding level is dropped; the second alone keeps the bound).

    Parameters
    ----------
    net : dict
        ``err_bound_rel``, ``tolerance``, ``peak_ranks``, ``capacity``, ``saturated``.
    """
    if not net.get("err_bound_rel", 0.0) > net.get("tolerance", math.inf):
        return None
    full = max(np.ravel(net.get("peak_ranks") or [0])) >= net.get("capacity", math.inf)
    cause = (f"a basis filled its capacity of {net['capacity']}" if full else
             "residuals at the rounding level were dropped, no basis being full")  # fmt: skip
    return (
        f"the recorded run's network exceeded its tolerance: certified bound {net['err_bound_rel']:.3g} of max "
        f"|W^T Phi| > controller.rfnn_tolerance {net['tolerance']:g} ({cause}; {net.get('saturated', 0)} "
        "saturated periods)"
    )


def export_controller(config: Config, out: str | Path, max_rank: int | None = None, force: bool = False,
                      allow_saturated: bool = False) -> dict:  # fmt: skip
    """Write the C library of ``config``'s controller and a replay of its closed loop.

    Parameters
    ----------
    config : Config
        The scenario; its controller is exported, and a run of it is recorded.
    out : path
        Folder to write (created; an existing non-empty one needs ``force``).
    max_rank : int, optional
        Capacity of each basis of the exported network (memory is fixed by it). By default
        it is measured: a first run at full capacity gives the peak ranks, and the export
        takes them times :data:`CAPACITY_MARGIN` plus :data:`CAPACITY_EXTRA`. The recorded
        run uses the exported capacity, and the low-rank network whatever
        ``controller.rfnn_algorithm`` says.
    force : bool
        Replace an earlier export in ``out`` (a folder of other files is never replaced).
    allow_saturated : bool
        Export even when the recorded run's network saturated (its certified bound
        exceeded the tolerance); refused by default.

    Returns
    -------
    dict
        What ``replay.json`` holds: steps, the run's status and network statistics.

    Raises
    ------
    ConfigError
        A controller, robot or option the export does not cover, a folder in the way,
        or a run that did not complete.
    """
    from .simulate import prepare, simulate

    _check_exportable(config)
    full = len(config.controller.centres) ** (N_INPUTS // 2)  # a basis of this size is exact
    if max_rank is not None and (isinstance(max_rank, bool) or not isinstance(max_rank, int)
                                 or not 1 <= max_rank <= full):  # fmt: skip
        sets = f"{len(config.controller.centres)}^{N_INPUTS // 2}"
        raise ConfigError(f"--max-rank must be an integer in 1..{full} (the network's {sets}), got {max_rank!r}")
    t_on, t_end = config.controller.t_on, config.simulation.t_end
    if t_end < t_on + config.controller.period:
        raise ConfigError(f"export-controller: the recorded run ends at t = {t_end:g} s, before its first control "
                          f"period (controller.t_on = {t_on:g} s): give --t-end > {t_on:g}")  # fmt: skip
    out = Path(out)
    if out.is_symlink():  # a link to an earlier export: the folder it names is replaced, the link kept
        out = out.resolve()
    clean_stale_temporaries(out.parent, out.name)  # of exports killed before they finished
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a folder")
    if out.exists() and any(out.iterdir()):
        if not force:
            raise ConfigError(f"--out {out} exists and is not empty; use --force to replace an earlier export")
        _check_replaceable(out)
    config = config.with_changes({"controller": {"rfnn_algorithm": "low-rank"}})
    if max_rank is None:  # measured: the peak ranks of the same run at full capacity, with a margin
        probe = simulate(config.with_changes({"controller": {"rfnn_max_rank": full}}), check=False)
        peak = max(np.ravel((probe.meta.get("rfnn") or {}).get("peak_ranks") or [1]))  # spatial: per subsystem
        max_rank = min(full, int(math.ceil(CAPACITY_MARGIN * peak)) + CAPACITY_EXTRA)
    # the recorded run uses the arithmetic that ships: the low-rank network at this capacity
    config = config.with_changes({"controller": {"rfnn_max_rank": max_rank}})
    trace: list = []
    run = simulate(config, check=False, trace=trace)
    if not run.success:
        raise ConfigError(f"export-controller: the run to replay stopped ({run.message})")
    over = over_tolerance(run.meta.get("rfnn") or {})
    if over and not allow_saturated:
        raise ConfigError(f"export-controller: {over}: raise --max-rank, or pass --allow-saturated to export it "
                          "anyway")  # fmt: skip
    changes = run.meta.get("partition", {}).get("changes")
    if changes:
        raise ConfigError(f"export-controller: at t = {changes[0]['t']:.4f} s the run's controller took the dependent "
                          f"joints {changes[0]['dependent']} (its own were ill-conditioned); the exported controller "
                          "keeps the robot's own partition, so this run cannot be replayed")  # fmt: skip
    tmp = out.parent / f".{out.name}.{os.getpid()}.{os.urandom(3).hex()}.tmp"  # appears whole, or not at all
    tmp.mkdir(parents=True)
    try:
        if _spatial(config):
            _write_folder_spatial(tmp, config, run, np.array(trace))
        else:
            _write_folder(tmp, config, prepare(config), run, np.array(trace))
        info = json.loads((tmp / "replay.json").read_text())
        info["files"] = sorted(p.name for p in tmp.iterdir())  # what a later --force may replace, exactly
        (tmp / "replay.json").write_text(json.dumps(info, indent=1) + "\n")
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return json.loads((out / "replay.json").read_text())


def _write_folder(out: Path, config: Config, sc, run, rows: np.ndarray) -> None:
    ctrl, model = sc.controller, sc.controller.model
    _copy_sources(Path(model.library.directory), out)
    for name in ("capture_controller.c", "capture_controller.h", "replay.c", "Makefile"):
        shutil.copyfile(TEMPLATES / name, out / name)
    n, nf, nx = model.n, model.n_f, N_TASK
    arg, res, iw, w = _work_sizes(model.library, ("ctrl_model", "control_law"))
    cap = ctrl.rfnn.cap if ctrl.rfnn is not None else 1  # no network: a token buffer
    c = config.controller
    net_size = LowRankRFNN(N_INPUTS, c.centres, c.widths, nf, 1.0, model.library, max_rank=cap).buffer.size
    fields = law_settings_fields(n - 3, redundant=ctrl.redundant, n_task=nx)
    packed, _ = law_settings_layout(n - 3, redundant=ctrl.redundant, n_task=nx)
    defines = {"CC_N": (n, "robot coordinates q"), "CC_NF": (nf, "independent rates qfd"),
               "CC_NJ": (n - 3, "joints"), "CC_NX": (nx, "task outputs X (eq. 28)"),
               "CC_NY": (N_INPUTS, "network inputs Y = [e; e_dot] (eq. 36)"),
               "CC_NMF": (len(c.centres), "membership functions per input (eq. 19)"),
               "CC_NP": (model.p.size, "model parameters"), "CC_NS": (ctrl._settings.size, "control_law settings"),
               "CC_REDUNDANT": (int(ctrl.redundant), "1: more degrees of freedom than the task (null-space term)"),
               "CC_NG": (len(model.library.manifest["guard_names"]), "condition-number guards"),
               "CC_NET_CAP": (cap, "basis capacity of the network"),
               "CC_NET_SIZE": (net_size, "doubles of the network's state"),
               "CC_ARG_SIZE": (arg, "work sizes of the generated functions"), "CC_RES_SIZE": (res, ""),
               "CC_IW_SIZE": (iw, ""), "CC_W_SIZE": (w, "")}  # fmt: skip
    header = _config_header(defines, fields, packed)
    ref = sc.reference
    values = {name: ctrl._settings[off : off + size] for name, (off, size) in packed.items()}
    settings = ", ".join(f".{k} = " + (_c_array(v) if v.size > 1 else f"{v[0]:.17g}") for k, v in values.items())
    initialisers = {
        "p": _c_array(model.p), "partition": _c_array(model.default_partition.ravel(order="F")),
        "independent": "{" + ", ".join(str(i) for i in model.independent) + "}",
        "q_capture": _c_array(ctrl.q_capture), "settings": "{" + settings + "}", "centres": _c_array(c.centres),
        "widths": _c_array(c.widths), "recurrence": f"{c.recurrence:.17g}", "Lambda": f"{c.Lambda:.17g}",
        "leakage": f"{c.leakage:.17g}", "max_norm": f"{c.max_weight_norm:.17g}",
        "tolerance": f"{c.rfnn_tolerance:.17g}", "use_rfnn": str(int(ctrl.rfnn is not None)),
        "X0": _c_array(ref.X0), "move": _c_array(ref.move), "move_t0": f"{ref.t0:.17g}", "move_T": f"{ref.T:.17g}",
        "period": f"{c.period:.17g}", "max_condition": f"{config.simulation.max_condition:.17g}",
    }  # fmt: skip
    (out / "capture_controller_config.h").write_text(header)
    _write_values_and_replay(out, config, initialisers, run, rows, model.hash,
                             ["t", f"q[{n}]", f"qfd[{nf}]", f"X[{nx}]", f"X_dot[{nx}]", f"tau[{n}]"])  # fmt: skip


def _write_values_and_replay(out: Path, config, initialisers: dict, run, rows: np.ndarray, library_hash: str,
                             columns: list[str]) -> None:  # fmt: skip
    """``capture_controller_config.c`` (``CC_DEFAULT_CONFIG``), ``replay.bin`` and ``replay.json``."""
    c = config.controller
    body = ",\n".join(f"    .{k} = {v}" for k, v in initialisers.items())
    (out / "capture_controller_config.c").write_text(
        f"/* capture_controller_config.c: the values of {config.name!r} ({c.name}), exported by capture-ctrl "
        f"export-controller. */\n#include \"capture_controller.h\"\n\n"
        f"const cc_controller_config CC_DEFAULT_CONFIG = {{\n{body}\n}};\n")  # fmt: skip
    with open(out / "replay.bin", "wb") as f:
        np.array(rows.shape, dtype=np.int64).tofile(f)
        rows.tofile(f)
    info = {"steps": int(rows.shape[0]), "columns": columns, "scenario": config.name, "controller": c.name,
            "status": run.status, "rfnn": run.meta.get("rfnn"), "library_hash": library_hash,
            "structure": config.robot.structure.slug}  # fmt: skip
    (out / "replay.json").write_text(json.dumps(info, indent=1) + "\n")


def _config_header(defines: dict, fields: list, packed: dict, extra: str = "") -> str:
    """``capture_controller_config.h``: the sizes, the settings' struct and its packing."""
    lines = [f"#define {k} {v}" + (f"  /* {doc} */" if doc else "") for k, (v, doc) in defines.items()]
    members = [f"    double {name}{f'[{size}]' if size > 1 else ''}; /* {doc} */" for name, size, doc in fields]
    pack = [f"memcpy((out) + {packed[name][0]}, &(s)->{name}, sizeof(double) * {size});" for name, size, _ in fields]
    return ("/* capture_controller_config.h: sizes and the settings' layout fixed at export (capture-ctrl "
            "export-controller, from capture_ctrl_core.layout). */\n"
            "#ifndef CAPTURE_CONTROLLER_CONFIG_H\n#define CAPTURE_CONTROLLER_CONFIG_H\n#include <string.h>\n\n"
            + "\n".join(lines) + extra
            + "\n\n/* The gains of the control law (eq. 34, 38, 40, 47). */\ntypedef struct {\n"
            + "\n".join(members) + "\n} cc_settings;\n\n/* cc_settings -> the generated control_law's vector. */\n"
            "#define CC_PACK_SETTINGS(s, out) do { " + " ".join(pack) + " } while (0)\n#endif\n")  # fmt: skip


def _write_folder_spatial(out: Path, config, run, rows: np.ndarray) -> None:
    """The export of a spatial robot's controller (export_c/spatial/; docs/export.md)."""
    from .controller3d import CHART_LIMIT, SUBSYSTEMS
    from .model import load_model
    from .simulate3d import _controller
    from .spatial import SpatialModel, capture_state

    model: SpatialModel = load_model(config.robot)  # type: ignore[assignment]  # a spatial robot's
    q0 = capture_state(model, config.capture)
    ctrl = _controller(config, model, q0)  # the run's controller as it started
    assert ctrl is not None  # an exported controller acts (_check_exportable)
    own = ctrl.model
    _copy_sources(Path(own.library.directory), out)
    for name in ("capture_controller.c", "capture_controller.h"):
        shutil.copyfile(TEMPLATES / "spatial" / name, out / name)
    for name in ("replay.c", "Makefile"):
        shutil.copyfile(TEMPLATES / name, out / name)
    nq, nv, nf, nx = own.nq, own.nv, own.n_f, 12
    arg, res, iw, w = _work_sizes(own.library, ("task", "control_law"))
    c = config.controller
    cap = ctrl.networks[0].cap if ctrl.networks else 1
    net_size = LowRankRFNN(N_INPUTS, c.centres, c.widths, 6, 1.0, own.library, max_rank=cap).buffer.size
    fields = law_settings_fields(nv - 6, redundant=ctrl.redundant, n_task=nx, spatial=True)
    packed, _ = law_settings_layout(nv - 6, redundant=ctrl.redundant, n_task=nx, spatial=True)
    defines = {"CC_NQ": (nq, "robot coordinates q (base position, quaternion, joints)"),
               "CC_NV": (nv, "robot rates v (base twist in the base frame, joint rates)"),
               "CC_NF": (nf, "degrees of freedom of the closed chain"), "CC_NX": (nx, "task outputs X"),
               "CC_NSUB": (len(SUBSYSTEMS), "networks: the base's, the target's"),
               "CC_NY": (N_INPUTS, "inputs of one network: [e; e_dot] of its subsystem's outputs"),
               "CC_NMF": (len(c.centres), "membership functions per input (eq. 19)"),
               "CC_NC": (own.c.size, "prepare(p) of the model"), "CC_NS": (ctrl._settings.size, "control_law settings"),
               "CC_REDUNDANT": (int(ctrl.redundant), "1: more degrees of freedom than the task (null-space term)"),
               "CC_NET_CAP": (cap, "basis capacity of each network"),
               "CC_NET_SIZE": (net_size, "doubles of one network's state"),
               "CC_ARG_SIZE": (arg, "work sizes of the generated functions"), "CC_RES_SIZE": (res, ""),
               "CC_IW_SIZE": (iw, ""), "CC_W_SIZE": (w, "")}  # fmt: skip
    replay = ("\n\n/* replay.c: q, v and tau of a spatial robot; two networks */\n#define CC_REPLAY_Q CC_NQ\n"
              "#define CC_REPLAY_QD CC_NV\n#define CC_REPLAY_TAU CC_NV\n#define CC_REPLAY_NETS CC_NSUB\n"
              "#define CC_REPLAY_NET(s) (ctrl.net[s])")  # fmt: skip
    (out / "capture_controller_config.h").write_text(_config_header(defines, fields, packed, replay))
    ref = ctrl.reference
    values = {name: ctrl._settings[off : off + size] for name, (off, size) in packed.items()}
    settings = ", ".join(f".{k} = " + (_c_array(v) if v.size > 1 else f"{v[0]:.17g}") for k, v in values.items())
    initialisers = {
        "c": _c_array(own.c), "ref": _c_array(ctrl.ref), "q_capture": _c_array(ctrl.q_capture),
        "settings": "{" + settings + "}", "M_X_frozen": _c_array(ctrl._frozen), "centres": _c_array(c.centres),
        "widths": _c_array(c.widths), "recurrence": f"{c.recurrence:.17g}", "Lambda": f"{c.Lambda:.17g}",
        "leakage": f"{c.leakage:.17g}", "max_norm": f"{c.max_weight_norm:.17g}",
        "tolerance": f"{c.rfnn_tolerance:.17g}", "use_rfnn": str(int(bool(ctrl.networks))),
        "X0": _c_array(ref.X0), "move": _c_array(ref.move), "move_t0": f"{ref.t0:.17g}", "move_T": f"{ref.T:.17g}",
        "period": f"{c.period:.17g}", "max_condition": f"{config.simulation.max_condition:.17g}",
        "chart_limit": f"{CHART_LIMIT:.17g}",
    }  # fmt: skip
    _write_values_and_replay(out, config, initialisers, run, rows, own.hash,
                             ["t", f"q[{nq}]", f"v[{nv}]", f"X[{nx}]", f"X_dot[{nx}]", f"tau[{nv}]"])  # fmt: skip


#: The hand-written kernels an export compiles (core/kernels/): the network, the reference and memberships.
EXPORTED_KERNELS = ("rfnn_lowrank.c", "controller_parts.c", "cc_kernels.h")  # and their one header


def _copy_sources(build: Path, out: Path) -> None:
    """The generated translation units of the controller's functions (``model_ctrl_*.c``)
    and the kernels of :data:`EXPORTED_KERNELS`."""
    for name in EXPORTED_KERNELS:
        shutil.copyfile(KERNELS / name, out / name)
    record = build / "sources.json"
    units = json.loads(record.read_text()).get("controller_units", []) if record.is_file() else []
    if not units:
        raise ConfigError(f"export-controller: no generated sources in {build} (run `capture-ctrl generate`)")
    for u in units:
        shutil.copyfile(build / u, out / u)
