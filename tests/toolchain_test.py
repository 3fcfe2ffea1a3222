"""The compiled loops keep CasADi's numbers on every x86-64 target: no fused or reassociated arithmetic in
what the compiler emits for x86-64-v2…v4, Zen 4 and Sapphire Rapids (compile only, so the CI machine's own
CPU does not matter), AVX-512 builds that run here equal the VM, Clang builds bit for bit the VM's, and a
cache key that tells compilers and targets apart."""
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from toolchain_common import (
    CLANG,
    GCC,
    LOOPS,
    X86,
    X86_TARGETS,
    _compilers,
    _inspect,
)

from afotis_casadi import codegen
from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import toolchain


@pytest.mark.skipif(not X86 or not _compilers(), reason="an x86-64 compiler (gcc or clang)")
@pytest.mark.parametrize("march", X86_TARGETS)
def test_x86_targets_emit_no_fused_or_reassociated_arithmetic(sources, tmp_path, march):
    """For each x86-64 level and server CPU, with every compiler here that knows it: the loops' flags leave no
    fused multiply-add in the assembly and no value-changing optimisation allowed (GCC: its option state;
    Clang: the fast-math flags of the IR). znver4 needs Clang ≥ 16 (GCC 12 does not know it)."""
    ran = []
    for cc in _compilers():
        target = toolchain.target_flags(cc, march)
        if not target:
            continue
        assert target[0] == f"-march={march}" and set(toolchain.NO_FUSED_ISA["x86"]) <= set(target)
        assert _inspect(cc, target, sources, tmp_path) == {}, (cc, march)
        ran.append(cc)
    if not ran:
        pytest.skip(f"no compiler here takes -march={march}")


@pytest.mark.skipif(not X86 or not GCC, reason="an x86-64 gcc")
def test_the_inspection_sees_fusion_and_reassociation(tmp_path):
    """A negative control, independent of any compiler bug: contraction allowed on an FMA target gives fused
    instructions the inspection finds, and reassociation (fast-math) or contraction is reported."""
    src = tmp_path / "f.c"
    src.write_text("double f(double a, double b, double c) { return a * b + c; }\n")
    asm = subprocess.run(["gcc", "-O2", "-march=x86-64-v3", "-ffp-contract=fast", "-S", "-o", "-", str(src)],
                         capture_output=True, text=True).stdout
    assert toolchain.fused_instructions(asm, "x86_64-linux-gnu")
    assert "-fassociative-math" in toolchain.value_changing_semantics("gcc", ("-O2", "-ffast-math"))
    assert toolchain.value_changing_semantics("gcc", ("-O2",)) == ["-ffp-contract=fast"]  # GNU C's default
    assert toolchain.value_changing_semantics("gcc", ("-O2", *toolchain.VALUE_SAFE)) == []
    if CLANG:
        assert toolchain.value_changing_semantics(CLANG, ("-O2",), src) == ["llvm.fmuladd (contraction)"]
        fast = toolchain.value_changing_semantics(CLANG, ("-O2", "-ffast-math"), src)
        assert any(w in f for f in fast for w in ("fast", "reassoc")), fast
        assert toolchain.value_changing_semantics(CLANG, ("-O2", *toolchain.VALUE_SAFE), src) == []


@pytest.mark.skipif(CLANG is None, reason="needs clang (.ci/run installs it)")
def test_clang_builds_give_the_vm_numbers(tmp_path, monkeypatch):
    """With CC=clang: the compiled S1 and Crazyflie S5 loops equal CasADi's VM bit for bit, their libraries are
    other files than GCC's (the cache key holds the compiler), and the generated double controller built by
    its Makefile with Clang flies CasADi's commands bit for bit."""
    monkeypatch.setenv("AFOTIS_CACHE_DIR", str(tmp_path / "cache"))
    libs = {}
    for cc in [c for c in (GCC, CLANG) if c]:
        monkeypatch.setenv("CC", cc)
        for name, make, scen, T in LOOPS:
            vm = make()
            vm.jit = False
            fast = make()
            a, b = (s.run(duration=T / 2, disturbances=scen.with_seed(4)) for s in (vm, fast))
            assert fast.jit and np.array_equal(a.x, b.x) and np.array_equal(a.record, b.record), (cc, name)
            libs.setdefault(cc, set()).add(fast.compiled().library.name)
    if GCC:
        assert not libs[GCC] & libs[CLANG]
    ctrl = controllers.get("fogsmc")
    folder = codegen.generate(ctrl, tmp_path / "gen", real="double")
    codegen.build(folder, "shared", cc=CLANG, cflags="-O3 -march=native -fno-math-errno")
    from afotis_casadi.codegen import sil
    ref, dist = references.r155(), scenarios.get("S1").with_seed(1)
    fc = sil.closed_loop(codegen.CompiledController(folder), ref, dist, duration=10.0)
    fp = sil.closed_loop(codegen.CasadiController(ctrl), ref, dist, duration=10.0)
    assert np.array_equal(fc.inputs, fp.inputs) and np.array_equal(fc.states, fp.states)


def test_the_cache_key_holds_the_compiler_and_the_expanded_target(tmp_path, monkeypatch):
    """The identity differs between x86-64 levels (the expanded features, not only the flag's text would do
    that) and between compilers, does not depend on the working folder, and spells out what -march=native
    turns on."""
    cc = toolchain.compiler()
    if cc is None or not X86:
        pytest.skip("an x86-64 C compiler")
    base = ("-O3", *toolchain.VALUE_SAFE)
    v2, v3 = (toolchain.identity(cc, (*base, *toolchain.target_flags(cc, m))) for m in ("x86-64-v2", "x86-64-v3"))
    assert v2 != v3
    native = toolchain.identity(cc, (*base, *toolchain.target_flags(cc)))
    # what native stands for, named: GCC spells out the CPU and every feature, Clang the CPU and its features
    assert re.search(r"-march=(?!native)\S+ .*-m(no-)?avx2|-target-cpu \S+ .*-target-feature [+-]avx2", native)
    monkeypatch.chdir(tmp_path)
    toolchain._CACHE.clear()
    assert toolchain.identity(cc, (*base, *toolchain.target_flags(cc))) == native
    if CLANG and GCC:
        assert toolchain.identity(GCC, base) != toolchain.identity(CLANG, base)


_RUN_FOR_TARGET = """
import sys, numpy as np
from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import compiled, simulate, toolchain
flags = toolchain.target_flags(sys.argv[1], sys.argv[2])
compiled.toolchain.target_flags = lambda cc, march="native": flags
runs = [simulate.Simulator(controllers.get("afotismc"), references.r155(), jit=jit).run(
        duration=20.0, disturbances=scenarios.get("S1").with_seed(4)) for jit in (False, True)]
print("identical" if np.array_equal(runs[0].x, runs[1].x) and np.array_equal(runs[0].record, runs[1].record)
      else "differs")
"""


@pytest.mark.skipif(not X86 or not _compilers(), reason="an x86-64 compiler")
@pytest.mark.parametrize("march", ["x86-64-v4", "sapphirerapids", "znver4"])
def test_a_loop_built_for_an_avx512_cpu_equals_the_vm_where_it_runs(tmp_path, march):
    """The S1 AFOTISMC loop compiled for an AVX-512 CPU with the loops' flags holds no AVX-512 at all, so it
    runs on a machine without it as well (here, unless the CPU lacks another instruction the build uses: then
    the process dies of SIGILL and the case skips) and there gives the VM's numbers bit for bit: what an
    AVX-512 machine computes, checked on any machine."""
    ran = []
    for cc in _compilers():
        if not toolchain.target_flags(cc, march):
            continue
        env = {**os.environ, "AFOTIS_CACHE_DIR": str(tmp_path / "cache"), "CC": cc}
        p = subprocess.run([sys.executable, "-c", _RUN_FOR_TARGET, cc, march], capture_output=True, text=True,
                           env=env, timeout=300)
        if p.returncode == -4:  # SIGILL: this CPU lacks an instruction of that target
            continue
        assert p.returncode == 0, p.stderr[-2000:]
        assert p.stdout.split()[-1] == "identical", (cc, march)
        ran.append(cc)
    if not ran:
        pytest.skip(f"no compiler here builds -march={march} code this CPU runs")
