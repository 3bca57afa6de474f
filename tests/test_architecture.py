"""The layout promises of docs/architecture.md: no import cycles, documented public API."""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
from pathlib import Path

import pytest
from numpydoc.docscrape import ClassDoc, FunctionDoc

import capture_ctrl
import capture_ctrl_codegen
import capture_ctrl_core

ROOTS = {
    "capture_ctrl": Path(capture_ctrl.__file__).parent,
    "capture_ctrl_codegen": Path(capture_ctrl_codegen.__file__).parent,
    "capture_ctrl_core": Path(capture_ctrl_core.__file__).parent,
}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg, root in ROOTS.items():
        for f in root.rglob("*.py"):
            name = ".".join([pkg, *f.relative_to(root).with_suffix("").parts]).removesuffix(".__init__")
            out[name] = f
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> project modules it imports (every import statement, also inside functions)."""
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for mod, f in mods.items():
        deps: set[str] = set()
        parts = mod.split(".")
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = parts[: len(parts) - node.level + (1 if f.name == "__init__.py" else 0)]
                target = ".".join(base + ([node.module] if node.module else []))
                deps.update(f"{target}.{a.name}" if f"{target}.{a.name}" in mods else target for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module:
                deps.add(node.module)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
        graph[mod] = {d for d in deps if d in mods and d != mod}
    return graph


def test_no_import_cycles():
    graph = import_graph()
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(d) :] + [d]))
            if d not in state:
                visit(d)
        path.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_data_flows_one_way():
    """The derivation never imports the runtime; the core imports neither; the runtime
    uses the pipeline only through its package API (``ensure_built``, ``ensure_fastcall``,
    ``find_compiler``)."""
    graph = import_graph()
    for mod, deps in graph.items():
        top = {d.split(".")[0] for d in deps}
        if mod.startswith("capture_ctrl_codegen"):
            assert "capture_ctrl" not in top, mod
        elif mod.startswith("capture_ctrl_core"):
            assert not top - {"capture_ctrl_core"}, mod
        else:
            assert not [d for d in deps if d.startswith("capture_ctrl_codegen.")], mod


def test_the_core_imports_no_heavy_library():
    """The loader and the manifest run where neither SymPy nor CasADi is importable."""
    for f in ROOTS["capture_ctrl_core"].rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module] if isinstance(node, ast.ImportFrom) and node.module else [])  # fmt: skip
            assert not [n for n in names if n.split(".")[0] in ("sympy", "casadi", "scipy")], f


def _public_objects():
    for pkg in (capture_ctrl, capture_ctrl_codegen, capture_ctrl_core):
        for info in pkgutil.iter_modules(pkg.__path__, pkg.__name__ + "."):
            if info.name.rsplit(".", 1)[1].startswith("_") or info.name.endswith(("__main__", "lambdified")):
                continue
            module = importlib.import_module(info.name)
            for name in getattr(module, "__all__", []):
                obj = getattr(module, name)
                if (inspect.isfunction(obj) or inspect.isclass(obj)) and obj.__module__ == module.__name__:
                    yield f"{module.__name__}.{name}", obj
                    if inspect.isclass(obj):
                        for meth_name, meth in vars(obj).items():
                            if meth_name.startswith("_") or not (
                                inspect.isfunction(meth) or isinstance(meth, classmethod)
                            ):
                                continue
                            yield f"{module.__name__}.{name}.{meth_name}", getattr(obj, meth_name)


def _params(fn) -> list[str]:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return []
    skip = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    return [p for p, v in sig.parameters.items() if p not in ("self", "cls") and v.kind not in skip]


PUBLIC = sorted(_public_objects(), key=lambda x: x[0])


@pytest.mark.parametrize("name,obj", PUBLIC, ids=[n for n, _ in PUBLIC])
def test_public_api_has_numpydoc_sections(name, obj):
    """Every public function and class has a docstring; every parameter is in its Parameters
    section (a class documents its constructor's), as python-control's test asks."""
    doc = inspect.getdoc(obj)
    assert doc and doc.strip(), f"{name}: no docstring"
    if inspect.isclass(obj):
        if "__init__" not in vars(obj) or getattr(obj, "__dataclass_fields__", None):
            return  # dataclasses document their fields in the class docstring or comments
        parsed, wanted = ClassDoc(obj, config={"show_class_members": False}), _params(obj.__init__)
    else:
        parsed, wanted = FunctionDoc(obj), _params(obj)
    documented = {n.strip() for p in parsed["Parameters"] for n in p.name.split(",")}
    missing = [p for p in wanted if p not in documented]
    assert not missing, f"{name}: parameters not in a numpydoc Parameters section: {', '.join(missing)}"


def _cited_names() -> list[tuple[str, str, str]]:
    """``(doc, file, name)`` for every ``path.py: name`` and ``capture_ctrl...`` that the docs cite."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = []
    for doc in sorted((root / "docs").glob("*.md")) + [root / "README.md"]:
        text = doc.read_text()
        for path, names in re.findall(r"`((?:capture_ctrl|codegen|core)/[\w/]+\.py): ([\w.]+(?:, [\w.]+)*)`", text):
            for name in re.findall(r"[A-Za-z_][\w.]*", names):
                out.append((doc.name, path, name))
        for dotted in re.findall(r"`(capture_ctrl(?:_codegen|_core)?(?:\.[A-Za-z_]\w*)+)`", text):
            out.append((doc.name, "", dotted))
    return out


@pytest.mark.parametrize("doc,path,name", _cited_names())
def test_every_name_the_docs_cite_exists(doc, path, name):
    """Issue 22: docs that name a module, function or constant name one that exists."""
    import importlib

    if path:
        packages = {"codegen": "capture_ctrl_codegen", "core": "capture_ctrl_core"}
        package = packages.get(path.split("/")[0], "capture_ctrl")
        module = package + "." + path.split("/", 1)[1].removesuffix(".py").replace("/", ".")
        obj = importlib.import_module(module)
        parts = name.split(".")
    else:
        parts = name.split(".")
        for k in range(len(parts), 0, -1):
            try:
                obj = importlib.import_module(".".join(parts[:k]))
                parts = parts[k:]
                break
            except ImportError:
                continue
    for p in parts:
        assert hasattr(obj, p), f"{doc} cites {path + ': ' if path else ''}{name}, which does not exist"
        obj = getattr(obj, p)


def test_a_users_script_type_checks_against_the_public_api(tmp_path):
    """Issue 26: the package ships py.typed; mypy checks tests/typing/public_api.py (a user's
    script) against its annotations. The packages are linked under their import names,
    since the editable install's import hook is invisible to mypy."""
    import subprocess
    import sys

    pytest.importorskip("mypy")
    for name, path in ROOTS.items():
        (tmp_path / name).symlink_to(path, target_is_directory=True)
    script = Path(__file__).parent / "typing" / "public_api.py"
    r = subprocess.run([sys.executable, "-m", "mypy", "--follow-imports=silent", "--ignore-missing-imports",
                        "--no-incremental", str(script)], capture_output=True, text=True, timeout=300,
                       env={**__import__("os").environ, "MYPYPATH": str(tmp_path)}, cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    assert (ROOTS["capture_ctrl"] / "py.typed").is_file()


@pytest.mark.slow  # a whole Sphinx build (the names the docs cite are checked above, quickly)
def test_the_api_documentation_site_builds_without_warnings(tmp_path):
    """Issue 26: ``make docs`` (Sphinx autodoc + numpydoc, warnings are errors)."""
    import subprocess
    import sys

    pytest.importorskip("sphinx")
    docs = Path(__file__).resolve().parents[1] / "docs" / "api"
    r = subprocess.run([sys.executable, "-m", "sphinx", "-q", "-W", "--keep-going", "-b", "html", str(docs),
                        str(tmp_path / "html"), "-d", str(tmp_path / "doctrees")], capture_output=True, text=True,
                       timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    page = (tmp_path / "html" / "runtime.html").read_text()
    assert "load_model" in page and "simulate" in page and "Parameters" in page
