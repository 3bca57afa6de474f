"""The paper robot's 20 s free motion after capture: energy with the paper's fixed partition
(RK4 in q_f, as the plant integrated before issue 21) and with the partition-free plant.

Writes docs/img/free_motion_energy.png and prints the largest energy and momentum changes.
Run: ``make bench-partition`` (about 10 s).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import capture_ctrl as cc

ROOT = Path(__file__).resolve().parents[1]


def fixed_partition_run(model: cc.Model, q0: np.ndarray, qfd0: np.ndarray, t_end: float, dt: float) -> np.ndarray:
    """RK4 on ``(q, qf_dot)`` with the paper's partition (eq. 12-17), the welds closed after
    each step; returns ``[t, T, P_x, P_y, L_z]`` per step."""
    n = model.n

    def f(x):
        return np.concatenate([model.qd_full(x[:n], x[n:])[0], model.fdyn(x[:n], x[n:], np.zeros(n))])

    x, rows = np.concatenate([q0, qfd0]), []
    for i in range(int(round(t_end / dt)) + 1):
        rows.append([i * dt, *model.invariants(x[:n], x[n:])])
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[:n] = model.project(x[:n])
    return np.array(rows)


def main() -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    config = cc.Config.preset("corrected").with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 20.0}})
    run = cc.simulate(config)
    model = cc.load_model(config.robot)
    meta = run.meta["impact"]
    old = fixed_partition_run(model, run.q[0], np.array(meta["qfd_post"]), 20.0, config.simulation.dt)
    E0 = run.invariants[0, 0]
    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.plot(old[:, 0], (old[:, 1] - E0) / E0, label="before: the paper's partition (right arm dependent)", lw=1.2)
    ax.plot(
        run.t, (run.invariants[:, 0] - E0) / E0, label="now: partition-free plant (null space of the welds)", lw=1.2
    )
    t5 = run.t[np.flatnonzero(np.diff(np.sign(run.q[:, 7])))[0]]
    ax.axvline(t5, color="0.5", ls=":", lw=1)
    ax.text(t5, ax.get_ylim()[0], " th5 = 0: right arm straight", color="0.3", va="bottom", fontsize=8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("relative energy change (T - T(0)) / T(0)")
    ax.set_title("Paper robot, 20 s free motion after capture (no control), RK4 at 1 ms")
    ax.legend(loc="center left", fontsize=8)
    fig.tight_layout()
    out = ROOT / "docs" / "img" / "free_motion_energy.png"
    fig.savefig(out, dpi=120)
    for name, inv in (("fixed partition", old[:, 1:]), ("partition-free", run.invariants)):
        change = np.abs(inv - inv[0]).max(axis=0) / np.abs(inv).max(axis=0)
        print(f"{name:16s} max relative change  T {change[0]:.2e}  P_x {change[1]:.2e}  P_y {change[2]:.2e}  "
              f"L_z {change[3]:.2e}")  # fmt: skip
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
