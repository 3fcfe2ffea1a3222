import math

import numpy as np

from afotis_casadi.model.names import CHANNELS
from afotis_casadi.sim import metrics
from afotis_casadi.sim.result import SimulationResult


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


def test_chattering_index_of_hand_computed_sequences():
    h = 1e-3
    # a ±1 square wave at the sample rate against a limit of 2: each step swings 2 = one full limit (2)
    # → N − 1 full swings in N h seconds
    U = np.zeros((1000, 4))
    U[:, 1] = np.where(np.arange(1000) % 2, 1.0, -1.0)
    # a ramp 0 → 0.5 over the run against a limit 0.5: one full swing in total
    U[:, 2] = np.linspace(0, 0.5, 1000)
    # a sine of amplitude A at f Hz over whole periods: TV = 4 A f T → index 4 A f / U_max
    t = np.arange(1000) * h
    U[:, 3] = 0.02 * np.sin(2 * np.pi * 5 * t)
    ci = metrics.chattering_index(U, h, [10.0, 2.0, 0.5, 0.05])
    assert ci[0] == 0
    assert ci[1] == (999 * 2.0 / 2.0) / 1.0
    assert abs(ci[2] - 1.0) < 1e-12
    assert abs(ci[3] - 4 * 0.02 * 5 / 0.05) < 0.02  # 200 samples a period miss the peaks by < 0.25 %


def test_saturation_fraction_and_high_frequency_power():
    h = 1e-3
    U = np.zeros((2000, 4))
    U[:, 0] = np.where(np.arange(2000) < 500, 0.0, 5.0)          # thrust at 0 a quarter of the time
    U[:, 1] = np.where(np.arange(2000) % 4 == 0, 0.5, 0.1)       # at +limit a quarter of the time
    U[:, 2] = -0.5                                               # at −limit always
    sat = metrics.saturation_fraction(U, [10.0, 0.5, 0.5, 0.05])
    assert list(sat) == [0.25, 0.25, 1.0, 0.0]
    t = np.arange(2000) * h
    V = np.column_stack([np.sin(2 * np.pi * 2 * t), np.sin(2 * np.pi * 50 * t),
                         np.sin(2 * np.pi * 2 * t) + np.sin(2 * np.pi * 50 * t), np.ones(2000)])
    hf = metrics.high_frequency_fraction(V, h, cutoff=10.0)
    assert hf[0] < 1e-20 and abs(hf[1] - 1) < 1e-12 and abs(hf[2] - 0.5) < 1e-12 and hf[3] == 0


def test_metrics_reports_and_figures_import_no_symbolic_layer():
    """The NumPy layers (metrics, Monte Carlo, claims, figures) read only the shared names: importing them
    loads neither CasADi nor the controllers (checked in a fresh interpreter)."""
    import subprocess
    import sys
    code = ("import sys\nimport afotis_casadi.sim.metrics, afotis_casadi.sim.montecarlo, afotis_casadi.report.claims, "
            "afotis_casadi.analysis.plots, afotis_casadi.report.report_figures\n"
            "bad = [m for m in ('casadi', 'afotis_casadi.control.controllers', 'afotis_casadi.model.plant') if m in sys.modules]\n"
            "print(','.join(bad))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "", p.stdout + p.stderr


def test_run_metrics_is_the_one_schema_and_its_flat_row_matches_the_analytic_values():
    """``RunMetrics``: ``simulate``'s dict is its ``to_dict``; the flat row and the torque maxima equal the
    hand-computed values of the synthetic run; a diverged run is NaN flat and ∞ in a table."""
    import json
    r = _result()
    m = metrics.RunMetrics.of(r)
    assert json.dumps(m.to_dict()) == json.dumps(metrics.summary(r))
    assert list(m) == ["IAE", "ISI", "TV", "chattering", "reaching_time", "reaching_tol", "duration"]
    assert m["khat_max"] is None and "khat_max" not in m and "IAE" in m and len(m) == 7
    row = m.row()
    assert abs(row["IAE_position"] - (4.0 + math.pi)) < 4e-3  # ∫|sin| + ∫0.5 over one period
    N, T = r.t.size, r.t.size * r.h
    u2_max = metrics.input_limits(r)[1]
    assert row["chattering_U2"] == 2 * (N - 1) / (T * u2_max)
    assert row["chattering_torques"] == row["chattering_U2"]  # U3, U4 constant
    assert row["saturation_torques"] == (1.0 if u2_max <= 1.0 else 0.0)  # U2 = ±1 against its limit
    assert math.isnan(row["khat_max"]) and json.loads(json.dumps(m.to_dict()))["IAE"] == m.IAE
    bad = metrics.RunMetrics(diverged="x diverged at t = 1 s", cost=2e6)
    assert all(math.isnan(v) for v in bad.row().values()) and set(bad.row()) == set(row)
    inf = bad.or_infinite()
    assert inf.torque_chattering == math.inf and inf.IAE["psi"] == math.inf and m.or_infinite() is m


def test_run_metrics_percentile_is_numpys_per_entry():
    runs = [metrics.RunMetrics.of(_result(T=T)) for T in (1.0, 2.0, 3.0, 5.0)]
    p = metrics.RunMetrics.percentile(runs, 95)
    assert p.IAE["x"] == np.percentile([m.IAE["x"] for m in runs], 95)
    assert p.chattering["index"]["U2"] == np.percentile([m.chattering["index"]["U2"] for m in runs], 95)
    assert p.diverged is None and p.reaching_time is None
