"""Channel context: the symbols a sliding-mode design is written in (SPEC §4 preamble).

A channel obeys ``q̈ = f + g u + Δ``; with ``e = q − q_d`` the design sees ``e``, ``ė``, ``t``, the
reference acceleration ``q̈_d`` and, for each internal signal ``y`` (operator outputs, adaptive gains), the
rule for ``ẏ``. The derivation engine differentiates a surface along exactly these rules, so a new block
(e.g. a fractional operator) only has to register its output and derivative with :meth:`add_signal`.

All quantities may be vectors (the three channels of a loop); operations are elementwise.
"""
from __future__ import annotations

import dataclasses

import casadi as ca


@dataclasses.dataclass
class ChannelContext:
    """Symbols of one loop (``n`` channels) as CasADi SX column vectors.

    Attributes
    ----------
    e, edot : tracking error and its derivative (plant state minus reference).
    t : time (scalar).
    u : the loop's inputs, the unknowns of the equivalent control.
    f, g : drift and input gain, ``ë = f + g u − q̈_d`` (elementwise ``g``).
    qdd_d : reference acceleration.
    names : channel names (``x, y, z`` or ``phi, theta, psi``).
    """
    e: ca.SX
    edot: ca.SX
    t: ca.SX
    u: ca.SX
    f: ca.SX
    g: ca.SX
    qdd_d: ca.SX
    names: tuple
    h: float = 1e-3
    opaque: bool = False
    signals: list = dataclasses.field(default_factory=list)
    rules: dict = dataclasses.field(default_factory=dict)

    @property
    def n(self):
        return self.e.numel()

    @property
    def eddot(self):
        """``ë`` along the nominal channel dynamics (the unknown Δ is what switching handles)."""
        return self.f + self.g * self.u - self.qdd_d

    def add_signal(self, name, symbol, derivative, value):
        """Register an internal signal: a symbol, its time derivative and the value it stands for.

        During derivation the signal is the independent symbol ``y`` with ``ẏ = derivative`` (an operator's
        derivation rule, SPEC §3; zero for a constant such as FOGSMC's σ(0)); when the law is assembled
        ``y`` is replaced by ``value`` (the realised operator output, the captured σ(0), …). Values may refer
        to signals registered earlier. In an ``opaque`` context (for display) the derivative is a fresh
        symbol ``d_<name>`` and the rule is kept in :attr:`rules`.
        """
        if self.opaque and not ca.SX(derivative).is_constant():
            d_sym = ca.SX.sym(f"d_{name}", symbol.numel())
            self.rules[name] = (d_sym, derivative)
            derivative = d_sym
        self.signals.append((name, symbol, derivative, value))

    def time_derivative_rules(self):
        """Pairs ``(symbol, d/dt symbol)`` for the chain rule: e, ė, t and every registered signal."""
        rules = [(self.e, self.edot), (self.edot, self.eddot), (self.t, ca.SX(1))]
        return rules + [(sym, der) for _, sym, der, _ in self.signals]

    def bind_signals(self, exprs):
        """Replace every signal symbol in ``exprs`` by its value (latest first, so values may nest)."""
        exprs = list(exprs)
        for _, sym, _, value in reversed(self.signals):
            exprs = ca.substitute(exprs, [sym], [ca.densify(ca.SX(value))])
        return exprs

    @classmethod
    def symbolic(cls, names, prefix="", h=1e-3, opaque=False):
        """A context of fresh symbols; ``h`` is the control period; ``opaque`` keeps operator derivative
        rules as named symbols (for display)."""
        n = len(names)
        mk = lambda s: ca.SX.sym(f"{prefix}{s}", n)
        return cls(e=mk("e"), edot=mk("edot"), t=ca.SX.sym("t"), u=mk("u"), f=mk("f"), g=mk("g"),
                   qdd_d=mk("qdd_d"), names=tuple(names), h=h, opaque=opaque)
