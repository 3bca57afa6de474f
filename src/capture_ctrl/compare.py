"""Several controllers on one scenario: runs, metrics table (CSV and Markdown)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from .config import Config
from .errors import CaptureCtrlError
from .io import check_output_folder
from .metrics import SUMMARY, metrics, write_table
from .model import load_model
from .results import SimResult
from .simulate import simulate

__all__ = ["compare"]

log = logging.getLogger(__name__)


def compare(
    cfg: Config, controllers: list[str], out_dir: Path, progress: bool = False, force: bool = True, quiet: bool = False
) -> tuple[dict[str, SimResult], list[dict]]:
    """Run every controller on ``cfg``; write ``runs/<name>.npz`` and ``metrics.{csv,md}``.

    A controller that cannot start (e.g. the printed H-infinity values) gets a row with its
    error; one that stops early keeps its partial metrics.

    Raises
    ------
    CaptureCtrlError
        If no controller produced a run.
    """
    check_output_folder(Path(out_dir) / "runs")
    model = load_model(cfg.params)
    rows, results = [], {}
    for name in controllers:
        c = cfg.with_changes({"controller": {"name": name}})
        t = time.perf_counter()
        try:
            r = simulate(c, model, progress=progress, check=False)
            if not r.success:
                log.warning("%s stopped: %s", name, r.message)
        except CaptureCtrlError as exc:
            log.info("%s not run: %s", name, exc)  # reported in its row of the table
            rows.append({"scenario": cfg.name, "controller": name, "status": f"error: {exc}"})
            continue
        r.save(out_dir / "runs" / f"{name}.npz", force=force)
        results[name] = r
        rows.append(metrics(r))
        if not quiet:
            print(f"  {name:24s} {r.meta['status']:10s} {time.perf_counter() - t:6.2f} s")
    if not results:
        raise CaptureCtrlError(
            "no controller could run: " + "; ".join(f"{r['controller']}: {r['status']}" for r in rows)
        )
    keys = list(next(r for r in rows if "rms_x0" in r))
    rows = [{k: row.get(k, float("nan")) for k in keys} for row in rows]
    write_table(rows, out_dir / "metrics.csv", out_dir / "metrics.md", SUMMARY)
    return results, rows
