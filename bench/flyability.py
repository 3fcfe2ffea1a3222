"""Flyability of the shipped sets where they are tuned and judged: S5 on every vehicle, S1 and S2 on the paper's.

Per vehicle × controller: S5 over ``--seeds`` seeds (default 10); on the paper's vehicle also S1 (seed 0) and
S2 over ``--s2-seeds`` seeds (default 100). Prints the largest torque chattering index (median and worst
seed), the worst time at an input limit, Σ position IAE and ψ IAE (medians), the largest k̂ and the worst time
any k̂ sits at its projection cap, and the divergences — the figures of the "smooth where it flies"
acceptance (derivations/08, "Robust tuning"). Unseen cases are ``bench/validate_heldout.py``'s.

Usage: ``python bench/flyability.py [--vehicles paper,crazyflie,hummingbird] [--controllers smc,fogsmc,fotismc,afotismc]
[--seeds 10] [--s2-seeds 100] [--workers 2] [--json F] [--gains F.json] [--gain NAME=VALUE ...]
[--moments euler|body]``
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from afotis_casadi.cli.common import load_gains_file, parse_gains
from afotis_casadi.errors import ParameterError
from afotis_casadi.sim import batch

TORQUES = ("U2", "U3", "U4")


def summarise(rows):
    ok = [r for r in rows if not r["diverged"]]
    out = {"runs": len(rows), "diverged": [r["diverged"] for r in rows if r["diverged"]]}
    if not ok:
        return out
    ci = np.array([max(r["chattering"]["index"][u] for u in TORQUES) for r in ok])
    out.update(ci_median=float(np.median(ci)), ci_max=float(ci.max()),
               ci_per_torque={u: float(np.median([r["chattering"]["index"][u] for r in ok])) for u in TORQUES},
               sat_max=float(max(max(r["chattering"]["saturation"].values()) for r in ok)),
               pos_median=float(np.median([r["IAE"]["x"] + r["IAE"]["y"] + r["IAE"]["z"] for r in ok])),
               psi_median=float(np.median([r["IAE"]["psi"] for r in ok])))
    if ok[0]["khat_max"] is not None:
        out.update(khat_max=max(r["khat_max"] for r in ok), cap_max=max(r["khat_at_cap"] for r in ok))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", default="paper,crazyflie,hummingbird")
    p.add_argument("--controllers", default="smc,fogsmc,fotismc,afotismc")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--s2-seeds", type=int, default=100)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json")
    p.add_argument("--gains", help="a gains file (tune's gains.json) to fly instead of the shipped set: needs one "
                                   "vehicle and one controller")
    p.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE",
                   help="a gain override applied to every set flown (repeatable)")
    p.add_argument("--moments", choices=["euler", "body"], default="euler",
                   help="what U2..U4 are (body: what the generated C commands a real airframe)")
    a = p.parse_args(argv)
    if a.gains and ("," in a.vehicles or "," in a.controllers):
        p.error("--gains needs one --vehicles and one --controllers")
    try:
        gains = {**(load_gains_file(a.gains, a.controllers) if a.gains else {}), **parse_gains(a.gain)} or None
    except ParameterError as exc:
        p.error(str(exc))
    plan = []
    for v in a.vehicles.split(","):
        for c in a.controllers.split(","):
            plan.append((v, c, "S5", range(a.seeds)))
            if v == "paper":
                plan += [(v, c, "S1", range(1)), (v, c, "S2", range(a.s2_seeds))]
    jobs = [batch.Job.make(c, sc, s, gains=gains, vehicle=v, jit=True, moments=a.moments)
            for v, c, sc, seeds in plan for s in seeds]
    t0 = time.perf_counter()
    with batch.Evaluator(workers=a.workers) as ev:
        res = ev.map(jobs)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}; "
          f"{len(jobs)} runs in {time.perf_counter() - t0:.0f} s\n")
    print("| vehicle | controller | scenario | runs | CI median (/s) | CI worst | CI U2, U3, U4 (median) | worst time at "
          "limit | Σ pos IAE | ψ IAE | max k̂ | worst time at k̂ cap | diverged |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    table, i = [], 0
    for v, c, sc, seeds in plan:
        rows = res[i:i + len(seeds)]
        i += len(seeds)
        s = summarise(rows)
        table.append({"vehicle": v, "controller": c, "scenario": sc, **s})
        if "ci_median" not in s:
            print(f"| {v} | {c} | {sc} | {s['runs']} | – | – | – | – | – | – | – | – | {len(s['diverged'])} |")
            continue
        per = ", ".join(f"{s['ci_per_torque'][u]:.2f}" for u in TORQUES)
        kh = f"{s['khat_max']:.3g}" if "khat_max" in s else "–"
        cap = f"{100 * s['cap_max']:.2f} %" if "cap_max" in s else "–"
        print(f"| {v} | {c} | {sc} | {s['runs']} | {s['ci_median']:.2f} | {s['ci_max']:.2f} | {per} | "
              f"{100 * s['sat_max']:.2f} % | {s['pos_median']:.3f} | {s['psi_median']:.3f} | {kh} | {cap} | "
              f"{len(s['diverged'])} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(table, f, indent=1)


if __name__ == "__main__":
    main()
