"""NLP vs GA rematch (issue 13) on the flight-worthy objective, full S1 (155 s), all four controllers.

Reads the shipped gain sets of the paper's vehicle (``<name>.json``, GA at the paper budget, and
``<name>.nlp.json``, the IPOPT route) — or re-tunes them first with ``--retune`` (``afotis retune`` into a
temporary folder, about 20–30 minutes on 2 cores) — and prints per controller and method: the true cost the
tuner reported, Σ IAE, the torques' chattering index, the evaluations (a gradient counted at its measured
cost in forward runs) and the wall time, with the NLP's wall as a fraction of the GA's.

Run: ``python bench/rematch.py [--retune] [--json F]``.
"""
import argparse
import json
import os
import platform
import tempfile
from pathlib import Path

from afotis_casadi import batch, controllers, reproduce


def row(name, rec):
    prov = rec["provenance"]
    r = batch.run_job(batch.Job.make(name, "S1", 0, rec["gains"], jit=True))
    return {"cost": prov["cost"], "iae": sum(r["IAE"].values()),
            "iae_pos": sum(r["IAE"][c] for c in ("x", "y", "z")), "iae_psi": r["IAE"]["psi"],
            "chatter": {u: r["chattering"]["index"][u] for u in ("U2", "U3", "U4")},
            "evaluations": prov["evaluations"], "wall": prov["wall_s"]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--retune", action="store_true", help="re-tune (GA and NLP) before comparing")
    ap.add_argument("--json", help="write the table as JSON")
    a = ap.parse_args()
    folder = controllers.TUNED_DIR
    tmp = None
    if a.retune:
        tmp = tempfile.TemporaryDirectory(prefix="afotis-rematch-")
        folder = Path(tmp.name)
        with batch.Evaluator(workers=2) as ev:
            reproduce.retune(folder, ("ga", "nlp"), ev, 0, progress=print)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"objective: {reproduce.PAPER_TUNING}")
    print(f"{'controller':<9} {'method':<4} {'true cost':>9} {'Σ IAE':>7} {'IAE pos':>7} {'IAE ψ':>6} "
          f"{'CI U2':>6} {'CI U3':>6} {'CI U4':>6} {'evals':>7} {'wall s':>7} {'wall/GA':>7}")
    out = {}
    for name in reproduce.COMPARED:
        recs = {m: json.loads((folder / (f"{name}.json" if m == "ga" else f"{name}.nlp.json")).read_text())
                for m in ("ga", "nlp")}
        rows = {m: row(name, rec) for m, rec in recs.items()}
        out[name] = rows
        for m, r in rows.items():
            print(f"{name:<9} {m:<4} {r['cost']:9.4f} {r['iae']:7.3f} {r['iae_pos']:7.3f} {r['iae_psi']:6.3f} "
                  + " ".join(f"{r['chatter'][u]:6.2f}" for u in ("U2", "U3", "U4"))
                  + f" {r['evaluations']:7.1f} {r['wall']:7.1f} {r['wall'] / rows['ga']['wall']:7.3f}")
        g, n = rows["ga"], rows["nlp"]
        print(f"{'':<9} goal (NLP cost ≤ GA cost in ≤ 10 % of its wall): "
              f"{'MET' if n['cost'] <= g['cost'] and n['wall'] <= 0.1 * g['wall'] else 'not met'} "
              f"(cost {100 * (n['cost'] / g['cost'] - 1):+.1f} %, wall {n['wall'] / g['wall']:.1%})")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    if tmp:
        tmp.cleanup()


if __name__ == "__main__":
    main()
