"""Benchmarks of capture_ctrl; every figure is a ratio against a baseline timed in this run.

    python bench/run.py [--quick]       (or `make bench`)

Writes bench/results.json and prints a table. Pinocchio (``pin``) is built here from the
robot's geometry (tests/reference.py), as the independent engine.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import capture_ctrl as cc  # noqa: E402
from capture_ctrl.capture import capture_pose  # noqa: E402
from capture_ctrl.rfnn import RFNN, DenseRFNN, bind_kernel  # noqa: E402
from capture_ctrl.simulate import prepare  # noqa: E402
from capture_ctrl_codegen.lambdified import LambdifiedModel  # noqa: E402


def per_call(fn, min_time=0.3, min_calls=20) -> float:
    """Median seconds per call over batches filling ``min_time``."""
    fn()
    n, t = 1, 0.0
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        t = time.perf_counter() - t0
        if t > 0.05 or n >= 1 << 20:
            break
        n *= 2
    reps = max(3, int(min_time / max(t, 1e-9)))
    samples = []
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        samples.append((time.perf_counter() - t0) / n)
    return float(np.median(samples))


def weld_state(model, q_cap):
    return q_cap, np.array([0.01, -0.02, 0.03, 0.05, -0.04, 0.02])


def bench_dynamics(model, q_cap, P) -> dict:
    import reference as ref

    q, qfd = weld_state(model, q_cap)
    tau = np.linspace(-10, 10, 9)
    lam = LambdifiedModel(model.p)
    sys_ = ref.build(P)
    q12 = np.concatenate([q, model.q_l(q)])
    fd, Mf, Hf = model.fn("fdyn"), model.fn("M"), model.fn("H")
    qd, _ = model.qd_full(q, qfd)
    out = {}

    def pin_fdyn():
        pr = ref.projection(sys_, q12, qfd)
        return np.linalg.solve(pr.M_bar, pr.T[:9].T @ tau - pr.h_bar)

    t_c = per_call(lambda: fd.into(q, qfd, tau, model.p))
    t_w = per_call(lambda: model.fdyn(q, qfd, tau))
    t_l = per_call(lambda: lam.fdyn(q, qfd, tau))
    t_p = per_call(pin_fdyn)
    out["fdyn"] = {"compiled_ctypes_s": t_c, "compiled_public_api_s": t_w, "lambdify_s": t_l, "pinocchio_s": t_p,
                   "lambdify_over_compiled": t_l / t_c, "pinocchio_over_compiled": t_p / t_c}  # fmt: skip
    pin_sys = ref.build(P, with_load=False)
    t_cm = per_call(lambda: Mf.into(q, model.p))
    t_ch = per_call(lambda: Hf.into(q, qd, model.p))
    t_lm = per_call(lambda: lam.prim("M", q))
    t_lh = per_call(lambda: lam.prim("H", q, qd))
    t_pm = per_call(lambda: ref.mass_matrix(pin_sys, q))
    t_ph = per_call(lambda: ref.nonlinear(pin_sys, q, qd))
    out["M"] = {"compiled_s": t_cm, "lambdify_s": t_lm, "pinocchio_crba_s": t_pm,
                "lambdify_over_compiled": t_lm / t_cm, "pinocchio_over_compiled": t_pm / t_cm}  # fmt: skip
    out["H"] = {"compiled_s": t_ch, "lambdify_s": t_lh, "pinocchio_rnea_s": t_ph,
                "lambdify_over_compiled": t_lh / t_ch, "pinocchio_over_compiled": t_ph / t_cm}  # fmt: skip
    return out


def bench_control_period(cfg, model) -> dict:
    """The hot path (controller + 1 ms of plant) over the whole 20 s scenario, timed per period."""
    sc = prepare(cfg, model)
    x = np.concatenate([sc.q_capture, sc.impact.qd_post])
    n = int(round(cfg.simulation.t_end * cfg.controller.rate))
    t_on = int(round(cfg.controller.t_on * cfg.controller.rate))
    times = np.zeros(n)
    tau = np.zeros(model.n)
    for k in range(n):
        t0 = time.perf_counter()
        if k >= t_on:  # sensor + controller: what the simulator does at a control instant
            X, X_dot = sc.plant.outputs(x)[:2]
            y = sc.sensor.measure(x[: model.n], x[model.n :], X, X_dot)
            tau = sc.controller.step(k / cfg.controller.rate, y).tau
        x = sc.plant.step(x, tau, cfg.simulation.dt)
        times[k] = time.perf_counter() - t0
    ctl = times[t_on:]
    return {"mean_s": float(ctl.mean()), "p99_s": float(np.percentile(ctl, 99)), "max_s": float(ctl.max()),
            "free_motion_mean_s": float(times[:t_on].mean()), "target_mean_s": 5e-4,
            "periods": int(len(ctl))}  # fmt: skip


def bench_scenario(cfg_name: str, rfnn_steps: int) -> dict:
    """End to end in a fresh process (wall time, peak RSS), and the dense-RFNN baseline."""
    code = (
        "import time,capture_ctrl as cc\n"
        "from capture_ctrl.simulate import simulate\n"
        f"c=cc.Config.preset({cfg_name!r}); m=cc.load_model(c.params); t=time.perf_counter(); simulate(c, m)\n"
        # VmHWM is the new address space's peak; ru_maxrss would include the parent's pages at fork
        "import re; print(time.perf_counter()-t, re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read())[1])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    wall, rss_kb = out.stdout.split()
    model = cc.load_model()
    args = (12, [-0.5, 0.0, 0.5], [0.5] * 3, 6, 1e-3)
    dense = DenseRFNN(*args)
    rng = np.random.default_rng(0)
    mus = [dense.memberships(rng.normal(scale=0.1, size=12)) for _ in range(6)]

    calls = iter(range(1 << 30))

    def dense_step():
        mu = mus[next(calls) % len(mus)]
        dense.output(mu)
        dense.update(mu, np.ones(6), 1e-3)

    t_dense = per_call(dense_step, min_time=1.0, min_calls=5)
    fast = RFNN(*args, kernel=bind_kernel(model.library), capacity=rfnn_steps + 8)
    t0 = time.perf_counter()
    for i in range(rfnn_steps):
        mu = mus[i % len(mus)]
        fast.output(mu)
        fast.update(mu, np.ones(6), 1e-3)
    t_fast = time.perf_counter() - t0
    return {"wall_s": float(wall), "peak_rss_MB": int(rss_kb) / 1024, "target_wall_s": 10.0, "target_MB": 500,
            "rfnn_dual_total_s": t_fast, "rfnn_dense_per_step_s": t_dense,
            "rfnn_dense_total_estimate_s": t_dense * rfnn_steps,
            "dense_over_dual": t_dense * rfnn_steps / t_fast}  # fmt: skip


def bench_codegen() -> dict:
    """`python -m capture_ctrl_codegen` into an empty folder, then again (fresh processes)."""

    def run(d) -> tuple[float, str]:
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-m", "capture_ctrl_codegen", "--out", d], capture_output=True,
                             text=True, check=True)  # fmt: skip
        return time.perf_counter() - t0, out.stdout

    with tempfile.TemporaryDirectory() as d:
        cold, log_cold = run(d)
        warm, log_warm = run(d)
    assert "up to date" in log_warm and "compile" in log_cold
    return {"cold_s": cold, "warm_s": warm, "cold_log": log_cold.splitlines(), "cold_over_warm": cold / warm,
            "target_cold_s": 60.0, "target_warm_s": 1.0, "note": "wall time of the whole command, Python start included"}  # fmt: skip


def bench_build_scaling() -> dict:
    """Cold builds of the paper robot and of two six-link arms (planar 6g-6g, spatial s6g-6g),
    each a fresh `python -m capture_ctrl_codegen --structure S` into an empty folder, with the
    stage times the build logs."""
    out = {}
    for slug in ("3g-3g", "6g-6g", "s6g-6g"):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            log = subprocess.run([sys.executable, "-m", "capture_ctrl_codegen", "--structure", slug, "--out", d],
                                 capture_output=True, text=True, check=True).stdout  # fmt: skip
            wall = time.perf_counter() - t0
        stages = {}
        for line in log.splitlines():
            words = line.split()
            if words and words[0] in ("derive", "emit", "compile"):
                stages[words[0]] = float(next(w for w in words[1:] if w.replace(".", "").isdigit() and "." in w))
        out[slug] = {"wall_s": wall, **{f"{k}_s": v for k, v in stages.items()}}
    for slug in ("6g-6g", "s6g-6g"):
        out[slug]["over_paper"] = out[slug]["wall_s"] / out["3g-3g"]["wall_s"]
    return out


def _best_of(fn, n: int = 3) -> float:
    best = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _process_s(code: str, n: int = 3) -> float:
    """Best of ``n`` wall times of a fresh Python process running ``code`` (start-up and imports
    included, as issue 25 measured)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), os.environ.get("PYTHONPATH", "")])}

    def once():
        subprocess.run([sys.executable, "-c", code], check=True, env=env, capture_output=True)

    return _best_of(once, n)


def bench_peers(model, quick: bool) -> dict:
    """Issue 25's side-by-side rows: 20 s of free motion after the capture (controller none)
    against Pinocchio's KKT dynamics integrated by SciPy's DOP853 at rtol 1e-10 from the same
    post-impact state (tests/reference.py), the paper's whole scenario against that, each in
    this process and as whole processes (start-up and imports included), with the Python loop
    of the same run as the baseline of the compiled one; and the `noisy` scenario with the
    low-rank network against the exact dual form (one run each)."""
    import reference as ref

    cfg = cc.Config.preset("corrected")
    free = cfg.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 20.0}})
    out = {}
    for loop in ("compiled", "python"):
        out[f"free_motion_{loop}_s"] = _best_of(lambda: cc.simulate(free, model, loop=loop))
        out[f"scenario_{loop}_s"] = _best_of(lambda: cc.simulate(cfg, model, loop=loop))
    rk4 = free.with_changes({"simulation": {"integrator": "rk4"}})  # 20,000 steps of 1 ms
    out["free_motion_rk4_s"] = _best_of(lambda: cc.simulate(rk4, model))
    r = cc.simulate(free, model)
    inv = r.invariants
    scale = np.maximum(np.abs(inv).max(axis=0), 1e-300)
    scale[1:] = scale[1:].max()
    out["free_motion_drift"] = float((np.abs(inv - inv[0]).max(axis=0) / scale).max())
    out["free_motion_steps"] = r.meta["integrator"]["accepted"] + r.meta["integrator"]["rejected"]
    out["free_motion_vs_rk4_q"] = float(np.abs(r.q - cc.simulate(rk4, model).q).max())
    sys_ = ref.build(cc.Params.paper())
    q_full = np.concatenate([r.q[0], ref.load_pose_from_primary(sys_, r.q[0])])
    A, _ = ref.constraint_jacobian(sys_, q_full)
    n = len(r.q[0])
    v_full = np.concatenate([r.qd[0], -np.linalg.lstsq(A[:, n:], A[:, :n] @ r.qd[0], rcond=None)[0]])
    t_peer = _best_of(lambda: ref.kkt_free_motion(sys_, q_full, v_full, 20.0, rtol=1e-10))
    out.update(free_motion_s=out["free_motion_compiled_s"], scenario_s=out["scenario_compiled_s"],
               peer_free_motion_s=t_peer, peer_over_free=t_peer / out["free_motion_compiled_s"],
               peer_over_scenario=t_peer / out["scenario_compiled_s"],
               rk4_over_free=out["free_motion_rk4_s"] / out["free_motion_compiled_s"],
               python_over_compiled_free=out["free_motion_python_s"] / out["free_motion_compiled_s"],
               python_over_compiled_scenario=out["scenario_python_s"] / out["scenario_compiled_s"])  # fmt: skip
    with tempfile.TemporaryDirectory() as d:  # whole processes
        start = pathlib.Path(d) / "start.npy"
        np.save(start, np.concatenate([q_full, v_full]))
        peer = ("import numpy as np, capture_ctrl as cc, reference as ref\n"
                f"x = np.load({str(start)!r}); s = ref.build(cc.Params.paper()); nq = s.model.nq\n"
                "ref.kkt_free_motion(s, x[:nq], x[nq:], 20.0, rtol=1e-10)\n")  # fmt: skip
        ours = ("import capture_ctrl as cc\nc = cc.Config.preset('corrected')\n"
                "c = c.with_changes({'controller': {'name': 'none'}, 'simulation': {'t_end': 20.0}}) if FREE else c\n"
                "cc.simulate(c)\n")  # fmt: skip
        out["process_peer_free_motion_s"] = _process_s(peer)
        out["process_free_motion_s"] = _process_s(ours.replace("FREE", "True"))
        out["process_scenario_s"] = _process_s(ours.replace("FREE", "False"))
        out["process_import_numpy_s"] = _process_s("import numpy")
    out["process_peer_over_free"] = out["process_peer_free_motion_s"] / out["process_free_motion_s"]
    out["process_peer_over_scenario"] = out["process_peer_free_motion_s"] / out["process_scenario_s"]
    if not quick:
        noisy = cfg.with_scenario("noisy")
        for form in ("low-rank", "dual"):
            c = noisy.with_changes({"controller": {"rfnn_algorithm": form}})
            t0 = time.perf_counter()
            res = cc.simulate(c, model)
            out[f"noisy_{form}_s"] = time.perf_counter() - t0
            # the certified bound relative to the largest network output of the run (0 for the exact form)
            out[f"noisy_{form}_bound_rel"] = float(np.max(res.rfnn_err_bound) / max(np.abs(res.u_rfnn).max(), 1e-300))
        out["noisy_lowrank_over_dual"] = out["noisy_low-rank_s"] / out["noisy_dual_s"]
    return out


def bench_startup() -> dict:
    """Issue 38, a quick start: whole processes of the command line against ``python -c
    "import numpy"``, best of 7 each, with the bytecode cache a user's installation has
    (``PYTHONDONTWRITEBYTECODE`` removed, one warm-up run of each)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    cli = [sys.executable, "-m", "capture_ctrl.cli"]
    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        run = str(pathlib.Path(d) / "run.npz")
        commands = {"import_numpy": [sys.executable, "-c", "import numpy"], "help": cli + ["--help"],
                    "version": cli + ["--version"],
                    "simulate_1s_free": cli + ["simulate", "--no-control", "--t-end", "1", "--out", run, "--force", "-q"],
                    "show": cli + ["show", run]}  # fmt: skip
        for name, argv in commands.items():
            subprocess.run(argv, check=True, env=env, capture_output=True)  # warm-up (and the run `show` reads)
            out[f"{name}_s"] = _best_of(lambda: subprocess.run(argv, check=True, env=env, capture_output=True), 7)
    for name in ("help", "version", "simulate_1s_free", "show"):
        out[f"{name}_over_numpy"] = out[f"{name}_s"] / out["import_numpy_s"]
    return out


@contextlib.contextmanager
def _built_controllers():
    """The controllers the runs inside build (the measurement reads their networks' final state)."""
    planar, simulate3d = (importlib.import_module(f"capture_ctrl.{m}") for m in ("simulate", "simulate3d"))
    built: list = []
    original = planar.make_controller

    def make(*args, **kwargs):
        built.append(original(*args, **kwargs))
        return built[-1]

    planar.make_controller = simulate3d.make_controller = make  # type: ignore[assignment]
    try:
        yield built
    finally:
        planar.make_controller = simulate3d.make_controller = original  # type: ignore[assignment]


def _networks(ctrl) -> list:
    return list(getattr(ctrl, "networks", None) or [ctrl.rfnn])


def _network_hot_s(net, dt: float) -> float:
    """A period's work of one network with its bases resident (the same sample over and over:
    ``W^T Phi`` and eq. 40 at the network's final ranks, nothing else between; the
    memberships, 36 exponentials, left out)."""
    mu, g = net.memberships(np.zeros(net.m)), np.full(net.s, 1e-12)
    net.update(mu, g, dt)  # the first may extend the bases; the timed ones only project

    def period():
        net.output(mu)
        net.update(mu, g, dt)

    return per_call(period)


def bench_periods() -> dict:
    """Issue 38, items 2 and 4: the control period of the paper's scenario and of spatial-dual's
    (20 s, rfnn-hinf), split by the controllers that leave parts out (same run): ``none``
    (the plant alone), ``pd`` (the plant, the task and the law, no network), ``rfnn-hinf``;
    the networks' share is the difference, with their peak ranks. The floor: ``pd``'s period
    plus each network's period of work with its bases resident, at the run's final ranks."""
    out: dict = {}
    for key, config in (("planar", cc.Config.preset("corrected")), ("spatial", cc.load_config("spatial-dual"))):
        model = cc.load_model(config.robot)
        periods = int(round((config.simulation.t_end - config.controller.t_on) * config.controller.rate))
        row: dict = {"periods": periods}
        for name in ("none", "pd", "rfnn-hinf"):
            c = config.with_changes({"controller": {"name": name}})
            row[f"{name}_s"] = _best_of(lambda c=c: cc.simulate(c, model), 2)
        with _built_controllers() as built:
            r = cc.simulate(config, model)
        row["ranks"] = r.meta["rfnn"]["peak_ranks"]
        row["period_us"] = row["rfnn-hinf_s"] / periods * 1e6
        row["networks_us"] = (row["rfnn-hinf_s"] - row["pd_s"]) / periods * 1e6
        row["rest_us"] = row["pd_s"] / periods * 1e6
        nets = _networks(built[-1])
        row["ranks_end"] = [[n.stats["r1"], n.stats["r2"]] for n in nets]
        row["networks_hot_us"] = sum(_network_hot_s(n, config.controller.period) for n in nets) * 1e6
        row["floor_us"] = row["rest_us"] + row["networks_hot_us"]
        row["period_over_floor"] = row["period_us"] / row["floor_us"]
        out[key] = row
    out["spatial_over_planar_scenario"] = out["spatial"]["rfnn-hinf_s"] / out["planar"]["rfnn-hinf_s"]
    return out


def bench_scaling(model, quick: bool) -> dict:
    """Per-step cost of the RFNN (output + update) vs rules 3^k and vs stored steps."""
    rng = np.random.default_rng(1)
    rows = []
    history = 9000  # mid-run of the 18 s controlled phase
    for k in (6, 8, 10, 12):
        args = (k, [-0.5, 0.0, 0.5], [0.5] * 3, 6, 1e-3)
        fast = RFNN(*args, kernel=bind_kernel(model.library), capacity=history + 8)
        for _ in range(history):
            mu = fast.memberships(rng.normal(scale=0.1, size=k))
            fast.update(mu, rng.normal(size=6), 1e-3)
        mu = fast.memberships(np.zeros(k))
        t_dual = per_call(lambda: fast.output(mu), min_time=0.2)
        row = {"inputs": k, "rules": 3**k, "dual_output_s_at_9000_terms": t_dual}
        if k <= (10 if not quick else 8):
            dense = DenseRFNN(*args)
            row["dense_step_s"] = per_call(lambda: (dense.output(mu), dense.update(mu, np.ones(6), 1e-3)), min_time=0.3)
            row["dense_over_dual"] = row["dense_step_s"] / t_dual
        rows.append(row)
    durations = []
    for algorithm in ("low-rank", "dual"):  # the network's two forms (bench/longrun.py: 200 s)
        first = len(durations)
        for t_end in (5.0, 10.0) if quick else (5.0, 10.0, 20.0, 40.0):
            c = cc.Config.preset("corrected").with_changes(
                {"simulation": {"t_end": t_end}, "controller": {"rfnn_algorithm": algorithm}}
            )
            t0 = time.perf_counter()
            cc.simulate(c, model)
            durations.append({"algorithm": algorithm, "t_end_s": t_end, "wall_s": time.perf_counter() - t0})
        for d in durations[first:]:
            d["over_shortest"] = d["wall_s"] / durations[first]["wall_s"]
    return {"rules": rows, "duration": durations}


def bench_sweep(quick: bool) -> dict:
    """Throughput of a Dask sweep (runs per minute) on a LocalCluster of 1 and 2 workers, and
    on 2 workers with the Python loop (``CAPTURE_CTRL_LOOP=python``, inherited by the workers):
    the baseline of the compiled loop."""
    from capture_ctrl.sweep import load_sweep, run_sweep

    n = 4 if quick else 8
    text = (f'[sweep]\nbase = "corrected"\nruns = {n}\nseed = 3\ncontrollers = ["rfnn-hinf"]\nt_end = 8.0\n'
            '[distributions]\n"load.m_l" = { dist = "uniform", low = 0.5, high = 2.0, mode = "factor" }\n')  # fmt: skip
    out = {}
    with tempfile.TemporaryDirectory() as d:
        path = pathlib.Path(d) / "s.toml"
        path.write_text(text)
        spec = load_sweep(path)
        for workers, loop in ((1, "compiled"), (2, "compiled"), (2, "python")):
            os.environ["CAPTURE_CTRL_LOOP"] = loop
            try:
                t0 = time.perf_counter()
                counts = run_sweep(spec, pathlib.Path(d) / f"w{workers}{loop}", n_workers=workers)
                wall = time.perf_counter() - t0
            finally:
                del os.environ["CAPTURE_CTRL_LOOP"]
            assert counts["computed"] == n
            key = f"workers_{workers}" + ("" if loop == "compiled" else "_python_loop")
            out[key] = {"wall_s": wall, "runs_per_min": 60 * n / wall}
    out["speedup_2_over_1"] = out["workers_2"]["runs_per_min"] / out["workers_1"]["runs_per_min"]
    out["compiled_over_python_loop"] = out["workers_2"]["runs_per_min"] / out["workers_2_python_loop"]["runs_per_min"]
    return out


def fmt_t(s: float) -> str:
    return f"{s * 1e6:9.1f} us" if s < 1e-2 else f"{s:9.3f} s "


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer sizes (a smoke run)")
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "bench" / "results.json")
    ap.add_argument("--table", action="store_true", help="only print the table of the results in --out again")
    ap.add_argument("--only", default=None, help="comma list of sections to run again (dynamics, control_period, "
                    "scenario, peers, startup, periods, codegen, build_scaling, scaling, sweep), the others kept from --out")  # fmt: skip
    args = ap.parse_args()
    if args.table:
        return table(json.loads(args.out.read_text()), args.out)
    cfg = cc.Config.preset("corrected")
    model = cc.load_model(cfg.params)
    q_cap = capture_pose(cfg.params, cfg.capture).q
    res = {"machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine()},
           "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}  # fmt: skip
    n_rfnn = int((cfg.simulation.t_end - cfg.controller.t_on) * cfg.controller.rate)
    sections = {"dynamics": lambda: bench_dynamics(model, q_cap, cfg.params),
                "control_period": lambda: bench_control_period(cfg, model),
                "scenario": lambda: bench_scenario("corrected", n_rfnn), "peers": lambda: bench_peers(model, args.quick),
                "startup": bench_startup, "periods": bench_periods, "codegen": bench_codegen, "build_scaling": bench_build_scaling,
                "scaling": lambda: bench_scaling(model, args.quick), "sweep": lambda: bench_sweep(args.quick)}  # fmt: skip
    only = args.only.split(",") if args.only else list(sections)
    unknown = sorted(set(only) - set(sections))
    if unknown:
        ap.error(f"--only: unknown sections {', '.join(unknown)} (known: {', '.join(sections)})")
    if args.only and not args.out.exists():
        ap.error(f"--only keeps the other sections of an earlier full run, and {args.out} does not exist: run "
                 "`python bench/run.py` once without --only")  # fmt: skip
    if args.only:  # each row's ratio is within one run: a section run again replaces its rows whole
        res = {**json.loads(args.out.read_text()), "created": res["created"], "machine": res["machine"]}
        res.setdefault("partial_runs", []).append({"sections": only, "created": res["created"]})
    for name in only:
        res[name] = sections[name]()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1) + "\n")
    return table(res, args.out)


def table(res: dict, out: pathlib.Path) -> int:
    """Print the results' table and write it beside ``out`` (results.md)."""
    d, cp, sc, cg = res["dynamics"], res["control_period"], res["scenario"], res["codegen"]
    lines = [
        "| measurement | ours | baseline | ratio (baseline / ours) | target |",
        "|---|---|---|---|---|",
        f"| closed-chain forward dynamics, per call | {fmt_t(d['fdyn']['compiled_ctypes_s'])} | lambdify {fmt_t(d['fdyn']['lambdify_s'])} | {d['fdyn']['lambdify_over_compiled']:.0f}x | >= 50x |",
        f"| same, vs Pinocchio (CRBA + RNEA + frame Jacobians, projected) | {fmt_t(d['fdyn']['compiled_ctypes_s'])} | {fmt_t(d['fdyn']['pinocchio_s'])} | {d['fdyn']['pinocchio_over_compiled']:.1f}x | > 1x |",
        f"| same, public API (argument checks, copies) | {fmt_t(d['fdyn']['compiled_public_api_s'])} | lambdify | {d['fdyn']['lambdify_s'] / d['fdyn']['compiled_public_api_s']:.0f}x | |",
        f"| M(q) | {fmt_t(d['M']['compiled_s'])} | lambdify {fmt_t(d['M']['lambdify_s'])}, CRBA {fmt_t(d['M']['pinocchio_crba_s'])} | {d['M']['lambdify_over_compiled']:.0f}x, {d['M']['pinocchio_over_compiled']:.1f}x | |",
        f"| H(q, qd) | {fmt_t(d['H']['compiled_s'])} | lambdify {fmt_t(d['H']['lambdify_s'])}, RNEA {fmt_t(d['H']['pinocchio_rnea_s'])} | {d['H']['lambdify_over_compiled']:.0f}x, {d['H']['pinocchio_over_compiled']:.1f}x | |",
        f"| one control period in the Python loop (RFNN 3^12 + H-inf + eq. 47 + 1 ms plant), mean | {fmt_t(cp['mean_s'])} | p99 {fmt_t(cp['p99_s'])} | | mean <= 500 us |",
        f"| paper scenario end to end (20 s, 1 kHz) | {fmt_t(sc['wall_s'])} | dense 3^12 RFNN alone, est. {fmt_t(sc['rfnn_dense_total_estimate_s'])} | {sc['dense_over_dual']:.0f}x (RFNN part) | <= 10 s |",
        f"| peak memory of that run | {sc['peak_rss_MB']:.0f} MB | | | <= 500 MB |",
        f"| code generation, cold / warm | {fmt_t(cg['cold_s'])} | warm {fmt_t(cg['warm_s'])} | {cg['cold_over_warm']:.0f}x | <= 60 s / <= 1 s |",
    ]
    pe = res["peers"]
    lines += [
        f"| 20 s free motion of the paper robot, compiled loop | {fmt_t(pe['free_motion_s'])} | Python loop "
        f"{fmt_t(pe['free_motion_python_s'])} | {pe['python_over_compiled_free']:.1f}x | |",
        f"| the paper's scenario (capture, 2 s free, rfnn-hinf to 20 s), compiled loop | {fmt_t(pe['scenario_s'])} | "
        f"Python loop {fmt_t(pe['scenario_python_s'])} | {pe['python_over_compiled_scenario']:.1f}x | |",
        f"| 20 s free motion of the paper robot | {fmt_t(pe['free_motion_s'])} | Pinocchio KKT + DOP853 (rtol 1e-10) "
        f"{fmt_t(pe['peer_free_motion_s'])} | {pe['peer_over_free']:.1f}x | >= 20x |",
        f"| same, DOP853 free phase ({pe['free_motion_steps']} steps; invariants kept to "
        f"{pe['free_motion_drift']:.1e}, q within {pe['free_motion_vs_rk4_q']:.1e} of RK4) | "
        f'{fmt_t(pe["free_motion_s"])} | `simulation.integrator = "rk4"` (20,000 steps of 1 ms) '
        f"{fmt_t(pe['free_motion_rk4_s'])} | {pe['rk4_over_free']:.1f}x | |",
        f"| the paper's scenario (capture, 2 s free, rfnn-hinf to 20 s) | {fmt_t(pe['scenario_s'])} | that free motion "
        f"{fmt_t(pe['peer_free_motion_s'])} | {pe['peer_over_scenario']:.2f}x | >= 2x |",
        f"| same two, whole processes (`import numpy` alone: {fmt_t(pe['process_import_numpy_s'])}) | free motion "
        f"{fmt_t(pe['process_free_motion_s'])}, scenario {fmt_t(pe['process_scenario_s'])} | Pinocchio script "
        f"{fmt_t(pe['process_peer_free_motion_s'])} | {pe['process_peer_over_free']:.1f}x, "
        f"{pe['process_peer_over_scenario']:.2f}x | >= 3x, >= 2x |",
    ]
    if "startup" in res:
        st = res["startup"]
        lines += [f"| start-up, `capture-ctrl {what}`, whole process | {fmt_t(st[f'{key}_s'])} | `python -c \"import "
                  f"numpy\"` {fmt_t(st['import_numpy_s'])} | {st[f'{key}_over_numpy']:.2f}x numpy's | <= {target}x |"
                  for key, what, target in (("help", "--help", 1.5), ("version", "--version", 1.5),
                                            ("show", "show run.npz", 1.5),
                                            ("simulate_1s_free", "simulate --no-control --t-end 1", 2.5))]  # fmt: skip
    if "periods" in res:
        pr = res["periods"]
        pl, sp = pr["planar"], pr["spatial"]

        def split(r: dict) -> str:
            return (
                f"{r['period_us']:.0f} us a period: plant, task and law {r['rest_us']:.0f} us, the networks "
                f"{r['networks_us']:.0f} us (peak ranks {r['ranks']})"
            )

        lines.append(f"| spatial-dual, 20 s under rfnn-hinf ({split(sp)}) | {fmt_t(sp['rfnn-hinf_s'])} | the paper's "
                     f"scenario ({split(pl)}) {fmt_t(pl['rfnn-hinf_s'])} | "
                     f"{pr['spatial_over_planar_scenario']:.1f}x the planar | <= 3x |")  # fmt: skip
        for r, what, target in ((pl, "the paper's scenario", ""), (sp, "spatial-dual", "<= 1.5x")):
            if "floor_us" in r:
                lines.append(f"| a control period of {what}, against its floor (`pd`'s period {r['rest_us']:.0f} us + "
                             f"the networks with their bases resident {r['networks_hot_us']:.0f} us, final ranks "
                             f"{r['ranks_end']}) | {r['period_us']:.0f} us | floor {r['floor_us']:.0f} us | "
                             f"{r['period_over_floor']:.2f}x the floor | {target} |")  # fmt: skip
    if "noisy_dual_s" in pe:
        lines.append(f"| `noisy` 20 s, low-rank network (bound {pe['noisy_low-rank_bound_rel']:.1e} relative; "
                     "the default `auto` takes the dual form here) "
                     f"| {fmt_t(pe['noisy_low-rank_s'])} | exact dual form {fmt_t(pe['noisy_dual_s'])} "
                     f"| {1 / pe['noisy_lowrank_over_dual']:.2f}x | >= 1x, bound <= 1e-9 |")  # fmt: skip
    bs = res["build_scaling"]

    def stages(b: dict) -> str:
        return ", ".join(f"{k} {b[f'{k}_s']:.1f} s" for k in ("derive", "emit", "compile") if f"{k}_s" in b)

    for slug, what in (("6g-6g", "two planar six-link arms"), ("s6g-6g", "two spatial six-joint arms")):
        lines.append(
            f"| cold build, {what} ({slug}: {stages(bs[slug])}) | {fmt_t(bs[slug]['wall_s'])} | paper robot "
            f"{fmt_t(bs['3g-3g']['wall_s'])} ({stages(bs['3g-3g'])}) | {bs[slug]['over_paper']:.1f}x slower | "
            f"{'<= 4x' if slug == '6g-6g' else '<= 8x'} |"
        )
    for row in res["scaling"]["rules"]:
        dense = (
            f"dense {fmt_t(row['dense_step_s'])}"
            if "dense_step_s" in row
            else "dense: 25 MB per step, see scenario row"
        )
        ratio = f"{row['dense_over_dual']:.0f}x" if "dense_over_dual" in row else ""
        lines.append(
            f"| RFNN 3^{row['inputs']} = {row['rules']} rules, W^T Phi at 9000 stored steps | {fmt_t(row['dual_output_s_at_9000_terms'])} | {dense} | {ratio} | |"
        )
    for row in res["scaling"]["duration"]:
        lines.append(
            f"| rfnn-hinf scenario ({row['algorithm']} network), t_end = {row['t_end_s']:g} s | {fmt_t(row['wall_s'])} | t_end = {res['scaling']['duration'][0]['t_end_s']:g} s | {row['over_shortest']:.2f}x | |"
        )
    sw = res["sweep"]
    lines.append(
        f"| Dask sweep, rfnn-hinf 8 s runs, 2 workers | {sw['workers_2']['runs_per_min']:.1f} runs/min | "
        f"1 worker {sw['workers_1']['runs_per_min']:.1f} runs/min | {sw['speedup_2_over_1']:.2f}x | |"
    )
    lines.append(
        f"| same, 2 workers, compiled loop | {sw['workers_2']['runs_per_min']:.1f} runs/min | Python loop "
        f"{sw['workers_2_python_loop']['runs_per_min']:.1f} runs/min | {sw['compiled_over_python_loop']:.2f}x | >= 3x |"
    )
    text = "\n".join(lines)
    print(text)
    (out.parent / "results.md").write_text(text + "\n")
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
