"""Rolled-out closed-loop cost: exact gradient against central finite differences (SPEC §9)."""
import numpy as np
import pytest

from afotis_casadi import controllers, references, scenarios, simulate, tuning


@pytest.mark.parametrize("name", ["smc", "fogsmc", "fotismc", "afotismc"])
def test_rollout_gradient_matches_central_differences(name):
    c = tuning.smoothed(controllers.get(name))
    sim = simulate.Simulator(c, references.r155())
    cost = tuning.RolloutCost(sim, horizon=0.5, disturbances=scenarios.get("S1").with_seed(1), effort=1e-4)
    x = cost.x0_gains
    J, g = cost.value_and_gradient(x)
    assert np.isfinite(J) and np.all(np.isfinite(g)) and np.any(g != 0)
    for i in range(len(x)):
        step = 1e-5 * max(abs(x[i]), 1e-3)
        xp, xm = x.copy(), x.copy()
        xp[i] += step
        xm[i] -= step
        fd = (cost(xp) - cost(xm)) / (2 * step)
        scale = max(abs(g[i]), 1e-3 * np.abs(g).max())
        assert abs(fd - g[i]) / scale <= 1e-5, (cost.names[i], fd, g[i])


def test_cost_equals_simulated_smoothed_iae():
    # the Function's value is the simulator's errors, smoothed: two independent paths to one number
    c = tuning.smoothed(controllers.get("fotismc"))
    sim = simulate.Simulator(c, references.r155())
    dist = scenarios.get("S1").with_seed(2)
    cost = tuning.RolloutCost(sim, horizon=1.0, disturbances=dist, eps_abs=1e-3)
    r = sim.run(duration=1.0, disturbances=dist)
    assert np.isclose(cost(cost.x0_gains), np.sum(np.sqrt(r.errors ** 2 + 1e-6)) * 1e-3, rtol=1e-12)


def test_smoothed_replaces_sign_only():
    s = tuning.smoothed(controllers.get("smc"))
    assert s.position.reaching.kind == "tanh" and "eps_pos" in s.gains()
    assert tuning.smoothed(controllers.get("fotismc")).attitude.reaching.kind == "sat"


def test_unknown_gain_refused():
    sim = simulate.Simulator(controllers.get("fotismc"), references.r155())
    from afotis_casadi.errors import ParameterError
    with pytest.raises(ParameterError, match="no gain 'zeta'"):
        tuning.RolloutCost(sim, 0.1, names=["zeta"])
