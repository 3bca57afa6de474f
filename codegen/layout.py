"""Layouts of packed vectors shared by the generated code and the runtime (no heavy imports)."""

#: Plant disturbance d = [base bias (F_x, F_y, T) (3); viscous (6); Coulomb (6); Coulomb speed (1)].
N_DIST = 16

#: ``settings`` vector of the generated ``control_law``: name -> (offset, size); matrices
#: column-major.
LAW_SETTINGS = {"K_p": (0, 6), "K_v": (6, 6), "scale": (12, 1), "use_mu": (13, 1), "mu_gain": (14, 72),
                "BtP": (86, 72), "E": (158, 6)}  # fmt: skip
N_LAW_SETTINGS = 164
