"""The model-based observer of the velocities and rates, and the vertical channel's gain ratios."""
import dataclasses
import math

import casadi as ca
import numpy as np
import pytest
import scipy.linalg
from s1_sets import s1_controller

from afotis_casadi.control import controllers
from afotis_casadi.design.sensing import MeasurementFilter
from afotis_casadi.errors import ParameterError
from afotis_casadi.model import references, scenarios
from afotis_casadi.model.loop import LoopSettings, SensorNoise
from afotis_casadi.sim import simulate
from afotis_casadi.sim.metrics import RunMetrics

T = 0.002


def _observer(fo):
    """One observer step for one signal: ``(z, d̂, started, v_m, a) → (v̂, z⁺, d̂⁺)``."""
    z, v, a, st = ca.SX.sym("z", 2), ca.SX.sym("v"), ca.SX.sym("a"), ca.SX.sym("st")
    v_hat, d_next = MeasurementFilter.observe(z, st, v, fo, T)
    nxt = MeasurementFilter.predict(v_hat, d_next, a, fo, T)
    return ca.Function("O", [z, st, v, a], [v_hat, nxt])


def test_observer_error_is_critically_damped_at_its_crossover():
    """The estimation error (velocity, disturbance) evolves with the double pole e^{−2π f_o T}."""
    fo = 3.0
    O = _observer(fo)
    # the error map, column by column: the true motion is v⁺ = v + T (a + d); the map is affine in the memory
    z, st, v, a, d = ca.SX.sym("z", 2), 1.0, ca.SX.sym("v"), ca.SX.sym("a"), ca.SX.sym("d")
    _, nxt = O(z, st, v, a)
    v_next = v + T * (a + d)
    err = ca.vertcat(z[0] - v, z[1] - d)
    err_next = ca.vertcat(nxt[0] - v_next, nxt[1] - d)
    M = ca.jacobian(err_next, z)  # ∂err⁺/∂z; err = z − (v, d), so this is the error transition
    Mn = np.array(ca.DM(ca.evalf(M)))
    p = math.exp(-2 * math.pi * fo * T)
    assert np.trace(Mn) == pytest.approx(2 * p, abs=1e-12)
    assert np.linalg.det(Mn) == pytest.approx(p ** 2, abs=1e-12)
    # an error map: at a fixed error, neither the motion (v, a) nor the disturbance d moves the next error
    w = ca.vertcat(v, a, d)
    assert float(ca.norm_fro(ca.evalf(ca.jacobian(err_next, w) - M @ ca.jacobian(err, w)))) < 1e-12


def test_observer_tracks_an_unknown_constant_acceleration_without_bias():
    """The model misses a constant 1.3 m/s²: the estimate still converges to the true rate, d̂ to the miss."""
    fo = 2.0
    O = _observer(fo)
    a_model, d_true = np.sin(np.arange(3000) * T * 4.0), 1.3  # a known, changing model acceleration
    v, mem, out = 0.2, np.zeros(2), []
    for k in range(3000):
        v_hat, mem = (np.asarray(x).ravel() for x in O(mem, float(k > 0), v, a_model[k]))
        out.append((v_hat[0] - v, mem[1]))
        v = v + T * (a_model[k] + d_true)
    err = np.array(out)
    assert err[0, 0] == 0.0  # the first step: the measurement itself
    assert abs(err[-1, 0]) < 1e-9 and err[-1, 1] == pytest.approx(d_true, abs=1e-8)  # 6 s = 12/f_o
    assert np.max(np.abs(err[:, 0])) < d_true / (2 * math.pi * fo)  # the lag of the disturbance estimate


def test_observer_noise_matches_its_lyapunov_variance():
    """White measurement noise on a vehicle at rest: the estimate's variance is the discrete Lyapunov
    equation's, and with f_o = 2 Hz at 500 Hz the estimate moves per step ≈ k1 of the noise."""
    fo, sigma = 2.0, 1e-2
    O = _observer(fo)
    p = math.exp(-2 * math.pi * fo * T)
    k1, k2 = 1 - p ** 2, (1 - p) ** 2 / T
    A = np.array([[1 - k1 - T * k2, T], [-k2, 1.0]])
    B = np.array([[k1 + T * k2], [k2]])
    P = scipy.linalg.solve_discrete_lyapunov(A, sigma ** 2 * B @ B.T)
    var_hat = (1 - k1) ** 2 * P[0, 0] + k1 ** 2 * sigma ** 2
    n = sigma * np.random.default_rng(7).standard_normal(400000)
    # the observer's own step, rolled over the whole record (started from the first step on)
    mem, u = ca.SX.sym("m", 2), ca.SX.sym("u")
    v_hat, nxt = O(mem, 1.0, u, 0.0)
    roll = ca.Function("R", [mem, u], [nxt, v_hat]).mapaccum(n.size)
    est = np.asarray(roll(ca.DM.zeros(2), ca.DM(n).T)[1]).ravel()[2000:]
    assert np.var(est) == pytest.approx(var_hat, rel=0.05)
    assert np.mean(np.abs(np.diff(est))) < 2 * k1 * sigma  # against √2·0.8 σ for the raw signal


def test_observer_leaves_s1_and_takes_the_velocity_noise_off_the_torques():
    c = s1_controller("afotismc")
    s1, s5 = scenarios.get("S1"), scenarios.get("S5")
    a, b = (RunMetrics.of(simulate.Simulator.for_scenario(c, s1).run(duration=20.0, disturbances=s1.with_seed(0),
                                                                     gains=g), spectrum=False)
            for g in ({}, {"fo_pos": 2.0, "fo_att": 2.0}))
    pos = [sum(r["IAE"][k] for k in "xyz") for r in (a, b)]
    assert pos[1] == pytest.approx(pos[0], rel=0.03)
    # S5 with its velocity noise alone: what the observer is for
    s5v = dataclasses.replace(s5, loop=LoopSettings(0.002, 1, SensorNoise(velocity=1e-2)))
    off, on = (RunMetrics.of(simulate.Simulator.for_scenario(c, s5v).run(duration=8.0, disturbances=s5.with_seed(0),
                                                                        gains=g), spectrum=False)
               for g in ({}, {"fo_pos": 2.0}))
    assert on["chattering"]["index"]["U2"] < 0.2 * off["chattering"]["index"]["U2"]


def test_observer_off_is_the_law_without_it_and_its_crossover_is_checked():
    c = controllers.get("fotismc", tuned="hand")
    ref, scen = references.builtin("AGILE"), scenarios.get("S5")
    runs = [simulate.Simulator(c, ref, loop=scen.loop).run(duration=2.0, disturbances=scen.with_seed(0), gains=g)
            for g in ({}, {"fo_pos": 0.0, "fo_att": 0.0}, {"fo_att": 5.0})]
    assert np.array_equal(runs[0].x, runs[1].x) and not np.array_equal(runs[0].x, runs[2].x)
    with pytest.raises(ParameterError, match=r"observer crossover fo_att = 300 Hz is at or above the Nyquist "
                                             r"frequency 250 Hz"):
        c.gain_vector({"fo_att": 300.0}, period=0.002)
    with pytest.raises(ParameterError, match=r"fo_pos = -1"):
        c.gain_vector({"fo_pos": -1.0})
    with pytest.raises(ParameterError, match=r"dc_att = 0.5 compensates the observer's disturbance estimate, but "
                                             r"fo_att = 0 \(the observer is off\)"):
        c.gain_vector({"dc_att": 0.5})
    c.gain_vector({"dc_att": 0.5, "fo_att": 2.0})


def _surfaces(c, gains, e):
    """The position loop's s at a state whose errors are ``e`` (x, y, z), the rest at hover."""
    sim = simulate.Simulator(c, references.builtin("AGILE"))
    x = np.zeros(12)
    x[0:3] = np.array([0.0, 0.0, 1.0]) + e
    step = c.step(0.0, ca.SX(ca.DM(x)), (ca.SX(ca.DM([0, 0, 1, 0])), ca.SX.zeros(4), ca.SX.zeros(4)),
                  ca.SX(ca.DM(c.initial_memory())), ca.SX(ca.DM(sim.params.vector())),
                  ca.SX(ca.DM(c.gain_vector(gains))), 1e-3, sim.params)
    return np.array([float(ca.evalf(step.signals[f"s_{ch}"])) for ch in "xyz"])


def test_vertical_ratios_scale_z_only_and_emax_z_zero_leaves_z_unsaturated():
    c = s1_controller("afotismc")
    e = np.array([0.8, -0.6, 1.0])
    base = _surfaces(c, {}, e)
    assert np.array_equal(_surfaces(c, {"lam1_z": 1.0, "emax_z": 1.0}, e), base)  # ratio 1: the law itself
    doubled = _surfaces(c, {"lam1_z": 2.0}, e)
    assert np.array_equal(doubled[:2], base[:2]) and doubled[2] != base[2]
    sat_all = _surfaces(c, {"emax_pos": 0.1}, e)
    sat_xy = _surfaces(c, {"emax_pos": 0.1, "emax_z": 0.0}, e)
    assert np.array_equal(sat_xy[:2], sat_all[:2]) and sat_xy[2] == base[2] and sat_all[2] != base[2]
    with pytest.raises(ParameterError, match="lam1_z = -1"):
        c.gain_vector({"lam1_z": -1.0})


def _step(c, params, x, mem, gains):
    """One controller step at hover reference (0, 0, 1), numbers in, numbers out."""
    st = c.step(0.0, ca.SX(ca.DM(x)), (ca.SX(ca.DM([0, 0, 1, 0])), ca.SX.zeros(4), ca.SX.zeros(4)),
                ca.SX(ca.DM(mem)), ca.SX(ca.DM(params.vector())), ca.SX(ca.DM(c.gain_vector(gains))), 2e-3, params)
    ev = lambda v: np.asarray(ca.DM(ca.evalf(v))).ravel()  # noqa: E731
    return ev(st.U), ev(st.mem_next), {k: float(ca.evalf(v)) for k, v in st.signals.items()}


def _observer_memory(c, d_pos):
    mem = np.asarray(c.initial_memory(), dtype=float).copy()
    off = 0
    for name, size in c.memory_layout():
        if name == "estimate":
            mem[off + 6] = 1.0  # started
        if name == "observer":
            mem[off + 3:off + 6] = d_pos  # the position loop's d̂
            obs = off
        off += size
    return mem, obs


def test_horizontal_prediction_does_not_scale_with_a_wrong_mass():
    """The observer predicts the horizontal acceleration from the tilt and its own vertical estimate: a
    controller that believes 0.74 or 0.52 kg for a 0.6 kg vehicle, with d̂_z explaining the vertical miss,
    predicts the true horizontal acceleration ``dir_h U1/m_true`` (the model's ``dir_h U1/m`` would be off by
    ``m_true/m``)."""
    from afotis_casadi.model import plant, vehicles
    c = s1_controller("afotismc")
    g, T = {"fo_pos": 2.0}, 2e-3
    x = np.zeros(12)
    x[2], x[3], x[4] = 1.0, 0.1, -0.15  # tilted, at rest (no drag term)
    direction = np.asarray(ca.DM(ca.evalf(plant.translational_direction(x[3], x[4], x[5])))).ravel()
    for m in (0.74, 0.52):
        p = dataclasses.replace(vehicles.params("paper"), m=m)
        U, _, _ = _step(c, p, x, _observer_memory(c, np.zeros(3))[0], g)
        dz = direction[2] * U[0] * (1 / 0.6 - 1 / m)  # the vertical acceleration the model misses
        mem, obs = _observer_memory(c, np.array([0.0, 0.0, dz]))
        U2, nxt, _ = _step(c, p, x, mem, g)  # prediction = measurement (0): no innovation, d̂ stays
        assert U2[0] == U[0]
        a_h = (nxt[obs:obs + 2] - x[6:8]) / T
        assert np.allclose(a_h, direction[0:2] * U[0] / 0.6, rtol=1e-9, atol=0)
        assert not np.allclose(a_h, direction[0:2] * U[0] / m, rtol=1e-3, atol=0)


def test_disturbance_compensation_is_the_estimate_as_known_drift():
    """dc_pos = 1: the position law's virtual control is the one without it minus d̂ (g = 1)."""
    c = s1_controller("afotismc")
    from afotis_casadi.model import vehicles
    p = vehicles.params("paper")
    x = np.zeros(12)
    x[0:3] = [0.02, -0.01, 1.01]
    d = np.array([0.3, -0.2, 0.1])
    mem, obs = _observer_memory(c, d)
    mem[obs:obs + 3] = x[6:9]
    base = {"fo_pos": 2.0}
    _, _, s0 = _step(c, p, x, mem, {**base, "dc_pos": 0.0})
    _, _, s1 = _step(c, p, x, mem, {**base, "dc_pos": 1.0})
    du = np.array([s1[f"u_{a}"] - s0[f"u_{a}"] for a in "xyz"])
    assert np.allclose(du, -d, rtol=0, atol=1e-12)
    _, _, sh = _step(c, p, x, mem, {**base, "dc_pos": 0.5})
    assert np.allclose([sh[f"u_{a}"] - s0[f"u_{a}"] for a in "xyz"], -0.5 * d, rtol=0, atol=1e-12)
