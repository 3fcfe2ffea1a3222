"""csource.scheduled: a permutation of the step's statements that keeps fewer values live."""
import re

import casadi as ca
import numpy as np
import pytest

from afotis_casadi import codegen
from afotis_casadi.control import controllers
from afotis_casadi.model import vehicles
from afotis_casadi.sim import csource


def _body(source):
    head = re.search(r"static int casadi_f0\([^)]*\) \{\n", source)
    end = source.index("\n  return 0;\n", head.end())
    return [ln for ln in source[head.end():end].split("\n") if ln.strip() and "casadi_real " not in ln]


def _defs_before_uses(statements):
    seen = set()
    for ln in statements:
        lhs, _, rhs = ln.partition("=")
        uses = re.findall(r"\ba\d+\b", rhs)
        if not all(u in seen for u in uses):
            return False
        seen.update(re.findall(r"^\s+(a\d+)$", lhs))
    return True


def _step_source(name, vehicle):
    params = vehicles.params(vehicle)
    f, _, _ = codegen.controller_function(controllers.get(name, vehicle=vehicle), params=params,
                                          h=1e-3 if vehicle == "paper" else 2e-3,
                                          moments=vehicles.default_moments(vehicle))
    cg = ca.CodeGenerator("s.c")
    cg.add(f)
    return cg.dump()


@pytest.mark.parametrize("name,vehicle", [("afotismc", "crazyflie"), ("fogsmc", "paper")])
def test_scheduled_step_permutes_the_statements_and_lowers_the_live_values(name, vehicle):
    """Every statement kept once, each after the statements it reads, the check output still last, and the
    live values beyond an M4F's 32 float registers (summed over the statements) at most half of CasADi's
    order's, the peak lower too (measured for the Crazyflie's AFOTISMC: peak 78 → 50, excess 16,954 → 683)."""
    src = _step_source(name, vehicle)
    before, after = _body(src), _body(csource.scheduled(src, last_output=2))
    assert sorted(before) == sorted(after) and before != after
    assert _defs_before_uses(before) and _defs_before_uses(after)
    assert "res[2][0]=" in after[-1]
    live0, live1 = np.array(csource.live_values(before)), np.array(csource.live_values(after))
    excess = lambda live: np.maximum(live - 32, 0).sum()
    assert excess(live1) <= 0.5 * excess(live0) and live1.max() < live0.max()


def test_scheduling_ends_one_chain_before_starting_the_next():
    """Two independent chains that CasADi's order interleaves: the schedule finishes one first, so at most
    two values are live (four in the interleaved order), and the stores follow what they store."""
    lines = ["  a0=arg[0][0];", "  a1=arg[0][1];", "  a2=(a0*a0);", "  a3=(a1*a1);", "  a4=(a2+a0);",
             "  a5=(a3+a1);", "  a6=(a4*a2);", "  a7=(a5*a3);", "  res[0][0]=a6;", "  res[0][1]=a7;"]
    src = "static int casadi_f0(const casadi_real** arg, casadi_real** res) {\n" + "\n".join(lines) + \
        "\n  return 0;\n}\n"
    out = _body(csource.scheduled(src))
    assert max(csource.live_values(lines)) == 4 and max(csource.live_values(out)) == 2
    assert out.index("  res[0][0]=a6;") < out.index("  a1=arg[0][1];")


def test_scheduling_refuses_code_that_reuses_a_variable():
    src = "static int casadi_f0(const casadi_real** arg, casadi_real** res) {\n  a0=arg[0][0];\n  a0=(a0*a0);\n" \
          "  res[0][0]=a0;\n  return 0;\n}\n"
    with pytest.raises(ValueError, match="a0 is assigned twice"):
        csource.scheduled(src)


def test_scheduled_rollout_step_equals_the_vm_on_random_inputs(tmp_path, monkeypatch):
    """The compiled, scheduled closed-loop step against CasADi's VM on random inputs, bit for bit (the
    full-flight comparison is in simulate_test)."""
    from afotis_casadi.model import references
    from afotis_casadi.sim import compiled, simulate
    if compiled.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("AFOTIS_CACHE_DIR", str(tmp_path))
    sim = simulate.Simulator(controllers.get("fotismc"), references.r155(), jit=True)
    step = sim._step_hoisted
    roll = compiled.Rollout(step)
    rng = np.random.default_rng(1)
    n = 50
    x0 = sim.initial_state(None) + 0.05 * rng.standard_normal(step.nnz_in(0))
    t = np.arange(n) * sim.h
    ref = 0.3 * rng.standard_normal((n, step.nnz_in(2)))
    exo = 0.1 * rng.standard_normal((n, step.nnz_in(3)))
    consts = [np.ascontiguousarray(np.asarray(v, float).ravel()) for v in
              (sim.params.vector(), sim.params.vector(), sim.controller.gain_vector(None, period=sim.h))]
    consts.append(np.ascontiguousarray(np.asarray(sim._theta(*consts), float).ravel()))
    X, Y = np.empty((n + 1, x0.size)), np.empty((n, step.nnz_out(1)))
    x_last = np.empty(x0.size)
    bad = roll.run(n, 0, x0, t, ref, exo, consts, 1, np.zeros(0, np.int64), X, Y, np.empty((0, n)), x_last)
    assert bad is None
    x = x0
    for k in range(n):
        xn, y = (np.asarray(v).ravel() for v in step(x, t[k], ref[k], exo[k], *consts))
        assert np.array_equal(X[k], x) and np.array_equal(Y[k], y)
        x = xn
    assert np.array_equal(x_last, x)


def _compile_and_call(tmp_path, source, fname, n_in, n_out):
    import ctypes
    import subprocess
    (tmp_path / "f.c").write_text(source)
    so = tmp_path / "f.so"
    subprocess.run(["gcc", "-O2", "-ffp-contract=off", "-shared", "-fPIC", "-o", str(so), str(tmp_path / "f.c"),
                    "-lm"], check=True)
    fn = getattr(ctypes.CDLL(str(so)), fname)
    dp = ctypes.POINTER(ctypes.c_double)

    def call(*xs):
        ins = [ctypes.c_double(x) for x in xs]
        outs = [ctypes.c_double() for _ in range(n_out)]
        arg = (dp * (n_in + 1))(*[ctypes.cast(ctypes.pointer(v), dp) for v in ins])
        res = (dp * (n_out + 1))(*[ctypes.cast(ctypes.pointer(v), dp) for v in outs])
        assert fn(arg, res, None, None, 0) == 0
        return [v.value for v in outs]
    return call


def test_fused_selects_keep_every_value_and_the_sign_of_zero(tmp_path):
    """``if_else`` as one conditional: the same numbers as CasADi's VM bit for bit, -0 branches included
    (the VM's sum turns -0 into +0), NaN conditions too; a comparison read elsewhere stays a variable."""
    import shutil
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    c = x < y
    out1 = ca.if_else(c, -(x * y), y - x)                 # -0 at x = 0 < y
    out2 = ca.if_else(ca.fabs(x) < 1, x ** 3, ca.sign(x))
    out3 = ca.if_else(c, x, y) + c                        # c read elsewhere: kept as a variable
    f = ca.Function("f", [x, y], [out1, out2, out3], {"live_variables": False})
    cg = ca.CodeGenerator("f.c")
    cg.add(f)
    src = cg.dump()
    fused = csource.fused_selects(src)
    assert fused.count("+0:") == 3 and "?a" in fused and "(!" not in fused
    call = _compile_and_call(tmp_path, csource.drop_null_checks(fused), "f", 2, 3)
    bits = lambda v: np.float64(v).view(np.uint64)
    for xv, yv in [(-2.0, 1.0), (3.0, -1.0), (0.5, 0.5), (-0.0, 0.0), (np.nan, 1.0), (0.2, np.nan), (-0.3, 5.0),
                   (0.0, 1.0)]:
        got, want = call(xv, yv), [float(v) for v in f(xv, yv)]
        assert [bits(g) for g in got] == [bits(w) for w in want], (xv, yv, got, want)


def test_compiled_loop_holds_no_fused_multiply_add(tmp_path, monkeypatch):
    """-march=native less every FMA (toolchain.target_flags): no FMA instruction in the compiled closed loop on
    this machine (GCC 12's SLP vectorizer emitted a vfmsubadd for the scheduled AFOTISMC step despite
    -ffp-contract=off, one ulp off the VM; toolchain_test checks the other targets without running them)."""
    import platform
    import shutil
    import subprocess

    from afotis_casadi.model import references
    from afotis_casadi.sim import compiled, simulate
    if platform.machine() not in ("x86_64", "AMD64") or not shutil.which("objdump") or compiled.compiler() is None:
        pytest.skip("an x86 check (objdump and a C compiler)")
    monkeypatch.setenv("AFOTIS_CACHE_DIR", str(tmp_path))
    sim = simulate.Simulator(controllers.get("afotismc"), references.r155(), jit=True)
    asm = subprocess.run(["objdump", "-d", str(sim.compiled().library)], capture_output=True, text=True).stdout
    assert "afotis_rollout" in asm and not re.search(r"\bvfn?m(add|sub)", asm)
