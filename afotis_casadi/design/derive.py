"""Derivation engine: from a sliding surface to a control law (derivations/03–06, last paragraphs).

``ṡ`` is the total time derivative of the surface along the channel and operator dynamics — the chain rule
over every symbol the context knows a derivative for (``e → ė``, ``ė → f + g u − q̈_d``, ``t → 1``, each
operator output → its derivation rule, derivations/02). The engine then checks that ``ṡ`` is affine in ``u``
(structurally: ``∂ṡ/∂u`` must not depend on ``u`` and must not vanish), solves
``∂ṡ/∂u · u_eq = −ṡ|_{u=0}``, and adds the reaching law: ``∂ṡ/∂u · u = −ṡ|_{u=0} + ṡ_des``.
"""
from __future__ import annotations

import dataclasses

import casadi as ca

from ..errors import ParameterError
from .channel import total_derivative


class DerivationError(ParameterError):
    """The surface cannot yield a control law (not affine in u, or never sees u)."""


@dataclasses.dataclass
class DerivedLaw:
    """Result of :func:`derive`; every field is an SX expression in the context's symbols."""
    s: ca.SX
    sdot: ca.SX          # along the nominal dynamics, u free
    sdot_u0: ca.SX       # ṡ with u = 0
    b: ca.SX             # ∂ṡ/∂u
    u_eq: ca.SX
    u: ca.SX             # u_eq plus the reaching term


def _solve(b, rhs):
    if b.sparsity().is_diag() or b.numel() == 1:
        return rhs / ca.diag(b)
    return ca.solve(b, rhs)


def derive(ctx, s, sdot_desired) -> DerivedLaw:
    """Derive the law that makes ``ṡ = ṡ_des`` for surface ``s`` in context ``ctx``.

    Parameters
    ----------
    ctx : ChannelContext
        The channel's symbols: ``e``, ``ė``, the drift ``f``, the input gain ``g`` and the control ``u`` of
        ``ë = f + g u − q̈_d``, and the fractional operators the surface asked for.
    s : casadi.SX
        The sliding surface.
    sdot_desired : casadi.SX
        The reaching law's ``ṡ_des``.

    Returns
    -------
    DerivedLaw
        ``s``, ``ṡ`` (by the chain rule), the equivalent control and the law ``u``.

    Raises
    ------
    DerivationError
        If ``ṡ`` does not depend on ``u`` (e.g. a surface without ``ė``) or is not affine in ``u``.
    """
    u = ctx.u
    if ca.depends_on(s, u):
        raise DerivationError("a sliding surface must not contain the input u itself (u enters through ë)")
    sdot = total_derivative(s, ctx.time_derivative_rules())
    if not ca.depends_on(sdot, u):
        raise DerivationError("the surface's derivative never sees the input u: a surface must contain ė "
                              "(relative degree one in u)")
    b = ca.jacobian(sdot, u)
    if ca.depends_on(b, u):
        raise DerivationError("ṡ is not affine in u: ∂ṡ/∂u depends on u")
    sdot_u0 = ca.substitute(sdot, u, ca.SX.zeros(u.shape))
    u_eq = _solve(b, -sdot_u0)
    u_law = _solve(b, -sdot_u0 + sdot_desired)
    return DerivedLaw(s=s, sdot=sdot, sdot_u0=sdot_u0, b=b, u_eq=u_eq, u=u_law)
