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
# # 02 — Fractional-order operators
#
# Grünwald–Letnikov, Oustaloup and refined Oustaloup realisations of `D^r` (derivations/02): accuracy in the
# frequency domain against `(jω)^r`, in the time domain against analytic Riemann–Liouville results, and
# why they are realised as cascades of first-order sections.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np
from scipy.special import gamma

from afotis_casadi.operators import fractional as F
from afotis_casadi.operators import sections
from afotis_casadi.operators import frequency

QUICK = os.environ.get("AFOTIS_QUICK") == "1"
h = 1e-3

# %% [markdown]
# ## Frequency domain: the derivations/02 targets

# %%
for method, N, band, judge in [("oustaloup", 2, (0.02, 50), (0.02, 50)), ("refined", 2, (0.02, 50), (0.02, 50)),
                               ("oustaloup", 5, (0.002, 500), (0.02, 50))]:
    op = F.operator(0.5, method, h, N, band)
    print(frequency.format_table(op, frequency.error_table(op, judge, discrete=False)), "\n")

# %%
frequency.bode_plot(F.operator(0.5, "refined", h), discrete=True);

# %% [markdown]
# ## Time domain: `D^α t^k` against `Γ(k+1)/Γ(k+1−α) t^{k−α}` (GL, full memory)

# %%
t = np.arange(0, 2, h)
fig, ax = plt.subplots()
for k in (0, 1, 2):
    y = F.apply(0.5, t ** k, h)
    ax.plot(t, y, label=f"GL D^0.5 t^{k}")
    ax.plot(t[1:], gamma(k + 1) / gamma(k + 0.5) * t[1:] ** (k - 0.5), "k:", lw=1)
ax.set_ylim(0, 4); ax.legend(); ax.set_xlabel("t [s]");

# %% [markdown]
# ## Integrals are built integrator-first
# `I^0.5 = s^0.5 · (1/s)`: an exact integrator, then the refined approximation of `s^0.5`. Its output
# derivative `ẏ = C(Aξ + Bu)` needs no `u̇` — which is why `sig^γ(e)` never gets differentiated.

# %%
op = F.operator(-0.5, "refined", h)
print(op.describe(), "| needs u̇:", op.needs_udot)

# %% [markdown]
# ## Why a cascade of sections: the expanded polynomial diverges at 1 ms

# %%
import scipy.signal
T = 50 if QUICK else 200
tt = np.arange(0, T, h)
g, z, p = sections.oustaloup(0.5, 4, (0.02, 50))
bd, ad, _ = scipy.signal.cont2discrete((g * np.poly(-z), np.poly(-p)), h, method="bilinear")
with np.errstate(all="ignore"):
    poly = scipy.signal.lfilter(np.ravel(bd), ad, np.ones_like(tt))
cascade = F.operator(0.5, "oustaloup", h, N=4).apply(np.ones_like(tt))
print("polynomial form, last value:", poly[-1], "| cascade:", cascade[-1], "| DC gain ωb^r:", 0.02 ** 0.5)
