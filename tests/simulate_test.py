import numpy as np
import pytest

from afotis_casadi import controllers, metrics, references, scenarios, simulate
from afotis_casadi.errors import ParameterError, SimulationDiverged
from afotis_casadi.params import NOMINAL


@pytest.fixture(scope="module")
def smc_r155():
    return simulate.Simulator(controllers.get("smc"), references.r155())


@pytest.fixture(scope="module")
def sat_l80():
    return simulate.Simulator(controllers.get("smc-sat"), references.l80())


def test_smc_flies_s1_without_diverging_and_is_deterministic(smc_r155):
    dist = scenarios.get("S1").with_seed(3)
    a = smc_r155.run(disturbances=dist)
    b = smc_r155.run(disturbances=dist)
    c = smc_r155.run(disturbances=scenarios.get("S1").with_seed(4))
    assert a.t.size == 155000 and np.all(np.isfinite(a.x))
    assert metrics.summary(a) == metrics.summary(b)
    assert metrics.iae(a) != metrics.iae(c)  # the seed matters (drag variation)
    # it flies the path: position error stays bounded after take-off
    late = a.t > 5
    assert np.max(np.abs(a.errors[late, :3])) < 1.0
    assert a.x_final[2] < 0.1  # landed at the end of R155


def test_sat_smc_tracks_l80_without_disturbance(sat_l80):
    r = sat_l80.run()
    iae = metrics.iae(r)
    # z includes the 1 m take-off step at t = 0 (≈ 1 m·s); x, y track to centimetres
    assert iae["x"] < 0.5 and iae["y"] < 0.5 and iae["z"] < 2.0
    late = r.t > 5
    assert np.max(np.abs(r.errors[late, :3])) < 0.1


def test_actuator_and_tilt_limits_hold(smc_r155):
    r = smc_r155.run(duration=30, disturbances=scenarios.get("S1").with_seed(0))
    U = r.U
    assert U[:, 0].min() >= 0 and U[:, 0].max() <= NOMINAL.U1_max + 1e-12
    assert np.abs(U[:, 1:3]).max() <= 0.5 + 1e-12 and np.abs(U[:, 3]).max() <= 0.05 + 1e-12
    assert np.abs(r["phi_cmd"]).max() <= 0.5 + 1e-12 and np.abs(r["theta_cmd"]).max() <= 0.5 + 1e-12


def test_rk4_and_euler_agree_to_first_order():
    c = controllers.get("smc-sat")
    ref = references.l80()
    runs = {}
    for integ, h in (("euler", 1e-3), ("euler", 5e-4), ("rk4", 1e-3)):
        runs[(integ, h)] = simulate.Simulator(c, ref, h=h, integrator=integ).run(duration=6.0)
    end = lambda r: r.x_final[:3]
    d1 = np.abs(end(runs[("euler", 1e-3)]) - end(runs[("rk4", 1e-3)])).max()
    d2 = np.abs(end(runs[("euler", 5e-4)]) - end(runs[("rk4", 1e-3)])).max()
    assert d1 < 5e-3 and d2 < d1  # Euler converges towards RK4 as h shrinks


def test_divergence_names_time_and_state(sat_l80):
    x0 = np.zeros(12)
    x0[2], x0[3], x0[9] = 1.0, 1.5, 50.0  # roll 1.5 rad at 50 rad/s: crosses π/2 in the 2nd step
    with pytest.raises(SimulationDiverged) as exc:
        sat_l80.run(duration=1.0, x0=x0)
    assert exc.value.state == "phi"
    assert exc.value.t == pytest.approx(0.002)
    assert "t = 0.002 s" in str(exc.value)


def test_divergence_detector_flags_first_non_finite():
    Xs = np.zeros((10, 20))
    Xs[6, 8] = np.nan
    Xs[7, 1] = np.inf
    with pytest.raises(SimulationDiverged) as exc:
        simulate._check_divergence(Xs, np.arange(10) * 0.1)
    assert exc.value.state == "dz" and exc.value.t == pytest.approx(0.6)


def test_ground_contact_keeps_z_nonnegative():
    ref = references.waypoints([dict(t=0, x=0, y=0, z=-1), dict(t=3, x=0, y=0, z=-1)])
    r = simulate.Simulator(controllers.get("smc-sat"), ref).run()
    assert r["z"].min() == 0.0
    assert np.all(r["dz"][r["z"] == 0] >= 0)


def test_chunking_does_not_change_results():
    c, ref = controllers.get("smc"), references.r155()
    dist = scenarios.get("S1").with_seed(1)
    a = simulate.Simulator(c, ref, chunk=777).run(duration=5.0, disturbances=dist)
    b = simulate.Simulator(c, ref, chunk=5000).run(duration=5.0, disturbances=dist)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.record, b.record)


def test_parametric_uncertainty_changes_plant_not_controller(smc_r155):
    dist = scenarios.get("S2").with_seed(2)
    r = smc_r155.run(duration=2.0, disturbances=dist)
    assert r.info["true_params"]["m"] != NOMINAL.m


@pytest.mark.parametrize("kw, needle", [(dict(h=0.0), "step size h"), (dict(h=-1e-3), "step size h"),
                                        (dict(integrator="rk5"), "unknown integrator")])
def test_bad_simulator_settings(kw, needle):
    with pytest.raises(ParameterError, match=needle):
        simulate.Simulator(controllers.get("smc"), references.l80(), **kw)


def test_bad_run_settings(sat_l80):
    with pytest.raises(ParameterError, match="duration"):
        sat_l80.run(duration=-1)
    with pytest.raises(ParameterError, match="no gain 'lam'"):
        sat_l80.run(duration=1, gains={"lam": 1.0})
    with pytest.raises(ParameterError, match="outside its domain"):
        sat_l80.run(duration=1, gains={"lam_pos": -1.0})
    with pytest.raises(ParameterError, match="initial state"):
        sat_l80.run(duration=1, x0=np.zeros(5))


def test_result_lookup_errors(sat_l80):
    r = sat_l80.run(duration=0.01)
    with pytest.raises(KeyError, match="no signal 'nope'"):
        r["nope"]


def test_no_wind_drag_without_dryden():
    # a vertical descent with no disturbance: the plant's z̈ is exactly U1/m − g − (K3/m) ż
    r = simulate.Simulator(controllers.get("fotismc"), references.land()).run(duration=8.0)
    zdd = np.diff(r["dz"]) / 1e-3
    model = r["U1"][:-1] / NOMINAL.m - NOMINAL.g - NOMINAL.K3 / NOMINAL.m * r["dz"][:-1]
    assert np.max(np.abs(zdd - model)) < 1e-9
