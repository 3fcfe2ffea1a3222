"""Lyapunov checks (derivations/03–06): worst case vs the analytic condition, replay of the maximiser, trajectories."""
import json

import numpy as np
import pytest
from s1_sets import s1_controller, s1_file

from afotis_casadi.analysis import lyapunov as L
from afotis_casadi.cli import main
from afotis_casadi.control import controllers
from afotis_casadi.errors import ParameterError
from afotis_casadi.model import names, references, scenarios
from afotis_casadi.sim import simulate

RHO, ETA = 1.34, 0.1  # wind-like bound in x (derivations/01: 0.8 + 0.4 + 0.08 + 0.056 ≈ 1.34)


@pytest.fixture(scope="module")
def fot_x():
    # hand-set gains: the 5 % agreement with ρ + η below is a property of their small ks·ε slack
    c = controllers.get("fotismc", tuned=False)
    return c, L.channel_conditions(c, "x", ETA)


def test_conditions_come_from_the_law(fot_x):
    # outside the layer the closed-loop ṡ is exactly the reaching law plus Δ (the law cancels f, q̈d, ẏ)
    c, cond = fot_x
    F = cond.function()
    rng = np.random.default_rng(0)
    g = c.gains()
    for _ in range(200):
        vals = {n: rng.uniform(-1, 1, cond.variables[n].numel()) for n in cond.variables}
        k = rng.uniform(0.5, 3)
        s, sdot, R, V, Vdot = (float(v) for v in F(*[vals[n] for n in cond.variables], k))
        sat = np.clip(s / g["eps_pos"], -1, 1)
        assert np.isclose(sdot, -g["ks_pos"] * s - k * sat + float(vals["Delta"][0]), atol=1e-10)
        assert np.isclose(R, s * sdot + ETA * abs(s)) and np.isclose(V, s * s / 2) and np.isclose(Vdot, s * sdot)


def test_no_violation_when_k_exceeds_rho_plus_eta(fot_x):
    _, cond = fot_x
    wc = L.worst_case(cond, RHO + ETA, RHO, starts=8)
    assert wc.value <= 0 and wc.solved >= 6


def test_violation_when_k_below_rho_and_replay_shows_it(fot_x):
    c, cond = fot_x
    k = 0.7 * RHO
    wc = L.worst_case(cond, k, RHO, starts=8)
    # analytic maximum of −ks s² + (ρ + η − k)|s| over |s| ≥ ε
    ks, eps = c.gains()["ks_pos"], c.gains()["eps_pos"]
    a = RHO + ETA - k
    s_star = max(a / (2 * ks), eps)
    assert wc.value > 0 and np.isclose(wc.value, -ks * s_star ** 2 + a * s_star, rtol=1e-4)
    assert abs(wc.maximiser["Delta"]) == pytest.approx(RHO)
    s, R = L.replay(c, "x", wc.maximiser, k, steps=300)
    assert np.all(R > 0)                                   # the condition is violated along the replay
    assert abs(s[-1]) > abs(s[0]) and abs(s[-1]) > eps     # and s never reaches the layer


def test_smallest_gain_matches_analytic(fot_x):
    c, cond = fot_x
    k_min = L.smallest_gain(cond, RHO)
    assert abs(k_min / (RHO + ETA) - 1) < 0.05                          # The reconstruction's sufficient k ≥ ρ + η
    exact = RHO + ETA - c.gains()["ks_pos"] * c.gains()["eps_pos"]     # with the linear term's slack
    assert abs(k_min - exact) < 1e-3


def test_adaptive_conditions_include_khat(fot_x):
    c = controllers.get("afotismc", tuned=False)
    cond = L.channel_conditions(c, "phi", ETA, k_star=2.0)
    assert "khat" in cond.variables and cond.adaptive
    F = cond.function()
    vals = {n: np.full(cond.variables[n].numel(), 0.3) for n in cond.variables}
    s, sdot, R, V, Vdot = (float(v) for v in F(*[vals[n] for n in cond.variables], 0.0))
    ga = c.gains()["gamma_a_att"]
    assert np.isclose(V, s * s / 2 + (0.3 - 2.0) ** 2 / (2 * ga))
    assert np.isclose(Vdot, s * sdot + (0.3 - 2.0) * abs(s))
    k_min = L.smallest_gain(cond, 1.0)
    assert abs(k_min - (1.0 + ETA - c.gains()["ks_att"] * c.gains()["eps_att"])) < 1e-3


@pytest.mark.parametrize("name", ["fotismc", "afotismc"])
def test_along_s2_flights_reports_every_channel(name):
    c = s1_controller(name)  # a stiff S1 set: every channel leaves its boundary layer on S2
    r = simulate.Simulator(c, references.r155()).run(disturbances=scenarios.get("S2").with_seed(1))
    rep = L.along_trajectory(r, c, ETA)
    assert set(rep) == set(names.CHANNELS)
    for ch, e in rep.items():
        assert 0 <= e["holds_fraction"] <= 1 and 0 < e["fraction_outside"] < 1
        s = r[f"s_{ch}"]
        R = s[:-1] * np.diff(s) / r.h + ETA * np.abs(s[:-1])
        assert e["worst_violation"] == pytest.approx(np.max(R[np.abs(s[:-1]) > e["layer"]]))
        if abs(e["s0"]) > e["layer"]:
            assert e["reaching_time"] <= e["reaching_bound"]  # finite-time bound |s(0)|/η respected
        if name == "afotismc":
            assert e["khat_max"] == pytest.approx(r[f"khat_{ch}"].max())


@pytest.mark.parametrize("box, rho, needle", [
    ({"e": [1.0, -1.0]}, 1.0, "box entry e is inverted"),
    ({"edot": [0.5, 0.5]}, 1.0, "box entry edot is empty"),
    ({"x": [0, 1]}, 1.0, "unknown box entry 'x'"),
    ({}, -0.5, "rho must be a finite number >= 0, got -0.5"),
    ({"f": [0, float("inf")]}, 1.0, "must be finite"),
])
def test_bad_box(box, rho, needle):
    with pytest.raises(ParameterError) as exc:
        L.check_box(box, rho)
    assert needle in str(exc.value)


def test_unknown_channel():
    with pytest.raises(ParameterError, match="unknown channel 'w'"):
        L.channel_conditions(controllers.get("fotismc"), "w", ETA)


def test_cli_writes_report_and_plots(tmp_path, capsys):
    box = tmp_path / "box.toml"
    box.write_text("e = [-0.5, 0.5]\nrho = 1.34\neta = 0.1\n")
    code = main(["lyapunov", "--controller", "fotismc", "--scenario", "S1", "--channel", "x", "--box", str(box),
                 "--gains", str(s1_file("fotismc")), "--duration", "20", "--out", str(tmp_path / "o"), "--quiet", "--json"])
    assert code == 0
    rep = json.loads(capsys.readouterr().out)
    w = rep["channels"]["x"]["worst_case"]
    g = s1_controller("fotismc").gains()  # the set the CLI was given
    assert w["rho"] == 1.34 and w["k"] == g["k_pos"]
    assert abs(w["k_min_numeric"] - (1.34 + 0.1 - g["ks_pos"] * g["eps_pos"])) < 2e-3
    # the worst case violates the condition exactly when the switching gain is below the smallest safe one
    assert w["violation"] == (w["k"] < w["k_min_numeric"])
    assert (tmp_path / "o" / "lyapunov_x.png").stat().st_size > 10_000


@pytest.mark.parametrize("args, needle", [(["--channel", "q"], "unknown channel 'q'"),
                                          (["--rho", "-2"], "rho must be a finite number >= 0"),
                                          (["--box", "/nonexistent.toml"], "cannot read box file")])
def test_cli_bad_input(capsys, args, needle):
    code = main(["lyapunov", "--controller", "fotismc", "--quiet", *args])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("holds, box, expect", [
    (1.0, None, "holds along the flight"),
    (0.95, None, "holds except 5.0% of the time outside the layer (worst s·ṡ + η|s| = 3 at t = 90.000 s)"),
    (0.9, None, "holds except 10.0%"),
    (0.73, None, "violated 27.0% of the time"),
    (1.0, -0.5, "holds along the flight (every step outside the layer); holds over the whole box"),
    (1.0, 2.0, "violated somewhere in the box (max s·ṡ + η|s| = 2)"),
])
def test_channel_verdict_every_branch(holds, box, expect):
    entry = {"holds_fraction": holds, "worst_violation": 3.0, "worst_time": 90.0}
    assert expect in L.channel_verdict(entry, box)


def test_lyapunov_plot_shows_the_worst_violation():
    """The V̇ axis includes its largest value (the issue: a percentile range hid a 3.79e5 peak)."""
    import matplotlib
    matplotlib.use("Agg")
    c = controllers.get("fotismc")
    r = simulate.Simulator(c, references.r155()).run(duration=2.0, disturbances=scenarios.get("S1").with_seed(0))
    along = L.along_trajectory(r, c, 0.1, ["psi"])
    fig = L.lyapunov_plot(r, along, "psi")
    lo, hi = fig.axes[2].get_ylim()
    vd = along["psi"]["Vdot"]
    assert lo <= np.nanmin(vd) and np.nanmax(vd) <= hi
