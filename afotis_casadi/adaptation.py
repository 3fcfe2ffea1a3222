"""Adaptation laws for the switching gain (SPEC §4.4).

``k̂̇ = γa |s|`` outside a dead zone ``|s| ≤ ε_dz`` (0 inside), minus optional leakage ``σk k̂``;
``k̂(0) = k0 ≥ 0``. Integrated by explicit Euler at the control period, like the rest of the controller.
"""
from __future__ import annotations

import math

import casadi as ca

from .errors import ParameterError
from .gains import GainSpec, POSITIVE


def _nonneg(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise ParameterError(f"adaptation setting {name} must be a finite number >= 0, got {v!r}")
    return float(v)


class AdaptiveGain:
    """``k̂̇ = γa |s| · 1[|s| > ε_dz] − σk k̂`` with ``k̂(0) = k0``.

    ``gamma_a`` is a gain (tunable); ``dead_zone``, ``leakage`` and ``k0`` are fixed settings. ``smooth``
    (tuning only) replaces the dead-zone indicator by ``(1 + tanh((|s| − ε_dz)/smooth))/2``.
    Without leakage ``k̂`` is non-decreasing.
    """
    gains = (GainSpec("gamma_a", **POSITIVE, doc="adaptation rate γa"),)

    def __init__(self, dead_zone=0.0, leakage=0.0, k0=0.0, smooth=None):
        self.dead_zone, self.leakage, self.k0 = (_nonneg(n, v) for n, v in
                                                 (("dead_zone", dead_zone), ("leakage", leakage), ("k0", k0)))
        self.smooth = smooth

    def memory(self, n):
        return [("khat", n, self.k0)]

    def rate(self, s, k, khat):
        grow = k["gamma_a"] * ca.fabs(s)
        if self.dead_zone > 0 and self.smooth:
            # tuning form (SPEC §9): the indicator becomes a logistic step of width ε
            grow = grow * 0.5 * (1 + ca.tanh((ca.fabs(s) - self.dead_zone) / self.smooth))
        elif self.dead_zone > 0:
            grow = ca.if_else(ca.fabs(s) > self.dead_zone, grow, 0)
        return grow - self.leakage * khat

    def latex(self):
        out = r"\dot{\hat k} = \gamma_a |s|"
        if self.dead_zone:
            out += rf"\ (|s| > {self.dead_zone:g})"
        if self.leakage:
            out += rf" - {self.leakage:g}\,\hat k"
        return out
