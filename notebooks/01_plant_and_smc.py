# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 01 — The plant and the conventional SMC cascade
#
# The quadrotor of derivations/01 as a CasADi graph, the references of derivations/01, and the conventional sliding-mode
# cascade (derivations/01, 03) flown through a scenario. Set `AFOTIS_QUICK=1` for a short run.

# %%
import os

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from afotis_casadi.control import controllers
from afotis_casadi.sim import metrics, simulate
from afotis_casadi.model import plant, references, scenarios
from afotis_casadi.analysis import plots
from afotis_casadi.model.params import NOMINAL

QUICK = os.environ.get("AFOTIS_QUICK") == "1"

# %% [markdown]
# ## The plant is a symbolic function `f(x, U, d, p)`
# Parameters are an input, so uncertainty and tuning vary them without rebuilding the graph.

# %%
f = plant.plant_function()
print(f)
x_hover = np.zeros(12); x_hover[2] = 2.0
acc = np.array(f(x_hover, [NOMINAL.m * NOMINAL.g, 0, 0, 0], np.zeros(6), NOMINAL.vector())).ravel()[6:]
print("hover accelerations:", acc)
assert np.allclose(acc, 0)

# %% [markdown]
# Ground effect (Cheeseman–Bennett) raises thrust near the ground, held at 4/3 below z_c = R/2:

# %%
z = np.linspace(0, 0.5, 200)
rho = [float(ca.evalf(plant.ground_effect(ca.DM(v), NOMINAL.R))) for v in z]
plt.plot(z, rho); plt.xlabel("z [m]"); plt.ylabel("ρ(z)"); plt.grid(alpha=0.3);

# %% [markdown]
# ## Fly the SMC cascade
# `smc-sat` (boundary layer) through L80 without disturbance, then `smc` (sign) through S1.

# %%
duration = 10.0 if QUICK else None
sim = simulate.Simulator(controllers.get("smc-sat"), references.l80())
print(f"graph built in {sim.build_time * 1e3:.0f} ms, {sim.step.n_instructions()} instructions per step")
res = sim.run(duration=duration)
print({k: round(v, 4) for k, v in metrics.iae(res).items()})
plots.states_plot(res);

# %%
sim = simulate.Simulator(controllers.get("smc"), references.r155())
res = sim.run(duration=20.0 if QUICK else None, disturbances=scenarios.get("S1").with_seed(0))
print({k: round(v, 4) for k, v in metrics.iae(res).items()})
plots.inputs_plot(res);
