"""A small Monte Carlo sweep on a Dask LocalCluster: rows, failures, resume (issue 8)."""

from __future__ import annotations

import csv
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
    assert all(25 <= x[2].params.m_l <= 100 for x in a)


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
        ("[sweep]\nruns = 0\n", "sweep.runs must be an integer >= 1"),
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
