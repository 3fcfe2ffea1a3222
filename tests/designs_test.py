"""Users' own controllers (issue 17): designs outside the package through every command, ctx.fractional,
and bad designs refused with one line naming the file."""
import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from cli_test import run_cli
from controllers_test import _away_from_corners, _reaching_residual, _unsaturated

from afotis_casadi import codegen
from afotis_casadi.control import controllers
from afotis_casadi.design.channel import ChannelContext
from afotis_casadi.errors import ParameterError
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import simulate

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "designs"
INTEGRAL = f"{EXAMPLES / 'integral_smc.py'}:make"
FRACTIONAL = f"{EXAMPLES / 'fractional_integral_smc.py'}:make"


def test_examples_are_not_registered_and_record_their_provenance():
    for spec in (INTEGRAL, FRACTIONAL):
        c = controllers.get(spec)
        assert c.name not in controllers.REGISTRY
        path = Path(spec.rsplit(":", 1)[0])
        import hashlib
        assert c.provenance["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
        assert c.provenance["file"] == str(path) and c.provenance["factory"] == "make"


def test_cli_flight_equals_the_python_api(tmp_path, capsys):
    """`afotis simulate --controller FILE.py:make` flies exactly what the Python API flies (1e-12)."""
    out = tmp_path / "sim"
    code, _, err = run_cli(capsys, "simulate", "--controller", FRACTIONAL, "--scenario", "S1", "--seed", "3",
                           "--duration", "4", "--out", str(out), "--quiet", "--record", "full")
    assert code == 0, err
    data = np.load(out / "timeseries.npz", allow_pickle=False)
    c = controllers.get(FRACTIONAL)
    r = simulate.Simulator(c, references.r155()).run(duration=4, disturbances=scenarios.get("S1").with_seed(3))
    assert np.max(np.abs(data["x"] - r.x)) <= 1e-12
    assert np.max(np.abs(data["record"] - r.record)) <= 1e-12 * max(1.0, np.max(np.abs(r.record)))
    meta = json.loads((out / "metrics.json").read_text())
    assert meta["info"]["design"]["sha256"] == c.provenance["sha256"]


def test_design_through_derive_codegen_tune_and_lyapunov(tmp_path, capsys):
    code, text, err = run_cli(capsys, "derive", "--controller", INTEGRAL, "--channel", "z", "--json")
    assert code == 0, err
    rep = json.loads(text)
    assert rep["design"]["factory"] == "make" and "lam" in rep["surface"]["text"]
    assert any(o["symbol"] == "int_e" and o["realisation"].endswith("exact") for o in rep["operators"])

    out = tmp_path / "c"
    code, _, err = run_cli(capsys, "codegen", "--controller", FRACTIONAL, "--out", str(out), "--build", "--no-preflight")
    assert code == 0, err
    assert json.loads((out / "controller.json").read_text())["design"]["factory"] == "make"
    compiled, model = codegen.CompiledController(out), codegen.CasadiController(controllers.get(FRACTIONAL))
    r = simulate.Simulator(controllers.get(FRACTIONAL), references.r155()).run(duration=1.0)
    refs = np.column_stack([r[n] for n in r.names[:12]])
    for k in range(0, r.t.size, 5):
        (uc, sc), (um, sm) = compiled.step(r.x[k], refs[k]), model.step(r.x[k], refs[k])
        assert sc == sm == 0 and np.max(np.abs(uc - um)) <= 1e-12 * max(1.0, np.max(np.abs(um)))

    tuned = tmp_path / "t"
    code, text, err = run_cli(capsys, "tune", "--controller", INTEGRAL, "--method", "ga", "--budget", "8",
                              "--pop-size", "4", "--horizon", "2", "--quiet", "--json", "--out", str(tuned))
    assert code == 0, err
    res = json.loads(text)
    assert res["cost"] <= res["cost_default"]  # the GA's first population holds the defaults
    gains = json.loads((tuned / "gains.json").read_text())
    assert gains["controller"] == INTEGRAL and gains["provenance"]["design"]["factory"] == "make"
    code, _, err = run_cli(capsys, "simulate", "--controller", INTEGRAL, "--gains", str(tuned / "gains.json"),
                           "--duration", "1", "--out", str(tmp_path / "s"), "--quiet")
    assert code == 0, err

    code, text, err = run_cli(capsys, "lyapunov", "--controller", INTEGRAL, "--duration", "3", "--json")
    assert code == 0, err
    rep = json.loads(text)
    assert rep["design"]["file"].endswith("integral_smc.py")
    for ch, v in rep["channels"].items():
        w = v["worst_case"]
        assert w["violation"] == (w["k"] < w["k_min_numeric"]), ch


def _law_function(spec, loop="position"):
    """The derived law of one channel, its signals bound, as a Function of the context's symbols."""
    c = controllers.get(spec)
    design = c.position if loop == "position" else c.attitude
    gains = [ca.SX.sym(g.name) for g in design.gain_specs()]
    law, ctx, mem, updates, _ = design.symbolic_law(("x",), gains={g.name(): g for g in gains})
    u = ctx.bind_signals([law.u])[0]
    ins = [ctx.e, ctx.edot, ctx.t, ctx.f, ctx.g, ctx.qdd_d] + list(mem.values()) + gains
    return ca.Function("u", ins, [u]), design, list(mem), [g.name() for g in gains]


def test_fractional_design_law_equals_a_hand_derivation():
    """s = ė + λ1 e + λ2 y, y = I^β[tanh(e/δ)] (ctx.fractional on the design's own signal):
    u = (q̈d − f − λ1 ė − λ2 ẏ − ks s − k̂ sat(s/ε))/g, ẏ the operator's derivation rule at the input
    tanh(e/δ), at 1,000 random points (1e-12)."""
    F, design, mem_names, gain_names = _law_function(FRACTIONAL)
    delta = design.surface.delta
    rng = np.random.default_rng(11)
    n_state = design.settings.n_state(-1)
    worst = 0.0
    for _ in range(1000):
        e, ed, t, f, qdd = rng.uniform(-2, 2, 5)
        g = rng.uniform(0.5, 2)
        lam1, lam2, ks, eps, gamma_a = rng.uniform(0.1, 5, 5)
        beta = rng.uniform(0.05, 0.95)
        xi = rng.uniform(-1, 1, n_state)
        khat = rng.uniform(0, 3)
        k = dict(lam1=lam1, lam2=lam2, beta=beta, eps=eps, ks=ks, gamma_a=gamma_a, dead_zone=0.05, leakage=0.0)
        op = design.settings.build(-beta, 1e-3, -1)
        v = np.tanh(e / delta)
        _, y = op.function()(xi, v)
        x_s, u_s, ud_s = ca.SX.sym("x", n_state), ca.SX.sym("u"), ca.SX.sym("ud")
        ydot = float(ca.Function("d", [x_s, u_s, ud_s], [op.derivative(x_s, u_s, ud_s)])(
            xi, v, (1 - v ** 2) * ed / delta))
        s = ed + lam1 * e + lam2 * float(y)
        hand = (qdd - f - lam1 * ed - lam2 * ydot - ks * s - khat * np.clip(s / eps, -1, 1)) / g
        mem = {"Ibeta_tanh_e": xi, "khat": khat}
        got = float(F(e, ed, t, f, g, qdd, *[mem[m] for m in mem_names], *[k[n] for n in gain_names]))
        worst = max(worst, abs(got - hand) / max(1.0, abs(hand)))
    assert worst <= 1e-12


@pytest.mark.parametrize("spec, terms", [
    (INTEGRAL, {"lam": "lam", "lam_y": "kappa", "y": "int_e", "order": lambda gk: -1.0, "integer_part": -1}),
    (FRACTIONAL, {"lam": "lam1", "lam_y": "lam2", "y": "Ibeta_tanh_e", "order": lambda gk: -gk("beta"),
                  "integer_part": -1}),
])
def test_design_closed_loop_satisfies_its_reaching_law(spec, terms):
    """Nominal plant, unsaturated steps: FD ṡ = ṡ_des within the controllers' test bound (attitude on L80)."""
    c = controllers.get(spec)
    ref = references.l80()
    r = simulate.Simulator(c, ref).run(duration=15.0)
    for ch in ("phi", "theta", "psi"):
        resid, bound, _ = _reaching_residual(c, r, ch, terms)
        keep = _unsaturated(c, r, ch) & _away_from_corners(r, ref)
        keep[:200] = False
        assert keep.sum() >= 300, (ch, int(keep.sum()))
        excess = resid[keep] - 3 * bound[keep]
        assert np.all(excess <= 1e-9), (ch, float(excess.max()))


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


BAD = {
    "syntax.py": ("def make(:\n    pass\n", ":1: syntax error"),
    "raises.py": ("def make():\n    x = 1\n    return x / 0\n", ":3: make() raised ZeroDivisionError"),
    "wrong_type.py": ("def make():\n    return 42\n", "make() returned int, expected a CascadeController"),
    "no_udot.py": ("from afotis_casadi import *\n"
                   "class S(Surface):\n"
                   "    gains = (GainSpec('lam', **POSITIVE),)\n"
                   "    def expression(self, ctx, k, mem):\n"
                   "        return k['lam'] * ctx.e, {}\n"
                   "def make():\n"
                   "    d = Design(S(), ReachingLaw('sat'))\n"
                   "    return CascadeController('bad', d, d, {})\n",
                   ":7: make() raised DerivationError: the surface's derivative never sees the input u"),
    "bad_order.py": ("from afotis_casadi import *\n"
                     "class S(Surface):\n"
                     "    def expression(self, ctx, k, mem):\n"
                     "        return ctx.edot + ctx.fractional(1.5, ctx.e), {}\n"
                     "def make():\n"
                     "    d = Design(S(), ReachingLaw('sat'))\n"
                     "    return CascadeController('bad', d, d, {'eps_pos': 0.1, 'eps_att': 0.1, 'k_pos': 1, 'k_att': 1})\n",
                     "ctx.fractional: order must lie in [-1, 1), got 1.5"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_designs_give_one_line_naming_the_file(tmp_path, capsys, name):
    text, needle = BAD[name]
    path = _write(tmp_path, name, text)
    code, _, err = run_cli(capsys, "derive", "--controller", f"{path}:make", "--channel", "x")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert str(path) in err and needle in err, err


@pytest.mark.parametrize("spec_of, needle", [
    (lambda d: f"{d}/missing.py:make", "design file '{d}/missing.py' not found"),
    (lambda d: f"{d}/ok.py:nope", "{d}/ok.py has no factory 'nope' (it defines: make)"),
    (lambda d: "no_such_module_xyz:make", "design module 'no_such_module_xyz' not found"),
    (lambda d: f"{d}/ok.py:", "a design is named FILE.py:FACTORY"),
])
def test_unloadable_designs_are_named(tmp_path, capsys, spec_of, needle):
    _write(tmp_path, "ok.py", "def make():\n    return None\n")
    for cmd in (["simulate", "--duration", "1", "--out", str(tmp_path / "o")], ["codegen", "--out", str(tmp_path / "c")],
                ["lyapunov"], ["tune", "--out", str(tmp_path / "t")]):
        code, _, err = run_cli(capsys, cmd[0], "--controller", spec_of(tmp_path), *cmd[1:])
        assert code == 2 and needle.format(d=tmp_path) in err and len(err.strip().splitlines()) == 1, (cmd, err)
    assert not any(p.name in ("o", "c", "t") for p in tmp_path.iterdir())


def test_traceback_shows_the_users_code(tmp_path, capsys):
    path = _write(tmp_path, "raises.py", "def helper():\n    raise RuntimeError('boom')\ndef make():\n    helper()\n")
    code, _, err = run_cli(capsys, "--traceback", "derive", "--controller", f"{path}:make", "--channel", "x")
    assert code == 2 and f'File "{path}", line 2, in helper' in err and "RuntimeError: boom" in err


def test_ctx_fractional_refuses_ambiguous_or_bad_requests():
    ctx = ChannelContext.symbolic(("x",))
    with pytest.raises(ParameterError, match="symbolic order .* needs integer_part"):
        ctx.fractional(-ca.SX.sym("beta"), ctx.e)
    with pytest.raises(ParameterError, match=r"integer_part 0 is not ⌊-0.5⌋"):
        ctx.fractional(-0.5, ctx.e, integer_part=0)
    with pytest.raises(ParameterError, match="one entry per channel"):
        ctx.fractional(-0.5, ca.vertcat(ctx.e, ctx.e))
    ctx.fractional(-0.5, ctx.e, name="y")
    with pytest.raises(ParameterError, match="the name 'y' is used twice"):
        ctx.fractional(0.5, ctx.e, name="y")


def test_a_design_in_an_importable_module(tmp_path, monkeypatch, capsys):
    """``package.module:FACTORY``: the same design imported as a module flies as its file does."""
    pkg = tmp_path / "my_designs"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "integral.py").write_text((EXAMPLES / "integral_smc.py").read_text())
    monkeypatch.syspath_prepend(str(tmp_path))
    c = controllers.get("my_designs.integral:make")
    assert c.name == "integral-smc" and c.provenance["file"].endswith("integral.py")
    a = simulate.Simulator(c, references.l80()).run(duration=1.0)
    b = simulate.Simulator(controllers.get(INTEGRAL), references.l80()).run(duration=1.0)
    assert np.array_equal(a.x, b.x)


def test_the_public_design_api_is_documented():
    """Every class of the public design API (``afotis_casadi.__all__``), the operators and the registered
    surfaces has a docstring on itself and on each public method and property (inherited ones count)."""
    import inspect

    import afotis_casadi
    from afotis_casadi.design import surfaces
    from afotis_casadi.operators import fractional
    classes = [getattr(afotis_casadi, n) for n in afotis_casadi.__all__ if inspect.isclass(getattr(afotis_casadi, n))]
    classes += [fractional.Operator, fractional.GrunwaldLetnikov, fractional.SectionOperator,
                fractional.OperatorSettings, surfaces.LinearSurface, surfaces.FractionalGlobalSurface,
                surfaces.FractionalTerminalIntegralSurface]
    missing = [f"{cls.__name__}.{name}" for cls in classes for name, member in inspect.getmembers(cls)
               if not name.startswith("_") and (inspect.isfunction(member) or isinstance(member, property))
               and not inspect.getdoc(member)]
    assert [c.__name__ for c in classes if not inspect.getdoc(c)] == [] and missing == []


def test_every_public_function_class_and_method_of_the_package_has_a_docstring():
    """Read from the source with ``ast`` (the CLI's command functions aside): a method without one counts
    only when it overrides a documented method of the same name in a base class of the package."""
    import ast
    from pathlib import Path
    root = Path(afotis_casadi_file()).parent
    trees = {f: ast.parse(f.read_text()) for f in root.rglob("*.py") if "cli" not in f.relative_to(root).parts}
    classes = {n.name: n for t in trees.values() for n in ast.walk(t) if isinstance(n, ast.ClassDef)}

    def documented_in_base(cls, name):
        for b in cls.bases:
            base = classes.get(getattr(b, "id", None))
            if base is not None:
                for m in base.body:
                    if isinstance(m, ast.FunctionDef) and m.name == name and ast.get_docstring(m):
                        return True
                if documented_in_base(base, name):
                    return True
        return False

    missing = []
    for f, tree in trees.items():
        if ast.get_docstring(tree) is None:
            missing.append(str(f.relative_to(root)))
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
                if ast.get_docstring(node) is None:
                    missing.append(f"{f.relative_to(root)}:{node.name}")
                if isinstance(node, ast.ClassDef):
                    missing += [f"{f.relative_to(root)}:{node.name}.{m.name}" for m in node.body
                                if isinstance(m, ast.FunctionDef) and not m.name.startswith("_")
                                and ast.get_docstring(m) is None and not documented_in_base(node, m.name)]
    assert missing == []


def afotis_casadi_file():
    import afotis_casadi
    return afotis_casadi.__file__
