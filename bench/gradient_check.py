"""Exact gradients over whole flights: the compiled adjoint against central differences (derivations/08).

For each case — full S1 (155 s, the paper's vehicle) and full S5 (28 s: noise, one period of delay at
500 Hz, motors; the Crazyflie) — the NLP's cost of the deployed law (``Σ IAE + 0.01 effort + 0.1 Σ CI`` with
the hinge at 0.9 /s) at three points (the shipped set with the regularisation start where its widths are
0, and two seeded log-normal perturbations of ±10 %), every gain: the adjoint's ``∂J/∂k`` against central
differences with steps ``h = 10⁻⁶, 10⁻⁷, 10⁻⁸ · |k|``; the relative error ``|ad − fd| / |fd|`` reported is
the smallest over the three steps (a wrong gradient matches none of them). Several steps because the cost
is piecewise smooth (|e|, the hinge, the projection of k̂ are kinks) and along some gains so curved that
one step is off: paper AFOTISMC, ks_att, central differences −2.07e-3 at 1e-3, −4.09e-3 at 1e-6,
−4.1099e-3 at 1e-7, the adjoint −4.1099e-3. Also the seconds of one cost and of one cost with its gradient.

Run: ``python bench/gradient_check.py [--cases paper:afotismc:S1,crazyflie:afotismc:S5]``.
"""
import argparse
import os
import platform
import time

import numpy as np

from afotis_casadi import tuning
from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios, vehicles
from afotis_casadi.report import retune
from afotis_casadi.sim import simulate


def check(vehicle, name, scenario, points=3, seed=0):
    c = controllers.get(name, vehicle=vehicle)
    g = c.gains()
    for n in g:
        base = n if n.endswith("_cmd") else n.rsplit("_", 1)[0]
        if n in retune.REGULARISATION_BOUNDS and not g[n] > 0:
            g[n] = retune.REGULARISATION_START[base]
    sc = scenarios.get(scenario)
    sim = simulate.Simulator(c, references.builtin(sc.reference), params=vehicles.params(vehicle), loop=sc.loop)
    T = sim.reference.duration
    rc = tuning.RolloutCost(sim, T, sc.with_seed(1), effort=0.01, chatter=0.1, chatter_limit=0.9, gains=g,
                            jit=True)
    x0 = rc.x0_gains
    rc(x0), rc.value_and_gradient(x0)  # load
    t0 = time.perf_counter()
    rc(x0)
    t_value = time.perf_counter() - t0
    t0 = time.perf_counter()
    rc.value_and_gradient(x0)
    t_grad = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    worst = []
    for k in range(points):
        x = x0 * np.exp(rng.uniform(-0.1, 0.1, x0.size)) if k else x0
        _, ad = rc.value_and_gradient(x)
        errs = []
        for i in range(x.size):
            def central(h, x=x, i=i):
                xp, xm = x.copy(), x.copy()
                xp[i] += h
                xm[i] -= h
                return (rc(xp) - rc(xm)) / (2 * h)
            fds = [central(rel * abs(x[i])) for rel in (1e-6, 1e-7, 1e-8)]
            errs.append(min(abs(ad[i] - fd) / max(abs(fd), 1e-12) for fd in fds))
        worst.append((max(errs), rc.names[int(np.argmax(errs))], float(np.median(errs))))
    return {"case": f"{vehicle} {name} {scenario}", "T": T, "gains": x0.size, "value_s": t_value,
            "grad_s": t_grad, "points": worst}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="paper:afotismc:S1,crazyflie:afotismc:S5,crazyflie:fotismc:S5,"
                                       "crazyflie:smc:S5,crazyflie:fogsmc:S5")
    a = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"{'case':<26} {'T s':>5} {'gains':>5} {'J s':>6} {'J+∇J s':>7}   worst |ad−fd|/|fd| per point "
          f"(gain; median)")
    for case in a.cases.split(","):
        r = check(*case.split(":"))
        pts = "; ".join(f"{w:.1e} ({n}; {m:.0e})" for w, n, m in r["points"])
        print(f"{r['case']:<26} {r['T']:5.0f} {r['gains']:5d} {r['value_s']:6.2f} {r['grad_s']:7.2f}   {pts}",
              flush=True)


if __name__ == "__main__":
    main()
