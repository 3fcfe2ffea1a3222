import casadi as ca
import numpy as np
import pytest

from afotis_casadi.model import plant
from afotis_casadi.model.params import NOMINAL

P = NOMINAL.vector()
F = plant.plant_function()
FG = plant.plant_function(ground=True)
MIX, INV = plant.mixing_function()


def xdot(x, U, d=np.zeros(6), f=F, p=P):
    return np.array(f(x, U, d, p)).ravel()


def test_hover_gives_zero_acceleration():
    x = np.zeros(12)
    x[2] = 3.0
    acc = xdot(x, [NOMINAL.m * NOMINAL.g, 0, 0, 0])[6:]
    assert np.allclose(acc, 0, atol=1e-14)


def test_pure_roll_torque():
    x = np.zeros(12)
    x[2] = 3.0
    U2 = 0.02
    acc = xdot(x, [NOMINAL.m * NOMINAL.g, U2, 0, 0])[6:]
    assert np.isclose(acc[3], U2 / NOMINAL.Ix, rtol=1e-14)
    assert np.allclose(acc[[0, 1, 2, 4, 5]], 0, atol=1e-14)


def test_mixing_inverse_is_identity_on_feasible_inputs():
    rng = np.random.default_rng(3)
    for _ in range(200):
        w = rng.uniform(1e4, 1e6, 4)  # squared rotor speeds
        U = np.array(MIX(w, P)).ravel()
        wsq, omega_r = INV(U, P)
        assert np.allclose(np.array(wsq).ravel(), w, rtol=1e-10)
        om = np.sqrt(w)
        assert np.isclose(float(omega_r), om[0] - om[1] + om[2] - om[3], rtol=1e-8, atol=1e-6)


def test_inverse_mixing_clamps_negative_speeds():
    wsq, _ = INV([0.0, 0.1, 0, 0], P)  # zero thrust, positive roll torque: one rotor would need Ω² < 0
    assert np.all(np.array(wsq) >= 0)


@pytest.mark.parametrize("z, expected", [(0.2, 64 / 63), (0.1, 16 / 15), (0.05, 4 / 3), (0.01, 4 / 3), (0.0, 4 / 3)])
def test_ground_effect_values(z, expected):
    # R = 0.1: z = 2R → 1/(1 − 1/64), z = R → 1/(1 − 1/16), below z_c = R/2 → 4/3
    rho = float(ca.evalf(plant.ground_effect(ca.DM(z), 0.1)))
    assert np.isclose(rho, expected, rtol=1e-14)


def test_ground_effect_scales_thrust_in_plant():
    x = np.zeros(12)
    x[2] = 0.2
    acc = xdot(x, [NOMINAL.m * NOMINAL.g, 0, 0, 0], f=FG)[8]
    assert np.isclose(acc, NOMINAL.g * (64 / 63 - 1), rtol=1e-12)


def test_smooth_ground_effect_approaches_exact_away_from_floor():
    for z in (0.2, 0.5, 1.0):
        exact = float(ca.evalf(plant.ground_effect(ca.DM(z), 0.1)))
        smooth = float(ca.evalf(plant.ground_effect(ca.DM(z), 0.1, smooth=200.0)))
        assert abs(smooth - exact) < 1e-3


@pytest.mark.parametrize("idx", [6, 7, 8, 9, 10, 11])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_drag_opposes_motion(idx, sign):
    x = np.zeros(12)
    x[2] = 3.0
    x[idx] = 2.0 * sign
    hover = [NOMINAL.m * NOMINAL.g, 0, 0, 0]
    acc = xdot(x, hover)[idx]
    assert acc * sign < 0
    # the rest of the acceleration is exactly the drag term (a single non-zero rate has no coupling)
    K = [NOMINAL.K1, NOMINAL.K2, NOMINAL.K3, NOMINAL.K4, NOMINAL.K5, NOMINAL.K6][idx - 6]
    scale = [NOMINAL.m] * 3 + [NOMINAL.Ix, NOMINAL.Iy, NOMINAL.Iz]
    expected = -K * x[idx] / scale[idx - 6] if idx < 9 else -K * x[idx] * abs(x[idx]) / scale[idx - 6]
    assert np.isclose(acc, expected, rtol=1e-12)


def test_gyroscopic_term_present():
    # rotor imbalance Ω̄r ≠ 0 with pitch rate gives a roll acceleration −Jr θ̇ Ω̄r / Ix
    x = np.zeros(12)
    x[2], x[10] = 3.0, 1.0
    U = np.array([NOMINAL.m * NOMINAL.g, 0, 0, 0.01])
    _, omega_r = INV(U, P)
    acc = xdot(x, U)[9]
    assert abs(float(omega_r)) > 10
    assert np.isclose(acc, -NOMINAL.Jr * 1.0 * float(omega_r) / NOMINAL.Ix, rtol=1e-10)


def test_disturbance_enters_as_acceleration():
    x = np.zeros(12)
    x[2] = 3.0
    d = np.arange(1, 7) * 0.1
    acc = xdot(x, [NOMINAL.m * NOMINAL.g, 0, 0, 0], d=d)[6:]
    assert np.allclose(acc, d, atol=1e-14)


def _W(eta):
    """ZYX Euler-rate matrix, η̇ = W ω (written independently of the package)."""
    phi, th = eta[0], eta[1]
    return np.array([[1, np.sin(phi) * np.tan(th), np.cos(phi) * np.tan(th)],
                     [0, np.cos(phi), -np.sin(phi)],
                     [0, np.sin(phi) / np.cos(th), np.cos(phi) / np.cos(th)]])


def test_body_moments_make_a_rigid_body_follow_the_euler_model():
    """Applying plant.body_moments to a Newton–Euler rigid body (I ω̇ + ω × Iω = τ, η̇ = Wω) gives the
    angular accelerations derivations/01's model assigns to U: η̈ = f(η̇) + U/I, at 1,000 random states; Ẇ by
    central differences of W along η̇."""
    rng = np.random.default_rng(3)
    from afotis_casadi.model import vehicles
    p = vehicles.params("crazyflie")
    I = np.array([p.Ix, p.Iy, p.Iz])
    x, U, pv = ca.SX.sym("x", 12), ca.SX.sym("U", 4), ca.SX.sym("p", plant.N_PARAM)
    F = ca.Function("tau", [x, U, pv], [plant.body_moments(x, U, pv)])
    worst = 0.0
    for _ in range(1000):
        xs = np.zeros(12)
        xs[3:6] = rng.uniform(-1.0, 1.0, 3)
        xs[9:12] = rng.uniform(-5, 5, 3)
        Us = np.r_[0.3, rng.uniform(-1, 1, 3) * 1e-4]
        tau = np.asarray(F(xs, Us, p.vector())).ravel()
        assert tau[0] == Us[0]
        eta, deta = xs[3:6], xs[9:12]
        W = _W(eta)
        omega = np.linalg.solve(W, deta)
        omega_dot = (tau[1:] - np.cross(omega, I * omega)) / I
        d = 1e-6
        W_dot = (_W(eta + d * deta) - _W(eta - d * deta)) / (2 * d)
        eta_dd = W_dot @ omega + W @ omega_dot
        model = np.array([deta[1] * deta[2] * (I[1] - I[2]) / I[0], deta[0] * deta[2] * (I[2] - I[0]) / I[1],
                          deta[0] * deta[1] * (I[0] - I[1]) / I[2]]) + Us[1:] / I
        worst = max(worst, np.max(np.abs(eta_dd - model)) / max(1.0, np.max(np.abs(model))))
    assert worst < 1e-7


def test_body_moments_are_the_identity_at_level_rest():
    x, U, pv = ca.SX.sym("x", 12), ca.SX.sym("U", 4), ca.SX.sym("p", plant.N_PARAM)
    F = ca.Function("tau", [x, U, pv], [plant.body_moments(x, U, pv)])
    Us = np.array([20.0, 0.3, -0.2, 0.1])
    xs = np.r_[1.0, 2.0, 3.0, 0, 0, 0.7, 1.0, -1.0, 0.5, 0, 0, 0]  # position, yaw and velocity do not matter
    assert np.array_equal(np.asarray(F(xs, Us, NOMINAL.vector())).ravel(), Us)


def test_yaw_coupling_zero_leaves_the_yaw_moment_to_the_yaw_law():
    """``coupling`` κ = 0: on an independent Newton–Euler body the commanded moments give
    ``ω̇_z = cφ cθ (f_ψ + U4/Iz)`` (the yaw law's own demand) and the same ``ω̇_x, ω̇_y`` as the exact map; κ
    between 0 and 1 weighs the two ``ω̇_z``; a symbolic κ = 1 gives the exact map bit for bit (the simulator
    carries κ as a gain symbol, the generated C as a number; κ = 0 likewise)."""
    rng = np.random.default_rng(11)
    from afotis_casadi.model import vehicles
    p = vehicles.params("hummingbird")
    I = np.array([p.Ix, p.Iy, p.Iz])
    x, U, pv, k = ca.SX.sym("x", 12), ca.SX.sym("U", 4), ca.SX.sym("p", plant.N_PARAM), ca.SX.sym("k")
    F = ca.Function("tau", [x, U, pv, k], [plant.body_moments(x, U, pv, k)])
    exact = ca.Function("tau", [x, U, pv], [plant.body_moments(x, U, pv)])
    zero = ca.Function("tau", [x, U, pv], [plant.body_moments(x, U, pv, 0.0)])
    worst = 0.0
    for _ in range(300):
        xs = np.zeros(12)
        xs[3:6] = rng.uniform(-0.8, 0.8, 3)
        xs[9:12] = rng.uniform(-5, 5, 3)
        Us = np.r_[5.0, rng.uniform(-0.1, 0.1, 3)]
        t1 = np.asarray(exact(xs, Us, p.vector())).ravel()
        assert np.array_equal(np.asarray(F(xs, Us, p.vector(), 1.0)).ravel(), t1)
        t0, th = (np.asarray(F(xs, Us, p.vector(), kk)).ravel() for kk in (0.0, 0.3))
        assert np.array_equal(np.asarray(zero(xs, Us, p.vector())).ravel(), t0)
        omega = np.linalg.solve(_W(xs[3:6]), xs[9:12])
        wd0, wd1, wdh = ((tt[1:] - np.cross(omega, I * omega)) / I for tt in (t0, t1, th))
        phi, th_, deta = xs[3], xs[4], xs[9:12]
        f_psi = deta[0] * deta[1] * (I[0] - I[1]) / I[2]
        own = np.cos(phi) * np.cos(th_) * (f_psi + Us[3] / I[2])
        worst = max(worst, abs(wd0[2] - own) / max(1.0, abs(own)), np.max(np.abs(wd0[:2] - wd1[:2])),
                    abs(wdh[2] - (0.3 * wd1[2] + 0.7 * own)) / max(1.0, abs(own)))
    assert worst < 1e-9


def test_yaw_coupling_is_a_bounded_gain_named_in_its_error():
    from afotis_casadi.control import controllers
    from afotis_casadi.errors import ParameterError
    c = controllers.get("fotismc")
    assert c.gains()["ff_body"] == 1.0
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ParameterError, match="ff_body"):
            c.gains({"ff_body": bad})
