"""The named configurations (``--config corrected``) and uncertainty scenarios (``--scenario
noisy``): data only, so that the command line names them without importing the config."""

from __future__ import annotations

from typing import Any

__all__ = ["DEFAULT_PRESET", "PRESETS", "SCENARIOS"]

#: Named configurations. ``changes`` are applied to the defaults, which are the paper's
#: printed values; ``doc`` says what the preset is for.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {
        "doc": "The values as printed in section IV. With its H-infinity settings (omega = 0.05, "
        "Gamma = 0.2 I) the Hamiltonian of eq. 39 has 12 eigenvalues on the imaginary axis, so eq. 39 has "
        "no solution and rfnn-hinf stops with a RiccatiError.",
        "changes": {},
    },
    "corrected": {
        "doc": "The paper's scenario with the H-infinity attenuation index relaxed to "
        "omega = 0.5 (Gamma = 0.2 I kept), a round value that satisfies the sufficient condition "
        "2/0.2 - 1/omega^2 = 6 > 0. "
        "The guaranteed L2 gain from disturbance to error is omega: 0.5 instead of the printed "
        "(unattainable) 0.05. This is the default scenario.",
        "changes": {"controller": {"omega": 0.5}},
    },
    "gamma-reduced": {
        "doc": "Alternative correction: omega = 0.05 kept, Gamma = 0.004 I (< 2 omega^2 = 0.005). "
        "Keeps the printed attenuation level at the price of a 50x larger robust gain Gamma^-1.",
        "changes": {"controller": {"Gamma": [0.004] * 6}},
    },
}

DEFAULT_PRESET = "corrected"

#: Uncertainty scenarios, applied on top of a configuration (``Config.with_scenario``,
#: ``--scenario a+b``). ``paper`` changes nothing: nominal model 0.8 x true.
SCENARIOS: dict[str, dict[str, Any]] = {
    "paper": {"doc": "section IV: nominal model = 0.8 x the true one", "changes": {}},
    "unknown-target": {
        "doc": "the controller's model is the compiled model at wrong load parameters (m_l and I_l halved), "
        "with no other scaling",
        "changes": {"scenario": {"model_m_l_factor": 0.5, "model_I_l_factor": 0.5}, "controller": {"model_scale": 1.0}},
    },
    "disturbed": {
        "doc": "constant base thruster bias (2 N, -1 N, 1.5 N m) and joint friction (viscous 2 N m s/rad, "
        "Coulomb 1 N m smoothed over 0.01 rad/s), none of it in the controller's model",
        "changes": {"scenario": {"bias": [2.0, -1.0, 1.5], "viscous": [2.0] * 6, "coulomb": [1.0] * 6}},
    },
    "tracking": {
        "doc": "X_d moves the captured target by (0.2 m, -0.2 m, 0.15 rad) from the capture pose, quintic "
        "rest-to-rest over 6 s starting at t_on; the base is held at its capture pose",
        "changes": {"scenario": {"reference": "quintic", "move": [0.0, 0.0, 0.0, 0.2, -0.2, 0.15]}},
    },
    "noisy": {
        "doc": "seeded Gaussian measurement noise, 1 mm / 1 mrad on X and 1 mm/s / 1 mrad/s on X_dot; for the "
        "identification 1e-4 m/s, rad/s on the robot rates",
        "changes": {"scenario": {"noise_X": [1e-3] * 6, "noise_X_dot": [1e-3] * 6, "noise_qd": 1e-4}},
    },
}
