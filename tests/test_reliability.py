"""What an adversarial pass broke (issue 13): each case fails without its fix.

User errors: one line on stderr, exit 2, nothing written. Stopped runs: exit 1 with the
partial result. Interrupted runs: exit 130 / 143 with the partial result. Equivalent
inputs: identical physics.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import capture_ctrl as cc
from capture_ctrl import cli
from capture_ctrl.simulate import ClosureError


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err, match, expect=2):
    assert code == expect, err
    assert err.count("\n") == 1 and err.startswith("error: ") and "Traceback" not in err, err
    assert match in err, err


@pytest.fixture
def base_toml(tmp_path):
    p = tmp_path / "base.toml"
    cc.Config.preset("corrected").to_toml(p)
    return p


def _edit(path: Path, old_prefix: str, new_line: str, out: Path) -> Path:
    lines = [new_line if ln.startswith(old_prefix) else ln for ln in path.read_text().splitlines()]
    assert new_line in lines
    out.write_text("\n".join(lines) + "\n")
    return out


# --- equivalent inputs, identical physics ----------------------------------------------


@pytest.mark.parametrize("field,value,same_as", [("alpha_R", -math.pi, math.pi), ("alpha_L", 2 * math.pi, 0.0),
                                                 ("alpha_R", 3 * math.pi, math.pi)])  # fmt: skip
def test_equivalent_grip_angles_give_identical_runs(model, field, value, same_as):
    base = cc.Config.preset("corrected").with_changes({"simulation": {"t_end": 2.5}})
    a = cc.simulate(base.with_changes({"capture": {field: value}}), model)
    b = cc.simulate(base.with_changes({"capture": {field: same_as}}), model)
    assert np.array_equal(a.X, b.X) and np.array_equal(a.tau, b.tau)
    assert a.closure.max() < 1e-10  # the free phase's samples interpolate between projected steps


def test_weld_residual_is_compared_modulo_two_pi(model, capture_q):
    """The generated residual itself, at a parameter vector that bypasses Params' wrapping."""
    PARAM_NAMES = model.param_names

    weld = model.fn("weld")
    ql = model.q_l(capture_q)
    for name, shift in [("arm1.grip.alpha", -2 * math.pi), ("arm0.grip.alpha", 2 * math.pi),
                        ("arm0.grip.alpha", 1e6 * 2 * math.pi)]:  # fmt: skip
        p = model.p.copy()
        p[PARAM_NAMES.index(name)] += shift
        assert np.abs(weld(capture_q, ql, p)).max() < 1e-6, name
    q_proj = model.fn("project")(capture_q + 1e-3 * np.r_[np.zeros(6), 1, -1, 1], p)
    assert np.abs(weld(q_proj, model.q_l(q_proj), p)).max() < 1e-8  # the 1e6-turn angle keeps 1e-9 rad
    assert np.abs(q_proj - capture_q).max() < 3e-3  # Newton goes to the weld nearby, not 2 pi away


def test_a_large_grip_angle_is_a_valid_grip_and_a_huge_one_is_refused(model):
    """Issue 23, C18: above 1e15 rad an angle has no digit of its direction left."""
    c = cc.Config.preset("corrected").with_changes({"capture": {"alpha_L": 1e6 * 2 * math.pi},
                                                    "simulation": {"t_end": 2.2}})  # fmt: skip
    assert abs(c.params.alpha_L) < 1e-8
    assert cc.simulate(c, model).closure.max() < 1e-9
    with pytest.raises(cc.ConfigError, match=r"alpha_L = 1e\+300 \[rad\] is not a usable angle: above 1e\+15 rad"):
        cc.Config.preset("corrected").with_changes({"capture": {"alpha_L": 1e300}})


@pytest.mark.parametrize("changes,match", [
    ({"controller": {"leakage": 1000.0}}, r"controller.leakage \* period = 1000 1/s x 0.001 s = 1 must be < 1"),
    ({"controller": {"widths": [1e-300, 0.5, 0.5]}},
     r"widths\[0\] = 1e-300 is outside \|widths\[0\]\| in \[1e-06, 1e\+06\]"),
    ({"controller": {"recurrence": 1e300}}, r"recurrence = 1e\+300 is outside"),
    ({"scenario": {"noise_qd": 1e300}}, r"noise_qd = 1e\+300 is outside \|noise_qd\| in \[0, 1000\]"),
    ({"scenario": {"noise_X": [1e300] * 6}}, r"noise_X\[0\] = 1e\+300 is outside"),
])  # fmt: skip
def test_settings_whose_arithmetic_breaks_are_refused(changes, match):
    """Issue 23, B13, B14, C25: NaN at 2.002 s, an OverflowError or RuntimeWarnings before."""
    with pytest.raises(cc.ConfigError, match=match):
        cc.Config.preset("corrected").with_changes(changes)


def test_closure_guard_stops_the_run_and_keeps_the_partial_result(tmp_path, capsys, base_toml):
    cfg = _edit(base_toml, "max_closure =", "max_closure = 1e-18", tmp_path / "c.toml")
    out = tmp_path / "r.npz"
    code, _, err = run(capsys, "simulate", "--config", cfg, "--t-end", "2.5", "--out", out, "-q")
    one_line_error(code, err, "exceeds simulation.max_closure = 1e-18", expect=1)
    r = cc.SimResult.load(out)
    assert r.status == "incomplete" and not r.success and "max_closure" in r.message
    with pytest.raises(ClosureError):
        cc.simulate(cc.Config.from_toml(cfg).with_changes({"simulation": {"t_end": 2.5}}))


def test_max_position_covers_the_load(model):
    c = cc.Config.preset("corrected").with_changes({"simulation": {"t_end": 2.5, "max_position": 3.0}})
    r = cc.simulate(c, model, check=False)
    assert r.status == "incomplete" and "load position |x_l|, |y_l| = 4.128 m" in r.message
    assert len(r.t) == 1  # stopped at the first sample: the load starts at y = 4.13 m


# --- output paths checked before the work -----------------------------------------------


@pytest.fixture
def no_loop(monkeypatch):
    """Fails the test if a run's loop starts (what 'before any work' means; no timing)."""
    sim = importlib.import_module("capture_ctrl.simulate")  # the module (cc.simulate is the function)

    def started(*args, **kwargs):
        raise AssertionError("the run's loop started")

    monkeypatch.setattr(sim, "_loop", started)


@pytest.mark.parametrize("target,match", [("/proc/x.npz", "cannot write /proc/x.npz"),
                                          ("afile/x.npz", "afile is not a folder"),
                                          ("no/dir/x.npz", "folder no/dir does not exist")])  # fmt: skip
def test_bad_output_path_fails_before_the_run(tmp_path, capsys, monkeypatch, no_loop, target, match):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("")
    code, _, err = run(capsys, "simulate", "--out", target)
    one_line_error(code, err, match)


def test_config_init_into_a_missing_folder(tmp_path, capsys):
    code, _, err = run(capsys, "config", "init", tmp_path / "no" / "dir" / "x.toml")
    one_line_error(code, err, "does not exist")


def test_stale_temporaries_of_an_output_are_removed(tmp_path, capsys):
    out = tmp_path / "r.npz"
    stale = tmp_path / ".r.npz.999999999.abcdefgh.npz.tmp"
    stale.write_bytes(b"x" * 100)
    live = tmp_path / f".r.npz.{os.getpid()}.abcdefgh.npz.tmp"  # a writer still alive: kept
    live.write_bytes(b"x")
    assert run(capsys, "simulate", "--no-control", "--t-end", "0.1", "--out", out, "-q")[0] == 0
    assert not stale.exists() and live.exists()


# --- bounded work and bad values ---------------------------------------------------------


@pytest.mark.parametrize(
    "line,extra,match",
    [
        (("dt =", "dt = 1e-300"), [], "plant steps exceeds simulation.max_steps"),
        (("rate =", "rate = 1e300"), [], "must be a whole multiple of simulation.dt"),
        (("m0 =", "m0 = " + "9" * 400), [], "robot.m0 must be a finite number [kg], got an integer of 400 digits"),
        (None, ["--t-end", "1e9"], "1e+12 plant steps exceeds simulation.max_steps"),
        (None, ["--controller", "pd", "--t-end", "1e7"], "plant steps exceeds simulation.max_steps"),
        (("max_memory =", "max_memory = 1.0"), [], "more than simulation.max_memory = 1 MB"),
        (None, ["--t-end", "nan"], "--t-end: must be a finite number > 0"),
    ],
)
def test_bad_values_are_one_line_errors_before_any_work(tmp_path, capsys, base_toml, no_loop, line, extra, match):
    cfg = _edit(base_toml, line[0], line[1], tmp_path / "c.toml") if line else base_toml
    out = tmp_path / "x.npz"
    code, _, err = run(capsys, "simulate", "--config", cfg, *extra, "--out", out)
    one_line_error(code, err, match)
    assert not out.exists()


@pytest.mark.parametrize("content", [os.urandom(300), "[robot]\nm0 = 200.0\n".encode("utf-16")])
def test_binary_or_utf16_config_is_refused(tmp_path, capsys, content):
    p = tmp_path / "c.toml"
    p.write_bytes(content)
    code, _, err = run(capsys, "simulate", "--config", p, "--out", tmp_path / "x.npz")
    assert code == 2 and err.count("\n") == 1 and ("not UTF-8" in err or "not valid TOML" in err), err


# --- interruptions -----------------------------------------------------------------------


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_mid_run_keeps_the_partial_result(tmp_path, sig, code):
    out = tmp_path / "r.npz"
    # a pytest-xdist worker ignores SIGINT, and a child started so keeps ignoring it (as Python does for a
    # program run with SIGINT ignored): the run is started with the default disposition, as from a shell
    p = subprocess.Popen([sys.executable, "-m", "capture_ctrl.cli", "-v", "simulate", "--t-end", "200", "--out",
                          str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    import select

    # the run's "run started" line (-v) says its loop is under way, however slow the machine: no timing
    lines = []
    while not any("run started" in line for line in lines):
        assert select.select([p.stderr], [], [], 300)[0], f"no log line within 300 s after {lines}"
        lines.append(p.stderr.readline())
        assert lines[-1], f"the run ended before its loop: {lines}"
    assert p.poll() is None, p.communicate()
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == code, err
    assert f"interrupted by {signal.Signals(sig).name} (partial result saved)" in err
    r = cc.SimResult.load(out)
    assert r.status == "incomplete" and f"interrupted by {signal.Signals(sig).name}" in r.message
    assert 0 <= r.t[-1] < 200 and not list(tmp_path.glob(".*.tmp"))  # wherever the signal arrived


def test_interrupted_api_run_carries_its_partial_result(model, monkeypatch):
    """The Python loop (test_compiled_loop.py interrupts the compiled one)."""
    from capture_ctrl.plant import Plant

    calls = {"n": 0}
    real = Plant.step

    def step(self, x, tau, h):
        calls["n"] += 1
        if calls["n"] == 700:
            raise KeyboardInterrupt
        return real(self, x, tau, h)

    monkeypatch.setattr(Plant, "step", step)
    with pytest.raises(cc.Interrupted) as info:
        cc.simulate(
            cc.Config.preset("corrected").with_changes({"simulation": {"t_end": 2.0, "integrator": "rk4"}}),
            model,
            loop="python",
        )
    r = info.value.result
    assert r.status == "incomplete" and "interrupted by SIGINT" in r.message and r.t[-1] == pytest.approx(0.699)


# --- sweeps ------------------------------------------------------------------------------

SWEEP = """
[sweep]
base = "corrected"
runs = 2
seed = 7
controllers = ["no-compensation"]
t_end = 2.3

[distributions]
"load.m_l" = { dist = "uniform", low = 0.5, high = 2.0, mode = "factor" }
"""


@pytest.mark.parametrize(
    "dist,match",
    [
        ('{ dist = "normal", mean = 1.0, std = -0.1 }', "std must be >= 0"),
        ('{ dist = "uniform", low = 2.0, high = 1.0 }', "needs low <= high"),
        ('{ dist = "loguniform", low = 0.0, high = 1.0 }', "needs low > 0"),
        ('{ dist = "uniform", low = "a", high = 1.0 }', "low must be a number"),
        ('{ dist = "uniform", low = nan, high = 1.0 }', "low must be finite"),
        ('{ dist = "choice", values = [] }', "values must be a non-empty list"),
        ('{ dist = "choice", values = "outward" }', "values must be a non-empty list"),
        ('{ dist = "normal", mean = 1.0, sd = 3 }', "unknown key 'sd'"),
    ],
)
def test_bad_sweep_distributions_are_one_line_errors(tmp_path, capsys, dist, match):
    key = '"capture.elbow_L"' if "choice" in dist else '"load.m_l"'
    p = tmp_path / "s.toml"
    p.write_text(SWEEP.split("[distributions]")[0] + f"[distributions]\n{key} = {dist}\n")
    code, _, err = run(capsys, "sweep", "--config", p, "--out", tmp_path / "out")
    one_line_error(code, err, match)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("args,match", [(["--workers", "-1"], "must be an integer >= 1"),
                                        (["--workers", "0"], "must be an integer >= 1"),
                                        (["--workers", "100000"], "is more than 4 per core of this machine"),
                                        (["--scheduler", "not a url"], "is not a Dask scheduler address"),
                                        (["--scheduler", "tcp://10.255.255.1:8786"],
                                         "a plain tcp:// scheduler on another host lets anyone"),
                                        (["--tls-cert", "c.pem"], "go with --scheduler"),
                                        (["--scheduler", "tls://127.0.0.1:1", "--tls-cert", "c.pem"],
                                         "--tls-cert without --tls-ca-file, --tls-key"),
                                        (["--scheduler", "tls://127.0.0.1:1", "--tls-cert", "c", "--tls-key", "k",
                                          "--tls-ca-file", "nope.pem"], "--tls-ca-file nope.pem: not a readable file"),
                                        ])  # fmt: skip
def test_bad_sweep_options(tmp_path, capsys, args, match):
    p = tmp_path / "s.toml"
    p.write_text(SWEEP)
    code, _, err = run(capsys, "sweep", "--config", p, "--out", tmp_path / "out", *args)
    one_line_error(code, err, match)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("reply", [b"HTTP/1.1 400 Bad Request\r\n\r\n", b"", b"\x00" * 8])
def test_a_server_that_is_not_a_dask_scheduler_is_a_one_line_error(tmp_path, capsys, reply):
    """Issue 35, F22: Dask's client trusted the first 8 bytes as a frame length (an HTTP reply:
    3 EiB) and died allocating it. A loopback server answers as a web server would, closes
    at once, or claims an empty handshake."""
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def answer():
        with server:
            conn, _ = server.accept()
            with conn:
                conn.sendall(reply)

    threading.Thread(target=answer, daemon=True).start()
    p = tmp_path / "s.toml"
    p.write_text(SWEEP)
    code, _, err = run(capsys, "sweep", "--config", p, "--out", tmp_path / "out", "--scheduler",
                       f"tcp://127.0.0.1:{port}")  # fmt: skip
    one_line_error(code, err, f"tcp://127.0.0.1:{port}: the server there does not answer as a Dask scheduler")
    assert "MemoryError" not in err and not (tmp_path / "out").exists()


@pytest.mark.slow
def test_unreachable_scheduler_is_a_one_line_error(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(SWEEP)
    code, _, err = run(capsys, "sweep", "--config", p, "--out", tmp_path / "out", "--scheduler", "tcp://127.0.0.1:1")
    one_line_error(code, err, "cannot reach a Dask scheduler")
    assert not (tmp_path / "out").exists()  # issue 23, C16: a corrected spec into the same folder is not refused


def test_duplicate_sweep_controllers_and_a_corrupted_sweep_record(tmp_path, capsys):
    """Issue 23, C22 and C23."""
    p = tmp_path / "s.toml"
    p.write_text(SWEEP.replace('["no-compensation"]', '["pd", "pd"]'))
    code, _, err = run(capsys, "sweep", "--config", p, "--out", tmp_path / "out")
    one_line_error(code, err, "sweep.controllers names pd more than once")
    p.write_text(SWEEP)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "sweep.json").write_text("{ not json")
    code, _, err = run(capsys, "sweep", "--config", p, "--out", tmp_path / "out")
    one_line_error(code, err, "sweep.json is not a sweep record (JSONDecodeError); delete")


@pytest.mark.slow
def test_sweep_rerun_with_another_spec_is_refused_and_corrupt_runs_named(tmp_path, capsys):
    from capture_ctrl.sweep import load_sweep, run_sweep

    p, out = tmp_path / "s.toml", tmp_path / "out"
    p.write_text(SWEEP)
    first = run_sweep(load_sweep(p), out, n_workers=1)
    assert first["computed"] == 2
    assert run_sweep(load_sweep(p), out, n_workers=1)["reused"] == 2
    table = (out / "table.csv").read_text()
    for old, new in [("seed = 7", "seed = 8"), ("t_end = 2.3", "t_end = 2.4"), ("high = 2.0", "high = 3.0")]:
        q = tmp_path / "s2.toml"
        q.write_text(SWEEP.replace(old, new))
        code, _, err = run(capsys, "sweep", "--config", q, "--out", out)
        one_line_error(code, err, "holds a campaign of another sweep spec")
        assert (out / "table.csv").read_text() == table
    victim = sorted((out / "runs").glob("*.json"))[0]
    victim.write_text("{ not json")
    code, _, err = run(capsys, "sweep", "--config", p, "--out", out)
    one_line_error(code, err, f"{victim} is not a run record")
    # a run made by another library (or inputs) is recomputed, not reused
    victim.unlink()
    other = sorted((out / "runs").glob("*.json"))[0]
    row = json.loads(other.read_text())
    row["key"] = "0" * 64
    other.write_text(json.dumps(row))
    again = run_sweep(load_sweep(p), out, n_workers=1)
    assert again["computed"] == 2 and again["reused"] == 0


def test_a_full_disk_at_save_is_one_line_and_leaves_nothing(tmp_path):
    """Issue 23, B11: a file-size limit (as a full disk) while the result is written."""
    import subprocess
    import sys
    from pathlib import Path

    cli_path = Path(sys.executable).parent / "capture-ctrl"
    r = subprocess.run(["bash", "-c", f"ulimit -f 100; {cli_path} simulate --t-end 3 --out run.npz"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().startswith("error: cannot write run.npz: File too large; nothing was written")
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_the_network_memory_is_the_kernels_own_layout():
    """Issue 22: the estimate is the kernel's cc_lr_size, not a layout restated in Python."""
    from capture_ctrl.rfnn import LowRankRFNN, network_bytes
    from capture_ctrl.simulate import prepare

    model = cc.load_model()
    net = LowRankRFNN(12, [-0.5, 0, 0.5], [0.5] * 3, 6, 1.0, model.library, max_rank=729)
    assert network_bytes(model.library, 12, 3, 6, 729) == net.buffer.nbytes > 50 * 2**20
    with pytest.raises(cc.ConfigError, match=r"more than simulation.max_memory = 50 MB"):
        prepare(cc.Config.preset("corrected").with_changes({"simulation": {"max_memory": 50.0}}))
    prepare(cc.Config.preset("corrected").with_changes({"simulation": {"max_memory": 200.0}}))
