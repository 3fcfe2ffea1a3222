"""The laws that fly: regularised sig^γ, sign boundary layers, the measurement filter, bounded adaptation."""
import math

import casadi as ca
import numpy as np
import pytest
import scipy.signal
from s1_sets import s1_controller

from afotis_casadi.control import controllers
from afotis_casadi.design.reaching import switch
from afotis_casadi.design.sensing import MeasurementFilter
from afotis_casadi.design.surfaces import sat, sig
from afotis_casadi.errors import ParameterError
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import simulate


def _sig_fn():
    e, g, d = ca.SX.sym("e"), ca.SX.sym("g"), ca.SX.sym("d")
    y = sig(e, g, width=d)
    return ca.Function("s", [e, g, d], [y, ca.jacobian(y, e)])


@pytest.mark.parametrize("gamma", [0.2, 0.5, 0.9])
def test_regularised_sig_is_c1_and_exact_outside_its_width(gamma):
    f = _sig_fn()
    delta = 0.01
    for e in (delta * (1 - 1e-9), delta * (1 + 1e-9), -delta * (1 - 1e-9)):  # value and slope meet at |e| = δ
        y, dy = (float(v) for v in f(e, gamma, delta))
        assert y == pytest.approx(math.copysign(abs(e) ** gamma, e), rel=1e-7)
        assert dy == pytest.approx(gamma * abs(e) ** (gamma - 1), rel=1e-6)
    for e in np.linspace(-1, 1, 101):  # exactly the paper's law outside the width
        if abs(e) >= delta:
            assert float(f(e, gamma, delta)[0]) == math.copysign(abs(e) ** gamma, e)
    # finite slope (3 − γ)/2 δ^(γ−1) at 0, and the odd cubic inside
    assert float(f(0.0, gamma, delta)[1]) == pytest.approx((3 - gamma) / 2 * delta ** (gamma - 1), rel=1e-12)
    x = 0.3
    assert float(f(x * delta, gamma, delta)[0]) == pytest.approx(
        delta ** gamma * ((3 - gamma) / 2 * x + (gamma - 1) / 2 * x ** 3), rel=1e-12)
    # monotone inside (slope > 0 at every point): the cubic never folds back
    assert all(float(f(v, gamma, delta)[1]) > 0 for v in np.linspace(-delta, delta, 41))


def test_width_to_zero_recovers_the_paper_law():
    f = _sig_fn()
    e = np.array([1e-6, 3e-4, -2e-3, 0.05])
    for gamma in (0.3, 0.7):
        pure = np.sign(e) * np.abs(e) ** gamma
        dist = [max(abs(float(f(v, gamma, d)[0]) - p) for v, p in zip(e, pure)) for d in (1e-2, 1e-4, 1e-8)]
        assert dist[0] > dist[1] > dist[2]
        # the distance is at most δ^γ (the cubic and the power both lie in [0, δ^γ] inside)
        for d, dd in zip((1e-2, 1e-4, 1e-8), dist):
            assert dd <= d ** gamma
        assert [float(f(v, gamma, 0.0)[0]) for v in e] == pure.tolist()


def test_saturated_error_is_c2_bounded_and_exact_near_zero():
    e, E = ca.SX.sym("e"), ca.SX.sym("E")
    y = sat(e, E)
    dy = ca.jacobian(y, e)
    f = ca.Function("f", [e, E], [y, dy, ca.jacobian(dy, e)])
    level = 0.3
    for v in np.linspace(-level / 2, level / 2, 31):  # e itself up to E/2, bit for bit
        assert float(f(v, level)[0]) == v
    for v in (level / 2 * (1 - 1e-9), level / 2 * (1 + 1e-9)):  # value, slope 1 and curvature 0 meet (C²)
        y0, d1, d2 = (float(x) for x in f(v, level))
        assert y0 == pytest.approx(v, rel=1e-8) and d1 == pytest.approx(1, abs=1e-7) and abs(d2) < 1e-6
    grid = np.linspace(-50, 50, 2001)
    vals = np.array([float(f(v, level)[0]) for v in grid])
    assert np.all(np.abs(vals) <= level) and np.all(np.diff(vals) >= 0)  # bounded by E, monotone
    assert all(float(f(-v, level)[0]) == -float(f(v, level)[0]) for v in grid)  # odd
    assert float(f(1e6, level)[0]) == pytest.approx(level, rel=1e-12)  # tends to E
    # E = 0 is e itself: numerically, as a constant, and as a symbol that is 0 at run time
    assert float(f(7.5, 0.0)[0]) == 7.5 and sat(e, 0.0) is e and sat(e, ca.SX(0)) is e


def test_saturated_error_in_the_derived_law_matches_its_hand_form():
    """s = ė + λ1 sat_E(e) + λ2 y: the engine's u carries λ1 sat_E'(e) ė, typed here by hand."""
    from afotis_casadi.design.declaration import Design
    from afotis_casadi.design.reaching import ReachingLaw
    from afotis_casadi.design.surfaces import FractionalTerminalIntegralSurface
    design = Design(FractionalTerminalIntegralSurface(), ReachingLaw("sat"))
    k = {n: ca.SX.sym(n) for n in ("lam1", "lam2", "alpha", "gamma", "delta", "emax", "k", "eps")}
    law, ctx, _, _, _ = design.symbolic_law(("x", "y", "z"), gains=k, opaque=True)
    (_, y, _, _), = ctx.signals
    dy = ctx.rules["Ifrac_sig_e"][0]
    b = k["emax"] / 2
    a = ca.fabs(ctx.e)
    slope = ca.if_else(a <= b, 1, 1 / ca.cosh((a - b) / b) ** 2)
    s = ctx.edot + k["lam1"] * sat(ctx.e, k["emax"]) + k["lam2"] * y
    hand = (ctx.qdd_d - ctx.f - k["lam1"] * slope * ctx.edot - k["lam2"] * dy
            - k["k"] * ca.fmin(ca.fmax(s / k["eps"], -1), 1)) / ctx.g
    syms = [ctx.e, ctx.edot, ctx.f, ctx.g, ctx.qdd_d, y, dy] + list(k.values())
    F = ca.Function("F", syms, [law.u, hand])
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(500):
        gains = [rng.uniform(0.5, 20), rng.uniform(0.1, 5), 0.5, 0.6, 0.0, rng.uniform(0.05, 2), rng.uniform(0.1, 5),
                 rng.uniform(0.01, 1)]
        args = [rng.normal(size=3) * 2, rng.normal(size=3), rng.normal(size=3), rng.uniform(0.1, 300, 3),
                rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)] + gains
        u, h = (np.array(v).ravel() for v in F(*args))
        worst = max(worst, np.max(np.abs(u - h) / np.maximum(1, np.abs(h))))
    assert worst <= 1e-12


def test_saturated_error_breaks_the_tilt_cap_limit_cycle():
    """The paper vehicle's S1 set on S5 without noise, its integrators winding up, rides the 0.5 rad tilt cap in
    a bang-bang cycle after AGILE's steps; bounding the approach speed (emax_pos) ends it, and so does
    anti-windup alone (the cycle is the integrators' wind-up at the cap)."""
    from afotis_casadi.model import vehicles
    from afotis_casadi.sim.metrics import RunMetrics
    c = s1_controller("afotismc")
    sc = scenarios.get("S5-quiet")
    sim = simulate.Simulator.for_scenario(c, sc, params=vehicles.params("paper"))
    off, on, held = (RunMetrics.of(sim.run(disturbances=sc.with_seed(0), gains=g), spectrum=False)
                     for g in ({"emax_pos": 0.0, "antiwindup": 0.0}, {"emax_pos": 0.1, "antiwindup": 0.0},
                               {"emax_pos": 0.0, "antiwindup": 1.0}))
    ci = lambda m: max(m["chattering"]["index"][u] for u in ("U2", "U3"))
    assert ci(off) > 10 and ci(on) < 0.3 * ci(off) and ci(held) < 0.3 * ci(off)
    iae = lambda m: sum(m["IAE"][q] for q in "xyz")
    assert iae(on) < iae(off) and iae(held) < iae(off)


def test_sign_boundary_layer():
    s, eps = ca.SX.sym("s"), ca.SX.sym("eps")
    f = ca.Function("f", [s, eps], [switch("sign", s, eps)])
    for v in (-2.0, -1e-9, 0.0, 1e-9, 0.3):
        assert float(f(v, 0.0)) == float(np.sign(v))  # width 0 is sign itself
        assert float(f(v, 0.5)) == float(np.clip(v / 0.5, -1, 1))


def test_measurement_filter_equals_scipy_butterworth():
    T, fc = 0.002, 30.0
    rng = np.random.default_rng(1)
    u = rng.normal(size=(400, 3))
    for order in (1, 2):
        flt = MeasurementFilter(order)
        z, us, fs = ca.SX.sym("z", flt.n_state(3)), ca.SX.sym("u", 3), ca.SX.sym("fc")
        F = ca.Function("F", [z, us, fs], list(flt.step(z, us, fs, T)))
        zk, out = np.zeros(flt.n_state(3)), []
        for row in u:
            y, zk = (np.asarray(v).ravel() for v in F(zk, row, fc))
            out.append(y)
        # scipy designs the same digital Butterworth with Tustin and pre-warping
        b, a = scipy.signal.butter(order, fc, fs=1 / T)
        ref = scipy.signal.lfilter(b, a, u, axis=0)
        assert np.max(np.abs(np.array(out) - ref)) < 1e-12
        y0 = np.asarray(F(np.zeros(flt.n_state(3)), u[0], 0.0)[0]).ravel()
        assert y0.tolist() == u[0].tolist()  # cutoff 0: the measurement itself


def _estimator():
    z, st, q, v, fe = (ca.SX.sym(n, k) for n, k in (("z", 3), ("st", 1), ("q", 3), ("v", 3), ("fe", 1)))
    return ca.Function("E", [z, st, q, v, fe], list(MeasurementFilter.estimate(z, st, q, v, fe, 0.002)))


def _estimate(E, q, v, fe):
    z, out = np.zeros(3), []
    for k, (qk, vk) in enumerate(zip(q, v)):
        y, z = (np.asarray(a).ravel() for a in E(z, float(k > 0), qk, vk, fe))
        out.append(y)
    return np.array(out)


def test_complementary_filter_is_exact_at_constant_rate_and_attenuates_angle_noise():
    E, T, fe = _estimator(), 0.002, 2.0
    t = np.arange(500) * T
    # a ramp q = q0 + b t measured exactly with its rate b: the estimate is the ramp from the first step on
    q0, b = np.array([0.3, -1.0, 2.0]), np.array([0.5, 0.0, -2.0])
    q = q0 + np.outer(t, b)
    assert np.max(np.abs(_estimate(E, q, np.tile(b, (t.size, 1)), fe) - q)) < 1e-12
    # white noise on a constant, rate 0: a first-order recursion q̂⁺ = (1 − k) q̂ + k n, variance σ² k/(2 − k)
    rng, fe = np.random.default_rng(3), 20.0  # a fast crossover: short correlation, a tight sample std
    n = 3.5e-3 * rng.standard_normal((12000, 3))
    est = _estimate(E, n, np.zeros_like(n), fe)[100:]
    k = 1 - math.exp(-2 * math.pi * fe * T)
    assert np.std(est, axis=0) == pytest.approx(3.5e-3 * math.sqrt(k / (2 - k)), rel=0.03)
    # off, and the first step, give the measurement itself
    assert _estimate(E, q[:3], np.zeros((3, 3)), 0.0).tolist() == q[:3].tolist()
    first = np.asarray(E(np.zeros(3), 0.0, q[0], b, fe)[0]).ravel()  # the initial memory: z = 0, not started
    assert first.tolist() == q[0].tolist()


def test_estimate_leaves_a_noise_free_flight_and_cuts_angle_noise_in_the_torques():
    """S1 (ideal sensing) flies the same with the complementary filter on; S5's angle noise no longer reaches
    the torques raw."""
    c = s1_controller("afotismc")
    from afotis_casadi.sim.metrics import RunMetrics
    s1, s5 = scenarios.get("S1"), scenarios.get("S5")
    a, b = (simulate.Simulator.for_scenario(c, s1).run(duration=20.0, disturbances=s1.with_seed(0), gains=g)
            for g in ({}, {"fe_pos": 1.0, "fe_att": 1.0}))
    # (with S1's explicit Euler plant the filter's prediction q̂ + T q̇ is the plant's own step: identical)
    assert np.max(np.abs(a.x - b.x)) < 2e-3
    off, on = (RunMetrics.of(simulate.Simulator.for_scenario(c, s5).run(duration=8.0, disturbances=s5.with_seed(0),
                                                                       gains=g), spectrum=False)
               for g in ({}, {"fe_att": 0.5}))
    assert on["chattering"]["index"]["U4"] < 0.5 * off["chattering"]["index"]["U4"]


def test_bad_widths_and_cutoffs_are_named():
    c = controllers.get("afotismc")
    with pytest.raises(ParameterError, match="delta_att = -0.01"):
        c.gain_vector({"delta_att": -0.01})
    with pytest.raises(ParameterError, match="eps_pos"):
        controllers.get("smc").gain_vector({"eps_pos": -1.0})
    with pytest.raises(ParameterError, match=r"fc_att = 250 Hz is at or above the Nyquist frequency 250 Hz"):
        c.gain_vector({"fc_att": 250.0}, period=0.002)
    c.gain_vector({"fc_att": 249.0}, period=0.002)
    with pytest.raises(ParameterError, match=r"crossover fe_pos = 300 Hz is at or above the Nyquist frequency 250"):
        c.gain_vector({"fe_pos": 300.0}, period=0.002)
    with pytest.raises(ParameterError, match=r"fe_att = -1"):
        c.gain_vector({"fe_att": -1.0})
    with pytest.raises(ParameterError, match="order must be 1 or 2"):
        MeasurementFilter(3)
    c.gain_vector({"ff_cmd": 1.0})  # [0, 1], both ends allowed
    c.gain_vector({"ff_cmd": 0.0})
    with pytest.raises(ParameterError, match=r"ff_cmd = 1.1 is outside its domain \[0, 1\]"):
        c.gain_vector({"ff_cmd": 1.1})


def test_zero_widths_and_no_filter_fly_the_paper_law_bit_for_bit():
    """The regularised controller with every width and cutoff 0 is the controller without those features."""
    import copy
    c = controllers.get("fotismc", tuned="hand")
    bare = copy.deepcopy(c)
    bare.sensing = None
    ref = references.builtin("AGILE")
    dist = scenarios.get("S5").with_seed(0)
    loop = scenarios.get("S5").loop
    runs = [simulate.Simulator(ctrl, ref, loop=loop).run(duration=2.0, disturbances=dist, gains=g)
            for ctrl, g in ((c, {"delta_pos": 0.0, "delta_att": 0.0, "fc_pos": 0.0, "fc_att": 0.0, "fe_pos": 0.0,
                                 "fe_att": 0.0}), (bare, {}))]
    assert np.array_equal(runs[0].x, runs[1].x)
    # and a filter that is on, or the feed-forward off, changes the flight
    for g in ({"fc_att": 40.0}, {"ff_cmd": 0.0}, {"fe_att": 2.0}):
        on = simulate.Simulator(c, ref, loop=loop).run(duration=2.0, disturbances=dist, gains=g)
        assert not np.array_equal(on.x, runs[0].x)


class _Run:
    """A stand-in run: names and full-rate series (what khat_at_cap reads)."""
    def __init__(self, series):
        self.names, self._s = list(series), series
        self.n_steps = len(next(iter(series.values())))
        self.t = np.arange(self.n_steps)

    def series(self, name):
        return self._s[name]


def test_time_at_the_khat_cap_and_its_cost():
    from afotis_casadi.sim import batch
    run = _Run({"khat_x": np.array([0.0, 1.0, 2.0, 2.0]), "khat_psi": np.array([5.95, 1.0, 1.0, 1.0])})
    # x at its cap 2 at steps 2, 3; ψ at 5.95 at step 0: 3 of 4 steps have some gain at its cap
    assert batch.khat_at_cap(run, {"x": 2.0, "psi": 5.95}) == 0.75
    assert batch.khat_at_cap(run, {"x": 3.0, "psi": 6.0}) == 0.0
    ch = {"index": {"U1": 0.1, "U2": 0.2, "U3": 0.3, "U4": 0.4}, "saturation": {"U1": 0.0, "U2": 0.01, "U3": 0.0, "U4": 0.0}}
    c = batch.cost({"x": 1.0, "y": 2.0}, 10.0, 0.01, ch, w_chatter=0.5, w_saturation=10.0, khat_at_cap=0.25)
    assert c == pytest.approx(3.0 + 0.1 + 0.5 * 1.0 + 10.0 * (0.01 + 0.25))
    # a saturation limit counts only the time beyond it, per input (U2: 0.01 − 0.004), and keeps the cap term
    c = batch.cost({"x": 1.0, "y": 2.0}, 10.0, 0.01, ch, w_chatter=0.5, w_saturation=10.0, khat_at_cap=0.25,
                   saturation_limit=0.004)
    assert c == pytest.approx(3.0 + 0.1 + 0.5 * 1.0 + 10.0 * (0.006 + 0.25))
    assert batch.cost({"x": 1.0}, 0.0, 0.0, ch, w_saturation=10.0, saturation_limit=0.02) == pytest.approx(1.0)


def test_khat_caps_are_the_channel_authority():
    from afotis_casadi.model import vehicles
    p = vehicles.params("paper")
    caps = controllers.get("afotismc").khat_caps(p)
    assert caps["psi"] == pytest.approx(p.lim.U4_max / p.Iz)
    assert caps["z"] == pytest.approx(p.lim.U1_max / p.m - p.g)
    assert caps["x"] == pytest.approx(p.g * math.tan(p.lim.tilt_max))
    assert controllers.get("fotismc").khat_caps(p) == {}


def test_robust_problem_ensemble_and_settings_inside_their_bounds():
    from afotis_casadi.report import retune
    paper = retune.robust_problem("afotismc", "paper", seed=3)
    assert paper.cases == [("S1", 3), ("S5", 3), ("S5", 4), ("S5-uncertain", 3), ("S5-uncertain", 4),
                           ("S5-fast", 3)]
    cf = retune.robust_problem("fotismc", "crazyflie", start={"fc_att": 1000.0, "lam1_att": 20.0})
    assert [s for s, _ in cf.cases] == ["S5", "S5", "S5-uncertain", "S5-uncertain", "S5-fast"]
    g = cf.full_gains(cf.z_start)
    held = retune.held_off("fotismc", "crazyflie")
    for n, (lo, hi) in retune.REGULARISATION_BOUNDS.items():
        if n in g and n not in held:
            assert lo <= g[n] <= hi, n
    assert g["lam1_att"] == pytest.approx(20.0) and g["fc_att"] == 100.0  # outside its bounds: the set start
    assert set(retune.REGULARISATION_BOUNDS) & set(cf.box.names) >= {"fc_pos", "fc_att", "delta_att", "wn_cmd"}
    # the Crazyflie keeps what its shipped set switches off (the M4F budget): held at 0, not in the box
    shipped = controllers.get("fotismc", vehicle="crazyflie").gains()
    assert set(held) == {n for n in retune.REGULARISATION_BOUNDS if shipped.get(n, 1.0) == 0} >= {"fe_pos", "emax_pos"}
    assert all(g[n] == 0.0 and n not in cf.box.names for n in held)
    hb = retune.robust_problem("fotismc", "hummingbird")
    assert retune.held_off("fotismc", "hummingbird") == () and {"fe_pos", "emax_pos"} <= set(hb.box.names)


def test_fixed_settings_are_tuned_only_inside_given_bounds():
    from afotis_casadi.tuning import gain_box
    c = controllers.get("fotismc")
    with pytest.raises(ParameterError, match="fc_att of fotismc is not tunable"):
        gain_box(c, ["lam1_att", "fc_att"])
    box = gain_box(c, ["lam1_att", "fc_att"], {"fc_att": (5.0, 100.0)})
    assert box.to_gains([0.0, 1.0]).tolist() == pytest.approx([c.gains()["lam1_att"] / 10, 100.0])


@pytest.mark.skipif(__import__("shutil").which("gcc") is None or __import__("shutil").which("make") is None,
                    reason="needs gcc and make")
@pytest.mark.parametrize("name", ["smc", "afotismc"])
def test_generated_c_of_the_regularised_law_equals_its_graph(tmp_path, name):
    """Widths, filter cutoffs and ω_n > 0 baked into the C: the double build flies as the CasADi twin."""
    from afotis_casadi import codegen
    from afotis_casadi.codegen import sil
    c = controllers.get(name, tuned="hand")
    gains = {"eps_pos": 0.3, "eps_att": 0.05, "fc_pos": 12.0, "fc_att": 60.0, "wn_cmd": 18.0}
    if name == "afotismc":
        gains.update(delta_pos=0.02, delta_att=0.005, dead_zone_att=0.2, leakage_att=0.3, fo_pos=2.0, fo_att=3.0,
                     fe_pos=1.0, emax_pos=0.2, emax_z=0.0, lam1_z=2.0, lam2_yaw=0.5)
    folder = codegen.generate(c, tmp_path / name, gains=gains)
    codegen.build(folder, "shared")
    ref, dist = references.r155(), scenarios.get("S1").with_seed(2)
    fc = sil.closed_loop(codegen.CompiledController(folder), ref, dist, duration=8.0)
    Xc, Uc, stc = fc.states, fc.inputs, fc.status
    fp = sil.closed_loop(codegen.CasadiController(c, gains), ref, dist, duration=8.0)
    Xp, Up, stp = fp.states, fp.inputs, fp.status
    assert not stc.any() and not stp.any()
    assert np.array_equal(Uc, Up) and np.array_equal(Xc, Xp)
    meta = __import__("json").loads((folder / "controller.json").read_text())
    assert all(meta["gains"][k] == v for k, v in gains.items())  # recorded with the gains


def test_chattering_hinge_is_a_soft_bound_on_every_input():
    from afotis_casadi.sim import batch
    ch = {"index": {"U1": 0.5, "U2": 1.4, "U3": 0.9, "U4": 2.0}, "saturation": dict.fromkeys(("U1", "U2", "U3", "U4"), 0.0)}
    base = batch.cost({"x": 1.0}, 0.0, 0.0, ch, w_chatter=0.1)
    hinged = batch.cost({"x": 1.0}, 0.0, 0.0, ch, w_chatter=0.1, chatter_limit=0.9)
    assert hinged - base == pytest.approx(batch.HINGE_WEIGHT * ((1.4 - 0.9) + (2.0 - 0.9)))
    assert batch.cost({"x": 1.0}, 0.0, 0.0, ch, w_chatter=0.1, chatter_limit=5.0) == base


@pytest.mark.parametrize("args, needle", [
    (["simulate", "--scenario", "S5", "--vehicle", "crazyflie", "--controller", "afotismc", "--gain", "fc_att=250"],
     "cutoff fc_att = 250 Hz is at or above the Nyquist frequency 250 Hz of the 500 Hz control rate"),
    (["simulate", "--scenario", "S1", "--controller", "fotismc", "--gain", "delta_att=-0.5"],
     "gain delta_att = -0.5 is outside its domain [0, inf)"),
    (["simulate", "--scenario", "S1", "--controller", "smc", "--gain", "eps_pos=-1"],
     "gain eps_pos = -1.0 is outside its domain [0, inf)"),
    (["codegen", "--controller", "afotismc", "--vehicle", "crazyflie", "--gain", "fc_pos=300"],
     "cutoff fc_pos = 300 Hz is at or above the Nyquist frequency 250 Hz"),
])
def test_cli_names_a_bad_width_or_cutoff_in_one_line(capsys, tmp_path, args, needle):
    from afotis_casadi.cli import main
    code = main(args + ["--out", str(tmp_path / "o")] + (["--duration", "0.1", "--quiet", "--no-plots"]
                                                        if args[0] == "simulate" else []))
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and needle in err
    assert not (tmp_path / "o").exists()
