"""Names used across the package, each defined once here."""

from __future__ import annotations

from .kinds import BUILTIN

__all__ = [
    "BUILD_LOG",
    "RESULT_FORMATS",
    "COMPARED",
    "CONTROLLERS",
    "PAPER_X_2S",
    "ELBOWS",
    "INV_LABELS",
    "LOOPS",
    "Q_LABELS",
    "REFERENCES",
    "TAU_LABELS",
    "X_LABELS",
]

#: The built-in controllers (``controller.name``), in the order of tables and figures
#: (:mod:`capture_ctrl.kinds`; registered user controllers come after them).
CONTROLLERS: tuple[str, ...] = tuple(k.name for k in BUILTIN)

#: The controllers that ``compare`` runs by default (all but free motion).
COMPARED: tuple[str, ...] = ("rfnn-hinf", "no-compensation", "mu-only", "rfnn-only", "pd", "computed-torque-exact")

#: The logger of a build started by :func:`capture_ctrl.load_model` (its stages and
#: times, at WARNING: shown by default).
BUILD_LOG = "capture_ctrl.build"

#: The suffixes of result files, one per entry of :data:`capture_ctrl.results.FORMATS`
#: (its writer and reader), in its order: what the command line names.
RESULT_FORMATS: tuple[str, ...] = (".npz", ".csv", ".nc")

#: Elbow branches of the capture inverse kinematics.
ELBOWS: tuple[str, ...] = ("outward", "inward")

#: The sample-and-hold loops of ``simulate(loop=...)``: compiled code where it applies
#: (:mod:`capture_ctrl.compiled_loop`), or Python throughout (the reference).
LOOPS: tuple[str, ...] = ("compiled", "python")

#: Desired-trajectory kinds (``scenario.reference``).
REFERENCES: tuple[str, ...] = ("regulation", "quintic")

#: Robot coordinates q (model.md) with units.
Q_LABELS: list[tuple[str, str]] = [("x0", "m"), ("y0", "m"), ("th0", "rad")] + [(f"th{i}", "rad") for i in range(1, 7)]

#: Output X of eq. 28 with units.
X_LABELS: list[tuple[str, str]] = [("x0", "m"), ("y0", "m"), ("th0", "rad"), ("x_l", "m"), ("y_l", "m"),
                                   ("th_l", "rad")]  # fmt: skip

#: Actuator inputs tau (base force and torque, joint torques) with units.
TAU_LABELS: list[tuple[str, str]] = [("F_Bx", "N"), ("F_By", "N"), ("T_B", "N m")] + [
    (f"tau{i}", "N m") for i in range(1, 7)
]

#: Invariants of robot + load with units.
INV_LABELS: list[tuple[str, str]] = [("T", "J"), ("P_x", "kg m/s"), ("P_y", "kg m/s"), ("L_z", "kg m^2/s")]

#: The paper's reported state at t = 2 s of free motion (section IV), [m, m, deg, m, m, deg].
PAPER_X_2S: tuple[float, ...] = (0.3057, 0.2942, 1.28, -0.0779, 3.8946, -12.84)
