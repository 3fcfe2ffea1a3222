"""Control allocation with priority (derivations/01, "Allocation"): a demanded wrench to rotor thrusts the rotors
can give.

A wrench ``w = [T, τx, τy, τz]`` asks for rotor thrusts ``f = F⁻¹ w`` (:meth:`QuadParams.force_mixer`), and each
rotor gives only ``fᵢ ∈ [f_min, f_max]``. When ``F⁻¹ w`` leaves that box, something must be given up, and a
flight stack decides what in a fixed order (PX4's desaturation, the Crazyflie's power-distribution cap). Here:

1. **roll and pitch** first: their differential thrusts ``r = F⁻¹[:, 1:3] [τx, τy]`` are scaled by
   ``σ = min(1, (f_max − f_min) / (max r − min r))`` — the torque's direction kept, its size cut only when no
   collective thrust could hold it;
2. **collective thrust** next: the thrust nearest the demand at which every rotor can stay in range with some
   yaw moment — with ``c = F⁻¹[:, 0]`` (equal shares) and rotors ``A``, ``B`` spinning either way,
   ``T' = clip(T, max_{A,B} (2 f_min − r_A − r_B)/(2c), min_{A,B} (2 f_max − r_A − r_B)/(2c))``;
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


def _max(v):
    out = v[0]
    for i in range(1, v.numel()):
        out = ca.fmax(out, v[i])
    return out


def _min(v):
    out = v[0]
    for i in range(1, v.numel()):
        out = ca.fmin(out, v[i])
    return out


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
    if not (np.allclose(inv[:, 0], inv[0, 0]) and np.allclose(np.abs(inv[:, 3]), abs(inv[0, 3]))):
        raise ParameterError(f"the allocation needs rotors with equal thrust and yaw shares (the + and x "
                             f"layouts); configuration {params.config!r} does not have them")
    c, A_rp, c_y = ca.DM(inv[:, 0]), ca.DM(inv[:, 1:3]), ca.DM(inv[:, 3])
    # 1. roll and pitch: scale their differential thrusts into the rotors' span
    r = ca.mtimes(A_rp, w[1:3])
    span = _max(r) - _min(r)
    sigma = (f_hi - f_lo) / ca.fmax(span, f_hi - f_lo)  # exactly 1 within the span, no 1/0 slope for AD
    tau_rp = sigma * w[1:3]
    r = sigma * r
    # 2. collective thrust: the nearest thrust at which every rotor stays in range with *some* yaw moment (the
    # range of a yaw moment of 0 is narrower: a feasible demand would lose thrust to keep a yaw it never asked
    # to give up). With equal thrust shares c and yaw shares ±s (the + and x layouts), a rotor spun one way
    # (A) and one spun the other (B) bound it: 2 f_min ≤ 2 c T + r_A + r_B ≤ 2 f_max.
    A, B = [i for i in range(4) if inv[i, 3] > 0], [i for i in range(4) if inv[i, 3] < 0]
    pairs = [r[i] + r[j] for i in A for j in B]
    per_c = 1 / (2 * inv[0, 0])  # multiplications by reciprocals: no division by a constant on the MCU
    t_lo = _max(ca.vertcat(*[(2 * f_lo - q) * per_c for q in pairs]))
    t_hi = _min(ca.vertcat(*[(2 * f_hi - q) * per_c for q in pairs]))
    T = ca.fmin(ca.fmax(w[0], t_lo), t_hi)
    base = c * T + r
    # 3. yaw: the moments every rotor still has room for
    caps, floors = [], []
    for i, ci in enumerate(inv[:, 3]):  # per rotor: room up and down, in yaw moment (its sign decides which)
        up, down = (f_hi - base[i]) * (1 / ci), (f_lo - base[i]) * (1 / ci)
        caps.append(up if ci > 0 else down)
        floors.append(down if ci > 0 else up)
    tau_z = ca.fmin(ca.fmax(w[3], _max(ca.vertcat(*floors))), _min(ca.vertcat(*caps)))
    f = base + c_y * tau_z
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
