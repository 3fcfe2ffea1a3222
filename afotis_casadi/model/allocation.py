"""Control allocation with priority (derivations/01, "Allocation"): a demanded wrench to rotor thrusts the rotors
can give.

A wrench ``w = [T, τx, τy, τz]`` asks for rotor thrusts ``f = F⁻¹ w`` (:meth:`QuadParams.force_mixer`), and each
rotor gives only ``fᵢ ∈ [f_min, f_max]``. When ``F⁻¹ w`` leaves that box, something must be given up, and a
flight stack decides what in a fixed order (PX4's desaturation, the Crazyflie's power-distribution cap). Here:

1. **roll and pitch** first: their differential thrusts ``r = F⁻¹[:, 1:3] [τx, τy]`` (``±r1`` on rotors 1 and 3,
   ``±r2`` on 2 and 4: opposite rotors) are scaled by ``σ = min(1, (f_max − f_min) / (2 max(|r1|, |r2|)))`` —
   the torque's direction kept, its size cut only when no collective thrust could hold it;
2. **collective thrust** next: the thrust nearest the demand at which every rotor can stay in range with some
   yaw moment — with ``c = F⁻¹[:, 0]`` (equal shares) and a rotor of each spin bounding it,
   ``T' = clip(T, (2 f_min + |r1| + |r2|)/(2c), (2 f_max − |r1| − |r2|)/(2c))``;
3. **yaw** last: ``τz' = clip(τz, lo, hi)``, the interval of yaw moments that keep every rotor in range on top of
   steps 1–2 (it holds 0, so the clip never fails).

Each step is a closed form (min, max, one division), so the allocation is branch-free SX: the same in the
simulator, the NLP's gradients and the generated C. A wrench the rotors can give passes unchanged, bit for bit.
A vehicle without a rotor range (derivations/01's ideal actuator) keeps the box limits ``0 ≤ T ≤ U1_max``,
``|τ| ≤ τ_max``.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from ..errors import ParameterError
from .params import QuadParams


class Allocation(NamedTuple):
    """:func:`allocate`: what the rotors deliver for a demanded wrench (a tuple in this order)."""
    wrench: Any     #: the delivered ``[T, τx, τy, τz]``
    thrusts: Any    #: the rotor thrusts ``f`` (N); ``None`` for an ideal actuator
    at_limit: Any   #: per rotor (or per axis of an ideal actuator): 1 where a bound is reached, else 0


def box(w, params: QuadParams) -> Allocation:
    """The box limits of an ideal actuator: ``T ∈ [0, U1_max]``, ``|τ| ≤ τ_max`` per axis."""
    w = ca.SX(w)
    lo = ca.DM([0.0, -params.lim.U2_max, -params.lim.U3_max, -params.lim.U4_max])
    hi = ca.DM(params.u_max())
    out = ca.fmin(ca.fmax(w, lo), hi)
    return Allocation(out, None, ca.logic_or(w < lo, w > hi))


def allocate(w, params: QuadParams) -> Allocation:
    """Rotor thrusts for the demanded wrench ``w`` with the priority of the module docstring.

    Parameters
    ----------
    w : casadi.SX or array_like
        ``[T, τx, τy, τz]``: collective thrust (N) and body moments (N·m).
    params : QuadParams
        The vehicle: its rotor geometry, thrust-to-torque ratio and per-rotor thrust range (build-time
        numbers); without a rotor range, :func:`box`.

    Returns
    -------
    Allocation
        The delivered wrench, the rotor thrusts and the rotors at a bound.
    """
    rng = params.rotor_thrust_range
    if rng is None:
        return box(w, params)
    w = ca.SX(w)
    f_lo, f_hi = rng
    inv = np.linalg.inv(params.force_mixer())
    # opposite rotors (1, 3) and (2, 4) share a spin: equal thrust and yaw shares, opposite roll/pitch shares
    ok = np.allclose(inv[:, 0], inv[0, 0]) and np.allclose(np.abs(inv[:, 3]), abs(inv[0, 3])) and \
        np.allclose(inv[2, 1:3], -inv[0, 1:3]) and np.allclose(inv[3, 1:3], -inv[1, 1:3]) and \
        np.allclose(inv[2, 3], inv[0, 3]) and np.allclose(inv[1, 3], -inv[0, 3])
    if not ok:
        raise ParameterError(f"the allocation needs opposite rotors with equal thrust and yaw shares (the + and x "
                             f"layouts); configuration {params.config!r} does not have them")
    c, s = inv[0, 0], abs(inv[0, 3])
    # the differential thrusts of roll and pitch: ±r1 on rotors 1 and 3, ±r2 on 2 and 4
    r1 = inv[0, 1] * w[1] + inv[0, 2] * w[2]
    r2 = inv[1, 1] * w[1] + inv[1, 2] * w[2]
    a, b = ca.fabs(r1), ca.fabs(r2)  # a: the pair whose yaw share is inv[0, 3]'s sign, b: the other
    if inv[0, 3] < 0:
        a, b = b, a
    # 1. roll and pitch: scale them into the rotors' span (exactly 1 within it, no 1/0 slope for AD)
    sigma = (f_hi - f_lo) / ca.fmax(2 * ca.fmax(a, b), f_hi - f_lo)
    tau_rp = sigma * w[1:3]
    a, b, r1, r2 = sigma * a, sigma * b, sigma * r1, sigma * r2
    # 2. collective thrust: the nearest at which every rotor stays in range with *some* yaw moment (the range
    # of a yaw moment of 0 is narrower: a feasible demand would lose thrust to keep a yaw it never asked to
    # give up); a rotor of each spin bound it, 2 f_min ≤ 2 c T + r_A + r_B ≤ 2 f_max, worst at ±(a + b)
    per_c = 1 / (2 * c)  # multiplications by reciprocals: no division by a constant on the MCU
    T = ca.fmin(ca.fmax(w[0], (2 * f_lo + a + b) * per_c), (2 * f_hi - a - b) * per_c)
    cT = c * T
    # 3. yaw: the moments every rotor still has room for (a rotor of the first pair gains s τz, of the other
    # loses it)
    hi = ca.fmin(f_hi - cT - a, cT - b - f_lo) * (1 / s)
    lo = ca.fmax(f_lo - cT + a, cT + b - f_hi) * (1 / s)
    tau_z = ca.fmin(ca.fmax(w[3], lo), hi)
    yaw = [float(np.sign(inv[i, 3]) * s) * tau_z for i in range(4)]
    f = ca.vertcat(cT + r1 + yaw[0], cT + r2 + yaw[1], cT - r1 + yaw[2], cT - r2 + yaw[3])
    tol = 1e-9 * f_hi
    at_limit = ca.logic_or(f <= f_lo + tol, f >= f_hi - tol)
    return Allocation(ca.vertcat(T, tau_rp, tau_z), f, at_limit)


def allocation_function(params: QuadParams) -> ca.Function:
    """:func:`allocate` as a CasADi Function ``w → (w_delivered, f, at_limit)`` (for inspection and tests)."""
    w = ca.SX.sym("w", 4)
    a = allocate(w, params)
    f = a.thrusts if a.thrusts is not None else ca.SX.zeros(4)
    return ca.Function("allocate", [w], [a.wrench, f, ca.densify(ca.SX(a.at_limit))], ["w"],
                       ["w_delivered", "thrusts", "at_limit"])
