import numpy as np
import pytest
from s1_sets import s1_controller

from afotis_casadi.control import controllers
from afotis_casadi.errors import ParameterError, SimulationDiverged
from afotis_casadi.model import references, scenarios
from afotis_casadi.model.params import NOMINAL
from afotis_casadi.sim import metrics, simulate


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


@pytest.mark.parametrize("case", ["tilt", "non-finite"])
def test_compiled_loop_stops_where_the_vm_reports_divergence(case, tmp_path, monkeypatch):
    """The C loop's own state watch (it stops at the first bad row) reports the same time, state and value
    as the VM's check, for a tilt beyond π/2 and for a non-finite state in mid-chunk."""
    from afotis_casadi.sim import compiled
    if compiled.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("AFOTIS_CACHE_DIR", str(tmp_path / "cache"))
    x0 = np.zeros(12)
    if case == "tilt":
        x0[2], x0[3], x0[9] = 1.0, 1.45, 20.0  # roll 1.45 rad at 20 rad/s: crosses π/2 after ~6 steps
    else:
        x0[2], x0[11] = 1.0, 1e200  # yaw rate 1e200: its square overflows, dpsi = -inf after one step
    got = []
    for jit in (False, True):
        sim = simulate.Simulator(controllers.get("smc-sat"), references.l80(), jit=jit, chunk=50)
        with pytest.raises(SimulationDiverged) as exc:
            sim.run(duration=1.0, x0=x0)
        got.append((exc.value.t, exc.value.state, str(exc.value)))
    assert got[0] == got[1] and got[0][1] == ("phi" if case == "tilt" else "dpsi")
    if case == "tilt":
        assert 0.003 < got[0][0] < 0.05  # inside the first chunk, not at its end


def test_inlined_fmax_fmin_equal_libm_bit_for_bit(tmp_path, monkeypatch):
    """The expressions the compiled loop uses for CasADi's fmax/fmin return what libm's do, bit for bit,
    on NaNs, infinities, subnormals and random pairs (including ties). Two exceptions IEEE 754 leaves open:
    fmax(0, −0) may be either zero (glibc's own answer differs between a direct call and a call through a
    pointer) and two NaNs give a NaN of either payload."""
    import ctypes

    from afotis_casadi.sim import compiled, csource
    if compiled.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("AFOTIS_CACHE_DIR", str(tmp_path / "cache"))
    src = "#include <math.h>\n" + "".join(
        f"double {n}_lib(double x, double y) {{ return {n}(x, y); }}\n"
        f"double {n}_expr(double x, double y) {{ return {e}; }}\n"
        for n, e in (("fmax", csource.FMAX_EXACT), ("fmin", csource.FMIN_EXACT)))
    lib = ctypes.CDLL(str(compiled.build_library("minmax_check", src)))
    special = [0.0, -0.0, 1.0, -1.0, np.nan, -np.nan, np.inf, -np.inf, 5e-324, -5e-324, 1e308]
    rng = np.random.default_rng(0)
    pairs = [(a, b) for a in special for b in special] + [tuple(v) for v in rng.normal(size=(500, 2))]
    pairs += [(v, v) for v in rng.normal(size=50)]
    bits = lambda v: np.float64(v).tobytes()
    for n in ("fmax", "fmin"):
        f, g = getattr(lib, f"{n}_lib"), getattr(lib, f"{n}_expr")
        for fn in (f, g):
            fn.restype, fn.argtypes = ctypes.c_double, [ctypes.c_double, ctypes.c_double]
        bad = [(a, b) for a, b in pairs if bits(f(a, b)) != bits(g(a, b))
               and not (a == b == 0.0 and g(a, b) == 0.0) and not (np.isnan(a) and np.isnan(b) and np.isnan(g(a, b)))]
        assert not bad, (n, bad[:5])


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


def test_compiled_loop_is_bit_identical_to_the_vm(tmp_path, monkeypatch):
    """The rolled-out loop compiled with the C compiler (the CLI's default) gives exactly the VM's numbers,
    with a padded last chunk, and on a realistic loop (motors, sampling, delay, noise)."""
    from afotis_casadi.model import vehicles
    from afotis_casadi.sim import compiled
    if compiled.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("AFOTIS_CACHE_DIR", str(tmp_path / "cache"))
    cases = [(controllers.get("afotismc"), references.r155(), NOMINAL, scenarios.get("S1"), 12.3),
             (controllers.get("fotismc", vehicle="crazyflie"), references.agile(), vehicles.params("crazyflie"),
              scenarios.get("S5"), 3.1)]
    for ctrl, ref, params, scen, T in cases:
        runs = []
        for jit in (False, True):
            sim = simulate.Simulator(ctrl, ref, params=params, loop=scen.loop, jit=jit, chunk=5000)
            runs.append(sim.run(duration=T, disturbances=scen.with_seed(4)))
        assert sim.jit and sim.timing["compile_s"] > 0 and sim.timing["steps"] == runs[0].t.size
        assert np.array_equal(runs[0].x, runs[1].x) and np.array_equal(runs[0].record, runs[1].record)
        assert np.array_equal(runs[0].x_final, runs[1].x_final)
    assert list((tmp_path / "cache").glob("*.so")) and not list((tmp_path / "cache").glob(".build-*"))


@pytest.mark.parametrize("jit", [False, True])
def test_switches_left_out_of_the_graph_fly_the_same_numbers(jit):
    """A step built with its zero switch gains as constants (filters, widths) is smaller and flies the same
    flight bit for bit; a set that turns one of them on is refused by that simulator."""
    from afotis_casadi.model import vehicles
    cf = vehicles.params("crazyflie")
    for ctrl, params, scen, T in ((controllers.get("afotismc"), NOMINAL, scenarios.get("S1"), 6.0),
                                  (controllers.get("fotismc", vehicle="crazyflie"), cf, scenarios.get("S5"), 3.0)):
        off = ctrl.switches_off()
        g = ctrl.gains()
        specs = dict(ctrl.gain_specs())
        assert off and all(specs[n].switch and g[n] == 0 for n in off)
        assert [n for n, sp in specs.items() if sp.switch and g[n] == 0 and n not in off] == []
        full, lean = (simulate.Simulator.for_scenario(ctrl, scen, params=params, jit=jit, off=o) for o in ((), off))
        assert lean.step.n_instructions() < full.step.n_instructions()
        a, b = (s.run(duration=T, disturbances=scen.with_seed(2)) for s in (full, lean))
        assert np.array_equal(a.x, b.x) and np.array_equal(a.record, b.record)
        with pytest.raises(ParameterError, match=f"built with {off[0]} = 0"):
            lean.run(duration=0.01, gains={off[0]: 0.01})
    with pytest.raises(ParameterError, match="'lam1_att' is not a switch gain"):
        simulate.Simulator(controllers.get("afotismc"), references.r155(), off=("lam1_att",))


def test_second_process_loads_the_cached_loop(tmp_path):
    """`afotis simulate` twice: the second run finds the libraries the first compiled (no new library, and a
    fraction of the first's compile time), with the same numbers."""
    import json
    import os
    import subprocess
    import sys

    from afotis_casadi.sim import compiled
    if compiled.compiler() is None:
        pytest.skip("no C compiler")
    env = {**os.environ, "AFOTIS_CACHE_DIR": str(tmp_path / "cache")}
    out, libs = [], []
    for _ in range(2):
        p = subprocess.run([sys.executable, "-m", "afotis_casadi", "simulate", "--controller", "fogsmc",
                            "--duration", "2", "--json", "--quiet"], capture_output=True, text=True, env=env,
                           cwd=tmp_path, timeout=300)
        assert p.returncode == 0, p.stderr
        out.append(json.loads(p.stdout))
        libs.append(sorted(p.name for p in (tmp_path / "cache").glob("*.so")))
    # the closed loop and the reference's sampler, compiled by the first run and only loaded by the second
    assert libs[0] == libs[1] and len(libs[0]) == 2 and any("_sampler_" in n for n in libs[0])
    assert out[0]["IAE"] == out[1]["IAE"]
    t1, t2 = out[0]["timing"], out[1]["timing"]
    assert t1["compiled"] and t2["compiled"] and t1["steps"] == t2["steps"] == 2000
    assert t2["compile_s"] < t1["compile_s"] / 3, (t1, t2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache"]  # nothing written to the working folder


@pytest.mark.parametrize("jit", [False, True])
def test_decimated_and_metrics_only_runs_keep_the_full_metrics(jit):
    """record=N keeps every N-th row exactly; record=N and record="metrics" give exactly the full run's
    metrics (the columns metrics read are kept at every step), with a fraction of the memory."""
    from afotis_casadi.sim import compiled
    if jit and compiled.compiler() is None:
        pytest.skip("no C compiler")
    sim = simulate.Simulator(controllers.get("afotismc"), references.r155(), jit=jit, chunk=3000)
    d = scenarios.get("S2").with_seed(2)
    full = sim.run(duration=10.05, disturbances=d)
    dec = sim.run(duration=10.05, disturbances=d, record=7)
    only = sim.run(duration=10.05, disturbances=d, record="metrics")
    assert np.array_equal(dec.t, full.t[::7]) and np.array_equal(dec.x, full.x[::7])
    assert np.array_equal(dec.record, full.record[::7]) and np.array_equal(dec.x_final, full.x_final)
    assert np.array_equal(only.memory_final, full.memory_final) and only.record.shape[0] == 0
    import json
    ref = json.dumps(metrics.summary(full))  # as text: NaN (a channel that never reached) equals NaN
    for r in (dec, only):
        assert json.dumps(metrics.summary(r)) == ref
        # the metric columns (inputs, errors, s, k̂) are under half of the record; the rest is every 7th row
        assert sum(v.nbytes for v in r.full.values()) < 0.5 * full.record.nbytes
    assert dec.record.shape[0] == -(-full.t.size // 7)
    with pytest.raises(ParameterError, match="record must be 'full', 'metrics' or a decimation N >= 1, got 0"):
        sim.run(duration=1, record=0)


def test_memory_check_counts_what_the_run_keeps(monkeypatch):
    """The up-front memory estimate follows ``record``: with room for the metric columns but not for every
    row, a full run is refused (naming --decimate and metrics-only) and a metrics-only run flies."""
    sim = simulate.Simulator(controllers.get("smc"), references.l80())
    n = 2000
    full, lean = sim._memory_needed(n, 1), sim._memory_needed(n, None)
    assert lean < sim._memory_needed(n, 10) < full
    monkeypatch.setattr(simulate, "_available_memory", lambda: (full + lean) / 2 / 0.8)
    with pytest.raises(ParameterError, match=r"--decimate N\) or only what the metrics read"):
        sim.run(duration=n * sim.h)
    r = sim.run(duration=n * sim.h, record="metrics")
    assert r.full["U1"].size == n


def test_compiled_reference_samples_equal_the_vm_bit_for_bit():
    """The compiled sampler of a reference (what a compiled run uses) gives exactly CasADi's map, over all
    of R155 at 1 ms and its breaks (piecewise switches, exp and trig pieces)."""
    from afotis_casadi.sim import compiled
    if compiled.compiler() is None:
        pytest.skip("no C compiler")
    ref = references.r155()
    t = np.concatenate([np.arange(155000) * 1e-3, np.array(ref.breaks, float)])
    vm = ref.evaluate(t)
    cc = compiled.Sampler(ref.function()).sample(t)
    assert all(np.array_equal(a, b) for a, b in zip(vm, cc))


def test_a_light_save_keeps_float64_when_float32_cannot_hold_the_values(tmp_path):
    """A record with a value beyond float32 (a flight gone wild) is not cast to inf: the file stays float64
    and says so; an ordinary one is float32."""
    import json
    r = simulate.Simulator(controllers.get("smc-sat"), references.r155()).run(duration=0.05)
    r.save(tmp_path / "a.npz", every=10, dtype=np.float32)
    r.record[3, 0] = 1e300
    r.save(tmp_path / "b.npz", every=1, dtype=np.float32)
    a, b = np.load(tmp_path / "a.npz"), np.load(tmp_path / "b.npz")
    assert a["record"].dtype == np.float32 and json.loads(str(a["info"]))["saved"]["dtype"] == "float32"
    assert b["record"].dtype == np.float64 and b["record"][3, 0] == 1e300
    assert json.loads(str(b["info"]))["saved"] == {"every": 1, "dtype": "float64"}


def _divisions(f, first_constant=4):
    """(divisions by a state-dependent value, divisions of a state-dependent value by one that depends only
    on inputs first_constant… and constants) of an SX Function, read from its instruction list
    (independent of the pass under test)."""
    import casadi as ca
    fixed, by_state, by_constant = {}, 0, 0
    for k in range(f.n_instructions()):
        op, i, o = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            fixed[o[0]] = i[0] >= first_constant
        elif op == ca.OP_CONST:
            fixed[o[0]] = True
        elif op != ca.OP_OUTPUT:
            if op == ca.OP_DIV:
                by_state += not fixed[i[1]]
                by_constant += fixed[i[1]] and not fixed[i[0]]
            fixed[o[0]] = all(fixed[j] for j in i)
    return by_state, by_constant


@pytest.mark.parametrize("name", ["afotismc", "fogsmc"])
def test_hoisted_step_divides_by_no_constant_and_flies_the_same_law(name):
    """Every division by a parameter or gain leaves the step (a multiplication by a hoisted reciprocal), and
    the hoisted step equals the step it came from to a rounding: on random states and on a 2 s flight."""
    import casadi as ca

    from afotis_casadi.model import vehicles
    from afotis_casadi.model.loop import TYPICAL, LoopSettings
    from afotis_casadi.sim import hoisting
    c = controllers.get(name, tuned="hand")
    # anti-windup off: its hold is a jump of one update, so a rounding apart where it starts parts the two
    # flights by more than the bound below at once (it is tested on its own: tests/allocation_test.py)
    c.defaults = {**c.defaults, "antiwindup": 0.0}
    sim = simulate.Simulator(c, references.r155(), params=vehicles.params("crazyflie"),
                             loop=LoopSettings(0.002, 1, TYPICAL))
    before = _divisions(sim.step)
    after = _divisions(sim._step_hoisted, first_constant=7)  # θ is input 7
    assert before[1] >= 20 and after[1] == 0
    assert after[0] == before[0]  # the divisions by states are left as they are
    rng = np.random.default_rng(1)
    x0 = sim.initial_state()
    args = [x0 + 0.05 * rng.standard_normal(x0.size), 0.3, rng.standard_normal(12),
            0.1 * rng.standard_normal(sim.step.size1_in(3)), sim.params.vector(), sim.params.vector(),
            sim.controller.gain_vector(None, period=0.002)]
    plain = [np.asarray(v).ravel() for v in sim.step(*args)]
    hoisted = [np.asarray(v).ravel() for v in sim._step_hoisted(*args, sim._theta(*args[4:]))]
    for a, b in zip(plain, hoisted):
        assert np.allclose(a, b, rtol=1e-13, atol=1e-13 * (1 + np.abs(a).max()))
    # a flight: the VM's plain step against the hoisted (compiled) loop
    n = 2000
    dist = scenarios.get("S1").with_seed(2)
    run = sim.run(duration=n * sim.h, disturbances=dist)
    t = np.arange(n) * sim.h
    exo, drawn = sim.exogenous(dist, t)
    acc = sim.step.mapaccum("plain", n)
    X, _ = acc(sim.initial_state(), t[None, :], sim.reference_samples(n).T, exo.T, drawn.vector(),
               sim.params.vector(), sim.controller.gain_vector(None, period=0.002))
    # a rounding apart (the hoisted reciprocals), amplified where the allocation holds a rotor at the
    # Crazyflie's 0 N: the speed command √(f/b) has an unbounded slope there, and the motor lag's cross term
    # 2 Ω_cmd (Ω − Ω_cmd) turns a 1e-18 N rounding into 1e-10 N of thrust (measured: 2.7e-8 m, FOGSMC)
    assert np.abs(np.asarray(X)[:12, :-1].T - run.x[1:]).max() < 1e-7
    a = ca.MX.sym("a")  # a graph that is not SX is left as it is
    assert hoisting.strength_reduced(ca.Function("m", [a, ca.MX.sym("b")], [a / 3]), 1)[2] == []


def test_hoisting_takes_the_power_of_a_positive_base_through_exp_and_log():
    """x^γ becomes exp(γ log x) only where x is known positive from the operations that made it (sig's
    |e| + 1e-300); a base of unknown sign keeps the power (exp(γ log x) would be NaN for x < 0)."""
    import casadi as ca

    from afotis_casadi.sim import hoisting
    x, g = ca.SX.sym("x"), ca.SX.sym("g")
    f = ca.Function("f", [x, g], [(ca.fabs(x) + 1e-300) ** g, x ** g, ca.fmax(x, 0.5) ** g])
    ins, outs, _, _ = hoisting.strength_reduced(f, first_constant=1)
    h = ca.Function("h", ins, outs)
    ops = [h.instruction_id(k) for k in range(h.n_instructions())]
    assert ops.count(ca.OP_POW) == 1 and ops.count(ca.OP_LOG) == 2  # x ** g kept; the positive bases moved
    for xv, gv in ((0.3, 0.7), (-0.3, 0.7), (2.0, 3.0), (-2.0, 3.0), (0.0, 0.5), (1e-9, 0.6)):
        a, b = [np.asarray(v).ravel() for v in f(xv, gv)], [np.asarray(v).ravel() for v in h(xv, gv)]
        base = abs(xv) + 1e-300
        bound = 4 * (abs(gv * np.log(base)) + 2) * np.finfo(float).eps  # exp(y log x): |y log x| roundings
        for u, v in zip(a, b):
            assert np.allclose(u, v, rtol=bound, atol=0) or (np.isnan(u).all() and np.isnan(v).all())
    sim = simulate.Simulator(controllers.get("afotismc", tuned="hand"), references.r155())
    hops = [sim._step_hoisted.instruction_id(k) for k in range(sim._step_hoisted.n_instructions())]
    assert ca.OP_POW not in hops and hops.count(ca.OP_LOG) == 6  # sig^γ of six channels


def test_simulator_for_scenario_takes_its_reference_ground_and_loop():
    """One way to build a scenario's simulator: its builtin reference, ground effect and loop, each
    overridable; the same step graph as the constructor given the same settings."""
    import dataclasses

    from afotis_casadi.model import loop as loop_mod
    from afotis_casadi.model import vehicles
    ctrl, s5 = controllers.get("fotismc"), scenarios.get("S5")
    land = dataclasses.replace(scenarios.get("S3"), ground_effect=True)
    assert s5.loop != loop_mod.IDEAL
    sim = simulate.Simulator.for_scenario(ctrl, s5, params=vehicles.params("crazyflie"), h=2e-3)
    assert sim.loop == s5.loop and sim.reference.name == references.builtin(s5.reference).name and sim.h == 2e-3
    assert sim.params == vehicles.params("crazyflie") and sim.ground is False
    assert simulate.Simulator.for_scenario(ctrl, land).ground and not simulate.Simulator.for_scenario(
        ctrl, land, ground=False).ground
    direct = simulate.Simulator(ctrl, references.builtin(land.reference), ground=True, loop=land.loop)
    assert simulate.Simulator.for_scenario(ctrl, land).step.n_instructions() == direct.step.n_instructions()
    other = references.r155()
    assert simulate.Simulator.for_scenario(ctrl, s5, reference=other, loop=loop_mod.IDEAL).loop == loop_mod.IDEAL


def test_prefault_maps_pages_without_changing_their_contents():
    """``compiled.prefault`` faults an array's pages in on a thread while it is being written: every value
    written before, during and after it stays."""
    from afotis_casadi.sim import compiled
    a = np.empty((22, 200_000))
    a[:, :1000] = 7.0
    thread = compiled.prefault(a)
    a[:, 1000:] = np.arange(a.shape[1] - 1000)
    if thread is not None:
        thread.join()
    assert np.all(a[:, :1000] == 7.0) and np.array_equal(a[3, 1000:], np.arange(a.shape[1] - 1000))


def test_prefault_takes_the_page_faults_off_the_writer():
    """Writing a prefaulted fresh array costs (almost) no page faults; the same write to a fresh array that
    was not prefaulted costs many (Linux ≥ 5.14; elsewhere prefault is off and the loop faults as before)."""
    import resource
    import sys

    from afotis_casadi.sim import compiled
    if not sys.platform.startswith("linux"):
        pytest.skip("MADV_POPULATE_WRITE is Linux's")

    def faults_writing(a):
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        a[:] = 1.0
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0
    b, c = np.empty(8_000_000), np.empty(8_000_000)  # 64 MB each
    thread = compiled.prefault(b)
    if thread is None:
        pytest.skip("madvise is not available here")
    thread.join()
    assert faults_writing(b) < max(2, faults_writing(c) // 4)


def test_body_moments_fly_the_same_noise_free_ideal_loop_and_differ_under_noise():
    """``moments="body"`` commands the body moments of the generated C (at the measured state) and the
    model turns them back into Euler torques at the true state: with ideal actuators, no noise and no torque
    at its limit the two maps cancel to rounding, though the commands themselves differ; with sensor noise the
    measured state is not the true one, and the flights differ (what the preflight of a real vehicle sees)."""
    import dataclasses

    import casadi as ca

    from afotis_casadi.model import vehicles
    from afotis_casadi.model.references import Reference
    big = NOMINAL.replace(limits=dataclasses.replace(NOMINAL.lim, U2_max=50.0, U3_max=50.0, U4_max=5.0))
    x0 = np.zeros(12)
    x0[2] = 1.0
    ref = Reference("hold", 3.0, lambda t: ca.vertcat(0.05, -0.03, 1.02, 0.05), x0)
    runs = {m: simulate.Simulator(s1_controller("afotismc"), ref, params=big, moments=m).run()
            for m in ("euler", "body")}
    assert max(np.max(np.abs(runs["euler"][f"U{i}"])) / 50.0 for i in (2, 3)) < 0.9  # no torque at a limit
    assert np.max(np.abs(runs["euler"].x - runs["body"].x)) < 1e-10
    assert max(np.max(np.abs(runs["euler"][f"U{i}"] - runs["body"][f"U{i}"])) for i in (2, 3, 4)) > 1e-2
    assert runs["body"].info["moments"] == "body" and "moments" not in runs["euler"].info
    cf = controllers.get("afotismc", vehicle="crazyflie")
    noisy = {m: simulate.Simulator.for_scenario(cf, scenarios.get("S5"), params=vehicles.params("crazyflie"),
                                                moments=m).run(duration=2.0) for m in ("euler", "body")}
    assert np.max(np.abs(noisy["euler"].x - noisy["body"].x)) > 1e-6
    with pytest.raises(ParameterError, match="moments"):
        simulate.Simulator(controllers.get("smc"), references.r155(), moments="torques")


def test_the_simulator_flies_the_generated_yaw_coupling():
    """``ff_body`` < 1 (yaw de-prioritised in the body map) is one law in the simulator and in the generated
    controller: on a noise-free Hummingbird flight at the control period (AGILE to its first step), the simulator's commanded body
    moments are the CasADi controller's (what the C is generated from, bit for bit: codegen tests) at every
    step, and they differ from the exact map's."""
    from afotis_casadi import codegen
    from afotis_casadi.model import vehicles
    p = vehicles.params("hummingbird")
    c = controllers.get("fotismc", vehicle="hummingbird")
    g = {"ff_body": 0.0}
    ref = references.builtin("AGILE")
    runs = {k: simulate.Simulator(c, ref, h=0.002, params=p, moments="body").run(duration=4.0, gains={"ff_body": k})
            for k in (0.0, 1.0)}
    r = runs[0.0]
    twin = codegen.CasadiController(c, gains=g, params=p, h=0.002, moments="body")
    refs = np.column_stack([r[n] for n in r.names[:12]])
    U = np.column_stack([r[f"U{i}"] for i in range(1, 5)])
    for k in range(r.t.size - 1):
        u, status = twin.step(r.x[k], refs[k])
        assert status == 0 and np.max(np.abs(u - U[k])) <= 1e-12 * max(1.0, np.max(np.abs(U[k]))), k
    assert np.max(np.abs(runs[1.0]["U4"] - r["U4"])) > 1e-3 * p.lim.U4_max
