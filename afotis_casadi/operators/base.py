"""What every realisation of ``D^r`` shares: the :class:`Operator` interface (state, step, derivative rule,
frequency response) and the validation of orders, bands, steps and memories."""
from __future__ import annotations

import math
from numbers import Integral, Real

import casadi as ca
import numpy as np

from ..errors import ParameterError

METHODS = ("gl", "oustaloup", "refined")
DISCRETISATIONS = ("tustin", "zoh")
_INT_TOL = 1e-12


# -- validation ---------------------------------------------------------------------------------------
def _is_symbolic(v):
    return isinstance(v, (ca.SX, ca.MX))


#: the largest |order| accepted (controllers use orders in (−1, 1); higher ones are for inspection)
MAX_ORDER = 10.0


def _is_zero(w):
    """Whether a coefficient is a structural zero (a float 0 or a constant-zero CasADi expression)."""
    if isinstance(w, (ca.SX, ca.MX, ca.DM)):
        return w.is_zero()
    return w == 0


def _is_one(w):
    """Whether a coefficient is exactly 1 (a float or a constant CasADi expression)."""
    if isinstance(w, (ca.SX, ca.MX, ca.DM)):
        return w.is_one()
    return w == 1


def _check_order(r):
    if _is_symbolic(r):
        return r
    if isinstance(r, bool) or not isinstance(r, Real) or not math.isfinite(r):
        raise ParameterError(f"fractional order must be a finite real number, got {r!r}")
    if abs(r) > MAX_ORDER:
        raise ParameterError(f"fractional order {r!r} is outside [-{MAX_ORDER:g}, {MAX_ORDER:g}] (realisations "
                             f"of higher orders overflow double precision)")
    return float(r)


def _check_band(band):
    try:
        wb, wh = (float(v) for v in band)
    except (TypeError, ValueError):
        raise ParameterError(f"band must be two numbers (ωb, ωh), got {band!r}") from None
    if not (math.isfinite(wb) and math.isfinite(wh) and 0 < wb < wh):
        raise ParameterError(f"band must satisfy 0 < ωb < ωh (finite), got ωb = {wb!r}, ωh = {wh!r}")
    return wb, wh


def _check_N(N):
    if isinstance(N, bool) or not isinstance(N, Integral) or N < 1:
        raise ParameterError(f"Oustaloup order N must be an integer >= 1, got {N!r}")
    return int(N)


def _check_h(h):
    if isinstance(h, bool) or not isinstance(h, Real) or not math.isfinite(h) or h <= 0:
        raise ParameterError(f"step size h must be a finite number > 0, got {h!r}")
    return float(h)


#: the longest GL memory accepted (L = 10,000 is already 1.3 ms per closed-loop step in the VM)
MAX_MEMORY = 100_000


def _check_memory(L):
    if isinstance(L, bool) or not isinstance(L, Integral) or L < 1:
        raise ParameterError(f"GL memory L must be an integer >= 1, got {L!r}")
    if L > MAX_MEMORY:
        raise ParameterError(f"GL memory L = {L} is above {MAX_MEMORY:,} samples (its cost grows linearly with L; "
                             f"use the Oustaloup realisations for long memories)")
    return int(L)


def split_order(r):
    """``r = n + f`` with integer ``n`` and ``f ∈ [0, 1)``; ``f`` snapped to 0 within 1e-12."""
    r = _check_order(r)
    n = math.floor(r)
    f = r - n
    if f < _INT_TOL:
        f = 0.0
    elif 1 - f < _INT_TOL:
        n, f = n + 1, 0.0
    return n, f


# -- operators ----------------------------------------------------------------------------------------
class Operator:
    """A stateful realisation of ``D^r`` at step ``h``.

    Attributes ``order``, ``h``, ``method``, ``n_state`` (states per channel). Methods work elementwise on
    ``n`` channels: a state of ``n_state·n`` entries (channel-major) and an input of ``n`` entries.
    """
    order: float
    h: float
    method: str
    n_state: int
    #: the indices (within one channel's ``n_state``) of the states that integrate the input — what anti-windup
    #: holds while the law is saturated; fast filter states are not among them (a held filter state would jump
    #: back to its input when released)
    integrating_states: tuple = ()

    def initial_state(self, n=1):
        """The operator's state at rest for ``n`` channels: zeros, ``n_state`` per channel."""
        return np.zeros(self.n_state * n)

    def _rows(self, x, u):
        n = u.numel()
        return ca.reshape(x, self.n_state, n) if self.n_state else ca.SX(0, n), ca.reshape(u, 1, n)

    def step(self, x, u):
        """``(x⁺, y)`` for state ``x`` and input ``u`` (CasADi expressions)."""
        raise NotImplementedError

    def derivative(self, x, u, udot=None):
        """Time derivative of the output at ``(x, u)`` (derivations/02 derivation rule)."""
        raise NotImplementedError

    @property
    def needs_udot(self):
        """Whether :meth:`derivative` needs the input derivative ``u̇``."""
        raise NotImplementedError

    def function(self, n=1):
        """The step as a CasADi Function ``(x, u) → (x_next, y)``."""
        x, u = ca.SX.sym("x", self.n_state * n), ca.SX.sym("u", n)
        x_next, y = self.step(x, u)
        return ca.Function(f"fracop_{self.method}", [x, u], [ca.densify(x_next), ca.densify(y)],
                           ["x", "u"], ["x_next", "y"])

    def frequency_response(self, omega):
        """Complex response of the discrete realisation at ``omega`` rad/s (``z = e^{jωh}``)."""
        raise NotImplementedError

    def apply(self, signal):
        """Run over a sampled signal (zero history before the first sample); same length out."""
        raise NotImplementedError

    def describe(self):
        """One line naming the realisation and the order."""
        return f"{self.method} realisation of D^{self.order:g}"
