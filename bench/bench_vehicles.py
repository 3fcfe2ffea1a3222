"""Per-step cost of the realistic loop (SPEC §11) against SPEC §1's ideal one, measured in the same run.

Rows (AFOTISMC, R155, 155,000 steps at 1 ms, CasADi VM and JIT): the paper's vehicle as before (the
baseline), the Crazyflie with its motor model (rotor speeds as states, x mixing), and the full S5 loop
(motors + 500 Hz zero-order hold + one period of delay + sensor noise). ``vs ideal`` is the ratio of the
row's wall time to the baseline's in the same mode. Run: ``python bench/bench_vehicles.py [--repeat N]``.
"""
import argparse
import os
import platform
import statistics
import time

from afotis_casadi import controllers, references, scenarios, simulate, vehicles
from afotis_casadi.loop import IDEAL


def bench(label, vehicle, loop, scenario, jit, repeat, controller="afotismc"):
    t0 = time.perf_counter()
    sim = simulate.Simulator(controllers.get(controller, tuned="hand"), references.r155(),
                             params=vehicles.params(vehicle), loop=loop, jit=jit)
    sim.rollout(sim.chunk)
    build = time.perf_counter() - t0
    dist = scenarios.get(scenario).with_seed(0)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        try:
            res = sim.run(disturbances=dist)
            steps = res.t.size
        except Exception:  # a diverging flight still costs its steps; time only completed runs
            steps = None
        times.append(time.perf_counter() - t0)
    instr = None if jit else sim._step_hoisted.n_instructions()
    return dict(label=label, mode="jit" if jit else "vm", build=build, instr=instr, wall=statistics.median(times),
                steps=steps)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    s5 = scenarios.get("S5").loop
    cases = [("ideal (paper, S1)", "paper", IDEAL, "S1"), ("motors (hummingbird, S1)", "hummingbird", IDEAL, "S1"),
             ("S5 loop (paper)", "paper", s5, "S5"), ("motors + S5 loop (hummingbird)", "hummingbird", s5, "S5")]
    rows = [bench(*c, jit=jit, repeat=a.repeat) for jit in (False, True) for c in cases]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}; AFOTISMC (hand-set gains), R155, 155,000 steps")
    print(f"{'loop':<32} {'mode':<4} {'build s':>8} {'instr/step':>10} {'wall s':>8} {'µs/step':>8} {'vs ideal':>8}")
    base = {r["mode"]: r["wall"] for r in rows if r["label"].startswith("ideal")}
    for r in rows:
        us = r["wall"] / 155000 * 1e6
        print(f"{r['label']:<32} {r['mode']:<4} {r['build']:8.3f} {str(r['instr'] or '-'):>10} {r['wall']:8.3f} "
              f"{us:8.2f} {r['wall'] / base[r['mode']]:8.2f}")


if __name__ == "__main__":
    main()
