"""Scenario x controller ablation and the per-scenario Lambda / width search (issue 9).

    python bench/ablation.py [--out-dir results/ablation]

Writes ablation.csv, ablation.md (scenario x controller metrics, RFNN share of eq. 34)
and tuning.md (the search), using two worker processes.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import sys

import numpy as np

from capture_ctrl.names import COMPARED

SCENARIOS = ["paper", "unknown-target", "disturbed", "tracking", "noisy", "unknown-target+disturbed"]
CONTROLLERS = COMPARED
LAMBDAS = [1e-3, 1e-4, 1e-5]
WIDTHS = [0.25, 1.0]


def run(job):
    import capture_ctrl as cc
    from capture_ctrl.metrics import metrics

    scenario, controller, changes = job
    cfg = (
        cc.Config.preset("corrected")
        .with_scenario(scenario)
        .with_changes({"controller": {"name": controller, **changes}})
    )
    r = cc.simulate(cfg, check=False)
    m = metrics(r)
    sel = r.t >= cfg.controller.t_on
    model_peak = np.abs(r.u_model[sel]).max()
    m.update({
        "scenario": scenario, **{k: str(v) for k, v in changes.items()},
        "rfnn_over_model": float(np.abs(r.u_rfnn[sel]).max() / model_peak),
        "mu_over_model": float(np.abs(r.u_mu[sel]).max() / model_peak),
        "rms_total": float(np.sqrt(np.mean(np.sum((r.X_d[sel] - r.X[sel]) ** 2, axis=1)))),
        "final_max": max(m[f"final_{n}"] for n in ("x0", "y0", "th0", "x_l", "y_l", "th_l")),
        "peak_tau_max": max(v for k, v in m.items() if k.startswith("peak_")),
    })  # fmt: skip
    return m


COLS = ["scenario", "controller", "status", "rms_total", "rms_x_l", "rms_th_l", "settling_time_s", "final_max",
        "peak_T_B", "peak_tau_max", "effort", "rfnn_over_model", "mu_over_model"]  # fmt: skip


def table(rows, cols) -> str:
    def f(v):
        return v if isinstance(v, str) else f"{v:.3g}"

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    return "\n".join(lines + ["| " + " | ".join(f(r.get(c, "")) for c in cols) + " |" for r in rows])


def figure(rows, path: pathlib.Path) -> None:
    """Grouped bars: RMS error, largest final error and peak torque per scenario and controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    width = 0.8 / len(CONTROLLERS)
    x = np.arange(len(SCENARIOS))
    for k, c in enumerate(CONTROLLERS):
        by = {r["scenario"]: r for r in rows if r["controller"] == c}
        for ax, key in zip(axes, ("rms_total", "final_max", "peak_tau_max")):
            ax.bar(x + (k - len(CONTROLLERS) / 2 + 0.5) * width, [by[s][key] for s in SCENARIOS], width, label=c)
    for ax, label in zip(axes, ("RMS of |X_d - X|", "largest final error", "peak |tau| [N or N m]")):
        ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y", which="both")
    axes[0].legend(fontsize=8, ncol=3)
    axes[-1].set_xticks(x, SCENARIOS, rotation=15)
    fig.suptitle("Scenario x controller, control phase 2-20 s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", type=pathlib.Path, default=pathlib.Path("results/ablation"))
    args = ap.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    jobs = [(s, c, {}) for s in SCENARIOS for c in CONTROLLERS]
    tune = [(s, "rfnn-hinf", {"Lambda": lam}) for s in SCENARIOS[:5] for lam in LAMBDAS if lam != 1e-5]
    tune += [(s, "rfnn-hinf", {"widths": [w] * 3}) for s in SCENARIOS[:5] for w in WIDTHS]
    from capture_ctrl.campaign import run_campaign

    done = run_campaign(jobs + tune, run, backend="processes", workers=2)
    failed = [(job, err) for job, _, err in done if err]
    if failed:
        raise SystemExit(f"ablation: {len(failed)} runs failed, first: {failed[0]}")
    values = [v for _, v, _ in done]
    rows, tuned = values[: len(jobs)], values[len(jobs) :]
    with open(args.out_dir / "ablation.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    (args.out_dir / "ablation.md").write_text(table(rows, COLS) + "\n")
    figure(rows, args.out_dir / "ablation.png")
    base = [r for r in rows if r["controller"] == "rfnn-hinf"]
    for r in base:
        r["Lambda"], r["widths"] = "1e-05", "[0.5, 0.5, 0.5]"
    tcols = [
        "scenario",
        "Lambda",
        "widths",
        "rms_total",
        "settling_time_s",
        "final_max",
        "peak_tau_max",
        "rfnn_over_model",
    ]
    (args.out_dir / "tuning.md").write_text(table(sorted(base + tuned, key=lambda r: r["scenario"]), tcols) + "\n")
    print(table(rows, COLS))
    print()
    print((args.out_dir / "tuning.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
