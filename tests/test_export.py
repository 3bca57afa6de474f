"""The exported C controller (issue 15): it compiles with the system compiler, and its
replay of a Python closed loop reproduces the torques; bad requests are one-line errors."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import capture_ctrl as cc
from capture_ctrl.cli import main

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                reason="needs make and a C compiler")  # fmt: skip


def _export(tmp_path, *extra, name="exp"):
    out = tmp_path / name
    assert main(["-q", "export-controller", "--out", str(out), "--t-end", "3.5", *extra]) == 0
    return out


def _check(out) -> subprocess.CompletedProcess:
    return subprocess.run(["make", "-s", "-j2", "-C", str(out), "check"], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    return _export(tmp_path_factory.mktemp("export"))


def test_make_check_replays_the_python_loop(exported):
    r = _check(exported)
    assert r.returncode == 0, r.stdout + r.stderr
    err = float(re.search(r"largest torque error (\S+) relative", r.stdout).group(1))
    assert err <= 1e-9 and "OK" in r.stdout
    assert re.search(r"step time \[us\]: mean \S+  p99 \S+  max \S+", r.stdout)
    rows = np.fromfile(exported / "replay.bin", dtype=np.int64, count=2)
    assert rows[0] == 1500 and rows[1] == 1 + 9 + 6 + 12 + 9  # 1.5 s at 1 kHz after t_on = 2 s


def test_replay_fails_on_a_changed_torque(exported, tmp_path):
    other = tmp_path / "tampered"
    shutil.copytree(exported, other)
    head = np.fromfile(other / "replay.bin", dtype=np.int64, count=2)
    data = np.fromfile(other / "replay.bin", dtype=np.float64, offset=16).reshape(head)
    data[700, -1] *= 1 + 1e-7  # one joint torque of one step
    with open(other / "replay.bin", "wb") as f:
        head.tofile(f)
        data.tofile(f)
    r = _check(other)
    assert r.returncode != 0 and "FAIL: torques differ" in r.stdout and "(step 700;" in r.stdout


def test_header_api_alone_runs_a_step(exported, tmp_path):
    """The minimal example of docs/export.md, compiled against the library."""
    text = (ROOT / "docs" / "export.md").read_text()
    example = re.search(r"```c\n(.*?)```", text, re.S).group(1)
    (tmp_path / "example.c").write_text(example)
    subprocess.run(["make", "-s", "-j2", "-C", str(exported), "libcapture_controller.a"], check=True, timeout=300)
    exe = tmp_path / "example"
    subprocess.run(["cc", "-std=c99", "-O2", f"-I{exported}", str(tmp_path / "example.c"),
                    str(exported / "libcapture_controller.a"), "-lm", "-o", str(exe)], check=True)  # fmt: skip
    r = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60, cwd=exported)
    assert r.returncode == 0, r.stdout + r.stderr
    tau = [float(v) for v in r.stdout.split()]
    assert len(tau) == 9 and all(np.isfinite(tau)) and max(map(abs, tau)) > 0


def test_a_controller_without_network_replays(tmp_path):
    out = _export(tmp_path, "--controller", "mu-only")
    assert "#define CC_NET_CAP 1 " in (out / "capture_controller_config.h").read_text()
    r = _check(out)
    assert r.returncode == 0, r.stdout + r.stderr


def test_a_tracking_run_with_recurrence_and_leakage_replays(tmp_path):
    cfg = cc.Config.preset("corrected").with_scenario("tracking")
    cfg = cfg.with_changes({"controller": {"recurrence": 0.2, "leakage": 0.5}, "scenario": {"move_start": 2.5}})
    path = tmp_path / "c.toml"
    cfg.to_toml(path)
    out = _export(tmp_path, "--config", str(path))
    r = _check(out)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize(
    "extra,match",
    [(["--controller", "pd"], "controller.name = 'pd' cannot be exported"),
     (["--max-rank", "0"], "--max-rank must be an integer in 1..729")],
)  # fmt: skip
def test_bad_requests_are_one_line_errors(tmp_path, capsys, extra, match):
    out = tmp_path / "x"
    assert main(["export-controller", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1 and not out.exists()


def test_an_existing_folder_is_kept_without_force(exported, tmp_path, capsys):
    keep = tmp_path / "keep"
    keep.mkdir()
    (keep / "mine.txt").write_text("x")
    assert main(["export-controller", "--out", str(keep), "--t-end", "2.1"]) == 2
    assert "use --force" in capsys.readouterr().err and [p.name for p in keep.iterdir()] == ["mine.txt"]
    a_file = tmp_path / "file"
    a_file.write_text("x")
    assert main(["export-controller", "--out", str(a_file), "--force"]) == 2
    assert "is not a folder" in capsys.readouterr().err and a_file.read_text() == "x"


@pytest.mark.parametrize("where", ["nan_recorded", "nan_then_finite"])
def test_replay_fails_on_a_nan_torque(exported, tmp_path, where):
    """A NaN is never overwritten by a later finite error (issue 23, A3)."""
    other = tmp_path / "nan"
    shutil.copytree(exported, other)
    head = np.fromfile(other / "replay.bin", dtype=np.int64, count=2)
    data = np.fromfile(other / "replay.bin", dtype=np.float64, offset=16).reshape(head)
    data[10 if where == "nan_then_finite" else -1, -2] = np.nan
    with open(other / "replay.bin", "wb") as f:
        head.tofile(f)
        data.tofile(f)
    r = _check(other)
    assert r.returncode != 0 and "not finite" in r.stdout, r.stdout


def test_force_replaces_only_an_earlier_export(exported, tmp_path, capsys, monkeypatch):
    """--force never deletes the working folder, its ancestors or a folder of other files (A2)."""
    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("keep me")
    (user / "replay.json").write_text("{}")
    monkeypatch.chdir(user)
    for target, match in [(".", "working folder or one of its ancestors"), ("..", "working folder or one of its"),
                          (str(user), "working folder"), (str(exported.parent), "no replay.json")]:  # fmt: skip
        assert main(["-q", "export-controller", "--out", target, "--force", "--t-end", "2.5"]) == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1, err
    monkeypatch.chdir(tmp_path)
    assert main(["-q", "export-controller", "--out", str(user), "--force", "--t-end", "2.5"]) == 2
    assert "its replay.json does not list the files of the export" in capsys.readouterr().err
    assert (user / "notes.txt").read_text() == "keep me" and exported.is_dir()
    again = tmp_path / "again"
    shutil.copytree(exported, again)
    (again / "replay").write_bytes(b"")  # what make check leaves is part of an export
    (again / "capture_controller.o").write_bytes(b"")
    for mine in ("model_mydriver.c", "main.o"):  # issue 35, B14: a user's files that look like an export's
        (again / mine).write_text("mine")
        assert main(["-q", "export-controller", "--out", str(again), "--force", "--t-end", "2.5"]) == 2
        assert f"holds files that are not an export's ({mine})" in capsys.readouterr().err
        assert (again / mine).read_text() == "mine"
        (again / mine).unlink()
    link = tmp_path / "link"  # issue 35, B13: a link to an earlier export: its folder is replaced, the link kept
    link.symlink_to(again)
    assert main(["-q", "export-controller", "--out", str(link), "--force", "--t-end", "2.5"]) == 0
    assert link.is_symlink() and (again / "replay.json").is_file() and not (again / "replay").exists()
    assert "replay.json" in json.loads((again / "replay.json").read_text())["files"]


THIRD_ARM = """[[robot.arms]]
name = "middle"
mount = { d = 1.062, psi = 1.5707963267948966 }
grip = { x = 0.0, y = -0.5, alpha = 1.5707963267948966 }
links = [
  { length = 1.2, mass = 6.0, inertia = 2.0, com = 0.5 },
  { length = 1.2, mass = 6.0, inertia = 2.0, com = 0.5 },
  { length = 0.5, mass = 2.5, inertia = 2.0, com = 0.5 },
]

[capture]"""


def test_a_robot_with_three_gripping_arms_exports_and_replays(tmp_path):
    """Issue 22: Omega is (n_f - 3) x (n - 3) = 3 x 9 there, sized by the export, not 3 x n_f."""
    robot = tmp_path / "three.toml"
    robot.write_text((ROOT / "robots" / "paper.toml").read_text().replace("[capture]", THIRD_ARM))
    out = tmp_path / "exp3"
    assert main(["-q", "export-controller", "--config", str(robot), "--out", str(out), "--t-end", "2.6"]) == 0
    r = _check(out)
    assert r.returncode == 0 and "OK" in r.stdout, r.stdout + r.stderr
    assert "#define CC_NJ 9" in (out / "capture_controller_config.h").read_text()


def test_a_redundant_robot_exports_its_null_space_law_and_replays(tmp_path):
    """Issue 22: n_f = 7 > 6: the law through the dynamically consistent inverse, with the
    null-space term toward the capture posture; the gains are the named cc_settings fields."""
    out = tmp_path / "red"
    cfg = ROOT / "robots" / "redundant.toml"
    assert main(["-q", "export-controller", "--config", str(cfg), "--out", str(out), "--t-end", "2.6"]) == 0
    header = (out / "capture_controller_config.h").read_text()
    assert "#define CC_REDUNDANT 1" in header and "#define CC_NF 7" in header
    assert "double K_null[2];" in header and "double K_p[6];" in header and "double E[7];" in header
    r = _check(out)
    assert r.returncode == 0 and "OK" in r.stdout, r.stdout + r.stderr


def test_a_replay_without_control_or_saturated_is_refused_and_killed_exports_are_cleaned(tmp_path, capsys):
    """Issue 23, C19-C21: no control period in the recorded run; a network that saturated
    (--max-rank 1) unless asked for; the temporary folder of a killed export."""
    out = tmp_path / "e"
    assert main(["-q", "export-controller", "--out", str(out), "--t-end", "1"]) == 2
    err = capsys.readouterr().err
    assert "ends at t = 1 s, before its first control period" in err and not out.exists()
    stale = tmp_path / ".e.999999999.abcdef.tmp"  # a writer that is gone
    stale.mkdir()
    (stale / "Makefile").write_text("")
    assert main(["-q", "export-controller", "--out", str(out), "--t-end", "2.3", "--max-rank", "1"]) == 2
    err = capsys.readouterr().err
    assert "network exceeded its tolerance" in err and "(a basis filled its capacity of 1;" in err
    assert "--allow-saturated" in err and not out.exists()
    assert not stale.exists()
    assert main(["-q", "export-controller", "--out", str(out), "--t-end", "2.3", "--max-rank", "1",
                 "--allow-saturated"]) == 0  # fmt: skip
    assert (out / "replay.json").is_file()


def test_the_export_verdict_is_the_certified_bound_and_names_its_cause():
    """Issue 35, F23: 1208 saturated periods with a bound of 5.06e-10 < 1e-9 (residuals at the
    rounding level) are within the tolerance; over it, the cause is the full basis or not."""
    from capture_ctrl.export import over_tolerance

    net = {"err_bound_rel": 5.06e-10, "tolerance": 1e-9, "saturated": 1208, "capacity": 87,
           "peak_ranks": [[61, 80], [60, 79]]}  # fmt: skip
    assert over_tolerance(net) is None
    assert "residuals at the rounding level were dropped, no basis being full; 1208" in over_tolerance(
        {**net, "err_bound_rel": 2e-9})  # fmt: skip
    assert "a basis filled its capacity of 87" in over_tolerance(
        {**net, "err_bound_rel": 2e-9, "peak_ranks": [[61, 87], [60, 79]]})  # fmt: skip


def test_the_capacity_is_measured_so_a_noisy_replay_keeps_its_bound(tmp_path):
    """Issue 25, item 4: the exported capacity comes from the recorded run's peak ranks, so the
    noisy scenario (which saturated the fixed 128) stays within its tolerance."""
    import json

    out = tmp_path / "noisy"
    assert main(["-q", "export-controller", "--scenario", "noisy", "--t-end", "3", "--out", str(out)]) == 0
    info = json.loads((out / "replay.json").read_text())
    net = info["rfnn"]
    assert net["saturated"] == 0 and net["err_bound_rel"] <= net["tolerance"]
    assert net["capacity"] >= 1.25 * max(net["peak_ranks"]) and net["capacity"] > max(net["peak_ranks"])
    r = _check(out)
    assert r.returncode == 0 and "OK" in r.stdout, r.stdout + r.stderr
