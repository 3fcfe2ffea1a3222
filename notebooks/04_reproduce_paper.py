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
# # 04 — Reproducing the paper: SMC, FOGSMC, FOTISMC, AFOTISMC through S1–S4
#
# derivations/09. The same campaign as `afotis reproduce`: every controller with its shipped tuned gains
# (GA at the paper's budget, tuned on S1), S2 as a Monte Carlo, S3 with and without ground effect, S4 sweeping
# α. `AFOTIS_QUICK=1` runs the shortened plan (`afotis reproduce --quick`).

# %%
import os

import matplotlib.pyplot as plt

from afotis_casadi.sim import batch
from afotis_casadi.control import controllers
from afotis_casadi.report import reproduce

QUICK = os.environ.get("AFOTIS_QUICK") == "1"
plan = reproduce.Plan.quick() if QUICK else reproduce.Plan.full()
for c in reproduce.COMPARED:
    print(c, controllers.get(c).provenance.get("source"))

# %%
with batch.Evaluator(workers=1 if QUICK else 2) as ev:
    results = reproduce.campaign(plan, ev)

# %% [markdown]
# ## The paper's claims against this reconstruction

# %%
for scen in ("S1", "S2"):
    for row in reproduce.claims(results, scen):
        meas = ", ".join(f"{k} {v:+.1f} %" for k, v in row["measured"])
        margin = "" if row["margin_pp"] is None else f" ({row['margin_pp']:+.1f} pp)"
        print(f"{scen} {row['id']} {row['claim']:<55} {meas:<60} {row['verdict']}{margin}")

# %% [markdown]
# ## Figures

# %%
from afotis_casadi.report import report_figures
ser = reproduce.series(plan)
figdir = "notebook_figures"
os.makedirs(figdir, exist_ok=True)
paths = report_figures.all_figures(results, ser, figdir, plan)
print([str(p) for p in paths])

# %%
fig = plt.figure(figsize=(8, 3))
s4 = results["S4"]
plt.plot([float(a) for a in s4], [m["IAE"]["z"] for m in s4.values()], "o-")
plt.xlabel("α"); plt.ylabel("IAE z (S4)")
