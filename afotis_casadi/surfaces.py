"""Sliding surfaces (SPEC §4), written in the symbols of a :class:`~afotis_casadi.channel.ChannelContext`.

A surface declares its gains (with domains) and returns ``s`` as an expression; the derivation engine
derives ``ṡ``. Surfaces with memory (fractional operators, SPEC §4.2–4.4) also return their memory
updates.
"""
from __future__ import annotations

import casadi as ca

from .gains import GainSpec, POSITIVE


class Surface:
    """Base class: ``gains`` lists :class:`GainSpec`; :meth:`expression` builds ``s``."""
    gains: tuple = ()
    name = "surface"

    def memory(self, n):
        """Names and initial values of the memory this surface keeps per loop of ``n`` channels."""
        return []

    def expression(self, ctx, k, mem):
        """``(s, memory_updates)`` for context ``ctx``, gains ``k`` (dict of SX) and memory ``mem``."""
        raise NotImplementedError

    def latex(self):
        return ""


class LinearSurface(Surface):
    """Conventional surface ``s = ė + λ e`` (SPEC §4.1)."""
    name = "linear"
    gains = (GainSpec("lam", **POSITIVE, doc="λ, slope of the surface"),)

    def expression(self, ctx, k, mem):
        return ctx.edot + k["lam"] * ctx.e, {}

    def latex(self):
        return r"s = \dot e + \lambda e"
