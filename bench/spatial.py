"""Spatial robots (issues 24, 27): cold build against the planar paper robot, the compiled
M, bias and closed-chain accel against Pinocchio's Python bindings, and the controller's
time per period in 3D against the planar one's, all in the same run.

    python bench/spatial.py [--no-build] [--no-controller]

Cold builds run ``python -m capture_ctrl_codegen --structure S --out <empty folder>`` in a
fresh process. Per-call times are the best of 5 repeats of 2000 calls at one state, for
the runtime's own call (``fn.into``: inputs read in place, outputs in the function's
buffers) and for the public API (``model.M(q)``: checks, a fresh array). Pinocchio's M and
bias reuse one preallocated ``Data`` and return its arrays by reference (``crba`` fills
the upper triangle only); its accel is CRBA + RNEA of the welded system, the weld
Jacobians and drifts (frame Jacobians, classical accelerations) and a dense KKT solve, as
tests/reference3d.py.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

import capture_ctrl as cc
from capture_ctrl._ffi import bridge

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from reference3d import build  # noqa: E402


def cold_build(slug: str) -> float:
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "capture_ctrl_codegen", "--structure", slug, "--out", d], check=True,
                       capture_output=True)  # fmt: skip
        return time.perf_counter() - t


def per_call(fn, n: int = 2000, repeats: int = 5) -> float:
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n)
    return best


def controller_periods(cfg) -> tuple[np.ndarray, float]:
    """The time of every control period (``Controller.step``, the network and eq. 47
    included) along ``cfg``'s run in the Python loop, and the run's wall time."""
    from capture_ctrl.controller import Controller
    from capture_ctrl.controller3d import SpatialController

    times: list[float] = []
    originals = {k: k.step for k in (Controller, SpatialController)}

    def timed(step):
        def wrapper(self, t, y):
            t0 = time.perf_counter()
            out = step(self, t, y)
            times.append(time.perf_counter() - t0)
            return out

        return wrapper

    try:
        for k, step in originals.items():
            k.step = timed(step)
        t0 = time.perf_counter()
        cc.simulate(cfg, loop="python")
        wall = time.perf_counter() - t0
    finally:
        for k, step in originals.items():
            k.step = step
    return np.array(times), wall


def compiled_period(cfg, periods: int) -> tuple[float, float]:
    """The compiled loop's run of ``cfg`` and its mean cost of a control period: the run's
    time less that of its free motion (controller none), over the periods."""
    t0 = time.perf_counter()
    cc.simulate(cfg, loop="compiled")
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    cc.simulate(cfg.with_changes({"controller": {"name": "none"}}), loop="compiled")
    return wall, (wall - (time.perf_counter() - t0)) / periods


def controller_table() -> None:
    """Per period, rfnn-hinf, 20 s: the spatial robots against the paper's robot in the same
    run, in the Python loop (each period timed) and in the compiled loop (the mean)."""
    print(
        "\n| controller period, rfnn-hinf, 20 s | periods | Python loop: mean | p99 | max | whole run | vs the paper "
        "robot's mean | compiled loop: mean | whole run |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    base = None
    for name in ("corrected", "spatial-dual", "spatial-7-6"):
        cfg = cc.load_config(name).with_changes({"simulation": {"t_end": 20.0}})
        cc.load_model(cfg.robot)  # built before the clock starts
        dt, wall = controller_periods(cfg)
        wall_c, period_c = compiled_period(cfg, dt.size)
        base = base or dt.mean()
        print(f"| {name} ({cfg.robot.structure.slug}) | {dt.size} | {1e6 * dt.mean():.0f} us | "
              f"{1e6 * np.percentile(dt, 99):.0f} us | {1e6 * dt.max():.0f} us | {wall:.1f} s | "
              f"{dt.mean() / base:.1f}x | {1e6 * period_c:.0f} us | {wall_c:.1f} s |")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-build", action="store_true", help="skip the cold builds")
    ap.add_argument("--no-controller", action="store_true", help="skip the controller's periods")
    args = ap.parse_args()
    cfg = cc.load_config("spatial-dual")
    model = cc.load_model(cfg.robot)
    ref = build(cfg.robot)
    rng = np.random.default_rng(0)
    from capture_ctrl.spatial import capture_state

    q = capture_state(model, cfg.capture)
    v, tau = rng.normal(size=model.nv) * 0.1, rng.normal(size=model.nv)
    import pinocchio as pin

    M, h, a = model.fn("M"), model.fn("bias"), model.fn("accel")
    p = model.c
    d = ref.robot.createData()  # preallocated, as a Pinocchio user would
    zero = np.zeros(model.nv)
    rows = [
        ("M (CRBA)", lambda: M.into(q, p), lambda: model.M(q), lambda: pin.crba(ref.robot, d, q)),
        ("bias (RNEA)", lambda: h.into(q, v, p), lambda: model.bias(q, v), lambda: pin.rnea(ref.robot, d, q, v, zero)),
        ("closed-chain accel", lambda: a.into(q, v, tau, p), lambda: model.accel(q, v, tau),
         lambda: ref.accel(q, v, tau)),
    ]  # fmt: skip

    def ratio(ours: float, theirs: float) -> str:
        return f"{theirs / ours:.1f}x faster" if theirs >= ours else f"{ours / theirs:.1f}x slower"

    print(f"calls through {bridge()}")
    print("| per call, s6g-6g (nv = 18) | runtime `fn.into` | API `model.M(q)` ... | Pinocchio (Python bindings) "
          "| runtime vs Pinocchio | API vs Pinocchio |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for name, *fns in rows:
        ours, api, pin_t = (per_call(f) for f in fns)
        print(f"| {name} | {1e6 * ours:.2f} us | {1e6 * api:.2f} us | {1e6 * pin_t:.2f} us | {ratio(ours, pin_t)} "
              f"| {ratio(api, pin_t)} |")  # fmt: skip
    if not args.no_controller:
        controller_table()
    if not args.no_build:
        paper, spatial = cold_build("3g-3g"), cold_build("s6g-6g")
        print(f"\ncold build: paper robot 3g-3g {paper:.1f} s, two 6-joint spatial arms s6g-6g {spatial:.1f} s "
              f"= {spatial / paper:.1f}x (target <= 8x)")  # fmt: skip


if __name__ == "__main__":
    main()
