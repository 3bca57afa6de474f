"""The report explains itself (issue 16): findings computed from the runs, captions, a
self-contained HTML file, rendered in a real headless browser when one is installed."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from capture_ctrl import cli


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    assert cli.main(["compare", "--controllers", "rfnn-hinf,no-compensation,mu-only", "--t-end", "6",
                     "--out-dir", str(out), "--force", "-q"]) == 0  # fmt: skip
    assert cli.main(["plot", "--results", str(out), "--no-gif", "-q"]) == 0
    assert cli.main(["report", "--results", str(out), "-q"]) == 0
    return out


def test_findings_are_computed_from_the_runs(report_dir):
    text = (report_dir / "report.md").read_text()
    assert text.index("## Findings") < text.index("## Metrics") < text.index("## Parameters")
    findings = text.split("## Findings")[1].split("## Scenario")[0]
    # 6 s runs have not settled: the findings must say so rather than repeat the 20 s result
    assert "does **not** restore the capture pose" in findings
    assert "What the RFNN adds to mu" in findings and "y0" in findings
    assert "This run is not the paper's scenario" not in findings  # simulation.t_end is not a scenario setting
    assert "X_d = the capture pose (regulation)" in text and "robot at rest" in text


def test_figures_carry_the_paper_figure_and_a_caption(report_dir):
    text = (report_dir / "report.md").read_text()
    for fig in ("Fig. 4", "Fig. 8", "Fig. 10", "Fig. 14", "Fig. 9"):
        assert f"### {fig} of the paper" in text
    assert "The paper's 2 s values are marked" in text


def test_html_is_self_contained(report_dir):
    html = (report_dir / "report.html").read_text()
    assert 'src="data:image/png;base64,' in html
    assert not re.search(r'src="(?!data:)', html)  # no relative image paths
    assert "overflow-x:auto" in html  # wide tables scroll instead of overflowing the page


def test_html_renders_in_headless_chromium(report_dir, tmp_path):
    names = ("chromium", "chromium-browser", "chromium-headless-shell", "google-chrome", "headless_shell")
    browser = next((shutil.which(n) for n in names if shutil.which(n)), None)  # issue 23, C26
    if browser is None:
        pytest.skip("no Chromium on this machine (apt-get install chromium); the HTML checks above still ran")
    shot = tmp_path / "page.png"
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run",
             f"--user-data-dir={tmp_path / 'profile'}"]  # fmt: skip
    dom = subprocess.run([browser, *flags, "--dump-dom", (report_dir / "report.html").as_uri()],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert "Findings" in dom.stdout and "data:image/png" in dom.stdout
    subprocess.run([browser, *flags, f"--screenshot={shot}", "--window-size=1200,2000",
                    (report_dir / "report.html").as_uri()], capture_output=True, timeout=120)  # fmt: skip
    assert shot.is_file() and shot.stat().st_size > 10_000


@pytest.mark.parametrize("change,what", [(["--t-end", "2.5"], "lengths"), (["--scenario", "disturbed"], "scenarios"),
                                         (["--config", "single-arm"], "robots")])  # fmt: skip
def test_runs_of_different_robots_scenarios_or_lengths_are_not_mixed(report_dir, tmp_path, capsys, change, what):
    """Issue 23, A4: report and plot refuse a folder whose runs cannot be compared."""
    mixed = tmp_path / "mixed"
    shutil.copytree(report_dir / "runs", mixed / "runs")
    if change[0] == "--config":
        from pathlib import Path

        change = ["--config", str(Path(__file__).resolve().parents[1] / "robots" / "single-arm.toml")]
    code = cli.main(["simulate", *change, "--controller", "pd", "--out", str(mixed / "runs" / "pd.npz"), "-q"])
    assert code in (0, 1)
    capsys.readouterr()
    for argv in (["report", "--results", str(mixed)], ["plot", "--results", str(mixed), "--no-gif"]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert f"mixes runs of different {what}" in err and "pd.npz" in err and err.count("\n") == 1, err
    assert not (mixed / "report.md").exists() and not (mixed / "figures").exists()


def test_the_report_of_another_robot_is_that_robots_report(tmp_path):
    """Issue 22: no 'reproduction', no paper figure numbers, no paper claims, no raw dicts;
    settings that differ as a table, arms' names on the torques."""
    from pathlib import Path

    robot = Path(__file__).resolve().parents[1] / "robots" / "asymmetric.toml"
    out = tmp_path / "asym"
    assert cli.main(["compare", "--config", str(robot), "--controllers", "rfnn-hinf,no-compensation", "--t-end", "4",
                     "--out-dir", str(out), "-q"]) == 0  # fmt: skip
    assert cli.main(["plot", "--results", str(out), "--no-gif", "-q"]) == 0
    assert cli.main(["report", "--results", str(out), "-q"]) == 0
    text = (out / "report.md").read_text()
    assert text.startswith("# capture_ctrl report: robot `3g-3g`: left (3 links, gripping), right (3 links, gripping)")
    for paper_only in ("reproduction", "of the paper\n", "Figs. 10-14", "paper's 2 s", "is marked"):
        assert paper_only not in text, paper_only
    assert not re.search(r"\{'|\[\{", text)  # no Python dict or list of dicts
    assert "| setting | this run | default |" in text and "| simulation" not in text
    assert "| arm | mount d [m], psi [rad] |" in text


def test_compare_exits_1_when_a_run_stopped_and_keeps_it(tmp_path, capsys):
    out = tmp_path / "stop"
    code = cli.main(["compare", "--controllers", "no-compensation", "--t-end", "3", "--out-dir", str(out), "-q",
                     "--config", "corrected"])  # fmt: skip
    assert code == 0
    import capture_ctrl as cc

    cfg = cc.Config.preset("corrected").with_changes({"simulation": {"max_rate": 0.05, "t_end": 3.0}})
    p = tmp_path / "c.toml"
    cfg.to_toml(p)
    capsys.readouterr()
    code = cli.main(["compare", "--config", str(p), "--controllers", "no-compensation", "--out-dir", str(out),
                     "--force", "-q"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1 and "runs stopped before t_end: no-compensation (partial results kept)" in err
    assert (out / "runs" / "no-compensation.npz").is_file()
    assert cli.main(["report", "--results", str(out), "-q"]) == 0
    assert "- **no-compensation stopped** at t = " in (out / "report.md").read_text()


def test_a_reader_of_the_paper_finds_units_symbols_one_format_results_and_a_citation(report_dir):
    """Issue 37, item 5: every column has its unit, the parameters their meaning and unit
    with subscripts apart, one number format per column, the same word for the same thing
    in every file, captions that state the result, and BibTeX of the paper and the software."""
    from capture_ctrl import __version__
    from capture_ctrl.metrics import metrics
    from capture_ctrl.results import load_runs

    text = (report_dir / "report.md").read_text()
    tables = [block for block in text.split("\n\n") if block.startswith("| controller")]
    assert len(tables) == 2
    for block in tables:
        header, _, *rows = block.splitlines()
        for name in header.strip("|").split("|")[3:] if "status" in header else header.strip("|").split("|")[1:]:
            assert re.search(r"\[[^\]]+\]", name), name  # a unit in every numeric column's header
        cells = [row.strip("|").split("|") for row in rows]
        for j in range(1, len(cells[0])):
            column = [c[j].strip() for c in cells]
            if all(re.fullmatch(r"-?[\d.]+(e[+-]\d+)?", v) for v in column):
                assert len({"e" in v for v in column}) == 1, column  # one format per column
    assert "| `I_1` | central inertia of link 1 (left arm) | 5 | kg m^2 |" in text
    assert "| `l_1` | length of link 1 (left arm) | 2 | m |" in text
    assert "| `m_l` | mass of the target | 50 | kg |" in text
    metrics_md = (report_dir / "metrics.md").read_text()
    assert "| yes |" in metrics_md or "| no |" in metrics_md
    assert not re.search(r"\| [01] \|\n", metrics_md)  # restored in words, as in the report
    runs = load_runs(report_dir)
    m = metrics(runs["no-compensation"])
    said = "returns to within" if m["restored"] else "does not restore the capture pose"
    fig10 = text.split("### Fig. 10 of the paper")[1].split("###")[0]
    assert f"Here no-compensation {said}" in fig10 and "look whether" not in text
    cite = text.split("## Cite this")[1]
    assert "@article{cheng2020fuzzy," in cite and "doi     = {10.1109/JAS.2018.7511180}" in cite
    assert f"version = {{{__version__}}}" in cite and cite.count("{") == cite.count("}")


def _build_errors(stderr: str) -> list[str]:
    """The error lines of a Sphinx build's stderr, without the Jupyter kernel's shutdown
    noise: tornado's "Uncaught exception in ZMQStream callback" and the traceback it prints
    (a race in the kernel's I/O loop as a notebook's kernel stops, seen under load; a cell's
    error fails the build itself, nb_execution_raise_on_error)."""
    out, noise = [], False
    for line in stderr.splitlines():
        if "Uncaught exception in ZMQStream callback" in line:
            noise = True
            continue
        part_of_it = line.startswith((" ", "Traceback", "During handling", "The above exception"))
        if noise and (part_of_it or re.match(r"[\w.]+(Error|Exception)\b", line)):
            continue
        noise = False
        if "ERROR" in line or "Traceback" in line:
            out.append(line)
    return out


def test_the_build_errors_leave_out_only_the_kernels_shutdown_noise():
    noise = ("ERROR:tornado.general:Uncaught exception in ZMQStream callback\nTraceback (most recent call last):\n"
             '  File "x.py", line 1, in f\n    g()\nzmq.error.ZMQError: Socket operation on non-socket\n')  # fmt: skip
    assert _build_errors(noise) == []
    real = "docs/x.md:3: ERROR: Unknown directive type\nTraceback (most recent call last):\n"
    assert _build_errors(noise + real) == real.splitlines()


@pytest.mark.slow
def test_the_docs_site_renders_the_guide_and_runs_every_tutorial(tmp_path):
    """Issue 37, item 6: ``make docs``'s build: the guide pages from docs/*.md, the API pages,
    and each tutorial notebook executed (its outputs in the page), with no error."""
    import sys
    from pathlib import Path

    pytest.importorskip("myst_nb")
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "site"
    command = [sys.executable, "-m", "sphinx", "-q", "--keep-going", "-b", "html", str(root / "docs"), str(out), "-d",
               str(tmp_path / "doctrees")]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=1500)
    assert done.returncode == 0, done.stderr[-2000:]
    errors = _build_errors(done.stderr)
    assert not errors, errors
    for page in ("model", "robots", "controller", "architecture", "api/runtime"):
        assert (out / f"{page}.html").is_file(), page
    for name in ("quickstart", "parameters", "own-robot", "urdf-satellite", "sweep", "exported-controller"):
        html = (out / "tutorials" / f"{name}.html").read_text()
        assert "cell_output" in html, name  # executed: its outputs are in the page
    assert "same library: True" in (out / "tutorials" / "parameters.html").read_text()
    assert "replay" in (out / "tutorials" / "exported-controller.html").read_text().lower()
    assert not list((root / "docs" / "tutorials").glob("*.toml"))  # the tutorials ran in a scratch folder
