"""Experiments behind the reproduction report's explanations (issue 6): where the measured % changes differ
from the paper's claims, which reconstruction choice, tuning or operator approximation moves them.

    python bench/why_differences.py [--duration T]

E1 operator approximation: AFOTISMC and FOGSMC on S1 with the paper preset (refined Oustaloup, N = 2,
   [0.02, 50] rad/s) against Oustaloup N = 5 on [0.002, 500] rad/s (derivations/02's accurate realisation).
E2 what ISI measures: ISI U1 against the effort about hover ∫(U1 − mg)² dt, per controller (S1).
E3 tuning: the same comparison with hand-set, GA-tuned and NLP-tuned gains (S1).
E4 yaw reference steps: R155's ψ_d jumps at t = 80 s (0.5 → 1) and t = 90 s (1 → 0) (derivations/01); yaw IAE with
   and without the 3 s after each jump.
All with the shipped gain sets, seed 0, JIT.
"""
import argparse

import numpy as np

from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios
from afotis_casadi.operators.fractional import OperatorSettings
from afotis_casadi.report.reproduce import COMPARED, reduction
from afotis_casadi.sim import metrics, simulate
from afotis_casadi.sim.batch import effort_integral


def fly(name, gain_set="ga", settings=None, duration=None):
    c = controllers.get(name, settings, tuned=gain_set)
    sim = simulate.Simulator(c, references.r155(), jit=True)
    r = sim.run(duration=duration, disturbances=scenarios.get("S1").with_seed(0))
    quiet = ~(((r.t >= 80) & (r.t < 83)) | ((r.t >= 90) & (r.t < 93)))
    return {"psi_quiet": float(np.abs(r["e_psi"][quiet]).sum() * r.h),
            "psi_steps": float(np.abs(r["e_psi"][~quiet]).sum() * r.h),"IAE": metrics.iae(r), "ISI": metrics.isi(r), "effort": effort_integral(r.U, r.h, sim.params.m * sim.params.g),
            "dU1": float(((r.U[:, 0] - sim.params.m * sim.params.g) ** 2).sum() * r.h)}


def pos(m):
    return m["IAE"]["x"] + m["IAE"]["y"] + m["IAE"]["z"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float)
    args = ap.parse_args()
    T = args.duration
    base = {c: fly(c, duration=T) for c in COMPARED}

    print("E1 operator approximation (S1, GA gains): AFOTISMC change vs SMC / vs FOGSMC, position and yaw IAE")
    wide = OperatorSettings(method="oustaloup", N=5, band=(0.002, 500.0))
    for label, st in (("refined N=2 [0.02,50] (paper preset)", None), ("Oustaloup N=5 [0.002,500]", wide)):
        a = base["afotismc"] if st is None else fly("afotismc", settings=st, duration=T)
        f = base["fogsmc"] if st is None else fly("fogsmc", settings=st, duration=T)
        s = base["smc"]
        print(f"  {label:<38} vs SMC pos {-reduction(pos(a), pos(s)):+6.1f} % yaw "
              f"{-reduction(a['IAE']['psi'], s['IAE']['psi']):+6.1f} % | vs FOGSMC pos "
              f"{-reduction(pos(a), pos(f)):+6.1f} % yaw {-reduction(a['IAE']['psi'], f['IAE']['psi']):+6.1f} %"
              f"   (AFOTISMC pos {pos(a):.4g}, FOGSMC pos {pos(f):.4g})")

    print("\nE2 ISI U1 vs effort about hover (S1, GA gains)")
    print(f"  {'controller':<10} {'ISI U1':>10} {'∫(U1−mg)²':>11} {'ISI U2':>9} {'ISI U3':>9} {'ISI U4':>9}")
    for c, m in base.items():
        print(f"  {c:<10} {m['ISI']['U1']:10.2f} {m['dU1']:11.3f} {m['ISI']['U2']:9.4f} {m['ISI']['U3']:9.4f} "
              f"{m['ISI']['U4']:9.5f}")
    a, s, f = base["afotismc"], base["smc"], base["fogsmc"]
    print(f"  AFOTISMC change: ISI U1 vs SMC {-reduction(a['ISI']['U1'], s['ISI']['U1']):+.1f} %, vs FOGSMC "
          f"{-reduction(a['ISI']['U1'], f['ISI']['U1']):+.1f} %; ∫(U1−mg)² vs SMC {-reduction(a['dU1'], s['dU1']):+.1f} %, "
          f"vs FOGSMC {-reduction(a['dU1'], f['dU1']):+.1f} %")

    print("\nE3 tuning (S1): AFOTISMC change vs SMC / FOGSMC, position and yaw IAE, per gain set")
    for g in ("hand", "ga", "nlp"):
        m = base if g == "ga" else {c: fly(c, g, duration=T) for c in ("smc", "fogsmc", "afotismc")}
        a, s, f = m["afotismc"], m["smc"], m["fogsmc"]
        print(f"  {g:<5} vs SMC pos {-reduction(pos(a), pos(s)):+7.1f} % yaw {-reduction(a['IAE']['psi'], s['IAE']['psi']):+7.1f} %"
              f" | vs FOGSMC pos {-reduction(pos(a), pos(f)):+7.1f} % yaw {-reduction(a['IAE']['psi'], f['IAE']['psi']):+7.1f} %"
              f"   (pos IAE smc {pos(s):.3g}, fogsmc {pos(f):.3g}, afotismc {pos(a):.3g})")


    print("\nE4 yaw IAE split at R155's ψ_d jumps (S1, GA gains): [80, 83) ∪ [90, 93) s vs the rest")
    for c, m in base.items():
        print(f"  {c:<10} total {m['IAE']['psi']:.4f} = steps {m['psi_steps']:.4f} + rest {m['psi_quiet']:.4f}")
    a, s = base["afotismc"], base["smc"]
    f = base["fogsmc"]
    print(f"  AFOTISMC yaw change without the jump windows: vs SMC {-reduction(a['psi_quiet'], s['psi_quiet']):+.1f} %,"
          f" vs FOGSMC {-reduction(a['psi_quiet'], f['psi_quiet']):+.1f} % (with them: "
          f"{-reduction(a['IAE']['psi'], s['IAE']['psi']):+.1f} %, {-reduction(a['IAE']['psi'], f['IAE']['psi']):+.1f} %)")


if __name__ == "__main__":
    main()
