"""Names used across the package, each defined once here."""

from __future__ import annotations

__all__ = ["COMPARED", "CONTROLLERS", "ELBOWS", "REFERENCES"]

#: Every controller (``controller.name``), in the order of tables and figures.
CONTROLLERS: tuple[str, ...] = ("rfnn-hinf", "no-compensation", "pd", "computed-torque-exact", "mu-only",
                                "rfnn-only", "none")  # fmt: skip

#: The controllers that ``compare`` runs by default (all but free motion).
COMPARED: tuple[str, ...] = ("rfnn-hinf", "no-compensation", "mu-only", "rfnn-only", "pd", "computed-torque-exact")

#: Elbow branches of the capture inverse kinematics.
ELBOWS: tuple[str, ...] = ("outward", "inward")

#: Desired-trajectory kinds (``scenario.reference``).
REFERENCES: tuple[str, ...] = ("regulation", "quintic")
