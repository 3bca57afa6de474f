"""Monte Carlo capture campaigns on Dask: sample scenarios, run them, keep every result.

A sweep file (TOML)::

    [sweep]
    base = "corrected"            # preset, scenario ("unknown-target+disturbed") or TOML path
    runs = 40                     # samples; each is run with every controller
    seed = 1
    controllers = ["rfnn-hinf", "no-compensation"]
    t_end = 20.0                  # optional override of simulation.t_end [s]

    [distributions]               # "table.key" = {dist, ..., mode}
    "load.m_l" = {dist = "uniform", low = 0.5, high = 2.0, mode = "factor"}
    "capture.th_l_dot" = {dist = "normal", mean = -0.3, std = 0.1}
    "controller.model_scale" = {dist = "uniform", low = 0.6, high = 1.0}
    "capture.elbow.left" = {dist = "choice", values = ["outward", "inward"]}

``mode = "factor"`` multiplies the base value, ``"value"`` (default) replaces it;
vector keys (K_p, bias, ...) take a scalar for every entry. Sampling uses one seeded
generator in run order, so a sweep is reproducible and resumable.

No lost work: each finished run is written to ``OUT/runs/<id>.json`` (atomically)
as soon as it returns; ``OUT/table.csv`` is rebuilt from those files, also atomically,
so it is consistent after a crash; a rerun computes only the missing runs. A failing or
diverging run is recorded with its status and error and does not stop the others.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .campaign import Scheduler, library_files, probe_scheduler, run_campaign
from .config import ALIASES, Config, load_config, schema
from .errors import CaptureCtrlError, ConfigError, suggest
from .io import atomic_path, check_output_folder, read_toml
from .kinds import controller_names, user_kinds
from .metrics import RESTORED_ERROR, format_cell

__all__ = [
    "Spread",
    "SweepSpec",
    "capture_stats",
    "impact_metrics",
    "load_sweep",
    "run_sweep",
    "sample_configs",
    "with_plan",
]

log = logging.getLogger(__name__)
DISTS = ("uniform", "normal", "loguniform", "choice")
MAX_RUNS = 100_000  # samples of one campaign; each is a config in memory before anything runs


@dataclass(frozen=True)
class Distribution:
    key: str  # "table.key"
    dist: str
    args: dict
    mode: str = "value"

    def sample(self, rng: np.random.Generator):
        a = self.args
        if self.dist == "uniform":
            return float(rng.uniform(a["low"], a["high"]))
        if self.dist == "loguniform":
            return float(math.exp(rng.uniform(math.log(a["low"]), math.log(a["high"]))))
        if self.dist == "normal":
            return float(rng.normal(a["mean"], a["std"]))
        values = a["values"]
        return values[int(rng.integers(len(values)))]


@dataclass(frozen=True)
class SweepSpec:
    base: str
    runs: int
    seed: int
    controllers: tuple[str, ...]
    distributions: tuple[Distribution, ...]
    t_end: float | None = None
    plan: str | None = None  # a plan file (capture-ctrl plan): each sample is captured as planned and waiting
    plan_digest: str | None = None  # SHA-256 of that file: a changed plan recomputes its runs

    @property
    def captures(self) -> tuple[str | None, ...]:
        """How each sample is captured: planned and waiting (with a plan), else as the paper."""
        return ("planned", "waiting") if self.plan else (None,)


_REQUIRED_ARGS = {"uniform": ("low", "high"), "loguniform": ("low", "high"), "normal": ("mean", "std"),
                  "choice": ("values",)}  # fmt: skip


def _number(where: str, key: str, name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where}: distributions.{key}.{name} must be a number, got {v!r}")
    try:
        x = float(v)
    except OverflowError:
        raise ConfigError(f"{where}: distributions.{key}.{name} must be a finite number, got a huge integer") from None
    if not math.isfinite(x):
        raise ConfigError(f"{where}: distributions.{key}.{name} must be finite, got {x}")
    return x


def _check_args(where: str, key: str, dist: str, args: dict) -> dict:
    """The arguments of one distribution, checked: known names, numbers, ranges."""
    allowed = _REQUIRED_ARGS[dist]
    for a in args:
        if a not in allowed:
            raise ConfigError(f"{where}: distributions.{key} ({dist}) has unknown key {a!r}{suggest(a, allowed)}; "
                              f"it takes {', '.join(allowed)}, dist and mode")  # fmt: skip
    missing = [a for a in allowed if a not in args]
    if missing:
        raise ConfigError(f"{where}: distributions.{key} ({dist}) is missing {', '.join(missing)}")
    if dist == "choice":
        values = args["values"]
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}: distributions.{key}.values must be a non-empty list, got {values!r}")
        return {"values": values}
    out = {a: _number(where, key, a, args[a]) for a in allowed}
    if dist == "normal" and out["std"] < 0:
        raise ConfigError(f"{where}: distributions.{key}.std must be >= 0, got {out['std']}")
    if dist in ("uniform", "loguniform") and out["low"] > out["high"]:
        raise ConfigError(f"{where}: distributions.{key} needs low <= high, got low = {out['low']}, "
                          f"high = {out['high']}")  # fmt: skip
    if dist == "loguniform" and out["low"] <= 0:
        raise ConfigError(f"{where}: distributions.{key} (loguniform) needs low > 0, got {out['low']}")
    return out


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file.

    Parameters
    ----------
    path : path
        A sweep TOML file.
    """
    data = read_toml(path)
    where = str(path)
    for table in data:
        if table not in ("sweep", "distributions"):
            raise ConfigError(f"{where}: unknown table [{table}]{suggest(table, ['sweep', 'distributions'])}")
    sw = data.get("sweep")
    if not isinstance(sw, dict):
        raise ConfigError(f"{where}: missing table [sweep]")
    known = {"base", "runs", "seed", "controllers", "t_end", "plan"}
    for k in sw:
        if k not in known:
            raise ConfigError(f"{where}: unknown key sweep.{k}{suggest(k, known)}")
    runs, seed = sw.get("runs"), sw.get("seed", 1)
    if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= MAX_RUNS:
        raise ConfigError(f"{where}: sweep.runs must be an integer from 1 to {MAX_RUNS}, got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{where}: sweep.seed must be an integer >= 0, got {seed!r}")
    ctrls = sw.get("controllers", ["rfnn-hinf"])
    if not isinstance(ctrls, list) or not ctrls or any(c not in controller_names() for c in ctrls):
        raise ConfigError(
            f"{where}: sweep.controllers must be a non-empty list of {', '.join(controller_names())}, got {ctrls!r}"
        )
    if len(set(ctrls)) != len(ctrls):
        twice = sorted({c for c in ctrls if ctrls.count(c) > 1})
        raise ConfigError(f"{where}: sweep.controllers names {', '.join(twice)} more than once; each is run once")
    t_end = sw.get("t_end")
    if t_end is not None and (isinstance(t_end, bool) or not isinstance(t_end, (int, float)) or not t_end > 0):
        raise ConfigError(f"{where}: sweep.t_end must be > 0 [s], got {t_end!r}")
    keys = schema()
    dists = []
    for key, body in (data.get("distributions") or {}).items():
        table, name, _ = _target(key)
        if table not in keys or name not in keys[table]:
            flat = [f"{t}.{k}" for t, ks in keys.items() for k in ks]
            raise ConfigError(f"{where}: unknown parameter {key!r} in [distributions]{suggest(key, flat)}")
        if not isinstance(body, dict) or body.get("dist") not in DISTS:
            raise ConfigError(f"{where}: distributions.{key} needs dist = one of {', '.join(DISTS)}")
        args = _check_args(where, key, body["dist"], {k: v for k, v in body.items() if k not in ("dist", "mode")})
        mode = body.get("mode", "value")
        if mode not in ("value", "factor"):
            raise ConfigError(f"{where}: distributions.{key}.mode must be 'value' or 'factor', got {mode!r}")
        dists.append(Distribution(key, body["dist"], args, mode))
    base = sw.get("base", "corrected")
    if not isinstance(base, str):
        raise ConfigError(f"{where}: sweep.base must be a preset, a scenario or a TOML path, got {base!r}")
    plan, digest = _plan_file(where, sw.get("plan"), Path(where).parent)
    spec = SweepSpec(base, runs, seed, tuple(ctrls), tuple(dists), None if t_end is None else float(t_end), plan,
                     digest)  # fmt: skip
    if plan is not None:
        _plans(spec)  # of this robot: refused now, not on a worker
    for _, _, cfg in sample_configs(spec):  # every sample must make a valid config: fail now, not on a worker
        from .simulate import _check_budget
        from .simulate3d import check_budget

        check_budget(cfg) if getattr(cfg.robot, "dimension", 2) == 3 else _check_budget(cfg)
    return spec


def with_plan(spec: SweepSpec, path: str | Path) -> SweepSpec:
    """``spec`` with every sample captured as the plan in ``path`` says and waiting
    (``capture-ctrl sweep --plan``).

    Parameters
    ----------
    spec : SweepSpec
    path : path
        A plan file of ``capture-ctrl plan`` for the spec's base config.

    Raises
    ------
    ConfigError
        An unreadable file, not a plan, or a plan of another robot.
    """
    plan, digest = _plan_file("--plan", str(path), Path.cwd())
    out = dataclasses.replace(spec, plan=plan, plan_digest=digest)
    _plans(out)
    return out


def _plan_file(where: str, value: Any, folder: Path) -> tuple[str | None, str | None]:
    """``sweep.plan``: its path (relative to ``folder``) and its content's digest."""
    if value is None:
        return None, None
    if not isinstance(value, str):
        raise ConfigError(f"{where}: sweep.plan must be the path of a plan file (capture-ctrl plan), got {value!r}")
    path = Path(value) if Path(value).is_absolute() else folder / value
    try:
        return str(path.resolve()), hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise ConfigError(f"{where}: sweep.plan = {value!r}: cannot read {path} ({exc.strerror or exc})") from None


def _plans(spec: SweepSpec) -> dict[str | None, Any]:
    """Per capture, the plan a sample executes: the file's, or waiting at rest in the base
    config's capture pose (both made from the estimate, the base config; the samples are
    the truth)."""
    from .approach import check_plan
    from .plan import CapturePlan

    if spec.plan is None:
        return {None: None}
    base = _base(spec)
    planned = CapturePlan.load(spec.plan)
    check_plan(planned, base.robot)
    return {"planned": planned, "waiting": CapturePlan.at_rest(base)}


def _target(key: str) -> tuple[str, str, str | None]:
    """``(table, key, arm)`` of a distribution's key: ``table.key``, or a per-arm entry
    ``table.key.arm`` (or its paper spelling, ``capture.elbow_L`` for arm ``left``)."""
    table, _, rest = key.partition(".")
    name, _, arm = rest.partition(".")
    if (table, name) in ALIASES and not arm:
        name, arm = ALIASES[table, name]
    return table, name, arm or None


def spec_digest(spec: SweepSpec) -> str:
    """SHA-256 of the spec's content: a campaign folder belongs to one spec."""
    blob = json.dumps(dataclasses.asdict(spec), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def run_key(cfg: Config, controller: str, library_hash: str) -> str:
    """SHA-256 of what a run's result depends on: its config, its controller, the library."""
    blob = json.dumps({"config": cfg.as_tables(), "controller": controller, "library": library_hash}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def _base(spec: SweepSpec) -> Config:
    cfg = load_config(spec.base)
    if spec.t_end is not None:
        cfg = cfg.with_changes({"simulation": {"t_end": spec.t_end}})
    return cfg


def sample_configs(spec: SweepSpec) -> list[tuple[int, dict, Config]]:
    """The sampled inputs of every run, in order: ``(sample id, inputs, config)``.

    Parameters
    ----------
    spec : SweepSpec
        The campaign.
    """
    base = _base(spec)
    tables = base.as_tables()
    rng = np.random.default_rng(spec.seed)
    out = []
    for i in range(spec.runs):
        inputs: dict[str, Any] = {}
        changes: dict[str, dict[str, Any]] = {}
        for d in spec.distributions:
            table, key, arm = _target(d.key)
            if key not in tables.get(table, {}):
                raise ConfigError(f"distribution {d.key!r} is not a setting of sweep.base = {spec.base!r} (its tables: "
                                  f"{', '.join(t for t in tables if t != 'robot')})")  # fmt: skip
            v = d.sample(rng)
            current = tables[table][key] if arm is None else tables[table][key].get(arm, 1.0)
            if d.mode == "factor":
                v = [x * v for x in current] if isinstance(current, list) else current * v
            elif isinstance(current, list) and not isinstance(v, list):
                v = [v] * len(current)
            inputs[d.key] = v
            if arm is None:
                changes.setdefault(table, {})[key] = v
            else:
                changes.setdefault(table, {}).setdefault(key, {})[arm] = v
        try:
            cfg = base.with_changes(changes, name=f"sample-{i}")
        except ConfigError as exc:
            raise ConfigError(f"sample {i} of the sweep is not a valid configuration: {exc}") from None
        out.append((i, inputs, cfg))
    return out


#: Local workers per core at most (each is a process with its own compiled library).
MAX_WORKERS_PER_CORE = 4


def _run_one(cfg: Config, plan=None) -> dict:
    """Run one configuration (captured as ``plan`` says, if given) on a worker; never
    raises (status and error in the row)."""
    import time

    from .metrics import metrics
    from .model import load_model
    from .simulate import simulate

    t0 = time.perf_counter()
    row: dict[str, Any] = {}
    try:
        model = load_model(cfg.robot)  # built once per process, then reused (parameters are inputs)
        r = simulate(cfg, model, check=False, plan=plan)
        if len(r.t) > 1 and r.t[-1] >= cfg.controller.t_on:
            row.update(metrics(r))
        row.update(impact_metrics(r))
        row["status"] = "complete"  # also a run that ends before t_on (no control metrics)
        if not r.success:
            row["status"] = "failed"
            row["error"] = r.message
    except CaptureCtrlError as exc:
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # a bug must not stop the campaign; it is recorded
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - t0
    row["pid"] = os.getpid()
    return row


def impact_metrics(r) -> dict:
    """A run's capture in numbers: ``captured``, the impulse on the target (its norm, N s
    and N m s alike), the energy lost, the base attitude's largest deviation from the run's
    start to ``t_on`` (planar: over a planned approach too), the contact's miss [m].

    Parameters
    ----------
    r : SimResult
    """
    approach = r.meta.get("approach") or {}
    imp = r.meta.get("impact") or {}
    captured = not approach or approach.get("snap_rad") is not None
    out: dict[str, Any] = {"captured": captured}
    if captured and "target_impulse" in imp:
        out.update(impulse=float(np.linalg.norm(imp["target_impulse"])), energy_lost=float(imp["energy_loss_J"]))
    if approach:
        out["contact_miss"] = float(approach["miss_m"])
    if r.dimension == 2 and len(r.t):
        t_on = float(r.meta.get("config", {}).get("controller", {}).get("t_on", np.inf))
        sel = r.t <= t_on + 1e-12
        out["base_deviation"] = float(np.abs(r.q[sel, 2] - r.q[0, 2]).max())
    return out


def _run_id(sample: int, controller: str, capture: str | None = None) -> str:
    return f"{sample:05d}-{controller}" + (f"-{capture}" if capture else "")


def _group(row: dict) -> str:
    """What a row's rates and figures are grouped by: its controller, and its capture."""
    return row["controller"] + (f", {row['capture']}" if row.get("capture") else "")


def _write_table(out: Path) -> Path:
    rows = [_read_run(p) for p in sorted((out / "runs").glob("*.json"))]
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    path = out / "table.csv"
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows([{k: json.dumps(v) if isinstance(v, list) else v for k, v in r.items()} for r in rows])
    _write_parquet(out / "table.parquet", rows, keys)
    return path


def _write_parquet(path: Path, rows: list[dict], keys: list[str]) -> None:
    """The table as Parquet (pandas + pyarrow): one column per scalar, a list-valued input
    split into ``name[0]``, ``name[1]``, ... ."""
    import pandas as pd

    flat = []
    for r in rows:
        row = {}
        for k in keys:
            v = r.get(k)
            if isinstance(v, list):
                row.update({f"{k}[{i}]": x for i, x in enumerate(v)})
            else:
                row[k] = v
        flat.append(row)
    with atomic_path(path) as tmp:
        pd.DataFrame(flat).to_parquet(tmp, index=False)


def _read_run(path: Path) -> dict:
    return _read_record(path, "a run record", "delete it to recompute the run")


def _read_record(path: Path, what: str, remedy: str) -> dict:
    try:
        row = json.loads(path.read_text())
        if not isinstance(row, dict):
            raise ValueError("not an object")
        return row
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        why = type(exc).__name__
        raise ConfigError(f"{path} is not {what} ({why}); {remedy}") from None


@dataclass(frozen=True)
class _Task:
    run: str
    sample: int
    controller: str
    inputs: dict
    config: Config
    key: str
    kinds: tuple = ()  # the user controllers registered in the client, for the workers
    capture: str | None = None  # "planned" or "waiting" (a sweep with a plan)
    plan: Any = None  # the CapturePlan it executes


def _run_task(task: _Task) -> dict:
    from .kinds import register_controller

    for kind in task.kinds:  # a worker process knows only the built-in controllers
        register_controller(kind.name, kind.factory, label=kind.label, color=kind.color)
    return _run_one(task.config, task.plan)


def run_sweep(spec: SweepSpec, out: Path, scheduler: str | Scheduler | None = None, n_workers: int | None = None,
              progress: bool | str = False) -> dict:  # fmt: skip
    """Run every missing (sample, controller) of ``spec`` on Dask; return counts.

    A folder holds one campaign: rerunning the same spec into it computes only the runs
    that are missing or whose inputs changed (their config, controller or the library),
    and a different spec is refused. Everything is checked before anything is written.

    Parameters
    ----------
    spec : SweepSpec
    out : path
        The campaign folder.
    scheduler : str or Scheduler, optional
        An existing Dask scheduler: its address (``tcp://`` on this machine), or a
        :class:`capture_ctrl.campaign.Scheduler` with TLS certificates; by default a
        ``LocalCluster`` with one single-threaded worker process per core (``n_workers``).
    n_workers : int, optional
        Workers of the LocalCluster (>= 1).
    progress : bool or str
        A progress bar (``True``, ``"bar"``) or lines on standard error (``"lines"``;
        :class:`capture_ctrl.campaign.Progress`).

    Returns
    -------
    dict
        ``total``, ``computed``, ``reused``, ``complete`` (runs that finished),
        ``restored`` (runs that restored the pose, :func:`capture_ctrl.metrics.metrics`),
        ``table``.

    Raises
    ------
    ConfigError
        A bad option, a folder of another spec, a corrupted run record, an unreachable
        scheduler.
    """
    from capture_ctrl_codegen import ensure_built

    if n_workers is not None and (isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1):
        raise ConfigError(f"--workers must be an integer >= 1, got {n_workers!r}")
    cores = os.cpu_count() or 1
    if n_workers is not None and n_workers > MAX_WORKERS_PER_CORE * cores:
        raise ConfigError(f"--workers {n_workers} is more than {MAX_WORKERS_PER_CORE} per core of this machine "
                          f"({MAX_WORKERS_PER_CORE * cores} for {cores} cores); each worker is a process")  # fmt: skip
    if scheduler is not None:
        probe_scheduler(scheduler)  # before anything is written
    out = Path(out)
    digest = spec_digest(spec)
    samples = sample_configs(spec)
    if (out / "sweep.json").exists():
        old = _read_record(out / "sweep.json", "a sweep record", f"delete {out} to start over")
        if old.get("spec_digest") != digest:
            raise ConfigError(
                f"{out} holds a campaign of another sweep spec (its sweep.json differs: seed, runs, controllers, "
                f"t_end or distributions); write to a new --out, or delete {out} to start over"
            )
    existing = {p.stem: _read_run(p) for p in sorted((out / "runs").glob("*.json"))} if (out / "runs").is_dir() else {}
    library = ensure_built().library
    library_hash = library.hash
    plans = _plans(spec)
    todo = []
    for i, inputs, cfg in samples:
        for c in spec.controllers:
            cfg_c = cfg.with_changes({"controller": {"name": c}})
            for capture, plan in plans.items():
                rid = _run_id(i, c, capture)
                key = run_key(cfg_c, c, library_hash + (f"/{capture}/{spec.plan_digest}" if capture else ""))
                if existing.get(rid, {}).get("key") != key:
                    todo.append(_Task(rid, i, c, inputs, cfg_c, key, user_kinds(), capture, plan))
    total = len(samples) * len(spec.controllers) * len(plans)
    check_output_folder(out / "runs")
    with atomic_path(out / "sweep.json") as tmp:
        tmp.write_text(json.dumps({"spec": dataclasses.asdict(spec), "spec_digest": digest, "total": total,
                                   "library_hash": library_hash}, indent=1, default=str))  # fmt: skip

    def write(task: _Task, result: dict | None, error: str | None) -> None:
        row = {"run": task.run, "sample": task.sample, "controller": task.controller, "key": task.key,
               **({"capture": task.capture} if task.capture else {}),
               **{f"in:{k}": v for k, v in task.inputs.items()}}  # fmt: skip
        row.update(result if result is not None and error is None else {"status": "error", "error": error})
        with atomic_path(out / "runs" / f"{task.run}.json") as tmp:
            tmp.write_text(json.dumps(row, default=float))

    try:
        run_campaign(todo, _run_task, backend="dask", workers=n_workers, scheduler=scheduler, progress=progress,
                     on_done=write, ship=library_files({s[2].robot.structure: s[2].robot for s in samples}.values())
                     if scheduler else None, failed=lambda row: row.get("status") != "complete")  # fmt: skip
    finally:  # what finished is in the table, also when runs were lost
        table = _write_table(out)
    rows = [_read_run(p) for p in (out / "runs").glob("*.json")]
    ok = sum(r.get("status") == "complete" for r in rows)
    restored = sum(bool(r.get("restored")) for r in rows)
    return {"total": total, "computed": len(todo), "reused": total - len(todo), "complete": ok, "restored": restored,
            "rates": success_rates(rows) if rows else {}, "captures": capture_stats(rows) if spec.plan else {},
            "table": str(table)}  # fmt: skip


_OUTPUTS = ("x0", "y0", "th0", "x_l", "y_l", "th_l")


def _final_error(row: dict) -> float:
    """Largest final error of a run row (NaN when it has no metrics; rows of 0.3 have no
    ``final_max``: the planar outputs')."""
    if "final_max" in row:
        return row["final_max"]
    return max(row.get(f"final_{n}", float("nan")) for n in _OUTPUTS)


@dataclass(frozen=True)
class Rate:
    """A success rate with its 95 % Wilson score interval (scipy.stats.binomtest)."""

    successes: int
    runs: int
    low: float
    high: float

    @property
    def value(self) -> float:
        """The observed share."""
        return self.successes / self.runs if self.runs else float("nan")

    def __str__(self) -> str:
        ci = f"95 % CI {100 * self.low:.0f}-{100 * self.high:.0f} %"
        return f"{100 * self.value:.0f} % ({self.successes}/{self.runs}; {ci})"


def success_rates(rows: list[dict]) -> dict[str, Rate]:
    """Per controller (and capture, in a sweep with a plan), the share of runs that restored
    the pose, with its 95 % interval.

    Parameters
    ----------
    rows : list of dict
        Run records (``controller``, ``restored``).
    """
    return {c: _rate([bool(r.get("restored")) for r in rows if _group(r) == c]) for c in sorted(set(map(_group, rows)))}


def _rate(flags: list[bool]) -> Rate:
    """The share of true ``flags`` with its 95 % Wilson interval."""
    from scipy.stats import binomtest

    k, n = sum(flags), len(flags)
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return Rate(k, n, float(ci.low), float(ci.high))


@dataclass(frozen=True)
class Spread:
    """A sample's median with its 95 % bootstrap interval (scipy.stats.bootstrap,
    percentile) and its 5 % and 95 % quantiles."""

    median: float
    low: float
    high: float
    q05: float
    q95: float
    n: int

    @classmethod
    def of(cls, values, seed: int = 0) -> Spread:
        """The spread of ``values`` (finite ones; NaN for none).

        Parameters
        ----------
        values : sequence of float
        seed : int
            The bootstrap's generator.
        """
        from scipy.stats import bootstrap

        v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
        if v.size == 0:
            return cls(*(float("nan"),) * 5, 0)
        low = high = float(np.median(v))
        if v.size > 1 and np.ptp(v) > 0:
            ci = bootstrap((v,), np.median, confidence_level=0.95, method="percentile",
                           random_state=np.random.default_rng(seed)).confidence_interval  # fmt: skip
            low, high = float(ci.low), float(ci.high)
        return cls(float(np.median(v)), low, high, float(np.quantile(v, 0.05)), float(np.quantile(v, 0.95)), v.size)

    def __str__(self) -> str:
        return (f"median {self.median:.4g} (95 % CI {self.low:.4g}-{self.high:.4g}; 5-95 % of runs "
                f"{self.q05:.4g}-{self.q95:.4g}; {self.n} runs)")  # fmt: skip


def capture_stats(rows: list[dict]) -> dict[str, dict]:
    """Per controller and capture (planned, waiting): the share captured (95 % Wilson
    interval), and the impulse on the target, the energy lost and the base's deviation of
    the captured runs (:class:`Spread`).

    Parameters
    ----------
    rows : list of dict
        Run records of a sweep with a plan (``capture``, ``captured``, ``impulse``, ...).
    """
    out = {}
    for g in sorted({_group(r) for r in rows if r.get("capture")}):
        mine = [r for r in rows if _group(r) == g]
        caught = [r for r in mine if r.get("captured")]
        out[g] = {"captured": _rate([bool(r.get("captured")) for r in mine]),
                  **{k: Spread.of([r.get(k, float("nan")) for r in caught])
                     for k in ("impulse", "energy_lost", "base_deviation")}}  # fmt: skip
    return out


def overlapping(rates: dict[str, Rate]) -> list[tuple[str, str]]:
    """Pairs of controllers whose 95 % intervals overlap: their difference is not resolved
    by this many runs.

    Parameters
    ----------
    rates : dict of str to Rate
    """
    names = list(rates)
    return [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]
            if rates[a].low <= rates[b].high and rates[b].low <= rates[a].high]  # fmt: skip


def plot_sweep(out: Path) -> list[Path]:
    """Summary figures of a sweep: success rate, distributions, worst cases."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [_read_run(p) for p in sorted((out / "runs").glob("*.json"))]
    if not rows:
        raise ConfigError(f"no finished runs in {out / 'runs'}")
    from matplotlib.ticker import MaxNLocator

    ctrls = sorted({_group(r) for r in rows})
    rates = success_rates(rows)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    value = np.array([rates[c].value for c in ctrls]) * 100
    err = np.array([[rates[c].value - rates[c].low, rates[c].high - rates[c].value] for c in ctrls]).T * 100
    axes[0, 0].bar(ctrls, value, yerr=err, capsize=4, color=[f"C{i}" for i in range(len(ctrls))])
    for i, c in enumerate(ctrls):
        axes[0, 0].annotate(f"{rates[c].successes}/{rates[c].runs}", (i, 2), ha="center", fontsize=8)
    axes[0, 0].set_ylabel("runs that restored the pose [%] (95 % Wilson interval)")
    axes[0, 0].set_ylim(0, 105)
    axes[0, 0].set_title(f"Success: final error <= {RESTORED_ERROR:g} and settled ({len(rows)} runs)", fontsize=10)
    axes[0, 0].tick_params(axis="x", rotation=20)
    for ax, key, label, logx in [
        (axes[0, 1], "final_err", "largest final error [m or rad]", True),
        (axes[1, 0], "settling_time_s", "settling time [s]", False),
        (axes[1, 1], "peak_base_torque", "peak base torque [N m]", False),
    ]:
        per = {c: [v for r in rows if _group(r) == c and r.get("status") == "complete"
                   for v in [_final_error(r) if key == "final_err" else r.get(key, r.get("peak_T_B", float("nan")))]
                   if np.isfinite(v)]
               for c in ctrls}  # fmt: skip
        allv = np.concatenate([np.log10(np.maximum(v, 1e-16)) if logx else v for v in per.values() if v] or [[]])
        if allv.size:
            bins = np.histogram_bin_edges(allv, bins=15)  # shared by every controller
            for k, c in enumerate(ctrls):
                if per[c]:
                    data = np.log10(np.maximum(per[c], 1e-16)) if logx else per[c]
                    ax.hist(data, bins=bins, alpha=0.6, label=c, color=f"C{k}")
        else:
            what = "settled within its run" if key == "settling_time_s" else "has a finite value"
            ax.text(0.5, 0.5, f"no run {what}", ha="center", va="center", transform=ax.transAxes)
            log.warning("sweep %s: no run %s (%s)", out, what, label)
        ax.set_xlabel(("log10 " if logx else "") + label)
        ax.set_ylabel("runs")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle("Monte Carlo capture campaign")
    fig.tight_layout()
    written = []
    for ext in ("png", "svg"):
        p = out / f"summary.{ext}"
        fig.savefig(p, dpi=120 if ext == "png" else None)
        written.append(p)
    plt.close(fig)
    worst = sorted((r for r in rows if r.get("status") == "complete"),
                   key=lambda r: -_final_error(r))[:10]  # fmt: skip
    failed = [r for r in rows if r.get("status") != "complete"]
    inputs = sorted({k for r in rows for k in r if k.startswith("in:")})
    head = ["run", "controller", "status", "restored", "largest final error", "settling [s]", *inputs, "note"]
    lines = ["## Success rates (restored the pose; 95 % Wilson intervals)", ""]
    lines += [f"- {c}: {rates[c]}" for c in ctrls]
    same = overlapping(rates)
    if same:
        note = ", ".join(f"{a} and {b}" for a, b in same)
        lines += ["", f"The intervals of {note} overlap: {len(rows)} runs do not resolve their difference."]
        log.warning("sweep %s: the success intervals of %s overlap (more runs would resolve them)", out, note)
    lines += ["", "## Failed runs and the 10 largest final errors", ""]
    lines += ["| " + " | ".join(h.removeprefix("in:") for h in head) + " |", "|" + "---|" * len(head)]
    for r in failed + worst:
        sampled = [format_cell(r.get(k, "")) for k in inputs]
        lines.append(f"| {r['run']} | {r['controller']} | {r.get('status')} | {bool(r.get('restored'))} | "
                     f"{_final_error(r):.4g} | {r.get('settling_time_s', float('nan')):.4g} | " + " | ".join(sampled)
                     + f" | {r.get('error', '')[:120]} |")  # fmt: skip
    p = out / "worst.md"
    with atomic_path(p) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    written.append(p)
    stats = capture_stats(rows)
    if stats:
        p = out / "captures.md"
        with atomic_path(p) as tmp:
            tmp.write_text(_captures_md(stats, len(rows)))
        written.append(p)
    return written


def _captures_md(stats: dict[str, dict], runs: int) -> str:
    """The planned against the waiting capture, for ``captures.md``."""
    lines = [f"## Planned against waiting capture ({runs} runs)", "",
             "Each sample's target (the truth) is captured by the plan made for the estimate (the sweep's base) and "
             "by waiting at rest in the estimate's capture pose; a hand farther than plan.capture_radius from its "
             "grip at the nearest approach misses. Medians of the captured runs with 95 % bootstrap intervals, and "
             "the 5-95 % range of the runs.", "",
             "| controller, capture | captured (95 % Wilson) | impulse [N s] | energy lost [J] | base deviation [rad]",
             "|---|---|---|---|---|"]  # fmt: skip

    def cell(s: Spread) -> str:
        return f"{s.median:.4g} ({s.low:.4g}-{s.high:.4g}; runs {s.q05:.4g}-{s.q95:.4g})" if s.n else "-"

    for g, st in stats.items():
        lines.append(f"| {g} | {st['captured']} | {cell(st['impulse'])} | {cell(st['energy_lost'])} | "
                     f"{cell(st['base_deviation'])} |")  # fmt: skip
    return "\n".join(lines) + "\n"
