"""Closed-loop simulation speed: graph size, build time and simulated steps per second of S1 (derivations/09).

Run: ``python bench/bench_simulate.py [--repeat N] [--controllers smc,afotismc] [--no-jit]``. Prints a
table per controller: CasADi's VM, and the loop compiled with the C compiler (``afotis_casadi.sim.compiled``, the
CLI's default) with its compile time from a cold cache and the cached second start (a new Simulator in the
same process: code generation and hashing only). Targets (issue 16): S1 (155,000 steps) AFOTISMC ≤ 0.10 s,
SMC ≤ 0.05 s after the build. If rotorpy is installed (``pip install -e '.[bench]'``), its closed-loop simulation (SE3
controller, 1 ms steps) is timed in the same run and every row shows its speed-up over it. Last, what a user
gets: ``afotis simulate --scenario S1 --no-plots --json`` as whole fresh processes (``--fresh N``, default 5):
process wall, the ``run_s`` and ``build_s`` it reports, and its output's size; and the same command with its
figures (up to 3 processes).
"""
import argparse
import os
import platform
import statistics
import subprocess
import tempfile
import time

from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import simulate


def bench(name, jit, repeat):
    t0 = time.perf_counter()
    sim = simulate.Simulator(controllers.get(name), references.r155(), jit=jit)
    if jit:
        sim.compiled()
    else:
        sim.rollout(sim.chunk)  # the mapaccum graph is part of the VM's build
    build = time.perf_counter() - t0
    compile_s = sim.timing["compile_s"]
    dist = scenarios.get("S1").with_seed(0)
    sim.run(disturbances=dist)  # reference samples are cached per simulator after this
    times, lean = [], []
    for _ in range(repeat):  # interleaved, so both see the same machine
        res = sim.run(disturbances=dist)
        times.append(sim.timing["run_s"])
        sim.run(disturbances=dist, record="metrics")
        lean.append(sim.timing["run_s"])
    second = None
    if jit:
        again = simulate.Simulator(controllers.get(name), references.r155(), jit=True)
        again.compiled()
        second = again.timing["compile_s"]
    instr = sim._step_hoisted.n_instructions()
    return dict(controller=name, mode="C" if jit else "vm", build=build, instr=instr, wall=statistics.median(times), lean=statistics.median(lean), best=min(times),
                steps=res.t.size, compile=compile_s if jit else None, second=second)


def bench_fresh_processes(name, n=5, cache=None, plots=False):
    """What a user gets: ``afotis simulate --scenario S1 --no-plots --json`` (``plots``: with its five
    figures) as ``n`` whole fresh processes (the compile cache warmed by one run first): medians of the
    process wall time and of the ``run_s`` and ``build_s`` each reports, and the size of its default (light)
    ``timeseries.npz``."""
    import json
    import subprocess
    import sys
    env = {**os.environ, **({"AFOTIS_CACHE_DIR": cache} if cache else {})}
    walls, runs, builds, size = [], [], [], None
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n + 1):
            out = os.path.join(tmp, f"r{i}")
            t0 = time.perf_counter()
            p = subprocess.run([sys.executable, "-m", "afotis_casadi", "simulate", "--scenario", "S1", "--controller",
                                name, *([] if plots else ["--no-plots"]), "--json", "--quiet", "--out", out],
                               capture_output=True, text=True,
                               env=env, cwd=tmp, check=False)
            wall = time.perf_counter() - t0
            if p.returncode != 0:
                raise SystemExit(f"afotis simulate failed: {p.stderr.strip()[-500:]}")
            if i == 0:  # warms the compile cache
                continue
            timing = json.loads(p.stdout)["timing"]
            walls.append(wall)
            runs.append(timing["run_s"])
            builds.append(timing["build_s"])
            size = os.path.getsize(os.path.join(out, "timeseries.npz"))
    return dict(wall=statistics.median(walls), run=statistics.median(runs), build=statistics.median(builds),
                walls=walls, size=size)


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


#: the loops' instruction-set flags before the AVX-512 fix: FMA3 off, the EVEX FMAs of AVX-512F still on
OLD_TARGET = ("-march=native", "-mno-fma")


def bench_target_flags(name, repeat):
    """S1 ``run_s`` of the compiled loop with the old and the current target flags, interleaved in one process
    (each its own library: the cache key holds the flags), and whether the two libraries' code is the same."""
    from afotis_casadi.sim import compiled, toolchain
    cc = toolchain.compiler()
    new = toolchain.target_flags(cc)
    dist = scenarios.get("S1").with_seed(0)
    sims, texts = {}, {}
    for label, flags in (("old", OLD_TARGET), ("new", new)):
        saved = compiled.toolchain.target_flags
        compiled.toolchain.target_flags = lambda cc_, march="native", f=flags: f
        try:
            sims[label] = simulate.Simulator(controllers.get(name), references.r155(), jit=True)
            lib = sims[label].compiled().library
        finally:
            compiled.toolchain.target_flags = saved
        texts[label] = subprocess.run(["objcopy", "-O", "binary", "--only-section=.text", str(lib), "/dev/stdout"],
                                      capture_output=True).stdout
        sims[label].run(disturbances=dist)
    times = {"old": [], "new": []}
    for _ in range(repeat):
        for label, sim in sims.items():
            sim.run(disturbances=dist)
            times[label].append(sim.timing["run_s"])
    return new, {k: statistics.median(v) for k, v in times.items()}, texts["old"] == texts["new"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--controllers", default=",".join(controllers.REGISTRY))
    ap.add_argument("--no-jit", action="store_true")
    ap.add_argument("--fresh", type=int, default=5, help="fresh processes per controller for the user's view")
    ap.add_argument("--no-fresh", action="store_true", help="skip the fresh-process measurement")
    a = ap.parse_args()
    os.environ["AFOTIS_CACHE_DIR"] = tempfile.mkdtemp(prefix="afotis-bench-cache-")  # a cold cache
    rows = []
    for name in a.controllers.split(","):
        for jit in ([False] if a.no_jit else [False, True]):
            rows.append(bench(name, jit, a.repeat))
    rotorpy_us = bench_rotorpy()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    print("S1 loop s = the rolled-out loop after the build, every step recorded (median; best: fastest repeat); metrics s = the same run "
          "recording only what the metrics read (reproduce, montecarlo); compile s = cold cache; 2nd start = cached")
    print(f"{'controller':<10} {'mode':<4} {'build s':>8} {'compile s':>9} {'2nd start':>9} {'instr/step':>10} "
          f"{'S1 loop s':>10} {'best s':>7} {'metrics s':>10} {'steps/s':>12} {'µs/step':>8} {'vs VM':>6} {'vs rotorpy':>10}")
    base = {r["controller"]: r["wall"] for r in rows if r["mode"] == "vm"}
    for r in rows:
        us = r["wall"] / r["steps"] * 1e6
        ratio = f"{rotorpy_us / us:10.0f}" if rotorpy_us else f"{'-':>10}"
        comp = f"{r['compile']:9.3f} {r['second']:9.3f}" if r["compile"] is not None else f"{'-':>9} {'-':>9}"
        print(f"{r['controller']:<10} {r['mode']:<4} {r['build']:8.3f} {comp} {r['instr']:>10} {r['wall']:10.3f} {r['best']:7.3f} {r['lean']:10.3f} "
              f"{r['steps'] / r['wall']:12.0f} {us:8.2f} {base[r['controller']] / r['wall']:6.2f} {ratio}")
    if rotorpy_us:
        print(f"rotorpy (Multirotor + SE3Control, 1 ms steps, same run): {rotorpy_us:.1f} µs/step")
    else:
        print("rotorpy not installed: pip install -e '.[bench]' to compare")
    if not a.no_jit:
        print(f"\ntarget flags: old {' '.join(OLD_TARGET)} against new (toolchain.target_flags), S1 run_s medians "
              f"of {a.repeat} interleaved runs")
        for name in a.controllers.split(","):
            new, t, same = bench_target_flags(name, a.repeat)
            print(f"{name:<10} old {t['old']:.4f} s  new {t['new']:.4f} s  ratio {t['new'] / t['old']:.3f}  "
                  f"code {'identical' if same else 'differs'}  (new: {' '.join(new)})")
    if not a.no_fresh:
        print(f"\nas a user gets it: `afotis simulate --scenario S1 --no-plots --json --out DIR` as {a.fresh} fresh "
              "processes (warm compile cache; medians)")
        print(f"{'controller':<10} {'process s':>9} {'run_s':>7} {'build_s':>8} {'timeseries.npz':>15} "
              f"{'with figures s':>14} {'its run_s':>9}  every process (without figures)")
        n_fig = max(1, min(3, a.fresh))
        for name in a.controllers.split(","):
            f = bench_fresh_processes(name, a.fresh, os.environ["AFOTIS_CACHE_DIR"])
            g = bench_fresh_processes(name, n_fig, os.environ["AFOTIS_CACHE_DIR"], plots=True)
            print(f"{name:<10} {f['wall']:9.2f} {f['run']:7.3f} {f['build']:8.3f} {f['size'] / 1e6:12.1f} MB "
                  f"{g['wall']:14.2f} {g['run']:9.3f}  " + ", ".join(f"{w:.2f}" for w in f["walls"]))
        print(f"(with figures: {n_fig} fresh processes; a run with figures keeps every step for them, one "
              "without keeps only the saved rows)")


if __name__ == "__main__":
    main()
