"""The yaw command shaper (derivations/01, "Yaw command shaper"): a jump of ψ_d flown as fast as the yaw moment
allows.

A waypoint planner's yaw step is a jump; the attitude law's sliding surface then meets an error it can only
close at its own exponential rate, with the moment saturated on the way (a 90° step took 0.59–0.83 rad·s of
ψ IAE on every preset, 2.5–3.5× the time-optimal 0.24 on the Crazyflie). The shaper gives the law a
reference it can follow instead: ``(ψ_f, ψ̇_f)`` tracks ``(ψ_d, ψ̇_d)`` with Han's discrete time-optimal
synthesis ``fhan`` on the error ``(ψ_f − ψ_d, ψ̇_f − ψ̇_d)`` and the acceleration bound ``r = κ U4_max / I_z``
(``κ`` the share of the yaw authority it plans with, the gain ``yaw_shaper``):

    ``ψ̈_f = ψ̈_d + fhan(ψ_f − ψ_d, ψ̇_f − ψ̇_d, r, h)``,  ``ψ_f⁺ = ψ_f + h ψ̇_f``,  ``ψ̇_f⁺ = ψ̇_f + h ψ̈_f``.

``fhan`` (Han 2009, "From PID to active disturbance rejection control", eq. 14) is the bang-bang law of the
double integrator in discrete time: it reaches the target in the fewest steps with ``|ψ̈_f − ψ̈_d| ≤ r``, with
no overshoot. On a smooth reference the error stays at the discretisation's O(h²); on a jump it is bang-bang
at ``κ`` of the authority, and the remaining ``1 − κ`` is the law's margin for the motors' lag and the
disturbances. The record's yaw error stays the error to ``ψ_d`` itself (the jump, not the shaped reference), so
the shaper's lag is counted in the ψ IAE.
"""
from __future__ import annotations

import math

import casadi as ca

#: Han's filter factor h₀ = FILTER_STEPS · h: fhan's linear zone |y| ≤ r h₀² around the target, which keeps it
#: from switching ±r every step while it tracks a moving ψ_d (with h₀ = h the Hummingbird's yaw ramp through
#: 180° chattered at 2.1–3.4 /s); the jump it plans is r h₀² (a few mrad) slower to settle
FILTER_STEPS = 5
#: rad: at the first step a heading farther than this from ψ_d starts the shaper at the heading (a take-off
#: towards another heading is shaped); a nearer one, the attitude noise, starts it at ψ_d (a few mrad there
#: started a bang-bang pulse pair that raised YAW90's torque chattering by a fifth)
START_BAND = 0.05


def fhan(x1, x2, r, h):
    """Han's time-optimal synthesis of ``ẍ = u``, ``|u| ≤ r``, sampled at ``h``: the acceleration that drives
    ``(x1, x2)`` to ``(0, 0)`` fastest (module docstring).

    Parameters
    ----------
    x1, x2 : casadi.SX
        Position and rate errors.
    r : float or casadi.SX
        The acceleration bound (> 0).
    h : float
        The step (s).

    Returns
    -------
    casadi.SX
        ``u`` with ``|u| ≤ r``.
    """
    d = r * h
    d0 = h * d
    y = x1 + h * x2
    a0 = ca.sqrt(d * d + 8 * r * ca.fabs(y))
    a = ca.if_else(ca.fabs(y) > d0, x2 + (a0 - d) / 2 * ca.sign(y), x2 + y / h)
    return ca.if_else(ca.fabs(a) <= d, -r * a / d, -r * ca.sign(a))


def yaw_reference(mem, psi_d, dpsi_d, ddpsi_d, r, h, lag=0.0, start=None):
    """The shaped yaw reference and the shaper's next memory.

    Parameters
    ----------
    mem : casadi.SX
        ``(ψ_f, ψ̇_f, started, ψ_L)``; ``started = 0`` (the first step) starts the shaper at ``start``.
    psi_d, dpsi_d, ddpsi_d : casadi.SX
        The reference and its derivatives.
    r : casadi.SX
        The acceleration bound (rad/s²).
    h : float
        The control period (s).
    start : (casadi.SX, casadi.SX), optional
        ``(ψ, ψ̇)`` of the vehicle: where the shaper starts when the heading is more than :data:`START_BAND` from
        ``ψ_d`` at the first step (a take-off towards another heading is shaped too). Default, and nearer: at
        ``(ψ_d, ψ̇_d)``.
    lag : float
        The rotors' time constant τ (s): the law tracks the shaped path through a first-order lag,
        ``ψ̇_L = (ψ_f − ψ_L)/τ`` (monotone, so still without overshoot), with the unlagged plan's ``ψ̈_f`` fed
        forward — the moment ``I_z ψ̈_f``, lagged by the rotors, is ``I_z ψ̈_L``, the one that flies ``ψ_L``;
        0: none.

    Returns
    -------
    (psi, dpsi, ddpsi, mem_next) : the reference the law tracks and the next memory.
    """
    started = mem[2] > 0.5
    psi0, dpsi0 = psi_d, dpsi_d
    if start is not None:  # a heading within START_BAND of ψ_d is sensor noise: start at the reference
        far = ca.fabs(start[0] - psi_d) > START_BAND
        psi0, dpsi0 = ca.if_else(far, start[0], psi_d), ca.if_else(far, start[1], dpsi_d)
    psi = ca.if_else(started, mem[0], psi0)
    dpsi = ca.if_else(started, mem[1], dpsi0)
    ddpsi = ddpsi_d + fhan(psi - psi_d, dpsi - dpsi_d, r, FILTER_STEPS * h)
    nxt = [psi + h * dpsi, dpsi + h * ddpsi, ca.SX(1.0)]
    if not lag:
        return psi, dpsi, ddpsi, ca.vertcat(*nxt, mem[3])
    psi_l = ca.if_else(started, mem[3], psi0)
    dpsi_l = (psi - psi_l) * (1 / lag)
    # the acceleration fed forward stays the unlagged plan's: a moment demand of I_z ψ̈_f, lagged by the rotors,
    # is I_z ψ̈_L, the moment that flies the lagged path
    return psi_l, dpsi_l, ddpsi, ca.vertcat(*nxt, psi_l + -math.expm1(-h / lag) * (psi - psi_l))  # exact step
