"""The recurrent fuzzy neural network of eq. 18-22 with the adaptive law of eq. 40.

Layers: input ``x`` (m,), memberships ``mu`` (m, n) Gaussian (eq. 19, exponent
``-(x - a)^2 / b^2``), rules ``Phi`` (n^m,) the products of one membership per input
(eq. 20), outputs ``W^T Phi`` (s,) (eq. 21-22).

Reading of eq. 20's recurrence. The printed ``w_k Out_{k-1}`` has no defined index
(k - 1 is another rule, or the previous sample) and would zero every rule if read as a
factor. This project implements the usual recurrent fuzzy network (Lee & Teng 2000):
each membership node feeds back its own previous output,
``mu_ij(t) = exp(-(x_i(t) + r mu_ij(t - T) - a_ij)^2 / b_ij^2)``, with one gain ``r``
(``controller.recurrence``). ``r = 0`` is the static fuzzy network exactly. The memory
stays per input, so every rule vector remains a Kronecker product of m short vectors.

Three ways to keep W. The weights start at zero and eq. 40 adds one rank-one term per
sample, ``W += Phi_k c_k^T`` with ``c_k = T / Lambda * M_X_hat^-T B^T P y_k``:

- :class:`LowRankRFNN` (``controller.rfnn_algorithm = "low-rank"``, what ``"auto"`` takes
  without measurement noise): with
  ``Phi = P (x) Q`` split between the first and last m/2 inputs, each output's weights
  are a 729 x 729 matrix kept as ``U S_j V^T`` with orthonormal bases grown by
  Gram-Schmidt and truncated by column-pivoted QR. The cost and memory of a period are bounded (by
  the capacity, fixed at construction) and every output comes with a certified bound on
  its distance from the exact network fed the same samples (docs/rfnn.md).
- :class:`RFNN` (``"dual"``): ``W^T Phi = sum_k c_k prod_i <mu_k,i, mu_i>``; it keeps the
  ``mu_k`` and ``c_k`` (m n + s numbers a sample) and evaluates that sum in C. Exact, but a
  period costs in proportion to the samples so far, and a run in their square.
- :class:`DenseRFNN`: the 3^12 x 6 weights themselves, the reference of the tests.
"""

from __future__ import annotations

import ctypes

import numpy as np

from capture_ctrl_core.layout import N_TASK

__all__ = [
    "DenseRFNN",
    "LowRankRFNN",
    "N_INPUTS",
    "RFNN",
    "bind_kernel",
    "make_network",
    "memberships",
    "network_bytes",
]

#: Inputs of the paper's network, ``Y = [e; e_dot]`` of the 6 task outputs (eq. 36).
N_INPUTS = 2 * N_TASK

_dbl_p = ctypes.POINTER(ctypes.c_double)


def bind_kernel(library):
    """The C kernel ``cc_rfnn_eval`` of a loaded model library, typed for ctypes.

    Parameters
    ----------
    library : Library
        A loaded model library.
    """
    k = library.symbol("cc_rfnn_eval")
    L = ctypes.c_long
    k.argtypes = [_dbl_p, _dbl_p, L, L, L, L, L, _dbl_p, _dbl_p]
    k.restype = None
    return k


def memberships(x, centres, widths, recurrence: float = 0.0, previous=None) -> np.ndarray:
    """Membership layer (eq. 19 with the recurrence reading above): (m, n).

    Parameters
    ----------
    x : (m,) array
        Inputs.
    centres, widths : (n,) or (m, n) arrays
        Gaussian centres and widths.
    recurrence : float
        Self-feedback gain r.
    previous : (m, n) array, optional
        The previous sample's memberships.
    """
    x = np.asarray(x, dtype=float)[:, None]
    u = x if previous is None or recurrence == 0.0 else x + recurrence * previous
    return np.exp(-((u - centres) ** 2) / widths**2)


class _Base:
    def __init__(self, n_inputs: int, centres, widths, n_out: int, gain: float, recurrence=0.0, leakage=0.0):
        self.m, self.n, self.s = int(n_inputs), len(centres), int(n_out)
        self.centres = np.broadcast_to(np.asarray(centres, float), (self.m, self.n)).copy()
        self.widths = np.broadcast_to(np.asarray(widths, float), (self.m, self.n)).copy()
        self.gain, self.recurrence, self.leakage = float(gain), float(recurrence), float(leakage)
        self.n_rules = self.n**self.m
        self._prev: np.ndarray | None = None

    def memberships(self, x) -> np.ndarray:
        """Memberships at input x; advances the recurrent memory."""
        mu = memberships(x, self.centres, self.widths, self.recurrence, self._prev)
        self._prev = mu
        return mu

    def adapt_coefficient(self, g, dt: float) -> np.ndarray:
        """``c = dt / Lambda * g``, the explicit-Euler step of eq. 40 for ``g = M_X_hat^-T B^T P y``."""
        return (dt / self.gain) * np.asarray(g, dtype=float)


class RFNN(_Base):
    """The network in dual form: stored memberships and coefficients, C kernel.

    Parameters
    ----------
    n_inputs : int
        m (12 in the paper: ``Y = [e; e_dot]``).
    centres, widths : (n,) or (m, n)
        Gaussian centres ``a_ij`` and widths ``b_ij``.
    n_out : int
        s (6).
    gain : float
        Lambda of eq. 40.
    kernel : ctypes function
        ``cc_rfnn_eval`` of the model library (:func:`bind_kernel`).
    recurrence : float
        Membership self-feedback gain r (0: static network).
    leakage : float
        sigma >= 0 of ``W_dot = eq. 40 - sigma W`` (0: the paper's law). With leakage a
        stored term decays as ``exp(-sigma t)``; once its factor is below :data:`PRUNE`
        (after ``ln(1/PRUNE) / sigma`` seconds) it is dropped, so the cost per sample is
        bounded and the result unchanged to rounding.
    max_norm : float
        Projection: after each update, W is scaled back onto ``||W||_F <= max_norm``
        (0: off). The norm is tracked exactly in O(1) per sample.
    capacity : int
        Initial number of stored terms (grows when needed).
    """

    #: Relative weight below which a decayed term is dropped.
    PRUNE = 1e-16

    def __init__(self, n_inputs, centres, widths, n_out, gain, kernel, recurrence=0.0, leakage=0.0,
                 max_norm=0.0, capacity=4096):  # fmt: skip
        super().__init__(n_inputs, centres, widths, n_out, gain, recurrence, leakage)
        self._kernel = kernel
        self.max_norm = float(max_norm)
        # Structure of arrays: column k holds stored step k (the kernel loops over k).
        self._mu = np.zeros((self.m * self.n, capacity))
        self._c = np.zeros((self.s, capacity))
        self._log_born = np.zeros(capacity)  # log of the leakage factor when a term was stored
        self._start = self._len = 0  # live terms are [start, len)
        self._scale = 1.0  # W = scale * sum_k Phi_k c_k^T (leakage without touching old terms)
        self._log_decay = 0.0  # sum of log(1 - dt sigma) so far
        self._norm2 = 0.0  # ||W||_F^2
        self._out = np.zeros(self.s)

    @property
    def n_terms(self) -> int:
        """Stored (live) rank-one terms."""
        return self._len - self._start

    def output(self, mu: np.ndarray) -> np.ndarray:
        """``W^T Phi`` (s,) for the rule vector built from ``mu`` (m, n).

        Parameters
        ----------
        mu : (m, n) array
            Memberships.
        """
        mu = np.ascontiguousarray(mu, dtype=float)
        off = self._start * 8
        self._kernel(
            ctypes.cast(self._mu.ctypes.data + off, _dbl_p), ctypes.cast(self._c.ctypes.data + off, _dbl_p),
            self.n_terms, self._mu.shape[1], self.m, self.n, self.s,
            mu.ctypes.data_as(_dbl_p), self._out.ctypes.data_as(_dbl_p),
        )  # fmt: skip
        return self._scale * self._out

    def _make_room(self) -> None:
        cap = self._mu.shape[1]
        live = slice(self._start, self._len)
        if self._start >= cap // 2:  # compact: drop the pruned prefix
            n = self.n_terms
            self._mu[:, :n], self._c[:, :n], self._log_born[:n] = (
                self._mu[:, live],
                self._c[:, live],
                self._log_born[live],
            )
            self._start, self._len = 0, n
        else:  # grow
            self._mu = np.hstack([self._mu, np.zeros_like(self._mu)])
            self._c = np.hstack([self._c, np.zeros_like(self._c)])
            self._log_born = np.concatenate([self._log_born, np.zeros_like(self._log_born)])

    def update(self, mu: np.ndarray, g, dt: float, out: np.ndarray | None = None) -> None:
        """Eq. 40 over one sample: ``W <- (1 - dt sigma) W + dt / Lambda Phi g^T``.

        ``out`` is ``W^T Phi`` of the same sample (from :meth:`output`); it makes the
        norm update exact in O(1) and is computed here if omitted.

        Parameters
        ----------
        mu : (m, n) array
            Memberships of the sample.
        g : (s,) array
            ``M_X_hat^-T B^T P y`` (the factor of eq. 40).
        dt : float
            Sample period [s].
        out : (s,) array, optional
            ``W^T Phi`` of this sample.
        """
        mu = np.asarray(mu, dtype=float)
        c = self.adapt_coefficient(g, dt)
        w_phi = self.output(mu) if out is None else np.asarray(out)
        phi2 = float(np.prod(np.sum(mu * mu, axis=1)))  # ||Phi||^2 of a Kronecker product
        f = 1.0 - dt * self.leakage if self.leakage else 1.0
        # ||f W + Phi c^T||^2 = f^2 ||W||^2 + 2 f c^T W^T Phi + ||Phi||^2 ||c||^2
        self._norm2 = max(f * f * self._norm2 + 2 * f * float(c @ w_phi) + phi2 * float(c @ c), 0.0)
        if self._len == self._mu.shape[1]:
            self._make_room()
        if self.leakage:
            self._scale *= f
            self._log_decay += np.log(f)
            while self._start < self._len and self._log_decay - self._log_born[self._start] < np.log(self.PRUNE):
                self._start += 1
        self._renormalise()
        self._mu[:, self._len] = np.ravel(mu)
        self._c[:, self._len] = c / self._scale
        self._log_born[self._len] = self._log_decay
        self._len += 1
        if self.max_norm and self._norm2 > self.max_norm**2:
            shrink = self.max_norm / np.sqrt(self._norm2)
            self._scale *= shrink
            self._norm2 = self.max_norm**2

    def _renormalise(self) -> None:
        """Fold the common factor into the stored coefficients before it underflows.

        Leakage and the norm projection both shrink ``W`` by scaling one number; without
        this the factor reaches the subnormals (and then zero) in a long run.
        """
        if self._scale < 1e-150:
            self._c[:, self._start : self._len] *= self._scale
            self._scale = 1.0

    def weight_norm(self) -> float:
        """Frobenius norm of W (tracked in O(1) per update)."""
        return float(np.sqrt(self._norm2))

    def weight_norm_exact(self) -> float:
        """Frobenius norm of W from the Gram matrix of the stored terms (O(k^2), for checks)."""
        k = self.n_terms
        if k == 0:
            return 0.0
        live = slice(self._start, self._len)
        mu = self._mu[:, live].T.reshape(k, self.m, self.n)
        G = np.prod(np.einsum("aij,bij->abi", mu, mu), axis=2)
        C = self._c[:, live].T
        return float(self._scale * np.sqrt(max(np.sum(G * (C @ C.T)), 0.0)))


_LAYOUTS: dict[str, dict] = {}


def kernel_layout(library) -> dict:
    """The low-rank kernel's buffer layout as it reports it (``cc_lr_describe``):
    ``{"header": {slot name: index}, "header_size": ..., "max_out": ...}``.

    Parameters
    ----------
    library : Library
        A loaded model library.
    """
    key = str(library.path)
    if key not in _LAYOUTS:
        import json

        fn = _typed(library, "cc_lr_describe", ctypes.c_char_p, [])
        _LAYOUTS[key] = json.loads(fn().decode())
    return _LAYOUTS[key]


class LowRankRFNN(_Base):
    """The network as a truncated Tucker product, with a certified error bound (C kernel).

    Parameters
    ----------
    n_inputs, centres, widths, n_out, gain, recurrence, leakage, max_norm
        As for :class:`RFNN`.
    library : Library
        A loaded model library (its ``cc_lr_*`` kernel, core/kernels/rfnn_lowrank.c).
    tolerance : float
        The bound is kept below ``tolerance`` times the largest ``|W^T Phi|`` so far:
        residuals above ``tolerance / 10`` of a rule vector extend the bases, and
        singular values below ``tolerance / 1000`` of the core are truncated, while the
        budget allows.
    max_rank : int, optional
        Capacity of each basis (clamped to ``n^(m/2)``, where nothing is ever dropped;
        the default).
        Memory is fixed by it; once a basis is full, dropped residuals may push the bound
        over the tolerance. Those samples, and samples whose residual is at the rounding
        level when the budget is spent, are counted in :attr:`stats` ``"saturated"``.

    Notes
    -----
    :meth:`output` also sets :attr:`bound` (s,): ``|W^T Phi - exact_j| <= bound_j`` for
    the exact network that received the same samples.
    """

    #: Header slots reported in :attr:`stats` (their positions come from the kernel's ``cc_lr_describe``).
    STATS = ("r1", "r2", "eps_F", "ref", "phi_max", "norm2", "recompressions", "samples", "bound_max", "saturated",
             "extensions", "truncated", "r1_max", "r2_max")  # fmt: skip

    def __init__(self, n_inputs, centres, widths, n_out, gain, library, recurrence=0.0, leakage=0.0, max_norm=0.0,
                 tolerance=1e-9, max_rank=None):  # fmt: skip
        super().__init__(n_inputs, centres, widths, n_out, gain, recurrence, leakage)
        self.max_norm, self.tolerance = float(max_norm), float(tolerance)
        self.layout = kernel_layout(library)
        m1 = self.m // 2
        self.cap = int(min(max_rank or self.n**m1, self.n**m1, self.n ** (self.m - m1)))
        L, D = ctypes.c_long, _dbl_p
        self._size_fn = _typed(library, "cc_lr_size", L, [L, L, L, L])
        self._init_fn = _typed(library, "cc_lr_init", ctypes.c_int, [D, L, L, L, L, L, D])
        self._output_fn = _typed(library, "cc_lr_output", None, [D, D, D, D])
        self._update_fn = _typed(library, "cc_lr_update", None, [D, D, D, ctypes.c_double])
        self._dense_fn = _typed(library, "cc_lr_dense", None, [D, D])
        size = self._size_fn(self.m, self.n, self.s, self.cap)
        if size < 0:
            raise ValueError(f"low-rank network: {self.n}^{self.m} rules is too large to index")
        self.buffer = np.zeros(size)  # the whole state: header, bases, cores, workspace
        opts = np.array([self.tolerance, self.tolerance / 10, self.tolerance / 1000, self.gain, self.leakage,
                         self.max_norm])  # fmt: skip
        if self._init_fn(self._ptr(self.buffer), size, self.m, self.n, self.s, self.cap, self._ptr(opts)):
            raise ValueError(f"low-rank network: cannot hold m = {self.m}, n = {self.n}, s = {self.s} (at most "
                             f"{self.layout['max_out']}), "
                             f"cap = {self.cap}")  # fmt: skip
        # the hot calls take addresses (c_void_p): arguments are copied into these buffers
        self._out, self.bound = np.zeros(self.s), np.zeros(self.s)
        self._mu_in, self._g_in = np.zeros((self.m, self.n)), np.zeros(self.s)
        V = ctypes.c_void_p
        self._output_fn.argtypes, self._update_fn.argtypes = [V, V, V, V], [V, V, V, ctypes.c_double]
        self._output_args = (self.buffer.ctypes.data, self._mu_in.ctypes.data, self._out.ctypes.data,
                             self.bound.ctypes.data)  # fmt: skip
        self._update_args = (self.buffer.ctypes.data, self._mu_in.ctypes.data, self._g_in.ctypes.data)

    @property
    def beta(self) -> np.ndarray:
        """Per-output bound on the 2-norm of the weight error from dropped residuals."""
        h = self.layout["header_size"]
        return self.buffer[h : h + self.s].copy()

    @staticmethod
    def _ptr(a: np.ndarray):
        return a.ctypes.data_as(_dbl_p)

    @property
    def n_terms(self) -> int:
        """Basis vectors held (r1 + r2), the analogue of :attr:`RFNN.n_terms`."""
        slot = self.layout["header"]
        return int(self.buffer[slot["r1"]] + self.buffer[slot["r2"]])

    @property
    def stats(self) -> dict:
        """Ranks, bound, budget reference and the counts of the kernel (for ``meta``)."""
        slot = self.layout["header"]
        out = {k: float(self.buffer[slot[k]]) for k in self.STATS}
        for k in ("r1", "r2", "r1_max", "r2_max", "recompressions", "samples", "saturated", "extensions"):
            out[k] = int(out[k])
        out["bound_rel"] = out["bound_max"] / out["ref"] if out["ref"] > 0 else 0.0
        return out

    def output(self, mu: np.ndarray) -> np.ndarray:
        """``W^T Phi`` (s,) for the memberships ``mu`` (m, n); sets :attr:`bound`.

        Parameters
        ----------
        mu : (m, n) array
            Memberships.
        """
        self._mu_in[...] = mu
        self._output_fn(*self._output_args)
        return self._out.copy()

    def update(self, mu: np.ndarray, g, dt: float, out=None) -> None:
        """Eq. 40 over one sample (see :meth:`RFNN.update`).

        Parameters
        ----------
        mu : (m, n) array
            Memberships of the sample.
        g : (s,) array
            ``M_X_hat^-T B^T P y``.
        dt : float
            Sample period [s].
        out : ignored
            The kernel keeps the projections of its last :meth:`output`.
        """
        self._mu_in[...] = mu
        self._g_in[...] = g
        self._update_fn(*self._update_args, float(dt))

    def weight_norm(self) -> float:
        """Frobenius norm of the held W (tracked in O(1) per update)."""
        return float(np.sqrt(self.buffer[20]))

    def dense_weights(self) -> np.ndarray:
        """The held W as (n^m, s) in :class:`DenseRFNN`'s rule order (small networks: checks)."""
        W = np.zeros((self.s, self.n_rules))
        self._dense_fn(self._ptr(self.buffer), self._ptr(W))
        return W.T


def _typed(library, name: str, restype, argtypes):
    fn = library.symbol(name)
    fn.restype, fn.argtypes = restype, argtypes
    return fn


def make_network(settings, n_out: int, library):
    """The network of a ``[controller]`` table: :class:`LowRankRFNN` or :class:`RFNN`.

    Parameters
    ----------
    settings : ControllerSettings
        Gains, memberships, leakage, projection and ``rfnn_algorithm``.
    n_out : int
        Outputs (n_f).
    library : Library
        The loaded model library holding the kernels.
    """
    c = settings
    common = (N_INPUTS, c.centres, c.widths, n_out, c.Lambda)
    if c.rfnn_algorithm == "dual":
        return RFNN(*common, bind_kernel(library), c.recurrence, c.leakage, c.max_weight_norm)
    return LowRankRFNN(*common, library, c.recurrence, c.leakage, c.max_weight_norm, c.rfnn_tolerance,
                       c.rfnn_max_rank)  # fmt: skip


class DenseRFNN(_Base):
    """The straightforward network: dense ``W`` (n^m, s), ``Phi`` by Kronecker products.

    Same results as :class:`RFNN`; kept as the reference of tests and benchmarks.

    Parameters
    ----------
    n_inputs, centres, widths, n_out, gain, recurrence, leakage, max_norm
        As for :class:`RFNN`.
    """

    def __init__(self, n_inputs, centres, widths, n_out, gain, recurrence=0.0, leakage=0.0, max_norm=0.0):
        super().__init__(n_inputs, centres, widths, n_out, gain, recurrence, leakage)
        self.max_norm = float(max_norm)
        self.W = np.zeros((self.n_rules, self.s))

    def rules(self, mu: np.ndarray) -> np.ndarray:
        """Phi (n^m,), rule k = product of one membership per input (eq. 20).

        Parameters
        ----------
        mu : (m, n) array
            Memberships.
        """
        phi: np.ndarray = np.ones(1)
        for row in mu:
            phi = np.kron(phi, row)
        return phi

    def output(self, mu: np.ndarray) -> np.ndarray:
        """``W^T Phi`` (s,) with the dense weights.

        Parameters
        ----------
        mu : (m, n) array
            Memberships.
        """
        return self.W.T @ self.rules(mu)

    def update(self, mu: np.ndarray, g, dt: float, out=None) -> None:
        """Eq. 40 over one sample on the dense weights.

        Parameters
        ----------
        mu : (m, n) array
            Memberships.
        g : (s,) array
            ``M_X_hat^-T B^T P y``.
        dt : float
            Sample period [s].
        out : ignored
            For the interface of :meth:`RFNN.update`.
        """
        if self.leakage:
            self.W *= 1.0 - dt * self.leakage
        self.W += np.outer(self.rules(mu), self.adapt_coefficient(g, dt))
        norm = np.linalg.norm(self.W)
        if self.max_norm and norm > self.max_norm:
            self.W *= self.max_norm / norm

    def weight_norm(self) -> float:
        """Frobenius norm of W."""
        return float(np.linalg.norm(self.W))


def network_bytes(library, n_inputs: int, n_sets: int, n_out: int, capacity: int) -> int:
    """Memory of a low-rank network's state as its kernel lays it out (``cc_lr_size``).

    Parameters
    ----------
    library : Library
        The loaded model library holding the kernel.
    n_inputs, n_sets, n_out, capacity : int
        m, n (membership functions per input), s and the basis capacity.

    Returns
    -------
    int
        Bytes, or -1 for a network too large to index.
    """
    size = _typed(library, "cc_lr_size", ctypes.c_long, [ctypes.c_long] * 4)(n_inputs, n_sets, n_out, capacity)
    return 8 * size if size >= 0 else -1
