"""Gain tuning (SPEC §9): rolled-out cost and gradient, search box, NLP and GA tuners."""
import json

import numpy as np
import pytest

from afotis_casadi import batch, controllers, references, scenarios, simulate, surfaces, tuning
from afotis_casadi.errors import ParameterError


@pytest.mark.parametrize("name", ["smc", "fogsmc", "fotismc", "afotismc"])
@pytest.mark.parametrize("chatter", [0.0, 0.05])
def test_rollout_gradient_matches_central_differences(name, chatter):
    c = tuning.smoothed(controllers.get(name))
    sim = simulate.Simulator(c, references.r155())
    # block 128 < 500 steps: the nested rollout (3 blocks + a tail) is what is differentiated
    cost = tuning.RolloutCost(sim, horizon=0.5, disturbances=scenarios.get("S1").with_seed(1), effort=1e-4,
                              block=128, chatter=chatter)
    x = cost.x0_gains
    J, g = cost.value_and_gradient(x)
    assert np.isfinite(J) and np.all(np.isfinite(g)) and np.any(g != 0)
    def central(i, step):
        xp, xm = x.copy(), x.copy()
        xp[i] += step
        xm[i] -= step
        return (cost(xp) - cost(xm)) / (2 * step)

    for i in range(len(x)):
        # Richardson-extrapolated central differences over shrinking steps: along some gains the cost is
        # strongly curved (the chattering term's √(ΔU² + ε²); a yaw torque at its limit most of the time),
        # so the truncation error of a single step alone can exceed 1e-5. A wrong gradient matches none.
        scale = max(abs(g[i]), 1e-3 * np.abs(g).max())
        errors = []
        for rel in (4e-5, 4e-6, 4e-7):
            step = rel * max(abs(x[i]), 1e-3)
            fd = (4 * central(i, step / 2) - central(i, step)) / 3
            errors.append(abs(fd - g[i]) / scale)
            if errors[-1] <= 1e-5:
                break
        assert min(errors) <= 1e-5, (cost.names[i], errors, g[i])


def test_blocked_rollout_equals_flat_rollout():
    sim = simulate.Simulator(tuning.smoothed(controllers.get("afotismc")), references.r155())
    dist = scenarios.get("S1").with_seed(3)
    flat = tuning.RolloutCost(sim, 0.7, dist, effort=0.01, block=10_000)
    nested = tuning.RolloutCost(sim, 0.7, dist, effort=0.01, block=64)
    x = flat.x0_gains * 1.1
    (J1, g1), (J2, g2) = flat.value_and_gradient(x), nested.value_and_gradient(x)
    assert J1 == pytest.approx(J2, rel=1e-12)
    np.testing.assert_allclose(g1, g2, rtol=1e-9, atol=1e-12 * np.abs(g1).max())


def test_cost_equals_simulated_smoothed_iae():
    # the Function's value is the simulator's errors, smoothed: two independent paths to one number
    c = tuning.smoothed(controllers.get("fotismc"))
    sim = simulate.Simulator(c, references.r155())
    dist = scenarios.get("S1").with_seed(2)
    cost = tuning.RolloutCost(sim, horizon=1.0, disturbances=dist, eps_abs=1e-3)
    r = sim.run(duration=1.0, disturbances=dist)
    assert np.isclose(cost(cost.x0_gains), np.sum(np.sqrt(r.errors ** 2 + 1e-6)) * 1e-3, rtol=1e-12)


def test_rolled_out_chattering_term_equals_its_definition():
    """The in-graph chattering term is w_c/T Σ_k Σ_j √((U_k − U_{k−1})² + ε_j²)/U_j,max with U_{−1} = hover,
    recomputed here from the simulated inputs."""
    sim = simulate.Simulator(controllers.get("fotismc"), references.r155())
    dist = scenarios.get("S1").with_seed(4)
    base = tuning.RolloutCost(sim, 1.5, dist, eps_abs=1e-3)
    with_tv = tuning.RolloutCost(sim, 1.5, dist, eps_abs=1e-3, chatter=0.7)
    r = sim.run(duration=1.5, disturbances=dist)
    from afotis_casadi.params import NOMINAL
    u_max = NOMINAL.u_max()
    U = np.vstack([[NOMINAL.m * NOMINAL.g, 0, 0, 0], r.U])
    tv = np.sum(np.sqrt(np.diff(U, axis=0) ** 2 + (1e-4 * u_max) ** 2) / u_max) / 1.5
    x = base.x0_gains
    assert with_tv(x) - base(x) == pytest.approx(0.7 * tv, rel=1e-10)


def test_unsmoothed_rollout_cost_equals_batch_cost():
    # the true controller (no smoothing) and ε → 0: the rolled-out cost is the batch (true) cost, effort included
    sim = simulate.Simulator(controllers.get("fotismc"), references.r155())
    cost = tuning.RolloutCost(sim, 2.0, scenarios.get("S1").with_seed(4), eps_abs=1e-12, effort=0.01)
    ref = batch.run_job(batch.Job.make("fotismc", "S1", 4, duration=2.0, effort=0.01))
    assert cost(cost.x0_gains) == pytest.approx(ref["cost"], rel=1e-9)


def test_smoothed_forms():
    s = tuning.smoothed(controllers.get("smc"))
    assert s.position.reaching.kind == "tanh" and "eps_pos" in s.gains()
    a = tuning.smoothed(controllers.get("afotismc"), eps_sig=1e-3, eps_dead_zone=0.02)
    assert a.attitude.reaching.kind == "sat"  # sat is kept
    assert a.position.surface.smooth == 1e-3 and a.attitude.adaptation.smooth == 0.02
    assert controllers.get("afotismc").position.surface.smooth is None  # the original is untouched
    import casadi as ca
    e = ca.SX.sym("e")
    f = ca.Function("f", [e], [surfaces.sig(e, 0.4, 1e-3), ca.jacobian(surfaces.sig(e, 0.4, 1e-3), e)])
    exact = ca.Function("g", [e], [surfaces.sig(e, 0.4)])
    for v in (-0.5, 0.2, 3.0):  # |e| ≫ ε: the tuning form is sig^γ to O((ε/e)²)
        assert float(f(v)[0]) == pytest.approx(float(exact(v)), rel=1e-5)
    assert float(f(0.0)[1]) == pytest.approx(1e-3 ** (0.4 - 1), rel=1e-12)  # finite slope ε^{γ−1} at 0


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
    p = tuning.TuningProblem("afotismc", horizon=2.0, jit=False)
    r = tuning.tune_nlp(p, budget=40)
    assert r.cost < 0.97 * r.cost_default  # at least 3 % better on the true loop
    true = tuning.true_cost(p, r.gains)
    assert r.cost == pytest.approx(true, rel=1e-12)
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
    sim = simulate.Simulator(tuning.smoothed(controllers.get("fotismc", tuned=False)), references.r155())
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
