import math

import numpy as np

from afotis_casadi import metrics
from afotis_casadi.controllers import CHANNELS
from afotis_casadi.simulate import SimulationResult


def _result(h=1e-3, T=2 * math.pi):
    t = np.arange(0, T, h)
    names = [f"e_{c}" for c in CHANNELS] + ["U1", "U2", "U3", "U4", "s_x"]
    rec = np.zeros((t.size, len(names)))
    rec[:, 0] = np.sin(t)                       # ∫|sin| over one period = 4
    rec[:, 2] = 0.5                             # ∫0.5 = π
    rec[:, 6] = 2.0                             # ISI of U1 = 4 T
    rec[:, 7] = np.where(np.arange(t.size) % 2, 1.0, -1.0)  # chattering ±1: TV = 2 (N − 1)
    rec[:, 10] = np.exp(-t)
    return SimulationResult(t=t, x=np.zeros((t.size, 12)), x_final=np.zeros(12), record=rec, names=names,
                            memory_final=np.zeros(0), info={"h": h})


def test_iae_isi_tv_against_analytic_values():
    r = _result()
    iae, isi, tv = metrics.iae(r), metrics.isi(r), metrics.total_variation(r)
    assert abs(iae["x"] - 4.0) < 2e-3 and abs(iae["z"] - math.pi) < 2e-3 and iae["y"] == 0
    assert abs(isi["U1"] - 4 * 2 * math.pi) < 1e-2
    assert tv["U2"] == 2 * (r.t.size - 1) and tv["U1"] == 0


def test_reaching_time_of_exponential():
    r = _result()
    # e^{−t} ≤ 0.01 first at t = ln 100
    assert abs(metrics.reaching_times(r, tol=0.01)["x"] - math.log(100)) < 2e-3
    assert math.isnan(metrics.reaching_time(r.t, np.ones_like(r.t), 0.1))
