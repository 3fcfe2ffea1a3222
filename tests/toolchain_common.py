"""What toolchain_test and toolchain_aarch64_test share: the compilers found, the sources they inspect (the
``sources`` fixture is in conftest), the inspection and the recorded rollout (not a test module)."""
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

from afotis_casadi import codegen
from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios, vehicles
from afotis_casadi.sim import compiled, simulate, toolchain
from afotis_casadi.tuning.cost import RolloutCost

DATA = Path(__file__).parent / "data"
#: Clang, newest first (znver4 needs Clang ≥ 16; GCC 12 does not know it)
CLANG = next((c for c in ("clang-19", "clang-18", "clang-17", "clang-16", "clang", "clang-15", "clang-14")
              if shutil.which(c)), None)
GCC = shutil.which("gcc") and "gcc"
X86 = toolchain.family(toolchain.machine(GCC or CLANG or "cc")) == "x86"
A64_GCC = shutil.which("aarch64-linux-gnu-gcc") and "aarch64-linux-gnu-gcc"
QEMU = shutil.which("qemu-aarch64")
X86_TARGETS = ["x86-64-v2", "x86-64-v3", "x86-64-v4", "znver4", "sapphirerapids"]


def write_sources(root):
    """The C the package compiles or generates, written to files: the S1 AFOTISMC loop (the one GCC fused on
    AVX-512), a Crazyflie S5 loop (motors, delay, noise, body moments), the S1 adjoint's sweeps, and the
    generated controllers' C (AFOTISMC for the paper's vehicle in double, the Crazyflie's in float)."""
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
