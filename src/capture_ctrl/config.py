"""The scenario configuration: TOML in, validated frozen dataclasses out, TOML back.

Tables and keys follow model.md's spelling of the paper's symbols::

    [robot]      a description (base, target, [[robot.arms]]: robot.py), or the paper's
                 flat keys m0 I0 m1..m6 I1..I6 l1..l6 d0 psi1 psi2 (Params)
    [load]       m_l I_l d_L d_R, with the flat keys only          (Params)
    [capture]    alpha_L alpha_R (flat keys only), the capture pose, load velocity and
                 the elbow side of each arm (``elbow = {left = "inward"}``)
    [controller] name, gains, H-infinity, RFNN, distribution, sampling
    [simulation] t_end, plant step, output sampling, guards

Either form is read into one :class:`~capture_ctrl.robot.Robot` (``Config.robot``).
Per-arm settings are tables keyed by arm name (``capture.elbow``,
``scenario.model_grip_factor``); a name that is not an arm of the robot is an error that
names the arms. The paper's spellings ``elbow_L`` / ``elbow_R``, ``model_d_L_factor`` /
``model_d_R_factor`` are read as the entries of the arms named ``left`` / ``right``.

The physical parameters (``[robot]``, ``[load]``, the grip angles) and the capture pose
are required; every other key takes the default preset's value. Unknown keys are
rejected with the closest known key suggested, and every value is checked (type,
finiteness, range, with its unit in the message). Parsing is TOML only (``tomli``):
no eval, no pickle.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError, suggest
from .examples import catalogue, resolve
from .io import read_toml, write_toml_tables
from .kinds import controller_names
from .names import ELBOWS, REFERENCES
from .params import PARAM_FIELDS, Params
from .presets import DEFAULT_PRESET, PRESETS, SCENARIOS
from .robot import PlanarRobot, Robot
from .robot3d import SpatialRobot
from .values import check_value

log = logging.getLogger(__name__)

__all__ = [
    "CaptureSpec",
    "Config",
    "ControllerSettings",
    "PRESETS",
    "PlanSettings",
    "SimSettings",
    "SpatialConfig",
    "load_config",
]


def _f(default, unit: str, rule: str, doc: str, source: str, kind: str | None = None,
       within: tuple[float, float, str] | None = None):  # fmt: skip
    """A dataclass field carrying its unit, rule, meaning and source; ``within = (lo, hi,
    why)`` bounds the magnitude of every entry to ``[lo, hi]`` (0 always allowed where the
    rule allows it)."""
    if isinstance(default, (list, tuple)):
        kind, default = kind or f"vec{len(default)}", tuple(default)
    meta = {"unit": unit, "rule": rule, "doc": doc, "source": source, "kind": kind or "float", "within": within}
    if isinstance(default, dict):
        return field(default_factory=dict, metadata=meta)
    return field(default=default, metadata=meta)


def _check_within(name: str, v: float, m, label: str) -> None:
    if m.get("within") is None or v == 0:
        return
    lo, hi, why = m["within"]
    if not lo <= abs(v) <= hi:
        raise ConfigError(f"{label}{name} = {v:g} is outside |{name}| in [{lo:g}, {hi:g}] [{m['unit']}]: {why}")


def _validate(obj, table: str) -> None:
    """Check and normalise every field of a settings dataclass in place."""
    for f in dataclasses.fields(obj):
        m, v, label = f.metadata, getattr(obj, f.name), f"{table}."
        kind = m["kind"]
        if kind == "float":
            v = check_value(f.name, v, m["unit"], m["rule"], label)
            _check_within(f.name, v, m, label)
        elif kind == "int":
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ConfigError(f"{label}{f.name} must be an integer >= 1 [{m['unit']}], got {v!r}")
            v = int(v)
        elif kind.startswith("vec"):
            sizes = None if kind == "vec*" else [int(k) for k in kind[3:].split("|")]  # vec6|12: planar | spatial
            n = sizes[0] if sizes else None
            if isinstance(v, (int, float)) and not isinstance(v, bool) and f.name in _SCALAR_OK:
                v = [v] * (n or 1)
            if not isinstance(v, (list, tuple, np.ndarray)) or (len(v) not in sizes if sizes else not len(v)):
                what = f"a list of {' or '.join(map(str, sizes))} numbers" if sizes else "a non-empty list of numbers"
                raise ConfigError(f"{label}{f.name} must be {what} [{m['unit']}], got {v!r}")
            v = tuple(check_value(f"{f.name}[{i}]", x, m["unit"], m["rule"], label) for i, x in enumerate(v))
            for i, x in enumerate(v):
                _check_within(f"{f.name}[{i}]", x, m, label)
        elif kind.startswith("per-arm:"):
            if not isinstance(v, Mapping):
                raise ConfigError(f"{label}{f.name} must be a table of arm name = value, got {v!r}")
            rule = kind.split(":", 1)[1]
            out = {}
            for arm, x in v.items():
                if rule.startswith("choice:"):
                    if x not in rule[7:].split(","):
                        raise ConfigError(f"{label}{f.name}.{arm} must be one of {rule[7:].replace(',', ', ')}, "
                                          f"got {x!r}")  # fmt: skip
                    out[str(arm)] = x
                else:
                    out[str(arm)] = check_value(f"{f.name}.{arm}", x, m["unit"], rule, label)
            v = out
        elif kind == "bool":
            if not isinstance(v, (bool, np.bool_)):
                raise ConfigError(f"{label}{f.name} must be true or false, got {v!r}")
            v = bool(v)
        elif kind.startswith("choice:") or kind == "controller":
            choices = list(controller_names()) if kind == "controller" else kind.split(":", 1)[1].split(",")
            if v not in choices:
                raise ConfigError(
                    f"{label}{f.name} must be one of {', '.join(choices)}, got {v!r}{suggest(str(v), choices)}"
                )
        object.__setattr__(obj, f.name, v)


_SCALAR_OK = {"K_p", "K_v", "Q", "Gamma", "E", "widths", "viscous", "coulomb", "noise_X", "noise_X_dot"}


@dataclass(frozen=True)
class CaptureSpec:
    """The capture: poses at the instant of contact and the pre-impact rates (section IV)."""

    x0: float = _f(0.3, "m", "finite", "base mass-centre x at capture", "section IV")
    y0: float = _f(0.3, "m", "finite", "base mass-centre y at capture", "section IV")
    th0: float = _f(0.0, "rad", "finite", "base attitude at capture", "section IV")
    x_l: float = _f(0.3, "m", "finite", "load mass-centre x at capture", "section IV")
    y_l: float = _f(4.1281, "m", "finite", "load mass-centre y at capture", "section IV")
    th_l: float = _f(0.0, "rad", "finite", "load attitude at capture", "section IV")
    x_l_dot: float = _f(-0.4, "m/s", "finite", "pre-impact load velocity x", "section IV")
    y_l_dot: float = _f(-0.2, "m/s", "finite", "pre-impact load velocity y", "section IV")
    th_l_dot: float = _f(-0.3, "rad/s", "finite", "pre-impact load spin", "section IV")
    q_dot: tuple = _f([0.0] * 9, "m/s, rad/s", "finite", "pre-impact robot rates [x0 y0 th0 th1..th6]_dot (one per "
                      "coordinate; equal entries fit any robot)", "section IV (at rest)", kind="vec*")  # fmt: skip
    elbow: dict = _f({}, "-", "per-arm", "elbow side of each three-link gripping arm, by arm name: outward "
                     "(away from the base centre, the default) or inward", "model.md",
                     kind="per-arm:choice:" + ",".join(ELBOWS))  # fmt: skip

    def __post_init__(self) -> None:
        _validate(self, "capture")

    @property
    def base_pose(self) -> np.ndarray:
        return np.array([self.x0, self.y0, self.th0])

    @property
    def load_pose(self) -> np.ndarray:
        return np.array([self.x_l, self.y_l, self.th_l])

    @property
    def load_velocity(self) -> np.ndarray:
        return np.array([self.x_l_dot, self.y_l_dot, self.th_l_dot])


#: ``rfnn_algorithm = "auto"``: under measurement noise, the dual form up to this much control
#: time [s] (measured on `noisy`: 20 s took 10.3 s dual against 17.9 s low-rank; the dual
#: form's cost grows with the square of the length, the low-rank one's linearly; docs/rfnn.md).
AUTO_DUAL_SECONDS = 40.0


@dataclass(frozen=True)
class ControllerSettings:
    """Section III controller and its digital implementation."""

    name: str = _f("rfnn-hinf", "-", "choice", "controller (rfnn-hinf is the paper's; capture_ctrl.kinds."
                   "register_controller adds your own)", "section III", kind="controller")  # fmt: skip
    t_on: float = _f(2.0, "s", "nonnegative", "control starts (free motion before)", "section IV")
    rate: float = _f(1000.0, "Hz", "positive", "sample-and-hold rate",
                     "not in the paper: chosen as a typical digital servo rate")  # fmt: skip
    K_p: tuple = _f(
        [1.0] * 6, "1/s^2", "positive", "diagonal of K_p (12 entries for a spatial robot)", "section IV", kind="vec6|12"
    )
    K_v: tuple = _f(
        [2.0] * 6, "1/s", "positive", "diagonal of K_v (12 entries for a spatial robot)", "section IV", kind="vec6|12"
    )
    model_scale: float = _f(0.8, "-", "positive", "nominal model M_X_hat = scale M_bar_X, H_X_hat = scale H_bar_X",
                            "section IV")  # fmt: skip
    omega: float = _f(0.05, "-", "positive", "H-infinity attenuation index omega (eq. 39)", "section IV")
    Gamma: tuple = _f([0.2] * 6, "-", "positive", "diagonal of the H-infinity gain Gamma (eq. 38)", "section IV",
                      kind="vec6|12")  # fmt: skip
    Q: tuple = _f([12.0] * 12, "-", "positive", "diagonal of Q in eq. 39", "section IV", kind="vec12|24")
    Lambda: float = _f(1.0e-5, "-", "positive", "adaptive-law gain Lambda (eq. 40); smaller learns faster",
                       "not in the paper: best of a search over 1e-5..10 (docs/controller.md); the "
                       "network's output then exceeds the model term")  # fmt: skip
    centres: tuple = _f([-0.5, 0.0, 0.5], "-", "finite", "Gaussian centres a_ij, same for every input",
                        "section IV", kind="vec3")  # fmt: skip
    widths: tuple = _f(
        [0.5] * 3,
        "-",
        "positive",
        "Gaussian widths b_ij",
        "section IV",
        kind="vec3",
        within=(1e-6, 1e6, "narrower or wider Gaussians lose every digit of the memberships"),
    )
    recurrence: float = _f(0.0, "-", "finite", "membership self-feedback gain r (eq. 20 reading; 0 = static)",
                           "not in the paper: eq. 20 gives no value (docs/controller.md)",
                           within=(0.0, 1e3, "the fed-back membership (<= 1) would swamp every error"))  # fmt: skip
    leakage: float = _f(0.0, "1/s", "nonnegative", "sigma-modification: W_dot = eq. 40 - leakage W; with the dual "
                        "network it also bounds the cost per sample (terms older than ln(1e16)/leakage s are dropped)",
                        "not in the paper: 0 = the paper's law")  # fmt: skip
    max_weight_norm: float = _f(0.0, "-", "nonnegative", "projection: keep ||W||_F <= this (0 = off)",
                                "not in the paper: robustness option for long runs")  # fmt: skip
    rfnn_algorithm: str = _f("auto", "-", "choice", "how the network keeps W: low-rank (bounded cost per "
                             "period, certified error bound, docs/rfnn.md), dual (exact, one stored term per "
                             "period: the cost grows with the run) or auto (dual for measurement noise over at "
                             "most 40 s of control, where it is faster; low-rank else)",
                             "not in the paper: issues 15, 25", kind="choice:auto,low-rank,dual")  # fmt: skip
    rfnn_tolerance: float = _f(1.0e-9, "-", "fraction", "low-rank network: certified bound on |W^T Phi - exact| "
                               "relative to the largest |W^T Phi| of the run",
                               "not in the paper: issue 15")  # fmt: skip
    rfnn_max_rank: int = _f(729, "-", "int", "low-rank network: capacity of each basis (memory is fixed by it; "
                            "clamped to n^(m/2), where the representation is exact)", "not in the paper: issue 15",
                            kind="int")  # fmt: skip
    E: tuple = _f([1.0] * 6, "-", "positive", "diagonal of E in eq. 47, one per joint or one for all (larger E_ii: "
                  "more torque on joint i)", "not in the paper: E is not given; identity = plain minimum norm",
                  kind="vec*")  # fmt: skip
    model: str = _f("nominal", "-", "choice", "the controller's model: nominal (model_scale x the configured one), or "
                    "identified from the free motion at t_on (capture_ctrl.identify; scale 1)",
                    "not in the paper: issue 17", kind="choice:nominal,identified")  # fmt: skip
    null_K_p: float = _f(1.0, "1/s^2", "positive", "null-space stiffness toward the capture posture (robots with "
                         "more than 6 degrees of freedom)", "not in the paper: redundant robots only")  # fmt: skip
    null_K_v: float = _f(2.0, "1/s", "positive", "null-space damping of the internal motion (robots with more than 6 "
                         "degrees of freedom)", "not in the paper: redundant robots only")  # fmt: skip
    saturate: bool = _f(False, "-", "bool", "clip each joint's commanded torque to its effort limit (the "
                        "description's limits) before it is held; meta['saturation'] records what was clipped (the "
                        "run takes the Python loop)", "not in the paper: actuator limits", kind="bool")  # fmt: skip

    def __post_init__(self) -> None:
        _validate(self, "controller")
        if self.leakage * self.period >= 1:
            raise ConfigError(
                f"controller.leakage * period = {self.leakage:g} 1/s x {self.period:g} s = "
                f"{self.leakage * self.period:g} must be < 1: the discrete update W <- (1 - leakage T) W ... would "
                "flip the weights' sign every period (lower controller.leakage or raise controller.rate)"
            )

    @property
    def period(self) -> float:
        return 1.0 / self.rate


@dataclass(frozen=True)
class SimSettings:
    """Integration, output sampling and guards."""

    t_end: float = _f(20.0, "s", "positive", "end of the run", "section IV figures")
    dt: float = _f(1.0e-3, "s", "positive", "plant RK4 step (a divisor of the control period)",
                   "not in the paper: conserves energy to 1e-11 over 2 s")  # fmt: skip
    integrator: str = _f("dop853", "-", "choice", "free phases (before t_on; the whole run without control): "
                         "dop853 takes the steps rtol and atol need and samples its dense output; rk4 takes steps "
                         "of dt. Under control every step is RK4 of dt (sample and hold)",
                         "not in the paper: 20 s of free motion in about 80 steps instead of 20,000",
                         kind="choice:dop853,rk4")  # fmt: skip
    rtol: float = _f(1.0e-11, "-", "positive", "relative tolerance of dop853 (free phases)",
                     "not in the paper: every example's 20 s free motion keeps its invariants to 3e-11",
                     within=(1e-14, 1e-3, "below 1e-14 no step can meet it; above 1e-3 the free motion is not "
                             "worth recording"))  # fmt: skip
    atol: float = _f(1.0e-13, "m, rad, m/s, rad/s", "positive", "absolute tolerance of dop853 (free phases)",
                     "not in the paper", within=(1e-16, 1e-3, "below 1e-16 no step can meet it"))  # fmt: skip
    sample_rate: float = _f(100.0, "Hz", "positive", "output sampling (plus the exact end time)",
                            "not in the paper")  # fmt: skip
    max_condition: float = _f(1.0e8, "-", "positive", "largest condition number of G_R, J_lL, J_0, M_bar",
                              "not in the paper: guard")  # fmt: skip
    max_position: float = _f(1.0e3, "m", "positive", "bound on |x0|, |y0|, |x_l|, |y_l|", "not in the paper: guard")
    max_rate: float = _f(1.0e2, "m/s, rad/s", "positive", "bound on every |qf_dot|", "not in the paper: guard")
    max_closure: float = _f(1.0e-6, "m, rad", "positive", "bound on the weld residual norm (the chain stays closed)",
                            "not in the paper: guard")  # fmt: skip
    max_steps: float = _f(1.0e8, "-", "positive", "largest number of plant steps t_end / dt a run may ask for",
                          "not in the paper: bounds the work of a config")  # fmt: skip
    max_memory: float = _f(4096.0, "MB", "positive", "largest memory a run may need (recorded samples, RFNN history)",
                           "not in the paper: bounds the memory of a config")  # fmt: skip
    limits: str = _f("record", "-", "choice", "at a joint limit of the description: record it in meta['limits'], "
                     "or stop the run there (LimitError, the partial result kept); read at the output samples",
                     "not in the paper: the description's joint limits", kind="choice:record,stop")  # fmt: skip

    def __post_init__(self) -> None:
        _validate(self, "simulation")


@dataclass(frozen=True)
class ScenarioSettings:
    """Uncertainty the controller does not know about, and the reference (issue 9 scenarios)."""

    model_m_l_factor: float = _f(1.0, "-", "positive", "controller's model: m_l = factor x true m_l",
                                 "not in the paper: unknown-target scenario")  # fmt: skip
    model_I_l_factor: float = _f(1.0, "-", "positive", "controller's model: I_l = factor x true I_l",
                                 "not in the paper: unknown-target scenario")  # fmt: skip
    model_grip_factor: dict = _f({}, "-", "per-arm", "controller's model: each gripping arm's grip point "
                                 "(x, y) = factor x the true one, by arm name (default 1)",
                                 "not in the paper: unknown-target scenario", kind="per-arm:positive")  # fmt: skip
    bias: tuple = _f([0.0] * 3, "N, N, N m", "finite", "constant base thruster bias (plant only; spatial: force "
                     "and torque, 6 entries, base frame)", "not in the paper: disturbed scenario",
                     kind="vec3|6")  # fmt: skip
    viscous: tuple = _f([0.0] * 6, "N m s/rad", "nonnegative", "viscous friction of each joint (plant only)",
                        "not in the paper: disturbed scenario", kind="vec*")  # fmt: skip
    coulomb: tuple = _f([0.0] * 6, "N m", "nonnegative", "Coulomb friction of each joint, smoothed (plant only)",
                        "not in the paper: disturbed scenario", kind="vec*")  # fmt: skip
    coulomb_speed: float = _f(0.01, "rad/s", "positive", "Coulomb smoothing: F_c tanh(w / coulomb_speed)",
                              "not in the paper: disturbed scenario")  # fmt: skip
    reference: str = _f("regulation", "-", "choice", "regulation to the capture pose, or a quintic move",
                        "section IV (regulation); tracking scenario",
                        kind="choice:" + ",".join(REFERENCES))  # fmt: skip
    move: tuple = _f([0.0] * 6, "m, m, rad, m, m, rad", "finite", "quintic move of X_d from the capture pose "
                     "(spatial: 12 entries in the task's coordinates, docs/controller.md)",
                     "not in the paper: tracking scenario", kind="vec6|12")  # fmt: skip
    move_start: float = _f(2.0, "s", "nonnegative", "start of the quintic move", "not in the paper: tracking")
    move_duration: float = _f(6.0, "s", "positive", "duration of the quintic move", "not in the paper: tracking")
    noise_X: tuple = _f([0.0] * 6, "m, m, rad, m, m, rad", "nonnegative", "std of measurement noise on X",
                        "not in the paper: noisy scenario", kind="vec6|12",
                        within=(0.0, 1e3, "a noise this large swamps every signal of the model"))  # fmt: skip
    noise_X_dot: tuple = _f([0.0] * 6, "m/s, rad/s", "nonnegative", "std of measurement noise on X_dot",
                            "not in the paper: noisy scenario", kind="vec6|12",
                        within=(0.0, 1e3, "a noise this large swamps every signal of the model"))  # fmt: skip
    noise_seed: int = _f(1, "-", "int", "seed of the measurement noise", "not in the paper: noisy scenario",
                         kind="int")  # fmt: skip
    noise_q: float = _f(0.0, "m, rad", "nonnegative", "std of the measured robot coordinates (identification)",
                        "not in the paper: noisy scenario",
                        within=(0.0, 1e3, "a noise this large swamps every signal of the model"))  # fmt: skip
    noise_qd: float = _f(0.0, "m/s, rad/s", "nonnegative", "std of the measured robot rates (identification)",
                         "not in the paper: noisy scenario",
                        within=(0.0, 1e3, "a noise this large swamps every signal of the model"))  # fmt: skip

    def __post_init__(self) -> None:
        _validate(self, "scenario")

    def disturbance(self, n_joints: int = 6) -> np.ndarray:
        """The plant's disturbance vector d of :meth:`PlanarModel.disturbance` for a robot of
        ``n_joints`` joints (the friction lists fitted to it).

        Parameters
        ----------
        n_joints : int
            Joints of the robot.
        """
        return np.concatenate([self.bias, fit("scenario.viscous", self.viscous, n_joints),
                               fit("scenario.coulomb", self.coulomb, n_joints), [self.coulomb_speed]])  # fmt: skip


@dataclass(frozen=True)
class PlanSettings:
    """The planned capture (issue 39, :func:`capture_ctrl.plan.plan_capture`): its window,
    discretisation, objective weights and bounds."""

    horizon: float = _f(4.0, "s", "positive", "the plan starts this long before the waiting capture's contact "
                        "instant (t = 0), the robot at rest in the capture pose",
                        "not in the paper: issue 39")  # fmt: skip
    t_c_min: float = _f(-3.0, "s", "finite", "earliest capture time, from the waiting capture's contact instant",
                        "not in the paper: issue 39")  # fmt: skip
    t_c_max: float = _f(1.0, "s", "finite", "latest capture time, from the waiting capture's contact instant",
                        "not in the paper: issue 39")  # fmt: skip
    intervals: int = _f(20, "-", "int", "collocation intervals from the plan's start to the capture (the torque is "
                        "held over each)", "not in the paper: issue 39", kind="int")  # fmt: skip
    t_free: float = _f(2.0, "s", "nonnegative", "the free interval after the capture that the objective's base "
                       "terms see (the captured chain without torque; 0: the impact's instant only)",
                       "not in the paper: issue 39 (the paper's 2 s before t_on)")  # fmt: skip
    intervals_free: int = _f(8, "-", "int", "collocation intervals of that free interval", "not in the paper: issue 39",
                             kind="int")  # fmt: skip
    degree: int = _f(4, "-", "int", "Radau collocation points per interval (order 2 degree - 1 at its ends)",
                     "not in the paper: issue 39", kind="int")  # fmt: skip
    w_attitude: float = _f(1.0e5, "1/(rad^2 s)", "nonnegative", "weight of the integral of the base attitude's "
                           "squared deviation from its start over the approach and the free interval after it",
                           "not in the paper: issue 39")  # fmt: skip
    w_rate: float = _f(1.0e2, "s/rad^2", "nonnegative", "weight of the integral of the base's squared spin rate "
                       "over the approach and the free interval after it", "not in the paper: issue 39")  # fmt: skip
    w_effort: float = _f(1.0e-1, "1/(N^2 m^2 s)", "nonnegative", "weight of the integral of the squared joint "
                         "torques", "not in the paper: issue 39")  # fmt: skip
    w_soft: float = _f(3.0e4, "s^2/m^2", "nonnegative", "weight of the squared velocity of the hands relative to "
                       "their grips at the capture (m/s and rad/s alike)", "not in the paper: issue 39")  # fmt: skip
    w_after: float = _f(1.0e5, "s^2/rad^2", "nonnegative", "weight of the base's squared spin rate just after the "
                        "impact", "not in the paper: issue 39")  # fmt: skip
    max_torque: float = _f(20.0, "N m", "positive", "bound on each joint torque where the description gives no "
                           "effort limit", "not in the paper: issue 39")  # fmt: skip
    max_rate: float = _f(0.0, "rad/s", "nonnegative", "bound on each joint rate (at the intervals' ends) where the "
                         "description gives no velocity limit (0: none; each bound doubles IPOPT's iterations on the "
                         "paper's robot). spatial-dual sets 3: without it a light wrist spins as a reaction wheel "
                         "faster than the collocation resolves", "not in the paper: issue 39")  # fmt: skip
    tolerance: float = _f(1.0e-9, "-", "positive", "IPOPT's tolerance", "not in the paper: issue 39",
                          within=(1e-14, 1e-2, "IPOPT stops at its own floor below 1e-14"))  # fmt: skip
    max_iter: int = _f(500, "-", "int", "IPOPT's iteration limit", "not in the paper: issue 39", kind="int")
    track_kp: float = _f(400.0, "N m/rad", "nonnegative", "simulate --plan: stiffness of the joint-space tracking "
                         "term added to the planned torques (about the approach the controller's model predicts)",
                         "not in the paper: issue 39")  # fmt: skip
    track_kd: float = _f(40.0, "N m s/rad", "nonnegative", "simulate --plan: damping of that tracking term",
                         "not in the paper: issue 39")  # fmt: skip
    capture_radius: float = _f(0.01, "m", "positive", "simulate --plan: the grippers close when every gripping hand "
                               "is this near its grip at the nearest approach; farther is a missed capture",
                               "not in the paper: issue 39")  # fmt: skip

    def __post_init__(self) -> None:
        _validate(self, "plan")
        if not self.t_c_min < self.t_c_max:
            raise ConfigError(f"plan.t_c_min = {self.t_c_min:g} s must be below plan.t_c_max = {self.t_c_max:g} s")
        if self.t_c_min <= -self.horizon:
            raise ConfigError(f"plan.t_c_min = {self.t_c_min:g} s must be after the plan's start, -plan.horizon = "
                              f"{-self.horizon:g} s")  # fmt: skip


def fit(label: str, values, n: int) -> np.ndarray:
    """``values`` as n entries: a list of n, or of equal entries (any length) spread to n.

    Raises
    ------
    ConfigError
        A list of other length with different entries.
    """
    v = np.asarray(values, dtype=float)
    if len(v) == n:
        return v
    if len(v) and np.all(v == v[0]):
        return np.full(n, v[0])
    raise ConfigError(f"{label} must have {n} entries for this robot (or equal entries), got {len(v)}")


_TABLES = {"capture": CaptureSpec, "controller": ControllerSettings, "simulation": SimSettings,
           "scenario": ScenarioSettings, "plan": PlanSettings}  # fmt: skip
_PARAM_TABLES = {"robot": [f for f in PARAM_FIELDS if f.table == "robot"],
                 "load": [f for f in PARAM_FIELDS if f.table == "load"]}  # fmt: skip
_CAPTURE_PARAMS = [f.name for f in PARAM_FIELDS if f.table == "capture"]


#: The paper's spellings of per-arm settings: ``(table, key) -> (per-arm key, arm name)``.
ALIASES: dict[tuple[str, str], tuple[str, str]] = {
    ("capture", "elbow_L"): ("elbow", "left"), ("capture", "elbow_R"): ("elbow", "right"),
    ("scenario", "model_d_L_factor"): ("model_grip_factor", "left"),
    ("scenario", "model_d_R_factor"): ("model_grip_factor", "right"),
}  # fmt: skip


def _resolve_aliases(table: str, body: Mapping[str, Any], current: Any = None) -> dict[str, Any]:
    """``body`` with the paper's per-arm spellings moved into their per-arm tables, each
    per-arm table merged over ``current``'s (the settings being changed)."""
    out = dict(body)
    for (t, key), (per_arm, arm) in ALIASES.items():
        if t == table and key in out:
            out.setdefault(per_arm, {})
            if not isinstance(out[per_arm], Mapping):
                break  # the type error is the per-arm key's own
            out[per_arm] = {**out[per_arm], arm: out.pop(key)}
    if current is not None:
        for k, v in out.items():
            if isinstance(v, Mapping) and isinstance(getattr(current, k, None), Mapping):
                out[k] = {**getattr(current, k), **v}
    return out


def schema() -> dict[str, list[str]]:
    """Every table and its keys."""
    out = {t: [f.name for f in fs] for t, fs in _PARAM_TABLES.items()}
    out["capture"] = _CAPTURE_PARAMS + [f.name for f in dataclasses.fields(CaptureSpec)]
    for t in ("controller", "simulation", "scenario", "plan"):
        out[t] = [f.name for f in dataclasses.fields(_TABLES[t])]
    return out


#: Keys a config file must give: the physical parameters and the capture pose. Every
#: other key defaults to the default preset's value.
POSE = ["x0", "y0", "th0", "x_l", "y_l", "th_l"]
REQUIRED: dict[str, list[str]] = {
    **{t: [f.name for f in fs] for t, fs in _PARAM_TABLES.items()},
    "capture": _CAPTURE_PARAMS + POSE,
}


def _check_keys(data: Mapping, where: str, required: dict[str, list[str]]) -> None:
    """Unknown tables/keys anywhere are errors; missing keys of ``required`` tables too."""
    known = schema()
    for table, body in data.items():
        if table not in known:
            raise ConfigError(f"{where}: unknown table [{table}]{suggest(table, known)}")
        if not isinstance(body, Mapping):
            raise ConfigError(f"{where}: [{table}] must be a table, got {type(body).__name__}")
        for key in body:
            if key not in known[table] and (table, key) not in ALIASES:
                raise ConfigError(f"{where}: unknown key {table}.{key}{suggest(key, known[table])}")
    for table, keys in required.items():
        if table not in data:
            raise ConfigError(f"{where}: missing table [{table}]")
        for key in keys:
            if key not in data[table]:
                raise ConfigError(f"{where}: missing key {table}.{key}")


@dataclass(frozen=True)
class Config:
    """A whole scenario: the robot, capture, controller, simulation and scenario settings.

    ``robot`` is the one physical description; ``flat_keys`` says whether the config was
    written in the paper's flat keys (``[robot]`` m0 ..., ``[load]``), the form
    :meth:`to_toml` writes back for a robot of the paper's kind.

    Examples
    --------
    >>> import capture_ctrl as cc
    >>> c = cc.Config.preset("corrected").with_changes({"controller": {"name": "pd"}})
    >>> c.controller.name, c.controller.t_on, c.simulation.t_end
    ('pd', 2.0, 20.0)
    """

    robot: PlanarRobot = field(default_factory=Robot.paper)
    capture: CaptureSpec = field(default_factory=CaptureSpec)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    simulation: SimSettings = field(default_factory=SimSettings)
    scenario: ScenarioSettings = field(default_factory=ScenarioSettings)
    plan: PlanSettings = field(default_factory=PlanSettings)
    name: str = "custom"
    flat_keys: bool = True

    def __post_init__(self) -> None:
        nj = self.robot.n - 3
        for table, key, n in (
            ("controller", "K_p", 6),
            ("controller", "K_v", 6),
            ("controller", "Gamma", 6),
            ("controller", "Q", 12),
            ("scenario", "noise_X", 6),
            ("scenario", "noise_X_dot", 6),
            ("scenario", "bias", 3),
            ("scenario", "move", 6),
        ):
            if len(getattr(getattr(self, table), key)) != n:
                raise ConfigError(f"{table}.{key} must be a list of {n} numbers for a planar robot, got "
                                  f"{len(getattr(getattr(self, table), key))}")  # fmt: skip
        fit("capture.q_dot", self.capture.q_dot, self.robot.n)
        fit("controller.E", self.controller.E, nj)
        self.scenario.disturbance(nj)
        self._check_per_arm_settings()

    def _check_per_arm_settings(self) -> None:
        """Every per-arm setting names an arm of this robot (never ignored)."""
        arms = [a.name for a in self.robot.arms]
        grips = [a.name for a in self.robot.arms if a.grip]
        per_arm = (("capture.elbow", self.capture.elbow, arms),
                   ("scenario.model_grip_factor", self.scenario.model_grip_factor, grips))  # fmt: skip
        for label, table, needs in per_arm:
            for arm in table:
                if arm not in needs:
                    what = "gripping arms" if needs is grips and arm in arms else "arms"
                    raise ConfigError(f"{label}.{arm} names no {what[:-1]} of this robot ({what}: "
                                      f"{', '.join(needs) or 'none'}){suggest(arm, needs)}")  # fmt: skip

    @property
    def params(self) -> Params | None:
        """The robot in the paper's flat parameters if it is of the paper's kind, else None
        (a view: the robot is :attr:`robot`)."""
        return self.robot.to_params()

    @property
    def q_dot(self) -> np.ndarray:
        """The pre-impact robot rates fitted to the robot (n,)."""
        return fit("capture.q_dot", self.capture.q_dot, self.robot.n)

    @classmethod
    def from_mapping(cls, data: Mapping, where: str = "config", name: str = "custom") -> Config:
        """A config from parsed TOML tables.

        The physical parameters and the capture pose (:data:`REQUIRED`) must be given;
        every other key takes the value of the default preset (``corrected``).

        Parameters
        ----------
        data : mapping
            Parsed TOML.
        where : str
            The source, for messages.
        name : str
            The config's name.

        Raises
        ------
        ConfigError
            An unknown table or key (the closest known one suggested), a missing
            required key, or a value of the wrong type or out of range.
        """
        robot: PlanarRobot
        if isinstance(data.get("robot"), Mapping) and data["robot"].get("dimension") == 3:
            return SpatialConfig.from_mapping(data, where, name)  # type: ignore[return-value]
        if isinstance(data.get("robot"), Mapping) and {"arms", "base", "target"} & set(data["robot"]):  # a description
            if "load" in data:
                raise ConfigError(f"{where}: with a [robot] description the target is robot.target; remove [load]")
            for k in _CAPTURE_PARAMS:
                if k in data.get("capture", {}):
                    raise ConfigError(f"{where}: capture.{k} belongs to the arm's grip (grip = {{x, y, alpha}}) in "
                                      "a [robot] description")  # fmt: skip
            described = Robot.from_mapping(data["robot"], f"{where}: robot")
            assert isinstance(described, PlanarRobot)  # dimension 3 is read above
            robot = described
            data = {k: v for k, v in data.items() if k != "robot"}
            _check_keys(data, where, {"capture": POSE})
            flat = False
        else:
            _check_keys(data, where, REQUIRED)
            robot = Robot.from_params(Params(**{n: data[t][n] for t, names in REQUIRED.items() for n in names
                                                if t != "capture" or n in _CAPTURE_PARAMS}))  # fmt: skip
            flat = True
        defaults = cls.preset(DEFAULT_PRESET)
        parts = {}
        for table in _TABLES:
            body = {k: v for k, v in data.get(table, {}).items() if not (table == "capture" and k in _CAPTURE_PARAMS)}
            try:
                parts[table] = dataclasses.replace(getattr(defaults, table), **_resolve_aliases(table, body))
            except TypeError as exc:  # pragma: no cover - keys are checked above
                raise ConfigError(f"{where}: [{table}] {exc}") from None
            except ConfigError as exc:
                raise ConfigError(f"{where}: {exc}") from None
        try:
            return cls(robot=robot, name=name, flat_keys=flat, **parts)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    @classmethod
    def from_toml(cls, path: str | Path) -> Config:
        """A config from a TOML file; its name is the file's stem. A file may hold only what
        it changes on top of its ``extends`` base (:func:`load_config`).

        Parameters
        ----------
        path : path
            A TOML file (see :meth:`from_mapping`).
        """
        return load_config(Path(path))

    @classmethod
    def from_toml_data(cls, data: Mapping, path: str | Path) -> Config:
        """The config of parsed TOML ``data`` read from ``path`` (its name, the file's stem).

        Parameters
        ----------
        data : mapping
        path : path
        """
        return cls.from_mapping(data, str(path), name=Path(path).stem)

    @classmethod
    def preset(cls, name: str) -> Config:
        """A named configuration: a key of :data:`PRESETS`, or any other name that
        ``--config`` and :func:`load_config` take (scenarios, examples such as
        ``"spatial-dual"``).

        Parameters
        ----------
        name : str
        """
        if name not in PRESETS:  # the names --config takes: scenarios, examples (load_config)
            return load_config(name)
        base = cls(name=name)
        return base.with_changes(PRESETS[name]["changes"], name=name)

    @property
    def network_form(self) -> str:
        """The network form a run uses: ``controller.rfnn_algorithm``, with ``"auto"``
        resolved. Measurement noise makes the low-rank form keep many directions (the ranks
        grow with each decade of noise: docs/rfnn.md), so under noise the exact dual form is
        faster up to about 40 s of control (:data:`AUTO_DUAL_SECONDS`); without noise, or
        for longer runs, the low-rank one is."""
        c, sc = self.controller, self.scenario
        if c.rfnn_algorithm != "auto":
            return c.rfnn_algorithm
        noisy = any(x > 0 for x in (*sc.noise_X, *sc.noise_X_dot))
        return "dual" if noisy and self.simulation.t_end - c.t_on <= AUTO_DUAL_SECONDS else "low-rank"

    def with_scenario(self, spec: str) -> Config:
        """This config with the scenarios of ``spec`` applied ("a+b": both, in order).

        Parameters
        ----------
        spec : str
            Scenario names of :data:`SCENARIOS`, joined by ``+``.
        """
        out = self
        for name in spec.split("+"):
            if name not in SCENARIOS:
                raise ConfigError(f"unknown scenario {name!r}, known: {', '.join(SCENARIOS)}{suggest(name, SCENARIOS)}")
            out = out.with_changes(SCENARIOS[name]["changes"])
        return dataclasses.replace(out, name=f"{self.name}+{spec}" if spec != "paper" else self.name)

    @property
    def controller_robot(self) -> PlanarRobot:
        """The robot of the controller's model: the scenario's target errors (mass,
        inertia, the grip point of each arm of ``model_grip_factor``) applied to the true one."""
        sc, r = self.scenario, self.robot
        if sc.model_m_l_factor == sc.model_I_l_factor == 1.0 and all(v == 1.0 for v in sc.model_grip_factor.values()):
            return r
        return r.with_target(r.target_mass * sc.model_m_l_factor, r.target_inertia * sc.model_I_l_factor,
                             sc.model_grip_factor)  # fmt: skip

    def with_changes(self, changes: Mapping[str, Mapping[str, Any]], name: str | None = None) -> Config:
        """A copy with ``{table: {key: value}}`` changed (validated).

        Parameters
        ----------
        changes : mapping
            ``{table: {key: value}}``.
        name : str, optional
            The new config's name (default: unchanged).
        """
        known = schema()
        out = self
        for table, body in changes.items():
            for key in body:
                if table not in known or (key not in known[table] and (table, key) not in ALIASES):
                    raise ConfigError(f"unknown key {table}.{key}{suggest(key, known.get(table, known))}")
            if table in _PARAM_TABLES or (table == "capture" and set(body) & set(_CAPTURE_PARAMS)):
                flat = out.params if out.flat_keys else None
                if flat is None:
                    raise ConfigError(f"{table}.{', '.join(body)}: this config describes its robot in [robot]; "
                                      "change the description instead")  # fmt: skip
                pk = {k: v for k, v in body.items() if table != "capture" or k in _CAPTURE_PARAMS}
                out = dataclasses.replace(out, robot=Robot.from_params(flat.replace(**pk)))
            if table in _TABLES:
                sub = {k: v for k, v in body.items() if not (table == "capture" and k in _CAPTURE_PARAMS)}
                if sub:
                    current = getattr(out, table)
                    sub = _resolve_aliases(table, sub, current)
                    out = dataclasses.replace(out, **{table: dataclasses.replace(current, **sub)})
        return dataclasses.replace(out, name=name or out.name)

    def as_tables(self) -> dict[str, dict[str, Any]]:
        """``{table: {key: value}}`` of every setting, in file order (tuples as lists)."""
        tables: dict[str, dict[str, Any]] = {}
        flat = self.params if self.flat_keys else None
        if flat is None:
            tables["robot"] = self.robot.as_dict()
        else:
            for f in PARAM_FIELDS:
                tables.setdefault(f.table, {})[f.name] = getattr(flat, f.name)
        for table in _TABLES:
            obj = getattr(self, table)
            for fd in dataclasses.fields(obj):
                v = getattr(obj, fd.name)
                tables.setdefault(table, {})[fd.name] = list(v) if isinstance(v, tuple) else v
        n = self.robot.n  # lists with one entry per coordinate or joint, fitted to this robot
        for table, key, size in (("capture", "q_dot", n), ("controller", "E", n - 3), ("scenario", "viscous", n - 3),
                                 ("scenario", "coulomb", n - 3)):  # fmt: skip
            tables[table][key] = fit(f"{table}.{key}", tables[table][key], size).tolist()
        return tables

    def to_toml(self, path: str | Path, annotate: bool = True) -> None:
        """Write the whole config as TOML (atomically), each key annotated with unit and
        source; a value that is not the source's says so and names this config.

        Parameters
        ----------
        path : path
            The file; its folder must exist.
        annotate : bool
            Add the unit, meaning and source of each key as a comment.
        """
        printed = Config().as_tables()  # the dataclass defaults: the paper's values as printed
        tables = self.as_tables()

        def comment(table: str, key: str) -> str:
            note = annotation(table, key)
            default = printed.get(table, {}).get(key)
            if note and default is not None and tables[table][key] != default:
                from_paper = (field_info(table, key) or {}).get("source", "").startswith("section")
                was = f"the paper prints {default!r}" if from_paper else f"the default is {default!r}"
                note += f"; {was}, this config ({self.name}) changes it"
            return note

        if "load" not in tables:  # the robot description first, then the other tables
            head = self.robot.toml()
            tables = {k: v for k, v in tables.items() if k != "robot"}
        else:
            head = ""
        write_toml_tables(path, tables, comment=comment if annotate else None,
                          title=f"capture_ctrl configuration: {self.name}", head=head)  # fmt: skip


# --- spatial robots (issues 24, 27): the capture, the free motion and the controller in 3D ---
#: The scenarios of a spatial robot: those of :data:`SCENARIOS`, with these changes where the
#: planar ones have planar sizes (a base wrench of 6; a move of the 12 task outputs).
SPATIAL_SCENARIO_CHANGES: dict[str, dict] = {
    "disturbed": {"scenario": {"bias": [2.0, -1.0, 0.5, 0.3, -0.2, 1.5], "viscous": [2.0], "coulomb": [1.0]}},
    "tracking": {"scenario": {"reference": "quintic", "move": [0.0] * 6 + [0.2, -0.2, 0.1, 0.0, 0.0, 0.15]}},
}


@dataclass(frozen=True)
class SpatialConfig:
    """A spatial scenario: the robot, the capture, the controller (section III in 3D:
    capture_ctrl.controller3d; the planar table, with gains of 6 equal entries spread to the
    12 outputs), the simulation and the scenario settings."""

    robot: SpatialRobot
    capture: Any  # capture_ctrl.spatial.SpatialCapture
    simulation: SimSettings
    name: str = "spatial"
    controller: ControllerSettings = field(default_factory=lambda: Config.preset(DEFAULT_PRESET).controller)
    scenario: ScenarioSettings = field(default_factory=ScenarioSettings)
    plan: PlanSettings = field(default_factory=PlanSettings)

    def __post_init__(self) -> None:
        c, nj = self.controller, self.robot.structure.nv - 6
        for key, n in (("K_p", 12), ("K_v", 12), ("Gamma", 12), ("Q", 24), ("E", nj)):
            fit(f"controller.{key}", getattr(c, key), n)
        for key, n in (("noise_X", 12), ("noise_X_dot", 12), ("move", 12), ("bias", 6)):
            fit(f"scenario.{key}", getattr(self.scenario, key), n)
        self.disturbance()
        grips = [a.name for a in self.robot.arms if a.grip]
        for arm in self.scenario.model_grip_factor:
            if arm not in grips:
                raise ConfigError(f"scenario.model_grip_factor.{arm} names no gripping arm of this robot (gripping "
                                  f"arms: {', '.join(grips)}){suggest(arm, grips)}")  # fmt: skip

    @property
    def network_form(self) -> str:
        """As :attr:`Config.network_form`."""
        return Config.network_form.fget(self)  # type: ignore[attr-defined]

    def disturbance(self) -> np.ndarray:
        """The plant's disturbance ``d`` (``capture_ctrl_codegen.spatial.disturbance``): the
        base wrench (6), the joints' viscous and Coulomb friction, the Coulomb speed."""
        sc, nj = self.scenario, self.robot.structure.nv - 6
        return np.concatenate([fit("scenario.bias", sc.bias, 6), fit("scenario.viscous", sc.viscous, nj),
                               fit("scenario.coulomb", sc.coulomb, nj), [sc.coulomb_speed]])  # fmt: skip

    @property
    def controller_robot(self) -> SpatialRobot:
        """The robot of the controller's model: the target's mass and inertia, and each
        grip's position on the target, scaled by the ``unknown-target`` factors."""
        sc = self.scenario
        robot = self.robot
        if sc.model_m_l_factor != 1.0 or sc.model_I_l_factor != 1.0:
            robot = dataclasses.replace(
                robot,
                target_mass=robot.target_mass * sc.model_m_l_factor,
                target_inertia=tuple(sc.model_I_l_factor * x for x in robot.target_inertia),
            )
        if any(f != 1.0 for f in sc.model_grip_factor.values()):
            arms = tuple(dataclasses.replace(a, grip=dataclasses.replace(
                a.grip, xyz=tuple(sc.model_grip_factor.get(a.name, 1.0) * x for x in a.grip.xyz)))
                if a.grip else a for a in robot.arms)  # fmt: skip
            robot = dataclasses.replace(robot, arms=arms)
        return robot

    @classmethod
    def from_mapping(cls, data: Any, where: str = "config", name: str = "spatial") -> SpatialConfig:
        """A spatial config from parsed TOML: ``[robot]`` (``dimension = 3``), ``[capture]``,
        optional ``[controller]``, ``[simulation]`` and ``[scenario]`` (defaults: the
        ``corrected`` preset's).

        Parameters
        ----------
        data : mapping
        where : str
        name : str
        """
        tables = ("robot", "capture", "controller", "simulation", "scenario", "plan")
        for table in data:
            if table not in tables:
                raise ConfigError(f"{where}: unknown table [{table}] for a spatial robot ({', '.join(tables)})"
                                  f"{suggest(table, tables)}")  # fmt: skip
        robot = SpatialRobot.from_mapping(data["robot"], f"{where}: robot")
        if "capture" not in data:
            raise ConfigError(f"{where}: missing table [capture] (base and target poses at contact)")
        from .spatial import SpatialCapture

        capture = SpatialCapture.from_mapping(data["capture"], robot, f"{where}: capture")
        defaults = Config.preset(DEFAULT_PRESET)
        parts = {}
        for table in ("controller", "simulation", "scenario", "plan"):
            body = data.get(table, {})
            known = {f.name for f in dataclasses.fields(getattr(defaults, table))}
            for key in body:
                if key not in known:
                    raise ConfigError(f"{where}: unknown key {table}.{key}{suggest(key, known)}")
            try:
                parts[table] = dataclasses.replace(getattr(defaults, table), **body)
            except ConfigError as exc:
                raise ConfigError(f"{where}: {exc}") from None
        try:
            return cls(robot, capture, name=name, **parts)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    def with_changes(self, changes: dict, name: str | None = None) -> SpatialConfig:
        """A copy with ``{table: {key: value}}`` changed (``controller``, ``simulation``, ``scenario``).

        Parameters
        ----------
        changes : dict
        name : str, optional
        """
        out = self
        for table, body in changes.items():
            if table not in ("controller", "simulation", "scenario", "plan"):
                raise ConfigError(f"{table}.{', '.join(body)}: not a setting of a spatial scenario")
            out = dataclasses.replace(out, **{table: dataclasses.replace(getattr(out, table), **body)})
        return dataclasses.replace(out, name=name or out.name)

    def with_scenario(self, spec: str) -> SpatialConfig:
        """This config with the scenarios of ``spec`` applied (:data:`SCENARIOS`, in 3D with
        :data:`SPATIAL_SCENARIO_CHANGES`).

        Parameters
        ----------
        spec : str
        """
        out = self
        for name in spec.split("+"):
            if name not in SCENARIOS:
                raise ConfigError(f"unknown scenario {name!r}, known: {', '.join(SCENARIOS)}{suggest(name, SCENARIOS)}")
            out = out.with_changes(SPATIAL_SCENARIO_CHANGES.get(name, SCENARIOS[name]["changes"]))
        return dataclasses.replace(out, name=f"{self.name}+{spec}")

    def to_toml(self, path: str | Path, annotate: bool = True) -> None:
        """Write the scenario as TOML: the description, ``[capture]``, ``[controller]``,
        ``[simulation]``, ``[scenario]``.

        Parameters
        ----------
        path : path
        annotate : bool
            Unused (the description carries its own comments).
        """
        from capture_ctrl_core.fsutil import atomic_write

        from .io import toml_value

        tables = self.as_tables()
        text = f"# capture_ctrl configuration: {self.name} (spatial)\n" + self.robot.toml()
        for table in ("capture", "controller", "simulation", "scenario", "plan"):
            text += f"\n[{table}]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in tables[table].items())
        atomic_write(path, text)

    def as_tables(self) -> dict:
        """``{table: {key: value}}``."""

        def table(obj) -> dict:
            return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}

        return {"robot": self.robot.as_dict(), "capture": self.capture.as_dict(), "controller": table(self.controller),
                "simulation": table(self.simulation), "scenario": table(self.scenario),
                "plan": table(self.plan)}  # fmt: skip


def load_config(spec: str | Path | None = None, sets: Sequence[str] = ()) -> Config:
    """A config from what ``--config`` accepts: a TOML path, a preset, scenarios on the
    default preset (``"noisy+disturbed"``) or an example's name (:mod:`capture_ctrl.examples`);
    the default scenario (preset ``corrected``) when None. Then ``sets`` on top.

    A TOML file holds only what it changes, on top of a base named by its top-level key
    ``extends`` (anything this function accepts; a relative path is read from the file's
    folder; default: the default scenario): tables are merged key by key, chains of
    ``extends`` resolved, cycles refused. A ``[robot]`` description replaces the base's robot
    whole (and a base's flat ``[load]`` and grip keys with it).

    Parameters
    ----------
    spec : str, path or None
    sets : sequence of str
        ``"table.key=value"`` (``--set``), applied in order and validated like the file; the
        value is read as a TOML value (``80``, ``[1.0, 2.0]``, ``true``), else as a string.

    Returns
    -------
    Config or SpatialConfig

    Raises
    ------
    ConfigError
        An unknown name, a bad file or value, a cycle of ``extends``, or a bad ``--set``.

    Examples
    --------
    >>> import capture_ctrl as cc
    >>> cc.load_config("noisy", sets=["load.m_l=80"]).robot.target_mass
    80.0
    """
    return config_layers(spec, sets)[0]


def config_layers(spec: str | Path | None = None, sets: Sequence[str] = ()) -> tuple[Config, dict[str, str]]:
    """:func:`load_config`, and where each resolved value comes from: ``{"table.key": source}``
    (a preset or scenario, a file, ``--set``), as ``config show`` prints it.

    Parameters
    ----------
    spec : str, path or None
    sets : sequence of str
    """
    sources: dict[str, str] = {}
    cfg = _load_layer(spec, (), sources)
    for item in sets:
        table, key, value = _parse_set(item)
        try:
            cfg = cfg.with_changes({table: {key: value}})
        except ConfigError as exc:
            raise ConfigError(f"--set {item}: {exc}") from None
        sources[f"{table}.{key}"] = "--set"
    return cfg, sources


def _parse_set(item: str) -> tuple[str, str, Any]:
    """``"table.key=value"`` -> ``(table, key, value)``, the value read as TOML when it is one."""
    import tomli

    name, sep, text = item.partition("=")
    table, dot, key = name.strip().partition(".")
    if not sep or not dot or not table or not key or "." in key:
        raise ConfigError(f"--set {item!r} must be TABLE.KEY=VALUE, such as load.m_l=80 or controller.name=pd")
    try:
        value = tomli.loads(f"v = {text.strip()}")["v"]
    except tomli.TOMLDecodeError:
        value = text.strip()  # a bare word: a string (controller.name=pd)
    return table, key.strip(), value


def _mark(sources: dict[str, str], tables: Mapping, label: str) -> None:
    for table, body in tables.items():
        if isinstance(body, Mapping):
            sources.update({f"{table}.{k}": label for k in body})


def _load_layer(spec: str | Path | None, stack: tuple[Path, ...], sources: dict[str, str]) -> Config:
    """One layer of :func:`load_config`: a name, or a file on top of its base."""
    if spec is None:
        cfg = Config.preset(DEFAULT_PRESET)
        _mark(sources, cfg.as_tables(), f"preset {DEFAULT_PRESET} (the default)")
        return cfg
    if str(spec) not in PRESETS and not all(part in SCENARIOS for part in str(spec).split("+")):
        spec = resolve(spec, ("robot", "config"))  # an example's name stands for its file
    path = Path(spec)
    if not (path.suffix == ".toml" or path.exists()):
        if str(spec) in PRESETS:
            cfg = Config.preset(str(spec))
            _mark(sources, cfg.as_tables(), f"preset {spec}")
            return cfg
        if all(part in SCENARIOS for part in str(spec).split("+")):
            cfg = Config.preset(DEFAULT_PRESET).with_scenario(str(spec))
            _mark(sources, cfg.as_tables(), f"scenario {spec} on preset {DEFAULT_PRESET}")
            return cfg
        known = [*PRESETS, *SCENARIOS, *catalogue()]
        raise ConfigError(
            f"config {spec!r} is neither a TOML file, a preset ({', '.join(PRESETS)}), a scenario "
            f"({', '.join(SCENARIOS)}) nor an example (capture-ctrl examples){suggest(str(spec), known)}"
        )
    data = read_toml(path)
    own = {t: b for t, b in data.items() if isinstance(b, Mapping)}  # what this file sets
    here = path.resolve()
    if here in stack:
        chain = " -> ".join(str(p) for p in (*stack[stack.index(here) :], here))
        raise ConfigError(f"{path}: extends makes a cycle ({chain})")
    base_spec = data.pop("extends", None)
    if base_spec is not None and not isinstance(base_spec, str):
        raise ConfigError(f"{path}: extends must be a string (an example's name, a preset or a path), got "
                          f"{type(base_spec).__name__}")  # fmt: skip
    if base_spec is not None and (Path(base_spec).suffix == ".toml" or len(Path(base_spec).parts) > 1):
        base_spec = str(path.parent / base_spec)  # relative to the file that extends it
    if base_spec is None and _complete(data):
        cfg = Config.from_toml_data(data, path)  # a whole config: its own defaults, as before layering
        _mark(sources, cfg.as_tables(), f"preset {DEFAULT_PRESET} (the default)")
    else:
        if base_spec is None:  # no physical value is taken without a word
            missing = [f"{t}.{k}" for t, names in REQUIRED.items() for k in names
                       if not (isinstance(data.get(t), Mapping) and k in data[t])]  # fmt: skip
            log.warning("%s names no base (extends): the values it does not give, physical ones too (%s%s), are the "
                        "default scenario's, preset %s; write extends = \"%s\" to say so", path,
                        ", ".join(missing[:3]), ", ..." if len(missing) > 3 else "", DEFAULT_PRESET,
                        DEFAULT_PRESET)  # fmt: skip
        base = _load_layer(base_spec, (*stack, here), sources)
        data = _merge(base.as_tables(), data)
        cfg = Config.from_toml_data(data, path)
    _mark(sources, own, str(path))
    return cfg


def _complete(data: Mapping) -> bool:
    """Whether parsed TOML describes a whole robot and capture (no base needed)."""
    robot = data.get("robot")
    if isinstance(robot, Mapping) and ({"arms", "base", "target"} & set(robot) or robot.get("dimension") == 3):
        return True
    return all(isinstance(data.get(t), Mapping) and set(names) <= set(data[t]) for t, names in REQUIRED.items())


def _merge(base: Mapping, top: Mapping) -> dict:
    """``top``'s tables over ``base``'s, key by key; a ``[robot]`` description replaces the
    base's robot whole, with the base's flat ``[load]`` and grip keys."""
    out = {t: dict(b) if isinstance(b, Mapping) else b for t, b in base.items()}
    robot = top.get("robot")
    if isinstance(robot, Mapping) and ({"arms", "base", "target"} & set(robot) or robot.get("dimension") == 3):
        out.pop("robot", None)
        out.pop("load", None)
        out["capture"] = {k: v for k, v in out.get("capture", {}).items() if k not in _CAPTURE_PARAMS}
        if robot.get("dimension") != (base.get("robot") or {}).get("dimension"):
            out.pop("capture", None)  # the other dimension's capture pose means nothing here
    for table, body in top.items():
        if isinstance(body, Mapping) and isinstance(out.get(table), Mapping) and table != "robot":
            out[table] = {**out[table], **body}
        else:
            out[table] = body
    return out


def field_info(table: str, key: str) -> dict | None:
    """Unit, meaning and source of ``table.key`` (None if unknown)."""
    for f in PARAM_FIELDS:
        if f.name == key and f.table == table:
            return {"unit": f.unit, "doc": f.doc, "source": f.source}
    klass = _TABLES.get(table)
    if klass:
        for fd in dataclasses.fields(klass):
            if fd.name == key:
                return dict(fd.metadata)
    return None


def annotation(table: str, key: str) -> str:
    """The TOML comment of ``table.key``: ``[unit] meaning; source``."""
    m = field_info(table, key)
    return f"[{m['unit']}] {m['doc']}; {m['source']}" if m else ""
