"""afotis-casadi: fractional-order sliding-mode control of quadrotors on CasADi graphs.

The public design API (stable; ``derivations/10_your_own_controller.md``) is importable from here:
:class:`Surface`, :class:`ReachingLaw`, :class:`AdaptiveGain`, :class:`GainSpec`, :class:`Design`,
:class:`CascadeController`, :class:`OperatorSettings`, :func:`sig`, the domain shorthands ``POSITIVE`` and
``UNIT_OPEN``, and the named results :class:`SymbolicLaw`, :class:`LawTerms`, :class:`Binding` and
:class:`ControllerStep` (tuples, so the older unpacking still works); a surface's
``expression(ctx, k, mem)`` receives a context whose public members are ``ctx.e``, ``ctx.edot``, ``ctx.t``,
``ctx.n``, ``ctx.h`` and ``ctx.fractional(order, signal)``. Everything else is internal.
"""
__version__ = "0.1.0"

_PUBLIC = {"Surface": "design.surfaces", "sig": "design.surfaces", "ReachingLaw": "design.reaching",
           "AdaptiveGain": "design.adaptation", "GainSpec": "design.gains", "POSITIVE": "design.gains",
           "UNIT_OPEN": "design.gains", "Design": "design.declaration", "CascadeController": "control.cascade",
           "OperatorSettings": "operators.fractional", "SymbolicLaw": "design.declaration",
           "LawTerms": "design.declaration", "Binding": "design.declaration", "ControllerStep": "control.cascade"}
__all__ = sorted(_PUBLIC)


def __getattr__(name):
    # lazy, so `afotis --help` and `import afotis_casadi` do not import CasADi
    if name in _PUBLIC:
        import importlib
        return getattr(importlib.import_module(f".{_PUBLIC[name]}", __name__), name)
    raise AttributeError(f"module 'afotis_casadi' has no attribute {name!r}")
