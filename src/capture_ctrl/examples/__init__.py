"""The examples that ship with the package: robot descriptions, preset configs, the sweep spec.

Every option that takes a file (``--config``, ``--robot``, ``sweep --config``) also takes an
example's name (:func:`resolve`); ``capture-ctrl examples`` lists them (:func:`catalogue`).
The files live in this package (``robots/*.toml``, ``configs/*.toml``), so an installed
package has them; a source checkout links ``robots/`` and ``configs/`` here.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from ..errors import ConfigError

__all__ = ["Example", "catalogue", "example_path", "resolve"]

_KINDS = {"robots": "robot", "configs": "config"}


class Example(NamedTuple):
    """One shipped example: its name, kind (robot, config or sweep), file and first comment line."""

    name: str
    kind: str
    path: Path
    doc: str


def _doc(path: Path) -> str:
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            return line.lstrip("# ").strip()
    return ""


def _doc_xml(path: Path) -> str:
    """The first line of a URDF file's leading comment."""
    text = path.read_text()
    start = text.find("<!--")
    return text[start + 4 :].strip().splitlines()[0].strip() if start >= 0 else ""


def _doc_py(path: Path) -> str:
    """The first line of a script's docstring."""
    text = path.read_text()
    return text.split('"""', 2)[1].strip().splitlines()[0] if text.startswith('"""') else ""


def catalogue() -> dict[str, Example]:
    """Every shipped example by name: the robots, then the configs and the sweep spec.

    A robot whose name is also a config's (``paper``) is listed as ``paper-robot``.
    """
    root = Path(__file__).resolve().parent  # installed as files (package-data), not zipped
    out: dict[str, Example] = {}
    for path in sorted((root / "robots" / "urdf").glob("*.urdf")):  # import with capture-ctrl robot import
        out[f"{path.stem}-urdf"] = Example(f"{path.stem}-urdf", "urdf", path, _doc_xml(path))
    for folder in ("configs", "robots"):
        for path in sorted((root / folder).glob("*.toml")):
            kind = "sweep" if path.stem.startswith("sweep") else _KINDS[folder]
            name = path.stem if path.stem not in out else f"{path.stem}-robot"
            out[name] = Example(name, kind, path, _doc(path))
    for path in sorted(root.glob("*_satellite.py")):  # composed from arm descriptions a user installs
        name = path.stem.replace("_", "-")
        out[name] = Example(name, "script", path, _doc_py(path))
    order = ["robot", "urdf", "script", "config", "sweep"]
    return dict(sorted(out.items(), key=lambda kv: (order.index(kv[1].kind), kv[0])))


def example_path(name: str) -> Path | None:
    """The file of the example ``name``, or None.

    Parameters
    ----------
    name : str
        An example's name (``capture-ctrl examples``).
    """
    ex = catalogue().get(name)
    return ex.path if ex else None


def resolve(spec: str | Path, kinds: tuple[str, ...] = ("robot", "config", "sweep")) -> str | Path:
    """``spec`` itself if it is an existing file or looks like a path, else the file of the
    example of that name and one of ``kinds`` if there is one, else ``spec`` unchanged (the
    caller's own error then names it).

    Parameters
    ----------
    spec : str or path
        A file or an example's name.
    kinds : tuple of str
        Kinds of example that may stand for the file.
    """
    path = Path(spec)
    if path.exists() or path.suffix == ".toml" or len(path.parts) > 1:
        return spec
    ex = catalogue().get(str(spec))
    if ex is not None and ex.kind not in kinds:
        raise ConfigError(wrong_kind(ex, kinds))
    return ex.path if ex else spec


def wrong_kind(ex: Example, kinds: tuple[str, ...]) -> str:
    """What to say of the example ``ex`` given where one of ``kinds`` is asked for."""
    asked = " or ".join(kinds)
    if ex.kind == "urdf":
        return (
            f"{ex.name!r} is the URDF example {ex.path.name}, not a {asked} file: make a description of it "
            f"first with `capture-ctrl robot import {ex.name} --base LINK --hand ARM=LINK ... --out robot.toml` "
            "(docs/robots.md, 'URDF')"
        )
    if ex.kind == "script":
        module = f"capture_ctrl.examples.{ex.path.stem}"
        return (f"{ex.name!r} is the script example {ex.path.name}, not a {asked} file: run `python -m {module} DIR` "
                f"first (it needs the robots extra: pip install \"capture_ctrl[robots]\"), then use "
                f"DIR/{ex.name}.toml")  # fmt: skip
    return f"{ex.name!r} is the {ex.kind} example {ex.path.name}, not a {asked} file"
