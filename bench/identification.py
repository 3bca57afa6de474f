"""What identification buys (issue 17): estimation error against noise and window, and the
closed loop with the nominal, the identified and the true model.

    python bench/identification.py [--out docs/identification_results.md]

The tables are written as Markdown; docs/identification.md quotes them.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

import capture_ctrl as cc
from capture_ctrl.identify import IdentificationError, estimate_noisy, from_measurements, truth
from capture_ctrl.metrics import metrics

ROOT = pathlib.Path(__file__).resolve().parents[1]


def noise_and_window() -> list[str]:
    base = cc.Config.preset("corrected").with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 2.0}})
    r = cc.simulate(base)
    model = cc.load_model(base.robot)
    t = truth(base.robot)
    lines = ["| rate noise [rad/s] | window [s] | median error m_l | median error I_l | median std m_l [kg] | 3-sigma coverage m_l |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for sigma in (1e-5, 1e-4, 3e-4, 1e-3):
        for t1 in (0.5, 1.0, 2.0):
            sel = r.t <= t1 + 1e-12
            em, eI, sd, cov = [], [], [], 0
            for seed in range(30):
                qd = r.qd[sel] + np.random.default_rng(seed).normal(0, sigma, r.qd[sel].shape)
                try:
                    e = estimate_noisy(model, r.q[sel], qd, sigma)
                except IdentificationError:
                    continue
                s = e.std()
                em.append(abs(e.m_l - t["m_l"]) / t["m_l"])
                eI.append(abs(e.I_l - t["I_l"]) / t["I_l"])
                sd.append(s["m_l"])
                cov += abs(e.m_l - t["m_l"]) <= 3 * s["m_l"]
            if not em:
                lines.append(f"| {sigma:g} | 0-{t1:g} | not identifiable (condition number > 1e10) | | | |")
                continue
            lines.append(f"| {sigma:g} | 0-{t1:g} | {np.median(em):.2%} | {np.median(eI):.2%} | {np.median(sd):.3g} | "
                         f"{cov}/{len(em)} |")  # fmt: skip
    return lines


def closed_loop() -> list[str]:
    lines = ["| scenario | controller | model | rms x_l [m] | rms th_l [rad] | settling [s] | largest final error | peak T_B [N m] |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for scen in ("unknown-target", "unknown-target+noisy"):
        for ctrl in ("rfnn-hinf", "no-compensation", "computed-torque-exact"):
            models = ["true"] if ctrl == "computed-torque-exact" else ["nominal", "identified"]
            for mdl in models:
                changes = {"controller": {"name": ctrl, "model": "nominal" if mdl == "true" else mdl}}
                try:
                    m = metrics(cc.simulate(cc.load_config(scen).with_changes(changes), check=False))
                except IdentificationError as exc:
                    lines.append(f"| {scen} | {ctrl} | {mdl} | not identifiable: {str(exc)[:60]} | | | | |")
                    continue
                final = max(m[f"final_{n}"] for n in ("x0", "y0", "th0", "x_l", "y_l", "th_l"))
                lines.append(f"| {scen} | {ctrl} | {mdl} | {m['rms_x_l']:.4g} | {m['rms_th_l']:.4g} | "
                             f"{m['settling_time_s']:.3g} | {final:.2e} | {m['peak_T_B']:.4g} |")  # fmt: skip
    return lines


def mass_sweep() -> list[str]:
    runs = (("no-compensation", "nominal"), ("no-compensation", "identified"), ("computed-torque-exact", "true"),
            ("rfnn-hinf", "nominal"), ("rfnn-hinf", "identified"))  # fmt: skip
    lines = ["| target m_l [kg] | I_l [kg m^2] | error m_l | 3 std m_l [kg] | "
             + " | ".join(f"{c} {m}" for c, m in runs) + " |", "|---" * (4 + len(runs)) + "|"]  # fmt: skip
    for m_l, I_l in ((10, 4), (50, 20), (100, 40), (200, 80), (50, 5), (50, 60)):
        c = cc.load_config("unknown-target+noisy").with_changes({"load": {"m_l": float(m_l), "I_l": float(I_l)}})
        free = cc.simulate(c.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 2.0}}))
        try:
            e, _ = from_measurements(cc.load_model(c.robot), free.q, free.qd, c.scenario)
            est = f"{abs(e.m_l - m_l) / m_l:.2%} | {3 * e.std()['m_l']:.3g}"
        except IdentificationError as exc:
            est = f"not identifiable ({str(exc)[:60]}) |"
        cells = []
        for ctrl, mdl in runs:
            try:
                r = cc.simulate(c.with_changes({"controller": {"name": ctrl, "model": "nominal" if mdl == "true" else mdl}}),
                                check=False)  # fmt: skip
                m = metrics(r)
                cells.append(f"{m['rms_x_l']:.4g} / {m['rms_th_l']:.4g}")
            except IdentificationError:
                cells.append("-")
        lines.append(f"| {m_l} | {I_l} | {est} | " + " | ".join(cells) + " |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "docs" / "identification_results.md")
    args = ap.parse_args()
    parts = ["# Identification: measured (`python bench/identification.py`)", "",
             "## Estimation error against rate noise and window (paper's capture, 30 seeds each)", "", *noise_and_window(), "",
             "## Closed loop: nominal, identified and true model (20 s)", "", *closed_loop(), "",
             "## Targets from 10 to 200 kg (`unknown-target+noisy`: the nominal model has the target halved; cells: rms x_l [m] / rms th_l [rad], 20 s)", "",
             *mass_sweep(), ""]  # fmt: skip
    args.out.write_text("\n".join(parts))
    print("\n".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
