"""Long runs at bounded cost (issue 15): every figure is a ratio or a percentile measured in this run.

    python bench/longrun.py [--quick]       (or `make bench-longrun`)

1. Wall time of ``capture-ctrl simulate --t-end T`` in a fresh process (T = 20, 60, 200 s),
   with its peak memory, for the low-rank network; the dual form (the algorithm before
   issue 15) at 20 and 40 s. Targets: 200 s <= 12x 20 s; peak memory <= 500 MB; the 20 s
   run no slower than the dual form's.
2. Controller-only time per period (control law + network + H-infinity + distribution,
   no plant): the measurements of a 200 s closed loop replayed through a fresh
   controller, p99 over every 1 s window. Target: at most 200 us in every window. The
   dual form over the first 40 s of the same measurements, for comparison.
3. The exported C library (``export-controller --t-end 200`` and ``make check``).

Writes bench/longrun.json, bench/longrun.md and bench/longrun_periods.png.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
# The CLI in a fresh process that reports its own peak memory (VmHWM belongs to the new
# address space; getrusage's ru_maxrss would include the parent's pages at fork).
CLI = [
    sys.executable,
    "-c",
    "import re, sys\nfrom capture_ctrl.cli import main\nrc = main(sys.argv[1:])\n"
    "hwm = re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read()).group(1)\n"
    "print('VmHWM_kB', hwm, file=sys.stderr)\nsys.exit(rc)",
]


def run_cli(args: list[str]) -> dict:
    """Wall time and peak memory of one CLI command in a fresh process."""
    t0 = time.perf_counter()
    p = subprocess.run(CLI + args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed: {p.stderr}")
    return {"wall_s": wall, "peak_rss_MB": int(re.search(r"VmHWM_kB (\d+)", p.stderr).group(1)) / 1024}


def simulate_config(tmp: pathlib.Path, algorithm: str) -> pathlib.Path:
    import capture_ctrl as cc

    path = tmp / f"{algorithm}.toml"
    cc.Config.preset("corrected").with_changes({"controller": {"rfnn_algorithm": algorithm}}).to_toml(path)
    return path


def bench_wall(tmp: pathlib.Path, quick: bool) -> dict:
    out = {}
    for algorithm, ends in (("low-rank", (20, 60, 200)), ("dual", (20,) if quick else (20, 40))):
        cfg = simulate_config(tmp, algorithm)
        for t_end in ends:
            r = run_cli(["-q", "simulate", "--config", str(cfg), "--t-end", str(t_end), "--out", str(tmp / "r.npz"),
                         "--force"])  # fmt: skip
            out[f"{algorithm}_{t_end}"] = r
            print(f"  simulate {algorithm:8s} --t-end {t_end:3d}: {r['wall_s']:7.2f} s, {r['peak_rss_MB']:.0f} MB",
                  flush=True)  # fmt: skip
    lr = lambda t: out[f"low-rank_{t}"]["wall_s"]  # noqa: E731
    out["ratio_60_over_20"] = lr(60) / lr(20)
    out["ratio_200_over_20"] = lr(200) / lr(20)
    out["low_rank_20_over_dual_20"] = lr(20) / out["dual_20"]["wall_s"]
    if "dual_40" in out:
        out["dual_ratio_40_over_20"] = out["dual_40"]["wall_s"] / out["dual_20"]["wall_s"]
    return out


def _replay(rows: np.ndarray, algorithm: str, n_f: int) -> np.ndarray:
    """Seconds per controller step for the measurements ``rows`` (fresh controller)."""
    import capture_ctrl as cc
    from capture_ctrl.sensor import Measurement
    from capture_ctrl.simulate import prepare

    cfg = cc.Config.preset("corrected").with_changes({"controller": {"rfnn_algorithm": algorithm}})
    sc = prepare(cfg)
    ctrl, model = sc.controller, sc.model
    n = model.n
    times = np.empty(len(rows))
    for k, r in enumerate(rows):  # a replay row holds the robot's own q_f rates: all rates from them
        q = r[1 : 1 + n]
        y = Measurement(q=q, qd=model.qd_full(q, r[1 + n : 1 + n + n_f])[0], X=r[1 + n + n_f : 7 + n + n_f],
                        X_dot=r[7 + n + n_f : 13 + n + n_f])  # fmt: skip
        t0 = time.perf_counter()
        ctrl.step(r[0], y)
        times[k] = time.perf_counter() - t0
    return times


def _windows(t: np.ndarray, times: np.ndarray, width: float = 1.0) -> dict:
    edges = np.arange(t[0], t[-1] + width, width)
    idx = np.digitize(t, edges)
    p50, p99, mid = [], [], []
    for i in np.unique(idx):
        sel = times[idx == i]
        if len(sel) >= 100:
            p50.append(np.percentile(sel, 50))
            p99.append(np.percentile(sel, 99))
            mid.append(t[idx == i].mean())
    return {"t": mid, "p50_s": p50, "p99_s": p99}


def bench_controller(quick: bool) -> dict:
    import capture_ctrl as cc

    t_end = 60.0 if quick else 200.0
    trace: list = []
    cfg = cc.Config.preset("corrected").with_changes({"simulation": {"t_end": t_end}})
    run = cc.simulate(cfg, trace=trace)
    rows = np.array(trace)
    out = {"t_end_s": t_end, "periods": len(rows), "rfnn": run.meta["rfnn"]}
    for name, n_rows in (("low-rank", len(rows)), ("dual", int(np.searchsorted(rows[:, 0], 20.0 if quick else 42.0)))):
        times = _replay(rows[:n_rows], name, 6)
        w = _windows(rows[:n_rows, 0], times)
        out[name] = {**w, "mean_s": float(times.mean()), "max_s": float(times.max()),
                     "worst_window_p99_s": float(max(w["p99_s"]))}  # fmt: skip
    n_dual = len(out["dual"]["t"])
    print(f"  controller-only: low-rank p99 worst window {out['low-rank']['worst_window_p99_s'] * 1e6:.0f} us over "
          f"{t_end:g} s; dual p99 worst window {out['dual']['worst_window_p99_s'] * 1e6:.0f} us over "
          f"the first {n_dual} s", flush=True)  # fmt: skip
    return out


def bench_compare() -> dict:
    """The default 20 s run with both networks: differences of the closed loops, and the bound."""
    import capture_ctrl as cc

    runs = {a: cc.simulate(cc.Config.preset("corrected").with_changes({"controller": {"rfnn_algorithm": a}}))
            for a in ("low-rank", "dual")}  # fmt: skip
    lr, du = runs["low-rank"], runs["dual"]
    out = {k: float(np.abs(getattr(lr, k) - getattr(du, k)).max()) for k in ("q", "tau", "u_rfnn")}
    out["tau_rel"] = out["tau"] / float(np.abs(du.tau).max())
    out["rfnn"] = lr.meta["rfnn"]
    print(f"  20 s, low-rank vs dual: |d tau| {out['tau']:.2g} N m ({out['tau_rel']:.1g} relative), |d q| {out['q']:.2g}, "
          f"bound {out['rfnn']['err_bound_rel']:.2g} of max W^T Phi", flush=True)  # fmt: skip
    return out


def bench_export(tmp: pathlib.Path, quick: bool) -> dict:
    t_end = 20 if quick else 200
    folder = tmp / "export"
    r = run_cli(["-q", "export-controller", "--out", str(folder), "--t-end", str(t_end)])
    p = subprocess.run(["make", "-s", "-j2", "-C", str(folder), "check"], capture_output=True, text=True)
    m = re.search(r"mean (\S+)  p99 (\S+)  max (\S+)  worst p99 of 1000-step windows (\S+)", p.stdout)
    err = re.search(r"largest torque error (\S+) relative", p.stdout)
    out = {"t_end_s": t_end, "export_wall_s": r["wall_s"], "check_exit": p.returncode,
           "step_mean_us": float(m.group(1)), "step_p99_us": float(m.group(2)), "step_max_us": float(m.group(3)),
           "worst_window_p99_us": float(m.group(4)),
           "torque_error_rel": float(err.group(1))}  # fmt: skip
    print(f"  export: make check exit {p.returncode}, step mean {out['step_mean_us']} us, p99 {out['step_p99_us']} "
          f"us, max {out['step_max_us']} us", flush=True)  # fmt: skip
    return out


def plot(res: dict, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.2), constrained_layout=True)
    c = res["controller"]
    for name, colour in (("dual", "tab:red"), ("low-rank", "tab:blue")):
        w = c[name]
        label = "dual form (before issue 15)" if name == "dual" else "low-rank (issue 15)"
        ax.plot(w["t"], np.array(w["p99_s"]) * 1e6, color=colour, label=f"{label}, p99 per 1 s")
        ax.plot(w["t"], np.array(w["p50_s"]) * 1e6, color=colour, ls=":", label=f"{label}, median")
    ax.axhline(200, color="k", lw=0.8, ls="--", label="target p99 200 us")
    ax.set(xlabel="t [s]", ylabel="controller time per period [us]", yscale="log",
           title="Controller-only time per period (law + network + H-infinity + eq. 47), default scenario")  # fmt: skip
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (a smoke run)")
    args = ap.parse_args()
    res = {"created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "quick": args.quick}
    with tempfile.TemporaryDirectory() as d:
        tmp = pathlib.Path(d)
        res["wall"] = bench_wall(tmp, args.quick)
        res["compare"] = bench_compare()
        res["controller"] = bench_controller(args.quick)
        res["export"] = bench_export(tmp, args.quick)
    (ROOT / "bench" / "longrun.json").write_text(json.dumps(res, indent=1) + "\n")
    plot(res, ROOT / "bench" / "longrun_periods.png")
    w, c, e, d = res["wall"], res["controller"], res["export"], res["compare"]
    us = lambda s: f"{s * 1e6:.0f} us"  # noqa: E731
    lines = [
        "| measurement | value | baseline (same run) | ratio | target |",
        "|---|---|---|---|---|",
        f"| `simulate --t-end 200`, wall | {w['low-rank_200']['wall_s']:.1f} s | `--t-end 20` {w['low-rank_20']['wall_s']:.1f} s | {w['ratio_200_over_20']:.1f}x | <= 12x |",
        f"| `simulate --t-end 60`, wall | {w['low-rank_60']['wall_s']:.1f} s | `--t-end 20` | {w['ratio_60_over_20']:.2f}x | about 3x |",
        f"| 20 s default scenario, wall | {w['low-rank_20']['wall_s']:.2f} s | dual form {w['dual_20']['wall_s']:.2f} s | {w['low_rank_20_over_dual_20']:.2f}x | <= 1x |",
    ]
    if "dual_40" in w:
        lines.append(
            f"| dual form, `--t-end 40` | {w['dual_40']['wall_s']:.1f} s | dual `--t-end 20` | {w['dual_ratio_40_over_20']:.1f}x | (quadratic) |"
        )
    lines += [
        f"| peak memory, `--t-end 200` | {w['low-rank_200']['peak_rss_MB']:.0f} MB | `--t-end 20` {w['low-rank_20']['peak_rss_MB']:.0f} MB | | <= 500 MB |",
        f"| controller-only per period, worst 1 s window p99 over {c['t_end_s']:g} s | {us(c['low-rank']['worst_window_p99_s'])} | mean {us(c['low-rank']['mean_s'])}, max {us(c['low-rank']['max_s'])} | | <= 200 us |",
        f"| same, dual form, worst window over the first {c['dual']['t'][-1]:.0f} s | {us(c['dual']['worst_window_p99_s'])} | mean {us(c['dual']['mean_s'])} | | (grows) |",
        f"| network bound over the {c['t_end_s']:g} s run (relative to max W^T Phi) | {c['rfnn']['err_bound_rel']:.2g} | ranks {c['rfnn']['ranks']}, {c['rfnn']['recompressions']} recompressions | | <= 1e-9 |",
        f"| 20 s default, low-rank vs dual closed loop | tau {d['tau']:.1g} N m ({d['tau_rel']:.1g} rel.), q {d['q']:.1g} | bound {d['rfnn']['err_bound_rel']:.2g} of max W^T Phi, ranks {d['rfnn']['ranks']} (peak {d['rfnn']['peak_ranks']}) | | within the bound |",
        f"| exported C controller, {e['t_end_s']} s replay (`make check`) | step mean {e['step_mean_us']:.0f} us, p99 {e['step_p99_us']:.0f} us | max {e['step_max_us']:.0f} us | torque error {e['torque_error_rel']:.1g} | exit 0, <= 1e-9 |",
        f"| same, worst p99 of 1000-step (1 s) windows | {e['worst_window_p99_us']:.0f} us | | | <= 200 us |",
    ]  # fmt: skip
    table = "\n".join(lines)
    print(table)
    (ROOT / "bench" / "longrun.md").write_text(table + "\n\n![per-period time](longrun_periods.png)\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
