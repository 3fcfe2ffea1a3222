import casadi as ca
import numpy as np
import pytest

from afotis_casadi.control.library import smc
from afotis_casadi.design.channel import ChannelContext
from afotis_casadi.design.declaration import Design
from afotis_casadi.design.derive import DerivationError, derive, total_derivative
from afotis_casadi.design.reaching import ReachingLaw
from afotis_casadi.design.surfaces import LinearSurface


@pytest.mark.parametrize("kind", ["sign", "sat"])
def test_smc_law_matches_hand_written_form(kind):
    # derivations/03: u = g⁻¹[ẍd − f − λ ė − k sign(s)], s = ė + λ e — derived vs typed, 1000 random points
    design = Design(LinearSurface(), ReachingLaw(kind))
    lam, k, eps = ca.SX.sym("lam"), ca.SX.sym("k"), ca.SX.sym("eps")
    law, ctx, _, _, _ = design.symbolic_law(("x", "y", "z"), gains={"lam": lam, "k": k, "eps": eps})
    s = ctx.edot + lam * ctx.e
    sw = ca.fmin(ca.fmax(s / eps, -1), 1)  # sat(s/ε); the sign law's boundary layer ε > 0 is the same
    hand = (ctx.qdd_d - ctx.f - lam * ctx.edot - k * sw) / ctx.g
    syms = [ctx.e, ctx.edot, ctx.f, ctx.g, ctx.qdd_d]
    F = ca.Function("F", syms + [lam, k, eps], [law.u, hand])
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(1000):
        args = [rng.normal(size=3), rng.normal(size=3), rng.normal(size=3) * 5, rng.uniform(0.1, 300, 3),
                rng.normal(size=3), rng.uniform(0.1, 20), rng.uniform(0.1, 5), rng.uniform(0.01, 1)]
        a, b = (np.array(v).ravel() for v in F(*args))
        worst = max(worst, np.max(np.abs(a - b) / np.maximum(1, np.abs(b))))
    assert worst <= 1e-12
    if kind == "sign":  # width 0: sign itself
        G = ca.Function("G", syms + [lam, k, eps], [law.u, (ctx.qdd_d - ctx.f - lam * ctx.edot - k * ca.sign(s)) / ctx.g])
        for _ in range(200):
            args = [rng.normal(size=3), rng.normal(size=3), rng.normal(size=3) * 5, rng.uniform(0.1, 300, 3),
                    rng.normal(size=3), rng.uniform(0.1, 20), rng.uniform(0.1, 5), 0.0]
            a, b = (np.array(v).ravel() for v in G(*args))
            assert np.array_equal(a, b)


def test_gains_of_design_are_symbols_named_after_the_declaration():
    law, *_ = Design(LinearSurface(), ReachingLaw("sign")).symbolic_law(("phi",))
    names = {str(v) for v in ca.symvar(law.u)}
    assert {"lam", "k", "e", "edot", "f", "g", "qdd_d"} <= names


def test_total_derivative_chain_rule():
    ctx = ChannelContext.symbolic(("x",))
    expr = ctx.e ** 2 + ca.sin(ctx.t) * ctx.edot
    d = total_derivative(expr, ctx.time_derivative_rules())
    expected = 2 * ctx.e * ctx.edot + ca.cos(ctx.t) * ctx.edot + ca.sin(ctx.t) * ctx.eddot
    F = ca.Function("F", [ctx.e, ctx.edot, ctx.t, ctx.u, ctx.f, ctx.g, ctx.qdd_d], [d - expected])
    assert abs(float(F(0.3, -1.2, 0.7, 2.0, 0.1, 3.0, -0.4))) < 1e-14


def test_surface_without_edot_is_refused():
    ctx = ChannelContext.symbolic(("x",))
    with pytest.raises(DerivationError, match="never sees the input u"):
        derive(ctx, 3 * ctx.e + ctx.t, -ca.sign(ctx.e))


def test_non_affine_channel_is_refused():
    ctx = ChannelContext.symbolic(("x",))
    ctx.g = ctx.u  # ë = f + u² − q̈d: a plant that is not input-affine
    with pytest.raises(DerivationError, match="not affine in u"):
        derive(ctx, ctx.edot + ctx.e, -ctx.edot)


def test_surface_containing_u_is_refused():
    ctx = ChannelContext.symbolic(("x",))
    with pytest.raises(DerivationError, match="must not contain the input"):
        derive(ctx, ctx.edot + ctx.u, -ctx.edot)


def test_vector_channel_with_coupled_inputs():
    # a 2-channel context whose ṡ couples the inputs through a full matrix: the engine solves it
    ctx = ChannelContext.symbolic(("a", "b"))
    M = ca.DM([[2.0, 1.0], [0.5, 3.0]])
    s = ca.mtimes(M, ctx.edot) + ctx.e
    law = derive(ctx, s, -s)
    sdot_closed = ca.substitute(law.sdot, ctx.u, law.u)
    F = ca.Function("F", [ctx.e, ctx.edot, ctx.f, ctx.g, ctx.qdd_d], [sdot_closed + s])
    rng = np.random.default_rng(0)
    for _ in range(20):
        assert np.allclose(np.array(F(*(rng.normal(size=2) for _ in range(3)), rng.uniform(1, 2, 2),
                                       rng.normal(size=2))), 0, atol=1e-12)


def test_smc_registry_gains_and_domains():
    c = smc("sat")
    assert c.gain_names == ("lam_pos", "k_pos", "eps_pos", "lam_att", "k_att", "eps_att", "fc_pos", "fc_att",
                            "fe_pos", "fe_att", "fo_pos", "fo_att", "dc_pos", "dc_att", "wn_cmd", "ff_cmd", "antiwindup",
                            "vertical_priority", "yaw_shaper", "ff_body", "lam_yaw",
                            "k_yaw",
                            "eps_yaw",
                            "lam_z", "k_z", "eps_z")
    assert c.gains()["eps_att"] == 0.05 and c.gains()["k_pos"] == 5.0
