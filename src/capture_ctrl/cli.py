"""Command line: ``capture-ctrl {generate,simulate,compare,plot,report,config}``.

Exit codes: 0 success; 1 a run stopped (its partial result is saved, marked incomplete);
2 a user error (bad config, bad option, existing output without ``--force``, an output
that cannot be written, missing compiler), reported on one line of stderr (``-v`` adds
the traceback); 130 / 143 interrupted by SIGINT / SIGTERM (a simulation's partial result
is saved, marked incomplete).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
import traceback
from pathlib import Path

from ._version import __version__
from .errors import CampaignIncomplete, CaptureCtrlError, CodegenError, ConfigError, Interrupted, SimulationError
from .examples import catalogue, example_path, resolve
from .kinds import controller_names
from .names import BUILD_LOG, COMPARED, CONTROLLERS, LOOPS, RESULT_FORMATS
from .presets import PRESETS, SCENARIOS


def _progress(args) -> bool:
    return not args.quiet and sys.stderr.isatty()


def _say(line: str) -> None:
    """A progress line on standard error (a terminal or a log)."""
    print(line, file=sys.stderr, flush=True)


def _output_file(path, force: bool) -> Path:
    """:func:`capture_ctrl.io.check_output_file` (imported when a command writes)."""
    from .io import check_output_file

    return check_output_file(path, force)


def _config(args):
    from .config import load_config

    cfg = load_config(args.config, getattr(args, "set", None) or ())
    if getattr(args, "scenario", None):
        cfg = cfg.with_scenario(args.scenario)
    changes: dict = {}
    if getattr(args, "controller", None):
        changes.setdefault("controller", {})["name"] = args.controller
    if getattr(args, "no_control", False):
        changes.setdefault("controller", {})["name"] = "none"
    if getattr(args, "t_end", None) is not None:
        changes.setdefault("simulation", {})["t_end"] = args.t_end
    return cfg.with_changes(changes) if changes else cfg


def cmd_generate(args) -> int:
    from capture_ctrl_codegen import ensure_built

    from .robot import Robot

    t = time.perf_counter()
    st = Robot.from_toml(resolve(args.robot, ("robot", "config"))).structure if args.robot else None
    kw = {"structure": st} if st else {}
    ensure_built(args.out, force=args.force, log=(lambda m: None) if args.quiet else print, **kw)
    if not args.quiet:
        print(f"total {time.perf_counter() - t:.2f} s")
    return 0


def _save(result, outputs: list[Path], args) -> None:
    if len(result.t) == 0:  # stopped before its first sample (its error line follows): no empty file
        return
    for p in outputs:
        result.save(p, force=True)  # checked before the run
    if not args.quiet:
        print(f"wrote {', '.join(map(str, outputs))} ({len(result.t)} samples, {result.status})")


def cmd_simulate(args) -> int:
    from .results import result_format
    from .simulate import simulate

    cfg = _config(args)
    out = Path(args.out)
    outputs = [out] + ([out.with_suffix(".csv")] if args.csv else [])
    for p in outputs:
        result_format(p)  # a format that exists, before any work
        _output_file(p, args.force)
    plan = None
    if args.plan is not None:
        from .plan import CapturePlan

        plan = CapturePlan.load(args.plan)
    try:
        result = simulate(cfg, progress=_progress(args), check=False, loop=args.loop, plan=plan)
    except Interrupted as exc:
        if exc.result is not None:
            _save(exc.result, outputs, args)
        raise
    _save(result, outputs, args)
    if not result.success:
        raise SimulationError(result.message, result)
    if not args.quiet and result.meta.get("dimension") != 3:
        X = result.X[-1]
        print(f"X(t = {result.t[-1]:g} s) = [{', '.join(f'{v:.6g}' for v in X)}]  (m, m, rad, m, m, rad)")
    elif not args.quiet:
        print(result.summary())
    return 0


def cmd_compare(args) -> int:
    cfg = _config(args)
    names = args.controllers.split(",") if args.controllers else list(COMPARED)
    for n in names:
        if n not in controller_names():
            raise CaptureCtrlError(f"--controllers: unknown controller {n!r}, known: {', '.join(controller_names())}")
    out = Path(args.out_dir)
    from .compare import compare, outputs

    for p in outputs(out, names):  # every file it would replace, before any run
        if p.exists() and not args.force:
            raise CaptureCtrlError(f"output file {p} exists; pass --force to overwrite it")
    if not args.quiet:
        print(f"scenario {cfg.name}: {len(names)} controllers, t_end = {cfg.simulation.t_end:g} s")
    _, rows = compare(cfg, names, out, _progress(args), force=args.force, quiet=args.quiet)
    if not args.quiet:
        print(summary_table(rows))
        print(f"wrote {out / 'metrics.csv'}, {out / 'metrics.md'} (every column) and {out / 'runs'}/")
    stopped = [r["controller"] for r in rows if r.get("status") == "incomplete"]
    if stopped:  # the partial runs are kept; the exit code says they are partial
        print(f"error: runs stopped before t_end: {', '.join(stopped)} (partial results kept)", file=sys.stderr)
        return 1
    return 0


def summary_table(rows: list[dict]) -> str:
    """The compare summary in at most 100 columns: worst RMS error of the base and of the
    load, settling, largest final error, peak input, effort (every metric is in the files).

    Parameters
    ----------
    rows : list of dict
        The rows of :func:`capture_ctrl.compare.compare`.
    """
    head = f"{'controller':22s} {'status':10s} {'rms base':>9s} {'rms load':>9s} {'settle':>7s} {'final':>9s} " \
           f"{'peak tau':>9s} {'restored':>8s}"  # fmt: skip
    lines = [head, "-" * len(head)]
    for r in rows:
        if not isinstance(r.get("rms_base"), float) or r["rms_base"] != r["rms_base"]:
            lines.append(f"{r['controller']:22s} {str(r['status'])[:76]}")
            continue
        peak = max(v for k, v in r.items() if k.startswith("peak_"))
        lines.append(f"{r['controller']:22s} {r['status']:10s} {r['rms_base']:9.3g} {r['rms_load']:9.3g} "
                     f"{r['settling_time_s']:7.3g} {r['final_max']:9.2e} {peak:9.3g} "
                     f"{str(r.get('restored', '')):>8s}")  # fmt: skip
    return "\n".join(lines)


def cmd_plot(args) -> int:
    from .plotting import plot_all, plot_run

    if args.run:  # one simulate output, or a plan
        run = Path(args.run)
        out = Path(args.out or args.out_dir or run.with_name(run.stem + "_figures"))
        plan = _plan_or_none(run)
        if plan is not None:
            from .plotting import plot_plan

            written = plot_plan(plan, out)
        else:
            written = plot_run(run, out, gif=not args.no_gif, say=None if args.quiet else _say)
    else:
        written = plot_all(Path(args.results), Path(args.out_dir) if args.out_dir else None, gif=not args.no_gif,
                           progress=_progress(args))  # fmt: skip
    if not args.quiet:
        print(f"wrote {len(written)} files to {written[0].parent if written else args.out_dir}")
    return 0


def _window(text: str) -> tuple[float, float]:
    try:
        t0, t1 = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be T0,T1 in seconds, got {text!r}") from None
    return t0, t1


def cmd_identify(args) -> int:
    import json

    from .io import atomic_write
    from .simulate import identify

    cfg = _config(args)
    out = _output_file(args.out, args.force)
    _, record = identify(cfg, args.window)
    atomic_write(out, json.dumps(record, indent=1) + "\n")
    if not args.quiet:
        est, std, tr = record["estimate"], record["std"], record["truth"]
        for k in est:  # mass, c from the primary grip, central inertia
            print(f"{k:4s} = {est[k]:.6g} +- {3 * std[k]:.3g} (3 sigma)   truth {tr[k]:.6g}")
        print(f"condition number {record['condition']:.3g}, {record['samples']} samples; wrote {out}")
    return 0


def cmd_plan(args) -> int:
    from .plan import plan_capture

    cfg = _config(args)
    out = _output_file(args.out, args.force)
    plan = plan_capture(cfg)
    plan.save(out)
    if not args.quiet:
        print(plan.summary())
        print(f"wrote {out}")
    return 0


def cmd_export_controller(args) -> int:
    from .export import export_controller

    try:
        info = export_controller(_config(args), args.out, args.max_rank, args.force,
                                 args.allow_saturated)  # fmt: skip
    except Interrupted as exc:
        exc.result = None  # nothing of the export is kept
        raise
    if not args.quiet:
        net = info["rfnn"] or {}
        extra = f", network bound {net['err_bound_rel']:.3g} of max |W^T Phi|" if "err_bound_rel" in net else ""
        print(f"wrote {args.out}: {info['controller']} on {info['structure']}, replay of {info['steps']} steps{extra}; "
              f"check it with: make -C {args.out} check")  # fmt: skip
    return 0


def _plan_or_none(path):
    """The plan in ``path`` (of `capture-ctrl plan`), or None for any other file."""
    from .plan import CapturePlan

    try:
        return CapturePlan.load(path)
    except ConfigError:
        return None


def cmd_show(args) -> int:
    from .results import SimResult

    plan = _plan_or_none(args.run)
    print(plan.summary() if plan is not None else SimResult.load(args.run).summary())
    return 0


def _inertia_arg(text: str) -> list[float]:
    """``IXX,IYY,IZZ`` or six numbers, for --base-inertia."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be 3 or 6 numbers separated by commas, got {text!r}") from None
    if len(values) not in (3, 6):
        raise argparse.ArgumentTypeError(f"must be 3 or 6 numbers separated by commas, got {text!r}")
    return values + [0.0] * (6 - len(values))


def cmd_robot_show(args) -> int:
    from .robot import Robot

    print(Robot.from_toml(resolve(args.robot, ("robot", "config"))).summary())
    return 0


def cmd_view(args) -> int:
    from .results import SimResult
    from .view import view

    out = Path(args.out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise CaptureCtrlError(f"--out {out}: the page is HTML; give a file name ending in .html")
    _output_file(out, args.force)
    run = SimResult.load(args.run)
    view(run).save(out)
    if not args.quiet:
        print(f"wrote {out} ({len(run.t)} samples of {run.t[-1]:g} s; open it in a browser, offline)")
    return 0


def cmd_report(args) -> int:
    from .report import write_report

    md, html = write_report(Path(args.results))
    if not args.quiet:
        print(f"wrote {md} and {html}")
    return 0


def cmd_sweep(args) -> int:
    from .campaign import Scheduler
    from .sweep import load_sweep, plot_sweep, run_sweep

    spec = load_sweep(resolve(args.config, ("sweep",)))
    if args.plan:
        from .sweep import with_plan

        spec = with_plan(spec, args.plan)
    out = Path(args.out)
    scheduler = None
    if args.scheduler:
        scheduler = Scheduler.from_files(args.scheduler, args.tls_ca_file, args.tls_cert, args.tls_key, args.insecure)
    elif args.tls_ca_file or args.tls_cert or args.tls_key or args.insecure:
        raise CaptureCtrlError("--tls-ca-file, --tls-cert, --tls-key and --insecure go with --scheduler")
    if not args.quiet:
        where = args.scheduler or f"a LocalCluster of {args.workers or 'all'} workers"
        plan = f" x {len(spec.captures)} captures (planned, waiting)" if spec.plan else ""
        print(f"sweep {args.config}: {spec.runs} samples x {len(spec.controllers)} controllers{plan} on {where}")
    progress = False if args.quiet else "bar" if sys.stderr.isatty() else "lines"  # lines: what a log keeps
    counts = run_sweep(spec, out, scheduler=scheduler, n_workers=args.workers, progress=progress)
    figs = plot_sweep(out)
    if not args.quiet:
        print(
            f"{counts['computed']} computed, {counts['reused']} reused from {out / 'runs'}, "
            f"{counts['complete']}/{counts['total']} finished, {counts['restored']} restored the pose; "
            f"wrote {counts['table']} and {', '.join(map(str, figs))}"
        )
        for c, rate in counts["rates"].items():
            print(f"  {c}: restored {rate}")
        for c, st in counts["captures"].items():
            print(f"  {c}: captured {st['captured']}; impulse [N s] {st['impulse']}")
    return 0


def cmd_robot(args) -> int:
    """``robot import``: a URDF file (and what it does not hold, from --with) as a description."""
    from .config import load_config
    from .io import read_toml, toml_value
    from .robot import Robot

    path = _output_file(args.out, args.force)
    hands: dict[str, str] = {}
    for h in args.hand:
        name, sep, link = h.partition("=")
        if not sep or not name or not link:
            raise CaptureCtrlError(f"--hand {h!r} must be NAME=LINK (the arm's name and its hand link)")
        if name in hands:
            raise CaptureCtrlError(f"--hand: arm {name!r} is named twice ({name}={hands[name]}, {h}); each arm once")
        hands[name] = link
    extra = read_toml(args.with_) if args.with_ else {}
    unknown = set(extra) - {"target", "grips", "capture", "simulation", "base"}
    if unknown:
        raise CaptureCtrlError(f"--with {args.with_}: unknown table [{sorted(unknown)[0]}] (target, grips, base, "
                               "capture, simulation)")  # fmt: skip
    bus = extra.get("base")
    if (args.base_mass is None) != (args.base_inertia is None):
        raise CaptureCtrlError("--base-mass and --base-inertia go together (the bus a lone arm is mounted on)")
    if args.base_mass is not None:
        if bus is not None:
            raise CaptureCtrlError(f"--base-mass: the --with file {args.with_} has a [base] too; give one of them")
        bus = {"mass": args.base_mass, "inertia": args.base_inertia}
    lock: dict[str, float] = {}
    for item in args.lock or []:
        name, sep, value = item.partition("=")
        try:
            lock[name] = float(value) if sep and name else math.nan
        except ValueError:
            lock[name] = math.nan
        if not math.isfinite(lock[name]):
            raise CaptureCtrlError(f"--lock {item!r} must be JOINT=VALUE with a finite value [rad or m]")
    urdf = resolve(args.urdf, ("urdf",))
    robot = Robot.from_urdf(urdf, args.base, hands, extra.get("target"), extra.get("grips"), lock, bus)
    head = f"{Path(urdf).name} imported by capture-ctrl robot import (base {args.base!r})"
    text = "# " + "".join(c if c.isprintable() else "?" for c in head) + "\n" + robot.toml()
    for table in ("capture", "simulation"):
        if table in extra:
            text += f"\n[{table}]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in extra[table].items())
    _check_reads_back(text, path, lambda p: load_config(str(p)) if "capture" in extra else Robot.from_toml(p))
    from capture_ctrl_core.fsutil import atomic_write

    atomic_write(path, text)  # an existing file is replaced only by one that reads back
    if not args.quiet:
        print(f"wrote {path} ({robot.structure.slug}: {len(robot.joint_names)} joints, arms "
              f"{', '.join(a.name for a in robot.arms)})")  # fmt: skip
    return 0


def _check_reads_back(text: str, path: Path, read) -> None:
    """Refuse ``text`` unless ``read`` accepts it as the file ``path`` (tried in a scratch
    folder under the same name, so an existing ``path`` is never touched by a bad import)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        scratch = Path(d) / path.name
        scratch.write_text(text)
        try:
            read(scratch)
        except CaptureCtrlError as exc:
            raise ConfigError(str(exc).replace(str(scratch), str(path))) from None


def cmd_examples(args) -> int:
    """The shipped examples: name, kind, what each shows, and its file."""
    docs = {**{k: v["doc"] for k, v in SCENARIOS.items()}, **{k: v["doc"] for k, v in PRESETS.items()}}
    rows = []
    for name, ex in catalogue().items():
        doc = docs.get(name, ex.doc)
        rows.append((name, ex.kind, doc.split(". ")[0].rstrip(".") + ".", ex.path))
    width = max(len(r[0]) for r in rows)
    for name, kind, doc, path in rows:
        print(f"{name:<{width}}  {kind:<6}  {doc}" + (f"\n{'':<{width}}          {path}" if args.paths else ""))
    if not args.quiet:
        print(
            "\nuse a name wherever a file is asked: capture-ctrl simulate --config redundant; "
            "capture-ctrl sweep --config sweep; capture-ctrl config init my.toml --robot asymmetric"
        )
    return 0


def cmd_config(args) -> int:
    from .config import load_config

    cfg = _config(args) if args.action == "show" else load_config(args.preset)
    if args.action == "show":
        import tempfile

        from .config import config_layers

        sources = config_layers(args.config, args.set or ())[1]
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / "c.toml"
            cfg.to_toml(p)
            sys.stdout.write(_with_sources(p.read_text(), sources))
        return 0
    path = _output_file(args.path, args.force)
    if args.sweep:  # the shipped spec, annotated
        from capture_ctrl_core.fsutil import atomic_write

        spec = example_path("sweep")
        assert spec is not None  # shipped with the package
        atomic_write(path, spec.read_text())
        if not args.quiet:
            print(f"wrote {path} (the sweep spec; run it with capture-ctrl sweep --config {path})")
        return 0
    if args.robot:
        # the full annotated config for a robot description, on the preset's settings
        args.robot = resolve(args.robot, ("robot", "config"))
        import dataclasses

        from .capture import capture_pose
        from .robot import Robot

        data = __import__("capture_ctrl.io", fromlist=["read_toml"]).read_toml(args.robot)
        robot = Robot.from_toml(args.robot)
        changes = {"capture": {k: v for k, v in data.get("capture", {}).items()}} if "capture" in data else {}
        cfg = dataclasses.replace(cfg, robot=robot, flat_keys=False, name=Path(args.robot).stem).with_changes(changes)
        capture_pose(cfg.robot, cfg.capture)  # the pose must be reachable before it is written
    cfg.to_toml(path)
    if not args.quiet:
        print(f"wrote {path} (preset {args.preset}{f', robot {args.robot}' if args.robot else ''})")
    return 0


def _with_sources(text: str, sources: dict[str, str]) -> str:
    """``config show``'s TOML with each value's source (``from ...``) in its comment."""
    import re

    out, table = [], ""
    for line in text.splitlines():
        head = re.match(r"^\[(\w+)\]\s*$", line)
        table = head[1] if head else table
        key = re.match(r"^(\w+) = ", line)
        where = sources.get(f"{table}.{key[1]}") if key else None
        if where:
            line += f"; from {where}" if "  # " in line else f"  # from {where}"
        out.append(line)
    return "\n".join(out) + "\n"


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {n}")
    return n


def _finite_positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return v


def _on_sigterm(signum, frame):
    raise Interrupted(signum)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit 2), like every other user error here."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


class _Version(argparse.Action):
    """``--version``: what a bug report needs (no SciPy, CasADi or SymPy is imported)."""

    def __call__(self, parser, namespace, values, option_string=None):
        from capture_ctrl_codegen import find_compiler
        from capture_ctrl_core import default_cache_dir
        from capture_ctrl_core.errors import CodegenError
        from capture_ctrl_core.manifest import build_key

        try:
            cc = find_compiler()
        except CodegenError:
            cc = "none found (a valid cache is used without one)"
        cache = default_cache_dir()
        print(f"capture_ctrl {__version__}\ncache: {cache.parent} (CAPTURE_CTRL_CACHE overrides)\n"
              f"library key of the paper's robot: {build_key().digest[:12]}\ncompiler: {cc}")  # fmt: skip
        parser.exit()


def _configure_logging(verbose: int) -> None:
    """Log lines on stderr (``-v``: INFO, ``-vv``: DEBUG); the build's stage lines as
    ``build: ...``, not as warnings. (logging is imported here: ``--help`` needs none.)"""
    import logging

    class BuildLines(logging.Formatter):
        def format(self, record: logging.LogRecord) -> str:
            if record.name == BUILD_LOG:
                return f"build: {record.getMessage()}"
            return super().format(record)

    logging.basicConfig(level=logging.WARNING - 10 * min(verbose, 2), format="%(levelname)s %(name)s: %(message)s")
    for handler in logging.getLogger().handlers:
        handler.setFormatter(BuildLines("%(levelname)s %(name)s: %(message)s"))


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="capture-ctrl",
        description="Dynamics and control of a dual-arm space robot after capturing a spinning target "
        "(Cheng & Chen, IEEE/CAA JAS 2020).",
    )
    ap.add_argument("--version", action=_Version, nargs=0, help="the version, the build cache, the library key "
                    "and the C compiler")  # fmt: skip
    # -v and -q work before and after the subcommand: the subcommands' copies leave the
    # main parser's value alone unless given.
    ap.add_argument("-v", "--verbose", action="count", default=0, help="more logging; tracebacks on errors")
    ap.add_argument("-q", "--quiet", action="store_true", default=False, help="no progress bars or summaries")
    common = _Parser(add_help=False)
    common.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    common.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    cfg_help = (f"TOML file, preset ({', '.join(PRESETS)}) or example's name (capture-ctrl examples); default: the "
                "'corrected' preset")  # fmt: skip
    set_help = (
        "change one value on top of --config, typed and checked like the file (load.m_l=80, "
        "controller.name=pd); repeatable"
    )
    scn_help = f"uncertainty scenario(s) on top of --config: {', '.join(SCENARIOS)}; combine with '+'"

    p = sub.add_parser("generate", parents=[common], help="derive, generate C and compile the dynamics (cached)")
    p.add_argument("--out", type=Path, default=None, help="build directory (default: generated/<structure>)")
    p.add_argument("--robot", default=None, help="a robot description or config (TOML) or an example's name; "
                   "default: the paper's robot")  # fmt: skip
    p.add_argument("--force", action="store_true", help="rebuild even if the cached build is valid")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("simulate", parents=[common], help="run the capture scenario")
    p.add_argument("--config", default=None, help=cfg_help)
    p.add_argument("--set", action="append", default=None, metavar="TABLE.KEY=VALUE", help=set_help)
    p.add_argument("--scenario", default=None, help=scn_help)
    p.add_argument("--controller", default=None, help=f"override controller.name ({', '.join(CONTROLLERS)})")
    p.add_argument("--t-end", type=_finite_positive, default=None, help="override simulation.t_end [s]")
    p.add_argument("--no-control", action="store_true", help="free motion only (controller none)")
    p.add_argument("--loop", choices=LOOPS, default=None, help="compiled: plant, sensor, built-in controller and "
                   "recorder in compiled code where they apply; python: the reference loop, the same trajectory "
                   "(default: $CAPTURE_CTRL_LOOP, else compiled)")  # fmt: skip
    p.add_argument("--out", default="run.npz", help="result file: .npz, .nc (netCDF, CF conventions) or .csv "
                   "(default: %(default)s)")  # fmt: skip
    p.add_argument("--csv", action="store_true", help="also write the result as CSV beside --out")
    p.add_argument("--plan", default=None, metavar="PLAN.npz", help="capture as planned (a file of capture-ctrl "
                   "plan): its approach on the plant, the contact and the impact, then the run (t < 0 over the "
                   "approach)")  # fmt: skip
    p.add_argument("--force", action="store_true", help="overwrite existing output")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("compare", parents=[common], help="run several controllers on one scenario, metrics table")
    p.add_argument("--config", default=None, help=cfg_help)
    p.add_argument("--set", action="append", default=None, metavar="TABLE.KEY=VALUE", help=set_help)
    p.add_argument("--scenario", default=None, help=scn_help)
    p.add_argument("--controllers", default=None, help=f"comma list (default: {','.join(COMPARED)})")
    p.add_argument("--t-end", type=_finite_positive, default=None, help="override simulation.t_end [s]")
    p.add_argument("--out-dir", default="results", help="output folder (default: %(default)s)")
    p.add_argument("--force", action="store_true", help="overwrite existing output")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("sweep", parents=[common], help="Monte Carlo campaign on Dask (resumable)")
    p.add_argument("--config", required=True, help="sweep TOML, or 'sweep' for the shipped spec (capture-ctrl "
                   "config init my.toml --sweep writes it)")  # fmt: skip
    p.add_argument("--out", required=True, help="output folder (runs/, table.csv, summary.png); reruns resume")
    p.add_argument("--plan", default=None, metavar="PLAN.npz", help="capture each sample as this plan (capture-ctrl "
                   "plan, for the sweep's base) says and waiting, and compare them (captures.md); sweep.plan in the "
                   "file")  # fmt: skip
    p.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (default: a LocalCluster): "
                   "tcp:// on this machine, tls:// with the --tls-* files elsewhere")  # fmt: skip
    p.add_argument("--tls-ca-file", default=None, help="certificate authority of a tls:// scheduler (PEM)")
    p.add_argument("--tls-cert", default=None, help="this client's certificate for a tls:// scheduler (PEM)")
    p.add_argument("--tls-key", default=None, help="the key of --tls-cert (PEM)")
    p.add_argument("--insecure", action="store_true", help="allow a plain tcp:// scheduler on another host (anyone "
                   "who reaches it can run code on its workers)")  # fmt: skip
    p.add_argument("--workers", type=_positive_int, default=None, help="LocalCluster workers (default: one per core)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("plot", parents=[common], help="figures (PNG, SVG, GIF) of one run, or of a compare folder")
    p.add_argument("run", nargs="?", default=None, help=f"a result file of simulate ({', '.join(RESULT_FORMATS)}), or "
                   "a plan of `capture-ctrl plan`")  # fmt: skip
    p.add_argument("--out", default=None, help="figure folder for RUN (default: RUN_figures/ beside it)")
    p.add_argument("--results", default="results", help="folder written by compare (default: %(default)s)")
    p.add_argument("--out-dir", default=None, help="figure folder (default: RESULTS/figures)")
    p.add_argument("--no-gif", action="store_true", help="skip the animation")
    p.set_defaults(func=cmd_plot)

    what = "identify the target's mass, inertia and mass centre from the free motion after the capture"
    p = sub.add_parser("identify", parents=[common], help=what)
    p.add_argument("--config", default=None, help=cfg_help)
    p.add_argument("--set", action="append", default=None, metavar="TABLE.KEY=VALUE", help=set_help)
    p.add_argument("--scenario", default=None, help=scn_help)
    p.add_argument("--window", type=_window, default=None, help="T0,T1 [s] within the free motion (default: 0,t_on)")
    p.add_argument("--out", required=True, help="JSON file of the estimate")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.set_defaults(func=cmd_identify)

    what = "plan the capture: the approach's joint torques and the capture time for a soft grip (IPOPT)"
    p = sub.add_parser("plan", parents=[common], help=what)
    p.add_argument("--config", default=None, help=cfg_help)
    p.add_argument("--set", action="append", default=None, metavar="TABLE.KEY=VALUE", help=set_help)
    p.add_argument("--scenario", default=None, help=scn_help)
    p.add_argument("--out", required=True, help="the plan (.npz)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("export-controller", parents=[common], help="the controller as a standalone C library, with a "
                       "replay check (make -C DIR check)")  # fmt: skip
    p.add_argument("--out", required=True, type=Path, help="folder to write")
    p.add_argument("--config", default=None, help=cfg_help)
    p.add_argument("--set", action="append", default=None, metavar="TABLE.KEY=VALUE", help=set_help)
    p.add_argument("--scenario", default=None, help=scn_help)
    p.add_argument("--controller", default=None, help=f"override controller.name ({', '.join(CONTROLLERS)})")
    p.add_argument("--t-end", type=_finite_positive, default=None, help="override simulation.t_end of the recorded "
                   "run [s]")  # fmt: skip
    p.add_argument("--max-rank", type=int, default=None, help="basis capacity of the exported network (fixed memory; "
                   "default: the recorded run's peak ranks x 1.25 + 8, measured by a first run)")  # fmt: skip
    p.add_argument("--force", action="store_true", help="replace an earlier export in that folder")
    p.add_argument("--allow-saturated", action="store_true", help="export even when the recorded run's network "
                   "saturated (its certified bound exceeded the tolerance)")  # fmt: skip
    p.set_defaults(func=cmd_export_controller)

    p = sub.add_parser("show", parents=[common], help="a short summary of one run (or of a plan)")
    p.add_argument("run", help=f"a result file of simulate ({', '.join(RESULT_FORMATS)})")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("view", parents=[common], help="one run in 3D in the browser: a self-contained HTML page")
    p.add_argument("run", help=f"a result file of simulate ({', '.join(RESULT_FORMATS)})")
    p.add_argument("--out", required=True, help="the page to write (.html)")
    p.add_argument("--force", action="store_true", help="overwrite existing output")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("report", parents=[common], help="results/report.md and report.html")
    p.add_argument("--results", default="results", help="folder written by compare and plot (default: %(default)s)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("robot", parents=[common], help="robot descriptions: import a URDF file, show one")
    rsub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    s = rsub.add_parser("import", parents=[common], help="a spatial robot description (TOML) from a URDF file")
    s.add_argument("urdf", help="the URDF file")
    s.add_argument("--base", required=True, help="the free-flying base's link")
    s.add_argument("--hand", action="append", required=True, help="NAME=LINK: an arm and its hand link (repeat)")
    s.add_argument(
        "--lock",
        action="append",
        default=None,
        metavar="JOINT=VALUE",
        help="fix a joint at a value [rad or m] (repeat); joints on no arm's path are locked at 0 anyway",
    )
    s.add_argument("--with", dest="with_", default=None, help="TOML with [target] (mass, inertia), [grips] (arm = "
                   "{xyz, rpy}), [base] (mass, inertia: a bus for a lone arm), [capture], [simulation]: what a URDF "
                   "does not hold")  # fmt: skip
    s.add_argument(
        "--base-mass",
        type=float,
        default=None,
        metavar="KG",
        help="a bus added to the base link (a lone arm): its mass [kg], its centre at the link's origin",
    )
    s.add_argument("--base-inertia", type=_inertia_arg, default=None, metavar="IXX,IYY,IZZ[,IXY,IXZ,IYZ]",
                   help="the bus's inertia about its centre, the base link's axes [kg m^2]")  # fmt: skip
    s.add_argument("--out", required=True, help="the description to write (TOML)")
    s.add_argument("--force", action="store_true", help="overwrite an existing file")
    s.set_defaults(func=cmd_robot)
    s = rsub.add_parser("show", parents=[common], help="a description's structure, bodies, joints, limits and "
                        "locked joints")  # fmt: skip
    s.add_argument("robot", help="a robot description or config (TOML), or an example's name")
    s.set_defaults(func=cmd_robot_show)

    p = sub.add_parser("examples", parents=[common], help="list the example robots, configs and sweep spec "
                       "that ship with the package")  # fmt: skip
    p.add_argument("--paths", action="store_true", help="also print each example's file")
    p.set_defaults(func=cmd_examples)

    p = sub.add_parser("config", parents=[common], help="show the effective configuration or write an annotated one")
    csub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    s = csub.add_parser("show", parents=[common], help="print the effective configuration as TOML")
    s.add_argument("--config", default=None, help=cfg_help)
    s.add_argument("--set", action="append", default=None, metavar="TABLE.KEY=VALUE", help=set_help)
    s.add_argument("--scenario", default=None, help=scn_help)
    s = csub.add_parser("init", parents=[common], help="write an annotated TOML of a preset or scenario")
    s.add_argument("path", help="file to write")
    s.add_argument("--preset", default="corrected", choices=list(PRESETS) + [n for n in SCENARIOS if n not in PRESETS],
                   help="preset or scenario (default: %(default)s)")  # fmt: skip
    s.add_argument("--robot", default=None, help="a robot description (TOML with [robot] and the [capture] pose) or "
                   "an example's name (capture-ctrl examples)")  # fmt: skip
    s.add_argument("--sweep", action="store_true", help="write the annotated sweep spec instead of a config")
    s.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.set_defaults(func=cmd_config)
    for name, parser in sub.choices.items():
        parser.epilog = "example:\n  " + "\n  ".join(HELP_EXAMPLES[name])
        parser.formatter_class = argparse.RawDescriptionHelpFormatter
    return ap


#: One or two command lines per subcommand, shown at the end of its --help.
HELP_EXAMPLES = {
    "generate": ["capture-ctrl generate --robot redundant"],
    "simulate": ["capture-ctrl simulate --out run.npz", "capture-ctrl simulate --config redundant --scenario noisy "
                 "--t-end 10 --out run.nc"],
    "compare": ["capture-ctrl compare --out-dir results  # then: capture-ctrl plot --results results"],
    "sweep": ["capture-ctrl sweep --config sweep --out results/sweep --workers 2"],
    "plot": ["capture-ctrl plot run.npz", "capture-ctrl plot --results results --no-gif"],
    "identify": ["capture-ctrl identify --scenario noisy --out estimate.json"],
    "plan": ["capture-ctrl plan --out plan.npz", "capture-ctrl plan --set plan.w_soft=1e3 --out plan.npz"],
    "export-controller": ["capture-ctrl export-controller --out ctrl && make -C ctrl check"],
    "show": ["capture-ctrl show run.npz"],
    "view": ["capture-ctrl view run.npz --out run.html"],
    "report": ["capture-ctrl compare --out-dir results && capture-ctrl plot --results results && "
               "capture-ctrl report --results results"],
    "examples": ["capture-ctrl examples --paths"],
    "robot": ["capture-ctrl robot import arm.urdf --base bus --hand left=left_tool --with extra.toml --out robot.toml",
              "capture-ctrl robot show robot.toml"],
    "config": ["capture-ctrl config show --config noisy", "capture-ctrl config init my.toml --robot asymmetric"],
}  # fmt: skip


def _reader_left() -> int:
    """The reader of stdout left (a pipe into ``head``): no traceback, nothing more written."""
    import os

    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a one-line usage error
        return int(exc.code or 0)
    except BrokenPipeError:  # `capture-ctrl --version | head -1`
        return _reader_left()
    _configure_logging(args.verbose)
    try:  # SIGTERM unwinds like SIGINT: partial results are kept, temporaries removed
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread
        previous = None
    try:
        return args.func(args)
    except SimulationError as exc:
        if args.verbose:
            traceback.print_exc()
        print(f"error: run stopped: {exc}", file=sys.stderr)
        return 1
    except CampaignIncomplete as exc:
        if args.verbose:
            traceback.print_exc()
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    except (CaptureCtrlError, CodegenError) as exc:
        if args.verbose:
            traceback.print_exc()
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `capture-ctrl examples | head`
        return _reader_left()
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        kept = " (partial result saved)" if getattr(exc, "result", None) is not None else ""
        print(f"interrupted by {signal.Signals(signum).name}{kept}", file=sys.stderr)
        return 128 + signum
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
