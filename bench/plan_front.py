"""The trade-off of a planned capture (issue 39): impact against base disturbance as the
weight of the soft grip changes, on the paper's robot and target, against waiting capture.

    python bench/plan_front.py      (or `make bench-plan`)

Writes docs/plan_front.md (the table) and docs/img/plan_front.png (the front). Each row is
one plan (`capture-ctrl plan --set plan.w_soft=W`), its impact recomputed by simulating
2 s of free motion from the planned contact state (`CapturePlan.contact_config`).
"""

from __future__ import annotations

import pathlib
import time

import numpy as np

import capture_ctrl as cc
from capture_ctrl.errors import PlanError
from capture_ctrl.plan import plan_capture

ROOT = pathlib.Path(__file__).resolve().parents[1]
WEIGHTS = (1e1, 1e2, 1e3, 3e3, 1e4, 3e4, 1e5, 1e6)
FREE = {"controller": {"name": "none"}, "simulation": {"t_end": 2.0}}


def main() -> int:
    config = cc.Config.preset("corrected")
    waiting = cc.simulate(config.with_changes(FREE))
    th0 = waiting.q[0, 2]
    wait_dev = float(np.abs(waiting.q[:, 2] - th0).max())
    rows = []
    for w in WEIGHTS:
        t0 = time.perf_counter()
        try:
            plan = plan_capture(config.with_changes({"plan": {"w_soft": w}}))
        except PlanError as exc:
            print(f"w_soft = {w:g}: {exc}")
            continue
        try:
            after = cc.simulate(plan.contact_config(config).with_changes(FREE))
            free_dev = float(np.abs(after.q[:, 2] - th0).max())
        except PlanError:  # another elbow branch: simulate cannot start there yet
            free_dev = float("nan")
        a, b = plan.impact, plan.waiting
        rows.append({"w_soft": w, "impulse": np.linalg.norm(a["impulse"]) / np.linalg.norm(b["impulse"]),
                     "energy": a["energy_lost"] / b["energy_lost"], "approach": plan.base_deviation(),
                     "with_free": max(plan.base_deviation(), free_dev), "rate_after": a["base_rate_after"],
                     "t_c": plan.t_c, "status": plan.solver["status"], "s": time.perf_counter() - t0})  # fmt: skip
        print(rows[-1], flush=True)
    lines = ["| `plan.w_soft` | impulse / waiting | energy lost / waiting | base deviation, approach [rad] | "
             "same, to 2 s after the impact [rad] | base spin after the impact [rad/s] | t_c [s] | IPOPT |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    lines += [f"| {r['w_soft']:.0e} | {r['impulse']:.1%} | {r['energy']:.2%} | {r['approach']:.4f} | "
              f"{r['with_free']:.4f} | {r['rate_after']:.4f} | {r['t_c']:.3f} | {r['status']}, {r['s']:.1f} s |"
              for r in rows]  # fmt: skip
    lines.append(f"| waiting capture | 100 % | 100 % ({config.plan.horizon:g} s at rest) | 0 | {wait_dev:.4f} | "
                 f"{plan.waiting['base_rate_after']:.4f} | 0 | |")  # fmt: skip
    out = ROOT / "docs" / "plan_front.md"
    out.write_text("# Planned capture: impact against base disturbance\n\nWritten by `make bench-plan` "
                   f"({time.strftime('%Y-%m-%d')}); the paper's robot and target, `[plan]` defaults but "
                   "`w_soft`.\n\n" + "\n".join(lines) + "\n")  # fmt: skip
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([r["with_free"] for r in rows], [r["impulse"] for r in rows], "o-", label="planned (to 2 s after)")
    ax.plot([r["approach"] for r in rows], [r["impulse"] for r in rows], "s--", label="planned (the approach)")
    for r in rows:
        ax.annotate(f"{r['w_soft']:.0e}", (r["with_free"], r["impulse"]), fontsize=7)
    ax.plot([wait_dev], [1.0], "k*", ms=10, label="waiting capture (to 2 s after)")
    ax.set(xlabel="largest base attitude deviation [rad]", ylabel="impulse / waiting capture's", yscale="log",
           title="paper robot: planned capture as plan.w_soft changes")  # fmt: skip
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / "img" / "plan_front.png", dpi=120)
    print(f"wrote {out} and docs/img/plan_front.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
