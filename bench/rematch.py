"""Rematch: the NLP, CMA-ES and the GA on one objective, one start, one machine (derivations/08).

Problems (each controller's deployable variant, every method from the same start):

* ``crazyflie-S5``: flown in the body moments the generated controller sends (``--moments body``, the
  default; ``euler``: the model's Euler torques), the robust ensemble of the shipped sets (``retune.robust_problem``: S5 and
  S5-uncertain at seeds 0 and 1, the gains and the regularisation settings), without the time-at-saturation
  term for every method (the NLP cannot differentiate it; the time at the limits is reported instead);
* ``paper-S1``: the paper's vehicle on full S1, seed 0, ``Σ IAE + 0.01 effort + 0.1 Σ CI`` (derivations/08 with the
  chattering term), the controller's gains; the widths the NLP needs (``sig^γ``'s δ, a sign law's ε) held
  at ``retune.REGULARISATION_START`` where the start has them at 0.

The NLP gets ``--wall-share`` (default 10 %) of the GA's wall, building and compiling included, when the
GA runs first. On ``paper-S1`` it uses horizon continuation (``--nlp-prefix``, default the first 60 s of
S1's 155 s first, then judged on the whole run; ``tuning.continuation``). Start (the same for every method): ``warm`` (default) is the set ``afotis tune`` starts from — the
vehicle's shipped set, what ``afotis simulate`` flies — with the regularisation start where a setting is
missing or 0; ``hand`` the hand-set defaults (they diverge on the Crazyflie: the NLP then starts
from its screening). Every tuner gets its
budget (GA and CMA-ES in gain sets, the NLP in forward-run equivalents; all reported in runs) and the same
two local workers. Prints per problem, controller and method: the true cost, the mean Σ IAE and Σ position
IAE over the runs, the worst torque chattering index and time at the limits over the runs, the runs flown,
the wall and the wall as a share of the GA's; then whether the NLP met the goal (cost ≤ min(GA, CMA-ES) in
≤ 10 % of the GA's wall).

Run: ``python bench/rematch.py [--problems crazyflie-S5,paper-S1] [--controllers fotismc,afotismc]
[--methods ga,cmaes,nlp] [--ga-budget 1000] [--nlp-budget 600] [--nlp-prefix paper-S1=60|none] [--json F]``.
"""
import argparse
import dataclasses
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from afotis_casadi import tuning
from afotis_casadi.control import controllers
from afotis_casadi.report import reproduce, retune
from afotis_casadi.sim import batch

TORQUES = ("U2", "U3", "U4")


def _regularised_start(name, start=None):
    """``start`` with the widths the NLP needs (``tuning.nondifferentiable``) at the regularisation start."""
    ctrl = controllers.get(name, tuned=False)
    g = dict(start or {})
    for n in tuning.nondifferentiable(ctrl, ctrl.gains(g)):
        g[n] = retune.REGULARISATION_START[n.rsplit("_", 1)[0]]
    return g


def _start(name, vehicle, kind):
    if kind == "hand":
        return {}
    # the set `afotis tune` starts from: what `afotis simulate` flies on the vehicle
    return {k: v for k, v in controllers.get(name, vehicle=vehicle).gains().items()
            if not (k in retune.REGULARISATION_BOUNDS and not v > 0)}


def problem_of(kind, name, start_kind, moments="body"):
    if kind == "crazyflie-S5":
        p = retune.robust_problem(name, "crazyflie", 0, start=_start(name, "crazyflie", start_kind), saturation=0.0)
        return dataclasses.replace(p, moments=moments)
    if kind == "paper-S1":
        start = _regularised_start(name, _start(name, "paper", start_kind))
        return tuning.TuningProblem(name, start=start, scenarios=("S1",), seeds=(0,), chatter=0.1)
    raise SystemExit(f"unknown problem {kind!r} (known: crazyflie-S5, paper-S1)")


def flown(problem, gains, ev):
    """Per-run metrics of ``gains`` on the problem's runs, as the batch path flies them."""
    res = ev.map(problem.jobs(gains))
    ok = [r for r in res if not r["diverged"]]
    if len(ok) < len(res):
        return {"diverged": len(res) - len(ok)}
    return {"diverged": 0,
            "iae": float(np.mean([sum(r["IAE"].values()) for r in ok])),
            "iae_pos": float(np.mean([sum(r["IAE"][c] for c in ("x", "y", "z")) for r in ok])),
            "ci_max": float(max(max(r["chattering"]["index"][u] for u in TORQUES) for r in ok)),
            "sat_max": float(max(max(r["chattering"]["saturation"].values()) for r in ok)),
            "cap_max": float(max(r.get("khat_at_cap") or 0.0 for r in ok))}


def nlp_prefix(a):
    """``{problem: seconds}`` of ``--nlp-prefix``."""
    if a.nlp_prefix.strip().lower() == "none":
        return {}
    out = {}
    for item in a.nlp_prefix.split(","):
        kind, _, sec = item.partition("=")
        try:
            out[kind.strip()] = float(sec)
        except ValueError:
            raise SystemExit(f"--nlp-prefix expects PROBLEM=SECONDS, got {item!r}") from None
    return out


def run(kind, name, method, a, ev, ga_wall=None):
    p = problem_of(kind, name, a.start, a.moments)
    say = print if a.verbose else None
    t0 = time.perf_counter()
    if method == "ga":
        r = tuning.tune_ga(p, budget=a.ga_budget, pop_size=50, seed=a.seed, evaluator=ev, progress=say)
    elif method == "cmaes":
        r = tuning.tune_cmaes(p, budget=a.ga_budget, seed=a.seed, evaluator=ev, progress=say)
    else:
        # the NLP's wall is a share of the GA's when the GA ran first (the goal's terms), else its budget
        wall = a.wall_share * ga_wall if ga_wall and a.wall_share else None
        budget = a.nlp_budget or (10 ** 6 if wall else {"crazyflie-S5": 600, "paper-S1": 80}[kind])
        r = tuning.tune_nlp(p, budget=budget, starts=a.starts, screen=a.screen, seed=a.seed, evaluator=ev,
                            progress=say, wall=wall, prefix=nlp_prefix(a).get(kind))
    wall = time.perf_counter() - t0
    row = {"problem": kind, "controller": name, "method": method, "cost": r.cost, "start_cost": r.cost_default,
           "runs": r.evaluations, "wall": wall, "gains": r.gains, **flown(p, r.gains, ev)}
    if method == "nlp":
        row["relative_difference"] = r.details["relative_difference"]
        row["ipopt"] = [f["ipopt_status"] for f in r.details["starts"]]
        row["projected_gradient"] = r.details["projected_gradient"]
        row["build_s"] = r.details["build_s"]  # graphs, code generation and compile (0.x s when cached)
        row["prefix"] = r.details.get("prefix")
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problems", default="crazyflie-S5,paper-S1")
    ap.add_argument("--controllers", default=",".join(reproduce.COMPARED))
    ap.add_argument("--methods", default="ga,cmaes,nlp")
    ap.add_argument("--start", choices=["warm", "hand"], default="warm")
    ap.add_argument("--ga-budget", type=int, default=1000, help="GA and CMA-ES gain sets (default 1000)")
    ap.add_argument("--nlp-budget", type=float, help="NLP forward-run equivalents (default: crazyflie-S5 600, "
                                                    "paper-S1 80)")
    ap.add_argument("--wall-share", type=float, default=0.1,
                    help="the NLP's wall as a share of the GA's (default 0.1, the goal; 0: its budget instead)")
    ap.add_argument("--nlp-prefix", default="paper-S1=60",
                    help="the NLP's horizon continuation per problem, PROBLEM=SECONDS,... (default paper-S1=60: "
                         "S1's first 60 s first; 'none' for none)")
    ap.add_argument("--moments", choices=["euler", "body"], default="body",
                    help="crazyflie-S5 flown in the body moments the generated controller sends a Crazyflie "
                         "(default: what flies) or in the model's Euler torques")
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--screen", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--json", help="write the rows as JSON")
    a = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"GA/CMA-ES budget {a.ga_budget} gain sets, NLP {a.nlp_budget or 'crazyflie-S5 600, paper-S1 80'} run-equivalents "
          f"(starts {a.starts}, screen {a.screen}), start: {a.start}")
    rows = []
    head = (f"{'problem':<13} {'controller':<9} {'method':<6} {'start':>9} {'true cost':>9} {'Σ IAE':>7} "
            f"{'IAE pos':>7} {'CI max':>7} {'sat max':>7} {'runs':>6} {'wall s':>7} {'wall/GA':>7}")
    print(head)
    with batch.Evaluator(workers=2) as ev:
        for kind in a.problems.split(","):
            for name in a.controllers.split(","):
                mine = []
                for m in a.methods.split(","):
                    ga_row = next((r for r in mine if r["method"] == "ga"), None)
                    row = run(kind, name, m, a, ev, ga_row["wall"] if ga_row else None)
                    mine.append(row)
                    rows.append(row)
                    ga = next((r for r in mine if r["method"] == "ga"), None)
                    share = f"{row['wall'] / ga['wall']:7.3f}" if ga else f"{'':>7}"
                    if row["diverged"]:
                        metrics = f"{'diverged in ' + str(row['diverged']) + ' runs':>31}"
                    else:
                        metrics = (f"{row['iae']:7.3f} {row['iae_pos']:7.3f} {row['ci_max']:7.2f} "
                                   f"{100 * row['sat_max']:6.2f}%")
                    print(f"{kind:<13} {name:<9} {m:<6} {row['start_cost']:9.4g} {row['cost']:9.4g} {metrics} "
                          f"{row['runs']:6.0f} {row['wall']:7.1f} {share}", flush=True)
                by = {r["method"]: r for r in mine}
                if "nlp" in by and len(by) > 1:
                    n = by["nlp"]
                    best = min(r["cost"] for m, r in by.items() if m != "nlp")
                    ga_wall = by["ga"]["wall"] if "ga" in by else float("nan")
                    met = n["cost"] <= best and n["wall"] <= 0.1 * ga_wall
                    print(f"{'':<13} {name:<9} goal (NLP cost ≤ min(GA, CMA-ES) in ≤ 10 % of the GA's wall): "
                          f"{'MET' if met else 'not met'} (cost {100 * (n['cost'] / best - 1):+.1f} %, "
                          f"wall {n['wall'] / ga_wall:.1%}); NLP cost = flown cost to "
                          f"{n['relative_difference']:.1e}", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2, default=float))


if __name__ == "__main__":
    main()
