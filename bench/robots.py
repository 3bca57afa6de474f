"""Example robots: a figure of each at its capture pose, and cold code generation time
against the number of links (issue 14).

    python bench/robots.py [--out docs/img/robots.png] [--no-timing]

Cold generation runs `python -m capture_ctrl_codegen --structure S --out <empty folder>`
in a fresh process per structure; ratios are against the paper's robot in the same run.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import subprocess
import sys
import tempfile
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import capture_ctrl as cc  # noqa: E402
from capture_ctrl.capture import capture_pose  # noqa: E402
from capture_ctrl.plotting import _chain_artists  # noqa: E402
from capture_ctrl_core.structure import Structure  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
TIMEOUT = 300.0  # [s] per structure; a slower one is reported as such
EXAMPLES = ["paper", "single-arm", "redundant", "asymmetric", "free-arm"]


def figure(path: pathlib.Path) -> None:
    fig, axes = plt.subplots(1, len(EXAMPLES), figsize=(3.2 * len(EXAMPLES), 4.2))
    for ax, name in zip(axes, EXAMPLES):
        cfg = cc.Config.from_toml(ROOT / "robots" / f"{name}.toml")
        model = cc.load_model(cfg.robot)
        q = capture_pose(cfg.robot, cfg.capture).q
        _chain_artists(ax, model, q, model.X(q))
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        st = cfg.robot.structure
        ax.set_title(f"{name}\n{st.slug}: n = {st.n}, {st.n_f} DOF", fontsize=9)
        ax.set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    fig.suptitle("Example robots at their capture pose (robots/*.toml); red: the target and its grips")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cold_generation() -> list[dict]:
    rows = []
    for slug in ("3g", "3g-3g", "4g-3g", "3g-3g-3f", "5g-4g", "6g-6g", "8g-8g"):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            try:
                out = subprocess.run([sys.executable, "-m", "capture_ctrl_codegen", "--structure", slug, "--out", d],
                                     capture_output=True, text=True, timeout=TIMEOUT)  # fmt: skip
            except subprocess.TimeoutExpired:
                out = None
            wall = time.perf_counter() - t0
        if out is not None and out.returncode != 0:
            raise SystemExit(out.stderr)
        st = Structure.from_slug(slug)
        stages = (
            {k: float(v) for k, v in re.findall(r"^(derive|emit|compile)\b.*?\s([\d.]+) s", out.stdout, re.M)}
            if out
            else {}
        )
        rows.append({"structure": slug, "links": st.n - 3, "n": st.n, "n_f": st.n_f,
                     "cold_s": wall if out else float("inf"), **stages})  # fmt: skip
    base = next(r["cold_s"] for r in rows if r["structure"] == "3g-3g")
    for r in rows:
        r["over_paper"] = r["cold_s"] / base
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "docs" / "img" / "robots.png")
    ap.add_argument("--no-timing", action="store_true")
    args = ap.parse_args()
    figure(args.out)
    print(f"wrote {args.out}")
    if not args.no_timing:
        rows = cold_generation()
        print("| structure | links | n | DOF | derive [s] | emit [s] | compile [s] | cold total [s] | / paper |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            stages = " | ".join(f"{r[k]:.1f}" if k in r else "-" for k in ("derive", "emit", "compile"))
            total = f"{r['cold_s']:.1f}" if r["cold_s"] < float("inf") else f"> {TIMEOUT:.0f}"
            print(
                f"| {r['structure']} | {r['links']} | {r['n']} | {r['n_f']} | {stages} | {total} | {r['over_paper']:.2f} |"
            )
        (ROOT / "bench" / "robots.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
