"""Channel context: the symbols a sliding-mode design is written in (derivations/03–06 preamble).

A channel obeys ``q̈ = f + g u + Δ``; with ``e = q − q_d`` the design sees ``e``, ``ė``, ``t``, the
reference acceleration ``q̈_d`` and, for each internal signal ``y`` (operator outputs, adaptive gains), the
rule for ``ẏ``. The derivation engine differentiates a surface along exactly these rules, so a new block
(e.g. a fractional operator) only has to register its output and derivative with :meth:`add_signal`.

All quantities may be vectors (the three channels of a loop); operations are elementwise.
"""
from __future__ import annotations

import dataclasses
import math

import casadi as ca

from ..errors import ParameterError
from ..operators.fractional import OperatorSettings


def total_derivative(expr, rules):
    """``d/dt expr = Σ ∂expr/∂σ · σ̇`` over the ``(σ, σ̇)`` pairs of ``rules``."""
    out = ca.SX.zeros(expr.shape)
    for sym, der in rules:
        if ca.depends_on(expr, sym):
            out += ca.mtimes(ca.jacobian(expr, sym), der)
    return out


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
    settings: OperatorSettings = OperatorSettings()
    memory: list = dataclasses.field(default_factory=list)
    realisations: dict = dataclasses.field(default_factory=dict)
    #: ``(name, indices within a channel)`` of the integrating states of operators of negative order
    integrating: list = dataclasses.field(default_factory=list)

    @property
    def n(self):
        """The number of channels of the context."""
        return self.e.numel()

    @property
    def eddot(self):
        """``ë`` along the nominal channel dynamics (the unknown Δ is what switching handles)."""
        return self.f + self.g * self.u - self.qdd_d

    def add_signal(self, name, symbol, derivative, value):
        """Register an internal signal: a symbol, its time derivative and the value it stands for.

        During derivation the signal is the independent symbol ``y`` with ``ẏ = derivative`` (an operator's
        derivation rule, derivations/02; zero for a constant such as FOGSMC's σ(0)); when the law is assembled
        ``y`` is replaced by ``value`` (the realised operator output, the captured σ(0), …). Values may refer
        to signals registered earlier. In an ``opaque`` context (for display) the derivative is a fresh
        symbol ``d_<name>`` and the rule is kept in :attr:`rules`.
        """
        if self.opaque and not ca.SX(derivative).is_constant():
            d_sym = ca.SX.sym(f"d_{name}", symbol.numel())
            self.rules[name] = (d_sym, derivative)
            derivative = d_sym
        self.signals.append((name, symbol, derivative, value))

    def fractional(self, order, signal, name=None, integer_part=None):
        """``y = D^order[signal]`` realised with the context's operator settings (derivations/02), ready to use in a
        surface: the operator's state becomes controller memory and its derivation rule is registered, so the
        engine differentiates ``y`` without the surface knowing how the operator is realised.

        Parameters
        ----------
        order : a number, or an expression of the gains (e.g. ``k["alpha"] - 1``); negative orders are
            integrals, ``-1`` the exact integrator. Orders above 1 are refused (the rule would need ë).
        signal : an expression of the context's symbols (``e``, ``ė``, ``t``, earlier signals), one entry per
            channel.
        name : the signal's name in records and the memory layout (default ``frac1``, ``frac2``, …).
        integer_part : ``⌊order⌋``; inferred for a numeric order, required for a symbolic one (the
            realisation differs between ``D^α``, ``0 < α < 1``, and ``I^β = D^{−β}``).

        Returns
        -------
        SX : the operator output ``y`` (a context signal; bound to the realised output in the law).
        """
        index = len(self.memory) + 1
        name = name or f"frac{index}"
        if not isinstance(name, str) or not name.isidentifier():
            raise ParameterError(f"ctx.fractional: name must be an identifier, got {name!r}")
        if any(m[0] == name for m in self.memory) or any(sig[0] == name for sig in self.signals):
            raise ParameterError(f"ctx.fractional: the name {name!r} is used twice")
        symbolic = isinstance(order, (ca.SX, ca.MX)) and not ca.SX(order).is_constant()
        if symbolic:
            if integer_part is None:
                raise ParameterError("ctx.fractional: a symbolic order (an expression of gains) needs "
                                     "integer_part=⌊order⌋, e.g. integer_part=-1 for I^(1−α) = D^(α−1)")
        else:
            order = float(ca.DM(order)) if isinstance(order, (ca.SX, ca.MX, ca.DM)) else order
            if isinstance(order, bool) or not isinstance(order, (int, float)) or not math.isfinite(order):
                raise ParameterError(f"ctx.fractional: order must be a finite number or a gain expression, "
                                     f"got {order!r}")
            if not -1 <= order < 1:
                raise ParameterError(f"ctx.fractional: order must lie in [-1, 1), got {order:g} (orders >= 1 "
                                     "would need ë in the derivation rule; use ctx.edot for the first derivative)")
            if integer_part is not None and integer_part != math.floor(order):
                raise ParameterError(f"ctx.fractional: integer_part {integer_part!r} is not ⌊{order:g}⌋")
            integer_part = math.floor(order)
        if isinstance(integer_part, bool) or integer_part not in (-1, 0):
            raise ParameterError(f"ctx.fractional: integer_part must be -1 or 0, got {integer_part!r}")
        signal = ca.densify(ca.SX(signal))
        if signal.shape != (self.n, 1):
            raise ParameterError(f"ctx.fractional: the signal must have one entry per channel ({self.n}), "
                                 f"got shape {signal.shape}")
        op = self.settings.build(order, self.h, integer_part)
        x = ca.SX.sym(f"{name}_state", op.n_state * self.n)
        x_next, y_value = op.step(x, signal)
        udot = total_derivative(signal, self.time_derivative_rules()) if op.needs_udot else None
        y = ca.SX.sym(name, self.n)
        self.add_signal(name, y, op.derivative(x, signal, udot), y_value)
        self.memory.append((name, x, op.n_state, x_next))
        if integer_part == -1 and op.integrating_states:
            self.integrating.append((name, op.n_state, tuple(op.integrating_states)))
        exact = not symbolic and float(order).is_integer()
        self.realisations[name] = (f"D^({order:g}) of {signal}: exact" if exact else
                                   f"D^({order}) of {signal}: {self.settings.describe()}")
        return y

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
    def symbolic(cls, names, prefix="", h=1e-3, opaque=False, settings: OperatorSettings = OperatorSettings()):
        """A context of fresh symbols; ``h`` is the control period; ``opaque`` keeps operator derivative
        rules as named symbols (for display); ``settings`` realise :meth:`fractional`."""
        n = len(names)
        mk = lambda s: ca.SX.sym(f"{prefix}{s}", n)
        return cls(e=mk("e"), edot=mk("edot"), t=ca.SX.sym("t"), u=mk("u"), f=mk("f"), g=mk("g"),
                   qdd_d=mk("qdd_d"), names=tuple(names), h=h, opaque=opaque, settings=settings)
