"""The compiled loops and the generated controller on aarch64, where FMA is in the base ISA: no fused
instruction in what the cross compilers emit, and the numbers under qemu-user bit for bit the native ones."""
import shutil
import subprocess

import numpy as np
import pytest
from toolchain_common import A64_GCC, CLANG, DATA, LOOPS, QEMU, _inspect, _record_rollout, _write_inputs

from afotis_casadi import codegen
from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import simulate, toolchain

A64_TARGETS = ["armv8-a", "armv8.2-a+fp16", "armv8.4-a+sve", "armv9-a"]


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
