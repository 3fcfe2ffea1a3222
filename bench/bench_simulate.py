"""Closed-loop simulation speed: graph build time and simulated steps per second of S1 (SPEC §7).

Run: ``python bench/bench_simulate.py [--repeat N] [--controllers smc,smc-sat]``. Prints a table; the
target of issue 2 is the 155,000-step S1 run in ≤ 1 s wall after the build.
"""
import argparse
import platform
import statistics
import time

from afotis_casadi import controllers, references, scenarios, simulate


def bench(name, jit, repeat):
    t0 = time.perf_counter()
    sim = simulate.Simulator(controllers.get(name), references.r155(), jit=jit)
    sim.rollout(sim.chunk)  # the mapaccum graph is part of the build
    build = time.perf_counter() - t0
    dist = scenarios.get("S1").with_seed(0)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = sim.run(disturbances=dist)
        times.append(time.perf_counter() - t0)
    wall = statistics.median(times)
    return dict(controller=name, mode="jit" if jit else "vm", build=build, instr=sim.step.n_instructions()
                if not jit else None, wall=wall, steps=res.t.size)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--controllers", default="smc,smc-sat")
    ap.add_argument("--no-jit", action="store_true")
    a = ap.parse_args()
    rows = []
    for name in a.controllers.split(","):
        for jit in ([False] if a.no_jit else [False, True]):
            rows.append(bench(name, jit, a.repeat))
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    print(f"{'controller':<10} {'mode':<4} {'build s':>8} {'instr/step':>10} {'S1 wall s':>10} {'steps/s':>12} "
          f"{'µs/step':>8} {'vs VM':>6}")
    base = {r["controller"]: r["wall"] for r in rows if r["mode"] == "vm"}
    for r in rows:
        print(f"{r['controller']:<10} {r['mode']:<4} {r['build']:8.3f} {str(r['instr'] or '-'):>10} {r['wall']:10.3f} "
              f"{r['steps'] / r['wall']:12.0f} {r['wall'] / r['steps'] * 1e6:8.2f} "
              f"{base[r['controller']] / r['wall']:6.2f}")


if __name__ == "__main__":
    main()
