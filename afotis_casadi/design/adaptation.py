"""Adaptation laws for the switching gain (derivations/06).

``k̂̇ = γa (|s| − ε_dz)₊`` — no growth inside the dead zone ``|s| ≤ ε_dz``, growth with the distance from it
outside (the continuous dead zone: the law stays Lipschitz in ``s``, so the tuner's gradients exist
everywhere, derivations/06) — minus optional leakage ``σk (k̂ − k0)``
(σ-modification towards the initial gain); ``k̂(0) = k0 ≥ 0``. Integrated by explicit Euler at the control
period, like the rest of the controller, then projected onto ``[0, k̂_max]``:
``k̂⁺ = min(max(k̂ + T_c k̂̇, 0), k̂_max)``. ``k_max="limits"`` takes ``k̂_max`` per channel from the
actuator limits (the cascade supplies it: the largest acceleration the actuators can give that channel —
``g tan θmax`` for x and y, ``U1_max/m − g`` for z, ``U_j,max/I_j`` for the angles), a number fixes it, and
``None`` leaves ``k̂`` unbounded (derivations/06 as written).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..errors import ParameterError
from .gains import NONNEGATIVE, POSITIVE, GainSpec


def _nonneg(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise ParameterError(f"adaptation setting {name} must be a finite number >= 0, got {v!r}")
    return float(v)


class AdaptiveGain:
    """``k̂̇ = γa max(|s| − ε_dz, 0) − σk (k̂ − k0)`` with ``k̂(0) = k0``, projected onto ``[0, k̂_max]``.

    ``gamma_a`` is a tunable gain; ``dead_zone`` (ε_dz) and ``leakage`` (σk) are gains too, fixed by default
    (``tunable=False``) with the constructor's values as their defaults, so each shipped set can carry its
    own (scaled to its vehicle's sensor noise, derivations/06); ``k0`` and ``k_max`` are settings.
    Without leakage ``k̂`` is non-decreasing.

    Parameters
    ----------
    dead_zone : float
        ε_dz ≥ 0, the default of the gain ``dead_zone``.
    leakage : float
        σk ≥ 0 (1/s), the default of the gain ``leakage``.
    k0 : float
        k̂(0) and the leakage's target.
    k_max : float, "limits" or None
        The projection cap: a number, each channel's actuator authority
        (:meth:`~afotis_casadi.control.cascade.CascadeController.channel_authority`), or none.
    """

    def __init__(self, dead_zone=0.0, leakage=0.0, k0=0.0, k_max=None):
        self.dead_zone, self.leakage, self.k0 = (_nonneg(n, v) for n, v in
                                                 (("dead_zone", dead_zone), ("leakage", leakage), ("k0", k0)))
        self.gains = (GainSpec("gamma_a", **POSITIVE, doc="adaptation rate γa"),
                      GainSpec("dead_zone", **NONNEGATIVE, tunable=False, default=self.dead_zone,
                               doc="dead zone ε_dz of the adaptation (no growth while |s| <= ε_dz)"),
                      GainSpec("leakage", **NONNEGATIVE, tunable=False, default=self.leakage,
                               doc="σ-modification rate σk (1/s) pulling k̂ back to k0"))
        if k_max is not None and k_max != "limits":
            if isinstance(k_max, bool) or not isinstance(k_max, (int, float)) or not math.isfinite(k_max) \
                    or k_max <= 0:
                raise ParameterError(f"adaptation setting k_max must be a finite number > 0, 'limits' or None, "
                                     f"got {k_max!r}")
            if self.k0 > k_max:
                raise ParameterError(f"adaptation setting k0 = {self.k0!r} exceeds k_max = {k_max!r}")
            k_max = float(k_max)
        self.k_max = k_max

    def update(self, khat, s, k, h, limit_bound=None):
        """``k̂⁺``: explicit Euler of :meth:`rate` at period ``h``, projected onto ``[0, k̂_max]``.

        Written ``(1 − hσk) k̂ + h (γa (|s| − ε_dz)₊ + σk k0)``: every term is ``≥ 0`` when ``hσk ≤ 1``, so
        the lower bound holds by construction and needs no ``max`` (a numeric ``hσk > 1``, which would
        overshoot 0, is refused; a symbolic ``σk`` keeps the ``max``).
        """
        grow, leak = self._growth(s, k), k.get("leakage", self.leakage)
        out = (1 - h * leak) * khat + h * (grow + leak * self.k0)
        if isinstance(leak, (ca.SX, ca.MX)) and not leak.is_constant():
            out = ca.fmax(out, 0)
        else:
            worst = float(np.max(np.asarray(ca.evalf(leak) if isinstance(leak, (ca.SX, ca.MX)) else leak, float)))
            if h * worst > 1:
                raise ParameterError(f"leakage = {worst:g} 1/s with the control period {h:g} s gives h·leakage = "
                                     f"{h * worst:g} > 1: k̂ would overshoot 0 (use leakage <= {1 / h:g})")
        bound = limit_bound if self.k_max == "limits" else self.k_max
        return out if bound is None else ca.fmin(out, bound)

    def memory(self, n):
        """``[("khat", n, k0)]``: one adaptive gain per channel, starting at ``k0``."""
        return [("khat", n, self.k0)]

    def _growth(self, s, k):
        return k["gamma_a"] * ca.fmax(ca.fabs(s) - k.get("dead_zone", self.dead_zone), 0)

    def rate(self, s, k, khat):
        """``k̂̇ = γa (|s| − ε_dz)₊ − σk (k̂ − k0)``."""
        return self._growth(s, k) - k.get("leakage", self.leakage) * (khat - self.k0)

    def text(self):
        """The law in plain text, in the gains' names (each set carries its own dead zone and leakage)."""
        out = "khat' = gamma_a*max(|s| - dead_zone, 0)"
        out += f" - leakage*(khat - {self.k0:g})" if self.k0 else " - leakage*khat"
        if self.k_max is not None:
            out += ", 0 <= khat <= khat_max"
        return out

    def latex(self):
        """The law in LaTeX, in the gains' symbols."""
        out = r"\dot{\hat k} = \gamma_a \max(|s| - \varepsilon_{\mathrm{dz}}, 0) - \sigma_k " + (
            rf"(\hat k - {self.k0:g})" if self.k0 else r"\hat k")
        if self.k_max is not None:
            out += r",\ 0 \le \hat k \le \hat k_{\mathrm{max}}"
        return out
