"""Per-step cost of the realistic loop (derivations/01) against derivations/01's ideal one, measured in the same run.

Rows (AFOTISMC, R155, 155,000 steps at 1 ms, CasADi VM and JIT): the paper's vehicle as before (the
baseline), the Crazyflie with its motor model (rotor speeds as states, x mixing), and the full S5 loop
(motors + 500 Hz zero-order hold + one period of delay + sensor noise). ``vs ideal`` is the ratio of the
row's wall time to the baseline's in the same mode; rows whose flight diverged say so (their wall is that of
a shorter run). Each vehicle flies its own shipped AFOTISMC set.

``--baseline DIR`` also times the ideal S1 row with another checkout of the package (e.g. a ``git worktree``
of the commit before the vehicle models), interleaved with this one, to check the default scenarios did not
get slower. Run: ``python bench/bench_vehicles.py [--repeat N] [--baseline DIR]``.
"""
import argparse
import os
import platform
import statistics
import subprocess
import sys
import time

from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios, vehicles
from afotis_casadi.model.loop import IDEAL
from afotis_casadi.sim import simulate


def bench(label, vehicle, loop, scenario, jit, repeat, controller="afotismc"):
    t0 = time.perf_counter()
    sim = simulate.Simulator(controllers.get(controller, vehicle=vehicle), references.r155(),
                             params=vehicles.params(vehicle), loop=loop, jit=jit)
    sim.rollout(sim.chunk)
    build = time.perf_counter() - t0
    dist = scenarios.get(scenario).with_seed(0)
    times, diverged = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        try:
            sim.run(disturbances=dist)
        except simulate.SimulationDiverged as exc:
            diverged = f"diverged at {exc.t:.1f} s"
        times.append(time.perf_counter() - t0)
    instr = None if jit else sim._step_hoisted.n_instructions()
    return dict(label=label, mode="jit" if jit else "vm", build=build, instr=instr, wall=statistics.median(times),
                diverged=diverged)


_BASELINE = """
import statistics, sys, time
from afotis_casadi import controllers, references, scenarios, simulate
sim = simulate.Simulator(controllers.get("afotismc"), references.r155(), jit={jit})
sim.run(duration=1.0, disturbances=scenarios.get("S1").with_seed(0))
t = []
for _ in range({repeat}):
    t0 = time.perf_counter(); sim.run(disturbances=scenarios.get("S1").with_seed(0)); t.append(time.perf_counter() - t0)
print(sim._step_hoisted.n_instructions() if not {jit} else 0, statistics.median(t))
"""


def baseline_pair(path, jit, repeat):
    """Median S1 wall of the ideal loop with the package at ``path`` and with this one, run alternately."""
    out = {}
    for label, where in (("baseline", path), ("this", os.path.dirname(os.path.dirname(os.path.abspath(__file__))))):
        env = dict(os.environ, PYTHONPATH=where)
        p = subprocess.run([sys.executable, "-c", _BASELINE.format(jit=jit, repeat=repeat)], capture_output=True,
                           text=True, env=env, cwd=where)
        instr, wall = p.stdout.strip().splitlines()[-1].split()
        out[label], out[label + "_instr"] = float(wall), int(instr)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", help="another checkout of the package to time the ideal S1 loop against")
    a = ap.parse_args()
    s5 = scenarios.get("S5").loop
    cases = [("ideal (paper, S1)", "paper", IDEAL, "S1"), ("motors (hummingbird, S1)", "hummingbird", IDEAL, "S1"),
             ("S5 loop (paper)", "paper", s5, "S5"), ("motors + S5 loop (hummingbird)", "hummingbird", s5, "S5")]
    rows = [bench(*c, jit=jit, repeat=a.repeat) for jit in (False, True) for c in cases]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}; AFOTISMC (each vehicle's shipped set), R155, 155,000 steps")
    print(f"{'loop':<32} {'mode':<4} {'build s':>8} {'instr/step':>10} {'wall s':>8} {'µs/step':>8} {'vs ideal':>8}")
    base = {r["mode"]: r["wall"] for r in rows if r["label"].startswith("ideal")}
    for r in rows:
        us = r["wall"] / 155000 * 1e6
        print(f"{r['label']:<32} {r['mode']:<4} {r['build']:8.3f} {str(r['instr'] or '-'):>10} {r['wall']:8.3f} "
              f"{us:8.2f} {r['wall'] / base[r['mode']]:8.2f}" + (f"  ({r['diverged']})" if r["diverged"] else ""))
    if a.baseline:
        print("\nideal S1 AFOTISMC, this checkout vs --baseline (median wall, alternating processes):")
        for jit in (False, True):
            b = baseline_pair(a.baseline, jit, a.repeat)
            instr = "" if jit else f" (instructions/step {b['baseline_instr']} vs {b['this_instr']})"
            print(f"  {'jit' if jit else 'vm ':<4} baseline {b['baseline']:.3f} s, this {b['this']:.3f} s, "
                  f"ratio {b['this'] / b['baseline']:.3f}{instr}")


if __name__ == "__main__":
    main()
