"""Several controllers on one scenario: runs, metrics table (CSV and Markdown)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from .campaign import Job, Outcome, run_campaign, run_job
from .config import Config, SpatialConfig
from .errors import CaptureCtrlError
from .io import check_output_file, check_output_folder
from .metrics import metrics, summary_columns, write_table
from .results import SimResult

__all__ = ["compare", "outputs"]

log = logging.getLogger(__name__)


def compare(cfg: Config | SpatialConfig, controllers: list[str], out_dir: Path, progress: bool = False,
            force: bool = False, quiet: bool = False) -> tuple[dict[str, SimResult], list[dict]]:  # fmt: skip
    """Run every controller on ``cfg``; write ``runs/<name>.npz`` and ``metrics.{csv,md}``.

    A controller that cannot start (e.g. the printed H-infinity values) gets a row with its
    error; one that stops early keeps its partial metrics.

    Parameters
    ----------
    cfg : Config
        The scenario.
    controllers : list of str
        Controller names (:data:`capture_ctrl.names.CONTROLLERS`).
    out_dir : path
        Output folder (created).
    progress : bool
        Show a progress bar.
    force : bool
        Overwrite earlier runs and tables in ``out_dir``; without it every file the
        comparison would replace is refused before any run.
    quiet : bool
        Print nothing.

    Raises
    ------
    ConfigError
        A file it would replace exists and ``force`` is False (naming it), before any run.
    CaptureCtrlError
        If no controller produced a run.
    """
    out_dir = Path(out_dir)
    check_output_folder(out_dir / "runs")
    for p in outputs(out_dir, controllers):
        check_output_file(p, force, flag="force=True")
    rows: list[dict[str, Any]] = []
    results: dict[str, SimResult] = {}

    def done(job: Job, out: Outcome, _error) -> None:
        if out.result is None:  # could not start: reported in its row of the table
            log.info("%s not run: %s", job.id, out.error)
            why = (out.error or "").split(": ", 1)[-1]
            rows.append({"scenario": cfg.name, "controller": job.id, "status": f"error: {why}"})
            return
        if not out.result.success:
            log.warning("%s stopped: %s", job.id, out.result.message)
        out.result.save(out_dir / "runs" / f"{job.id}.npz", force=True)  # checked before the runs
        results[job.id] = out.result
        rows.append(metrics(out.result))
        if not quiet:
            print(f"  {job.id:24s} {out.result.status:10s} {out.wall_s:6.2f} s")

    jobs = [Job(name, cfg.with_changes({"controller": {"name": name}})) for name in controllers]  # type: ignore[arg-type]
    run_campaign(jobs, run_job, backend="serial", progress=progress, on_done=done)
    if not results:
        raise CaptureCtrlError(
            "no controller could run: " + "; ".join(f"{r['controller']}: {r['status']}" for r in rows)
        )
    keys = list(next(r for r in rows if "rms_base" in r))
    rows = [{k: row.get(k, float("nan")) for k in keys} for row in rows]
    write_table(rows, out_dir / "metrics.csv", out_dir / "metrics.md", summary_columns(rows[0]))
    return results, rows


def outputs(out_dir: Path, controllers: list[str]) -> list[Path]:
    """Every file :func:`compare` writes into ``out_dir`` for ``controllers``.

    Parameters
    ----------
    out_dir : path
    controllers : list of str
    """
    return [out_dir / "metrics.csv", out_dir / "metrics.md", *(out_dir / "runs" / f"{n}.npz" for n in controllers)]
