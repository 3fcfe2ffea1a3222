"""Closed-loop cost per step against the fractional operators' size (issue 16): AFOTISMC with Oustaloup
N = 1…6 (refined, 2N+1 sections per operator) and with Grünwald–Letnikov memory L = 100…10,000.

For each setting: states per step (plant + controller memory), CasADi instructions per step, µs per step
in the VM and compiled (``afotis_casadi.sim.compiled``; compile time from a cold cache), over a short R155 run.
Linear growth in N and L is what the realisations promise (each section or memory tap is a fixed number of
operations per channel); the last column is the µs per step divided by the states per step.

Run: ``python bench/bench_operator_cost.py [--duration 2] [--compile-gl-max 1000]`` (the C file of a GL
loop grows with L and gcc's time with it: 47 s at L = 1,000; larger L run in the VM only by default).
"""
import argparse
import os
import platform
import tempfile
import time

from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios
from afotis_casadi.operators.fractional import OperatorSettings
from afotis_casadi.sim import simulate


def measure(settings, duration, jit):
    ctrl = controllers.get("afotismc", settings)
    t0 = time.perf_counter()
    sim = simulate.Simulator(ctrl, references.r155(), jit=jit)
    if jit:
        sim.compiled()
    build = time.perf_counter() - t0
    dist = scenarios.get("S1").with_seed(0)
    sim.run(duration=duration, disturbances=dist)
    best = min((sim.run(duration=duration, disturbances=dist, record="metrics"), sim.timing["run_s"])[1]
               for _ in range(3))
    steps = int(round(duration / sim.h))
    return dict(states=sim.initial_state().size, instr=sim._step_hoisted.n_instructions(),
                us=best / steps * 1e6, build=build, compile=sim.timing["compile_s"] if jit else None)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--compile-gl-max", type=int, default=1000, help="compile GL loops up to this memory L")
    a = ap.parse_args()
    os.environ["AFOTIS_CACHE_DIR"] = tempfile.mkdtemp(prefix="afotis-bench-cache-")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"{a.duration:g} s of R155 per measurement (best of 3)")
    print(f"{'operators':<22} {'states':>7} {'instr':>8} {'VM µs':>9} {'C µs':>9} {'compile s':>9} "
          f"{'C ns/state':>10}")
    cases = [(f"refined N = {n}", OperatorSettings(N=n), True) for n in range(1, 7)]
    cases += [(f"GL L = {L}", OperatorSettings(method="gl", memory=L), L <= a.compile_gl_max)
              for L in (100, 300, 1000, 3000, 10000)]
    for label, settings, compile_ in cases:
        vm = measure(settings, a.duration, False)
        c = measure(settings, a.duration, True) if compile_ else None
        cu = f"{c['us']:9.2f} {c['compile']:9.2f} {c['us'] * 1e3 / vm['states']:10.2f}" if c else \
            f"{'-':>9} {'-':>9} {'-':>10}"
        print(f"{label:<22} {vm['states']:7d} {vm['instr']:8d} {vm['us']:9.2f} {cu}", flush=True)


if __name__ == "__main__":
    main()
