import math

import casadi as ca
import numpy as np
import pytest
import scipy.signal
from scipy.special import gamma

from afotis_casadi.errors import ParameterError
from afotis_casadi.operators import fractional as F
from afotis_casadi.operators import grunwald, sections

H = 1e-3


# -- time domain against analytic RL results ---------------------------------------------------------
@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.8])
@pytest.mark.parametrize("k", [0, 1, 2])
def test_gl_derivative_of_powers(alpha, k):
    # D^α t^k = Γ(k+1)/Γ(k+1−α) t^{k−α}  (k = 0: D^α 1 = t^{−α}/Γ(1−α))
    t = np.arange(0, 2 + H / 2, H)
    y = F.apply(alpha, t ** k, H)
    sel = t >= 0.5
    exact = np.zeros_like(t)
    exact[sel] = gamma(k + 1) / gamma(k + 1 - alpha) * t[sel] ** (k - alpha)
    assert np.max(np.abs(y[sel] - exact[sel]) / np.abs(exact[sel])) < 2e-3


@pytest.mark.parametrize("beta", [0.3, 0.5, 0.8])
def test_gl_fractional_integral_of_t(beta):
    # I^β t = t^{1+β}/Γ(2+β)
    t = np.arange(0, 2 + H / 2, H)
    y = F.apply(-beta, t, H)
    exact = t ** (1 + beta) / gamma(2 + beta)
    sel = t >= 0.5
    assert np.max(np.abs(y[sel] - exact[sel]) / exact[sel]) < 2e-3


@pytest.mark.parametrize("alpha, k", [(0.3, 1), (0.5, 1), (0.7, 2), (-0.5, 1), (0.5, 0)])
def test_gl_converges_with_order_one(alpha, k):
    errs = []
    for h in (2e-3, 1e-3, 5e-4):
        t = np.arange(0, 1 + h / 2, h)
        y = F.apply(alpha, t ** k, h)
        exact = gamma(k + 1) / gamma(k + 1 - alpha) * 1.0 ** (k - alpha)
        errs.append(abs(y[-1] - exact))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 1) < 0.1), orders


@pytest.mark.parametrize("alpha, method, N, band", [(0.5, "oustaloup", 5, (0.002, 500.0)),
                                                    (0.3, "oustaloup", 2, (0.02, 50.0)),
                                                    (0.7, "refined", 2, (0.02, 50.0))])
@pytest.mark.parametrize("omega", [0.5, 2.0])
def test_sinusoid_steady_state_inside_band(alpha, method, N, band, omega):
    # D^α sin ωt → ω^α sin(ωt + απ/2); the realisation's steady-state error amplitude is exactly
    # |H(jω) − (jω)^α| — a bound from the frequency domain checked in the time domain
    t = np.arange(0, 400, H)
    op = F.operator(alpha, method, H, N, band)
    y = op.apply(np.sin(omega * t))
    ideal = omega ** alpha * np.sin(omega * t + alpha * math.pi / 2)
    Hw = op.frequency_response([omega])[0]
    bound = abs(Hw - (1j * omega) ** alpha)
    late = t > 340
    err = np.max(np.abs(y[late] - ideal[late]))
    assert err <= bound * 1.02 + 1e-4
    assert err / omega ** alpha < 0.12  # stated tolerance: within 12 % of the amplitude inside the band


def test_gl_derivative_rule_is_exact_with_full_memory():
    # d/dt GL_α[u] = GL_{α+1}[u]: w^{α+1} = w^α * (1, −1), so GL_{α+1} is the backward difference of GL_α
    h, alpha = 1e-3, 0.6
    t = np.arange(0, 1, h)
    u = np.sin(3 * t) + t
    y = F.apply(alpha, u, h)
    y1 = F.apply(alpha + 1, u, h)
    assert np.allclose(np.diff(y, prepend=0.0) / h, y1, rtol=1e-9, atol=1e-9)


def test_gl_memory_truncation_within_bound():
    h, L = 1e-3, 200
    t = np.arange(0, 2, h)
    for alpha in (0.3, 0.5, 0.9):
        full = F.apply(alpha, np.ones_like(t), h)
        trunc = F.apply(alpha, np.ones_like(t), h, memory=L)
        bound = F.GrunwaldLetnikov(alpha, h, L).memory_error_bound(M=1.0)
        err = np.max(np.abs(full - trunc))
        assert 0 < err <= bound
        assert err > 0.3 * bound  # the bound is not vacuous for a constant signal


# -- realisations --------------------------------------------------------------------------------------
@pytest.mark.parametrize("order, method", [(0.5, "refined"), (0.3, "oustaloup"), (-0.4, "refined"),
                                           (-1.5, "oustaloup"), (1.5, "oustaloup"), (0.5, "gl"), (-0.5, "gl"),
                                           (-1.0, "refined"), (2.0, "oustaloup"), (0.0, "refined")])
def test_casadi_step_agrees_with_numpy_apply(order, method):
    t = np.arange(0, 3, H)
    u = np.sin(2 * t) + 0.5 * t
    op = F.operator(order, method, H, memory=300)
    roll = op.function().mapaccum(t.size)
    _, Y = roll(op.initial_state(), u[None, :])
    expected = op.apply(u) if method != "gl" or op.method != "gl" else F.apply(order, u, H, memory=300)
    assert np.allclose(np.array(Y).ravel(), expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())


def test_vector_of_channels_is_elementwise():
    op = F.operator(-0.5, "refined", H)
    f3, f1 = op.function(3), op.function(1)
    rng = np.random.default_rng(0)
    x = rng.normal(size=op.n_state * 3)
    u = rng.normal(size=3)
    xn3, y3 = f3(x, u)
    for j in range(3):
        xn, y = f1(x[j * op.n_state:(j + 1) * op.n_state], u[j])
        assert np.allclose(np.array(xn3).ravel()[j * op.n_state:(j + 1) * op.n_state], np.array(xn).ravel())
        assert np.isclose(float(y3[j]), float(y))


@pytest.mark.parametrize("disc", ["tustin", "zoh"])
def test_block_state_maps_back_to_continuous_coordinates(disc):
    op = F.operator(0.5, "refined", H, discretisation=disc)
    rng = np.random.default_rng(1)
    for blk in op.blocks:
        x, v = rng.normal(size=2)
        # the discrete output equals the continuous output map at the reconstructed state
        assert np.isclose(blk.cd * x + blk.dd * v, blk.c * (blk.m * x + blk.n * v) + blk.d * v, rtol=1e-12)


@pytest.mark.parametrize("order, method, disc", [(0.5, "refined", "tustin"), (0.5, "oustaloup", "zoh"),
                                                 (-0.5, "refined", "tustin"), (-0.3, "oustaloup", "zoh")])
def test_derivative_rule_matches_finite_difference_of_output(order, method, disc):
    t = np.arange(0, 20, H)
    u, udot = np.sin(2 * t), 2 * np.cos(2 * t)
    op = F.operator(order, method, H, discretisation=disc)
    x, usym, udsym = ca.SX.sym("x", op.n_state), ca.SX.sym("u"), ca.SX.sym("ud")
    xn, y = op.step(x, usym)
    dy = op.derivative(x, usym, udsym if op.needs_udot else None)
    roll = ca.Function("f", [x, usym, udsym], [xn, y, dy]).mapaccum(t.size)
    _, Y, DY = roll(op.initial_state(), u[None, :], udot[None, :])
    Y, DY = np.array(Y).ravel(), np.array(DY).ravel()
    fd = (Y[2:] - Y[:-2]) / (2 * H)
    late = slice(5000, None)
    scale = np.abs(DY[1:-1][late]).max()
    # Tustin's state maps back to the continuous state to O(h²); under ZOH the state lags by ~h/2 for a
    # non-held input, an O(p_max h) relative error (p_max: fastest section pole) — documented, not hidden
    tol = 1e-3 if disc == "tustin" else 2 * op.poles.max() * H
    assert np.max(np.abs(fd[late] - DY[1:-1][late])) < tol * scale
    assert op.needs_udot == (order > 0)  # integrals built integrator-first never need u̇


def test_integral_derivative_rule_needs_no_udot():
    op = F.operator(-0.5, "refined", H)
    x, u = ca.SX.sym("x", op.n_state), ca.SX.sym("u")
    d = op.derivative(x, u)  # no u̇ given
    assert ca.depends_on(d, u)


@pytest.mark.parametrize("method", ["oustaloup", "refined"])
@pytest.mark.parametrize("N", [1, 2, 3, 4, 5, 6])
def test_cascade_bounded_for_200_s(method, N):
    import control

    from afotis_casadi.operators import frequency
    t = np.arange(0, 200, H)
    op = F.operator(0.5, method, H, N=N)
    y = op.apply(np.ones_like(t))
    assert np.all(np.isfinite(y))
    # the 1 ms cascade follows the continuous step response (python-control, matrix exponential) to the end
    sys, _ = frequency.to_control(op, discrete=False)
    T = np.linspace(0, 200, 401)
    ref = control.step_response(sys, T).outputs.ravel()
    assert np.max(np.abs(y[(T[1:] / H).astype(int) - 1] - ref[1:])) < 2e-3
    if method == "oustaloup":
        assert abs(y[-1] - 0.02 ** 0.5) < 2e-3  # settles on the DC gain ωb^r


def test_polynomial_form_would_fail_the_boundedness_test():
    # derivations/02 item 5: one expanded polynomial diverges at 1 ms — the test above would catch it
    g, z, p = sections.oustaloup(0.5, 4, (0.02, 50.0))
    bd, ad, _ = scipy.signal.cont2discrete((g * np.poly(-z), np.poly(-p)), H, method="bilinear")
    with np.errstate(all="ignore"):
        y = scipy.signal.lfilter(np.ravel(bd), ad, np.ones(200_000))
    assert not np.all(np.isfinite(y)) or abs(y[-1] - 0.02 ** 0.5) > 2e-3


# -- integer orders are exact -------------------------------------------------------------------------
def test_integer_orders_are_exact():
    t = np.arange(0, 1, H)
    for method in F.METHODS:
        assert F.operator(-1, method, H, discretisation="zoh").exact
        ramp = F.operator(-1, method, H, discretisation="zoh").apply(np.ones_like(t))
        assert np.allclose(ramp, t, atol=1e-12)  # ZOH integrator of a held step: exactly t_k
        assert np.array_equal(F.operator(0, method, H).apply(np.sin(t)), np.sin(t))
        d1 = F.operator(1, method, H).apply(t ** 2)
        assert np.allclose(d1[1:], 2 * t[1:] - H, atol=1e-9)  # backward difference of t² (exact for samples)
        d2 = F.operator(2, method, H).apply(t ** 3)
        assert np.allclose(d2[2:], 6 * t[2:] - 6 * H, atol=1e-6)
        assert F.operator(-2, method, H).n_state == 2 and len(F.operator(-2, method, H).zeros) == 0


def test_order_split_integrator_first():
    op = F.operator(-0.5, "oustaloup", H)
    assert op.blocks[0].kind == "integrator" and all(b.kind == "section" for b in op.blocks[1:])
    # refined: the integrator meets the approximation's zero at s = 0 and the pair is one low-pass block
    op = F.operator(-0.5, "refined", H)
    assert op.cancelled and op.blocks[0].kind == "lowpass" and all(b.kind == "section" for b in op.blocks[1:])
    assert op.n_state == len(op.zeros)  # one state fewer than integrator + sections
    w = np.logspace(-1, 1, 50)
    base = F.operator(0.5, "refined", H)
    assert np.allclose(op.continuous_response(w), base.continuous_response(w) / (1j * w), rtol=1e-12)
    assert F.split_order(-1.5) == (-2, 0.5) and F.split_order(2.0) == (2, 0.0)


# -- formulas --------------------------------------------------------------------------------------------
def test_gl_weights_recursion_and_binomial():
    from scipy.special import binom
    w = grunwald.grunwald_letnikov_weights(0.5, 10)
    j = np.arange(11)
    assert np.allclose(w, (-1) ** j * binom(0.5, j))


def test_oustaloup_dc_gain_and_refined_bias():
    op = F.operator(0.5, "oustaloup", H)
    assert np.isclose(abs(op.continuous_response([1e-9])[0]), 0.02 ** 0.5, rtol=1e-6)
    ref = F.operator(0.5, "refined", H)
    mid = 20 * np.log10(abs(ref.continuous_response([1.0])[0]))
    assert abs(mid - 20 * 0.5 * np.log10(9 / 10)) < 0.02  # ≈ −0.46 dB
    cor = F.operator(0.5, "refined", H, correction=True)
    assert abs(20 * np.log10(abs(cor.continuous_response([1.0])[0]))) < 0.02


@pytest.mark.parametrize("call, needle", [
    (lambda: sections.refined_oustaloup(0.0), "only for 0 < r < 1, got r = 0.0"),
    (lambda: sections.refined_oustaloup(1.0), "only for 0 < r < 1, got r = 1.0"),
    (lambda: sections.refined_oustaloup(-0.5), "only for 0 < r < 1, got r = -0.5"),
    (lambda: F.operator(0.5, "refined", band=(50, 0.02)), "0 < ωb < ωh"),
    (lambda: F.operator(0.5, "oustaloup", band=(1, 1)), "0 < ωb < ωh"),
    (lambda: F.operator(0.5, "oustaloup", N=0), "N must be an integer >= 1, got 0"),
    (lambda: F.operator(0.5, "gl", memory=0), "memory L must be an integer >= 1, got 0"),
    (lambda: F.operator(0.5, "refined", h=0.0), "step size h must be a finite number > 0, got 0.0"),
    (lambda: F.operator(float("nan")), "finite real number, got nan"),
    (lambda: F.operator(float("inf"), "gl"), "finite real number, got inf"),
    (lambda: F.operator(0.5, "grunwald"), "unknown fractional method 'grunwald'"),
    (lambda: F.apply(0.5, [1.0, np.nan], H), "finite numbers"),
])
def test_bad_input(call, needle):
    with pytest.raises(ParameterError) as exc:
        call()
    assert needle in str(exc.value)


@pytest.mark.parametrize("disc", ["tustin", "zoh"])
@pytest.mark.parametrize("a, b, c, d", [(-3.0, 1.0, -2.5, 1.0), (-120.0, 1.0, 40.0, 1.0), (0.0, 1.0, 1.0, 0.0)])
def test_closed_form_discretisation_matches_python_control(disc, a, b, c, d):
    import control
    blk = sections._discretise(a, b, c, d, H, disc, "section")
    ref = control.c2d(control.ss([[a]], [[b]], [[c]], [[d]]), H, method=disc)
    for got, want in ((blk.ad, ref.A), (blk.bd, ref.B), (blk.cd, ref.C), (blk.dd, ref.D)):
        assert np.isclose(got, float(np.ravel(want)[0]), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("method, integer_part, alpha", [("refined", 0, 0.6), ("oustaloup", -1, 0.4),
                                                         ("refined", -1, 0.7)])
def test_symbolic_order_equals_numeric(method, integer_part, alpha):
    a = ca.SX.sym("alpha")
    sym = F.SectionOperator(a + integer_part, H, method, integer_part=integer_part)
    num = F.SectionOperator(alpha + integer_part, H, method)
    assert sym.n_state == num.n_state
    x, u, ud = ca.SX.sym("x", sym.n_state), ca.SX.sym("u"), ca.SX.sym("ud")
    outs_sym = list(sym.step(x, u)) + [sym.derivative(x, u, ud if sym.needs_udot else None)]
    outs_num = list(num.step(x, u)) + [num.derivative(x, u, ud if num.needs_udot else None)]
    fs = ca.Function("fs", [x, u, ud, a], outs_sym)
    fn = ca.Function("fn", [x, u, ud], outs_num)
    rng = np.random.default_rng(2)
    xv, uv, udv = rng.normal(size=sym.n_state), 0.7, -0.3
    for s_out, n_out in zip(fs(xv, uv, udv, alpha), fn(xv, uv, udv)):
        assert np.allclose(np.array(s_out), np.array(n_out), rtol=1e-12, atol=1e-12)
    # the order is differentiable: exact gradient of the output w.r.t. α matches a central difference
    g = ca.Function("g", [x, u, a], [ca.jacobian(outs_sym[1], a)])
    fd = (np.array(fs(xv, uv, udv, alpha + 1e-6)[1]) - np.array(fs(xv, uv, udv, alpha - 1e-6)[1])) / 2e-6
    assert np.allclose(np.array(g(xv, uv, alpha)), fd, rtol=1e-5, atol=1e-8)


def test_symbolic_gl_weights():
    a = ca.SX.sym("a")
    w = ca.Function("w", [a], [grunwald.grunwald_letnikov_weights(a, 20)])
    assert np.allclose(np.array(w(0.37)).ravel(), grunwald.grunwald_letnikov_weights(0.37, 20), rtol=1e-13)


@pytest.mark.parametrize("order", [-0.3, -0.5, -0.8])
def test_merged_integrator_has_the_cascade_discrete_response(order):
    """1/(s + p) for 1/s · s/(s + p): under Tustin the very same discrete transfer function as the exact
    integrator followed by every refined section (the product of each block's own z-domain response)."""
    op = F.operator(order, "refined", H)
    w = np.logspace(-3, np.log10(0.9 * np.pi / H), 200)
    zinv = np.exp(-1j * w * H)
    cascade = (H / 2) * (1 + zinv) / (1 - zinv) * op.gain  # Tustin integrator
    for z, p in zip(op.zeros, op.poles):
        den = 1 + p * H / 2
        b0, b1 = (1 + z * H / 2) / den, -(1 - z * H / 2) / den
        a1 = -(1 - p * H / 2) / den
        cascade = cascade * (b0 + b1 * zinv) / (1 + a1 * zinv)
    assert np.allclose(op.frequency_response(w), cascade, rtol=1e-9)


def test_merged_integral_keeps_bounded_states_under_a_constant_input():
    """The refined I^{1−α} has a finite DC gain; with the integrator merged no state grows with ∫u: under
    u = 1 the largest state after 300 s is within 30 % of the one after 150 s (an exact integrator in front
    would double, and float32 would lose the steps of h·u it adds as it grows)."""
    op = F.operator(-0.3, "refined", H)
    n = int(300 / H)
    roll = op.function().mapaccum(n)
    X, Y = (np.asarray(v) for v in roll(np.zeros(op.n_state), np.ones((1, n))))
    assert np.allclose(Y.ravel(), op.apply(np.ones(n)), rtol=1e-9, atol=1e-12)  # step = lfilter of the blocks
    scale = np.array([b[3] for b in op._scaled_blocks()])
    peak = lambda k: np.max(np.abs(X[:, :k] * scale[:, None]))
    assert peak(n) < 1.3 * peak(n // 2)
    dc = abs(op.continuous_response(np.array([1e-9]))[0])
    assert 0.9 * dc < Y[0, -1] < dc  # rising to the DC gain (slowest pole 0.0126 rad/s)
