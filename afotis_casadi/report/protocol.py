"""How each compared gain set came about, side by side, and where the sets are not like for like.

A comparison of control laws is like for like when the laws fly the same cascade (the add-ons: the command and
measurement filters, the observer and its disturbance feed-in, in the same on/off state) and were tuned alike
(the same tuner, budget, objective and runs). :func:`tuning_record` reads one set's record from its gains and
provenance; :func:`parity` lists every way the compared sets differ.
"""
from __future__ import annotations

from ..control import controllers
from ..tuning.box import gain_box


def addons(ctrl) -> dict:
    """The cascade's measurement add-ons of ``ctrl`` (filters, observer, feed-in: the sensing gains) and their
    values; 0 is off."""
    if ctrl.sensing is None:
        return {}
    g = ctrl.gains()
    return {f"{s.name}_{sfx}": float(g[f"{s.name}_{sfx}"]) for s in ctrl.sensing.gains for sfx in ("pos", "att")}


def tuning_record(ctrl) -> dict:
    """One set's record: its tuner, runs, problem, the names it tuned, those on the box's edge and the add-ons
    switched on. A set with no tuning provenance (the hand-set laws) has tuner ``"hand"``."""
    prov = ctrl.provenance or {}
    problem = prov.get("problem") or {}
    bounds = problem.get("bounds") or {}
    g = ctrl.gains()
    on = sorted(n for n, v in addons(ctrl).items() if v > 0)
    # the tuners' own box and edge rule (unit coordinates, log-scaled on (0, ∞)); the bounds are the provenance's
    edges = gain_box(ctrl, names=list(bounds), bounds=bounds).edges(g) if bounds else []
    return {"source": prov.get("source"), "tuner": prov.get("method", "hand"),
            "runs": prov.get("evaluations"), "scenarios": problem.get("scenarios"), "seeds": problem.get("seeds"),
            "objective": {k: problem.get(k) for k in ("effort", "chatter", "saturation", "chatter_limit",
                                                        "aggregate") if k in problem},
            "tuned": sorted(bounds), "n_tuned": len(bounds),
            "edge": [[n, side, b] for n, side, b in edges], "addons_on": on}


def parity(records) -> list:
    """Every way the compared sets (``{controller: tuning_record}``) are not like for like, as sentences; ``[]``
    when they fly the same add-ons and were tuned by the same tuner with the same budget, objective and
    scenarios."""
    out = []
    for key, what in (("addons_on", "add-ons switched on"), ("tuner", "tuner"), ("runs", "budget (runs)"),
                      ("scenarios", "tuning scenarios"), ("objective", "objective")):
        values = {c: r[key] for c, r in records.items()}
        if key == "runs" and _same_budget(values.values()):
            continue
        if len({repr(v) for v in values.values()}) > 1:
            out.append(f"{what} differ: " + "; ".join(f"{c} {_show(v)}" for c, v in values.items()))
    return out


#: runs used within this relative spread are one budget (a tuner on a wall clock stops a few runs either side)
BUDGET_SPREAD = 0.05


def _same_budget(runs):
    runs = list(runs)
    if any(r is None for r in runs):
        return all(r is None for r in runs)
    return max(runs) <= (1 + BUDGET_SPREAD) * min(runs)


def _show(v):
    if isinstance(v, list):
        return "none" if not v else ", ".join(map(str, v))
    if isinstance(v, dict):
        return ", ".join(f"{k} {x}" for k, x in v.items())
    return str(v)


def campaign_protocol(vehicles, names, gain_set="ga") -> dict:
    """``{vehicle: {"records": {controller: tuning_record}, "parity": [...]}}`` for the compared controllers
    ``names`` flown on ``vehicles`` with ``gain_set``."""
    out = {}
    for v in vehicles:
        recs = {c: tuning_record(controllers.get(c, tuned=gain_set, vehicle=v)) for c in names}
        out[v] = {"records": recs, "parity": parity(recs)}
    return out
