"""The compiled loops keep CasADi's numbers on every target: no fused or reassociated arithmetic in what the
compiler emits for x86-64-v2…v4, Zen 4, Sapphire Rapids and aarch64 (compile only, so the CI machine's own CPU
does not matter), the aarch64 build's numbers under qemu-user and a Clang build's natively bit for bit the
VM's, and a cache key that tells compilers and targets apart."""
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from afotis_casadi import codegen
from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios, vehicles
from afotis_casadi.sim import compiled, simulate, toolchain
from afotis_casadi.tuning.cost import RolloutCost

DATA = Path(__file__).parent / "data"
#: Clang, newest first (znver4 needs Clang ≥ 16; GCC 12 does not know it)
CLANG = next((c for c in ("clang", "clang-19", "clang-18", "clang-17", "clang-16", "clang-15", "clang-14")
              if shutil.which(c)), None)
GCC = shutil.which("gcc") and "gcc"
X86 = toolchain.family(toolchain.machine(GCC or CLANG or "cc")) == "x86"
A64_GCC = shutil.which("aarch64-linux-gnu-gcc") and "aarch64-linux-gnu-gcc"
QEMU = shutil.which("qemu-aarch64")
X86_TARGETS = ["x86-64-v2", "x86-64-v3", "x86-64-v4", "znver4", "sapphirerapids"]
A64_TARGETS = ["armv8-a", "armv8.2-a+fp16", "armv8.4-a+sve", "armv9-a"]


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """The C the package compiles or generates, written to files: the S1 AFOTISMC loop (the one GCC fused on
    AVX-512), a Crazyflie S5 loop (motors, delay, noise, body moments), the S1 adjoint's sweeps, and the
    generated controllers' C (AFOTISMC for the paper's vehicle in double, the Crazyflie's in float)."""
    root = tmp_path_factory.mktemp("src")
    cache = root / "cache"
    old = os.environ.get("AFOTIS_CACHE_DIR")
    os.environ["AFOTIS_CACHE_DIR"] = str(cache)
    try:
        s1 = simulate.Simulator(controllers.get("afotismc"), references.r155(), jit=True)
        cf = simulate.Simulator.for_scenario(controllers.get("fotismc", vehicle="crazyflie"), scenarios.get("S5"),
                                             params=vehicles.params("crazyflie"), jit=True)
        texts = {"s1_loop": s1.compiled().c_text(), "s5_loop": cf.compiled().c_text(),
                 "s1_adjoint": RolloutCost(s1, 0.5, jit=True).compiled.adjoint.c_text()}
    finally:
        if old is None:
            os.environ.pop("AFOTIS_CACHE_DIR")
        else:
            os.environ["AFOTIS_CACHE_DIR"] = old
    files = {}
    for name, text in texts.items():
        files[name] = root / f"{name}.c"
        files[name].write_text(text)
    for name, vehicle, real in (("afotismc", "paper", "double"), ("afotismc", "crazyflie", "float")):
        folder = codegen.generate(controllers.get(name, vehicle=vehicle), root / f"gen_{vehicle}_{real}", real=real,
                                  params=vehicles.params(vehicle), moments=vehicles.default_moments(vehicle),
                                  h=1e-3 if vehicle == "paper" else 2e-3)
        for f in ("afotis_ctrl.c", "afotis_ctrl_casadi.c"):
            files[f"gen_{vehicle}_{real}/{f}"] = folder / f
    return files


def _inspect(cc, target, files, tmp_path, opt="-O3"):
    """Compile every file to assembly with the loop's flags for ``target``; (fused instructions, value-changing
    semantics) found, per file."""
    flags = (opt, *toolchain.VALUE_SAFE, *target)
    found = {}
    for name, src in files.items():
        asm = tmp_path / (name.replace("/", "_") + ".s")
        inc = ["-I", str(src.parent), *toolchain.OPAQUE_FMA]  # the float C's explicit fmaf are not the compiler's
        p = subprocess.run([*toolchain._argv(cc), *flags, *inc, "-S", "-o", str(asm), str(src)], capture_output=True,
                           text=True, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        fused = toolchain.fused_instructions(asm.read_text(), toolchain.machine(cc))
        semantics = toolchain.value_changing_semantics(cc, (*flags, *inc), src)
        if fused or semantics:
            found[name] = (fused[:3], semantics)
    return found


def _compilers():
    return [c for c in (GCC, CLANG) if c]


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


def _a64_compilers():
    out = [A64_GCC] if A64_GCC else []
    if CLANG and A64_GCC:  # Clang cross-compiles with the GNU cross toolchain's headers
        out.append((CLANG, "--target=aarch64-linux-gnu"))
    return out


@pytest.mark.skipif(not _a64_compilers(), reason="needs gcc-aarch64-linux-gnu (.ci/run installs it)")
@pytest.mark.parametrize("march", A64_TARGETS)
def test_aarch64_targets_emit_no_fused_arithmetic(sources, tmp_path, march):
    """aarch64 has FMA in its base ISA: -ffp-contract=off alone must keep fmadd/fmla/fcmla out, for base
    Armv8, Armv8.2 with half precision, SVE and Armv9, with the cross GCC and Clang."""
    for cc in _a64_compilers():
        target = toolchain.target_flags(cc, march)
        assert target == (f"-march={march}",), (cc, target)
        assert _inspect(cc, target, sources, tmp_path) == {}, (cc, march)


def _record_rollout(monkeypatch):
    calls = []
    original = compiled.Rollout.run

    def spy(self, n, k0, x0, t, ref, exo, consts, every, cols, X_kept, Y_kept, Y_cols, x_last):
        bad = original(self, n, k0, x0, t, ref, exo, consts, every, cols, X_kept, Y_kept, Y_cols, x_last)
        calls.append(dict(n=n, x0=x0.copy(), t=t.copy(), ref=ref.copy(), exo=exo.copy(),
                          consts=[c.copy() for c in consts], X=X_kept[:n].copy(), Y=Y_kept[:n].copy(),
                          last=x_last.copy(), bad=bad, tilt=self._tilt_limit))
        return bad

    monkeypatch.setattr(compiled.Rollout, "run", spy)
    return calls


def _write_inputs(path, c):
    nx, nr, ne = c["x0"].size, c["ref"].shape[1], c["exo"].shape[1] if c["exo"].ndim == 2 else 0
    ny = c["Y"].shape[1]
    with open(path, "wb") as f:
        np.array([c["n"], nx, ny, nr, ne, len(c["consts"])], dtype=np.int64).tofile(f)
        np.array([c["tilt"]]).tofile(f)
        for a in (c["x0"], c["t"], c["ref"], c["exo"]):
            np.ascontiguousarray(a, dtype=float).tofile(f)
        for k in c["consts"]:
            np.array([k.size], dtype=np.int64).tofile(f)
            k.astype(float).tofile(f)
    return nx, ny


LOOPS = [("afotismc-S1", lambda: simulate.Simulator(controllers.get("afotismc"), references.r155(), jit=True,
                                                    chunk=20000), scenarios.get("S1"), 20.0),
         ("fotismc-crazyflie-S5", lambda: simulate.Simulator.for_scenario(
             controllers.get("fotismc", vehicle="crazyflie"), scenarios.get("S5"), params=vehicles.params("crazyflie"),
             jit=True, chunk=20000), scenarios.get("S5"), 10.0)]


@pytest.mark.skipif(not (A64_GCC and QEMU), reason="needs gcc-aarch64-linux-gnu and qemu-user (.ci/run installs them)")
@pytest.mark.parametrize("case", LOOPS, ids=[c[0] for c in LOOPS])
def test_aarch64_loop_under_qemu_equals_the_native_loop_bit_for_bit(case, tmp_path, monkeypatch):
    """The loop's C cross-compiled for aarch64 (-march=armv8.2-a, where FMA is an instruction like any other)
    with the loop's flags and run under qemu-user gives every state, record row and final state of the native
    compiled loop bit for bit (which equals the VM: simulate_test)."""
    _, make, scen, T = case
    monkeypatch.setenv("AFOTIS_CACHE_DIR", str(tmp_path / "cache"))
    calls = _record_rollout(monkeypatch)
    sim = make()
    sim.run(duration=T, disturbances=scen.with_seed(3))
    assert len(calls) == 1 and calls[0]["bad"] is None
    c = calls[0]
    src = tmp_path / "loop.c"
    src.write_text(sim.compiled().c_text())
    exe = tmp_path / "loop_a64"
    flags = ["-O3", *toolchain.VALUE_SAFE, *toolchain.target_flags(A64_GCC, "armv8.2-a")]
    subprocess.run([A64_GCC, *flags, "-static", "-o", str(exe), str(src), str(DATA / "rollout_main.c"), "-lm"],
                   check=True, capture_output=True, timeout=300)
    nx, ny = _write_inputs(tmp_path / "in.bin", c)
    p = subprocess.run([QEMU, str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    raw = np.fromfile(tmp_path / "out.bin", dtype=np.int64, count=2)
    out = np.fromfile(tmp_path / "out.bin", dtype=np.float64, offset=16)
    n = c["n"]
    last, X, Y = out[:nx], out[nx:nx + n * nx].reshape(n, nx), out[nx + n * nx:].reshape(n, ny)
    assert raw.tolist() == [0, -1]
    bits = lambda a: np.ascontiguousarray(a).view(np.uint64)
    assert np.array_equal(bits(X), bits(c["X"])) and np.array_equal(bits(Y), bits(c["Y"]))
    assert np.array_equal(bits(last), bits(c["last"]))


@pytest.mark.skipif(not (A64_GCC and QEMU and shutil.which("make")), reason="needs gcc-aarch64-linux-gnu, qemu-user, make")
def test_generated_controller_on_aarch64_equals_casadi_bit_for_bit(tmp_path):
    """The generated double controller built by its own Makefile for aarch64 (CFLAGS replaced: FPFLAGS still
    applies) and run under qemu-user replays a recorded S1 flight with CasADi's commands bit for bit."""
    ctrl = controllers.get("afotismc")
    folder = codegen.generate(ctrl, tmp_path / "gen", real="double")
    codegen.build(folder, "all", cc=A64_GCC, cflags="-O2 -march=armv8.2-a -static")
    sim = simulate.Simulator(ctrl, references.r155())
    r = sim.run(duration=8.0, disturbances=scenarios.get("S1").with_seed(1))
    refs = sim.reference_samples(r.t.size)
    rows = np.hstack([r.x[:r.t.size], refs])
    np.savetxt(tmp_path / "in.csv", rows, delimiter=",", fmt="%.17g")
    p = subprocess.run([QEMU, str(folder / "afotis_demo"), str(tmp_path / "in.csv"), str(tmp_path / "out.csv")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    got = np.loadtxt(tmp_path / "out.csv", delimiter=",", skiprows=1)
    twin = codegen.CasadiController(ctrl)
    want = np.array([[*twin.step(x, ref)[0], 0] for x, ref in zip(r.x[:r.t.size], refs)])
    assert got.shape == want.shape and np.array_equal(got, want)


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
