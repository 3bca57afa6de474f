"""The reproduction report: ``results/report.md`` and ``results/report.html``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import ConfigError
from .io import atomic_path
from .params import PARAM_FIELDS
from .results import SimResult

__all__ = ["PAPER_X_2S", "paper_vs_ours", "write_report"]

#: The paper's reported state at t = 2 s (section IV), [m, m, deg, m, m, deg].
PAPER_X_2S = np.array([0.3057, 0.2942, 1.28, -0.0779, 3.8946, -12.84])
_X_ROWS = [("x0", "m"), ("y0", "m"), ("th0", "deg"), ("x_l", "m"), ("y_l", "m"), ("th_l", "deg")]


def paper_vs_ours(r: SimResult) -> str:
    """Markdown table of the 2 s free-motion state, the paper's beside this run's.

    Parameters
    ----------
    r : SimResult
        A run that passes t = 2 s.
    """
    k = int(np.argmin(np.abs(r.t - 2.0)))
    ours = r.X[k].copy()
    ours[[2, 5]] = np.degrees(ours[[2, 5]])
    X0 = np.asarray(r.meta["X_d"]).copy()
    X0[[2, 5]] = np.degrees(X0[[2, 5]])
    lines = ["| output | capture (t = 0) | paper, t = 2 s | ours, t = 2 s | ours - paper |", "|---|---|---|---|---|"]
    for (name, unit), x0, p, o in zip(_X_ROWS, X0, PAPER_X_2S, ours):
        lines.append(f"| {name} [{unit}] | {x0:.4f} | {p:.4f} | {o:.4f} | {o - p:+.4f} |")
    return "\n".join(lines)


def _momentum_check(r: SimResult) -> str:
    """What linear momentum conservation says of the paper's 2 s state."""
    inv = np.asarray(r.meta["impact"]["invariants_pre"])
    post = np.asarray(r.meta["impact"]["invariants_post"])
    P = r.meta["params"]
    m_links = sum(P[f"m{i}"] for i in range(1, 7))
    m_tot = P["m0"] + P["m_l"] + m_links
    X0 = np.asarray(r.meta["X_d"])
    need = 2.0 * inv[1]  # sum of m_i dx_i over 2 s [kg m]
    base, load = P["m0"] * (PAPER_X_2S[0] - X0[0]), P["m_l"] * (PAPER_X_2S[3] - X0[3])
    links = (need - base - load) / m_links
    return (
        f"Linear momentum before the impact is ({inv[1]:.4g}, {inv[2]:.4g}) kg m/s and after it "
        f"({post[1]:.4g}, {post[2]:.4g}) kg m/s; with no external force it stays so, so over 2 s the masses "
        f"must move by sum m_i dx_i = {need:.4g} kg m (mass centre {need / m_tot:+.4f} m). The paper's base "
        f"({PAPER_X_2S[0] - X0[0]:+.4f} m) and load ({PAPER_X_2S[3] - X0[3]:+.4f} m) would leave "
        f"{need - base - load:.4g} kg m to the {m_links:g} kg of links, an average of {links:+.3f} m each, "
        "farther than the load moved although every link lies between base and load. The paper's load "
        "motion is thus hard to reconcile with momentum conservation under the stated parameters; ours "
        "conserves momentum to rounding (tests/test_capture.py)."
    )


def write_report(results_dir: Path) -> tuple[Path, Path]:
    """Write the report from ``results_dir`` (runs/, metrics.md, figures/).

    Parameters
    ----------
    results_dir : path
        A folder written by ``compare`` and ``plot``.
    """
    import markdown

    runs = {p.stem: SimResult.load(p) for p in sorted((results_dir / "runs").glob("*.npz"))}
    if not runs:
        raise ConfigError(
            f"no runs in {results_dir / 'runs'}: run `capture-ctrl compare --out-dir {results_dir}` first"
        )
    main = runs.get("rfnn-hinf") or next(iter(runs.values()))
    cfg = main.meta["config"]
    figs = results_dir / "figures"
    imp = main.meta["impact"]
    parts = [
        "# capture_ctrl reproduction report",
        "",
        "Cheng & Chen, *The fuzzy neural network control scheme with H-infinity tracking characteristic of space "
        "robot system with dual-arm after capturing a spin spacecraft*, IEEE/CAA JAS 7(5), 2020.",
        "",
        f"Scenario **{main.meta['scenario']}**, library hash `{main.meta['library_hash'][:12]}`, "
        f"capture_ctrl {main.meta['package_version']}.",
        "",
        "## Scenario",
        f"- Capture at base ({cfg['capture']['x0']}, {cfg['capture']['y0']}, {cfg['capture']['th0']}) and load "
        f"({cfg['capture']['x_l']}, {cfg['capture']['y_l']}, {cfg['capture']['th_l']}) [m, m, rad]; "
        f"pre-impact load rates ({cfg['capture']['x_l_dot']}, {cfg['capture']['y_l_dot']}, "
        f"{cfg['capture']['th_l_dot']}) [m/s, m/s, rad/s], robot at rest.",
        f"- Plastic impact (eq. 15): kinetic energy {imp['invariants_pre'][0]:.4g} J -> "
        f"{imp['invariants_post'][0]:.4g} J "
        f"(loss {imp['energy_loss_J']:.4g} J, {100 * imp['energy_loss_fraction']:.1f} %); momenta unchanged.",
        f"- Free motion 0-{cfg['controller']['t_on']} s, then control at {cfg['controller']['rate']:g} Hz "
        f"(sample and hold) to t = {cfg['simulation']['t_end']} s; X_d = the capture pose.",
        f"- Controller settings: K_p = {cfg['controller']['K_p'][0]} I, K_v = {cfg['controller']['K_v'][0]} I, "
        f"omega = {cfg['controller']['omega']}, Gamma = {cfg['controller']['Gamma'][0]} I, "
        f"Q = {cfg['controller']['Q'][0]} I, Lambda = {cfg['controller']['Lambda']}, nominal model = "
        f"{cfg['controller']['model_scale']} x true, RFNN 12-36-3^12-6.",
        "",
        "## Parameters",
        "| table | key | value | unit |",
        "|---|---|---|---|",
    ]
    for f in PARAM_FIELDS:
        parts.append(f"| {f.table} | {f.name} | {main.meta['params'][f.name]:.6g} | {f.unit} |")
    parts += ["", "## Metrics of every controller (control phase)", ""]
    mt = results_dir / "metrics.md"
    parts.append(mt.read_text() if mt.exists() else "_metrics.md missing: run `capture-ctrl compare`_")
    parts += [
        "",
        "RMS and final errors in m or rad; settling time from t_on to the last exit from a 2 % band of each "
        "output's largest error; peak inputs in N or N m; effort = integral of |tau|^2 dt.",
        "",
        "## Paper vs ours: the state after 2 s of free motion",
        "",
        paper_vs_ours(main),
        "",
        "Nothing was tuned to match: the conventions are those of docs/model.md. " + _momentum_check(main),
        "",
    ]
    abl = results_dir / "ablation" / "ablation.md"
    parts += ["## Scenarios and ablation", ""]
    if abl.exists():
        parts += ["Scenario x controller (`make ablation`):", "", abl.read_text(), ""]
        if abl.with_suffix(".png").exists():
            parts += ["![ablation](ablation/ablation.png)", ""]
    parts += [
        "Findings per scenario, with the tuning search: docs/ablation.md. In short: the RFNN removes the "
        "steady-state offsets that constant unmodelled disturbances leave in every other controller; mu "
        "does the transient work; with inertia uncertainty alone the uncompensated law also succeeds, "
        "with a fifth of the torque.",
        "",
        "## Figures",
        "",
    ]
    if figs.is_dir():
        for p in sorted(figs.glob("*.png")) + sorted(figs.glob("*.gif")):
            parts += [f"### {p.stem.replace('_', ' ')}", "", f"![{p.stem}](figures/{p.name})", ""]
    parts += [
        "## Known defects of the paper",
        "",
        "- Eq. 39 with the printed omega = 0.05 and Gamma = 0.2 I has no positive definite solution "
        "(2 Gamma^-1 - omega^-2 I = -390 I); the default preset 'corrected' uses omega = 0.5.",
        "- Eq. 39's identity is 6 x 6, eq. 19's exponent is (x - a)^2 / b^2, eq. 17's H-bar ends in J_L, "
        "eq. 35 has K_p e, eq. 9's inverse is the pseudo-inverse of eq. 6, eq. 15's R qf_dot is U M q_dot, "
        "eq. 1's input is the 9-vector of eq. 7 (actuated base). See docs/model.md.",
        "- The Lambda of eq. 40 and the recurrence of eq. 20 are not given; see docs/controller.md.",
        "",
    ]
    text = "\n".join(parts)
    md_path, html_path = results_dir / "report.md", results_dir / "report.html"
    with atomic_path(md_path) as tmp:
        tmp.write_text(text)
    body = markdown.markdown(text, extensions=["tables"])
    html = (
        "<!doctype html><html><head><meta charset='utf-8'><title>capture_ctrl report</title>"
        "<style>body{font-family:sans-serif;max-width:60em;margin:auto;padding:1em}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}"
        "img{max-width:100%}</style></head><body>" + body + "</body></html>"
    )
    with atomic_path(html_path) as tmp:
        tmp.write_text(html)
    return md_path, html_path
