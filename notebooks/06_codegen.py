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
# # 06 — Embeddable C controllers
#
# Generate a stateful C99 controller from the same graphs, build it with strict flags, and check it flies
# exactly like the Python controller (double) and nearly like it (float32).

# %%
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from afotis_casadi import codegen
from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios
from afotis_casadi.codegen import sil

QUICK = os.environ.get("AFOTIS_QUICK") == "1"
have_cc = shutil.which("gcc") is not None and shutil.which("make") is not None
work = Path(tempfile.mkdtemp())

# %%
ctrl = controllers.get("afotismc")
folder = codegen.generate(ctrl, work / "afotismc_double", real="double")
print(sorted(p.name for p in folder.iterdir()))
print((folder / "afotis_ctrl.h").read_text()[:1500])

# %% [markdown]
# Build by hand exactly as firmware would: `make -C <folder>` (strict `-std=c99 -Wall -Wextra -Werror -pedantic`).

# %%
if have_cc:
    print(subprocess.run(["make", "-C", str(folder)], capture_output=True, text=True).stdout)

# %% [markdown]
# ## Closed loop: compiled C controller vs the CasADi controller, same plant and disturbances

# %%
ref, dist = references.r155(), scenarios.get("S1").with_seed(1)
duration = 20.0 if QUICK else None
if have_cc:
    cc = codegen.CompiledController(folder)
    fc = sil.closed_loop(cc, ref, dist, duration=duration)
    t, Xc, Uc, st = fc.t, fc.states, fc.inputs, fc.status
    fp = sil.closed_loop(codegen.CasadiController(ctrl), ref, dist, duration=duration)
    Xp, Up = fp.states, fp.inputs
    print("max |ΔU| double:", np.abs(Uc - Up).max(), "| rejected steps:", int(st.sum()))
    ff = codegen.generate(ctrl, work / "afotismc_float", real="float")
    fl = sil.closed_loop(codegen.CompiledController(ff), ref, dist, duration=duration)
    Xf, Uf = fl.states, fl.inputs
    fig, ax = plt.subplots(2, 1, sharex=True)
    ax[0].plot(t, Xp[:, 0], label="CasADi"); ax[0].plot(t, Xf[:, 0], "--", label="C float32"); ax[0].legend()
    ax[1].plot(t, Uf[:, 1] - Up[:, 1]); ax[1].set_ylabel("ΔU2 float − double"); ax[1].set_xlabel("t [s]")

# %% [markdown]
# ## Bad input never propagates
# A NaN or infinite entry (or one above `AFOTIS_INPUT_MAX`) returns a non-zero status and the safe command
# `[m g, 0, 0, 0]`; the memory is left as it was.

# %%
if have_cc:
    cc.init()
    print(cc.step(np.r_[np.nan, np.zeros(11)], np.zeros(12)))
    print(cc.step(np.zeros(12), np.zeros(12)))
