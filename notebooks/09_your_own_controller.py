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
# # 08 — Your own controller: declare a surface, derive it, fly it, tune it, generate C, check it
#
# Two designs written only against the public API (`derivations/10_your_own_controller.md`): an integral
# surface `s = ė + λe + κ∫e`, and a fractional one `s = ė + λ1 e + λ2 I^β[tanh(e/δ)]` with an adaptive gain.
# Neither is registered in the package. Set `AFOTIS_QUICK=1` for a short run.

# %%
import os
import tempfile

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from afotis_casadi import POSITIVE, UNIT_OPEN, AdaptiveGain, CascadeController, Design, GainSpec, ReachingLaw, Surface
from afotis_casadi import codegen, tuning
from afotis_casadi.analysis import inspection, lyapunov
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import simulate

QUICK = os.environ.get("AFOTIS_QUICK") == "1"
T = 5.0 if QUICK else 40.0

# %% [markdown]
# ## Declare: a surface is its gains and one expression
# `ctx.fractional(order, signal)` gives any signal's fractional integral or derivative; the toolkit keeps
# the operator's state as controller memory and registers its derivative rule for the engine.

# %%
class IntegralSurface(Surface):
    name = "integral"
    gains = (GainSpec("lam", **POSITIVE, doc="λ"), GainSpec("kappa", **POSITIVE, doc="κ"))

    def expression(self, ctx, k, mem):
        return ctx.edot + k["lam"] * ctx.e + k["kappa"] * ctx.fractional(-1, ctx.e, name="int_e"), {}


class FractionalIntegralSurface(Surface):
    name = "fractional-integral"
    gains = (GainSpec("lam1", **POSITIVE), GainSpec("lam2", **POSITIVE), GainSpec("beta", **UNIT_OPEN))

    def __init__(self, delta):
        self.delta = delta

    def expression(self, ctx, k, mem):
        y = ctx.fractional(-k["beta"], ca.tanh(ctx.e / self.delta), name="Ibeta_tanh_e", integer_part=-1)
        return ctx.edot + k["lam1"] * ctx.e + k["lam2"] * y, {}


integral = CascadeController(
    "integral-smc", Design(IntegralSurface(), ReachingLaw("sat", linear=True)),
    Design(IntegralSurface(), ReachingLaw("sat", linear=True)),
    {"lam_pos": 2.0, "kappa_pos": 0.5, "k_pos": 1.5, "eps_pos": 0.05, "ks_pos": 1.0,
     "lam_att": 15.0, "kappa_att": 5.0, "k_att": 1.0, "eps_att": 0.05, "ks_att": 5.0})
adaptive = lambda: AdaptiveGain(dead_zone=0.05, k_max="limits")
fractional = CascadeController(
    "fractional-integral-asmc",
    Design(FractionalIntegralSurface(0.5), ReachingLaw("sat", linear=True, adaptive=True), adaptive()),
    Design(FractionalIntegralSurface(0.2), ReachingLaw("sat", linear=True, adaptive=True), adaptive()),
    {"lam1_pos": 2.0, "lam2_pos": 1.0, "beta_pos": 0.5, "eps_pos": 0.05, "ks_pos": 1.0, "gamma_a_pos": 1.0,
     "lam1_att": 15.0, "lam2_att": 10.0, "beta_att": 0.5, "eps_att": 0.05, "ks_att": 5.0, "gamma_a_att": 0.5})
print(fractional.gain_names)
print(fractional.memory_layout())

# %% [markdown]
# ## Derive and inspect
# The engine differentiates `s` along `e → ė → ë = f + g u − q̈d` and the operator's rule, and solves for `u`.

# %%
print(inspection.format_report(inspection.law_report(fractional, "x")))

# %% [markdown]
# ## Fly both on S1 against the wind-like gusts

# %%
ref = references.r155()
runs = {c.name: simulate.Simulator(c, ref).run(duration=T, disturbances=scenarios.get("S1").with_seed(0))
        for c in (integral, fractional)}
fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
for name, r in runs.items():
    ax[0].plot(r.t, r["e_z"], label=name)
    ax[1].plot(r.t, r["s_z"], label=name)
ax[0].set_ylabel("e_z (m)"); ax[1].set_ylabel("s_z"); ax[1].set_xlabel("t (s)"); ax[0].legend()
for name, r in runs.items():
    print(name, "IAE z", float(np.sum(np.abs(r["e_z"])) * r.info["h"]))

# %% [markdown]
# ## Tune (GA, a small budget here) — the design's own gains and domains define the search box
# The tuner names a controller so that worker processes can rebuild it: a design is named by its file,
# `FILE.py:FACTORY` — here the same integral surface, saved in `examples/designs/`.

# %%
from pathlib import Path

import afotis_casadi
spec = f"{Path(afotis_casadi.__file__).resolve().parent.parent / 'examples' / 'designs' / 'integral_smc.py'}:make"
res = tuning.tune_ga(tuning.TuningProblem(spec, scenarios=("S1",), horizon=3.0),
                     budget=8 if QUICK else 200, pop_size=4 if QUICK else 20, seed=0)
print(f"cost {res.cost_default:.4g} -> {res.cost:.4g}")
print({n: round(v, 4) for n, v in res.gains.items()})

# %% [markdown]
# ## Generate C and check it against the graph

# %%
with tempfile.TemporaryDirectory() as tmp:
    folder = codegen.generate(fractional, os.path.join(tmp, "c"))
    codegen.build(folder, "shared")
    compiled, model = codegen.CompiledController(folder), codegen.CasadiController(fractional)
    r = runs["fractional-integral-asmc"]
    refs = np.column_stack([r[n] for n in r.names[:12]])
    diff = max(float(np.max(np.abs(compiled.step(r.x[k], refs[k])[0] - model.step(r.x[k], refs[k])[0])))
               for k in range(0, min(r.t.size, 2000), 10))
    print("largest |U_C − U_graph| along the flight:", diff)

# %% [markdown]
# ## The reaching condition along the flight

# %%
along = lyapunov.along_trajectory(runs["integral-smc"], integral, 0.1, ("z", "psi"))
for ch, v in along.items():
    print(ch, f"s ṡ ≤ −η|s| holds {v['holds_fraction']:.1%} of the time outside the boundary layer")
