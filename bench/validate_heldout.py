"""Held-out validation: the shipped sets flown on cases no tuning saw, reported apart from the tuning cases.

Tuning saw S5 and S5-uncertain (±20 % mass and inertia) at seeds 0–1, and S1 seed 0 on the paper's vehicle
(``afotis_casadi.report.retune.robust_runs``). Held out here, all with S5's loop (500 Hz control, one period of
delay, motion-capture + IMU noise, the vehicle's motors) and seeds 100–104:

* ``S5 unseen seeds``: the S5 path and disturbances, noise and drag draws the tuner never saw;
* ``wind x2``: S5 plus Dryden turbulence (W20 = 7.7 m/s, drag c_w = 0.5 m per kg) on top of the gusts;
* ``mass ±30 %``: S5 with ±30 % mass and inertia (tuning saw ±20 %);
* other paths: steps of 0.3 m, 1 m and 2 m (with a 1 m climb), circles of 1 m at 0.5, 1.5 and 2 m/s, and a
  figure-eight (2 m × 1 m, 0.8 rad/s), each with S5's loop and gusts.

Prints one table per vehicle: median and worst largest torque chattering index (/s), worst time at an input
limit, median Σ position IAE (m·s), the largest k̂ and its worst time at the projection cap, divergences.

Usage: ``python bench/validate_heldout.py [--vehicles paper,crazyflie,hummingbird] [--seeds 5]
[--controllers fotismc,afotismc] [--json FILE]``
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import casadi as ca
import numpy as np

from afotis_casadi.control import controllers
from afotis_casadi.errors import SimulationDiverged
from afotis_casadi.model import references, scenarios, vehicles
from afotis_casadi.model.disturbances import Disturbances
from afotis_casadi.model.references import Reference, piecewise
from afotis_casadi.sim import batch, metrics, simulate


def _hover_start(z=1.0):
    x0 = np.zeros(12)
    x0[2] = z
    return x0


def step_path(size):
    """Hover at (0, 0, 1); at 2 s a step to (size, size/2, 1 + min(size, 1)/2); back at 8 s; hover to 12 s."""
    def expr(t):
        x = piecewise(t, (2, 8), [0.0, size, 0.0])
        y = piecewise(t, (2, 8), [0.0, size / 2, 0.0])
        z = piecewise(t, (2, 8), [1.0, 1.0 + min(size, 1.0) / 2, 1.0])
        return ca.vertcat(x, y, z, 0 * t)
    return Reference(f"step_{size:g}m".replace(".", "p"), 12.0, expr, _hover_start(), (2.0, 8.0))


def circle_path(speed, radius=1.0):
    """Hover at (1, 0, 1) for 2 s, then two laps of the circle of ``radius`` at ``speed`` m/s."""
    w = speed / radius
    T = 2 + 2 * 2 * math.pi / w

    def expr(t):
        x = piecewise(t, (2,), [radius, radius * ca.cos(w * (t - 2))])
        y = piecewise(t, (2,), [0.0, radius * ca.sin(w * (t - 2))])
        return ca.vertcat(x, y, 1 + 0 * t, 0 * t)
    x0 = _hover_start()
    x0[0] = radius
    return Reference(f"circle_{speed:g}mps".replace(".", "p"), T, expr, x0, (2.0,))


def figure_eight(w=0.8):
    """Hover at the origin for 2 s, then two figure-eights ``(sin ωτ, sin(2ωτ)/2)``, τ = t − 2."""
    T = 2 + 2 * 2 * math.pi / w

    def expr(t):
        tau = t - 2
        x = piecewise(t, (2,), [0.0, ca.sin(w * tau)])
        y = piecewise(t, (2,), [0.0, 0.5 * ca.sin(2 * w * tau)])
        return ca.vertcat(x, y, 1 + 0 * t, 0 * t)
    return Reference("figure_eight", T, expr, _hover_start(), (2.0,))


def cases(mass):
    """``[(label, reference, disturbances(seed))]`` of the held-out set (``mass`` scales Dryden's drag)."""
    s5 = scenarios.get("S5")
    gusts = dict(wind_like=True, drag_variation=True)
    agile = references.builtin("AGILE")
    out = [("S5 unseen seeds", agile, lambda seed: s5.with_seed(seed)),
           ("wind x2", agile, lambda seed: dataclasses.replace(s5.with_seed(seed), dryden_w20=7.7,
                                                              dryden_cw=0.5 * mass)),
           ("mass ±30 %", agile, lambda seed: dataclasses.replace(s5.with_seed(seed), parametric=0.3))]
    for label, ref in (("step 0.3 m", step_path(0.3)), ("step 1 m", step_path(1.0)), ("step 2 m", step_path(2.0)),
                       ("circle 0.5 m/s", circle_path(0.5)), ("circle 1.5 m/s", circle_path(1.5)),
                       ("circle 2 m/s", circle_path(2.0)), ("figure-eight", figure_eight())):
        out.append((label, ref, lambda seed: Disturbances(**gusts, seed=seed)))
    return out


def fly(controller, vehicle, ref, dist):
    params = vehicles.params(vehicle)
    sim = _SIMS.get((controller, vehicle, ref.name))
    if sim is None:
        sim = simulate.Simulator(controllers.get(controller, vehicle=vehicle), ref, params=params,
                                 loop=scenarios.get("S5").loop, jit=True)
        _SIMS[(controller, vehicle, ref.name)] = sim
    try:
        r = sim.run(disturbances=dist, record="metrics")
    except SimulationDiverged as exc:
        return {"diverged": str(exc)}
    iae = metrics.iae(r)
    ch = metrics.chattering(r)
    caps = sim.controller.khat_caps(params)
    khat = [n for n in r.names if n.startswith("khat_")]
    return {"diverged": None, "ci": max(ch["index"][u] for u in ("U2", "U3", "U4")),
            "sat": max(ch["saturation"].values()), "pos": iae["x"] + iae["y"] + iae["z"], "psi": iae["psi"],
            "khat": max(float(r.series(n).max()) for n in khat) if khat else None,
            "cap": batch.khat_at_cap(r, caps) if khat else None}


_SIMS: dict = {}


def summarise(rows):
    ok = [r for r in rows if not r["diverged"]]
    out = {"runs": len(rows), "diverged": len(rows) - len(ok)}
    if ok:
        ci = np.array([r["ci"] for r in ok])
        out.update(ci_median=float(np.median(ci)), ci_max=float(ci.max()), sat_max=max(r["sat"] for r in ok),
                   pos_median=float(np.median([r["pos"] for r in ok])),
                   psi_median=float(np.median([r["psi"] for r in ok])))
        if ok[0]["khat"] is not None:
            out.update(khat_max=max(r["khat"] for r in ok), cap_max=max(r["cap"] for r in ok))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", default="paper,crazyflie,hummingbird")
    p.add_argument("--controllers", default="fotismc,afotismc")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--json", help="also write the table as JSON")
    a = p.parse_args(argv)
    seeds = range(100, 100 + a.seeds)
    table = []
    t0 = time.perf_counter()
    for v in a.vehicles.split(","):
        mass = vehicles.params(v).m
        print(f"\n## {v} (held out: seeds {seeds.start}–{seeds.stop - 1}; S5 loop)\n")
        print("| controller | case | CI median | CI worst | worst time at limit | Σ pos IAE median | ψ IAE | max k̂ | "
              "worst time at k̂ cap | diverged |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for c in a.controllers.split(","):
            for label, ref, dist in cases(mass):
                s = summarise([fly(c, v, ref, dist(seed)) for seed in seeds])
                table.append({"vehicle": v, "controller": c, "case": label, **s})
                if "ci_median" not in s:
                    print(f"| {c} | {label} | – | – | – | – | – | – | – | {s['diverged']}/{s['runs']} |")
                    continue
                kh = f"{s['khat_max']:.3g}" if "khat_max" in s else "–"
                cap = f"{100 * s['cap_max']:.2f} %" if "cap_max" in s else "–"
                print(f"| {c} | {label} | {s['ci_median']:.2f} | {s['ci_max']:.2f} | {100 * s['sat_max']:.2f} % | "
                      f"{s['pos_median']:.3f} | {s['psi_median']:.3f} | {kh} | {cap} | {s['diverged']}/{s['runs']} |")
                sys.stdout.flush()
    print(f"\nwall {time.perf_counter() - t0:.0f} s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(table, f, indent=1)


if __name__ == "__main__":
    main()
