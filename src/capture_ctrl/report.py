"""The report of a ``compare`` folder: ``results/report.md`` and ``results/report.html``.

For the paper's robot it is the reproduction report (the paper's figures, its 2 s state,
its claims); for any other robot it is that robot's report: its own title, captions and
findings, and the settings that differ from the default as a table.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .io import atomic_path
from .limits import LIMIT_UNITS
from .metrics import RESTORED_ERROR, format_cell, metrics
from .names import PAPER_X_2S as _PAPER_X_2S
from .results import SimResult, load_runs, planned_run

__all__ = ["PAPER_X_2S", "capture_comparison", "paper_vs_ours", "write_report"]

PAPER_X_2S = np.array(_PAPER_X_2S)  # the paper's reported state at t = 2 s [m, m, deg, m, m, deg]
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


#: Figure stem -> (paper figure, caption: what it shows and what to look for, the sentence
#: that holds for the paper's robot only).
CAPTIONS = {
    "fig04_base_position_rfnn-hinf": (
        "Fig. 4",
        "Base position x0, y0 with rfnn-hinf: free motion (shaded), then the return to the capture pose.",
        "The paper's 2 s values are marked x.",
    ),
    "fig05_base_attitude_rfnn-hinf": (
        "Fig. 5",
        "Base attitude th0 with rfnn-hinf.",
        "The paper's 2 s value is marked.",
    ),
    "fig06_load_x_rfnn-hinf": (
        "Fig. 6",
        "Target position x_l with rfnn-hinf.",
        "Compare the 2 s value with the paper's mark: the difference is the largest of the reproduction (see Findings).",
    ),
    "fig07_load_y_rfnn-hinf": ("Fig. 7", "Target position y_l with rfnn-hinf.", "The paper's 2 s value is marked."),
    "fig08_load_attitude_rfnn-hinf": (
        "Fig. 8",
        "Target attitude th_l with rfnn-hinf.",
        "The paper's 2 s value is marked.",
    ),
    "fig09_snapshots": (
        "Fig. 9",
        "The closed chain after the impact: every gripping hand stays welded to the target.",
        "",
    ),
    "fig10_base_position_no-compensation": (
        "Fig. 10",
        "Base position without compensation.",
        "The paper shows no convergence.",
    ),
    "fig11_base_attitude_no-compensation": ("Fig. 11", "Base attitude without compensation.", ""),
    "fig12_load_x_no-compensation": ("Fig. 12", "Target position x_l without compensation.", ""),
    "fig13_load_y_no-compensation": ("Fig. 13", "Target position y_l without compensation.", ""),
    "fig14_load_attitude_no-compensation": ("Fig. 14", "Target attitude th_l without compensation.", ""),
    "outputs_all_controllers": ("-", "Every output with every controller against the desired one.", ""),
    "tracking_error": (
        "-",
        "The norm of the output error (log scale): how fast and how far each controller converges.",
        "",
    ),
    "capture": ("Fig. 9 (animation)", "The capture in motion.", ""),
    "planned_vs_waiting": (
        "-",
        "Planned against waiting capture (issue 39): the base's attitude and spin through the approach (t < 0), the "
        "impact and the free motion (shaded), and the planned hands' residual to their grips.",
        "",
    ),
}


def capture_comparison(waiting: SimResult, planned: SimResult) -> list[str]:
    """The report's section on a planned capture against the waiting one (both saved runs):
    the impact's impulses and energy lost, the base's spin after it and its largest attitude
    deviation from the run's start to ``t_on``, and the executed contact against the plan's.

    Parameters
    ----------
    waiting, planned : SimResult
        The paper's capture and ``simulate --plan``'s, with the same controller.
    """

    def row(r: SimResult) -> list[float]:
        imp = r.meta["impact"]
        t_on = float(r.meta["config"]["controller"]["t_on"])
        sel = r.t <= t_on + 1e-12
        hands = max(float(np.linalg.norm(h)) for h in imp["hand_impulses"])
        return [float(np.linalg.norm(imp["target_impulse"])), hands, imp["energy_loss_J"],
                abs(float(imp["base_twist_post"][2])), float(np.abs(r.q[sel, 2] - r.q[0, 2]).max())]  # fmt: skip

    a, w = row(planned), row(waiting)
    ap = planned.meta["approach"]
    names = ["impulse on the target [N s, N m s]", "largest impulse at a hand [N s, N m s]",
             "kinetic energy lost in the impact [J]", "base spin just after the impact, magnitude [rad/s]",
             "largest base attitude deviation, start to t_on [rad]"]  # fmt: skip
    lines = ["## Planned against waiting capture", "",
             f"The plan (`capture-ctrl plan`, IPOPT) starts {-ap['t_start'] + ap['t_c_planned']:.3g} s before its "
             f"capture, {-ap['t_c_planned']:.3g} s before the paper's contact instant; `simulate --plan` runs its "
             f"approach on the plant and grips {ap['miss_m']:.2g} m from the grips, its contact state within "
             f"{max(ap['planned_contact_gap']['q'], ap['planned_contact_gap']['qd']):.2g} of the plan's prediction "
             f"(docs/capture.md).", "",
             "| | waiting (the paper's) | planned | planned / waiting |", "|---|---|---|---|"]  # fmt: skip
    for name, x, y in zip(names, w, a):
        ratio = f"{y / x:.1%}" if x else "-"
        lines.append(f"| {name} | {x:.4g} | {y:.4g} | {ratio} |")
    return lines + [""]


def outcome(name: str, row: dict) -> str:
    """What a controller's run did, in a sentence (a figure's caption states the result).

    Parameters
    ----------
    name : str
        The controller.
    row : dict
        Its :func:`capture_ctrl.metrics.metrics`.
    """
    final = max(v for k, v in row.items() if k.startswith("final_") and isinstance(v, float))
    if row.get("restored"):
        return (f"Here {name} returns to within {final:.2g} (m, rad) of the capture pose, every output settled "
                f"{row['settling_time_s']:.3g} s after t_on.")  # fmt: skip
    why = "it stopped" if row.get("status") != "complete" else f"its largest final error is {final:.2g} (m, rad)"
    return f"Here {name} does not restore the capture pose: {why}."


def is_paper_robot(r: SimResult) -> bool:
    """Whether a run is of the paper's robot (its flat parameters are recorded).

    Parameters
    ----------
    r : SimResult
    """
    return bool(r.meta.get("params"))


def _robot_name(r: SimResult) -> str:
    arms = (r.meta.get("robot") or {}).get("arms") or []
    names = ", ".join(f"{a['name']} ({len(a['links'])} links{', gripping' if a.get('grip') else ''})" for a in arms)
    return f"`{r.meta.get('structure')}`" + (f": {names}" if names else "")


def _fmt(v) -> str:
    return ("yes" if v else "no") if isinstance(v, bool) else format_cell(v)


def column_format(values: list) -> str:
    """One format for a column of numbers: 4 significant digits where every entry reads so
    (|v| in [1e-3, 1e5) or 0), else 3 digits in scientific notation for all of them.

    Parameters
    ----------
    values : list
    """
    nums = [abs(float(v)) for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)
            and np.isfinite(v)]  # fmt: skip
    return ".3e" if any(v != 0 and not 1e-3 <= v < 1e5 for v in nums) else ".4g"


def _cell(v, fmt: str) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)) and np.isfinite(v):
        return f"{v:{fmt}}"
    return format_cell(v)


def _table(rows: list[dict], cols: list[tuple[str, str]]) -> list[str]:
    fmts = {k: column_format([r.get(k) for r in rows]) for k, _ in cols}
    lines = ["| " + " | ".join(h for _, h in cols) + " |", "|" + "---|" * len(cols)]
    return lines + ["| " + " | ".join(_cell(r.get(k, ""), fmts[k]) for k, _ in cols) + " |" for r in rows]


def _scenario_text(main: SimResult) -> list[str]:
    """What this run is, from its own config (never a fixed sentence)."""
    cfg = main.meta["config"]
    cap, ctrl, sc = cfg["capture"], cfg["controller"], cfg["scenario"]
    q_dot = np.asarray(cap["q_dot"])
    robot = "robot at rest" if not np.any(q_dot) else f"robot rates {q_dot.tolist()}"
    if sc["reference"] == "quintic":
        ref = f"X_d moves by {sc['move']} (quintic, {sc['move_start']} s + {sc['move_duration']} s)"
    else:
        ref = "X_d = the capture pose (regulation)"
    imp = main.meta["impact"]
    return [
        f"- Robot `{main.meta.get('structure', '3g-3g')}`; capture at base ({cap['x0']}, {cap['y0']}, {cap['th0']}) and "
        f"target ({cap['x_l']}, {cap['y_l']}, {cap['th_l']}) [m, m, rad]; pre-impact target rates "
        f"({cap['x_l_dot']}, {cap['y_l_dot']}, {cap['th_l_dot']}) [m/s, m/s, rad/s], {robot}.",
        f"- Plastic impact (eq. 15): kinetic energy {imp['invariants_pre'][0]:.4g} J -> "
        f"{imp['invariants_post'][0]:.4g} J ({100 * imp['energy_loss_fraction']:.1f} % dissipated).",
        f"- Free motion 0-{ctrl['t_on']} s, then control at {ctrl['rate']:g} Hz to t = {cfg['simulation']['t_end']} s; "
        f"{ref}.",
        f"- Controller settings: K_p = {ctrl['K_p'][0]} I, K_v = {ctrl['K_v'][0]} I, omega = {ctrl['omega']}, "
        f"Gamma = {ctrl['Gamma'][0]} I, Q = {ctrl['Q'][0]} I, Lambda = {ctrl['Lambda']}, nominal model = "
        f"{ctrl['model_scale']} x true.",
    ]


def _changed_settings(main: SimResult) -> list[tuple[str, str, str]]:
    """``(key, this run, default)`` for every setting that differs from the default preset
    (the paper's scenario), robot tables left to the Parameters section."""
    from .config import Config

    ref = Config.preset("corrected").as_tables()
    out = []
    for table, body in main.meta["config"].items():
        if table in ("simulation", "robot") or table not in ref or not isinstance(body, dict):
            continue
        for k, v in body.items():
            if ref[table].get(k) != v:
                out.append((f"{table}.{k}", _value(v), _value(ref[table].get(k))))
    return out


def _value(v) -> str:
    if isinstance(v, (list, tuple)):
        return ", ".join(_value(x) for x in v) if len(set(map(str, v))) > 1 else f"{_value(v[0])} (each)"
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def findings(runs: dict[str, SimResult]) -> list[str]:
    """The findings of the report, each computed from the runs it reports.

    Parameters
    ----------
    runs : dict of str to SimResult
        The runs of a ``compare`` folder, by controller.

    Returns
    -------
    list of str
        Markdown bullet lines.
    """
    main = runs.get("rfnn-hinf") or next(iter(runs.values()))
    paper = is_paper_robot(main)
    out: list[str] = []
    k = int(np.argmin(np.abs(main.t - 2.0)))
    for name, r in runs.items():  # a run that stopped is a finding first
        if r.meta.get("status") != "complete":
            out.append(f"- **{name} stopped** at t = {r.t[-1]:.4g} s: {r.meta.get('message') or 'no message'} "
                       "(its metrics cover the run up to there).")  # fmt: skip
    if paper and abs(main.t[k] - 2.0) < 1e-9:
        ours = main.X[k].copy()
        ours[[2, 5]] = np.degrees(ours[[2, 5]])
        X0 = np.asarray(main.meta["X_d"]).copy()
        X0[[2, 5]] = np.degrees(X0[[2, 5]])
        moved = np.abs(PAPER_X_2S - X0)
        off = np.abs(ours - PAPER_X_2S)
        names = [n for n, _ in _X_ROWS]
        close = [n for n, o, m in zip(names, off, moved) if o <= 0.1 * max(m, 1e-9)]
        far = [f"{n} ({o:.3g} {u}, {100 * o / max(m, 1e-9):.0f} % of the paper's motion)"
               for (n, u), o, m in zip(_X_ROWS, off, moved) if o > 0.1 * max(m, 1e-9)]  # fmt: skip
        out.append(f"- **Free motion (Figs. 4-8 at 2 s):** within 10 % of the paper's motion: {', '.join(close) or 'none'}; "
                   f"not reproduced: {', '.join(far) or 'none'}. The momentum balance below says why.")  # fmt: skip
    m = {name: metrics(r) for name, r in runs.items() if len(r.t) > 1}
    for name in ("rfnn-hinf", "no-compensation"):
        if name not in m:
            continue
        mm = m[name]
        final = max(mm[f"final_{n}"] for n, _ in _X_ROWS)
        verdict = "restores the capture pose" if mm["restored"] else "does **not** restore the capture pose"
        out.append(
            f"- **{name}** {verdict}: largest final error {final:.2g} (m, rad), settling "
            f"{_settling(mm['settling_time_s'])}, peak base torque {mm['peak_T_B']:.3g} N m."
        )
    if "no-compensation" in m and paper:
        claim = ("not reproduced: without compensation the pose is restored too" if m["no-compensation"]["restored"]
                 else "reproduced: without compensation the pose is not restored")  # fmt: skip
        out.append(f"- **The paper's Figs. 10-14** (no compensation fails): {claim}.")
    if "rfnn-hinf" in m and "mu-only" in m:
        parts = []
        for n, _ in _X_ROWS:
            a, b = m["rfnn-hinf"][f"rms_{n}"], m["mu-only"][f"rms_{n}"]
            parts.append(f"{n} {100 * (a - b) / b:+.0f} %")
        out.append("- **What the RFNN adds to mu** (RMS error of rfnn-hinf against mu-only, per output; negative is "
                   f"better): {', '.join(parts)}; settling {m['rfnn-hinf']['settling_time_s']:.3g} s against "
                   f"{m['mu-only']['settling_time_s']:.3g} s, effort x{m['rfnn-hinf']['effort'] / m['mu-only']['effort']:.2f}.")  # fmt: skip
    if "rfnn-hinf" in m and "no-compensation" in m:
        out.append(f"- **Torque cost:** rfnn-hinf needs x{m['rfnn-hinf']['peak_T_B'] / m['no-compensation']['peak_T_B']:.1f} "
                   "the peak base torque of the uncompensated law.")  # fmt: skip
    out += limit_findings(runs)
    if paper and _changed_settings(main):
        out.append("- **This run is not the paper's scenario:** its settings that differ are in the table below.")
    out.append(
        f"- Success criterion: a run restores the pose when it finishes, every final error is at most "
        f"{RESTORED_ERROR:g} (m, rad) and every output settles in its 2 % band within the run."
    )
    return out


def limit_findings(runs: dict[str, SimResult]) -> list[str]:
    """A finding per run that crossed a joint limit of the description or had its torques
    saturated (``meta["limits"]``, ``meta["saturation"]``).

    Parameters
    ----------
    runs : dict of str to SimResult
    """
    out = []
    for name, r in runs.items():
        crossed = r.meta.get("limits") or []
        if crossed:
            items = [f"{c['joint']} {c['kind']} {c['limit']:.4g} {LIMIT_UNITS[c['kind']]} (from t = "
                     f"{c['first_t']:.3g} s, worst {c['worst']:.4g})" for c in crossed]  # fmt: skip
            out.append(f"- **{name} crossed joint limits** of the description: {'; '.join(items)}.")
        clipped = r.meta.get("saturation") or []
        if clipped:
            items = [f"{c['joint']} at {c['limit']:.4g} N m (from t = {c['first_t']:.3g} s, commanded up to "
                     f"{c['worst']:.4g})" for c in clipped]  # fmt: skip
            out.append(f"- **{name} saturated** its torques (controller.saturate): {'; '.join(items)}.")
    return out


#: What the paper's flat parameters mean (model.md), by kind, and their units.
_MEANING = {"m": ("mass of ", "kg"), "I": ("central inertia of ", "kg m^2"), "l": ("length of ", "m"),
            "d0": ("base centre to each shoulder", "m"), "psi": ("mount angle of ", "rad"),
            "d_": ("target centre to the grip of ", "m"), "alpha_": ("grip angle of ", "rad")}  # fmt: skip
_BODIES = {
    "0": "the base",
    "l": "the target",
    "1": "link 1 (left arm)",
    "2": "link 2 (left arm)",
    "3": "link 3 (left arm)",
    "4": "link 4 (right arm)",
    "5": "link 5 (right arm)",
    "6": "link 6 (right arm)",
}


def _kind(key: str) -> str:
    if key == "d0":
        return "d0"
    for prefix in ("alpha_", "d_", "psi"):
        if key.startswith(prefix):
            return prefix
    return key[0]


def _which(key: str) -> str:
    """The body or arm a parameter belongs to, for its meaning."""
    kind = _kind(key)
    if kind == "d0":
        return ""
    if kind == "psi":
        return "the left arm" if key.endswith("1") else "the right arm"
    if kind in ("d_", "alpha_"):
        return "the left arm" if key.endswith("L") else "the right arm"
    return _BODIES.get(key[len(kind) :].lstrip("_"), key)


def _symbol(key: str) -> str:
    """``m_1``, ``I_0``, ``l_4``: the subscript apart, so that ``I1`` and ``l1`` do not look alike."""
    kind = _kind(key)
    if kind in ("m", "I", "l") and len(key) > 1:
        return f"{key[0]}_{key[1:].lstrip('_')}"
    return key


def _unit(u: str) -> str:
    return "rad" if u in ("rad", "deg") else u


#: BibTeX of the paper and of this software (CITATION.cff).
CITE = r"""```bibtex
@article{cheng2020fuzzy,
  author  = {Cheng, Jing and Chen, Li},
  title   = {The fuzzy neural network control scheme with {H}-infinity tracking characteristic of space robot
             system with dual-arm after capturing a spin spacecraft},
  journal = {IEEE/CAA Journal of Automatica Sinica},
  volume  = {7},
  number  = {5},
  pages   = {1417--1424},
  month   = sep,
  year    = {2020},
  doi     = {10.1109/JAS.2018.7511180}
}
@software{capture_ctrl,
  author  = {{The capture\_ctrl developers}},
  title   = {capture\_ctrl: dynamics and {RFNN} + {H}-infinity control of a dual-arm space robot after
             capturing a spinning target},
  version = {VERSION},
  license = {MIT}
}
```"""


def cite_block(version: str) -> list[str]:
    """The report's "Cite this" section.

    Parameters
    ----------
    version : str
        capture_ctrl's version that wrote the runs.
    """
    return ["## Cite this", "", CITE.replace("VERSION", version), ""]


def _embed(md_text: str, results_dir: Path) -> str:
    """Markdown -> HTML with every image embedded (a self-contained file)."""
    import base64
    import re

    import markdown

    body = markdown.markdown(md_text, extensions=["tables"])

    def inline(m):
        path = results_dir / m.group(1)
        if not path.is_file():
            return m.group(0)
        mime = "image/gif" if path.suffix == ".gif" else "image/png"
        return f'src="data:{mime};base64,{base64.b64encode(path.read_bytes()).decode()}"'

    return re.sub(r'src="([^"]+\.(?:png|gif))"', inline, body)


def write_report(results_dir: Path) -> tuple[Path, Path]:
    """Write the report from ``results_dir`` (runs/, metrics, figures/): findings first,
    each computed from the runs; then metrics, figures with captions, the free-motion
    comparison, and the parameters last.

    Parameters
    ----------
    results_dir : path
        A folder written by ``compare`` and ``plot``.

    Returns
    -------
    tuple of Path
        ``report.md`` and the self-contained ``report.html``.
    """
    runs = load_runs(results_dir)
    main = runs.get("rfnn-hinf") or next(iter(runs.values()))
    rows = [metrics(r) for r in runs.values() if len(r.t) > 1]
    figs = results_dir / "figures"
    if main.meta.get("dimension") == 3:
        return _write(results_dir, _spatial_report(runs, main, rows, figs))
    paper = is_paper_robot(main)
    cite = ("Cheng & Chen, *The fuzzy neural network control scheme with H-infinity tracking characteristic of space "
            "robot system with dual-arm after capturing a spin spacecraft*, IEEE/CAA JAS 7(5), 2020.")  # fmt: skip
    changed = _changed_settings(main)
    parts = [
        "# capture_ctrl reproduction report" if paper else f"# capture_ctrl report: robot {_robot_name(main)}",
        "",
        cite if paper else f"The controllers of {cite.rstrip('.')}, on this robot, which is not the paper's.",
        "",
        f"Scenario **{main.meta['scenario']}**, library `{main.meta['library_hash'][:12]}`, capture_ctrl "
        f"{main.meta['package_version']}.",
        "",
        "## Findings",
        "",
        *findings(runs),
        "",
        "## Scenario",
        "",
        *_scenario_text(main),
        "",
        *(
            [
                "Settings that differ from the default (the paper's scenario):",
                "",
                "| setting | this run | default |",
                "|---|---|---|",
                *[f"| {k} | {a} | {b} |" for k, a, b in changed],
                "",
            ]
            if changed
            else []
        ),  # fmt: skip
        "## Metrics (control phase)",
        "",
        "RMS errors of the outputs X (eq. 28) from the desired pose over the control phase:",
        "",
        *_table(
            rows,
            [("controller", "controller"), ("status", "status"), ("restored", "restored")]
            + [(f"rms_{n}", f"rms {n} [{_unit(u)}]") for n, u in _X_ROWS]
            + [("settling_time_s", "settling [s]")],
        ),
        "",
        "Final errors and inputs:",
        "",
        *_table(
            rows,
            [("controller", "controller")]
            + [(f"final_{n}", f"final {n} [{_unit(u)}]") for n, u in _X_ROWS]
            + [
                ("peak_T_B", "peak base torque T_B [N m]"),
                ("peak_tau1", "peak joint 1 torque [N m]"),
                ("effort", "effort, integral of sum tau_i^2 [N^2 s, N^2 m^2 s]"),
                ("closure_max", "largest weld residual [m, rad]"),
            ],
        ),  # fmt: skip
        "",
        "Settling: from t_on to the last exit from a 2 % band of each output's largest error. Every column: "
        "`metrics.csv`.",
        "",
    ]
    planned = planned_run(results_dir)
    if planned is not None:
        parts += capture_comparison(runs.get(planned.meta["controller"], main), planned)
    parts += ["## Figures", ""]
    by_name = {r.meta["controller"]: row for r, row in zip([r for r in runs.values() if len(r.t) > 1], rows)}
    if figs.is_dir():
        for p in sorted(figs.glob("*.png")) + sorted(figs.glob("*.gif")):
            fig, caption, paper_only = CAPTIONS.get(p.stem, ("-", p.stem.replace("_", " "), ""))
            if p.stem.startswith("torques_"):
                caption = f"Actuator inputs tau (eq. 25, 47) of {p.stem[len('torques_') :]}."
            title = f"{fig} of the paper" if fig != "-" and paper else _figure_title(p.stem)
            caption = f"{caption} {paper_only}".strip() if paper else caption
            name = next((n for n in by_name if p.stem.endswith("_" + n)), None)
            if name is not None and not p.stem.startswith("torques_"):
                caption += " " + outcome(name, by_name[name])
            parts += [f"### {title}", "", f"![{p.stem}](figures/{p.name})", "", f"*{caption}*", ""]
    if paper and main.t[-1] >= 2.0:
        parts += [
            "## Paper vs ours: the state after 2 s of free motion",
            "",
            paper_vs_ours(main),
            "",
            "Nothing was tuned to match: the conventions are those of docs/model.md. " + _momentum_check(main),
            "",
        ]
    parts += [
        "## Known defects of the paper"
        if paper
        else "## Defects of the paper's equations (they concern the controller on any robot)",
        "",
        "- Eq. 39 with the printed omega = 0.05 and Gamma = 0.2 I has no positive definite solution (its Hamiltonian "
        "has 12 eigenvalues on the imaginary axis); the default preset 'corrected' uses omega = 0.5.",
        "- Eq. 39's identity is 6 x 6, eq. 19's exponent is (x - a)^2 / b^2, eq. 17's H-bar ends in J_L, eq. 35 has "
        "K_p e, eq. 9's inverse is the pseudo-inverse of eq. 6, eq. 15's R qf_dot is U M q_dot, eq. 1's input is the "
        "9-vector of eq. 7 (actuated base). See docs/model.md.",
        "- The Lambda of eq. 40 and the recurrence of eq. 20 are not given; see docs/controller.md.",
        "",
        "## Parameters",
        "",
    ]
    params = main.meta.get("params")
    if params:
        parts += ["| symbol | meaning | value | unit |", "|---|---|---|---|"]
        parts += [f"| `{_symbol(k)}` | {_MEANING.get(_kind(k), (k, ''))[0]}{_which(k)} | {v:.6g} | "
                  f"{_MEANING.get(_kind(k), ('', '-'))[1]} |" for k, v in params.items()]  # fmt: skip
    else:
        parts += _robot_table(main.meta["robot"])
    parts += ["", *cite_block(str(main.meta.get("package_version", "")))]
    abl = results_dir / "ablation" / "ablation.md"
    if abl.exists():
        parts += ["", "## Scenarios and ablation", "", abl.read_text()]
    return _write(results_dir, parts)


def _spatial_report(runs: dict, main, rows: list[dict], figs: Path) -> list[str]:
    """The report of a spatial robot's runs (docs/controller.md, "In 3D"): findings, the pose
    errors of each controller, the figures and the robot."""
    from .metrics import summary_columns
    from .robot3d import SpatialRobot

    cols = [c for c in summary_columns(rows[0]) if c not in ("scenario",)]
    restored = [r["controller"] for r in rows if r.get("restored")]
    best = min((r for r in rows if r.get("restored")), key=lambda r: r["settling_time_s"], default=None)
    net = main.meta.get("rfnn") or {}
    findings_ = [
        f"- Restored the capture pose (final errors <= 1e-3 m and rad, settled): "
        f"{', '.join(restored) or 'none'} of {len(rows)} controllers.",
        *([f"- Fastest to settle: {best['controller']} ({best['settling_time_s']:.3g} s after t_on)."] if best else []),
        f"- {main.meta['controller']}: final errors " + ", ".join(f"{k} {v:.2g}" for k, v in main.final_errors().items())
        + " [m, rad]; the welds stay closed to " + f"{max(r['closure_max'] for r in rows):.2g}.",
        *([f"- Its networks (per subsystem: {', '.join(net['subsystems'])}): certified bound "
           f"{net['err_bound_rel']:.2g} of the largest output (tolerance {net['tolerance']:g}), peak ranks "
           f"{net['peak_ranks']}."] if "err_bound_rel" in net else []),
        *limit_findings(runs),
    ]  # fmt: skip
    parts = [
        f"# capture_ctrl report: spatial robot {main.meta['structure']}",
        "",
        'The controller of Cheng & Chen (IEEE/CAA JAS 7(5), 2020) on SE(3) x SE(3): docs/controller.md, "In 3D".',
        "",
        f"Scenario **{main.meta['scenario']}**, library `{main.meta['library_hash'][:12]}`, capture_ctrl "
        f"{main.meta['package_version']}.",
        "",
        "## Findings",
        "",
        *findings_,
        "",
        "## Metrics (control phase)",
        "",
        "rms: the largest of the base's and of the target's outputs (m and attitude coordinates); final errors "
        "from the desired pose in m and rad (the angle of R_d^T R). Every column: `metrics.csv`.",
        "",
        *_table(rows, [(c, c.replace("final_", "final ").replace("_", " ")) for c in cols]),
        "",
        "## Figures",
        "",
    ]
    if figs.is_dir():
        for p in sorted(figs.glob("*.png")) + sorted(figs.glob("*.gif")):
            parts += [f"### {_figure_title(p.stem)}", "", f"![{p.stem}](figures/{p.name})", ""]
    robot = SpatialRobot.from_mapping(main.meta["robot"])
    return parts + ["## The robot", "", "```toml", robot.toml().rstrip(), "```"]


def _write(results_dir: Path, parts: list[str]) -> tuple[Path, Path]:
    text = "\n".join(parts) + "\n"
    md_path, html_path = results_dir / "report.md", results_dir / "report.html"
    with atomic_path(md_path) as tmp:
        tmp.write_text(text)
    html = (
        "<!doctype html><html><head><meta charset='utf-8'><title>capture_ctrl report</title>"
        "<style>body{font-family:sans-serif;max-width:62em;margin:auto;padding:1em}"
        "table{border-collapse:collapse;display:block;overflow-x:auto;max-width:100%}"
        "td,th{border:1px solid #ccc;padding:2px 6px;font-size:85%;white-space:nowrap}"
        "img{max-width:100%}em{color:#444}</style></head><body>" + _embed(text, results_dir) + "</body></html>"
    )
    with atomic_path(html_path) as tmp:
        tmp.write_text(html)
    return md_path, html_path


def _settling(seconds: float) -> str:
    return f"{seconds:.3g} s after t_on" if np.isfinite(seconds) else "never within the run"


def _figure_title(stem: str) -> str:
    """A figure's own title from its file stem (``fig04_base_position_rfnn-hinf`` ->
    ``Base position, rfnn-hinf``), without the paper's figure number."""
    words = stem.split("_")
    if words[0].startswith("fig") and words[0][3:].isdigit():
        words = words[1:]
    controller = words[-1] if "-" in words[-1] or words[-1] == "pd" else None
    text = " ".join(words[:-1] if controller else words).replace("load", "target")
    return text.capitalize() + (f", {controller}" if controller else "")


def _robot_table(robot: dict) -> list[str]:
    """The robot description as tables: base and target, then one row per link."""
    lines = ["| body | mass [kg] | central inertia [kg m^2] |", "|---|---|---|",
             f"| base | {robot['base']['mass']:.6g} | {robot['base']['inertia']:.6g} |",
             f"| target | {robot['target']['mass']:.6g} | {robot['target']['inertia']:.6g} |", "",
             "| arm | mount d [m], psi [rad] | grip x, y [m], alpha [rad] | link | length [m] | mass [kg] | "
             "inertia [kg m^2] | com |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for a in robot["arms"]:
        g = a.get("grip")
        grip = f"{g['x']:.6g}, {g['y']:.6g}, {g['alpha']:.6g}" if g else "free"
        for j, k in enumerate(a["links"]):
            head = (a["name"], f"{a['mount']['d']:.6g}, {a['mount']['psi']:.6g}", grip) if j == 0 else ("", "", "")
            lines.append(f"| {' | '.join(head)} | {j + 1} | {k['length']:.6g} | {k['mass']:.6g} | {k['inertia']:.6g} | "
                         f"{k['com']:.6g} |")  # fmt: skip
    return lines
