"""Names and layouts shared by the generated code and the runtime (no heavy imports).

The runtime builds its parameter vector in the order :data:`PARAM_NAMES` given here; the
generated library reports the order it was built with (``cc_describe()``), and the
loader requires both to agree.
"""

#: Order of the physical parameter vector ``p`` of every generated function.
PARAM_NAMES: tuple[str, ...] = (
    "m0", "m1", "m2", "m3", "m4", "m5", "m6", "m_l",
    "I0", "I1", "I2", "I3", "I4", "I5", "I6", "I_l",
    "l1", "l2", "l3", "l4", "l5", "l6",
    "d0", "psi1", "psi2", "d_L", "d_R", "alpha_L", "alpha_R",
)  # fmt: skip

#: Robot coordinates q, in order (model.md).
Q_NAMES: tuple[str, ...] = ("x0", "y0", "th0", "th1", "th2", "th3", "th4", "th5", "th6")

#: Plant disturbance d = [base bias (F_x, F_y, T) (3); viscous (6); Coulomb (6); Coulomb speed (1)].
N_DIST = 16

#: ``settings`` vector of the generated ``control_law``: name -> (offset, size); matrices
#: column-major.
LAW_SETTINGS = {"K_p": (0, 6), "K_v": (6, 6), "scale": (12, 1), "use_mu": (13, 1), "mu_gain": (14, 72),
                "BtP": (86, 72), "E": (158, 6)}  # fmt: skip
N_LAW_SETTINGS = 164
