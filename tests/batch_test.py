"""Batch evaluation: the same numbers serially, on processes and on Dask; clear errors; costs."""
import numpy as np
import pytest

from afotis_casadi.control import controllers
from afotis_casadi.errors import ParameterError
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import batch, metrics, simulate

JOBS = [batch.Job.make("smc", "S1", seed, duration=0.5, effort=0.01) for seed in range(3)] + \
       [batch.Job.make("fotismc", "S2", 5, {"lam1_pos": 3.0}, duration=0.5)]


def test_job_metrics_equal_a_direct_simulation():
    r = batch.run_job(JOBS[3])
    sim = simulate.Simulator(controllers.get("fotismc"), references.r155())
    direct = sim.run(duration=0.5, disturbances=scenarios.get("S2").with_seed(5), gains={"lam1_pos": 3.0})
    assert r["IAE"] == metrics.iae(direct) and r["ISI"] == metrics.isi(direct)
    assert r["cost"] == pytest.approx(sum(r["IAE"].values()), rel=1e-15)  # effort weight 0


def test_effort_integral_analytic():
    U = np.tile([2.0, 0.1, -0.2, 0.3], (100, 1))
    # ((2 − 1.5)² + 0.01 + 0.04 + 0.09) · 100 · 0.01
    assert batch.effort_integral(U, 0.01, 1.5) == pytest.approx(0.39, rel=1e-12)
    assert batch.cost({"x": 1.0, "y": 2.0}, 0.39, 10.0) == pytest.approx(6.9)


def test_processes_give_the_serial_numbers():
    serial = batch.Evaluator().map(JOBS)
    seen = []
    with batch.Evaluator(workers=2) as ev:
        assert ev.backend == "processes"
        par = ev.map(JOBS, progress=lambda done, total: seen.append((done, total)))
    assert [r["cost"] for r in par] == [r["cost"] for r in serial]
    assert [r["IAE"] for r in par] == [r["IAE"] for r in serial]
    assert seen[-1] == (4, 4) and len(seen) == 4


def test_dask_local_cluster_gives_the_serial_numbers():
    distributed = pytest.importorskip("distributed")
    serial = batch.Evaluator().map(JOBS)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster:
        with batch.Evaluator(dask=cluster.scheduler_address) as ev:
            assert ev.backend == "dask"
            res = ev.map(JOBS)
    assert [r["cost"] for r in res] == [r["cost"] for r in serial]


def test_unreachable_dask_and_bad_workers_are_clear_errors():
    with pytest.raises(ParameterError, match="cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'"):
        batch.Evaluator(dask="tcp://127.0.0.1:9", timeout=1)
    with pytest.raises(ParameterError, match="tcp://HOST:PORT"):
        batch.Evaluator(dask="localhost")
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ParameterError, match="workers"):
            batch.Evaluator(workers=bad)


def test_diverged_run_is_ranked_not_raised():
    # near-zero attitude gains: the vehicle tips over within a second
    job = batch.Job.make("smc", "S1", 0, {"lam_att": 0.01, "k_att": 0.01}, duration=5.0)
    r = batch.run_job(job)
    assert r["diverged"].startswith("simulation diverged at t = ")
    assert "state phi" in r["diverged"] or "state theta" in r["diverged"]  # tipped over in roll or pitch
    t_div = float(r["diverged"].split("t = ")[1].split(" s")[0])
    assert r["cost"] == pytest.approx(batch.DIVERGED_COST * (2 - t_div / 5.0), rel=1e-3)
    later = batch.run_job(batch.Job.make("smc", "S1", 0, {"lam_att": 0.1, "k_att": 0.1}, duration=5.0))
    if later["diverged"]:
        assert (later["cost"] < r["cost"]) == (float(later["diverged"].split("t = ")[1].split(" s")[0]) > t_div)


def test_plant_parameter_sweep():
    # heavier true vehicle, same controller: hover needs more thrust, so ISI U1 grows with m (≈ m²)
    jobs = [batch.Job.make("afotismc", "S1", 0, plant={"m": m}, duration=3.0) for m in (0.6, 0.74, 0.9)]
    isi = [r["ISI"]["U1"] for r in batch.Evaluator().map(jobs)]
    assert isi[0] < isi[1] < isi[2]
    assert isi[2] / isi[0] == pytest.approx((0.9 / 0.6) ** 2, rel=0.1)
    nominal = batch.run_job(batch.Job.make("afotismc", "S1", 0, duration=3.0))
    assert isi[1] == pytest.approx(nominal["ISI"]["U1"], rel=1e-12)  # m = nominal reproduces the plain run
    with pytest.raises(ParameterError, match="unknown parameter 'mass'"):
        batch.run_job(batch.Job.make("smc", "S1", 0, plant={"mass": 1.0}, duration=0.1))


@pytest.mark.parametrize("reply", [None, b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nhi", b"\xff" * 64,
                                   b"\x01" + b"\x00" * 7 + b"\xff" * 8 + b"junk"])
def test_a_peer_that_is_not_a_dask_scheduler_is_named_not_waited_for(reply):
    """A peer that accepts and never speaks (silent), answers HTTP, or sends a junk handshake (frame lengths
    that once made distributed try to allocate 3 EiB): one message within 10 s, never a hang."""
    pytest.importorskip("distributed")
    import socket
    import threading
    import time
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(4)
    held = []

    def serve():
        while True:
            try:
                conn, _ = listener.accept()
            except OSError:
                return
            held.append(conn)
            if reply is not None:
                try:
                    conn.sendall(reply)
                except OSError:
                    pass
    threading.Thread(target=serve, daemon=True).start()
    try:
        t0 = time.perf_counter()
        with pytest.raises(ParameterError, match=r"did not answer within 3 s|is not a Dask scheduler|cannot reach"):
            batch.Evaluator(dask=f"tcp://127.0.0.1:{listener.getsockname()[1]}", timeout=1.0)
        assert time.perf_counter() - t0 < 10
    finally:
        for conn in held:
            conn.close()
        listener.close()


def test_a_body_moment_job_flies_what_simulate_flies_with_body_moments():
    """``Job.moments`` reaches the simulator: the batch metrics of a body-moment run are ``simulate``'s, and
    differ from the Euler-torque run of the same job (S5's sensor noise enters the body map)."""
    from afotis_casadi import tuning
    from afotis_casadi.control import controllers
    from afotis_casadi.errors import ParameterError
    from afotis_casadi.model import scenarios, vehicles
    from afotis_casadi.sim import metrics, simulate
    job = batch.Job.make("fotismc", "S5", 1, duration=2.0, vehicle="crazyflie", moments="body")
    r = batch.run_job(job)
    sim = simulate.Simulator.for_scenario(controllers.get("fotismc", vehicle="crazyflie"), scenarios.get("S5"),
                                          params=vehicles.params("crazyflie"), moments="body")
    ref = metrics.iae(sim.run(duration=2.0, disturbances=scenarios.get("S5").with_seed(1), record="metrics"))
    assert r["IAE"] == ref
    euler = batch.run_job(batch.Job.make("fotismc", "S5", 1, duration=2.0, vehicle="crazyflie"))
    assert euler["IAE"] != r["IAE"]
    problem = tuning.TuningProblem("fotismc", scenarios=("S5",), vehicle="crazyflie", moments="body")
    assert {j.moments for j in problem.jobs({})} == {"body"} and problem.as_dict()["moments"] == "body"
    with pytest.raises(ParameterError, match="moments"):
        tuning.TuningProblem("fotismc", moments="yaw")


def test_rotor_time_at_limit_is_the_records_and_reaches_the_cost():
    """The batch metric ``rotor_at_limit`` is the full record's share of steps with a rotor at a bound (two
    computations), the cost adds ``w_rotor · max(0, share − saturation_limit)`` (analytic), and the NLP refuses
    the term (a fraction of time is piecewise constant in the gains)."""
    from afotis_casadi import tuning
    from afotis_casadi.model import vehicles
    from afotis_casadi.tuning import nlp
    ctrl = controllers.get("afotismc", vehicle="crazyflie-loaded")
    sim = simulate.Simulator.for_scenario(ctrl, scenarios.get("STEP"), params=vehicles.params("crazyflie-loaded"),
                                          moments="body")
    full = sim.run(duration=3.0, disturbances=scenarios.get("STEP").with_seed(0))
    share = float(np.mean(full.series("at_limit") > 0))
    assert share > 0.01  # the thrust-limited airframe's step does reach its rotors' edge with this set
    base = batch.Job.make("afotismc", "STEP", 0, duration=3.0, vehicle="crazyflie-loaded", moments="body")
    weighted = batch.Job.make("afotismc", "STEP", 0, duration=3.0, vehicle="crazyflie-loaded", moments="body",
                              rotor_saturation=2.0, saturation_limit=0.01)
    a, b = batch.run_job(base), batch.run_job(weighted)
    assert a.rotor_at_limit == b.rotor_at_limit == share
    assert b.cost - a.cost == pytest.approx(2.0 * (share - 0.01), rel=1e-12)
    assert batch.cost({"x": 1.0}, 0.0, 0.0, w_rotor=3.0, rotor_fraction=0.005, saturation_limit=0.01) == 1.0
    problem = tuning.TuningProblem("afotismc", scenarios=("STEP",), vehicle="crazyflie-loaded", rotor_saturation=2.0)
    assert {j.rotor_saturation for j in problem.jobs({})} == {2.0} and problem.as_dict()["rotor_saturation"] == 2.0
    with pytest.raises(ParameterError, match="rotors' time-at-limit"):
        nlp.check_nlp(problem)
    with pytest.raises(ParameterError, match="rotor saturation weight must be"):
        tuning.TuningProblem("afotismc", rotor_saturation=-1.0)
