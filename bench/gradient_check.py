"""Exact gradients over whole flights: the compiled adjoint against central differences (derivations/08).

For each case — full S1 (155 s, the paper's vehicle) and full S5 (28 s: noise, one period of delay at
500 Hz, motors; the Crazyflie) — the NLP's cost of the deployed law (``Σ IAE + 0.01 effort + 0.1 Σ CI`` with
the hinge at 0.9 /s) at three points (the shipped set with the regularisation start where its widths are
0, and two seeded log-normal perturbations of ±10 %), every gain: the adjoint's ``∂J/∂k`` against central
differences with steps ``h = 10⁻⁶ … 10⁻⁸ · |k|`` (:data:`STEPS`); the relative error ``|ad − fd| / |fd|``
reported is the smallest over the steps (a wrong gradient matches none of them). Several steps because the cost
is piecewise smooth (|e|, the hinge, the projection of k̂ are kinks) and along some gains so curved that
one step is off: paper AFOTISMC, ks_att, central differences −2.07e-3 at 1e-3, −4.09e-3 at 1e-6,
−4.1099e-3 at 1e-7, the adjoint −4.1099e-3. At the first point the
adjoint is also compared with CasADi's own reverse mode through the whole flight in its VM (``vs VM``,
``‖ad − vm‖∞ / ‖vm‖∞``): exact against exact, where the differences are limited by the cost's kinks. Also the
seconds of one cost, of the gradient at the point just flown (the NLP's case: the backward sweep
only) and of a cost with its gradient at a new point.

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
    # the widths the NLP needs (a sign law's boundary layer, sig's δ) at the regularisation start where the
    # set has them at 0, as the rematch does; the other settings (filters, estimates) as shipped
    for n in tuning.nondifferentiable(c, g):
        g[n] = retune.REGULARISATION_START[n.rsplit("_", 1)[0]]
    sc = scenarios.get(scenario)
    sim = simulate.Simulator(c, references.builtin(sc.reference), params=vehicles.params(vehicle), loop=sc.loop)
    T = sim.reference.duration
    rc = tuning.RolloutCost(sim, T, sc.with_seed(1), effort=0.01, chatter=0.1, chatter_limit=0.9, gains=g,
                            jit=True)
    x0 = rc.x0_gains
    rc(x0), rc.value_and_gradient(x0)  # load
    times = {"value": [], "after": [], "fresh": []}
    for k in range(3):  # each at points not flown before: the kept forward sweep serves only "after"
        xa, xb = x0 * (1 + 1e-9 * (2 * k + 1)), x0 * (1 + 1e-9 * (2 * k + 2))
        t0 = time.perf_counter()
        rc(xa)
        t1 = time.perf_counter()
        rc.value_and_gradient(xa)  # the NLP's case: the gradient at the point just flown
        t2 = time.perf_counter()
        rc.value_and_gradient(xb)
        t3 = time.perf_counter()
        for key, dt in (("value", t1 - t0), ("after", t2 - t1), ("fresh", t3 - t2)):
            times[key].append(dt)
    t_value, t_after, t_grad = (min(times[k]) for k in ("value", "after", "fresh"))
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
            fds = [central(rel * abs(x[i])) for rel in STEPS]
            errs.append(min(abs(ad[i] - fd) / max(abs(fd), 1e-12) for fd in fds))
        worst.append((max(errs), rc.names[int(np.argmax(errs))], float(np.median(errs))))
    # exact against exact over the whole flight: CasADi's own reverse mode (the VM, no compiled code)
    vm = tuning.RolloutCost(sim, T, sc.with_seed(1), effort=0.01, chatter=0.1, chatter_limit=0.9, gains=g,
                            jit=False)
    _, g_vm = vm.value_and_gradient(x0)
    _, g_ad = rc.value_and_gradient(x0)
    vs_vm = float(np.max(np.abs(g_ad - g_vm)) / np.max(np.abs(g_vm)))
    return {"case": f"{vehicle} {name} {scenario}", "T": T, "gains": x0.size, "value_s": t_value,
            "after_s": t_after, "grad_s": t_grad, "points": worst, "vs_vm": vs_vm}


#: central-difference steps relative to each gain; the smallest error over them is reported
STEPS = (1e-6, 3e-7, 1e-7, 3e-8, 1e-8)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="paper:afotismc:S1,crazyflie:afotismc:S5,crazyflie:fotismc:S5,"
                                       "crazyflie:smc:S5,crazyflie:fogsmc:S5")
    a = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"{'case':<26} {'T s':>5} {'gains':>5} {'J s':>6} {'∇J|J s':>7} {'J+∇J s':>7} {'vs VM':>8}   worst "
          f"|ad−fd|/|fd| per point (gain; median)")
    for case in a.cases.split(","):
        r = check(*case.split(":"))
        pts = "; ".join(f"{w:.1e} ({n}; {m:.0e})" for w, n, m in r["points"])
        print(f"{r['case']:<26} {r['T']:5.0f} {r['gains']:5d} {r['value_s']:6.3f} {r['after_s']:7.3f} "
              f"{r['grad_s']:7.3f} {r['vs_vm']:8.1e}   {pts}", flush=True)


if __name__ == "__main__":
    main()
