"""Rotor actuators of derivations/01: per-rotor first-order motors, rotor-speed limits, mixing per configuration.

The mixer (the vehicle's firmware) turns a commanded ``U`` into rotor-speed commands with the *nominal*
coefficients, ``Ωᵢ,cmd = clip(√max(0, (M⁻¹U)ᵢ), Ω_min, Ω_max)``; each motor follows
``Ω̇ᵢ = (Ωᵢ,cmd − Ωᵢ)/τ_m``; the *true* rotor coefficients turn the actual speeds into the applied thrust and
torques, ``U_act = M Ω²``, and ``Ω̄r = Σ sᵢ Ωᵢ`` enters the gyroscopic term.

Discretisation: with ``Ω_cmd`` held over a step ``h`` the motor ODE is solved exactly,
``Ω(s) = c + a e^{−s/τ}`` (``c = Ω_cmd``, ``a = Ωₖ − c``), and the plant step uses the step-averaged
``mean Ω² = c² + 2ca φ₁ + a² φ₂`` and ``mean Ω = c + a φ₁`` with ``φ₁ = (1 − e^{−r})/r``,
``φ₂ = (1 − e^{−2r})/(2r)``, ``r = h/τ``. So the impulse the rotors deliver over a step is exact, the
update is stable for every ``τ ≥ 0``, and as ``τ → 0`` (φ₁, φ₂ → 0) the plant tends to derivations/01's ideal
actuator with the rotor-speed clip as the only difference.

Real rotors add to derivations/01's model (each optional, each a vehicle field): a spin-down time constant
``tau_down`` other than the spin-up one, and linear terms of the thrust and torque curves,
``f(Ω) = b Ω² + b1 Ω`` and ``Q(Ω) = d Ω² + d1 Ω``; the step-averaged ``mean Ω`` carries the linear terms exactly.
"""
from __future__ import annotations

import math

import casadi as ca

from . import plant
from .params import QuadParams


def motor_constants(h: float, tau: float):
    """``(e^{−h/τ}, φ₁, φ₂)`` of the exact motor step (module docstring); ``τ = 0`` gives ``(0, 0, 0)``."""
    if tau == 0:
        return 0.0, 0.0, 0.0
    r = h / tau
    e1 = math.exp(-r)
    phi1 = -math.expm1(-r) / r
    phi2 = -math.expm1(-2 * r) / (2 * r)
    return e1, phi1, phi2


def motor_command(U, p_nom, params: QuadParams):
    """Rotor-speed commands ``Ω_cmd`` (rad/s) of the mixer for a commanded ``U``, clipped to the range.

    The mixer inverts the quadratic law (``Ωᵢ² = (M⁻¹U)ᵢ``); with a linear thrust term ``b1`` it asks each rotor
    for the thrust ``fᵢ = b Ωᵢ²`` that law gives and solves ``b Ω² + b1 Ω = fᵢ`` (the root
    ``2fᵢ/(b1 + √(b1² + 4 b fᵢ))``, exact at ``fᵢ = 0``)."""
    wsq = plant.inverse_mixing_squared(U, p_nom, params.config)
    if params.b1 == 0:
        _, omega = plant.rotor_speeds(wsq)
    else:
        b = plant.unpack(p_nom)["b"]
        f = b * ca.fmax(wsq, 0)
        omega = 2 * f / (params.b1 + ca.sqrt(params.b1 ** 2 + 4 * b * f))
    hi = params.omega_max if params.omega_max is not None else math.inf
    return ca.fmin(ca.fmax(omega, params.omega_min), hi)


def motor_step(omega, omega_cmd, h: float, tau: float, tau_down: float | None = None):
    """Exact motor step: ``(Ω_next, mean Ω, mean Ω²)`` over ``h`` with ``Ω_cmd`` held.

    ``tau_down`` (``None``: ``tau``) is the time constant of a rotor slowing down; a rotor's speed moves
    monotonically towards ``Ω_cmd`` over the step, so choosing the constant by the sign of ``Ω_cmd − Ω`` at
    its start keeps the step exact."""
    e1, phi1, phi2 = motor_constants(h, tau)
    if tau_down is not None and tau_down != tau:
        slower = omega_cmd < omega
        d1, dphi1, dphi2 = motor_constants(h, tau_down)
        e1, phi1, phi2 = (ca.if_else(slower, dn, up) for dn, up in ((d1, e1), (dphi1, phi1), (dphi2, phi2)))
    a = omega - omega_cmd
    omega_next = omega_cmd + e1 * a
    mean = omega_cmd + phi1 * a
    mean_sq = omega_cmd ** 2 + 2 * phi1 * omega_cmd * a + phi2 * a ** 2
    return omega_next, mean, mean_sq


def rotor_wrench(omega_sq, omega, p_true, params: QuadParams):
    """The wrench ``U`` of rotors at mean speeds ``omega`` and mean squared speeds ``omega_sq``: derivations/01's
    quadratic law with the true ``b``, ``d``, plus the curves' linear terms ``b1 Ω``, ``d1 Ω`` when set."""
    U = plant.mixing(omega_sq, p_true, params.config)
    if params.b1 == 0 and params.d1 == 0:
        return U
    return U + plant.mixing(omega, p_true, params.config, b=params.b1, d=params.d1)

