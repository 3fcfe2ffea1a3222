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
# # 03 — Deriving the control laws
#
# A controller is a *declaration* — surface + reaching law (+ adaptation) — that the derivation engine turns
# into a law (derivations/03–06). Here: the four paper controllers as declarations, their derived laws, a controller of
# our own, and a flight of each.

# %%
import os

from IPython.display import Math, display

from afotis_casadi.control import controllers
from afotis_casadi.analysis import inspection, plots
from afotis_casadi.sim import metrics, simulate
from afotis_casadi.model import references, scenarios
from afotis_casadi.design import render
from afotis_casadi.control.cascade import CascadeController
from afotis_casadi.design.declaration import Design
from afotis_casadi.design.reaching import ReachingLaw
from afotis_casadi.design.surfaces import FractionalTerminalIntegralSurface

QUICK = os.environ.get("AFOTIS_QUICK") == "1"

# %% [markdown]
# ## The derived laws, in the symbols of derivations/03–06

# %%
for name in ("smc", "fogsmc", "fotismc", "afotismc"):
    rep = inspection.law_report(controllers.get(name), "phi")
    print(name)
    display(Math(r"u = " + rep["u"]["latex"]))

# %%
print(inspection.format_report(inspection.law_report(controllers.get("afotismc"), "z")))

# %% [markdown]
# ## A declaration of our own: the FOTISMC surface with a tanh reaching law
# No law is typed: the engine differentiates the surface (operator derivation rule included) and solves
# for `u`.

# %%
mine = CascadeController(
    "fotismc-tanh",
    position=Design(FractionalTerminalIntegralSurface(), ReachingLaw("tanh", linear=True)),
    attitude=Design(FractionalTerminalIntegralSurface(), ReachingLaw("tanh", linear=True)),
    defaults=controllers.get("fotismc").defaults)
law, *_ = mine.attitude.symbolic_law(("phi",), opaque=True)
display(Math(r"u = " + render.latex(law.u)))

# %% [markdown]
# ## Fly them through S1

# %%
duration = 20.0 if QUICK else None
results = {}
for c in [controllers.get(n) for n in ("smc", "fogsmc", "fotismc", "afotismc")] + [mine]:
    sim = simulate.Simulator(c, references.r155())
    results[c.name] = sim.run(duration=duration, disturbances=scenarios.get("S1").with_seed(1))
print(f"{'controller':<14}" + "".join(f"{ch:>9}" for ch in ("x", "y", "z", "phi", "theta", "psi")))
for name, r in results.items():
    print(f"{name:<14}" + "".join(f"{v:9.3f}" for v in metrics.iae(r).values()))

# %%
plots.sliding_plot(results["afotismc"]);
