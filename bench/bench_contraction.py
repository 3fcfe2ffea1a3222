"""What fused multiply-adds change: the generated controllers built with and without contraction, per target.

Run: ``python bench/bench_contraction.py [--controllers smc,fogsmc,fotismc,afotismc] [--steps 30000]``. Each
controller is generated in double and built by its own Makefile with several compilers and flags: the
Makefile's (``FPFLAGS = -ffp-contract=off``) and, on targets with FMA, the same with ``-ffp-contract=fast``
(GNU C's default) or ``on`` (Clang's), for this machine (x86-64-v3 level) and, where the aarch64 cross
compiler and qemu-user are installed, for aarch64. Each build replays the states and references of the
controller's own S1 flight (the first ``--steps`` steps) and is compared with CasADi evaluating the same
Function: the steps whose four commands are not bit for bit CasADi's, and the largest difference relative to
each command's limit. The float build on a Cortex-M4F (``vfma``) is measured by ``bench_m4f.py --contract``.
"""
import argparse
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from afotis_casadi import codegen
from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios
from afotis_casadi.model.params import NOMINAL
from afotis_casadi.sim import simulate, toolchain


def builds():
    """(label, cc, CFLAGS, FPFLAGS, runner) for every build this machine can make and run."""
    out = []
    clang = next((c for c in ("clang", "clang-19", "clang-18", "clang-17", "clang-16") if shutil.which(c)), None)
    native = "-O2 -march=x86-64-v3"
    for cc in ("gcc", clang):
        if cc:
            out += [(f"{cc} x86-64-v3, FPFLAGS kept", cc, native, None, None),
                    (f"{cc} x86-64-v3, -ffp-contract=on", cc, native, "-ffp-contract=on", None),
                    (f"{cc} x86-64-v3, -ffp-contract=fast", cc, native, "-ffp-contract=fast", None)]
    a64, qemu = shutil.which("aarch64-linux-gnu-gcc"), shutil.which("qemu-aarch64")
    if a64 and qemu:
        flags = "-O2 -march=armv8.2-a -static"
        out += [("aarch64 gcc, FPFLAGS kept (qemu)", a64, flags, None, qemu),
                ("aarch64 gcc, -ffp-contract=fast (qemu)", a64, flags, "-ffp-contract=fast", qemu)]
    return out


def replay(folder, runner, states, refs, tmp):
    """Commands of a built folder over the rows: through ctypes natively, through the demo under qemu."""
    if runner is None:
        ctrl = codegen.CompiledController(folder)
        return np.array([ctrl.step(x, r)[0] for x, r in zip(states, refs)])
    np.savetxt(tmp / "in.csv", np.hstack([states, refs]), delimiter=",", fmt="%.17g")
    subprocess.run([runner, str(folder / "afotis_demo"), str(tmp / "in.csv"), str(tmp / "out.csv")], check=True,
                   capture_output=True)
    return np.loadtxt(tmp / "out.csv", delimiter=",", skiprows=1)[:, :4]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default="smc,fogsmc,fotismc,afotismc")
    ap.add_argument("--steps", type=int, default=30000)
    a = ap.parse_args()
    print(f"gcc: {toolchain.identity('gcc', ()).split(' | ')[1]}; {a.steps} S1 steps replayed; double; compared with "
          "CasADi's VM on the same Function")
    print(f"{'controller':<10} {'build':<42} {'fused instr.':>12} {'steps differing':>15} {'max |ΔU|/U_max':>15}")
    u_max = NOMINAL.u_max()
    for name in a.controllers.split(","):
        ctrl = controllers.get(name)
        sim = simulate.Simulator(ctrl, references.r155())
        r = sim.run(duration=a.steps * sim.h, disturbances=scenarios.get("S1").with_seed(1))
        states, refs = r.x[:a.steps], sim.reference_samples(r.t.size)[:a.steps]
        twin = codegen.CasadiController(ctrl)
        want = np.array([twin.step(x, ref)[0] for x, ref in zip(states, refs)])
        for label, cc, cflags, fp, runner in builds():
            with tempfile.TemporaryDirectory() as tmp:
                tmp = Path(tmp)
                folder = codegen.generate(ctrl, tmp / "gen", real="double")
                make = ["make", "-C", str(folder), "all", "shared", f"CC={cc}", f"CFLAGS={cflags}"]
                if runner is not None:
                    make.remove("shared")
                subprocess.run(make + ([f"FPFLAGS={fp}"] if fp else []), check=True, capture_output=True)
                asm = subprocess.run([cc, *cflags.replace("-static", "").split(), *(fp or "-ffp-contract=off").split(),
                                      *toolchain.OPAQUE_FMA, "-S", "-o", "-", str(folder / "afotis_ctrl_casadi.c")],
                                     capture_output=True, text=True).stdout
                fused = len(toolchain.fused_instructions(asm, toolchain.machine(cc)))
                got = replay(folder, runner, states, refs, tmp)
            differ = int(np.sum(np.any(got.view(np.uint64) != want.view(np.uint64), axis=1)))
            dmax = float(np.max(np.abs(got - want) / u_max))
            print(f"{name:<10} {label:<42} {fused:12d} {differ:15d} {dmax:15.2e}")


if __name__ == "__main__":
    main()
