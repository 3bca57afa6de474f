"""Spatial robots (issue 24): cold build against the planar paper robot, and the compiled
M, bias and closed-chain accel against Pinocchio's Python bindings, all in the same run.

    python bench/spatial.py [--no-build]

Cold builds run ``python -m capture_ctrl_codegen --structure S --out <empty folder>`` in a
fresh process. Per-call times are the best of 5 repeats of 2000 calls at one state;
Pinocchio's M and bias reuse one preallocated ``Data``; its accel is CRBA + RNEA of the welded system, the weld Jacobians and drifts
(frame Jacobians, classical accelerations) and a dense KKT solve, as tests/reference3d.py.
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-build", action="store_true", help="skip the cold builds")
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
        ("M (CRBA)", per_call(lambda: M.into(q, p)), per_call(lambda: pin.crba(ref.robot, d, q))),
        ("bias (RNEA)", per_call(lambda: h.into(q, v, p)), per_call(lambda: pin.rnea(ref.robot, d, q, v, zero))),
        ("closed-chain accel", per_call(lambda: a.into(q, v, tau, p)), per_call(lambda: ref.accel(q, v, tau))),
    ]
    print("| per call, s6g-6g (nv = 18) | capture_ctrl (compiled, ctypes) | Pinocchio (Python bindings) | ratio |")
    print("|---|---|---|---|")
    for name, ours, pin_t in rows:
        ratio = f"{pin_t / ours:.1f}x faster" if pin_t >= ours else f"{ours / pin_t:.1f}x slower"
        print(f"| {name} | {1e6 * ours:.1f} us | {1e6 * pin_t:.1f} us | {ratio} |")
    if not args.no_build:
        paper, spatial = cold_build("3g-3g"), cold_build("s6g-6g")
        print(f"\ncold build: paper robot 3g-3g {paper:.1f} s, two 6-joint spatial arms s6g-6g {spatial:.1f} s "
              f"= {spatial / paper:.1f}x (target <= 8x)")  # fmt: skip


if __name__ == "__main__":
    main()
