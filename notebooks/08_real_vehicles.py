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
# # 08 — Real vehicles: motors, sampling, delay and sensor noise (derivations/01)
#
# The same closed-loop graph with each part of a flight controller's reality switched on: a vehicle preset
# with per-rotor motors (rotor speeds become states), the controller at 500 Hz with one period of delay, and
# motion-capture + IMU noise. Set `AFOTIS_QUICK=1` for a short run.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from afotis_casadi.control import controllers
from afotis_casadi.sim import metrics, simulate
from afotis_casadi.model import references, scenarios, vehicles
from afotis_casadi.model.loop import IDEAL

QUICK = os.environ.get("AFOTIS_QUICK") == "1"
T = 6.0 if QUICK else None

# %% [markdown]
# ## Presets: limits follow from the rotors
# The Crazyflie's thrust and torque limits come from its rotor-speed range and its `x` mixing (a small
# linear programme per axis at hover thrust), not from a table.

# %%
for name in vehicles.names():
    p = vehicles.params(name)
    print(f"{name:<12} m = {p.m:g} kg, config {p.config}, tau_m = {p.tau_m}, limits: U1 {p.lim.U1_max:.4g} N, "
          f"U2 {p.lim.U2_max:.4g}, U3 {p.lim.U3_max:.4g}, U4 {p.lim.U4_max:.4g} N·m")

# %% [markdown]
# ## The Crazyflie on S5, its own gains, ideal vs realistic loop
# The vehicle's shipped gains were tuned on S5 (motors, 500 Hz, delay, noise). Flown on the ideal loop of
# derivations/01 and on S5, then the rotor speeds against their limit.

# %%
cf = vehicles.params("crazyflie")
ctrl = controllers.get("afotismc", vehicle="crazyflie")
print(ctrl.provenance.get("source"))
ref = references.builtin("AGILE")
s5 = scenarios.get("S5")
runs = {}
for label, params, loop in (("ideal actuators, 1 kHz, no noise", cf.replace(tau_m=None, omega_max=None), IDEAL),
                            ("S5: motors, 500 Hz + delay, noise", cf, s5.loop)):
    sim = simulate.Simulator(ctrl, ref, params=params, loop=loop)
    runs[label] = r = sim.run(duration=T, disturbances=s5.with_seed(0))
    ch = metrics.chattering(r)
    print(f"{label:<36} Σ IAE x,y,z {sum(metrics.iae(r)[c] for c in 'xyz'):.3f}; chattering U2..U4 "
          + ", ".join(f"{ch['index'][u]:.2f}" for u in ("U2", "U3", "U4")) + " /s")

# %%
fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
for label, r in runs.items():
    ax[0].plot(r.t, r["x"], label=label)
    ax[1].plot(r.t, r["U2"], label=label)
ax[0].plot(r.t, r["x_d"], "k--", lw=0.8, label="x_d")
r = runs["S5: motors, 500 Hz + delay, noise"]
for i in range(1, 5):
    ax[2].plot(r.t, r[f"Omega{i}"], lw=0.8, label=f"Ω{i}")
ax[2].axhline(cf.omega_max, color="k", lw=0.8, ls=":")
ax[0].set_ylabel("x (m)"); ax[1].set_ylabel("U2 (N·m)"); ax[2].set_ylabel("rotor speed (rad/s)")
ax[2].set_xlabel("t (s)")
for a in ax:
    a.legend(fontsize=7)
omega = np.column_stack([r[f"Omega{i}"] for i in range(1, 5)])
assert omega.max() <= cf.omega_max and omega.min() >= cf.omega_min
