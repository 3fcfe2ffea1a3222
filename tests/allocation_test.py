"""The allocation's priority (roll/pitch, then thrust, then yaw) on constructed demands, anti-windup's holds, and
the limits a generated header states."""
import re

import casadi as ca
import numpy as np
import pytest

from afotis_casadi.codegen.function import controller_function
from afotis_casadi.codegen.generate import generate, vehicle_limits
from afotis_casadi.control import controllers
from afotis_casadi.control.windup import hold_integrators
from afotis_casadi.model import allocation, vehicles
from afotis_casadi.model.params import QuadParams

LOADED = vehicles.params("crazyflie-loaded")
F_LO, F_HI = 0.0128, 0.12  # the preset's per-rotor thrust range, N (its TOML)


def _mixer(p):
    """[T, τx, τy, τz] = F f, written out from the geometry (x configuration, spins + − + −)."""
    a = p.l / np.sqrt(2)
    x = np.array([a, a, -a, -a])
    y = np.array([a, -a, -a, a])
    return np.vstack([np.ones(4), y, -x, p.d / p.b * np.array([1, -1, 1, -1])])


def _alloc(w, p=LOADED):
    wd, f, at = allocation.allocation_function(p)(np.asarray(w, float))
    return np.asarray(wd).ravel(), np.asarray(f).ravel(), np.asarray(at).ravel()


def test_preset_limits_follow_from_its_rotors():
    assert LOADED.rotor_thrust_range == (F_LO, F_HI)
    assert LOADED.lim.U1_max == pytest.approx(4 * F_HI, rel=1e-12)
    assert LOADED.thrust_to_torque == pytest.approx(0.00735, rel=1e-12)
    assert LOADED.lim.U1_max / (LOADED.m * LOADED.g) == pytest.approx(1.49, abs=0.005)
    np.testing.assert_allclose(LOADED.force_mixer(), _mixer(LOADED), rtol=1e-12)


def test_a_wrench_the_rotors_can_give_passes_unchanged():
    rng = np.random.default_rng(1)
    F = _mixer(LOADED)
    for _ in range(200):
        f = rng.uniform(F_LO + 0.01 * F_HI, F_HI * 0.99, 4)
        w = F @ f
        wd, fd, at = _alloc(w)
        assert np.array_equal(wd, w)
        np.testing.assert_allclose(fd, f, rtol=1e-9, atol=1e-12)
        assert not at.any()


def test_every_demand_ends_in_range_and_the_delivered_wrench_is_the_rotors():
    rng = np.random.default_rng(2)
    F = _mixer(LOADED)
    for _ in range(500):
        w = rng.uniform([-0.2, -0.02, -0.02, -0.004], [0.8, 0.02, 0.02, 0.004])
        wd, f, _ = _alloc(w)
        assert np.all(f >= F_LO - 1e-12) and np.all(f <= F_HI + 1e-12), (w, f)
        np.testing.assert_allclose(F @ f, wd, rtol=1e-9, atol=1e-12)


def test_roll_is_kept_and_thrust_given_up():
    w = np.array([0.47, 0.006, 0.0, 0.0])  # near full thrust with a large roll moment
    wd, f, at = _alloc(w)
    assert wd[1] == w[1] and wd[2] == 0  # roll kept exactly
    assert wd[0] < w[0]  # the thrust gives way ...
    assert f.max() == pytest.approx(F_HI, rel=1e-12)  # ... just enough: the top rotors at their bound
    assert at.sum() >= 1


def test_roll_and_pitch_beyond_the_span_are_scaled_in_their_direction():
    w = np.array([0.3, 0.01, 0.01, 0.0])
    wd, f, _ = _alloc(w)
    assert wd[1] / wd[2] == pytest.approx(1.0, rel=1e-12)  # the direction kept
    assert wd[1] < w[1]
    assert f.max() == pytest.approx(F_HI, rel=1e-9) and f.min() == pytest.approx(F_LO, rel=1e-9)  # the full span


def test_yaw_is_given_up_first_and_alone():
    w = np.array([0.3, 0.002, -0.001, 0.004])
    wd, f, _ = _alloc(w)
    np.testing.assert_array_equal(wd[:3], w[:3])  # thrust, roll and pitch kept exactly
    assert 0 < wd[3] < w[3]
    assert f.max() == pytest.approx(F_HI, rel=1e-9) or f.min() == pytest.approx(F_LO, rel=1e-9)


def test_a_thrust_below_idle_is_raised_to_it():
    wd, f, at = _alloc([0.01, 0.0, 0.0, 0.0])
    assert wd[0] == pytest.approx(4 * F_LO, rel=1e-12)
    np.testing.assert_allclose(f, F_LO, rtol=1e-12)
    assert at.all()


def test_an_ideal_actuator_keeps_its_box():
    p = QuadParams()
    wd, f, at = _alloc([3 * p.m * p.g, 1.0, -0.1, 0.01], p)
    np.testing.assert_allclose(wd, [p.lim.U1_max, p.lim.U2_max, -0.1, 0.01])
    assert list(at) == [1, 1, 0, 0]


def test_hold_integrators_holds_only_what_winds_up():
    m, e, exc = ca.SX.sym("m", 2), ca.SX.sym("e", 2), ca.SX.sym("x", 2)
    u = -3 * m - e  # an integral term: m grows with e, u falls with m
    upd, held = hold_integrators(u, {"i": m}, {"i": m + 0.1 * e}, {"i": (0, 1)}, exc)
    f = ca.Function("f", [m, e, exc], [upd["i"], held])
    # channel 0: u cut from below (excess < 0) while m grows (pushes u down further): held; channel 1: cut, but
    # the update moves u back inside (excess > 0, m grows, u falls): integrates
    nxt, n = f([1.0, 1.0], [1.0, 1.0], [-0.5, 0.5])
    assert list(np.asarray(nxt).ravel()) == [1.0, 1.1] and float(n) == 1
    nxt, n = f([1.0, 1.0], [1.0, -1.0], [0.0, 0.0])  # nothing cut: the plain update, exactly
    assert list(np.asarray(nxt).ravel()) == [1.1, 0.9] and float(n) == 0


def _psi_integrators(ctrl, layout):
    """The indices in the memory of the ψ channel's integrating operator states."""
    start = 0
    for name, size in layout:
        if name == "op_att":
            break
        start += size
    per = ctrl.attitude.surface.settings.n_state(-1)
    return [start + 2 * per + i for i in ctrl.attitude.surface.settings.integrating_states(-1)]


@pytest.mark.parametrize("on", [1.0, 0.0])
def test_anti_windup_holds_while_saturated_and_releases_after(on):
    ctrl = controllers.get("fotismc", tuned=False)
    f, mem0, layout = controller_function(ctrl, {"antiwindup": on, "yaw_shaper": 0.0}, h=1e-3)
    idx = _psi_integrators(ctrl, layout)
    assert idx
    x = np.zeros(12)
    x[2] = 1.0
    ref = np.zeros(12)
    ref[2], ref[3] = 1.0, 1.0  # a 1 rad yaw error at rest: the yaw moment saturates
    mem = mem0.copy()
    U4max = QuadParams().lim.U4_max
    trace = []
    for k in range(200):
        U, mem_next, _ = f(x, ref, mem, k * 1e-3)
        trace.append((abs(float(U[3])), np.asarray(mem_next).ravel()[idx] - mem[idx]))
        mem = np.asarray(mem_next).ravel()
    sat = [d for u, d in trace if u >= U4max * (1 - 1e-12)]
    assert len(sat) > 100
    moved = max(np.abs(d).max() for d in sat)
    if on:
        assert moved == 0  # held through the saturation
    else:
        assert moved > 0
    ref[3] = 1e-4  # now at the target: the held integral left nothing wound up, the moment is free
    U, mem_next, _ = f(x, ref, mem, 0.2)
    if on:  # the integrators run again
        assert abs(float(U[3])) < U4max
        assert np.abs(np.asarray(mem_next).ravel()[idx] - mem[idx]).max() > 0
    else:  # the wound-up integral keeps the moment at its limit (what anti-windup prevents)
        assert abs(float(U[3])) >= U4max * (1 - 1e-12)


def test_generated_header_states_the_vehicles_limits(tmp_path):
    out = generate(controllers.get("afotismc", vehicle="crazyflie"), tmp_path / "cf", params=LOADED, h=0.002,
                   moments="body")
    header = (out / "afotis_ctrl.h").read_text()
    defines = dict(re.findall(r"#define AFOTIS_([A-Z0-9_]+) (\S+)", header))
    expected = {"U1_MAX": 4 * F_HI, "ROTOR_THRUST_MIN": F_LO, "ROTOR_THRUST_MAX": F_HI, "TILT_MAX": 0.8,
                "THRUST_TO_TORQUE": LOADED.d / LOADED.b, "ARM": LOADED.l, "U2_MAX": LOADED.lim.U2_max,
                "U4_MAX": LOADED.lim.U4_max}
    for name, value in expected.items():
        assert float(defines[name]) == pytest.approx(value, rel=1e-12), name
    import json
    meta = json.loads((out / "controller.json").read_text())
    assert {k: v["value"] for k, v in meta["limits"].items()} == \
        {k: v for k, v in vehicle_limits(LOADED).items() if v is not None}
    assert meta["limits"]["rotor_thrust_max"]["unit"].startswith("N")


def test_the_loaded_preset_flies_its_own_sets_else_the_crazyflies_and_says_so():
    """crazyflie-loaded ships sets of its own for the four laws (the crazyflie sets diverge on its S5), tuned
    alike (one protocol), and the provenance says so."""
    commands = set()
    for name in ("smc", "fogsmc", "fotismc", "afotismc"):
        loaded, cf = (controllers.get(name, vehicle=v) for v in ("crazyflie-loaded", "crazyflie"))
        assert loaded.gains() != cf.gains() and loaded.provenance["source"].endswith("for crazyflie-loaded")
        assert loaded.provenance["problem"]["vehicle"] == "crazyflie-loaded"
        commands.add(loaded.provenance["command"].replace(name, "NAME"))
    assert len(commands) == 1  # one protocol for every law
    # a law without a set of its own there looks in the preset's [about] gains (crazyflie)
    assert controllers.tuned_path("smc-sat", "ga", "crazyflie-loaded").parent.name == "crazyflie"
