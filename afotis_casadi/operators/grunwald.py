"""The Grünwald–Letnikov operator with finite memory ``L``: ``D^r f(t_k) ≈ h^{−r} Σ_{j=0..L} w_j f(t_{k−j})``."""
from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np

from .base import Operator, _check_h, _check_memory, _check_order, _is_symbolic


def grunwald_letnikov_weights(r, L):
    """``w_0 = 1``, ``w_j = w_{j−1}(1 − (r+1)/j)``, j = 1..L (derivations/02 item 1)."""
    r = _check_order(r)
    if _is_symbolic(r):
        w = [ca.SX(1.0)]
        for j in range(1, int(L) + 1):
            w.append(w[-1] * (1 - (r + 1) / j))
        return ca.vertcat(*w)
    j = np.arange(1, int(L) + 1)
    return np.concatenate([[1.0], np.cumprod(1 - (r + 1) / j)])


@dataclasses.dataclass
class GrunwaldLetnikov(Operator):
    """Grünwald–Letnikov with finite memory ``L`` (derivations/02 item 1); state = the last L inputs."""
    order: float
    h: float
    memory: int = 1000
    method: str = "gl"

    def __post_init__(self):
        self.order, self.h, self.memory = _check_order(self.order), _check_h(self.h), _check_memory(self.memory)
        self.weights = grunwald_letnikov_weights(self.order, self.memory)
        self.weights_next = grunwald_letnikov_weights(self.order + 1, self.memory)
        self.n_state = self.memory

    def _sum(self, w, X, U):
        wv = w if _is_symbolic(w) else ca.DM(w)
        return self.h ** (-self._order_of(w)) * (wv[0] * U + ca.mtimes(wv[1:].T, X))

    def _order_of(self, w):
        return self.order if w is self.weights else self.order + 1

    def step(self, x, u):
        X, U = self._rows(x, u)
        y = self._sum(self.weights, X, U)
        X_next = ca.vertcat(U, X[:-1, :])
        return ca.vec(X_next), y.T

    def derivative(self, x, u, udot=None):
        X, U = self._rows(x, u)
        return self._sum(self.weights_next, X, U).T

    @property
    def needs_udot(self):
        return False

    def frequency_response(self, omega):
        omega = np.asarray(omega, dtype=float)
        z = np.exp(-1j * np.outer(omega, np.arange(self.memory + 1)) * self.h)
        return self.h ** (-self.order) * z @ self.weights

    def apply(self, signal):
        return _gl_apply(self.order, signal, self.h, self.memory)

    def describe(self):
        return (f"Grünwald–Letnikov D^{self.order:g}, memory L = {self.memory} samples "
                f"({self.memory * self.h:g} s at h = {self.h:g} s)")

    def memory_error_bound(self, M=1.0):
        """Bound on the truncation error of a derivative of ``|f| ≤ M``: ``M (Lh)^{−r}/|Γ(1−r)|``."""
        return M * (self.memory * self.h) ** (-self.order) / abs(math.gamma(1 - self.order))


def _gl_apply(order, signal, h, memory=None):
    import scipy.signal  # here, not at import: it costs a CLI run about a second and a half
    f = np.asarray(signal, dtype=float)
    n = f.size
    L = n - 1 if memory is None else min(_check_memory(memory), n - 1)
    w = grunwald_letnikov_weights(order, max(L, 0))
    y = scipy.signal.oaconvolve(f, w)[:n] if n > 64 else np.convolve(f, w)[:n]
    return h ** (-order) * y
