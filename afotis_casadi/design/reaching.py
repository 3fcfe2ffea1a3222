"""Reaching laws: the desired ``ṡ`` outside the uncertainty (derivations/03–06).

``ṡ_des = −ks s − k·σ(s)`` with ``σ`` one of ``sign``, ``sat(s/ε)`` or ``tanh(s/ε)``; ``ks = 0`` unless the
law has a linear term. The switching gain ``k`` may be replaced by an adaptive estimate (derivations/06).
"""
from __future__ import annotations

import casadi as ca

from ..errors import ParameterError
from .gains import NONNEGATIVE, POSITIVE, GainSpec

SWITCHES = ("sign", "sat", "tanh")


def switch(kind, s, eps=None):
    """``sign(s)``, ``sat(s/ε)`` or ``tanh(s/ε)``.

    Parameters
    ----------
    kind : {"sign", "sat", "tanh"}
    s : casadi.SX
    eps : float or casadi.SX, optional
        The boundary layer ε; a sign law with ``ε > 0`` is ``sat(s/ε)`` (the law that flies), ``ε = 0`` (or
        ``None``) is ``sign(s)`` exactly.

    Returns
    -------
    casadi.SX
    """
    if kind == "sign":
        if eps is None or (not isinstance(eps, (ca.SX, ca.MX)) and eps == 0):
            return ca.sign(s)
        layer = ca.fmin(ca.fmax(s / ca.fmax(eps, 1e-100), -1), 1)
        return ca.if_else(eps > 0, layer, ca.sign(s))
    if kind == "sat":
        return ca.fmin(ca.fmax(s / eps, -1), 1)
    if kind == "tanh":
        return ca.tanh(s / eps)
    raise ValueError(f"unknown switching function {kind!r} (known: {', '.join(SWITCHES)})")


class ReachingLaw:
    """``ṡ_des = −ks s − k σ(s)``.

    Parameters
    ----------
    kind : {"sign", "sat", "tanh"}
        The switching function σ (:func:`switch`); its boundary layer ``eps`` is a gain.
    linear : bool
        Include the linear term ``−ks s`` (gain ``ks``).
    adaptive : bool
        The switching gain is an adaptive ``k̂`` (:class:`~afotis_casadi.design.adaptation.AdaptiveGain`)
        instead of the gain ``k``.
    """

    def __init__(self, kind="sign", linear=False, adaptive=False):
        if kind not in SWITCHES:
            raise ParameterError(f"unknown switching function {kind!r} (known: {', '.join(SWITCHES)})")
        self.kind, self.linear, self.adaptive = kind, linear, adaptive
        g = [] if adaptive else [GainSpec("k", **POSITIVE, doc="switching gain")]
        if kind != "sign":
            g.append(GainSpec("eps", **POSITIVE, tunable=False, doc="boundary-layer width ε"))
        else:
            g.append(GainSpec("eps", **NONNEGATIVE, tunable=False, default=0.0, switch=True,
                              doc="boundary-layer width ε of sign (0: sign itself)"))
        if linear:
            g.append(GainSpec("ks", **POSITIVE, doc="linear reaching gain"))
        self.gains = tuple(g)

    def rate(self, s, k, k_switch=None):
        """The desired ``ṡ = −ks s − k σ(s)``.

        Parameters
        ----------
        s : casadi.SX
        k : dict
            Gain name → expression (``k``, ``eps``, ``ks`` as declared).
        k_switch : casadi.SX, optional
            The switching gain in place of ``k["k"]`` (an adaptive law's ``k̂``).

        Returns
        -------
        casadi.SX
        """
        ksw = k["k"] if k_switch is None else k_switch
        out = -ksw * switch(self.kind, s, k.get("eps"))
        if self.linear:
            out = out - k["ks"] * s
        return out

    def text(self):
        """The law in plain text, in the gains' names (``eps``, ``ks``, ``k`` or ``khat``)."""
        sw = {"sign": "sign_eps(s)", "sat": "sat(s/eps)", "tanh": "tanh(s/eps)"}[self.kind]
        return "sdot_des = " + ("-ks*s " if self.linear else "") + f"- {'khat' if self.adaptive else 'k'}*{sw}"

    def latex(self):
        """The reaching law ``ṡ = …`` in LaTeX, in the gains' symbols."""
        sw = {"sign": r"\operatorname{sign}_{\varepsilon}(s)", "sat": r"\operatorname{sat}(s/\varepsilon)",
              "tanh": r"\tanh(s/\varepsilon)"}[self.kind]
        k = r"\hat k" if self.adaptive else "k"
        return (r"\dot s_{\mathrm{des}} = " + (r"-k_s s " if self.linear else "") + rf"- {k}\," + sw)
