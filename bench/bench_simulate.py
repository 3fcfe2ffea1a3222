"""Closed-loop simulation speed: graph size, build time and simulated steps per second of S1 (SPEC §7).

Run: ``python bench/bench_simulate.py [--repeat N] [--controllers smc,afotismc] [--no-jit]``. Prints a
table per controller, CasADi VM and JIT. Targets: SMC S1 (155,000 steps) ≤ 1 s, AFOTISMC ≤ 0.5 s wall
after the build. If rotorpy is installed (``pip install -e '.[bench]'``), its closed-loop simulation (SE3
controller, 1 ms steps) is timed in the same run and every row shows its speed-up over it.
"""
import argparse
import os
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
    instr = sim._step_hoisted.n_instructions() if not jit else None
    wall = statistics.median(times)
    return dict(controller=name, mode="jit" if jit else "vm", build=build, instr=instr, wall=wall, steps=res.t.size)


def bench_rotorpy(t_final=3.0):
    """µs per simulated step of rotorpy's Environment (Multirotor + SE3Control, 1 ms steps), or None."""
    try:
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.environments import Environment
        from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        return None
    import numpy as np
    env = Environment(vehicle=Multirotor(quad_params), controller=SE3Control(quad_params),
                      trajectory=ThreeDCircularTraj(), sim_rate=1000)
    env.vehicle.initial_state = {"x": np.array([0.5, 0, 0]), "v": np.zeros(3), "q": np.array([0, 0, 0, 1]),
                                 "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.ones(4) * 1788.53}
    t0 = time.perf_counter()
    res = env.run(t_final=t_final, use_mocap=False, terminate=False, plot=False, animate_bool=False, verbose=False)
    return (time.perf_counter() - t0) / len(res["time"]) * 1e6


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--controllers", default=",".join(controllers.REGISTRY))
    ap.add_argument("--no-jit", action="store_true")
    a = ap.parse_args()
    rows = []
    for name in a.controllers.split(","):
        for jit in ([False] if a.no_jit else [False, True]):
            rows.append(bench(name, jit, a.repeat))
    rotorpy_us = bench_rotorpy()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    print(f"{'controller':<10} {'mode':<4} {'build s':>8} {'instr/step':>10} {'S1 wall s':>10} {'steps/s':>12} "
          f"{'µs/step':>8} {'vs VM':>6} {'vs rotorpy':>10}")
    base = {r["controller"]: r["wall"] for r in rows if r["mode"] == "vm"}
    for r in rows:
        us = r["wall"] / r["steps"] * 1e6
        ratio = f"{rotorpy_us / us:10.0f}" if rotorpy_us else f"{'-':>10}"
        print(f"{r['controller']:<10} {r['mode']:<4} {r['build']:8.3f} {str(r['instr'] or '-'):>10} {r['wall']:10.3f} "
              f"{r['steps'] / r['wall']:12.0f} {us:8.2f} {base[r['controller']] / r['wall']:6.2f} {ratio}")
    if rotorpy_us:
        print(f"rotorpy (Multirotor + SE3Control, 1 ms steps, same run): {rotorpy_us:.1f} µs/step")
    else:
        print("rotorpy not installed: pip install -e '.[bench]' to compare")


if __name__ == "__main__":
    main()
