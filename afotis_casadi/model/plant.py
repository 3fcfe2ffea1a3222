"""Symbolic 6-DOF quadrotor plant (derivations/01).

State ``x = [x, y, z, φ, θ, ψ, ẋ, ẏ, ż, φ̇, θ̇, ψ̇]``, inputs ``U = [U1, U2, U3, U4]``, disturbances
``d ∈ R^6`` entering as accelerations, parameters ``p`` in :data:`afotis_casadi.model.params.PARAM_NAMES` order.
Everything here builds CasADi SX expressions, so the same graphs serve simulation, derivation, tuning and
code generation.
"""
from __future__ import annotations

import casadi as ca

from ..errors import ParameterError
from .names import DIST_NAMES, INPUT_NAMES, STATE_NAMES  # noqa: F401 (re-exported)
from .params import PARAM_NAMES

N_STATE, N_INPUT, N_PARAM = 12, 4, len(PARAM_NAMES)

# Keeps sqrt differentiable at zero rotor speed (value error below 1e-9 rad/s).
_OMEGA_EPS = 1e-9
_SQRT2 = 2 ** 0.5


def unpack(p):
    """Map the parameter vector ``p`` to a dict ``{symbol: element}``."""
    return {name: p[i] for i, name in enumerate(PARAM_NAMES)}


def ground_effect(z, R, smooth: float | None = None):
    """Cheeseman–Bennett thrust factor ``ρ(z) = 1 / (1 − (R/(4z))²)`` (derivations/01).

    Below ``z_c = R/2`` the factor is held at ``ρ(z_c) = 4/3`` (continuous). With ``smooth=k`` the floor
    ``max(z, z_c)`` is replaced by ``z_c + softplus_k(z − z_c)`` for gradient-based tuning.
    """
    zc = R / 2
    if smooth:
        zz = zc + ca.log1p(ca.exp(-ca.fabs(smooth * (z - zc)))) / smooth + ca.fmax(z - zc, 0)
    else:
        zz = ca.fmax(z, zc)
    return 1 / (1 - (R / (4 * zz)) ** 2)


def mixing(omega_sq, p, config="+", b=None, d=None):
    """Rotor mixing: squared rotor speeds ``Ωi²`` → ``U`` (derivations/01: ``+``, and ``x`` with arm ``a = l/√2``).

    Rotor numbering and spins: :func:`afotis_casadi.model.params.rotor_geometry`. ``b``, ``d`` replace ``p``'s
    thrust and torque coefficients (the curves' linear terms, applied to ``Ωi``).
    """
    q = unpack(p)
    b = q["b"] if b is None else b
    d = q["d"] if d is None else d
    w1, w2, w3, w4 = (omega_sq[i] for i in range(4))
    if config == "+":
        return ca.vertcat(b * (w1 + w2 + w3 + w4),
                          q["l"] * b * (w4 - w2),
                          q["l"] * b * (w3 - w1),
                          d * (w1 - w2 + w3 - w4))
    ab = q["l"] / _SQRT2 * b
    return ca.vertcat(b * (w1 + w2 + w3 + w4),
                      ab * (w1 - w2 - w3 + w4),
                      ab * (-w1 - w2 + w3 + w4),
                      d * (w1 - w2 + w3 - w4))


def inverse_mixing_squared(U, p, config="+"):
    """The unclipped squared rotor speeds that produce ``U`` (may be negative: not every U is realisable)."""
    q = unpack(p)
    A = U[0] / q["b"]
    D = U[3] / q["d"]
    if config == "+":
        B = U[1] / (q["l"] * q["b"])
        C = U[2] / (q["l"] * q["b"])
        w13, w24 = (A + D) / 2, (A - D) / 2
        return ca.vertcat((w13 - C) / 2, (w24 - B) / 2, (w13 + C) / 2, (w24 + B) / 2)
    ab = q["l"] / _SQRT2 * q["b"]
    B, C = U[1] / ab, U[2] / ab
    return ca.vertcat(A + B - C + D, A - B - C - D, A - B + C + D, A + B + C - D) / 4


def rotor_speeds(omega_sq):
    """``Ωi = √max(0, Ωi²)`` (differentiable at zero up to 1e-9 rad/s)."""
    wpos = ca.fmax(omega_sq, 0)
    return wpos, ca.sqrt(wpos + _OMEGA_EPS ** 2) - _OMEGA_EPS


def gyroscopic_speed(omega):
    """``Ω̄r = Σ sᵢ Ωᵢ = Ω1 − Ω2 + Ω3 − Ω4`` (spins of :func:`afotis_casadi.model.params.rotor_geometry`)."""
    return omega[0] - omega[1] + omega[2] - omega[3]


def inverse_mixing(U, p, config="+"):
    """Inverse mixing ``U → (Ωi² ≥ 0, Ω̄r)``; ``Ω̄r = Ω1 − Ω2 + Ω3 − Ω4`` with ``Ωi = √max(0, Ωi²)``."""
    wpos, omega = rotor_speeds(inverse_mixing_squared(U, p, config))
    return wpos, gyroscopic_speed(omega)


def translational_direction(phi, theta, psi):
    """The thrust direction terms of derivations/01: ``(cφsθcψ + sφsψ, cφsθsψ − sφcψ, cφcθ)``."""
    cphi, sphi, cth, sth, cpsi, spsi = ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta), ca.cos(psi), ca.sin(psi)
    return ca.vertcat(cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi, cphi * cth)


def rotational_drift(x, p, omega_r):
    """Input-free part of the angular accelerations (derivations/01): ``[f_φ, f_θ, f_ψ]``.

    ``φ̈ = f_φ + U2/Ix`` etc.; drag is ``K φ̇|φ̇|`` so it always opposes motion (derivations/01 choice).
    """
    q = unpack(p)
    dphi, dth, dpsi = x[9], x[10], x[11]
    f_phi = (dth * dpsi * (q["Iy"] - q["Iz"]) - q["Jr"] * dth * omega_r - q["K4"] * dphi * ca.fabs(dphi)) / q["Ix"]
    f_th = (dphi * dpsi * (q["Iz"] - q["Ix"]) + q["Jr"] * dphi * omega_r - q["K5"] * dth * ca.fabs(dth)) / q["Iy"]
    f_psi = (dphi * dth * (q["Ix"] - q["Iy"]) - q["K6"] * dpsi * ca.fabs(dpsi)) / q["Iz"]
    return ca.vertcat(f_phi, f_th, f_psi)


def body_moments(x, U, p, coupling=1.0):
    """Body moments that make a rigid body follow the derivations/01 attitude model (deployment map, derivations/01).

    The reconstruction (derivations/01) treats ``U2..U4`` as torques about the Euler axes: ``η̈ = f(η̇) + U/I``
    with the inertial coupling ``f = [θ̇ψ̇(Iy−Iz)/Ix, φ̇ψ̇(Iz−Ix)/Iy, φ̇θ̇(Ix−Iy)/Iz]``. A real airframe obeys
    ``I ω̇ + ω × I ω = τ`` with ``η̇ = W ω``, so the moments that realise the commanded ``η̈`` are

        ``ω = W⁻¹ η̇``,   ``τ = I W⁻¹ (f(η̇) + U/I − Ẇ ω) + ω × I ω``,

    ``Ẇ = φ̇ ∂W/∂φ + θ̇ ∂W/∂θ``. Gyroscopic and drag terms of the model are left out: they act on the real
    vehicle too. Returns ``[U1, τx, τy, τz]``; at level attitude and rest it is the identity.

    ``coupling`` κ weighs what the roll and pitch motion asks of the yaw moment (yaw de-prioritisation):
    ``ω̇_z = κ ω̇_z,exact + (1 − κ) cφ cθ (f_ψ + U4/Iz)``. κ = 1 is the exact map; κ = 0 makes ``τ_z`` the yaw
    law's own demand and leaves the kinematic coupling (``−sφ θ̈ − cφ φ̇ θ̇ − …``) to the yaw loop as a
    disturbance, as a flight controller that gives yaw the lowest priority does.
    """
    inertia, W_inv, omega, f, W_dot_omega = _rigid_terms(x, p)
    omega_dot = ca.mtimes(W_inv, f + U[1:4] / inertia - W_dot_omega)
    if not (isinstance(coupling, (int, float)) and coupling == 1):
        own = W_inv[2, 2] * (f[2] + U[3] / inertia[2])
        omega_dot = ca.vertcat(omega_dot[0:2], coupling * omega_dot[2] + (1 - coupling) * own)
    tau = inertia * omega_dot + ca.cross(omega, inertia * omega)
    return ca.vertcat(U[0], tau)


#: what a command's U2..U4 are: the model's Euler-axis torques (derivations/01), or the body moments a rigid airframe
#: needs (:func:`body_moments`, what a generated controller for a real vehicle sends)
MOMENTS = ("euler", "body")


def check_moments(moments):
    """``moments`` if it is ``'euler'`` or ``'body'`` (:data:`MOMENTS`), else a :class:`ParameterError`."""
    if moments not in MOMENTS:
        raise ParameterError(f"moments must be 'euler' (the plant's Euler-axis torques) or 'body' (rigid-body "
                             f"moments), got {moments!r}")
    return moments


def euler_torques(x, tau, p):
    """The inverse of :func:`body_moments`: the derivations/01 Euler-axis torques ``U2..U4`` under which the model
    moves as a rigid body does under the body moments ``τ`` (``[U1, τx, τy, τz]`` in, ``[U1, U2, U3, U4]``
    out): ``ω̇ = I⁻¹(τ − ω × Iω)``, ``U = I (W ω̇ + Ẇ ω − f(η̇))``, ``W = (W⁻¹)⁻¹`` by a linear solve."""
    inertia, W_inv, omega, f, W_dot_omega = _rigid_terms(x, p)
    omega_dot = (tau[1:4] - ca.cross(omega, inertia * omega)) / inertia
    return ca.vertcat(tau[0], inertia * (ca.solve(W_inv, omega_dot) + W_dot_omega - f))


def _rigid_terms(x, p):
    """``(I, W⁻¹, ω, f(η̇), Ẇω)`` of :func:`body_moments` at state ``x``."""
    q = unpack(p)
    phi, theta = x[3], x[4]
    deta = x[9:12]
    sp, cp, st, ct = ca.sin(phi), ca.cos(phi), ca.sin(theta), ca.cos(theta)
    W_inv = ca.vertcat(ca.horzcat(1, 0, -st), ca.horzcat(0, cp, sp * ct), ca.horzcat(0, -sp, cp * ct))
    dW_dphi = ca.vertcat(ca.horzcat(0, cp * st / ct, -sp * st / ct),
                         ca.horzcat(0, -sp, -cp),
                         ca.horzcat(0, cp / ct, -sp / ct))
    dW_dth = ca.vertcat(ca.horzcat(0, sp / ct ** 2, cp / ct ** 2),
                        ca.horzcat(0, 0, 0),
                        ca.horzcat(0, sp * st / ct ** 2, cp * st / ct ** 2))
    inertia = ca.vertcat(q["Ix"], q["Iy"], q["Iz"])
    omega = ca.mtimes(W_inv, deta)
    f = ca.vertcat(deta[1] * deta[2] * (q["Iy"] - q["Iz"]) / q["Ix"],
                   deta[0] * deta[2] * (q["Iz"] - q["Ix"]) / q["Iy"],
                   deta[0] * deta[1] * (q["Ix"] - q["Iy"]) / q["Iz"])
    W_dot_omega = ca.mtimes(deta[0] * dW_dphi + deta[1] * dW_dth, omega)
    return inertia, W_inv, omega, f, W_dot_omega


def dynamics(x, U, d, p, ground: bool = False, smooth: float | None = None, omega_r=None, config="+"):
    """``ẋ = f(x, U, d, p)`` of derivations/01 as an SX/MX expression.

    Parameters
    ----------
    x, U, d, p : casadi expressions of sizes 12, 4, 6 and :data:`N_PARAM`.
    ground : include the Cheeseman–Bennett ground effect ``ρ(z)``; otherwise ``ρ ≡ 1``.
    smooth : softplus sharpness for a differentiable ground-effect floor (tuning); ``None`` = exact.
    omega_r : ``Ω̄r`` of the actual rotor speeds (motor model, derivations/01); ``None`` = from the inverse mixing
        of ``U`` in configuration ``config`` (derivations/01).
    """
    q = unpack(p)
    rho = ground_effect(x[2], q["R"], smooth) if ground else 1
    if omega_r is None:
        _, omega_r = inverse_mixing(U, p, config)
    direction = translational_direction(x[3], x[4], x[5])
    thrust = rho * U[0] / q["m"]
    acc_lin = ca.vertcat(direction[0] * thrust - q["K1"] / q["m"] * x[6],
                         direction[1] * thrust - q["K2"] / q["m"] * x[7],
                         direction[2] * thrust - q["g"] - q["K3"] / q["m"] * x[8])
    inertia = ca.vertcat(q["Ix"], q["Iy"], q["Iz"])
    acc_ang = rotational_drift(x, p, omega_r) + U[1:4] / inertia
    return ca.vertcat(x[6:12], acc_lin + d[0:3], acc_ang + d[3:6])


def plant_function(ground: bool = False, smooth: float | None = None) -> ca.Function:
    """The plant as a CasADi Function ``f(x, U, d, p) → ẋ`` (derivations/01)."""
    x, U, d, p = (ca.SX.sym(n, k) for n, k in (("x", N_STATE), ("U", N_INPUT), ("d", 6), ("p", N_PARAM)))
    return ca.Function("quad_plant", [x, U, d, p], [dynamics(x, U, d, p, ground, smooth)],
                       ["x", "U", "d", "p"], ["xdot"])


def mixing_function(config="+") -> ca.Function:
    """``Ωi² → U`` and ``U → (Ωi², Ω̄r)`` as CasADi Functions (for inspection and tests)."""
    w, U, p = ca.SX.sym("omega_sq", 4), ca.SX.sym("U", 4), ca.SX.sym("p", N_PARAM)
    fwd = ca.Function("mixing", [w, p], [mixing(w, p, config)], ["omega_sq", "p"], ["U"])
    wsq, om = inverse_mixing(U, p, config)
    inv = ca.Function("inverse_mixing", [U, p], [wsq, om], ["U", "p"], ["omega_sq", "omega_r"])
    return fwd, inv
