"""Per-step cost of each fractional-operator realisation (CasADi VM), vs N and vs L.

Run: ``python bench/bench_fractional.py [--steps 20000]``. Each realisation is rolled out with
``mapaccum`` over ``--steps`` steps; the table gives ns per step, states and instructions, and the ratio to
the cheapest realisation measured in the same run.
"""
import argparse
import statistics
import time

import numpy as np

from afotis_casadi.operators import fractional as F


def per_step(op, steps, repeat=5):
    roll = op.function().mapaccum(steps)
    u = np.sin(np.arange(steps) * 1e-3)[None, :]
    x0 = op.initial_state()
    roll(x0, u)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        roll(x0, u)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / steps * 1e9, op.function().n_instructions()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    a = ap.parse_args()
    cases = [(f"oustaloup N={N}", F.operator(0.5, "oustaloup", 1e-3, N=N)) for N in (1, 2, 4, 6)]
    cases += [(f"refined N={N}", F.operator(0.5, "refined", 1e-3, N=N)) for N in (1, 2, 4, 6)]
    cases += [("refined I^0.5 N=2", F.operator(-0.5, "refined", 1e-3, N=2))]
    cases += [(f"GL L={L}", F.operator(0.5, "gl", 1e-3, memory=L)) for L in (10, 100, 1000, 5000)]
    rows = [(name, op.n_state) + per_step(op, a.steps) for name, op in cases]
    base = min(r[2] for r in rows)
    print(f"{'realisation':<20} {'states':>6} {'instr':>7} {'ns/step':>9} {'× fastest':>9}")
    for name, ns, cost, instr in rows:
        print(f"{name:<20} {ns:6d} {instr:7d} {cost:9.1f} {cost / base:9.1f}")


if __name__ == "__main__":
    main()
