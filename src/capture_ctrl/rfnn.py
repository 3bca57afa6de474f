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

Cost. The weights start at zero and eq. 40 adds one rank-one term per sample,
``W += Phi_k c_k^T`` with ``c_k = T / Lambda * M_X_hat^-T B^T P y_k``; hence
``W^T Phi = sum_k c_k prod_i <mu_k,i, mu_i>``. :class:`RFNN` keeps only the
``mu_k`` and ``c_k`` (m n + s numbers a sample) and evaluates that sum in C; it equals
the dense network (:class:`DenseRFNN`, 3^12 x 6 weights) to rounding.
"""

from __future__ import annotations

import ctypes

import numpy as np

__all__ = ["DenseRFNN", "RFNN", "bind_kernel", "memberships"]

_dbl_p = ctypes.POINTER(ctypes.c_double)


def bind_kernel(library):
    """The C kernel ``cc_rfnn_eval`` of a loaded model library, typed for ctypes."""
    k = library.raw("cc_rfnn_eval")
    L = ctypes.c_long
    k.argtypes = [_dbl_p, _dbl_p, L, L, L, L, L, _dbl_p, _dbl_p]
    k.restype = None
    return k


def memberships(x, centres, widths, recurrence: float = 0.0, previous=None) -> np.ndarray:
    """Membership layer (eq. 19 with the recurrence reading above): (m, n)."""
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
        sigma >= 0 of ``W_dot = eq. 40 - sigma W`` (0: the paper's law).
    """

    def __init__(self, n_inputs, centres, widths, n_out, gain, kernel, recurrence=0.0, leakage=0.0, capacity=4096):
        super().__init__(n_inputs, centres, widths, n_out, gain, recurrence, leakage)
        self._kernel = kernel
        # Structure of arrays: column k holds stored step k (the kernel loops over k).
        self._mu = np.zeros((self.m * self.n, capacity))
        self._c = np.zeros((self.s, capacity))
        self._len = 0
        self._scale = 1.0  # W = scale * sum_k Phi_k c_k^T (leakage without touching old terms)
        self._out = np.zeros(self.s)

    @property
    def n_terms(self) -> int:
        return self._len

    def output(self, mu: np.ndarray) -> np.ndarray:
        """``W^T Phi`` (s,) for the rule vector built from ``mu`` (m, n)."""
        mu = np.ascontiguousarray(mu, dtype=float)
        self._kernel(
            self._mu.ctypes.data_as(_dbl_p), self._c.ctypes.data_as(_dbl_p), self._len, self._mu.shape[1],
            self.m, self.n, self.s, mu.ctypes.data_as(_dbl_p), self._out.ctypes.data_as(_dbl_p),
        )  # fmt: skip
        return self._scale * self._out

    def update(self, mu: np.ndarray, g, dt: float) -> None:
        """Eq. 40 over one sample: ``W <- (1 - dt sigma) W + dt / Lambda Phi g^T``."""
        if self._len == self._mu.shape[1]:
            self._mu = np.hstack([self._mu, np.zeros_like(self._mu)])
            self._c = np.hstack([self._c, np.zeros_like(self._c)])
        if self.leakage:
            self._scale *= 1.0 - dt * self.leakage
            if self._scale < 1e-150:  # renormalise before underflow
                self._c[:, : self._len] *= self._scale
                self._scale = 1.0
        self._mu[:, self._len] = np.ravel(mu)
        self._c[:, self._len] = self.adapt_coefficient(g, dt) / self._scale
        self._len += 1

    def weight_norm(self) -> float:
        """Frobenius norm of W, from the Gram matrix of the stored terms (O(k^2))."""
        k = self._len
        if k == 0:
            return 0.0
        mu = self._mu[:, :k].T.reshape(k, self.m, self.n)
        G = np.prod(np.einsum("aij,bij->abi", mu, mu), axis=2)
        C = self._c[:, :k].T
        return float(self._scale * np.sqrt(max(np.sum(G * (C @ C.T)), 0.0)))


class DenseRFNN(_Base):
    """The straightforward network: dense ``W`` (n^m, s), ``Phi`` by Kronecker products.

    Same results as :class:`RFNN`; kept as the reference of tests and benchmarks.
    """

    def __init__(self, n_inputs, centres, widths, n_out, gain, recurrence=0.0, leakage=0.0):
        super().__init__(n_inputs, centres, widths, n_out, gain, recurrence, leakage)
        self.W = np.zeros((self.n_rules, self.s))

    def rules(self, mu: np.ndarray) -> np.ndarray:
        """Phi (n^m,), rule k = product of one membership per input (eq. 20)."""
        phi = np.ones(1)
        for row in mu:
            phi = np.kron(phi, row)
        return phi

    def output(self, mu: np.ndarray) -> np.ndarray:
        return self.W.T @ self.rules(mu)

    def update(self, mu: np.ndarray, g, dt: float) -> None:
        if self.leakage:
            self.W *= 1.0 - dt * self.leakage
        self.W += np.outer(self.rules(mu), self.adapt_coefficient(g, dt))

    def weight_norm(self) -> float:
        return float(np.linalg.norm(self.W))
