"""Real vehicles (derivations/01): presets, x mixing, rotor-derived limits, motor model, sampling, delay, noise."""
import dataclasses
import math

import casadi as ca
import numpy as np
import pytest
import scipy.integrate

from afotis_casadi.control import controllers
from afotis_casadi.errors import ParameterError
from afotis_casadi.model import actuators, plant, references, scenarios, vehicles
from afotis_casadi.model.loop import TYPICAL, LoopSettings, SensorNoise
from afotis_casadi.model.params import NOMINAL, rotor_geometry
from afotis_casadi.sim import simulate


@pytest.mark.parametrize("name", vehicles.names())
def test_hover_at_hover_speed_gives_zero_acceleration(name):
    p = vehicles.params(name)
    w = np.full(4, p.hover_speed() ** 2)
    fwd, _ = plant.mixing_function(p.config)
    U = np.asarray(fwd(w, p.vector())).ravel()
    x, Us, d, pv = ca.SX.sym("x", 12), ca.SX.sym("U", 4), ca.SX.sym("d", 6), ca.SX.sym("p", plant.N_PARAM)
    f = ca.Function("f", [x, Us, d, pv], [plant.dynamics(x, Us, d, pv, config=p.config)])
    xdot = np.asarray(f(np.r_[0.1, 0.2, 1.0, np.zeros(9)], U, np.zeros(6), p.vector())).ravel()
    assert np.max(np.abs(xdot[6:])) < 1e-9
    assert U[0] == pytest.approx(p.m * p.g, rel=1e-12) and np.max(np.abs(U[1:])) < 1e-15


@pytest.mark.parametrize("config", ["+", "x"])
def test_mixing_inverse_is_identity(config):
    fwd, inv = plant.mixing_function(config)
    p = vehicles.params("crazyflie").vector()
    rng = np.random.default_rng(1)
    for _ in range(200):
        w = rng.uniform(1e6, 6e6, 4)
        U = fwd(w, p)
        w_back = np.asarray(inv(U, p)[0]).ravel()
        assert np.allclose(w_back, w, rtol=1e-10)


def test_x_mixing_matches_rotor_geometry():
    """The symbolic x mixing equals [Σ F, Σ y F, −Σ x F, d Σ s Ω²] from the rotor positions (rotorpy's form)."""
    p = vehicles.params("crazyflie")
    pos, spin = rotor_geometry("x", p.l)
    M = np.vstack([np.ones(4) * p.b, p.b * pos[:, 1], -p.b * pos[:, 0], p.d * spin])
    fwd, _ = plant.mixing_function("x")
    w = np.array([1.0e6, 2.0e6, 3.0e6, 4.0e6])
    assert np.allclose(np.asarray(fwd(w, p.vector())).ravel(), M @ w, rtol=1e-13)
    assert np.allclose(p.mixing_matrix(), M)


@pytest.mark.parametrize("name", ["crazyflie", "hummingbird"])
def test_limits_follow_from_rotor_limits(name):
    p = vehicles.params(name)
    assert p.lim.U1_max == pytest.approx(4 * p.b * p.omega_max ** 2)
    Minv = np.linalg.inv(p.mixing_matrix())
    for j, tau in zip((1, 2, 3), (p.lim.U2_max, p.lim.U3_max, p.lim.U4_max)):
        U = np.array([p.m * p.g, 0, 0, 0.0])
        U[j] = tau
        w = Minv @ U
        # the limit torque is realisable, and the LP optimum puts some rotor on its bound
        assert np.all(w >= -1e-6 * p.omega_max ** 2) and np.all(w <= p.omega_max ** 2 * (1 + 1e-9))
        assert np.isclose(w, p.omega_max ** 2, rtol=1e-9).any() or np.isclose(w, p.omega_min ** 2, atol=1e-3).any()
        U[j] = tau * 1.01
        w = Minv @ U
        assert np.any(w > p.omega_max ** 2) or np.any(w < p.omega_min ** 2)


def test_crazyflie_preset_values_and_overrides(tmp_path):
    p = vehicles.params("crazyflie")
    # rotorpy's Crazyflie but the arm and the yaw-torque constant, which are the firmware's (derivations/01)
    assert (p.m, p.Ix, p.Iz, p.l, p.config, p.b, p.tau_m, p.omega_max) == \
        (0.03, 1.43e-5, 2.89e-5, 0.046, "x", 2.3e-8, 0.072, 2500.0)
    assert p.d / p.b == pytest.approx(0.0069928948992470565, rel=1e-6)
    f = tmp_path / "heavier.toml"
    f.write_text("m = 0.035\n")
    q = vehicles.params("crazyflie", f)
    assert q.m == 0.035 and q.tau_m == 0.072 and q.config == "x"
    assert vehicles.params("paper") == NOMINAL


def test_motor_step_response_reaches_63_percent_at_tau():
    tau, h = 0.072, 1e-3
    omega, cmd = ca.SX.sym("w"), ca.SX.sym("c")
    nxt, mean, mean_sq = actuators.motor_step(omega, cmd, h, tau)
    f = ca.Function("m", [omega, cmd], [nxt, mean, mean_sq])
    w, c = 0.0, 1000.0
    for _ in range(int(round(tau / h))):
        w_new, m, m2 = (float(v) for v in f(w, c))
        # the step averages are the exact integrals of the first-order response over the step
        s = np.linspace(0, h, 20001)
        traj = c + (w - c) * np.exp(-s / tau)
        assert m == pytest.approx(scipy.integrate.trapezoid(traj, s) / h, rel=1e-8)
        assert m2 == pytest.approx(scipy.integrate.trapezoid(traj ** 2, s) / h, rel=1e-8)
        w = w_new
    assert w / c == pytest.approx(1 - math.exp(-1), abs=1e-12)  # 63.2 % at t = τ


@pytest.fixture(scope="module")
def crazyflie_run():
    ctrl = controllers.get("fotismc", tuned="hand")
    p = vehicles.params("crazyflie")
    sim = simulate.Simulator(ctrl, references.builtin("R155"), params=p)
    return sim.run(duration=3.0, disturbances=scenarios.get("S1").with_seed(0)), p


def test_motor_model_in_the_loop_follows_its_discretisation(crazyflie_run):
    r, p = crazyflie_run
    omega = np.column_stack([r[f"Omega{i}"] for i in range(1, 5)])
    U = r.U
    Minv = np.linalg.inv(p.mixing_matrix())
    cmd = np.clip(np.sqrt(np.maximum(U @ Minv.T, 0)), p.omega_min, p.omega_max)
    e1 = math.exp(-r.h / p.tau_m)
    assert np.allclose(omega[1:], cmd[:-1] + (omega[:-1] - cmd[:-1]) * e1, rtol=1e-9, atol=1e-6)
    assert omega.min() >= p.omega_min and omega.max() <= p.omega_max  # saturation holds
    U_act = np.column_stack([r[f"U{i}_act"] for i in range(1, 5)])
    assert not np.allclose(U_act, U)  # the lag makes applied ≠ commanded
    assert np.all(U_act[:, 0] <= p.lim.U1_max * (1 + 1e-12))


def test_vanishing_motor_lag_converges_to_the_ideal_plant():
    """τ_m → 0: the loop tends to derivations/01's as O(τ/h) wherever the commanded U is realisable (Ωi² ≥ 0); where
    the ideal plant applies an unrealisable command the motor model clips, which is its point. smc-sat is
    used because its S1 loop does not amplify rounding (a 1e-12 m start perturbation stays below 1e-10)."""
    ctrl = controllers.get("smc-sat")
    ref = references.builtin("R155")
    dist = scenarios.get("S1").with_seed(0)
    ideal = simulate.Simulator(ctrl, ref).run(disturbances=dist)
    w = ideal.U @ np.linalg.inv(NOMINAL.mixing_matrix()).T
    k_star = int(np.argmax((w < 0).any(axis=1)))  # first unrealisable command of the ideal loop
    assert ideal.t[k_star] > 60
    runs = {}
    for tau in (1e-12, 1e-6, 1e-9):
        runs[tau] = simulate.Simulator(ctrl, ref, params=NOMINAL.replace(tau_m=tau)).run(
            duration=ideal.t[k_star], disturbances=dist)
    n = runs[1e-12].t.size
    assert np.max(np.abs(runs[1e-12].x - ideal.x[:n])) < 1e-6
    err = {tau: np.max(np.abs(runs[tau].x[:10_000] - ideal.x[:10_000])) for tau in (1e-6, 1e-9)}
    assert err[1e-9] < err[1e-6] / 100  # first order in τ


def test_all_parts_off_is_the_same_graph():
    ctrl = controllers.get("afotismc")
    ref = references.builtin("R155")
    dist = scenarios.get("S1").with_seed(2)
    a = simulate.Simulator(ctrl, ref).run(duration=5, disturbances=dist)
    b = simulate.Simulator(ctrl, ref, loop=LoopSettings(control_period=1e-3, delay=0)).run(duration=5,
                                                                                          disturbances=dist)
    c = simulate.Simulator(ctrl, ref, loop=LoopSettings(noise=SensorNoise())).run(duration=5, disturbances=dist)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.record, b.record)
    assert np.array_equal(a.x, c.x)  # zero noise through the noise path changes nothing


def test_zero_order_hold_and_delay():
    ctrl = controllers.get("afotismc")
    n, nd = 3, 2
    sim = simulate.Simulator(ctrl, references.builtin("R155"), loop=LoopSettings(control_period=3e-3, delay=nd))
    r = sim.run(duration=2.0, disturbances=scenarios.get("S1").with_seed(0))
    U1, raw = r["U1"], np.clip(r["U1_raw"], 0, NOMINAL.U1_max)
    ticks = np.arange(0, r.t.size, n)
    for j, k in enumerate(ticks):
        block = U1[k:k + n]
        assert np.all(block == block[0])  # held between control instants
        expected = NOMINAL.m * NOMINAL.g if j < nd else raw[ticks[j - nd]]
        assert block[0] == expected  # the command of nd periods earlier (hover before the first arrives)
    # controller memory advances only at control instants: the command-filter state read at steps
    # 3j+1, 3j+2, 3j+3 is the one written at the instant 3j
    phi_ref = r["phi_ref"]
    m = (phi_ref.size - 1) // n
    blocks = phi_ref[1:1 + m * n].reshape(m, n)
    assert np.all(blocks == blocks[:, :1]) and np.any(np.diff(blocks[:, 0]) != 0)


def test_noise_rms_and_seeding():
    noise = SensorNoise(position=1e-3, velocity=2e-2, attitude=3e-3, rates=5e-3, gyro_bias_rw=0.0)
    v = noise.realise(50_000, 1e-3, seed=4)
    rms = np.sqrt(np.mean(v ** 2, axis=0))
    assert np.allclose(rms, noise.sigmas(), rtol=0.1)
    assert np.array_equal(v, noise.realise(50_000, 1e-3, seed=4))
    assert not np.array_equal(v, noise.realise(50_000, 1e-3, seed=5))
    # bias random walk: variance σ_b² t at the end, over many seeds
    rw = SensorNoise(gyro_bias_rw=0.1)
    ends = np.array([rw.realise(1000, 1e-3, seed=s)[-1, 9] for s in range(400)])
    assert np.var(ends) == pytest.approx(0.1 ** 2 * 0.999, rel=0.2)


def test_noisy_loop_records_true_errors_and_is_seeded():
    ctrl = controllers.get("afotismc")
    sim = simulate.Simulator(ctrl, references.builtin("R155"), loop=LoopSettings(0.002, 1, TYPICAL))
    dist = scenarios.get("S1").with_seed(3)
    a = sim.run(duration=2.0, disturbances=dist)
    b = sim.run(duration=2.0, disturbances=dist)
    assert np.array_equal(a.x, b.x)
    assert np.allclose(a["e_x"], a["x"] - a["x_d"], atol=1e-15)  # errors of the true state, not the measured
    c = sim.run(duration=2.0, disturbances=scenarios.get("S1").with_seed(4))
    assert not np.array_equal(a.x, c.x)


@pytest.mark.parametrize("bad, match", [
    (dict(tau_m=-0.01), "tau_m must be >= 0"),
    (dict(omega_min=3000.0, omega_max=2500.0), "omega_min"),
    (dict(config="y"), "unknown rotor configuration"),
    (dict(omega_max=100.0), "cannot hover"),
    (dict(m=1.0), "cannot hover"),
])
def test_bad_rotor_parameters(bad, match):
    with pytest.raises(ParameterError, match=match):
        dataclasses.replace(vehicles.params("crazyflie"), **bad)


@pytest.mark.parametrize("bad, match", [
    (dict(control_period=1.5e-3), "not a whole multiple"),
    (dict(delay=-1), "delay must be"),
    (dict(control_period=-1.0), "control period"),
])
def test_bad_loop_settings(bad, match):
    with pytest.raises(ParameterError, match=match):
        LoopSettings(**bad).ratio(1e-3)


def test_bad_noise_and_vehicle():
    with pytest.raises(ParameterError, match="sensor noise position"):
        SensorNoise(position=-1.0)
    with pytest.raises(ParameterError, match="unknown vehicle 'boeing'"):
        vehicles.params("boeing")


def test_agile_path_values():
    ref = references.builtin("AGILE")
    t = np.array([1.0, 5.0, 9.0, 10 + math.pi / 2, 10 + math.pi, 23.0, 25.0])
    r, rd, rdd = ref.evaluate(t)
    expected = [[0, 0, 1, 0], [1, 0.5, 1.5, 0], [1, 0, 1, 0], [0, 1, 1, 0], [-1, 0, 1, 0], [1, 0, 1, 0], [1, 0, 1, 0.5]]
    assert np.allclose(r, expected, atol=1e-12)
    assert np.allclose(rd[3], [-1, 0, 0, 0], atol=1e-12) and np.allclose(rdd[4], [1, 0, 0, 0], atol=1e-12)
    assert ref.duration == 28.0 and ref.x0[2] == 1.0


@pytest.mark.parametrize("vehicle", ["crazyflie", "hummingbird"])
def test_shipped_vehicle_gains_fly_s5_on_a_seed_not_tuned_on(vehicle):
    """Each vehicle's shipped sets were tuned on S5 seed 0 for that vehicle (provenance), and fly S5 seed 3
    without diverging, with k̂ (AFOTISMC) finite."""
    p = vehicles.params(vehicle)
    s5 = scenarios.get("S5")
    for name in ("smc", "fogsmc", "fotismc", "afotismc"):
        ctrl = controllers.get(name, vehicle=vehicle)
        prov = ctrl.provenance
        assert prov["problem"]["vehicle"] == vehicle and "S5" in prov["problem"]["scenarios"], prov
        r = simulate.Simulator(ctrl, references.builtin("AGILE"), params=p, loop=s5.loop).run(
            disturbances=s5.with_seed(3))
        assert np.all(np.isfinite(r.x)) and np.max(np.abs(r.x[:, 3:5])) < 1.0
        if name == "afotismc":
            assert np.all(np.isfinite(r["khat_phi"]))


@pytest.mark.parametrize("name", ["crazyflie", "hummingbird"])
def test_real_vehicle_tilt_cap_leaves_authority_for_a_fast_circle_and_for_altitude(name):
    """The real vehicles' tilt cap (0.8 rad, above derivations/01's 0.5 for the paper's vehicle): the 2 m/s circle of
    1 m that rotorpy flies needs ω²R plus the rotor drag K1/m·v of horizontal acceleration, which 0.5 rad's
    g·tan(0.5) does not leave room to correct on the Hummingbird, while at 0.8 rad the thrust still holds
    altitude: U1_max·cos(tilt_max) > m g."""
    p = vehicles.params(name)
    assert p.lim.tilt_max == 0.8 and vehicles.params("paper").lim.tilt_max == 0.5
    need = 2.0 ** 2 / 1.0 + p.K1 / p.m * 2.0
    assert need < p.g * math.tan(p.lim.tilt_max)
    if name == "hummingbird":
        assert need > 0.9 * p.g * math.tan(0.5)
    assert p.lim.U1_max * math.cos(p.lim.tilt_max) > p.m * p.g


def test_the_crazyflie_preset_agrees_with_the_firmwares_power_distribution():
    """The Crazyflie app's torques go through the firmware's powerDistributionForceTorque (transcribed here from
    crazyflie-firmware src/modules/src/power_distribution_quadrotor.c, with ARM_LENGTH and THRUST2TORQUE of
    platform_defaults_cf2.h, 2.1+ propellers): the rotor forces it makes, through the preset's own mixing
    (rotors matched by their torque signs), give back the commanded thrust and torques."""
    from afotis_casadi.model import plant
    ARM_LENGTH, THRUST2TORQUE = 0.046, 0.0069928948992470565
    p = vehicles.params("crazyflie")
    mix = plant.mixing_function("x")[0]

    def firmware_forces(T, tx, ty, tz):
        arm = 0.707106781 * ARM_LENGTH
        r, q, y, t = 0.25 / arm * tx, 0.25 / arm * ty, 0.25 * tz / THRUST2TORQUE, 0.25 * T
        return np.array([t - r - q - y, t - r + q + y, t + r + q - y, t + r - q + y])
    rng = np.random.default_rng(5)
    for _ in range(10):
        cmd = np.r_[rng.uniform(0.2, 0.5), rng.uniform(-1, 1, 3) * [2e-3, 2e-3, 5e-4]]
        m1, m2, m3, m4 = firmware_forces(*cmd)
        U = np.array(mix(np.array([m4, m1, m2, m3]) / p.b, p.vector())).ravel()
        assert np.allclose(U, cmd, rtol=1e-6, atol=0), (U, cmd)
    assert p.l == ARM_LENGTH and abs(p.d / p.b - THRUST2TORQUE) < 1e-6 * THRUST2TORQUE
