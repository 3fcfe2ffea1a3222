import casadi as ca
import numpy as np
import pytest
import sympy as sp

from afotis_casadi.analysis import inspection
from afotis_casadi.control import controllers


@pytest.mark.parametrize("name", list(controllers.REGISTRY))
@pytest.mark.parametrize("channel", ["x", "phi"])
def test_printed_law_is_the_derived_law(name, channel):
    # the text `afotis derive` prints, parsed back by sympy, evaluates to the engine's law (the features the
    # shipped set switches off, a switch gain at 0, left out of both)
    c = controllers.get(name)
    rep = inspection.law_report(c, channel)
    design = c.position if channel == "x" else c.attitude
    sfx = "pos" if channel == "x" else "att"
    own = {f"{gs.name}_{sfx}" for gs in design.gain_specs()}
    assert set(rep["off"]) == own & set(c.switches_off())
    k = {gs.name: ca.SX(0) if f"{gs.name}_{sfx}" in rep["off"] else ca.SX.sym(gs.name) for gs in design.gain_specs()}
    law, ctx, *_ = design.symbolic_law((channel,), gains=k, opaque=True)
    syms = ca.symvar(ca.vertcat(law.u, law.u_eq))
    F = ca.Function("F", syms, [law.u_eq, law.u])
    names = [str(s) for s in syms]
    parsed = [sp.sympify(rep[k]["text"], locals={n: sp.Symbol(n, real=True) for n in names}) for k in ("u_eq", "u")]
    lam = sp.lambdify([sp.Symbol(n, real=True) for n in names], parsed, modules=["numpy"])
    rng = np.random.default_rng(1)
    for _ in range(200):
        v = rng.uniform(0.1, 2.0, len(names)) * rng.choice([-1, 1], len(names))
        a = np.array([float(x) for x in F(*v)])
        b = np.array(lam(*v), dtype=float)
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12)


def test_report_names_operators_and_counts():
    rep = inspection.law_report(controllers.get("afotismc"), "theta")
    op = rep["operators"][0]
    assert op["symbol"] == "Ifrac_sig_e" and "1/s merged" in op["realisation"]
    assert op["derivative_rule_ops"] > 0
    assert rep["dsdot_du"]["text"] == "g"
    assert rep["g"]["text"] == "1/Iy"
    assert "khat" in rep["u"]["text"] and "gamma_a" in rep["adaptation"]["text"]
    assert "\\" not in rep["adaptation"]["text"] + rep["reaching_law"]["text"]  # plain mode is plain text
    assert rep["adaptation"]["latex"].startswith("\\dot{\\hat k}")
    assert rep["operation_counts"]["u_realised_loop_of_3"] > rep["operation_counts"]["u"]


def test_channel_models_match_the_plant():
    # f + g u of each channel against the plant's acceleration, at random states
    from afotis_casadi.model import plant
    from afotis_casadi.model.params import NOMINAL, PARAM_NAMES
    rng = np.random.default_rng(2)
    F = plant.plant_function()
    for ch, idx in (("x", 6), ("z", 8), ("phi", 9), ("psi", 11)):
        f, g = inspection.channel_model(ch)
        syms = ca.symvar(ca.vertcat(f, g))
        fg = ca.Function("fg", syms, [f, g])
        x = rng.normal(size=12)
        U = np.array([NOMINAL.m * NOMINAL.g, 0.01, -0.02, 0.003])
        _, om = plant.mixing_function()[1](U, NOMINAL.vector())
        values = {**dict(zip(plant.STATE_NAMES, x)), **dict(zip(PARAM_NAMES, NOMINAL.vector())), "Omega_r": float(om)}
        fv, gv = (float(v) for v in fg(*[values[str(s)] for s in syms]))
        acc = float(np.array(F(x, U, np.zeros(6), NOMINAL.vector())).ravel()[idx])
        if ch in ("x", "z"):  # position channels: f is the drag part; thrust is the virtual control
            thrust = acc - fv + (NOMINAL.g if ch == "z" else 0.0)
            assert np.isclose(fv, -NOMINAL.K1 / NOMINAL.m * x[idx] if ch == "x" else -NOMINAL.K3 / NOMINAL.m * x[idx])
            assert gv == 1.0 and np.isfinite(thrust)
        else:
            assert np.isclose(fv + gv * U[1 + ("phi", "theta", "psi").index(ch)], acc, rtol=1e-12)


def test_latex_uses_maths_names():
    rep = inspection.law_report(controllers.get("fotismc"), "z")
    assert r"\lambda_{1}" in rep["u_eq"]["latex"] or r"\lambda_1" in rep["u_eq"]["latex"]
    assert r"\dot e" in rep["u_eq"]["latex"]


DOCS = {"03_smc.md": "smc", "04_fogsmc.md": "fogsmc", "05_fotismc.md": "fotismc", "06_afotismc.md": "afotismc"}


@pytest.mark.parametrize("doc, name", list(DOCS.items()))
def test_generated_blocks_in_derivations_match_the_engine(doc, name):
    """The expressions quoted in derivations/ are what the engine derives today (equal as sympy
    expressions, so printing order does not matter)."""
    import re
    from pathlib import Path
    text = (Path(__file__).parent.parent / "derivations" / doc).read_text()
    block = re.search(r"<!-- generated: afotis derive --controller (\S+) --channel (\S+) -->\n```\n(.*?)```",
                      text, re.S)
    assert block and block.group(1) == name
    rep = inspection.law_report(controllers.get(name), block.group(2))
    quoted = {k.strip(): v for k, v in (line.split("=", 1) for line in block.group(3).strip().splitlines())}
    funcs = {"Min", "Max", "sign", "exp", "Abs", "sqrt", "tanh", "Piecewise", "True", "Float", "Integer"}

    def parse(expr):
        names = set(re.findall(r"[A-Za-z_]\w*", expr)) - funcs
        return sp.sympify(expr, locals={n: sp.Symbol(n) for n in names})

    for key in ("u_eq", "u"):
        assert sp.simplify(parse(quoted[key].strip()) - parse(rep[key]["text"])) == 0, key


def _raw_identifiers(tex):
    """Alphabetic runs of two or more letters left once LaTeX commands and \\mathrm{…} are taken out: a raw
    identifier set in math italics (``Jr``, ``dtheta``); empty for complete LaTeX."""
    import re
    tex = re.sub(r"\\(mathrm|operatorname|text|begin|end)\{[^{}]*\}", " ", tex)
    tex = re.sub(r"\\tfrac\{d\}\{dt\}|\\,dt", " ", tex)  # d/dt and the differential of an integral
    tex = re.sub(r"\\[A-Za-z]+", " ", tex)
    return re.findall(r"[A-Za-z]{2,}", tex)


_EXAMPLES = __import__("pathlib").Path(__file__).parent.parent / "examples" / "designs"


@pytest.mark.parametrize("name", ["smc", "fogsmc", "fotismc", "afotismc", f"{_EXAMPLES / 'integral_smc.py'}:make",
                                  f"{_EXAMPLES / 'fractional_integral_smc.py'}:make"])
def test_latex_report_is_complete_latex(name):
    """`derive --latex` for every channel: every expression is inline math ``$…$`` (the surface, ṡ, ∂ṡ/∂u,
    u_eq, u, the reaching law, f, g, the operator symbols), each with balanced braces and \\left/\\right and no
    raw identifier (plant symbols, Euler rates, a design's own gains all converted)."""
    import re
    for ch in ("x", "z", "theta", "psi"):
        rep = inspection.law_report(controllers.get(name), ch)
        text = inspection.format_report(rep, latex=True)
        assert text.count("$") % 2 == 0
        maths = re.findall(r"\$([^$]*)\$", text)
        lhs = [m.split("=", 1)[0].strip() for m in maths if "=" in m]
        for need in ("s", r"\dot s", r"\partial \dot s / \partial u", r"u_{\mathrm{eq}}", "u", "f", "g",
                     r"\dot s_{\mathrm{des}}"):
            assert need in lhs, (name, ch, need)
        for tex in maths:
            assert tex.count("{") == tex.count("}") and tex.count(r"\left") == tex.count(r"\right"), tex
            assert not _raw_identifiers(tex), (name, ch, tex, _raw_identifiers(tex))


def test_derive_uses_a_designs_own_definition_and_the_exact_integrators_rule():
    """A design's ``latex()`` is shown in --latex (its ``text()``, where it has one, in plain mode); the
    derivative of an exact integral is its integrand in both modes (no ``d_int_e`` left), and the printed
    law is still the engine's with d/dt ∫e dt = e."""
    c = controllers.get(f"{_EXAMPLES / 'integral_smc.py'}:make")
    rep = inspection.law_report(c, "x")
    tex = inspection.format_report(rep, latex=True)
    plain = inspection.format_report(rep)
    assert "surface (as declared): $" + c.position.surface.latex() + "$" in tex
    assert "d_int_e" not in plain and "d_int_e" not in tex and "int_e" in plain
    sdot = sp.sympify(rep["sdot"]["text"])
    e, kappa = sp.Symbol("e"), sp.Symbol("kappa")
    assert sp.simplify(sp.diff(sdot, kappa) - e) == 0  # κ ∫e contributes κ e to ṡ
    fot = inspection.format_report(inspection.law_report(controllers.get("fotismc"), "x"))
    assert "surface (as declared): s = ė + λ1 sat_E(e) + λ2 D^(α−1)[sig^γ_δ(sat_E(e))]" in fot
    assert "d_Ifrac_sig_e" in fot  # a realised operator keeps its named rule


def test_latex_names_of_a_designs_own_symbols():
    from afotis_casadi.design.render import latex_name
    assert latex_name("kappa") == r"\kappa" and latex_name("nu_pos") == r"\nu_{\mathrm{pos}}"
    assert latex_name("int_e") == r"\textstyle\int e\,dt" and latex_name("dx") == r"\dot x"
    assert latex_name("U1_max") == r"{U_{1}}_{\mathrm{max}}" and latex_name("Jr") == "J_{r}"
