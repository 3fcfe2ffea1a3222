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
# # 05 — Tuning gains: IPOPT through the rolled-out closed loop vs a genetic algorithm
#
# derivations/08. The cost is `Σ IAE + w·∫(U1−mg)²+U2²+U3²+U4² dt` over a scenario. The NLP route rolls the
# controller's own CasADi step out with `mapaccum`, differentiates it in reverse mode and hands value and
# gradient to IPOPT; the GA (pymoo) evaluates the true closed loop, a population at a time, in parallel.
# The NLP differentiates the law that flies, so that law needs finite slopes: here AFOTISMC with its
# regularised `sig^γ` (width `delta` = 1e-3 in both loops, derivations/05).
# Both search the same box (log-uniform for gains on (0, ∞), linear for α, γ). `AFOTIS_QUICK=1` shortens
# everything for CI; the full head-to-head is `python bench/bench_tuning.py --head-to-head`.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from afotis_casadi.sim import batch, simulate
from afotis_casadi.control import controllers
from afotis_casadi.analysis import plots
from afotis_casadi.model import references, scenarios
from afotis_casadi import tuning

QUICK = os.environ.get("AFOTIS_QUICK") == "1"
HORIZON = 1.0 if QUICK else 20.0
WIDTHS = {"delta_pos": 1e-3, "delta_att": 1e-3}
problem = tuning.TuningProblem("afotismc", horizon=HORIZON, jit=not QUICK, start=WIDTHS)
print(problem.box.as_dict())

# %% [markdown]
# ## The gradient is exact
# Central differences against the reverse-mode gradient of the rolled-out cost — the very cost `simulate`
# reports — on a short horizon. Anti-windup and the yaw shaper are off for this check: the hold and the
# shaper's bang-bang plan of S1's initial 0.5 rad heading change are switches (derivations/01, "Anti-windup",
# "Yaw command shaper"), so across them the cost is smooth only piecewise.

# %%
sim = simulate.Simulator(controllers.get("afotismc"), references.r155())
rc = tuning.RolloutCost(sim, 0.5, scenarios.get("S1").with_seed(0), effort=0.01, gains={**WIDTHS, "antiwindup": 0.0,
                                                                                      "yaw_shaper": 0.0})
x = rc.x0_gains
J, g = rc.value_and_gradient(x)
fd = []
for i in range(len(x)):
    d = 1e-5 * abs(x[i])
    xp, xm = x.copy(), x.copy()
    xp[i] += d
    xm[i] -= d
    fd.append((rc(xp) - rc(xm)) / (2 * d))
rel = np.abs(np.array(fd) - g) / np.maximum(np.abs(g), 1e-3 * np.abs(g).max())
for n, gi, r in zip(rc.names, g, rel):
    print(f"{n:<12} dJ/dk = {gi:+.5e}   relative FD error {r:.1e}")
assert rel.max() < 1e-5

# %% [markdown]
# ## NLP and GA on the same problem

# %%
nlp = tuning.tune_nlp(problem, budget=15 if QUICK else 60, progress=print)
with batch.Evaluator(workers=1 if QUICK else 2) as ev:
    ga = tuning.tune_ga(problem, budget=12 if QUICK else 600, pop_size=6 if QUICK else 50, seed=0, evaluator=ev)
print(f"defaults: {nlp.cost_default:.4f}")
for r in (nlp, ga):
    print(f"{r.method}: true cost {r.cost:.4f}, {r.evaluations:.0f} evaluations, {r.wall:.1f} s")
fig = plots.tuning_history_plot([nlp, ga])

# %% [markdown]
# ## The tuned gains on the full flight
# Tuning on a horizon is cheaper; the true test is the whole S1 path.

# %%
full = None if not QUICK else 2.0
for label, gains in (("default", problem.full_gains(problem.z_start)), ("nlp", nlp.gains), ("ga", ga.gains)):
    r = batch.run_job(batch.Job.make("afotismc", "S1", 0, gains, duration=full, jit=not QUICK))
    print(f"{label:<8} IAE " + " ".join(f"{k} {v:.3f}" for k, v in r["IAE"].items()))

# %%
plt.figure()
names = list(problem.box.names)
d = problem.full_gains(problem.z_start)
plt.semilogy(range(len(names)), [d[n] for n in names], "ko", label="default")
plt.semilogy(range(len(names)), [nlp.gains[n] for n in names], "C0s", label="nlp")
plt.semilogy(range(len(names)), [ga.gains[n] for n in names], "C1^", label="ga")
plt.xticks(range(len(names)), names, rotation=60)
plt.legend()
plt.tight_layout()
