"""AFOTISMC's σ-modification (leakage) against the default σk = 0 (derivations/06, "Bounded adaptation").

Shipped GA gains, full R155: S1 seed 0 and S2 seeds 0–3, for σk in {0, 0.05, 0.2, 1}; prints per run the
position IAE sum, yaw IAE, the largest torque chattering index and the largest k̂ over the six channels.
Run: ``python bench/adaptation_leakage.py``.
"""
import numpy as np

from afotis_casadi.control import controllers
from afotis_casadi.model import names, references, scenarios
from afotis_casadi.sim import metrics, simulate


def main():
    print(f"{'sigma_k':>8} {'scen':>5} {'seed':>4} {'pos IAE':>8} {'IAE psi':>8} {'max CI':>7} {'max khat':>9}")
    for leak in (0.0, 0.05, 0.2, 1.0):
        c = controllers.afotismc(leakage=leak)
        c.defaults.update(controllers.get("afotismc").defaults)
        sim = simulate.Simulator(c, references.r155(), jit=True)
        for scen, seeds in (("S1", (0,)), ("S2", (0, 1, 2, 3))):
            for sd in seeds:
                r = sim.run(disturbances=scenarios.get(scen).with_seed(sd))
                iae, ci = metrics.iae(r), metrics.chattering(r)["index"]
                kh = max(float(np.max(r[f"khat_{ch}"])) for ch in names.CHANNELS)
                print(f"{leak:8g} {scen:>5} {sd:4d} {iae['x'] + iae['y'] + iae['z']:8.4f} {iae['psi']:8.4f} "
                      f"{max(ci['U2'], ci['U3'], ci['U4']):7.3f} {kh:9.4f}", flush=True)


if __name__ == "__main__":
    main()
