"""The four controllers (derivations/03–06): derived laws against typed forms, closed-loop properties, bad input."""
import casadi as ca
import numpy as np
import pytest
from s1_sets import s1_controller

from afotis_casadi.control import controllers
from afotis_casadi.design.declaration import Design
from afotis_casadi.design.reaching import ReachingLaw
from afotis_casadi.design.surfaces import Surface
from afotis_casadi.errors import ParameterError
from afotis_casadi.model import names, plant, references, scenarios
from afotis_casadi.model.params import NOMINAL
from afotis_casadi.operators.fractional import OperatorSettings
from afotis_casadi.sim import metrics, simulate

H = 1e-3
GL = OperatorSettings(method="gl", memory=40)


def _sat(v):
    return ca.fmin(ca.fmax(v, -1), 1)


def _sign_layer(s, eps):
    """sign(s) for ε = 0, else sat(s/ε), typed apart from reaching.switch."""
    return ca.if_else(eps == 0, ca.sign(s), _sat(s / (eps + (eps == 0))))


def _sig_hand(e, gamma, delta):
    """|e|^γ sign(e) outside |e| < δ; inside, the C¹ cubic δ^γ[(3−γ)/2 x + (γ−1)/2 x³], x = e/δ."""
    x = e / (delta + (delta == 0))
    cubic = delta ** gamma * ((3 - gamma) / 2 * x + (gamma - 1) / 2 * x ** 3)
    return ca.if_else(ca.fabs(e) < delta, cubic, ca.sign(e) * ca.fabs(e) ** gamma)


def hand_written(name, design, ctx, k, mem, h):
    """derivations/03–06 laws typed by hand (u_eq, u); operator outputs and their derivatives from the operator."""
    e, ed, t, f, g, qdd = ctx.e, ctx.edot, ctx.t, ctx.f, ctx.g, ctx.qdd_d
    settings = getattr(design.surface, "settings", None)
    if name.startswith("smc"):
        s = ed + k["lam"] * e
        sw = _sign_layer(s, k["eps"]) if name == "smc" else _sat(s / k["eps"])
        u_eq = (qdd - f - k["lam"] * ed) / g
        return u_eq, u_eq - k["k"] * sw / g
    if name == "fogsmc":
        op = settings.build(k["alpha"], h, 0)
        _, y = op.step(mem["op"], e)
        ydot = op.derivative(mem["op"], e, ed)
        sigma = ed + k["lam"] * y
        s0 = ca.if_else(mem["fresh"][0] > 0.5, sigma, mem["sigma0"])
        S = sigma - s0 * ca.exp(-k["beta"] * t)
        u_eq = (qdd - f - k["lam"] * ydot - k["beta"] * s0 * ca.exp(-k["beta"] * t)) / g
        return u_eq, u_eq + (-k["ks"] * S - k["k"] * _sign_layer(S, k["eps"])) / g
    op = settings.build(k["alpha"] - 1, h, -1)
    sg = _sig_hand(e, k["gamma"], k["delta"])
    _, y = op.step(mem["op"], sg)
    ydot = op.derivative(mem["op"], sg)
    s = ed + k["lam1"] * e + k["lam2"] * y
    u_eq = (qdd - f - k["lam1"] * ed - k["lam2"] * ydot) / g
    ksw = mem["khat"] if name == "afotismc" else k["k"]
    return u_eq, u_eq - (k["ks"] * s + ksw * _sat(s / k["eps"])) / g


CASES = [(n, loop, st) for n in controllers.REGISTRY for loop in ("position", "attitude")
         for st in ([None, GL] if n in ("fogsmc", "afotismc") else [None])]


@pytest.mark.parametrize("name, loop, settings", CASES,
                         ids=[f"{n}-{lp}-{'gl' if s else 'refined'}" for n, lp, s in CASES])
def test_derived_law_equals_spec_form_at_1000_points(name, loop, settings):
    c = controllers.get(name, settings)
    design = getattr(c, loop)
    k = {gs.name: ca.SX.sym(gs.name) for gs in design.gain_specs()}
    law, ctx, mem, _, _ = design.symbolic_law(("a", "b", "c"), gains=k, h=H)
    derived = ctx.bind_signals([law.u_eq, law.u])
    hand = hand_written(name, design, ctx, k, mem, H)
    syms = [ctx.e, ctx.edot, ctx.t, ctx.f, ctx.g, ctx.qdd_d] + list(mem.values()) + list(k.values())
    F = ca.Function("F", syms, derived + list(hand))
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(1000):
        args = [rng.normal(size=3) * 0.5, rng.normal(size=3), rng.uniform(0, 20), rng.normal(size=3) * 5,
                rng.uniform(1, 300, 3), rng.normal(size=3)]
        for mname, msym in mem.items():
            v = rng.normal(size=msym.numel()) * 0.3
            if mname == "fresh":
                v = rng.integers(0, 2, size=1).astype(float)
            if mname == "khat":
                v = rng.uniform(0, 10, 3)
            args.append(v)
        for gname in k:
            if gname == "emax":  # the saturated error is beyond the reconstruction (derivations/03–06) (its own hand form: regularisation_test)
                args.append(0.0)
            elif gname in ("delta", "dead_zone", "leakage") or (gname == "eps" and design.reaching.kind == "sign"):
                # widths: half the draws 0 (the paper's law), the rest across the region e and s visit
                args.append(0.0 if rng.random() < 0.5 else rng.uniform(0.01, 1.0))
            else:
                args.append(rng.uniform(0.05, 0.95) if gname in ("alpha", "gamma") else rng.uniform(0.1, 20))
        ue, u, ue_h, u_h = (np.array(v).ravel() for v in F(*args))
        for a, b in ((ue, ue_h), (u, u_h)):
            worst = max(worst, float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-3))))
    assert worst <= 1e-12


def _run(name, ref, duration, ground=False):
    # hand-set gains: the unsaturated-step counts below assume them (the tuned sets saturate U4 more); the yaw
    # shaper off: the residual's bound is the analytic reference's (L80 and R155 start 0.5 rad off in ψ, which
    # the shaper would plan bang-bang, saturating the sign law's U4 all along)
    c = controllers.get(name, tuned=False)
    c.defaults["yaw_shaper"] = 0.0
    return c, simulate.Simulator(c, ref, ground=ground).run(duration=duration)


def _reaching_residual(c, r, ch, terms=None):
    """FD of s along the run minus the reaching law's value, and the bound derived from h.

    With explicit Euler, e_{k+1} = e_k + h ė_k − (h²/2) r̈ and ė_{k+1} = ė_k + h ë_k − (h²/2) r⃛, and the law
    makes ë + (∂s/∂e) ė + (∂s/∂y) ẏ = ṡ_des exactly; so (s_{k+1} − s_k)/h − ṡ_des,k is bounded by
    (h/2)(|r⃛| + λ|r̈|) [analytic references; zero for the command-filtered φ, θ, which are Euler-exact]
    + c_y (h/2)(|ÿ| + p_max |ẏ|) [operator output vs its derivation rule; p_max the fastest section pole,
    the O(p_max h) per-section discretisation error of derivations/02] + (h/2) β²|σ(0)| [FOGSMC's e^{−βt}]
    + the one-step-delayed gyroscopic term Jr |θ̇ ΔΩ̄r| / I [attitude].

    ``terms`` describes a design that is not registered (tests/designs_test.py): ``{"lam": gain name of e's
    coefficient, "lam_y": of the operator output's, "y": the output's record prefix, "order", "integer_part"}``.
    """
    loop = "pos" if ch in names.POSITION else "att"
    g = c.gains()
    gk = lambda n: g.get(f"{n}_{loop}", 0.0)
    s = r[f"s_{ch}"]
    if terms is not None:
        lam, lam_y = gk(terms["lam"]), gk(terms["lam_y"])
    elif c.name.startswith("smc") or c.name == "fogsmc":
        lam, lam_y = gk("lam"), gk("lam")
    else:
        lam, lam_y = gk("lam1"), gk("lam2")
    if f"khat_{ch}" in r.names:
        ksw = r[f"khat_{ch}"]
    else:
        ksw = gk("k")
    kind = c.attitude.reaching.kind
    sw = np.sign(s) if kind == "sign" else np.clip(s / max(gk("eps"), 1e-300), -1, 1)
    des = -gk("ks") * s - ksw * sw
    fd = np.diff(s) / H
    resid = np.abs(fd - des[:-1])
    bound = np.zeros_like(resid)
    refname = {"z": "z_d", "psi": "psi_d"}.get(ch)
    if refname:
        rdd = r[f"{refname}_ddot"]
        rddd = np.abs(np.gradient(rdd, H))
        bound += H / 2 * (rddd[:-1] + lam * np.abs(rdd[:-1]))
    if terms is not None:
        yname = f"{terms['y']}_{ch}"
    else:
        yname = next((n for n in r.names if n.endswith(f"_{ch}") and n.split("_")[0] in ("Dalpha", "Ifrac")), None)
    if yname:
        y = r[yname]
        ydd = np.abs(np.diff(y, 2)) / H ** 2
        ydd = np.r_[ydd[0], ydd]  # centred at k, length N − 1
        wide = np.max([np.roll(ydd, j) for j in range(-3, 4)], axis=0)  # |ÿ| over ±3 steps
        # per-section discretisation: O(p_max h) relative to ẏ (derivations/02), p_max the fastest pole
        loop_design = c.position if ch in names.POSITION else c.attitude
        if terms is not None:
            order = terms["order"](gk)
            op = loop_design.settings.build(order, H, terms["integer_part"])
        else:
            alpha = gk("alpha")
            order = alpha if c.name == "fogsmc" else alpha - 1
            op = loop_design.surface.settings.build(order, H, 0 if c.name == "fogsmc" else -1)
        p_max = float(np.max(op.poles)) if len(op.poles) else 0.0
        ydot = np.abs(np.diff(y)) / H
        ydot_w = np.max([np.roll(ydot, j) for j in range(-3, 4)], axis=0)
        bound += lam_y * H / 2 * (wide + p_max * ydot_w)
    if c.name == "fogsmc":
        s0 = np.abs(r[f"sigma0_{ch}"])
        bound += H / 2 * gk("beta") ** 2 * s0[:-1] * np.exp(-gk("beta") * r.t[:-1])
    if ch in ("phi", "theta"):
        _, inv = plant.mixing_function()
        om = np.array(inv.map(r.t.size)(r.U.T, NOMINAL.vector())[1]).ravel()
        rate = r["dtheta"] if ch == "phi" else r["dphi"]
        inertia = NOMINAL.Ix if ch == "phi" else NOMINAL.Iy
        d_om = np.abs(np.diff(om, prepend=0.0))  # Ω̄r used at step k is from step k−1
        bound += (NOMINAL.Jr * np.abs(rate) * d_om / inertia)[:-1]
    return resid, bound, des


def _away_from_corners(r, ref, width=0.01):
    """Steps away from the reference's breakpoints, where its derivatives jump (derivations/01)."""
    ok = np.ones(r.t.size - 1, dtype=bool)
    for b in ref.breaks:
        ok &= np.abs(r.t[:-1] - b) > width
    return ok


def _unsaturated(c, r, ch):
    if ch in names.POSITION:
        ok = (r["U1"] > 0) & (r["U1"] < NOMINAL.U1_max) & (np.abs(r["phi_cmd"]) < 0.5) & (np.abs(r["theta_cmd"]) < 0.5)
    else:
        j = names.ATTITUDE.index(ch)
        ok = np.abs(r.U[:, 1 + j]) < NOMINAL.u_max()[1 + j]
    held = f"held_{'pos' if ch in names.POSITION else 'att'}"
    if held in r.names:  # a step whose integrators anti-windup held does not follow the derivation rule
        ok &= r[held] == 0
    return ok[:-1] & ok[1:]


@pytest.mark.parametrize("name", list(controllers.REGISTRY))
def test_closed_loop_satisfies_reaching_law(name):
    """Nominal plant, no disturbance, steps without saturation: FD ṡ = ṡ_des within the bound of
    :func:`_reaching_residual` (attitude channels on L80, z on LAND)."""
    cases = [(references.l80(), ("phi", "theta", "psi")), (references.land(), ("z",))]
    for ref, chans in cases:
        c, r = _run(name, ref, 15.0)
        for ch in chans:
            resid, bound, des = _reaching_residual(c, r, ch)
            keep = _unsaturated(c, r, ch) & _away_from_corners(r, ref)
            keep[:200] = False  # the first 0.2 s: take-off transient with saturation switching on and off
            # enough unsaturated steps to test (the sign SMC's yaw torque is saturated ~96 % of the time)
            assert keep.sum() >= 300, (name, ch, int(keep.sum()))
            excess = resid[keep] - 3 * bound[keep]
            assert np.all(excess <= 1e-9), (name, ch, float(excess.max()))


@pytest.mark.parametrize("name", list(controllers.REGISTRY))
def test_reaching_law_mismatch_is_first_order_in_h(name):
    """Halving h halves the mismatch in z (a wrong or missing term in the law would not vanish)."""
    ref = references.land()
    med = []
    for h in (1e-3, 5e-4):
        # the paper vehicle's stiff S1 sets for the fractional laws: the shipped ones estimate the rates
        # (observer), so their law sees estimates, not the state this residual is formed from
        c = s1_controller(name) if name in ("fotismc", "afotismc") else controllers.get(name)
        r = simulate.Simulator(c, ref, h=h).run(duration=15.0)
        resid, _, _ = _residual_at(c, r, "z", h)
        keep = _away_from_corners(r, ref)
        keep[:int(0.2 / h)] = False
        med.append(np.median(resid[keep]))
    assert med[0] / med[1] > 1.6, med


def _residual_at(c, r, ch, h):
    global H
    saved, H = H, h
    try:
        return _reaching_residual(c, r, ch)
    finally:
        H = saved


@pytest.fixture(scope="module")
def afotis_runs():
    c = controllers.get("afotismc")
    sim = simulate.Simulator(c, references.r155())
    return [sim.run(disturbances=scenarios.get("S1").with_seed(1)),
            sim.run(disturbances=scenarios.get("S2").with_seed(3))]


def test_khat_bounded_below_its_cap_and_nondecreasing_without_leakage(afotis_runs):
    """The shipped set (leakage > 0): k̂ starts at 0, stays ≥ 0, below the discrete boundary layer's stability
    limit k̂h/ε < 2 and strictly below its projection cap (bounded by the law, not the cap), and it decreases
    somewhere (the leakage acts). With the leakage off, k̂̇ = γa(|s| − ε_dz)₊ ≥ 0: never decreasing."""
    c = controllers.get("afotismc")
    g = c.gains()
    assert g["leakage_att"] > 0 and g["leakage_pos"] > 0
    caps = c.khat_caps(NOMINAL)
    for r in afotis_runs:
        for ch in names.CHANNELS:
            kh = r[f"khat_{ch}"]
            assert kh[0] == 0.0 and kh.min() >= 0.0
            assert kh.max() < 2 * g["eps_pos"] / H
            assert kh.max() < (1 - 1e-9) * caps[ch], ch
        # it does adapt (by 0.05 at most on S1 since the yaw shaper keeps ψ's error small; 0.3 before it)
        assert max(r[f"khat_{ch}"].max() for ch in names.CHANNELS) > 0.02
        assert min(np.diff(r[f"khat_{ch}"]).min() for ch in names.CHANNELS) < 0
    r = simulate.Simulator(c, references.r155()).run(duration=20.0, disturbances=scenarios.get("S1").with_seed(1),
                                                     gains={"leakage_pos": 0.0, "leakage_att": 0.0})
    for ch in names.CHANNELS:
        assert np.all(np.diff(r[f"khat_{ch}"]) >= 0), ch


def test_fogsmc_global_surface_starts_at_zero():
    c = controllers.get("fogsmc")
    sim = simulate.Simulator(c, references.r155())
    for scen in ("S1", "S2"):
        r = sim.run(duration=1.0, disturbances=scenarios.get(scen).with_seed(0))
        for ch in names.CHANNELS:
            assert r[f"s_{ch}"][0] == 0.0
            assert r[f"sigma0_{ch}"][5] == r[f"sigma0_{ch}"][500]  # σ(0) is held after the first step
        # at t = 0 the vehicle is on the ground 1 m below z_d: σ(0) is not zero, S is
        assert r["sigma0_z"][1] != 0


@pytest.mark.parametrize("name", list(controllers.REGISTRY))
def test_flies_s1_s2_s3_without_diverging(name):
    # hand-set gains: chosen so that S2's ±30 % mass is within k ≥ ρ + η (no fly-away)
    c = controllers.get(name, tuned=False)
    r155 = simulate.Simulator(c, references.r155())
    runs = [r155.run(disturbances=scenarios.get("S1").with_seed(1))]
    runs += [r155.run(disturbances=scenarios.get("S2").with_seed(s)) for s in range(10)]
    for ge in (False, True):
        runs.append(simulate.Simulator(c, references.land(), ground=ge).run(disturbances=scenarios.get("S3").with_seed(1)))
    for r in runs:
        assert np.all(np.isfinite(r.x)) and np.abs(r.x[:, 3:5]).max() < 0.6
        # no fly-away (conventional SMC with k < 0.3 g may sag under S2's +30 % mass, by design)
        assert np.max(np.abs(r.errors[r.t > 10, :3])) < 4.0


@pytest.mark.parametrize("name", ["smc", "fogsmc", "fotismc", "afotismc"])
def test_tuned_gains_fly_s1_and_s3_and_beat_the_hand_set_on_s1(name):
    # the shipped sets were tuned on S1 seed 0: on another seed they must still fly, and do better on the
    # objective they were tuned for (its weights are in the provenance)
    from afotis_casadi.sim import batch
    tuned, hand = controllers.get(name), controllers.get(name, tuned=False)
    # GA sets; AFOTISMC's adaptation settings then by CMA-ES on the same scenario (derivations/06); FOTISMC's
    # is the NLP's of the rematch (derivations/08)
    assert tuned.provenance["source"] == {"afotismc": "tuned (cmaes)", "fotismc": "tuned (cmaes)"}.get(name, "tuned (ga)")
    assert tuned.gains() != hand.gains()
    problem = tuned.provenance["problem"]
    costs = []
    for c in (tuned, hand):
        r = simulate.Simulator(c, references.r155()).run(disturbances=scenarios.get("S1").with_seed(1))
        assert np.all(np.isfinite(r.x)) and np.abs(r.x[:, 3:5]).max() < 0.6
        eff = batch.effort_integral(r.U, r.h, NOMINAL.m * NOMINAL.g)
        costs.append(batch.cost(metrics.iae(r), eff, problem["effort"], metrics.chattering(r),
                                problem.get("chatter", 0.0), problem.get("saturation", 0.0)))
    assert costs[0] < costs[1]
    for ge in (False, True):
        r = simulate.Simulator(tuned, references.land(), ground=ge).run(disturbances=scenarios.get("S3").with_seed(1))
        assert np.all(np.isfinite(r.x)) and np.abs(r.x[:, 3:5]).max() < 0.6


@pytest.mark.parametrize("gains, needle", [
    ({"alpha_pos": 1.2}, "alpha_pos = 1.2 is outside its domain (0, 1)"),
    ({"alpha_att": 0.0}, "alpha_att = 0.0 is outside its domain (0, 1)"),
    ({"gamma_pos": 1.0}, "gamma_pos = 1.0 is outside its domain (0, 1)"),
    ({"lam1_att": -3.0}, "lam1_att = -3.0 is outside its domain"),
    ({"gamma_a_pos": 0.0}, "gamma_a_pos = 0.0 is outside its domain"),
    ({"k_pos": 1.0}, "has no gain 'k_pos'"),
])
def test_bad_gains_refused_before_simulation(gains, needle):
    c = controllers.get("afotismc")
    with pytest.raises(ParameterError) as exc:
        c.gains(gains)
    assert needle in str(exc.value)
    sim = simulate.Simulator(c, references.l80())
    with pytest.raises(ParameterError):
        sim.run(duration=1.0, gains=gains)


def test_surface_without_edot_refused_at_declaration():
    class NoEdot(Surface):
        def expression(self, ctx, k, mem):
            return ctx.e, {}

    with pytest.raises(ParameterError, match="never sees the input u"):
        Design(NoEdot(), ReachingLaw("sat"))


def test_adaptive_gain_needs_adaptive_reaching():
    from afotis_casadi.design.adaptation import AdaptiveGain
    from afotis_casadi.design.surfaces import LinearSurface
    with pytest.raises(ParameterError, match="adaptive"):
        Design(LinearSurface(), ReachingLaw("sat"), AdaptiveGain())
    with pytest.raises(ParameterError, match="dead_zone must be a finite number >= 0"):
        AdaptiveGain(dead_zone=-1)


def test_memory_is_exposed_by_name():
    c = controllers.get("afotismc")
    layout = dict(c.memory_layout())
    n_op = 7  # 7 refined sections (N = 2) per channel, the first with the integrator merged into it
    # the measurement filter: a Butterworth biquad (2 states) per filtered signal, 3 velocities + 3 rates
    # and the complementary filter: a prediction per position and angle, and the started flag; the observer:
    # a prediction and a disturbance estimate per velocity and rate
    # the yaw shaper: (ψ_f, ψ̇_f, started, ψ_L)
    assert layout == {"cmd_filter": 4, "omega_r": 1, "yaw_shaper": 4, "sensing": 2 * 6, "estimate": 3 + 3 + 1, "observer": 2 * 6,
                      "op_pos": 3 * n_op, "khat_pos": 3,
                      "op_att": 3 * n_op, "khat_att": 3}
    fog = dict(controllers.get("fogsmc", GL).memory_layout())
    assert fog["op_pos"] == 3 * 40 and fog["fresh_att"] == 1 and fog["sigma0_pos"] == 3


def test_twelve_tunable_gains_for_afotismc():
    c = controllers.get("afotismc")
    tunable = [n for n, gs in c.gain_specs() if gs.tunable]
    assert sorted(tunable) == sorted(f"{g}_{l}" for g in ("lam1", "lam2", "alpha", "gamma", "ks", "gamma_a")
                                     for l in ("pos", "att"))


def test_gl_operator_choice_flies():
    c = controllers.get("afotismc", OperatorSettings(method="gl", memory=200))
    r = simulate.Simulator(c, references.l80()).run(duration=10.0)
    assert metrics.iae(r)["x"] < 0.5 and np.all(np.isfinite(r.x))


def test_paper_objective_sets_shipped_and_smc_tracks_every_channel():
    """Every compared controller has an `iae` set (the paper's objective, GA at its budget), and the SMC
    baseline it gives, which is also the default SMC set, tracks: its S1 ψ IAE and Σ position IAE are within
    2× of the best SMC set (hand, ga, nlp, iae), and no channel fails the report's baseline check."""
    from afotis_casadi.report import reproduce
    from afotis_casadi.sim import batch
    for c in ("smc", "fogsmc", "fotismc", "afotismc"):
        rec = controllers.tuned_gains(c, "iae")
        assert rec["provenance"]["problem"]["chatter"] == 0.0 and rec["provenance"]["evaluations"] == 1250
    assert controllers.get("smc").gains() == controllers.get("smc", tuned="iae").gains()
    sets = ("hand", "ga", "nlp", "iae")
    jobs = [batch.Job.make("smc", "S1", 0, reproduce.gains_of("smc", g), jit=True) for g in sets]
    with batch.Evaluator(workers=2) as ev:
        res = dict(zip(sets, ev.map(jobs)))
    pos = {g: sum(r["IAE"][ch] for ch in names.POSITION) for g, r in res.items()}
    psi = {g: r["IAE"]["psi"] for g, r in res.items()}
    assert pos["iae"] <= 2 * min(pos.values()) and psi["iae"] <= 2 * min(psi.values())
    metrics_of = {g: reproduce._metrics(r) for g, r in res.items()}
    assert reproduce.baseline_flags({"smc": metrics_of["iae"]}, {"smc": metrics_of["hand"]}) == []


@pytest.mark.parametrize("name", ["smc", "fogsmc", "fotismc", "afotismc"])
def test_yaw_gains_default_to_the_attitude_loop_and_act_on_psi_only(name):
    """``<g>_yaw`` (a ratio) at 1 is derivations/03–06's one gain per loop: a set that names no yaw ratio flies as one
    whose attitude gains are given again as ψ's; a ratio ≠ 1 changes the yaw torque first and φ, θ's only
    later, through the dynamics."""
    # (the paper vehicle's shipped FOTISMC and AFOTISMC sets tune their yaw ratios; their S1 sets did not)
    c = s1_controller(name) if name in ("fotismc", "afotismc") else controllers.get(name)
    g = c.gains()
    assert c.yaw_gain_names and all(g[n] == 1.0 for n in c.yaw_gain_names)
    sim = simulate.Simulator(c, references.r155())
    base = sim.run(duration=3.0)
    first = c.yaw_gain_names[0]
    moved = sim.run(duration=3.0, gains={first: 0.5})
    d = np.abs(moved.U - base.U) > 0
    k = int(np.argmax(d.any(axis=1)))
    assert d.any() and list(np.nonzero(d[k])[0]) == [3]
    # ψ uses att · ratio: the attitude value doubled and the ratio halved keep ψ's law, φ and θ's torques move
    att = first[:-4] + "_att"
    other = sim.run(duration=3.0, gains={att: 2 * g[att], first: 0.5})
    d = np.abs(other.U - base.U) > 0
    k = int(np.argmax(d.any(axis=1)))
    assert d.any() and 3 not in np.nonzero(d[k])[0]
    with pytest.raises(ParameterError, match=f"gain {first} = -1"):
        c.gains({first: -1.0})


def test_lyapunov_conditions_of_psi_use_the_yaw_gains():
    from afotis_casadi.analysis import lyapunov
    c = controllers.get("smc-sat")
    g = c.gains()
    wide = {"eps_yaw": 4.0}
    psi = lyapunov.channel_conditions(c, "psi", 0.1, gains=wide)
    phi = lyapunov.channel_conditions(c, "phi", 0.1, gains=wide)
    assert psi.layer == pytest.approx(4 * g["eps_att"]) and phi.layer == pytest.approx(g["eps_att"])


def test_laws_and_steps_come_as_named_tuples():
    """symbolic_law, law and step return named results whose fields are the tuple's entries; a binding
    with a missing entry is refused by name."""
    import casadi as ca
    import pytest

    from afotis_casadi import Binding, ControllerStep, LawTerms, SymbolicLaw
    from afotis_casadi.errors import ParameterError
    from afotis_casadi.model.params import NOMINAL
    ctrl = controllers.get("fotismc")
    sym = ctrl.position.symbolic_law(("x",))
    assert isinstance(sym, SymbolicLaw) and sym.law is sym[0] and sym.ctx is sym[1] and set(sym.memory) == set(sym.updates)
    n = 3
    bind = Binding(e=ca.SX.sym("e", n), edot=ca.SX.sym("ed", n), t=ca.SX.sym("t"), f=ca.SX.zeros(n), g=ca.SX.ones(n),
                   qdd_d=ca.SX.zeros(n), names=("x", "y", "z"))
    k = {g.name: ca.SX.sym(g.name) for g in ctrl.position.gain_specs()}
    mem = {name: ca.SX.sym(name, size) for name, size, _ in ctrl.position.memory(n)}
    terms = ctrl.position.law(bind, k, mem, 1e-3)
    as_dict = ctrl.position.law(dict(bind.__dict__), k, mem, 1e-3)
    assert isinstance(terms, LawTerms) and terms.u.shape == (n, 1) and set(terms.updates) == set(mem)
    assert str(terms.u) == str(as_dict.u)
    with pytest.raises(ParameterError, match="a binding needs"):
        ctrl.position.law({"e": bind.e}, k, mem, 1e-3)
    x, m = ca.SX.sym("x", 12), ca.SX.sym("m", ctrl.n_memory)
    ref = (ca.SX.sym("r", 4), ca.SX.sym("rd", 4), ca.SX.sym("rdd", 4))
    step = ctrl.step(ca.SX.sym("t"), x, ref, m, ca.SX(NOMINAL.vector()), ca.SX(ctrl.gain_vector(None, period=1e-3)),
                     1e-3, NOMINAL)
    assert isinstance(step, ControllerStep) and step.U.shape == (4, 1) and step.mem_next.numel() == ctrl.n_memory
