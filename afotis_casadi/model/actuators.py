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
    """Rotor-speed commands ``Ω_cmd`` (rad/s) of the mixer for a commanded ``U``, clipped to the range."""
    _, omega = plant.rotor_speeds(plant.inverse_mixing_squared(U, p_nom, params.config))
    hi = params.omega_max if params.omega_max is not None else math.inf
    return ca.fmin(ca.fmax(omega, params.omega_min), hi)


def motor_step(omega, omega_cmd, h: float, tau: float):
    """Exact motor step: ``(Ω_next, mean Ω, mean Ω²)`` over ``h`` with ``Ω_cmd`` held."""
    e1, phi1, phi2 = motor_constants(h, tau)
    a = omega - omega_cmd
    omega_next = omega_cmd + e1 * a
    mean = omega_cmd + phi1 * a
    mean_sq = omega_cmd ** 2 + 2 * phi1 * omega_cmd * a + phi2 * a ** 2
    return omega_next, mean, mean_sq

