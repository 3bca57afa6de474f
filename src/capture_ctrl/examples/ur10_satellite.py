"""A satellite built from a real arm description: a 600 kg bus carrying two UR10 arms.

The UR10 is example-robot-data's ``ur_description/urdf/ur10_robot.urdf`` as shipped (install
it with ``pip install "capture_ctrl[robots]"``); nothing of it is copied into this package.
This script composes the satellite's URDF from it (the bus, then each arm's tree with its
names prefixed, mounted on the bus's +y face by a fixed joint) and imports it as ``capture-ctrl
robot import`` does, with a 300 kg tumbling target, the grips and the capture pose::

    python -m capture_ctrl.examples.ur10_satellite OUT_DIR
    capture-ctrl simulate --config OUT_DIR/ur10-satellite.toml --out run.npz

It writes ``ur10-satellite.urdf``, ``ur10-satellite.extra.toml`` (what a URDF does not hold)
and ``ur10-satellite.toml`` (the description with its capture, ready to simulate), and prints
the ``robot import`` command that makes the last from the first two.
"""

from __future__ import annotations

import argparse
import sys
from importlib import metadata
from pathlib import Path

__all__ = ["MOUNTS", "compose", "main", "ur10_path"]

#: Where each arm's base_link sits on the bus [m, rad]: the +y face, shoulder axes along +y.
MOUNTS = {"left": ((-0.45, 0.6, 0.0), (-1.5707963267948966, 0.0, 0.0)),
          "right": ((0.45, 0.6, 0.0), (-1.5707963267948966, 0.0, 0.0))}  # fmt: skip
BUS = {"mass": 600.0, "inertia": 144.0}  # a 1.2 m cube's, kg m^2

EXTRA = """# What ur10-satellite.urdf does not hold: the target, each arm's grip, the capture pose.
# The grips are the hands' frames at the capture postures below (the arms reach forward, one
# above and one below the bus's midplane, their tools toward the target).
[target]
mass = 300.0
inertia = [60.0, 45.0, 70.0, 0.0, 2.0, 0.0]

[grips]
left = { xyz = [-0.286059, -0.476395, 0.4566], rpy = [3.141592653589793, 0.0, 1.5707963267948966] }
right = { xyz = [0.286059, -0.476395, -0.4566], rpy = [0.0, 0.0, 1.5707963267948966] }

[capture]
base = { xyz = [0.0, 0.0, 0.0], rpy = [0.0, 0.0, 0.0] }
target = { xyz = [0.0, 1.9, 0.0], rpy = [0.0, 0.0, 0.0] }
target_twist = [0.0, 0.0, 0.0, 0.02, -0.03, 0.05]
joints = { left = [-1.5708, -1.5708, 1.5708, 1.5708, -1.5708, 0.0],
           right = [1.5708, -1.5708, 1.5708, 1.5708, -1.5708, 0.0] }
"""


def ur10_path() -> Path:
    """example-robot-data's UR10 URDF.

    Raises
    ------
    SystemExit
        example-robot-data is not installed (the message says how to install it).
    """
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise SystemExit('error: example-robot-data is not installed: pip install "capture_ctrl[robots]"') from None
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/"
                                     "ur10_robot.urdf")))  # fmt: skip
    if not path.is_file():
        raise SystemExit(f"error: example-robot-data {dist.version} has no {path.name} where expected ({path})")
    return path


def compose(arm_urdf: Path) -> str:
    """The satellite's URDF: the bus and, per :data:`MOUNTS`, the arm's links and joints with
    their names prefixed (``left_``, ``right_``); the arm file's ``<gazebo>`` and
    ``<transmission>`` elements are left out (they name no mass or joint), and so is a root
    above ``base_link`` (the file's ``world`` link and its fixed joint: the bus holds the arm).

    Parameters
    ----------
    arm_urdf : Path
        One arm's URDF, rooted at ``base_link``.
    """
    from lxml import etree

    from ..urdf import mesh_file

    arm = etree.parse(str(arm_urdf), etree.XMLParser(remove_comments=True, resolve_entities=False)).getroot()
    out = etree.Element("robot", name="ur10_satellite")
    bus = etree.SubElement(out, "link", name="bus")
    inertial = etree.SubElement(bus, "inertial")
    etree.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    etree.SubElement(inertial, "mass", value=repr(BUS["mass"]))
    i = repr(BUS["inertia"])
    etree.SubElement(inertial, "inertia", ixx=i, iyy=i, izz=i, ixy="0", ixz="0", iyz="0")
    visual = etree.SubElement(bus, "visual")  # what the 3D view draws: the 1.2 m cube, gold foil
    etree.SubElement(etree.SubElement(visual, "geometry"), "box", size="1.2 1.2 1.2")
    etree.SubElement(etree.SubElement(visual, "material", name="foil"), "color", rgba="0.85 0.7 0.3 1")
    joints, links = [e for e in arm if e.tag == "joint"], [e for e in arm if e.tag == "link"]
    children = {j.find("child").get("link") for j in joints}
    roots = [link.get("name") for link in links if link.get("name") not in children]
    dropped = {r for r in roots if r != "base_link"}  # a `world` link above base_link, and its joint
    for side, (xyz, rpy) in MOUNTS.items():
        for element in arm:
            if element.tag not in ("link", "joint") or element.get("name") in dropped:
                continue
            if element.tag == "joint" and element.find("parent").get("link") in dropped:
                continue
            copy = etree.fromstring(etree.tostring(element))
            copy.set("name", f"{side}_{copy.get('name')}")
            for ref in copy.iter("parent", "child"):
                ref.set("link", f"{side}_{ref.get('link')}")
            for mimic in copy.iter("mimic"):
                mimic.set("joint", f"{side}_{mimic.get('joint')}")
            for mesh in copy.iter("mesh"):  # package:// is the arm file's: the installed file, by its path
                mesh.set("filename", mesh_file(arm_urdf, mesh.get("filename", "")) or mesh.get("filename", ""))
            out.append(copy)
        mount = etree.SubElement(out, "joint", name=f"{side}_mount", type="fixed")
        etree.SubElement(mount, "origin", xyz=" ".join(map(repr, xyz)), rpy=" ".join(map(repr, rpy)))
        etree.SubElement(mount, "parent", link="bus")
        etree.SubElement(mount, "child", link=f"{side}_base_link")
    head = f" {arm_urdf.name} of example-robot-data, twice on a {BUS['mass']:g} kg bus: composed by " \
           "capture_ctrl.examples.ur10_satellite "  # fmt: skip
    return '<?xml version="1.0"?>\n<!--' + head + "-->\n" + etree.tostring(out, pretty_print=True).decode()


def main(argv: list[str] | None = None) -> int:
    """Write the satellite's URDF, its extra table and the imported description into a folder.

    Parameters
    ----------
    argv : list of str, optional
        ``OUT_DIR`` [``--force``].
    """
    from ..cli import main as cli

    doc = (__doc__ or "").split("\n")[0]
    p = argparse.ArgumentParser(prog="python -m capture_ctrl.examples.ur10_satellite", description=doc)
    p.add_argument("out_dir", type=Path, help="the folder to write into (made if missing)")
    p.add_argument("--force", action="store_true", help="overwrite the description if it exists")
    args = p.parse_args(argv)
    from ..errors import ConfigError
    from ..io import atomic_write, check_output_file

    args.out_dir.mkdir(parents=True, exist_ok=True)
    urdf, extra = args.out_dir / "ur10-satellite.urdf", args.out_dir / "ur10-satellite.extra.toml"
    try:  # nothing is replaced without --force, and nothing is written before every name is checked
        for path in (urdf, extra, args.out_dir / "ur10-satellite.toml"):
            check_output_file(path, args.force)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    atomic_write(urdf, compose(ur10_path()))
    atomic_write(extra, EXTRA)
    out = str(args.out_dir / "ur10-satellite.toml")
    command = ["robot", "import", str(urdf), "--base", "bus", "--hand", "left=left_ee_link", "--hand",
               "right=right_ee_link", "--with", str(extra), "--out", out]  # fmt: skip
    print("capture-ctrl " + " ".join(command + (["--force"] if args.force else [])))
    return cli(["-q", *command, *(["--force"] if args.force else [])])


if __name__ == "__main__":
    sys.exit(main())
