"""A small Monte Carlo sweep on a Dask LocalCluster: rows, failures, resume (issue 8)."""

from __future__ import annotations

import csv
import json
import os

import pytest

import capture_ctrl as cc
from capture_ctrl import cli
from capture_ctrl.sweep import load_sweep, run_sweep, sample_configs

SWEEP = """
[sweep]
base = "corrected"
runs = 3
seed = 7
controllers = ["no-compensation", "pd"]
t_end = 2.6

[distributions]
"load.m_l" = { dist = "uniform", low = 0.5, high = 2.0, mode = "factor" }
"capture.th_l_dot" = { dist = "normal", mean = -0.3, std = 0.1 }
"capture.y_l" = { dist = "choice", values = [4.1281, 9.0] }
"""


@pytest.fixture
def sweep_file(tmp_path):
    p = tmp_path / "sweep.toml"
    p.write_text(SWEEP)
    return p


def test_sampling_is_seeded_and_reproducible(sweep_file):
    a, b = sample_configs(load_sweep(sweep_file)), sample_configs(load_sweep(sweep_file))
    assert [x[1] for x in a] == [x[1] for x in b]
    assert len({x[1]["load.m_l"] for x in a}) == 3
    assert all(25 <= x[2].robot.target_mass <= 100 for x in a)


@pytest.mark.slow
def test_sweep_on_local_cluster_records_failures_and_resumes(sweep_file, tmp_path, capsys):
    out = tmp_path / "out"
    spec = load_sweep(sweep_file)
    first = run_sweep(spec, out, n_workers=2)
    assert first["total"] == 6 and first["computed"] == 6
    with open(out / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6
    unreachable = [r for r in rows if r["in:capture.y_l"] == "9.0"]
    assert unreachable and all(r["status"] == "error" and "UnreachablePoseError" in r["error"] for r in unreachable)
    assert any(r["status"] == "complete" for r in rows)
    assert all(int(r["pid"]) != os.getpid() for r in rows)  # run in the cluster's worker processes
    # interrupted sweep: one result lost -> only that one is recomputed
    victim = sorted((out / "runs").glob("*.json"))[0]
    kept = {p.name: p.read_text() for p in (out / "runs").glob("*.json") if p != victim}
    victim.unlink()
    again = run_sweep(spec, out, n_workers=1)
    assert again["computed"] == 1 and again["reused"] == 5
    assert all((out / "runs" / n).read_text() == t for n, t in kept.items())
    # the CLI resumes too (nothing left) and writes the summary
    code = cli.main(["sweep", "--config", str(sweep_file), "--out", str(out), "-q"])
    assert code == 0 and (out / "summary.png").exists() and (out / "worst.md").exists()


@pytest.mark.parametrize(
    "text,match",
    [
        ("[sweep]\nruns = 0\n", "sweep.runs must be an integer from 1 to 100000"),
        ("[sweep]\nruns = 100000000\n", "sweep.runs must be an integer from 1 to 100000"),
        (
            '[sweep]\nruns = 2\n[distributions]\n"load.mass" = {dist = "uniform", low = 1, high = 2}\n',
            "unknown parameter 'load.mass'",
        ),
        ('[sweep]\nruns = 2\n[distributions]\n"load.m_l" = {dist = "uniform", low = 1}\n', "is missing high"),
        (
            '[sweep]\nruns = 2\n[distributions]\n"load.m_l" = {dist = "uniform", low = -2, high = -1}\n',
            "sample 0 of the sweep is not a valid configuration: load.m_l must be > 0",
        ),
    ],
)
def test_bad_sweep_files(tmp_path, text, match):
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(cc.ConfigError, match=match):
        load_sweep(p)


@pytest.mark.slow
def test_sweep_on_a_separate_scheduler_and_workers_without_compiler(tmp_path, sweep_file):
    """Scheduler and worker started as processes of their own, from another folder, with
    no C compiler on the workers' PATH and an empty cache: the client ships the library."""
    import shutil
    import subprocess
    import sys
    import time

    from capture_ctrl.sweep import load_sweep, run_sweep

    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "CC"}
    worker_tmp = tmp_path / "worker-tmp"
    worker_tmp.mkdir()
    env.update(PATH=str(tmp_path / "nobin"), CAPTURE_CTRL_CACHE=str(tmp_path / "empty-cache"), TMPDIR=str(worker_tmp))
    assert shutil.which("cc", path=env["PATH"]) is None
    sched_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen([*dask, "--scheduler-file", str(sched_file), "--port", "0", "--no-dashboard"], cwd=work,
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]  # fmt: skip
    try:
        for _ in range(100):
            if sched_file.exists() and sched_file.stat().st_size > 0:
                break
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        worker = [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-dashboard"]
        log = open(tmp_path / "worker.log", "w")
        procs.append(subprocess.Popen(worker, cwd=work, env=env, stdout=log, stderr=log))
        spec = load_sweep(sweep_file)
        counts = run_sweep(spec, tmp_path / "out", scheduler=address)
        rows = [json.loads(p.read_text()) for p in (tmp_path / "out" / "runs").glob("*.json")]
        reachable = [r for r in rows if "UnreachablePoseError" not in r.get("error", "")]
        assert counts["computed"] == 6 and reachable
        assert all(r["status"] == "complete" for r in reachable), [r.get("error") for r in reachable]
        assert not (tmp_path / "empty-cache").exists() or not any((tmp_path / "empty-cache").rglob("*.so"))
        shipped = list(worker_tmp.glob("capture_ctrl-*/3g-3g/libccmodel_*.so"))  # ShipLibrary's copy, used
        assert len(shipped) == 1 and shipped[0].with_name("manifest.json").is_file()
        assert {r["pid"] for r in rows} - {os.getpid()} == {r["pid"] for r in rows}  # run by the worker process
        log.flush()
        assert "building the compiled model" not in (tmp_path / "worker.log").read_text()
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    assert not list(worker_tmp.glob("capture_ctrl-*"))  # the worker removed what it received (issue 26)


def _start_dask(tmp_path, port: int, tag: str) -> list:
    """A scheduler on ``port`` and one worker, as processes of their own."""
    import subprocess
    import sys
    import time

    log = open(tmp_path / f"dask-{tag}.log", "w")
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--port", str(port),
                              "--no-dashboard"], stdout=log, stderr=log)  # fmt: skip
    address = f"tcp://127.0.0.1:{port}"
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                               "--no-dashboard"], stdout=log, stderr=log)  # fmt: skip
    from dask.distributed import Client

    for _ in range(150):  # until the worker is connected
        try:
            with Client(address, timeout="2s") as c:
                if c.nthreads():
                    return [sched, worker]
        except OSError:
            pass
        time.sleep(0.2)
    raise RuntimeError("dask did not start")


@pytest.mark.slow
def test_a_lost_scheduler_stores_nothing_and_the_rerun_computes_the_rest(tmp_path):
    """Issue 23, A1: kill the scheduler mid-sweep. The sweep says so within seconds and exits
    non-zero; no lost run is stored; after a restart the rerun computes exactly the rest."""
    import socket
    import threading
    import time

    p = tmp_path / "long.toml"
    p.write_text(SWEEP.replace("runs = 3", "runs = 6").replace("t_end = 2.6", "t_end = 6.0").replace("9.0", "4.2"))
    spec, out = load_sweep(p), tmp_path / "out"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    procs = _start_dask(tmp_path, port, "first")
    address = f"tcp://127.0.0.1:{port}"

    def kill_after_two_runs():
        for _ in range(600):
            if len(list((out / "runs").glob("*.json"))) >= 2:
                break
            time.sleep(0.05)
        for proc in procs:
            proc.kill()

    killer = threading.Thread(target=kill_after_two_runs)
    killer.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(cc.CampaignIncomplete, match=r"\d+ of 12 runs were lost to the Dask cluster"):
            run_sweep(spec, out, scheduler=address)
        assert time.monotonic() - t0 < 90
    finally:
        killer.join()
        for proc in procs:
            proc.wait(timeout=30)
    stored = {q.name: json.loads(q.read_text()) for q in (out / "runs").glob("*.json")}
    assert 2 <= len(stored) < 12
    assert not [r for r in stored.values() if "Cancelled" in r.get("error", "") or "Comm" in r.get("error", "")]
    procs = _start_dask(tmp_path, port, "second")
    try:
        counts = run_sweep(spec, out, scheduler=address)
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.wait(timeout=30)
    assert counts["computed"] == 12 - len(stored) and counts["reused"] == len(stored)
    rows = [json.loads(q.read_text()) for q in (out / "runs").glob("*.json")]
    assert len(rows) == 12 and all(r.get("status") == "complete" for r in rows), [r.get("error") for r in rows]


@pytest.mark.slow
def test_a_cluster_without_workers_is_said_within_seconds(tmp_path):
    """Issue 23, A1: every worker gone: the sweep stops waiting after its grace period."""
    import socket
    import time

    from capture_ctrl import campaign

    p = tmp_path / "long.toml"
    p.write_text(SWEEP.replace("runs = 3", "runs = 4").replace("t_end = 2.6", "t_end = 8.0").replace("9.0", "4.2"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sched, worker = _start_dask(tmp_path, port, "noworker")
    try:
        worker.kill()
        worker.wait(timeout=30)
        t0 = time.monotonic()
        with pytest.raises(cc.CampaignIncomplete, match="no worker is connected to the scheduler"):
            run_sweep(load_sweep(p), tmp_path / "out", scheduler=f"tcp://127.0.0.1:{port}")
        assert time.monotonic() - t0 < campaign.NO_WORKER_GRACE + 30
        assert not list((tmp_path / "out" / "runs").glob("*.json"))
    finally:
        sched.kill()
        sched.wait(timeout=30)


def test_success_rates_have_wilson_intervals_and_tables_are_open(tmp_path):
    """Issue 26: 5 of 6 restored is 83 % with the Wilson interval 44-97 % (a textbook value:
    p = 5/6, z = 1.96); overlapping intervals are said; the table is also Parquet with list
    inputs split into columns."""
    import pandas as pd

    from capture_ctrl.sweep import _write_table, overlapping, plot_sweep, success_rates

    rows = [{"controller": "a", "restored": i < 5} for i in range(6)] + [{"controller": "b", "restored": True}] * 6
    rates = success_rates(rows)
    assert (rates["a"].successes, rates["a"].runs) == (5, 6)
    assert rates["a"].low == pytest.approx(0.4365, abs=5e-4) and rates["a"].high == pytest.approx(0.9699, abs=5e-4)
    assert rates["b"].high == 1.0 and overlapping(rates) == [("a", "b")]
    assert str(rates["a"]) == "83 % (5/6; 95 % CI 44-97 %)"
    runs = tmp_path / "runs"
    runs.mkdir()
    for i, r in enumerate(rows):
        record = {"run": f"{i:05d}-{r['controller']}", "status": "complete", "final_x0": 1e-3 / (i + 1),
                  "in:controller.K_p": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], **r}  # fmt: skip
        (runs / f"{record['run']}.json").write_text(json.dumps(record))
    _write_table(tmp_path)
    df = pd.read_parquet(tmp_path / "table.parquet")
    assert len(df) == 12 and "in:controller.K_p[5]" in df.columns and (df["in:controller.K_p[5]"] == 6.0).all()
    plot_sweep(tmp_path)
    worst = (tmp_path / "worst.md").read_text()
    assert "a: 83 % (5/6; 95 % CI 44-97 %)" in worst and "The intervals of a and b overlap" in worst


@pytest.mark.slow
def test_a_sweep_over_tls_with_generated_certificates(tmp_path, capsys):
    """Issue 35, E21: scheduler and worker as processes of their own that speak TLS only
    (certificates generated here); the sweep reaches them with --tls-*; without them, or
    over plain tcp://, it is refused in one line."""
    import subprocess
    import sys
    import time

    from distributed.security import Security

    sec = Security.temporary()  # a self-signed authority and certificate (the cryptography package)
    pem = {"ca": sec.tls_ca_file, "cert": sec.tls_client_cert, "key": sec.tls_client_key}
    for name, text in pem.items():
        (tmp_path / f"{name}.pem").write_text(text)
    tls = ["--tls-ca-file", str(tmp_path / "ca.pem"), "--tls-cert", str(tmp_path / "cert.pem"), "--tls-key",
           str(tmp_path / "key.pem")]  # fmt: skip
    sched_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "dask.log", "w")
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--protocol", "tls", "--host",
                               "127.0.0.1", "--port", "0", "--scheduler-file", str(sched_file), "--no-dashboard",
                               *tls], stdout=log, stderr=log)]  # fmt: skip
    try:
        for _ in range(300):
            if sched_file.exists() and sched_file.stat().st_size > 0:
                break
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tls://127.0.0.1:")
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                       "--no-dashboard", *tls], stdout=log, stderr=log))  # fmt: skip
        spec = tmp_path / "s.toml"
        spec.write_text(SWEEP.replace("runs = 3", "runs = 1").replace('"capture.y_l" = { dist = "choice", values = '
                                                                      '[4.1281, 9.0] }', ""))  # fmt: skip
        assert cli.main(["-q", "sweep", "--config", str(spec), "--out", str(tmp_path / "bare"), "--scheduler",
                         address]) == 2  # fmt: skip
        assert "tls:// needs --tls-ca-file, --tls-cert and --tls-key" in capsys.readouterr().err
        plain = address.replace("tls://", "tcp://")
        assert cli.main(["-q", "sweep", "--config", str(spec), "--out", str(tmp_path / "plain"), "--scheduler",
                         plain]) == 2  # fmt: skip
        err = capsys.readouterr().err
        assert "accepted the connection but sent no Dask handshake" in err, err
        assert cli.main(["-q", "sweep", "--config", str(spec), "--out", str(tmp_path / "out"), "--scheduler",
                         address, *tls]) == 0  # fmt: skip
        rows = [json.loads(p.read_text()) for p in (tmp_path / "out" / "runs").glob("*.json")]
        assert len(rows) == 2 and all(r["status"] == "complete" for r in rows), rows
        assert not (tmp_path / "bare").exists() and not (tmp_path / "plain").exists()
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=30)


@pytest.mark.slow
def test_retiring_a_worker_leaves_the_others_their_library_and_stores_no_fault(tmp_path, monkeypatch):
    """Issue 35, A3: two workers on one host each use their own copy of the shipped library;
    retiring one mid-sweep (its teardown removes its copy) leaves the other's, so no run
    fails with FileNotFoundError and none is stored as an error; after the cluster closes no
    copy is left."""
    import threading
    import time

    from dask.distributed import Client, LocalCluster

    from capture_ctrl.sweep import load_sweep, run_sweep

    worker_tmp = tmp_path / "tmp"
    worker_tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(worker_tmp))
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(SWEEP.replace("runs = 3", "runs = 6").replace('"capture.y_l" = { dist = "choice", values = '
                                                                       '[4.1281, 9.0] }', ""))  # fmt: skip
    out = tmp_path / "out"
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    retired = {}

    def retire_one():
        for _ in range(1200):
            if (out / "runs").is_dir() and any((out / "runs").glob("*.json")):
                break
            time.sleep(0.05)
        retired["copies"] = sorted(p.name for p in worker_tmp.glob("capture_ctrl-*"))
        retired["result"] = client.retire_workers([next(iter(client.scheduler_info()["workers"]))])

    try:
        helper = threading.Thread(target=retire_one)
        helper.start()
        counts = run_sweep(load_sweep(spec_file), out, scheduler=cluster.scheduler_address)
        helper.join(timeout=120)
        rows = [json.loads(p.read_text()) for p in (out / "runs").glob("*.json")]
        assert counts["computed"] == 12 and len(rows) == 12 and retired["result"]
        assert all(r["status"] == "complete" for r in rows), [r.get("error") for r in rows]
        assert len(retired["copies"]) == 2  # one copy per worker process
    finally:
        client.close()
        cluster.close()
    assert not list(worker_tmp.glob("capture_ctrl-*"))


def test_a_sweep_says_its_progress_and_the_dashboard_in_lines_a_log_keeps(sweep_file, tmp_path, capsys):
    """Issue 37, item 4: off a terminal, the sweep writes lines (runs done of the total,
    failures, time and what is left) and the address of the Dask dashboard, which answers."""
    import re
    import urllib.request

    from capture_ctrl.campaign import Progress

    assert cli.main(["sweep", "--config", str(sweep_file), "--out", str(tmp_path / "out"), "--workers", "2"]) == 0
    err = capsys.readouterr().err
    assert "campaign: 6 runs on the dask backend" in err
    with open(tmp_path / "out" / "table.csv") as f:
        bad = sum(r["status"] != "complete" for r in csv.DictReader(f))
    assert bad >= 2 and re.search(rf"campaign: 6/6 runs \({bad} failed\) in \d+ s\n", err), err
    link = re.search(r"campaign: Dask dashboard (http://\S+)", err)
    assert link, err
    lines = []
    p = Progress(
        4, bar=False, stream=type("S", (), {"write": lambda self, s: lines.append(s), "flush": lambda self: 0})()
    )
    p.t0 = 0.0
    p.update(False)
    assert p.line(p.t0 + 10.0) == "1/4 runs (0 failed) in 10 s, about 30 s left"
    with pytest.raises(OSError):  # the dashboard went with its cluster: it was a real server
        urllib.request.urlopen(link.group(1), timeout=2)
