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
# # 07 — Lyapunov conditions, checked numerically
#
# The reaching condition `s ṡ ≤ −η|s|` and `V = s²/2 (+ (k̂ − k*)²/(2γa))` built from the controller's own
# graphs (derivations/03–06), checked along a flight and as a worst case over a box of states and disturbances.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from afotis_casadi.control import controllers
from afotis_casadi.analysis import lyapunov as L
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import simulate

QUICK = os.environ.get("AFOTIS_QUICK") == "1"
rho, eta = 1.34, 0.1
ctrl = controllers.get("fotismc")
cond = L.channel_conditions(ctrl, "x", eta)

# %% [markdown]
# ## Worst case vs the switching gain
# Max of `R = s ṡ + η|s|` over the box outside the boundary layer, for a range of k. The zero crossing is the
# smallest violation-free gain; the reconstruction's sufficient condition is `k ≥ ρ + η`.

# %%
ks = np.linspace(0.8, 2.0, 7 if QUICK else 25)
worst = [L.worst_case(cond, k, rho, starts=4).value for k in ks]
k_min = L.smallest_gain(cond, rho)
plt.plot(ks, worst, "o-"); plt.axhline(0, color="k", lw=0.8)
plt.axvline(rho + eta, color="C1", ls="--", label="ρ + η"); plt.axvline(k_min, color="C2", ls=":", label="k_min (numeric)")
plt.xlabel("k"); plt.ylabel("max R over the box"); plt.legend();
print(f"k_min = {k_min:.4f}, ρ + η = {rho + eta:.4f}, ρ + η − ks ε = {rho + eta - 0.05:.4f}")

# %% [markdown]
# ## Replay the maximiser for k < ρ: the violation is real

# %%
wc = L.worst_case(cond, 1.0, rho, starts=8)
s, R = L.replay(ctrl, "x", wc.maximiser, 1.0, steps=300)
print("max R", wc.value, "| replay: s from", s[0], "to", s[-1], "| R > 0 throughout:", bool(np.all(R > 0)))

# %% [markdown]
# ## Along an S2 flight

# %%
r = simulate.Simulator(controllers.get("afotismc"), references.r155()).run(
    duration=30.0 if QUICK else None, disturbances=scenarios.get("S2").with_seed(1))
rep = L.along_trajectory(r, controllers.get("afotismc"), eta)
for ch, e in rep.items():
    print(f"{ch:6s} holds {e['holds_fraction'] * 100:5.1f} %  reaching {e['reaching_time']:.3f} s (bound "
          f"{e['reaching_bound']:.3g})  k̂ {e['khat_final']:.3f} vs k* {e['k_star']:.3f}")
L.lyapunov_plot(r, rep, "z");
