"""A controller's declaration for one loop: a surface, a reaching law and an adaptive gain (:class:`Design`),
turned into a law by the derivation engine (:func:`afotis_casadi.design.derive.derive`), and the named results
it returns (:class:`SymbolicLaw`, :class:`LawTerms`) from what the cascade binds (:class:`Binding`)."""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import casadi as ca

from ..errors import ParameterError
from ..model.names import ATTITUDE, CHANNELS, LOOP_SUFFIX, POSITION  # noqa: F401 (re-exported)
from ..operators.fractional import OperatorSettings
from .adaptation import AdaptiveGain
from .channel import ChannelContext
from .derive import derive
from .reaching import ReachingLaw
from .surfaces import Surface


class SymbolicLaw(NamedTuple):
    """:meth:`Design.symbolic_law`: the derived law in its own symbolic context (a tuple in this order)."""
    law: Any        #: :class:`~afotis_casadi.design.derive.DerivedLaw` (``u``, ``s``, ``sdot``, …)
    ctx: Any        #: the :class:`~afotis_casadi.design.channel.ChannelContext` of its symbols
    memory: dict    #: memory name → SX symbol
    updates: dict   #: memory name → its next value
    signals: dict   #: recorded signal name → SX (``s``, operator outputs, ``khat``)


class LawTerms(NamedTuple):
    """:meth:`Design.law`: the law with the cascade's expressions bound (a tuple in this order)."""
    u: Any          #: the control, one entry per channel
    updates: dict   #: memory name → next value
    signals: dict   #: signal name → expression


@dataclasses.dataclass(frozen=True)
class Binding:
    """What the cascade binds to a design's symbols, per channel of a loop: errors ``e``, ``edot``, time
    ``t``, the drift ``f`` and input gain ``g`` of ``ë = f + g u − q̈_d``, the reference acceleration
    ``qdd_d``, the loop's channel ``names`` and the adaptation cap ``khat_max`` (``None``: uncapped)."""
    e: Any
    edot: Any
    t: Any
    f: Any
    g: Any
    qdd_d: Any
    names: tuple
    khat_max: Any = None

    @classmethod
    def of(cls, bind):
        """A :class:`Binding` from itself or from a mapping of the same names."""
        if isinstance(bind, cls):
            return bind
        try:
            return cls(**bind)
        except TypeError as exc:
            raise ParameterError(f"a binding needs e, edot, t, f, g, qdd_d, names (and khat_max): {exc}") from None


@dataclasses.dataclass
class Design:
    """Declaration of one loop's law: a surface, a reaching law and optionally an adaptive switching gain.

    The law is derived once per build by :func:`afotis_casadi.design.derive.derive`; a declaration the engine
    cannot turn into a law (e.g. a surface without ``ė``) is refused when the Design is created.
    ``settings`` realise the operators a surface asks for with ``ctx.fractional`` (the built-in surfaces
    carry their own).
    """
    surface: Surface
    reaching: ReachingLaw
    adaptation: AdaptiveGain | None = None
    settings: OperatorSettings = OperatorSettings()

    def __post_init__(self):
        if not isinstance(self.surface, Surface):
            raise ParameterError(f"Design: surface must be a Surface, got {type(self.surface).__name__}")
        if not isinstance(self.reaching, ReachingLaw):
            raise ParameterError(f"Design: reaching must be a ReachingLaw, got {type(self.reaching).__name__}")
        if self.adaptation is not None and not isinstance(self.adaptation, AdaptiveGain):
            raise ParameterError(f"Design: adaptation must be an AdaptiveGain or None, got "
                                 f"{type(self.adaptation).__name__}")
        if (self.adaptation is not None) != self.reaching.adaptive:
            raise ParameterError("an adaptive gain needs ReachingLaw(adaptive=True), and vice versa")
        names = [g.name for g in self.gain_specs()]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ParameterError(f"Design: gain {dup[0]!r} is declared twice (surface, reaching law, adaptation)")
        self._ctx_memory = []
        # refuse non-derivable declarations before any simulation, and learn the memory ctx.fractional needs
        _, ctx, _, _, _ = self.symbolic_law(("c",))
        self._ctx_memory = [(name, n_state) for name, _, n_state, _ in ctx.memory]
        self._ctx_integrating = tuple(ctx.integrating)

    def integrating(self, n) -> dict:
        """``{memory name: element indices}`` of the memory that integrates the error for ``n`` channels: the
        surface's own (:meth:`Surface.integrating`), the integrating states of the context's operators of
        negative order, and k̂ — what anti-windup holds while the channel is saturated
        (:mod:`afotis_casadi.control.windup`)."""
        out = dict(self.surface.integrating(n))
        for name, per, rows in getattr(self, "_ctx_integrating", ()):
            out[name] = tuple(c * per + i for c in range(n) for i in rows)
        if self.adaptation:
            out["khat"] = tuple(range(n))
        return out

    def gain_specs(self):
        """The design's :class:`~afotis_casadi.design.gains.GainSpec` s: the surface's, the reaching law's, then the
        adaptation's."""
        specs = tuple(self.surface.gains) + tuple(self.reaching.gains)
        return specs + (tuple(self.adaptation.gains) if self.adaptation else ())

    def memory(self, n):
        """``[(name, size, initial value)]`` of the memory the design keeps for ``n`` channels: the surface's,
        the context's fractional operators', then the adaptation's."""
        auto = [(name, n_state * n, 0.0) for name, n_state in getattr(self, "_ctx_memory", [])]
        return self.surface.memory(n) + auto + (self.adaptation.memory(n) if self.adaptation else [])

    def symbolic_law(self, names, gains=None, h=1e-3, opaque=False, khat_max=None):
        """Derive the law in a fresh symbolic context (symbols ``e, ė, t, f, g, q̈_d`` per channel).

        Parameters
        ----------
        names : tuple of str
            The loop's channels (``("x", "y", "z")``, ...).
        gains : dict, optional
            Gain name → expression; default fresh symbols named after the gains.
        h : float
            The control period the operators are realised at (s).
        opaque : bool
            Keep operator outputs as opaque symbols (for display).
        khat_max : optional
            The adaptation's cap, per channel (``None``: uncapped).

        Returns
        -------
        SymbolicLaw
            ``(law, ctx, memory, updates, signals)``; operator outputs and other context signals are still symbols
            in ``law`` (see :meth:`ChannelContext.bind_signals`).
        """
        ctx = ChannelContext.symbolic(names, h=h, opaque=opaque, settings=self.settings)
        k = gains if gains is not None else {g.name: ca.SX.sym(g.name) for g in self.gain_specs()}
        declared = self.surface.memory(ctx.n) + (self.adaptation.memory(ctx.n) if self.adaptation else [])
        mem = {name: ca.SX.sym(name, size) for name, size, _ in declared}
        s, updates = self.surface.expression(ctx, k, mem)
        for name, x, _, x_next in ctx.memory:  # operators of ctx.fractional
            if name in mem:
                raise ParameterError(f"ctx.fractional name {name!r} clashes with the surface's memory {name!r}")
            mem[name], updates[name] = x, x_next
        khat = mem["khat"] if self.adaptation else None
        law = derive(ctx, s, self.reaching.rate(s, k, khat))
        signals = {"s": s}
        signals.update({name: sym for name, sym, _, _ in ctx.signals})  # operator outputs, σ(0)
        if self.adaptation:
            updates["khat"] = self.adaptation.update(khat, s, k, h, khat_max)
            signals["khat"] = khat
        return SymbolicLaw(law, ctx, mem, updates, signals)

    def law(self, bind, k, mem, h):
        """The law with the cascade's expressions bound to the symbols.

        Parameters
        ----------
        bind : Binding
            What the cascade binds (or a mapping of its names).
        k : dict
            Gain name → expression.
        mem : dict
            Memory name → the controller-memory slice.
        h : float
            The control period (s).

        Returns
        -------
        LawTerms
            ``(u, updates, signals)``.
        """
        bind = Binding.of(bind)
        law, ctx, mem_sym, updates, signals = self.symbolic_law(bind.names, k, h, khat_max=bind.khat_max)
        exprs = ctx.bind_signals([law.u] + [updates[n] for n in mem_sym] + list(signals.values()))
        src = [ctx.e, ctx.edot, ctx.t, ctx.f, ctx.g, ctx.qdd_d] + [mem_sym[n] for n in mem_sym]
        dst = [ca.densify(ca.SX(getattr(bind, n))) for n in ("e", "edot", "t", "f", "g", "qdd_d")] + \
            [mem[n] for n in mem_sym]
        out = ca.substitute(exprs, src, dst)
        upd = dict(zip(mem_sym, out[1:1 + len(mem_sym)]))
        sig = dict(zip(signals, out[1 + len(mem_sym):]))
        return LawTerms(out[0], upd, sig)
