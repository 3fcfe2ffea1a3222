"""Tuning benchmarks (issue 5): batch speed-up, gradient cost, and NLP vs GA head-to-head.

    python bench/bench_tuning.py                 # batch speed-up + gradient cost (about 1 min)
    python bench/bench_tuning.py --head-to-head  # + AFOTISMC on full S1: NLP vs GA at the paper's budget

Prints tables; the head-to-head also writes bench/out/head_to_head.json and .png.
"""
import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from afotis_casadi import tuning
from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import batch, simulate


def batch_speedup(n_jobs=8, controller="afotismc"):
    jobs = [batch.Job.make(controller, "S1", seed, duration=40.0, jit=True) for seed in range(n_jobs)]
    rows = []
    ref = None
    for workers in (1, 2):
        with batch.Evaluator(workers=workers) as ev:
            ev.map(jobs[:workers])  # warm-up: each worker builds and JIT-compiles its simulator once
            t0 = time.perf_counter()
            res = ev.map(jobs)
            wall = time.perf_counter() - t0
        costs = [r["cost"] for r in res]
        ref = ref or costs
        rows.append((workers, wall, costs == ref))
    print(f"\nbatch evaluation: {n_jobs} runs of {controller} on S1 (40 s each, JIT), after warm-up")
    print(f"{'workers':>8} {'wall [s]':>9} {'speed-up':>9} {'same numbers':>13}")
    for w, wall, same in rows:
        print(f"{w:>8} {wall:9.2f} {rows[0][1] / wall:9.2f} {str(same):>13}")
    return rows


def gradient_cost(horizon=155.0, vehicle="crazyflie"):
    print(f"\nrolled-out cost of the deployed loop, {horizon:g} s of S1 (JIT), {vehicle}'s shipped sets, "
          f"seconds per evaluation")
    print(f"{'controller':<10} {'build':>7} {'value':>7} {'value+grad':>11} {'ratio':>6}")
    from afotis_casadi.model import vehicles
    for name in ("smc", "fogsmc", "fotismc", "afotismc"):
        sim = simulate.Simulator(controllers.get(name, vehicle=vehicle), references.r155(),
                                 params=vehicles.params(vehicle))
        t0 = time.perf_counter()
        rc = tuning.RolloutCost(sim, horizon, scenarios.get("S1").with_seed(0), effort=0.01, jit=True)
        build = time.perf_counter() - t0
        x = rc.x0_gains
        rc(x), rc.value_and_gradient(x)  # first calls load the compiled code
        tf = min(_time(lambda rc=rc, x=x: rc(x)) for _ in range(3))
        tg = min(_time(lambda rc=rc, x=x: rc.value_and_gradient(x)) for _ in range(3))
        print(f"{name:<10} {build:7.2f} {tf:7.3f} {tg:11.3f} {tg / tf:6.2f}")


def _time(f):
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def head_to_head(nlp_budget=90, ga_budget=1250, workers=2, seed=0):
    widths = {"delta_pos": 1e-3, "delta_att": 1e-3}  # the NLP differentiates a law with finite slopes
    problem = tuning.TuningProblem("afotismc", start=widths)  # full S1, seed 0, JIT
    print(f"\nhead-to-head: AFOTISMC on full S1 (155 s), cost Σ IAE + {problem.effort:g}·effort; "
          f"{workers} workers for the GA and the true re-evaluations")
    results = {}
    with batch.Evaluator(workers=workers) as ev:
        t0 = time.perf_counter()
        ev.map(problem.jobs(problem.full_gains(np.full(12, 0.5)))[:1] * workers)  # worker start-up, reported
        startup = time.perf_counter() - t0
        results["ga"] = tuning.tune_ga(problem, budget=ga_budget, seed=seed, evaluator=ev, progress=print)
        results["ga"].wall += startup
    results["nlp"] = tuning.tune_nlp(problem, budget=nlp_budget, seed=seed, progress=print)
    hand = problem.full_gains(problem.z_start)  # the tuners' start, not the shipped tuned set
    default_runs = batch.run_job(batch.Job.make("afotismc", "S1", 0, hand, jit=True))
    print(f"\n{'method':<6} {'true cost':>10} {'Σ IAE':>8} {'evaluations':>12} {'wall [s]':>9} {'wall/GA':>8}")
    out = {}
    for m, r in results.items():
        iae = sum(batch.run_job(batch.Job.make("afotismc", "S1", 0, r.gains, jit=True))["IAE"].values())
        out[m] = {"cost": r.cost, "iae": iae, "evaluations": r.evaluations, "wall": r.wall, "gains": r.gains,
                  "history": r.history}
        print(f"{m:<6} {r.cost:10.4f} {iae:8.4f} {r.evaluations:12.1f} {r.wall:9.1f} "
              f"{r.wall / results['ga'].wall:8.3f}")
    print(f"{'default':<6} {results['nlp'].cost_default:10.4f} {sum(default_runs['IAE'].values()):8.4f}")
    print(f"NLP gradient = {results['nlp'].details['gradient_cost_in_forward_runs']:.2f} forward runs (measured)")
    outdir = Path(__file__).parent / "out"
    outdir.mkdir(exist_ok=True)
    (outdir / "head_to_head.json").write_text(json.dumps(out, indent=2, default=float))
    from afotis_casadi.analysis.plots import tuning_history_plot
    tuning_history_plot([results["nlp"], results["ga"]], outdir / "head_to_head.png")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--head-to-head", action="store_true")
    ap.add_argument("--nlp-budget", type=float, default=90)
    ap.add_argument("--ga-budget", type=int, default=1250)
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    batch_speedup()
    gradient_cost()
    if args.head_to_head:
        head_to_head(args.nlp_budget, args.ga_budget)


if __name__ == "__main__":
    main()
