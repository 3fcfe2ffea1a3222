"""Anti-windup by conditional integration (derivations/01, "Anti-windup").

When a channel's demand ``u`` is not delivered (the allocation or a tilt or thrust limit cut it to ``v``), every
state that integrates — a fractional or terminal integral's realisation, the adaptive gain k̂ — would go on
integrating an error the actuators cannot remove, and the law overshoots when the limit lets go. Each such
memory entry ``m_j`` is therefore held over a step when its update would push the demand further past what was
delivered:

    ``m_j⁺ = m_j``  if  ``(u − v)ᵀ S_j (m_j⁺ − m_j) > 0``,  else its own update,

with ``S_j`` the direction in which ``m_j`` moves the demand. A state the sliding variable depends on (an
integral inside ``s``) acts through the reaching law, which pushes ``u`` against ``s`` (``∂u/∂s < 0`` for every
reaching law, ``g > 0``; its local slope is 0 where a switching term is saturated, so ``∂u/∂m_j`` would miss it):
``S_j = −∂s/∂m_j``. Any other (k̂, the switching gain) acts on ``u`` directly: ``S_j = ∂u/∂m_j``. Both are the
derived law's own Jacobians (CasADi's, of the graph, so a user's design gets them without writing them down).

Only the states that integrate are held: the exact integrators of a section realisation and the refined
approximation's merged ``1/(s + p)`` (:attr:`~afotis_casadi.operators.base.Operator.integrating_states`), and
k̂. The realisation's faster sections are filters, not integrators: held, they jump back towards their input
when released, and the demand with them (measured: S1's yaw moment chattered at 1.9 /s instead of 0.13).

A channel that is not cut has ``u − v = 0`` exactly, so unsaturated flight is bit for bit the law without
anti-windup; an update that moves the demand back inside the limits goes on (the state unwinds at once).
Conditional integration rather than back-calculation: it needs no tracking gain per state, where a realisation
has several with different time constants.
"""
from __future__ import annotations

import casadi as ca

from ..errors import ParameterError


def hold_integrators(u, current: dict, updates: dict, integrating: dict, excess, s=None):
    """``updates`` with each integrating entry held where it winds up (module docstring).

    Parameters
    ----------
    u : casadi.SX
        The loop's demand, one entry per channel, an expression of ``current``'s symbols.
    current : dict
        Memory name → the symbols of its value at this step.
    updates : dict
        Memory name → its next value.
    integrating : dict
        Memory name → the indices of its entries that integrate
        (:meth:`~afotis_casadi.design.declaration.Design.integrating`).
    excess : casadi.SX
        ``u − v``, the demand not delivered, per channel (0 where nothing was cut).
    s : casadi.SX, optional
        The sliding variable: a memory ``s`` depends on acts on ``u`` through it (module docstring).

    Returns
    -------
    updates : dict
        The updates, the integrating entries conditional.
    held : casadi.SX
        The number of entries held this step (0 in unsaturated flight).
    """
    out = dict(updates)
    held_count = ca.SX(0)
    for name, index in integrating.items():
        if not index:
            continue
        cur, nxt = current[name], updates[name]
        if not cur.is_valid_input():
            raise ParameterError(f"anti-windup needs the memory {name!r} as symbols (the step's memory input)")
        index = list(index)
        c, x = cur[index], nxt[index]
        if s is not None and ca.depends_on(s, c):
            effect = -ca.jacobian(s, c)  # u falls where s rises: −∂u/∂s > 0, whatever the reaching law
        else:
            effect = ca.jacobian(u, c)
        push = ca.mtimes(effect.T, excess) * (x - c)
        hold = push > 0
        held = ca.SX(nxt)
        held[index] = ca.if_else(hold, c, x)
        out[name] = held
        held_count += ca.sum1(hold)
    return out, held_count
