"""The staged build cache: generate / build / load, reuse, what invalidates it, tampering.

Every edit of ``generated/`` below must end in a clear refusal or a rebuild, never in a
crash, a traceback or a silently different model.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import capture_ctrl as cc
import capture_ctrl_core
from capture_ctrl_codegen import pipeline
from capture_ctrl_core import manifest as mf
from capture_ctrl_core.errors import CaptureCtrlError, CodegenError
from capture_ctrl_core.loader import load
from capture_ctrl_core.structure import PAPER

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def built_dir(tmp_path_factory, model):
    """A private copy of the project's valid build (copying avoids a cold build)."""
    d = tmp_path_factory.mktemp("cache")
    src = model.library.directory
    for name in [mf.MANIFEST, model.library.manifest["library"]]:
        shutil.copy2(src / name, d / name)
    return d


def _copy(built_dir: Path, tmp_path: Path) -> Path:
    d = tmp_path / "c"
    shutil.copytree(built_dir, d)
    return d


def _edit_manifest(d: Path, edit) -> None:
    m = json.loads((d / mf.MANIFEST).read_text())
    edit(m)
    (d / mf.MANIFEST).write_text(json.dumps(m))


def test_warm_check_builds_and_rewrites_nothing(built_dir):
    before = {p: p.stat().st_mtime_ns for p in built_dir.rglob("*") if p.is_file()}
    r = pipeline.ensure_built(built_dir)
    assert not r.built
    assert {p: p.stat().st_mtime_ns for p in built_dir.rglob("*") if p.is_file()} == before


def test_codegen_error_is_a_capture_ctrl_error():
    assert issubclass(cc.CodegenError, cc.CaptureCtrlError) and cc.CodegenError is CodegenError
    assert cc.CaptureCtrlError is CaptureCtrlError


def test_valid_cache_loads_without_a_compiler(built_dir, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(CodegenError, match="no C compiler"):
        pipeline.find_compiler()
    r = pipeline.ensure_built(built_dir)
    assert not r.built and r.library.hash == mf.build_key().digest


def test_simulate_runs_with_a_valid_cache_and_no_compiler_on_path(built_dir, tmp_path):
    root = tmp_path / "cache"
    shutil.copytree(built_dir, root / PAPER.slug)  # the cache root holds a folder per structure
    env = {k: v for k, v in os.environ.items() if k != "CC"}
    env.update(PATH=str(tmp_path), CAPTURE_CTRL_CACHE=str(root))
    out = tmp_path / "r.npz"
    cmd = [sys.executable, "-m", "capture_ctrl.cli", "simulate", "--t-end", "2.1", "--out", str(out), "-q"]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert out.exists() and "building" not in p.stderr


def test_manifest_records_ports_and_hash(model):
    m = model.library.manifest
    assert m["hash"] == mf.build_key().digest
    assert m["param_names"][0] == "base.mass" and len(m["param_names"]) == 38
    assert m["structure"] == PAPER.as_json()
    assert m["functions"]["M"]["outputs"] == [["M", [9, 9]]]
    assert m["functions"]["H"]["inputs"] == [["q", [9, 1]], ["qd", [9, 1]], ["p", [38, 1]]]
    assert set(m["tools"]) >= {"sympy", "casadi", "cc"}


def test_generated_parameter_order_is_the_runtimes(model):
    """The library's own report, the manifest, the derivation's symbols and the runtime's
    vector agree, and every flat parameter of the paper's robot lands in it."""
    from capture_ctrl_codegen.derive import derive

    reported = model.library.symbol("cc_describe")
    reported.restype = __import__("ctypes").c_char_p
    names = list(PAPER.param_names())
    assert json.loads(reported().decode())["param_names"] == names == model.library.manifest["param_names"]
    assert [str(s) for s in derive(PAPER).p] == [n.replace(".", "_") for n in names]
    assert list(model.param_names) == names
    P = cc.Params.paper().replace(m0=123.0, d_L=0.7, alpha_R=2.0, l5=1.9)
    v = dict(zip(names, cc.load_model(P).p))
    assert (v["base.mass"], v["arm0.grip.x"], v["arm1.grip.alpha"], v["arm1.link1.length"]) == (123.0, -0.7, 2.0, 1.9)


def test_key_covers_exactly_the_generation_sources(tmp_path):
    roots = {"capture_ctrl_codegen": tmp_path / "codegen", "capture_ctrl_core": tmp_path / "core"}
    for path in roots.values():
        shutil.copytree(ROOT / path.name, path, ignore=shutil.ignore_patterns("__pycache__"))
    key = mf.build_key(roots).digest
    assert key == mf.build_key().digest
    for name in ("codegen/lambdified.py", "codegen/pipeline.py", "codegen/__main__.py", "core/loader.py"):
        path = tmp_path / name  # reference backend, build driver, loader: not the generated code
        path.write_text(path.read_text() + "\n# edited\n")
        assert mf.build_key(roots).digest == key, name
    for name in ("codegen/derive.py", "codegen/emit.py", "codegen/composites.py", "core/layout.py",
                 "core/structure.py", "core/kernels/rfnn.c"):  # fmt: skip
        changed = tmp_path / f"edit_{name.replace('/', '_')}"
        shutil.copytree(tmp_path, changed, ignore=shutil.ignore_patterns("edit_*"))
        path = changed / name
        path.write_text(path.read_text() + ("\n/* edited */\n" if name.endswith(".c") else "\n# edited\n"))
        edited = {k: changed / v.name for k, v in roots.items()}
        assert mf.build_key(edited).digest != key, name


@pytest.mark.parametrize(
    "edit,match",
    [
        (lambda m: m["param_names"].reverse(), "param_names"),
        (lambda m: m["param_names"].__setitem__(slice(0, 2), ["m1", "m0"]), "param_names"),
        (lambda m: m["functions"]["M"]["outputs"][0].__setitem__(1, [9, 8]), "functions"),
        (lambda m: m["functions"]["step"]["inputs"][0].__setitem__(1, [3, 1]), "functions"),
        (lambda m: m.__setitem__("symbol_prefix", "xx_"), "symbol_prefix"),
        (lambda m: m.__setitem__("hash", "0" * 64), "another derivation"),
        (lambda m: m.__setitem__("library", "../outside/libccmodel_x.so"), "inside the cache"),
        (lambda m: m.__setitem__("library", "/tmp/libccmodel_x.so"), "inside the cache"),
        (lambda m: m.pop("functions"), "'functions' is missing"),
        (lambda m: m.__setitem__("format", "2"), "'format' is missing or not a int"),
        (lambda m: m.__setitem__("library_sha256", "0" * 64), "SHA-256"),
        (lambda m: m.__setitem__("machine", "vax"), "built for vax"),
    ],
)
def test_edited_manifest_is_refused_not_trusted(built_dir, tmp_path, edit, match):
    d = _copy(built_dir, tmp_path)
    _edit_manifest(d, edit)
    with pytest.raises(CodegenError, match=match):
        load(d, mf.build_key().digest)


@pytest.mark.slow  # a cold build of the paper robot; the refusal alone is test_edited_manifest_is_refused_not_trusted
def test_edited_manifest_is_rebuilt_by_generate_not_reported_up_to_date(built_dir, tmp_path, capsys):
    d = _copy(built_dir, tmp_path)
    _edit_manifest(d, lambda m: m["param_names"].reverse())
    log: list[str] = []
    with pytest.raises(CodegenError, match="param_names"):  # the check refuses, then a rebuild would start
        load(d, mf.build_key().digest)
    r = None
    if shutil.which("cc") or shutil.which("gcc"):
        r = pipeline.ensure_built(d, log=log.append)
        assert r.built and log[0].startswith("building the compiled model")
        assert r.library.manifest["param_names"] == json.loads((built_dir / mf.MANIFEST).read_text())["param_names"]


def _manifest_replaced_by_a_folder(built_dir: Path, tmp_path: Path) -> Path:
    d = _copy(built_dir, tmp_path)
    (d / mf.MANIFEST).unlink()
    (d / mf.MANIFEST).mkdir()
    (d / mf.MANIFEST / "x").write_text("x")
    return d


def test_manifest_replaced_by_a_folder_is_refused(built_dir, tmp_path):
    with pytest.raises(CodegenError, match="not a file"):
        load(_manifest_replaced_by_a_folder(built_dir, tmp_path))


@pytest.mark.slow  # a cold build of the paper robot
def test_manifest_replaced_by_a_folder_is_rebuilt(built_dir, tmp_path):
    d = _manifest_replaced_by_a_folder(built_dir, tmp_path)
    r = pipeline.ensure_built(d)
    assert r.built and (d / mf.MANIFEST).is_file()


def test_damaged_library_in_the_cli_is_rebuilt_with_a_note_on_stderr(built_dir, tmp_path):
    d = _copy(built_dir, tmp_path)
    lib = d / json.loads((d / mf.MANIFEST).read_text())["library"]
    lib.write_bytes(lib.read_bytes()[:1000])
    (d / ".build.999999999.abcd.tmp").mkdir()  # a killed build's leftovers
    (d / ".manifest.json.999999999.abcd.json.tmp").write_text("{")
    out = tmp_path / "r.npz"
    root = tmp_path / "root"
    root.mkdir()
    d = Path(shutil.move(d, root / PAPER.slug))
    env = {**os.environ, "CAPTURE_CTRL_CACHE": str(root)}
    p = subprocess.run([sys.executable, "-m", "capture_ctrl.cli", "simulate", "--t-end", "0.1", "--out", str(out)],
                       env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert "building the compiled model" in p.stderr.splitlines()[0] and "SHA-256" in p.stderr.splitlines()[0]
    assert not list(d.glob(".*.tmp"))


@pytest.mark.slow
def test_tampered_library_is_detected_and_rebuilt_once_under_concurrency(built_dir, tmp_path):
    d = _copy(built_dir, tmp_path)
    manifest = json.loads((d / mf.MANIFEST).read_text())
    lib = d / manifest["library"]
    data = bytearray(lib.read_bytes())
    data[len(data) // 2] ^= 0xFF
    lib.write_bytes(bytes(data))
    with pytest.raises(CodegenError, match="SHA-256"):
        load(d, manifest["hash"])
    results = []
    threads = [threading.Thread(target=lambda: results.append(pipeline.ensure_built(d))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(r.built for r in results) == [False, True]  # one build, both succeed
    assert load(d, manifest["hash"]).hash == manifest["hash"]
    assert not list(d.glob(".*.tmp"))


@pytest.mark.slow  # a cold generate and build of the paper robot
def test_stages_run_alone(tmp_path, model):
    """generate needs no compiler, build no SymPy state, load neither; each is timed."""
    d = tmp_path / "stages"
    record = pipeline.generate(d)
    assert set(record["timings"]) == {"derive", "emit"} and (d / "describe.c").is_file()
    with pytest.raises(CodegenError, match="manifest.json does not exist"):
        load(d)
    manifest = pipeline.build(d)
    assert manifest["timings"]["compile"] > 0
    lib = load(d, mf.build_key().digest)
    fresh = cc.Model(lib, cc.Params.paper())
    q = np.radians([0, 0, 0, 120, -60, -60, 60, 60, 60])
    assert np.array_equal(fresh.M(q), model.M(q))
    (d / "model_0.c").write_text((d / "model_0.c").read_text() + "\n")
    with pytest.raises(CodegenError, match="was changed since it was generated"):
        pipeline.build(d)


def test_missing_compiler_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("CC", "no-such-cc-xyz")
    with pytest.raises(CodegenError, match="no C compiler found.*no-such-cc-xyz"):
        pipeline.find_compiler()


def _compilers_of(folder: Path) -> list[int]:
    """Pids of compiler processes (driver or stage) whose command line names ``folder``."""
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if str(folder) in cmd and "_compile_guard" not in cmd and "python" not in cmd.split(" ")[0]:
                out.append(int(p.name))
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the guarantee is Linux's PR_SET_PDEATHSIG")
def test_sigkill_mid_compile_leaves_no_compiler_and_no_temporary(tmp_path):
    """Issue 23, B10: the compiler driver and its stages (cc1, as) die with a SIGKILLed build."""
    import signal

    cache, tmp = tmp_path / "cache", tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    proc = subprocess.Popen([sys.executable, "-m", "capture_ctrl_codegen", "--out", str(cache), "--force"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        for _ in range(1200):
            if _compilers_of(cache):
                break
            time.sleep(0.05)
        else:
            pytest.fail("no compiler started")
        time.sleep(0.3)  # the stages are running
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        for _ in range(100):
            if not _compilers_of(cache):
                break
            time.sleep(0.05)
        assert _compilers_of(cache) == []
        assert list(tmp.iterdir()) == []  # -pipe: no cc*.s between the stages
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_build_beyond_the_cost_limit_is_refused_with_its_estimate(tmp_path, capsys, monkeypatch):
    """Issue 23, B8: a build past the limit is refused at once, naming the estimate, and nothing
    is created. The estimate fits the measured builds. Since the derivation keeps M and H
    unexpanded (issue 25), the largest robot the schema allows (four arms of eight links,
    about 2.5 min) builds within the default 300 s: the limit is lowered to 60 s here."""
    from capture_ctrl import cli
    from capture_ctrl_core.structure import Structure

    for slug, measured in (("3g-3g", 7.5), ("4g-4g-4g", 18.3), ("6g-6g", 24.3), ("8g-8g", 49.3)):  # cold builds here
        assert 0.5 < Structure.from_slug(slug).build_estimate() / measured < 2
    link = "{ length = 0.5, mass = 1.0, inertia = 0.1, com = 0.5 }"
    grip = "grip = {{ x = {x}, y = 0.0, alpha = 0.0 }}"
    arms = ", ".join(f'{{ name = "a{k}", mount = {{ d = 1.0, psi = {k} }}, {grip.format(x=k / 10)}, '
                     f"links = [{', '.join([link] * 8)}] }}" for k in range(4))  # fmt: skip
    p = tmp_path / "big.toml"
    p.write_text(f"[robot]\nbase = {{ mass = 200.0, inertia = 50.0 }}\ntarget = {{ mass = 50.0, inertia = 20.0 }}\n"
                 f"arms = [{arms}]\n")  # fmt: skip
    monkeypatch.setenv("CAPTURE_CTRL_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CAPTURE_CTRL_BUILD_LIMIT", "60")
    assert cli.main(["generate", "--robot", str(p)]) == 2
    err = capsys.readouterr().err
    assert "structure 8g-8g-8g-8g (35 coordinates, arms of up to 8 links) would take about" in err, err
    assert "more than the limit of 60 s" in err, err
    assert "CAPTURE_CTRL_BUILD_LIMIT" in err and err.count("\n") == 1
    assert not (tmp_path / "cache").exists()  # refused before any stage


def test_the_cache_outside_a_checkout_follows_xdg(tmp_path, monkeypatch):
    """Issue 26: platform conventions (XDG_CACHE_HOME on Linux); CAPTURE_CTRL_CACHE overrides."""
    monkeypatch.delenv("CAPTURE_CTRL_CACHE", raising=False)
    monkeypatch.setattr(capture_ctrl_core, "HERE", tmp_path / "site-packages" / "capture_ctrl_core")  # no checkout
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert capture_ctrl_core.default_cache_dir(PAPER) == tmp_path / "xdg" / "capture_ctrl" / "3g-3g"
    monkeypatch.setenv("CAPTURE_CTRL_CACHE", str(tmp_path / "mine"))
    assert capture_ctrl_core.default_cache_dir(PAPER) == (tmp_path / "mine" / "3g-3g").resolve()


@pytest.mark.parametrize("raw", ["0", "nan", "-5", "inf", "ten"])
def test_a_build_limit_that_is_not_a_positive_number_of_seconds_is_refused(raw, monkeypatch):
    """Issue 35, C18: 0 read "about 0 min ... more than the limit of 0 s", nan disabled the limit."""
    from capture_ctrl_core.errors import CodegenError
    from capture_ctrl_core.structure import Structure

    monkeypatch.setenv("CAPTURE_CTRL_BUILD_LIMIT", raw)
    with pytest.raises(CodegenError, match=rf"CAPTURE_CTRL_BUILD_LIMIT = '{raw}' must be a finite number of seconds"):
        pipeline.check_build_cost(Structure.from_slug("3g-3g"))
    monkeypatch.setenv("CAPTURE_CTRL_BUILD_LIMIT", "2")
    with pytest.raises(CodegenError, match=r"would take about \d+ s to derive and compile, more than the limit of 2 s"):
        pipeline.check_build_cost(Structure.from_slug("3g-3g"))


def test_a_first_build_says_so_not_a_missing_file(tmp_path, monkeypatch):
    """Issue 37, item 4: an empty cache is a first build, not "manifest.json does not exist"
    (the limit stops it before any stage, so no compile runs here)."""
    from capture_ctrl_core.errors import CodegenError

    monkeypatch.setenv("CAPTURE_CTRL_BUILD_LIMIT", "1")
    log: list[str] = []
    with pytest.raises(CodegenError, match="more than the limit of 1 s"):
        pipeline.ensure_built(tmp_path / "cache", log=log.append)
    assert log[0].startswith("building the compiled model: first build of 3g-3g in ") and "does not exist" not in log[0]
