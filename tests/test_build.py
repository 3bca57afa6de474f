"""The build cache: reuse, rebuild on mismatch, tampering, locking, missing compiler."""

from __future__ import annotations

import json
import shutil
import threading
import time

import pytest

from capture_ctrl_codegen import build
from capture_ctrl_codegen.build import CodegenError, ensure_built


@pytest.fixture(scope="module")
def built_dir(tmp_path_factory, model):
    """A private copy of the project's valid build (copying avoids a cold build)."""
    d = tmp_path_factory.mktemp("cache")
    src = model.library.directory
    for name in [build.MANIFEST, model.library.manifest["library"]]:
        shutil.copy2(src / name, d / name)
    return d


def test_warm_check_is_fast_and_builds_nothing(built_dir):
    t = time.perf_counter()
    r = ensure_built(built_dir)
    assert not r.built
    assert time.perf_counter() - t < 1.0


def test_manifest_records_ports_and_hash(model):
    m = model.library.manifest
    assert m["hash"] == build.build_key().digest
    assert m["param_names"][0] == "m0" and len(m["param_names"]) == 29
    assert m["functions"]["M"]["outputs"] == [["M", [9, 9]]]
    assert m["functions"]["H"]["inputs"] == [["q", [9, 1]], ["qd", [9, 1]], ["p", [29, 1]]]
    assert set(m["tools"]) >= {"sympy", "casadi", "cc"}


def test_key_changes_with_derivation_source():
    key = build.build_key()
    changed = build.BuildKey(sources={**key.sources, "derive.py": "0" * 64}, settings=key.settings, tools=key.tools)
    assert changed.digest != key.digest


def test_mismatching_manifest_is_not_loaded(built_dir):
    manifest = json.loads((built_dir / build.MANIFEST).read_text())
    assert build.read_valid_manifest(built_dir, manifest["hash"]) is not None
    assert build.read_valid_manifest(built_dir, "f" * 64) is None


@pytest.mark.slow
def test_tampered_library_is_detected_and_rebuilt_once_under_concurrency(built_dir):
    manifest = json.loads((built_dir / build.MANIFEST).read_text())
    lib = built_dir / manifest["library"]
    data = bytearray(lib.read_bytes())
    data[len(data) // 2] ^= 0xFF
    lib.write_bytes(bytes(data))
    assert build.read_valid_manifest(built_dir, manifest["hash"]) is None
    results = []
    threads = [threading.Thread(target=lambda: results.append(ensure_built(built_dir))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(r.built for r in results) == [False, True]  # one build, both succeed
    assert build.read_valid_manifest(built_dir, manifest["hash"]) is not None
    assert not list(built_dir.glob(".*.tmp")) and not list(built_dir.glob(".tmp-build.*"))


def test_missing_compiler_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("CC", "no-such-cc-xyz")
    with pytest.raises(CodegenError, match="no C compiler found.*no-such-cc-xyz"):
        build.find_compiler()


def test_corrupted_manifest_is_not_trusted(built_dir, tmp_path):
    d = tmp_path / "c"
    shutil.copytree(built_dir, d)
    digest = json.loads((d / build.MANIFEST).read_text())["hash"]
    (d / build.MANIFEST).write_text("{ not json")
    assert build.read_valid_manifest(d, digest) is None
    from capture_ctrl._ffi import open_library

    with pytest.raises(CodegenError, match="unreadable"):
        open_library(d, digest)
