"""Generated C controllers: ns per step (median), code size (.text) and memory, double and float.

Run: ``python bench/bench_codegen.py [--repeat 7]``. Each controller is generated, built at -O2 and run
over the 155,000 states of an S1 flight by ``afotis_ctrl_run`` (a C loop, no Python per step); the table
gives the median ns per step over repeats, ``.text`` bytes of the controller objects, ``sizeof(afotis_ctrl_t)``
and the ratio to the CasADi VM evaluating the same controller function. Target: AFOTISMC ≤ 1 µs per step.
"""
import argparse
import platform
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from afotis_casadi import codegen
from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import simulate


def text_bytes(folder):
    out = subprocess.run(["size", "-A", "afotis_ctrl.o", "afotis_ctrl_casadi.o"], cwd=folder, capture_output=True,
                         text=True).stdout
    return sum(int(line.split()[1]) for line in out.splitlines() if line.startswith(".text"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--controllers", default="smc,fogsmc,fotismc,afotismc")
    a = ap.parse_args()
    ref = references.r155()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.controllers.split(","):
            c = controllers.get(name)
            sim = simulate.Simulator(c, ref)
            r = sim.run(disturbances=scenarios.get("S1").with_seed(1))
            refs = sim.reference_samples(r.t.size)
            # CasADi VM on the same (baked) controller function, for the ratio
            f, mem0, _ = codegen.controller_function(c)
            vm = f.map(20000)
            vm(r.x[:20000].T, refs[:20000].T, mem0, r.t[:20000])
            t0 = time.perf_counter()
            vm(r.x[:20000].T, refs[:20000].T, mem0, r.t[:20000])  # same states, memory held: timing only
            vm_ns = (time.perf_counter() - t0) / 20000 * 1e9
            for real in ("double", "float"):
                folder = codegen.generate(c, Path(tmp) / f"{name}_{real}", real=real)
                codegen.build(folder, "all")
                codegen.build(folder, "shared")
                cc = codegen.CompiledController(folder)
                times = []
                for _ in range(a.repeat):
                    cc.init()
                    t0 = time.perf_counter()
                    _, bad = cc.run(r.x, refs)
                    times.append(time.perf_counter() - t0)
                ns = statistics.median(times) / r.t.size * 1e9
                rows.append((name, real, ns, text_bytes(folder), cc.lib.afotis_ctrl_size(), f.n_instructions(), vm_ns))
    print(f"machine: {platform.machine()}, gcc -O2, S1 states replayed ({155000} steps)")
    print(f"{'controller':<10} {'real':<6} {'ns/step':>8} {'.text B':>8} {'struct B':>9} {'ops':>6} {'VM ns':>7} {'× VM':>6}")
    for name, real, ns, txt, mem, ops, vm_ns in rows:
        print(f"{name:<10} {real:<6} {ns:8.0f} {txt:8d} {mem:9d} {ops:6d} {vm_ns:7.0f} {vm_ns / ns:6.1f}")


if __name__ == "__main__":
    main()
