"""Fractional-order operators as stateful CasADi step functions (derivations/02).

Definitions (0 < α < 1): RL integral ``I^β f = 1/Γ(β) ∫₀ᵗ (t−τ)^{β−1} f(τ) dτ``, RL derivative
``D^α f = d/dt I^{1−α} f``. Realisations, each with explicit state, its initial state, a step
``(state, u) → (state⁺, y)`` and the time-derivative rule used by the derivation engine:

* :class:`GrunwaldLetnikov` — finite memory ``L``: ``D^r f(t_k) ≈ h^{−r} Σ_{j=0..L} w_j f(t_{k−j})``,
  ``w_0 = 1``, ``w_j = w_{j−1}(1 − (r+1)/j)``; state = the last L samples. Derivative rule
  ``d/dt GL_r[u] = GL_{r+1}[u]`` (same memory). At h = 1 ms, L = 1000 is only 1 s of memory; the memory
  error of a derivative of a bounded f is ≤ M (Lh)^{−r}/|Γ(1−r)|.
* :class:`SectionOperator` — Oustaloup (FOMCON convention, 2N+1 pairs on [ωb, ωh]) or refined Oustaloup
  (Xue et al., b = 10, d = 9), realised as a cascade of first-order sections ``(s+z)/(s+p)``
  (``ẋ = −p x + u``, ``y = (z − p) x + u``), each discretised by Tustin or exact ZOH — never one polynomial
  (derivations/02 item 5). Orders outside (0, 1) split ``r = n + f``: ``n < 0`` exact integrators *first*, the
  approximation of ``s^f`` next, ``n > 0`` exact (backward-difference) differentiators last. An integral
  ``I^β`` is thus ``s^{1−β}·(1/s)`` and its output derivative ``ẏ = C(Aξ + Bu)`` needs no ``u̇``.
  Integer orders are exact operators (no approximation).

Use :func:`operator` to build one and :func:`apply` to run one over a sampled NumPy signal.
"""
from __future__ import annotations

import dataclasses
import functools

import casadi as ca
import numpy as np

from ..errors import ParameterError
from .base import (
    DISCRETISATIONS,
    METHODS,
    Operator,
    _check_band,
    _check_h,
    _check_memory,
    _check_N,
    _check_order,
    split_order,
)
from .grunwald import GrunwaldLetnikov, _gl_apply
from .sections import SectionOperator


def operator(order, method="refined", h=1e-3, N=2, band=(0.02, 50.0), memory=1000, discretisation="tustin",
             correction=False) -> Operator:
    """Build a realisation of ``D^order`` (negative orders are integrals).

    Parameters
    ----------
    order : float
        ``r``; integer orders give exact operators for every method.
    method : {"gl", "oustaloup", "refined"}
        Grünwald–Letnikov with finite ``memory``, Oustaloup, or refined Oustaloup (the paper's preset:
        refined, N = 2, [0.02, 50] rad/s).
    h : float
        The step (s).
    N : int
        Oustaloup order (2N + 1 section pairs).
    band : (float, float)
        The approximation band [ωb, ωh] (rad/s).
    memory : int
        GL's memory length L (samples).
    discretisation : {"tustin", "zoh"}
        Per first-order section.
    correction : bool
        Refined only: remove the (d/b)^r mid-band bias.

    Returns
    -------
    Operator
        A :class:`~afotis_casadi.operators.grunwald.GrunwaldLetnikov` or
        :class:`~afotis_casadi.operators.sections.SectionOperator`.
    """
    order = _check_order(order)
    if method not in METHODS:
        raise ParameterError(f"unknown fractional method {method!r} (known: {', '.join(METHODS)})")
    if method == "gl":
        _, f = split_order(order)
        if f == 0:  # integer order: exact, no truncated memory
            return SectionOperator(order, h, "oustaloup", N, band, discretisation)
        return GrunwaldLetnikov(order, h, memory)
    return SectionOperator(order, h, method, N, band, discretisation, correction)


def apply(order, signal, h, method="gl", memory=None, N=2, band=(0.02, 50.0), discretisation="tustin",
          correction=False):
    """Apply ``D^order`` to a sampled signal (zero history before the first sample).

    Parameters
    ----------
    order : float
        ``r`` (negative: an integral).
    signal : array_like
        Samples at step ``h``.
    h : float
        The step (s).
    method, N, band, discretisation, correction
        As for :func:`operator`.
    memory : int, optional
        GL's memory; ``None`` means every sample back to t = 0, so the result is right at every point, not
        only after L samples.

    Returns
    -------
    ndarray
        The same length as ``signal``.
    """
    order, h = _check_order(order), _check_h(h)
    signal = np.asarray(signal, dtype=float)
    if signal.ndim != 1 or not np.all(np.isfinite(signal)):
        raise ParameterError("signal must be a 1-D array of finite numbers")
    if method == "gl" and split_order(order)[1] != 0:
        return _gl_apply(order, signal, h, memory)
    return operator(order, method, h, N, band, memory or 1, discretisation, correction).apply(signal)


@dataclasses.dataclass(frozen=True)
class OperatorSettings:
    """How a controller realises its fractional operators (default: the paper preset, derivations/02).

    Attributes: ``method`` (refined | oustaloup | gl), ``N``, ``band``, ``memory`` (GL samples),
    ``discretisation`` (tustin | zoh), ``correction`` (refined gain correction).
    """
    method: str = "refined"
    N: int = 2
    band: tuple = (0.02, 50.0)
    memory: int = 1000
    discretisation: str = "tustin"
    correction: bool = False

    def __post_init__(self):
        if self.method not in METHODS:
            raise ParameterError(f"unknown fractional method {self.method!r} (known: {', '.join(METHODS)})")
        if self.discretisation not in DISCRETISATIONS:
            raise ParameterError(f"unknown discretisation {self.discretisation!r} (known: tustin, zoh)")
        object.__setattr__(self, "band", _check_band(self.band))
        _check_N(self.N), _check_memory(self.memory)

    def build(self, order, h, integer_part):
        """The operator of (possibly symbolic) ``order`` whose integer part is ``integer_part``."""
        if self.method == "gl":
            return GrunwaldLetnikov(order, h, self.memory)
        return SectionOperator(order, h, self.method, self.N, self.band, self.discretisation, self.correction,
                               integer_part=integer_part)

    def n_state(self, integer_part):
        """States per channel of the operator with this integer part (independent of the order's value)."""
        return _n_state(self, integer_part)[0]

    def integrating_states(self, integer_part):
        """The indices, within a channel's states, of those that integrate (the operator's
        ``integrating_states``: the integrators of a section realisation; none for Grünwald–Letnikov, whose
        state is a window of past inputs)."""
        return _n_state(self, integer_part)[1]

    def describe(self):
        """One line naming the realisation these settings choose and its parameters."""
        if self.method == "gl":
            return f"Grünwald–Letnikov, memory L = {self.memory}"
        return (f"{self.method} Oustaloup, N = {self.N}, band [{self.band[0]:g}, {self.band[1]:g}] rad/s, "
                f"{self.discretisation}" + (", (b/d)^r corrected" if self.correction else ""))


@functools.lru_cache(maxsize=64)
def _n_state(settings: OperatorSettings, integer_part: int) -> int:
    # building the symbolic operator costs ~15 ms; a controller asks for this a dozen times
    op = settings.build(ca.SX.sym("r") + integer_part, 1e-3, integer_part)
    return op.n_state, tuple(op.integrating_states)
