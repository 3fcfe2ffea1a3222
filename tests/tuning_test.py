"""Gain tuning (derivations/08): rolled-out cost and gradient, search box, NLP and GA tuners."""
import json
import re

import numpy as np
import pytest

from afotis_casadi import tuning
from afotis_casadi.control import controllers
from afotis_casadi.errors import ParameterError
from afotis_casadi.model import references, scenarios, vehicles
from afotis_casadi.sim import batch, simulate


def _flown(name, vehicle="crazyflie", scenario="S5"):
    """The shipped (regularised) set of ``name`` for ``vehicle`` and a simulator of ``scenario``'s loop."""
    c = controllers.get(name, vehicle=vehicle)
    sc = scenarios.get(scenario)
    return c, simulate.Simulator(c, references.builtin(sc.reference), params=vehicles.params(vehicle), loop=sc.loop)


@pytest.mark.parametrize("name", ["smc", "fogsmc", "fotismc", "afotismc"])
def test_rollout_gradient_matches_central_differences(name):
    """The exact cost (|e|, |ΔU|, hinge) of the deployed law on S5 (noise, delay, motors, 500 Hz): reverse
    mode against Richardson-extrapolated central differences, every gain."""
    c, sim = _flown(name)
    # block 128 < 500 steps: the nested rollout (3 blocks + a tail) is what is differentiated
    cost = tuning.RolloutCost(sim, horizon=0.5, disturbances=scenarios.get("S5").with_seed(1), effort=1e-3,
                              block=128, chatter=0.05, chatter_limit=0.9)
    x = cost.x0_gains
    J, g = cost.value_and_gradient(x)
    assert np.isfinite(J) and np.all(np.isfinite(g)) and np.any(g != 0)

    def central(i, step):
        xp, xm = x.copy(), x.copy()
        xp[i] += step
        xm[i] -= step
        return (cost(xp) - cost(xm)) / (2 * step)

    for i in range(len(x)):
        # along some gains the cost is strongly curved, so the truncation error of one step alone can
        # exceed the bound; a wrong gradient matches none of the extrapolated differences
        scale = max(abs(g[i]), 1e-3 * np.abs(g * x).max() / max(abs(x[i]), 1e-3))
        errors = []
        for rel in (4e-5, 4e-6, 4e-7):
            step = rel * max(abs(x[i]), 1e-3)
            fd = (4 * central(i, step / 2) - central(i, step)) / 3
            errors.append(abs(fd - g[i]) / scale)
            if errors[-1] <= 1e-5:
                break
        assert min(errors) <= 1e-5, (cost.names[i], errors, g[i])


def test_blocked_rollout_equals_flat_rollout():
    _, sim = _flown("afotismc")
    dist = scenarios.get("S5").with_seed(3)
    flat = tuning.RolloutCost(sim, 0.7, dist, effort=0.01, block=10_000, chatter=0.1)
    nested = tuning.RolloutCost(sim, 0.7, dist, effort=0.01, block=64, chatter=0.1)
    x = flat.x0_gains * 1.1
    (J1, g1), (J2, g2) = flat.value_and_gradient(x), nested.value_and_gradient(x)
    assert J1 == pytest.approx(J2, rel=1e-12)
    np.testing.assert_allclose(g1, g2, rtol=1e-9, atol=1e-12 * np.abs(g1).max())


@pytest.mark.parametrize("name", ["fogsmc", "afotismc"])
def test_compiled_adjoint_equals_casadi_reverse_mode(name):
    """Two independent exact gradients of one cost: the generated C adjoint (forward sweep, VJP of the step
    backwards, θ through its own VJP) and CasADi's reverse mode through the nested mapaccum (the VM)."""
    c, sim = _flown(name)
    dist = scenarios.get("S5").with_seed(6)
    kw = dict(effort=0.01, chatter=0.1, chatter_limit=0.5, block=128)
    compiled = tuning.RolloutCost(sim, 0.6, dist, jit=True, **kw)
    vm = tuning.RolloutCost(sim, 0.6, dist, jit=False, **kw)
    assert compiled.compiled is not None and vm.compiled is None
    x = compiled.x0_gains * np.exp(np.random.default_rng(1).uniform(-0.2, 0.2, compiled.x0_gains.size))
    (J1, g1), (J2, g2) = compiled.value_and_gradient(x), vm.value_and_gradient(x)
    assert J1 == pytest.approx(J2, rel=1e-12) and compiled(x) == J1
    np.testing.assert_allclose(g1, g2, rtol=1e-9, atol=1e-12 * np.abs(g2).max())


def test_cost_terms_equal_their_definitions_on_the_simulated_run():
    """Σ|e|h, the smoothed √(e² + ε²) form and w_c Σ_j TV_j/(T U_j,max) with TV over np.diff (k ≥ 1), all
    recomputed from the simulator's own record: two independent paths to each number."""
    c, sim = _flown("fotismc")
    dist = scenarios.get("S5").with_seed(2)
    r = sim.run(duration=1.0, disturbances=dist)
    base = tuning.RolloutCost(sim, 1.0, dist)
    x = base.x0_gains
    assert base(x) == pytest.approx(np.sum(np.abs(r.errors)) * sim.h, rel=1e-12)
    smooth = tuning.RolloutCost(sim, 1.0, dist, eps_abs=1e-3)
    assert smooth(x) == pytest.approx(np.sum(np.sqrt(r.errors ** 2 + 1e-6)) * sim.h, rel=1e-12)
    with_tv = tuning.RolloutCost(sim, 1.0, dist, chatter=0.7)
    u_max = sim.params.u_max()
    ci = np.sum(np.abs(np.diff(r.U, axis=0)), axis=0) / (1.0 * u_max)
    assert with_tv(x) - base(x) == pytest.approx(0.7 * ci.sum(), rel=1e-10)
    limit = float(np.median(ci))  # some inputs above it, some below: both sides of the hinge
    hinged = tuning.RolloutCost(sim, 1.0, dist, chatter=0.7, chatter_limit=limit)
    assert hinged(x) - with_tv(x) == pytest.approx(batch.HINGE_WEIGHT * np.maximum(ci - limit, 0).sum(), rel=1e-10)


@pytest.mark.parametrize("name, vehicle, scenario", [("afotismc", "crazyflie", "S5"), ("smc", "hummingbird", "S5"),
                                                     ("fotismc", "crazyflie", "S1")])
def test_nlp_objective_is_the_cost_simulate_reports(name, vehicle, scenario):
    """The NLP's objective (eps_abs = 0, the deployed law, every term) equals batch.cost of the run the batch
    path flies for the same gains, to 1e-9 relative (derivations/08: no tuning-only form)."""
    c, sim = _flown(name, vehicle, scenario)
    g = dict(c.gains(), **{n: v * 1.2 for n, v in c.gains().items() if n.startswith("lam")})
    kw = dict(effort=0.01, chatter=0.1, chatter_limit=0.9)
    cost = tuning.RolloutCost(sim, 2.0, scenarios.get(scenario).with_seed(4), gains=g, **kw)
    ref = batch.run_job(batch.Job.make(name, scenario, 4, g, duration=2.0, vehicle=vehicle, **kw))
    assert cost(cost.x0_gains) == pytest.approx(ref["cost"], rel=1e-9)


def test_nlp_refuses_a_law_without_finite_slopes():
    """width 0 (the paper's sig^γ, sign itself) or a saturation weight: one line naming the alternatives."""
    for name, needle in (("fotismc", "delta_pos = 0, delta_att = 0"), ("smc", "eps_pos = 0, eps_att = 0")):
        p = tuning.TuningProblem(name, horizon=0.1, jit=False)
        with pytest.raises(ParameterError, match=needle) as info:
            tuning.tune_nlp(p, budget=5)
        msg = str(info.value)
        assert "--method ga or --method cmaes" in msg and "width > 0" in msg and "\n" not in msg
    p = tuning.TuningProblem("fotismc", horizon=0.1, jit=False, start={"delta_pos": 0.01, "delta_att": 0.01},
                             names=("lam1_pos", "delta_pos"), bounds={"delta_pos": (0.0, 0.05)})
    assert tuning.nondifferentiable(p._controller, p._controller.gains(), p.box) == ["delta_pos"]  # box reaches 0
    with pytest.raises(ParameterError, match="time-at-saturation"):
        tuning.tune_nlp(tuning.TuningProblem("fotismc", horizon=0.1, saturation=1.0), budget=5)


def test_continuous_dead_zone_is_lipschitz_and_is_the_paper_law_at_zero_width():
    """γa (|s| − ε_dz)₊: 0 inside, continuous at |s| = ε_dz (the indicator form jumps by γa ε_dz there),
    slope bounded by γa, and γa |s| at ε_dz = 0."""
    import casadi as ca

    from afotis_casadi.design.adaptation import AdaptiveGain
    s, dz, ga = ca.SX.sym("s"), ca.SX.sym("dz"), ca.SX.sym("ga")
    f = ca.Function("r", [s, dz, ga], [AdaptiveGain().rate(s, {"gamma_a": ga, "dead_zone": dz, "leakage": 0.0}, 0.0)])
    rng = np.random.default_rng(3)
    for _ in range(200):
        d, a = rng.uniform(0.01, 1.0), rng.uniform(0.1, 5.0)
        sv = rng.uniform(-3, 3)
        assert float(f(sv, 0.0, a)) == pytest.approx(a * abs(sv), rel=1e-15)
        assert float(f(sv, d, a)) == pytest.approx(a * max(abs(sv) - d, 0.0), abs=1e-15)
        jump = abs(float(f(d * (1 + 1e-9), d, a)) - float(f(d * (1 - 1e-9), d, a)))
        assert jump <= a * d * 2e-9  # no jump at the edge of the dead zone
        s1, s2 = rng.uniform(-3, 3, 2)
        assert abs(float(f(s1, d, a)) - float(f(s2, d, a))) <= a * abs(s1 - s2) + 1e-12


def test_gain_box_defaults_and_map():
    c = controllers.get("afotismc")
    box = tuning.gain_box(c)
    d = c.gains()
    assert len(box.names) == 12  # the paper's 12 common gains
    unit = {"alpha_pos", "gamma_pos", "alpha_att", "gamma_att"}  # domain (0, 1)
    for n, lo, hi, lg in zip(box.names, box.lower, box.upper, box.log):
        if n in unit:
            assert (lo, hi, lg) == (0.05, 0.95, False)
        else:
            assert lo == pytest.approx(d[n] / 10) and hi == pytest.approx(d[n] * 10) and lg
    z = np.random.default_rng(0).uniform(0, 1, 12)
    np.testing.assert_allclose(box.to_unit(box.to_gains(z)), z, atol=1e-12)
    np.testing.assert_allclose(box.to_gains(box.to_unit([d[n] for n in box.names])), [d[n] for n in box.names])
    # chain-rule factor against a difference quotient
    dz = 1e-7
    fd = (box.to_gains(z + dz) - box.to_gains(z - dz)) / (2 * dz)
    np.testing.assert_allclose(box.dgains_dz(z), fd, rtol=1e-6)


@pytest.mark.parametrize("bounds, names, message", [
    ({"lam1_pos": (5.0, 1.0)}, None, "inverted"),
    ({"zeta": (1.0, 2.0)}, None, "no gain 'zeta'"),
    ({"alpha_pos": (0.1, 1.5)}, None, "alpha_pos .upper bound. = 1.5 is outside"),
    (None, ("eps_pos",), "not tunable"),
    ({"lam1_pos": (1.0, float("inf"))}, None, "finite"),
])
def test_gain_box_refuses_bad_bounds(bounds, names, message):
    with pytest.raises(ParameterError, match=message):
        tuning.gain_box(controllers.get("afotismc"), names, bounds)


def test_budget_must_be_positive():
    p = tuning.TuningProblem("smc", horizon=0.1, jit=False)
    for bad in (0, -5, float("nan")):
        with pytest.raises(ParameterError, match="budget"):
            tuning.tune_nlp(p, budget=bad)
        with pytest.raises(ParameterError, match="budget"):
            tuning.tune_ga(p, budget=bad)
    with pytest.raises(ParameterError, match="smaller than one population"):
        tuning.tune_ga(p, budget=10, pop_size=50)


def test_nlp_lowers_the_true_cost_within_budget():
    p = tuning.TuningProblem("afotismc", horizon=2.0, jit=False, start={"delta_pos": 1e-3, "delta_att": 1e-3})
    r = tuning.tune_nlp(p, budget=40)
    assert r.cost < 0.97 * r.cost_default  # at least 3 % better on the true loop
    true = tuning.true_cost(p, r.gains)
    assert r.cost == pytest.approx(true, rel=1e-12)
    assert r.details["relative_difference"] <= 1e-9  # IPOPT's value of the winner is the flown cost
    assert all(f["ok"] for f in r.details["starts"])
    # the budget is a hard cap (up to the drift of the measured gradient/forward cost ratio)
    assert r.evaluations <= 40 * 1.1
    assert [h["evaluations"] for h in r.history] == sorted(h["evaluations"] for h in r.history)
    assert set(r.gains) == set(controllers.get("afotismc").gain_names)


def test_ga_is_reproducible_elitist_and_parallel_equals_serial():
    p = tuning.TuningProblem("smc", horizon=0.5, jit=False)
    a = tuning.tune_ga(p, budget=18, pop_size=6, seed=7)
    b = tuning.tune_ga(p, budget=18, pop_size=6, seed=7)
    assert a.gains == b.gains and a.cost == b.cost and a.history == [
        {**h, "wall": a.history[i]["wall"]} for i, h in enumerate(b.history)]
    assert a.evaluations == 18
    # three generations of six, each counted once (pymoo's n_gen ends one past the last)
    assert a.details["generations"] == len(a.history) == 3
    assert a.cost <= a.cost_default  # the defaults are in the first population, and the GA keeps its best
    costs = [h["cost"] for h in a.history]
    assert costs == sorted(costs, reverse=True)  # best-so-far never gets worse
    with batch.Evaluator(workers=2) as ev:
        c = tuning.tune_ga(p, budget=18, pop_size=6, seed=7, evaluator=ev)
    assert c.gains == a.gains and c.cost == a.cost
    d = tuning.tune_ga(p, budget=18, pop_size=6, seed=8)
    assert d.gains != a.gains  # the seed matters


def test_result_written_atomically_and_usable_by_simulate(tmp_path):
    p = tuning.TuningProblem("smc", horizon=0.3, jit=False)
    r = tuning.tune_ga(p, budget=8, pop_size=4, seed=1)
    out = r.write(tmp_path / "tuned")
    data = json.loads((out / "gains.json").read_text())
    assert data["controller"] == "smc" and data["gains"] == r.gains and data["provenance"]["method"] == "ga"
    assert sorted(f.name for f in out.iterdir()) == [".afotis-output", "gains.json", "history.csv", "history.png",
                                                    "result.json"]
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]  # no temporary left
    rows = (out / "history.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 2  # header + one line per generation
    # the written gains reproduce the reported cost
    assert tuning.true_cost(p, data["gains"]) == pytest.approx(r.cost, rel=1e-12)


def test_runs_of_one_simulator_share_the_graph_but_not_the_data():
    sim = simulate.Simulator(controllers.get("fotismc", tuned=False), references.r155())
    a = tuning.RolloutCost(sim, 0.5, scenarios.get("S1").with_seed(1))
    b = tuning.RolloutCost(sim, 0.5, scenarios.get("S1").with_seed(2))
    assert a.gradient is b.gradient  # built (and compiled) once
    assert a(a.x0_gains) != b(b.x0_gains)  # different gust draws, different costs
    c = tuning.RolloutCost(sim, 0.5, scenarios.get("S1").with_seed(1), effort=0.5)
    assert c.function is not a.function and c(c.x0_gains) > a(a.x0_gains)


def test_ensemble_aggregates():
    """mean and max of the runs' true costs; the NLP's smooth max bounds the max within τ log n."""
    from afotis_casadi.tuning.nlp import _Objective
    from afotis_casadi.tuning.problem import LSE_TEMPERATURE
    kw = dict(scenarios=("S1", "S2"), seeds=(0, 1), horizon=0.5, jit=False)
    per_run = tuning.true_costs(tuning.TuningProblem("fotismc", aggregate="sum", **kw), [{}])
    runs = [batch.run_job(j)["cost"] for j in tuning.TuningProblem("fotismc", **kw).jobs({})]
    assert per_run[0] == pytest.approx(sum(runs), rel=1e-12)
    assert tuning.true_costs(tuning.TuningProblem("fotismc", aggregate="mean", **kw), [{}])[0] == \
        pytest.approx(np.mean(runs), rel=1e-12)
    assert tuning.true_costs(tuning.TuningProblem("fotismc", aggregate="max", **kw), [{}])[0] == max(runs)
    obj = _Objective(tuning.TuningProblem("fotismc", aggregate="max", **kw))
    z = obj.problem.z_start
    J, dJ = obj.value_and_gradient(z)
    smooth = [c(obj.problem.box.to_gains(z)) for c in obj.costs]
    assert max(smooth) <= J <= max(smooth) + LSE_TEMPERATURE * np.log(len(smooth)) + 1e-12
    with pytest.raises(ParameterError, match="unknown aggregate 'median'"):
        tuning.TuningProblem("fotismc", aggregate="median")
    # run weights: Σ w J and Σ w J / Σ w, the NLP's dJ/dJ_i the same weights
    w = (3.0, 1.0, 0.5, 2.0)
    for agg, want in (("sum", np.dot(w, runs)), ("mean", np.dot(w, runs) / sum(w))):
        pw = tuning.TuningProblem("fotismc", aggregate=agg, weights=w, **kw)
        assert tuning.true_costs(pw, [{}])[0] == pytest.approx(want, rel=1e-12)
        J, dJdJi = _Objective(pw)._combine(runs)
        assert J == pytest.approx(want, rel=1e-12)
        assert dJdJi.tolist() == pytest.approx(np.asarray(w) / (sum(w) if agg == "mean" else 1.0))
    with pytest.raises(ParameterError, match="weights: 2 for 4 runs"):
        tuning.TuningProblem("fotismc", weights=(1.0, 2.0), **kw)
    with pytest.raises(ParameterError, match="a run's weight must be a finite number > 0, got -1"):
        tuning.TuningProblem("fotismc", weights=(1.0, -1, 1.0, 1.0), **kw)
    with pytest.raises(ParameterError, match="not the max"):
        tuning.TuningProblem("fotismc", aggregate="max", weights=w, **kw)


def test_cmaes_is_reproducible_elitist_bounded_and_parallel_equals_serial():
    p = tuning.TuningProblem("smc", horizon=0.5, jit=False)
    a = tuning.tune_cmaes(p, budget=18, pop_size=6, seed=7)
    b = tuning.tune_cmaes(p, budget=18, pop_size=6, seed=7)
    assert a.gains == b.gains and a.cost == b.cost
    assert a.evaluations == 18 + 1  # three generations of six, and the start
    assert a.cost <= a.cost_default
    costs = [h["cost"] for h in a.history]
    assert costs == sorted(costs, reverse=True) and len(costs) == 3
    lo, hi = p.box.lower, p.box.upper
    v = np.array([a.gains[n] for n in p.box.names])
    assert np.all(v >= lo * (1 - 1e-12)) and np.all(v <= hi * (1 + 1e-12))
    assert tuning.true_cost(p, a.gains) == pytest.approx(a.cost, rel=1e-12)  # the reported cost is the flown one
    with batch.Evaluator(workers=2) as ev:
        c = tuning.tune_cmaes(p, budget=18, pop_size=6, seed=7, evaluator=ev)
    assert c.gains == a.gains and c.cost == a.cost
    assert tuning.tune_cmaes(p, budget=18, pop_size=6, seed=8).gains != a.gains  # the seed matters
    with pytest.raises(ParameterError, match="smaller than one population"):
        tuning.tune_cmaes(p, budget=4, pop_size=6)


def test_nlp_screening_starts_from_the_best_sobol_points():
    """With a screening the extra starts are its best points; the result is never worse than any point
    IPOPT or the screening evaluated (all are true costs)."""
    from afotis_casadi.tuning.nlp import screening_points
    Z = screening_points(3, 8, seed=5)
    assert Z.shape == (8, 3) and np.all((Z >= 0) & (Z <= 1))
    np.testing.assert_array_equal(Z, screening_points(3, 8, seed=5))
    p = tuning.TuningProblem("afotismc", horizon=0.5, jit=False, start={"delta_pos": 1e-3, "delta_att": 1e-3},
                             names=("lam1_pos", "lam1_att", "ks_att"))
    r = tuning.tune_nlp(p, budget=60, starts=2, screen=8, seed=5)
    screened = tuning.true_costs(p, [p.full_gains(z) for z in screening_points(3, 8, seed=5)])
    best = screening_points(3, 8, seed=5)[int(np.argmin(screened))]
    assert np.allclose(r.details["starts"][1]["z0"], best)
    assert r.cost <= min(screened.min(), r.cost_default) + 1e-12
    # eight screened points of one run each, the start's run counted apart
    assert r.details["screened"] == 8 * len(p.cases) and r.details["start_runs"] == len(p.cases)


def test_nlp_wall_limit_stops_it_and_is_checked():
    p = tuning.TuningProblem("afotismc", horizon=0.3, jit=False, start={"delta_pos": 1e-3, "delta_att": 1e-3},
                             names=("lam1_pos",))
    r = tuning.tune_nlp(p, budget=1000, wall=1e-3)  # spent before the first iteration ends
    assert r.details["starts"][0]["stopped_by"] == "wall" and r.details["starts"][0]["ok"]
    assert r.cost == pytest.approx(r.cost_default, rel=1e-12) and len(r.history) <= 1  # the start itself
    for bad in (0, -1.0, float("nan"), True):
        with pytest.raises(ParameterError, match="wall must be a number of seconds > 0"):
            tuning.tune_nlp(p, budget=10, wall=bad)


def test_nlp_is_deterministic_and_threads_give_the_serial_numbers():
    """Same problem, budget and seed: the same gains, whether the runs' rollouts share threads or not (the
    budget counts a gradient as a fixed number of forward runs, not a measured one)."""
    kw = dict(horizon=0.4, vehicle="crazyflie", scenarios=("S5",), seeds=(0, 1), names=("lam1_pos", "lam1_att"),
              start=controllers.get("fotismc", vehicle="crazyflie").gains())
    a = tuning.tune_nlp(tuning.TuningProblem("fotismc", **kw), budget=40)
    b = tuning.tune_nlp(tuning.TuningProblem("fotismc", **kw), budget=40)
    with batch.Evaluator(workers=2) as ev:
        c = tuning.tune_nlp(tuning.TuningProblem("fotismc", **kw), budget=40, evaluator=ev)
    assert a.gains == b.gains == c.gains and a.cost == b.cost == c.cost and a.evaluations == c.evaluations
    assert a.cost < a.cost_default


def test_multistart_counts_are_bounded_by_the_budget():
    """Each start and each screened point costs a run: more of them than the budget (or than the caps) is
    refused in one message naming the value; the command line's names carry its prefix."""
    from afotis_casadi.tuning.nlp import MAX_STARTS, check_multistart
    check_multistart(3, 10, budget=50)
    for starts, screen, budget, needle in ((0, 0, 50, "starts must lie in [1, 50]"),
                                           (51, 0, 50, "got 51"), (1, 51, 50, "screen must lie in [0, 50]"),
                                           (MAX_STARTS + 1, 0, 10 ** 9, f"[1, {MAX_STARTS}]"),
                                           (True, 0, 50, "got True"), (2.0, 0, 50, "got 2.0")):
        with pytest.raises(ParameterError, match=re.escape(needle)):
            check_multistart(starts, screen, budget)
    with pytest.raises(ParameterError, match=re.escape("--starts must lie")):
        check_multistart(0, 0, 50, prefix="--")


def test_nlp_horizon_continuation_ranks_by_the_whole_runs_flown_cost():
    """IPOPT first on the first second of each 3 s run: what it saw is the flown cost of that second, and the
    result is the whole runs' flown cost, no worse than the start's, with prefix runs counted at 1/3 of a run."""
    p = tuning.TuningProblem("afotismc", horizon=3.0, jit=False, start={"delta_pos": 1e-3, "delta_att": 1e-3},
                             names=("lam1_pos", "lam1_att", "ks_att"))
    r = tuning.tune_nlp(p, budget=40, prefix=1.0)
    first = r.details["stages"][0]
    assert first["horizon"] == 1.0 and first["relative_difference"] <= 1e-9
    # the prefix stage's result flown over its second is the cost IPOPT saw there
    short = tuning.TuningProblem("afotismc", horizon=1.0, jit=False, start=p.start, names=p.names)
    assert first["cost"] == pytest.approx(tuning.true_cost(short, first["gains"]), rel=1e-9)
    assert r.cost == pytest.approx(tuning.true_cost(p, r.gains), rel=1e-12)
    assert r.cost_default == pytest.approx(tuning.true_cost(p, p.full_gains(p.z_start)), rel=1e-12)
    assert r.cost <= r.cost_default
    assert r.cost < r.cost_default  # and here it pays: the first second's gains fly the 3 s better
    assert r.evaluations <= 40 * 1.1
    assert r.problem["prefix"] == 1.0 and r.history[0]["horizon"] == 1.0
    # a prefix stage's run counts a third of a whole run in the budget
    assert first["evaluations"] / 3 <= r.evaluations


def test_nlp_prefix_is_checked_in_one_line():
    p = tuning.TuningProblem("afotismc", horizon=3.0, jit=False, start={"delta_pos": 1e-3, "delta_att": 1e-3},
                             names=("lam1_pos",))
    for bad in (0, -1.0, float("nan"), True, "5"):
        with pytest.raises(ParameterError, match="prefix must be a number of seconds > 0"):
            tuning.tune_nlp(p, budget=10, prefix=bad)
    for bad in (3.0, 10.0):
        with pytest.raises(ParameterError, match=rf"prefix {bad:g} s is not shorter than the runs' horizon 3 s"):
            tuning.tune_nlp(p, budget=10, prefix=bad)
    from afotis_casadi.tuning.continuation import run_horizon
    assert run_horizon(tuning.TuningProblem("fotismc", scenarios=("S1", "S5"))) == 28.0  # the shortest path


def test_continuation_watches_the_prefix_stage_on_the_whole_runs():
    """The prefix stage's point is flown on the whole runs every MONITOR_EVERY iterations (beside the stage,
    taken in MONITOR_EVERY iterations later); MONITOR_PATIENCE checks without a better whole-run cost end it
    (at the same iteration however fast the checks run), and the whole runs continue from the best point by whole-run
    cost: a watched point, the prefix stage's own point, or the start (a prefix optimum that does not carry
    over is no start for the rest); the result is the best candidate on the whole runs. (The prefix stage here
    walks a path of λ1 of our choosing: with the hand-set λ1 = 2 the 3 s runs cost 0.99, at 0.4 λ1 1.13, 0.7 λ1
    1.04, 1.3 λ1 0.96 and 2 λ1 0.91 — the test checks which are better.)"""
    from afotis_casadi.tuning import continuation
    from afotis_casadi.tuning.problem import TuningResult
    # (anti-windup off: the landscape below is the one measured with the integrators winding up)
    p = tuning.TuningProblem("afotismc", horizon=3.0, jit=False,
                             start={"delta_pos": 1e-3, "delta_att": 1e-3, "antiwindup": 0.0},
                             names=("lam1_pos", "lam1_att", "ks_att"))
    g0 = p.full_gains(p.z_start)
    c_start = tuning.true_cost(p, g0)
    every, patience = continuation.MONITOR_EVERY, continuation.MONITOR_PATIENCE

    def z_of(f):
        return p.box.to_unit([{**g0, "lam1_pos": f * g0["lam1_pos"]}[k] for k in p.box.names])

    cost = {f: tuning.true_cost(p, p.full_gains(z_of(f))) for f in (0.4, 0.7, 1.3, 2.0)}
    assert cost[0.4] > cost[0.7] > c_start > cost[1.3] > cost[2.0]
    cases = {"does not carry": ([0.4] * every, p.z_start, "ipopt"),
             "carries": ([1.3] * every, z_of(1.3), "ipopt"),
             "carries, then not": ([1.3] * every + [2.0] * every + [0.7] * every + [0.4] * every * 3, z_of(2.0),
                                   "monitor")}
    for label, (path, z_want, how) in cases.items():
        seen = []

        def stage(prob, budget, wall, z_first, monitor=None, after=0.0, seen=seen, path=path):
            seen.append((prob.horizon, None if z_first is None else np.asarray(z_first).copy()))
            stopped, z = "ipopt", np.asarray(z_first if z_first is not None else prob.z_start)
            if prob.horizon == 1.0:
                n = 0
                for f in path:
                    z, n = z_of(f), n + 1
                    if monitor(z, 0):
                        stopped = "monitor"
                        break
                seen.append(n)
            g = prob.full_gains(z)
            c = tuning.true_cost(prob, g)
            return TuningResult("nlp", prob.as_dict(), g, c, c, 1.0, 0.01, [{"evaluations": 1.0, "wall": 0.01,
                                                                           "cost": c}],
                                {"starts": [{"stopped_by": stopped}], "relative_difference": 0.0, "build_s": 0.0})

        r = continuation.tune_prefix_first(p, 1.0, stage, 400, None, None, None, 0.0, watched=True)
        (h1, z1), steps, (h2, z2) = seen
        assert h1 == 1.0 and z1 is None and h2 == 3.0, label
        assert r.details["stages"][0]["starts"][0]["stopped_by"] == how, label
        if how == "monitor":  # checks at every·(1, 2, 3, 4): better, better, worse, worse, each taken in
            # every iterations later -> the stop at every·5, with no check sent then
            assert steps == every * (3 + patience), label
            assert len(r.details["watch"]) == steps // every - 1
        else:
            assert len(r.details["watch"]) == steps // every
        assert np.allclose(z2, z_want), label
        best = min(c_start, cost[path[-1]], *(w["cost"] for w in r.details["watch"]), r.details["stages"][1]["cost"])
        assert r.cost == best, label


def test_a_gradient_at_the_point_just_flown_reuses_that_forward_sweep(monkeypatch):
    """IPOPT asks the value at a trial point, then the gradient there: the kept forward sweep serves the
    gradient (one forward sweep for both), and its numbers are bit for bit those of a fresh evaluation; a
    value at another point in between, or a cost that keeps no states, runs the sweep again."""
    from afotis_casadi.sim import compiled as compiled_mod
    sweeps = []
    forward = compiled_mod.AdjointRollout.forward

    def counted(self, *a, **k):
        sweeps.append(1)
        return forward(self, *a, **k)

    monkeypatch.setattr(compiled_mod.AdjointRollout, "forward", counted)
    c, sim = _flown("afotismc")
    dist = scenarios.get("S5").with_seed(3)
    kw = dict(effort=0.01, chatter=0.1, chatter_limit=0.9)
    kept, fresh = tuning.RolloutCost(sim, 0.5, dist, jit=True, **kw), tuning.RolloutCost(sim, 0.5, dist, jit=True, **kw)
    fresh.release_trajectory()
    assert kept.trajectory_bytes == (kept.n_steps + 1) * kept.compiled.adjoint.nx * 8 and fresh.trajectory_bytes == 0
    x1 = kept.x0_gains
    x2 = x1 * 1.01
    J = kept(x1)
    Jg, g = kept.value_and_gradient(x1)
    assert len(sweeps) == 1 and Jg == J
    Jf, gf = fresh.value_and_gradient(x1)
    assert Jf == J and np.array_equal(g, gf) and len(sweeps) == 2
    kept(x2)
    Jg2, g2 = kept.value_and_gradient(x1)  # the kept sweep is x2's now: x1's runs again
    assert len(sweeps) == 4 and Jg2 == J and np.array_equal(g2, g)
    fresh(x1)
    fresh.value_and_gradient(x1)
    assert len(sweeps) == 6


def test_nlp_objective_caches_repeated_requests_and_counts_what_it_runs():
    """The value and gradient at one point cost one forward sweep and one gradient in the count, however
    often IPOPT asks them (it asks the start's gradient twice); the start's cost flown before IPOPT is the
    first value it gets."""
    from afotis_casadi.tuning.nlp import _Objective
    p = tuning.TuningProblem("afotismc", horizon=0.3, jit=False, start={"delta_pos": 1e-3, "delta_att": 1e-3},
                             names=("lam1_pos", "lam1_att"))
    obj = _Objective(p)
    z = p.z_start
    obj.remember(z, [obj.costs[0](p.box.to_gains(z))])
    v = obj.value(z)
    assert obj.n_forward == 0 and v == pytest.approx(tuning.true_cost(p, p.full_gains(z)), rel=1e-12)
    J1, g1 = obj.value_and_gradient(z)
    J2, g2 = obj.value_and_gradient(z)
    assert obj.n_gradient == 1 and J1 == J2 == v and np.array_equal(g1, g2)
    g2[:] = 0  # the cache hands out copies
    assert np.array_equal(obj.value_and_gradient(z)[1], g1)
    z2 = np.clip(z + 0.05, 0, 1)
    obj.value(z2)
    obj.value(z2)
    assert obj.n_forward == 1 and obj.evaluations() == 1 + 3


def test_nlp_wall_is_held_per_evaluation_and_a_refused_value_is_never_recorded():
    """An evaluation is begun only if it ends before the deadline, judged by the longest of the last five of
    its kind (the first, which loads code and touches fresh memory, only while it is the only one); a
    gradient at a point not just flown adds a forward sweep. A refused value is one IPOPT accepts (so that it
    asks the gradient next, whose NaN ends the solve), and it never enters the best point."""
    import time

    from afotis_casadi.tuning.nlp import GRADIENT_COST, _Objective
    p = tuning.TuningProblem("afotismc", horizon=0.3, jit=False, start={"delta_pos": 1e-3, "delta_att": 1e-3},
                             names=("lam1_pos",))
    obj = _Objective(p)
    obj._took = {"value": [5.0, 0.2, 0.1], "gradient": []}
    assert obj.expected("value") == 0.2
    assert obj.expected("gradient") == GRADIENT_COST * 0.2
    obj._took["gradient"] = [3.0, 0.4]
    assert obj.expected("gradient") == 0.4 and obj.expected("gradient", reuses=False) == pytest.approx(0.6)
    obj._took["value"] = [5.0]
    assert obj.expected("value") == 5.0
    obj._took = {"value": [1.0, 0.2], "gradient": [1.0, 0.4]}
    obj.deadline = time.perf_counter() + 0.3  # a value fits, a gradient does not
    assert not obj._past_deadline("value") and not obj.timed_out
    assert obj._past_deadline("gradient") and obj.timed_out
    z = p.z_start
    obj.best = (2.0, z.copy())
    v = obj.value(np.clip(z + 0.1, 0, 1))
    assert v < 2.0 and obj.best == (2.0, obj.best[1]) and np.array_equal(obj.best[1], z) and obj.n_forward == 0
    assert np.all(np.isnan(obj.value_and_gradient(np.clip(z + 0.1, 0, 1))[1]))


def test_ipopt_first_step_spans_first_step_of_the_box(monkeypatch):
    """IPOPT's first quasi-Newton matrix is ‖∇J(z0)‖∞ / FIRST_STEP times the identity, so its first trial
    point lies FIRST_STEP from the start in the largest component (IPOPT's default would step the gradient
    itself)."""
    from afotis_casadi.tuning import nlp
    seen = []
    value = nlp._Objective.value

    def record(self, z):
        seen.append(np.array(z, dtype=float).ravel())
        return value(self, z)

    monkeypatch.setattr(nlp._Objective, "value", record)
    p = tuning.TuningProblem("afotismc", horizon=0.3, jit=False, start={"delta_pos": 1e-3, "delta_att": 1e-3},
                             names=("lam1_pos", "lam1_att", "ks_att"))
    r = tuning.tune_nlp(p, budget=12)
    z0 = p.z_start
    trials = [z for z in seen if not np.array_equal(z, z0)]
    assert trials and r.details["starts"][0]["ok"]
    assert np.max(np.abs(trials[0] - z0)) == pytest.approx(nlp.FIRST_STEP, rel=1e-3)


def test_simulators_of_one_scenario_share_its_samples_and_no_others():
    """The reference and exogenous samples of a scenario are realised once per process and shared, read-only,
    by every simulator with the same reference, step, parameters and loop (a tuner or a rematch builds one
    per controller); another vehicle, seed or loop gets its own."""
    sc = scenarios.get("S5")

    def sim(name, vehicle="crazyflie", scenario=sc):
        return simulate.Simulator.for_scenario(controllers.get(name, vehicle=vehicle), scenario,
                                               params=vehicles.params(vehicle))

    a, b, other = sim("fotismc"), sim("smc"), sim("fotismc", vehicle="hummingbird")
    n = 400
    ra, rb = a.reference_samples(n), b.reference_samples(n)
    (ea, _), (eb, _) = a.exogenous_samples(sc.with_seed(2), n), b.exogenous_samples(sc.with_seed(2), n)
    assert ra is rb and ea is eb and not ra.flags.writeable and not ea.flags.writeable
    eo, _ = other.exogenous_samples(sc.with_seed(2), n)
    assert eo is not ea
    e3, _ = a.exogenous_samples(sc.with_seed(3), n)
    assert e3 is not ea and not np.array_equal(e3, ea)
    t = np.arange(n) * a.h
    np.testing.assert_array_equal(ea, a.exogenous(sc.with_seed(2), t)[0])  # what it would realise itself
    ideal = sim("fotismc", scenario=scenarios.get("S1"))
    assert ideal.reference_samples(n) is not ra


def test_active_bounds_are_found_with_the_slope_beyond_them():
    """A box whose upper bound of λ1 stops a gain the cost wants larger: the result on that bound is reported
    (side, bound, who set it) with the slope outward, and flying beyond the bound indeed costs less; a gain
    inside the box is not reported; edges are judged in unit (log) coordinates."""
    from afotis_casadi.tuning import GainBox
    box = GainBox(("a", "b"), np.array([0.1, 0.0]), np.array([10.0, 1.0]), np.array([True, False]))
    assert box.edges({"a": 0.1 * 100 ** 0.0005, "b": 0.9995}) == [("a", "lower", 0.1), ("b", "upper", 1.0)]
    assert box.edges({"a": 1.0, "b": 0.5}) == []
    p = tuning.TuningProblem("fotismc", horizon=1.0, jit=False, names=("lam1_pos",), bounds={"lam1_pos": (0.1, 0.2)})
    g = p.full_gains(np.array([1.0]))
    cost = tuning.true_cost(p, g)
    act = tuning.active_bounds(p, g, cost, user_bounds={"lam1_pos": (0.1, 0.2)})
    assert [(a["name"], a["side"], a["bound"], a["set_by"]) for a in act] == [("lam1_pos", "upper", 0.2, "--bound")]
    beyond = tuning.true_cost(p, {**g, "lam1_pos": 0.3})
    assert (act[0]["slope"] == "outward") == (beyond < cost) and act[0]["cost_inward"] != cost
    inside = p.full_gains(np.array([0.5]))
    assert tuning.active_bounds(p, inside, tuning.true_cost(p, inside)) == []
