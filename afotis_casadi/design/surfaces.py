"""Sliding surfaces (derivations/03–06), in the symbols of a :class:`~afotis_casadi.design.channel.ChannelContext`.

A surface declares its gains (with domains) and its memory, and returns ``s`` as an expression plus its
memory updates; the derivation engine derives ``ṡ``. Fractional operators enter as context signals: a
fresh symbol ``y`` whose derivative is the operator's derivation rule (derivations/02), bound to the realised
operator output when the law is assembled.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..operators.fractional import OperatorSettings
from .gains import NONNEGATIVE, POSITIVE, UNIT_OPEN, GainSpec

#: floor of a width inside the regularised branch, so that branch stays finite (and its gradient too) at 0
_WIDTH_FLOOR = 1e-100


def _symbolic(x):
    """Whether ``x`` is a non-constant expression (a gain the graph keeps as a symbol)."""
    return isinstance(x, (ca.SX, ca.MX)) and not x.is_constant()


def is_off(x):
    """Whether a width or level ``x`` switches its feature off: ``None``, or a numeric or constant 0 (a switch
    gain built as a constant, ``Simulator(off=…)``); a vector (a gain per channel) only when every entry is."""
    return x is None or (not _symbolic(x) and not np.any(ca.DM(x).full()))


def sig(e, gamma, width=None):
    """``sig^γ(e) = |e|^γ sign(e)``, with 1e-300 added to ``|e|`` inside the power so AD never meets
    ``0^γ log 0`` (the value is exact: the sign factor is 0 at e = 0, and the sum is ``|e|`` for
    ``|e| > 1e-284``; an add is one instruction on an MCU, a floor ``max`` four).

    ``width = δ`` gives the regularised law that flies (derivations/05, "Regularised sig"): the pure power for
    ``|e| ≥ δ`` and, inside, the odd cubic ``δ^γ [(3 − γ)/2 · e/δ + (γ − 1)/2 · (e/δ)³]`` that meets it with
    equal value and slope at ``|e| = δ`` (C¹), with slope ``(3 − γ)/2 · δ^{γ−1}`` at 0 instead of ``∞``.

    Parameters
    ----------
    e : casadi.SX
        The argument (elementwise).
    gamma : float or casadi.SX
        The exponent γ.
    width : float or casadi.SX, optional
        δ ≥ 0; ``None`` or 0 is the pure law exactly.

    Returns
    -------
    casadi.SX
    """
    pure = ca.sign(e) * (ca.fabs(e) + 1e-300) ** gamma
    if is_off(width):
        return pure
    if _symbolic(width):
        d = ca.fmax(width, _WIDTH_FLOOR)
        x = ca.fmin(ca.fmax(e / d, -1), 1)  # a symbolic width may reach the floor: keep the cubic finite
    else:  # a numeric width > 0: the cubic is only selected for |e/δ| < 1, and stays finite outside
        d = width
        x = e / d
    inner = d ** gamma * ((3 - gamma) / 2 * x + (gamma - 1) / 2 * x ** 3)
    return ca.if_else(ca.fabs(e) < width, inner, pure)


def sat(e, level=None):
    """The error's smooth saturation ``sat_E(e)``: ``e`` itself for ``|e| ≤ E/2``, and beyond,
    ``sign(e) (E/2 + E/2 · tanh((|e| − E/2)/(E/2)))``, which meets it with equal value, slope (1) and
    curvature (0) at ``|e| = E/2`` (C²) and tends to ``±E``. In a surface ``s = ė + λ e + …`` it bounds the
    approach speed on ``s = 0`` to ``λ E``: a flight controller's velocity limit (derivations/05, "Saturated
    error").

    Parameters
    ----------
    e : casadi.SX
        The argument (elementwise).
    level : float or casadi.SX, optional
        E ≥ 0; ``None`` or 0 is ``e`` exactly (no saturation).

    Returns
    -------
    casadi.SX
    """
    if is_off(level):
        return e
    # a symbolic level, or one per channel with a 0 entry (``emax_z = 0``), takes the guarded form
    symbolic = _symbolic(level) or not np.all(ca.DM(level).full())
    b = ca.fmax(level / 2, _WIDTH_FLOOR) if symbolic else level / 2
    a = ca.fabs(e)
    outer = ca.sign(e) * (b + b * ca.tanh((a - b) / b))
    inside = a <= b
    if symbolic:  # E = 0 at run time is off too
        inside = ca.logic_or(inside, level <= 0)
    return ca.if_else(inside, e, outer)


class Surface:
    """Base class: ``gains`` lists :class:`GainSpec`; :meth:`expression` builds ``s``."""
    gains: tuple = ()
    name = "surface"

    def memory(self, n):
        """``[(name, size, initial value)]`` of the memory this surface keeps for ``n`` channels."""
        return []

    def integrating(self, n):
        """``{memory name: element indices}`` of the memory that integrates the error for ``n`` channels (held
        while the channel is saturated: :mod:`afotis_casadi.control.windup`); none by default."""
        return {}

    def expression(self, ctx, k, mem):
        """The sliding variable and the memory this surface updates.

        Parameters
        ----------
        ctx : ChannelContext
            The channel's symbols: ``ctx.e``, ``ctx.edot``, ``ctx.t``, ``ctx.n``, ``ctx.h`` and
            ``ctx.fractional(order, signal)`` for a fractional operator of a signal.
        k : dict
            Gain name → expression (SX), the surface's :attr:`gains`.
        mem : dict
            Memory name → SX symbol, as :meth:`memory` declares.

        Returns
        -------
        s : casadi.SX
            One entry per channel.
        updates : dict
            Memory name → its next value.
        """
        raise NotImplementedError

    def operators(self):
        """Human-readable list of the fractional operators this surface uses."""
        return []

    def latex(self):
        """The surface's definition in LaTeX (``""``: none); ``afotis derive --latex`` shows it."""
        return ""

    def text(self):
        """The surface's definition in plain text (``""``: none); ``afotis derive`` shows it."""
        return ""


class LinearSurface(Surface):
    """Conventional surface ``s = ė + λ e`` (derivations/03)."""
    name = "linear"
    gains = (GainSpec("lam", **POSITIVE, doc="λ, slope of the surface"),)

    def expression(self, ctx, k, mem):
        return ctx.edot + k["lam"] * ctx.e, {}

    def latex(self):
        return r"s = \dot e + \lambda e"

    def text(self):
        return "s = ė + λ e"


class FractionalGlobalSurface(Surface):
    """FOGSMC global surface (derivations/04): ``σ = ė + λ D^α e``, ``S = σ − σ(0) e^{−βt}``.

    ``σ(0)`` is captured at the controller's first step (so ``S(0) = 0``: no reaching phase) and is a
    constant for the derivation; ``D^α e`` is the realised operator, whose derivative rule gives the
    ``λ D^α ė`` term of the law.
    """
    name = "fractional-global"
    gains = (GainSpec("lam", **POSITIVE, doc="λ"), GainSpec("alpha", **UNIT_OPEN, doc="fractional order α"),
             GainSpec("beta", **POSITIVE, doc="β, decay rate of the global term"))

    def __init__(self, settings: OperatorSettings = OperatorSettings()):
        self.settings = settings

    def memory(self, n):
        return [("op", self.settings.n_state(0) * n, 0.0), ("sigma0", n, 0.0), ("fresh", 1, 1.0)]

    def operators(self):
        return [f"D^α e: {self.settings.describe()}"]

    def expression(self, ctx, k, mem):
        n = ctx.n
        op = self.settings.build(k["alpha"], ctx.h, integer_part=0)
        x_next, y_val = op.step(mem["op"], ctx.e)
        y = ca.SX.sym("Dalpha_e", n)
        ctx.add_signal("Dalpha_e", y, op.derivative(mem["op"], ctx.e, ctx.edot), y_val)
        sigma = ctx.edot + k["lam"] * y
        s0 = ca.SX.sym("sigma0", n)
        ctx.add_signal("sigma0", s0, ca.SX.zeros(n), ca.if_else(mem["fresh"][0] > 0.5, sigma, mem["sigma0"]))
        S = sigma - s0 * ca.exp(-k["beta"] * ctx.t)
        return S, {"op": x_next, "sigma0": s0, "fresh": ca.SX.zeros(1)}

    def latex(self):
        return r"S = \dot e + \lambda D^{\alpha} e - \sigma(0) e^{-\beta t}"

    def text(self):
        return "S = ė + λ D^α e − σ(0) exp(−β t)"


class FractionalTerminalIntegralSurface(Surface):
    """FOTISMC / AFOTISMC surface (derivations/05): ``s = ė + λ1 e + λ2 D^{α−1}[sig^γ(e)]``.

    ``D^{α−1} = I^{1−α}`` is realised integrator-first (derivations/02 item 4; with the refined approximation the
    ``1/s`` and its zero at ``s = 0`` make one low-pass ``1/(s + p)``), so the first block is strictly proper
    and the derivative rule ``ẏ = C(Aξ + B sig^γ(e))`` needs no derivative of ``sig^γ(e)`` — the surface is
    nonsingular.
    """
    name = "fractional-terminal-integral"
    gains = (GainSpec("lam1", **POSITIVE, doc="λ1"), GainSpec("lam2", **POSITIVE, doc="λ2"),
             GainSpec("alpha", **UNIT_OPEN, doc="fractional order α"),
             GainSpec("gamma", **UNIT_OPEN, doc="terminal exponent γ"),
             GainSpec("delta", **NONNEGATIVE, tunable=False, default=0.0, switch=True,
                      doc="width δ of sig^γ's finite-slope region (0: the paper's law)"),
             GainSpec("emax", **NONNEGATIVE, tunable=False, default=0.0, switch=True,
                      doc="E, the error's smooth saturation level, an approach-speed limit λ1 E (0: off)"))

    def __init__(self, settings: OperatorSettings = OperatorSettings()):
        self.settings = settings

    def memory(self, n):
        return [("op", self.settings.n_state(-1) * n, 0.0)]

    def integrating(self, n):
        # I^{1−α} = (1/s)·s^α: its integrating block, per channel (the state is channel-major)
        per, rows = self.settings.n_state(-1), self.settings.integrating_states(-1)
        return {"op": tuple(c * per + i for c in range(n) for i in rows)}

    def operators(self):
        merged = (", the 1/s merged with the refined approximation's zero at s = 0 into 1/(s + p)"
                  if self.settings.method == "refined" else ", exact integrator first")
        return [f"D^(α−1) sig^γ(e) = I^(1−α) = (1/s)·s^α: {self.settings.describe()}{merged}"]

    def expression(self, ctx, k, mem):
        op = self.settings.build(k["alpha"] - 1, ctx.h, integer_part=-1)
        e = sat(ctx.e, k.get("emax"))
        u = sig(e, k["gamma"], k.get("delta"))
        x_next, y_val = op.step(mem["op"], u)
        y = ca.SX.sym("Ifrac_sig_e", ctx.n)
        ctx.add_signal("Ifrac_sig_e", y, op.derivative(mem["op"], u), y_val)
        return ctx.edot + k["lam1"] * e + k["lam2"] * y, {"op": x_next}

    def latex(self):
        return (r"s = \dot e + \lambda_1 \mathrm{sat}_E(e) + \lambda_2 D^{\alpha-1}"
                r"\left[\mathrm{sig}^{\gamma}_{\delta}(\mathrm{sat}_E(e))\right]")

    def text(self):
        return "s = ė + λ1 sat_E(e) + λ2 D^(α−1)[sig^γ_δ(sat_E(e))]"
