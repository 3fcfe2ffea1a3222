"""Re-tuning the shipped gain sets (``afotis retune``): the paper's objective on S1 and the robust ensemble
of every vehicle (S5, S5-uncertain, S5-fast), warm starts, and the sets written with their provenance."""
from __future__ import annotations

import json
import time
from pathlib import Path

from .. import tuning
from ..control import controllers
from ..errors import ParameterError
from .reproduce import COMPARED

#: The paper's vehicle: full S1, seed 0, cost Σ IAE + 0.01 effort + w_c Σ_j CI_j (derivations/08);
#: FOTISMC with w_c = 0.05, warm-started (see :func:`warm_start`): at 0.1 from the defaults it missed the
#: position goal (Σ IAE 0.811, chattering ≤ 0.48 /s), at 0.1 warm-started it reached 0.706, at 0.05 0.696.
PAPER_TUNING = {"scenario": "S1", "chatter": 0.1, "chatter_of": {"fotismc": 0.05}}


#: Robust tuning (every vehicle, the GA route): an ensemble of S5 (noise, delay, motors) and S5-uncertain
#: (±20 % mass and inertia) over ``seeds`` seeds each, plus S1 on the paper's vehicle; the mean of the runs'
#: costs Σ IAE + 0.01 effort + w_c Σ_j CI_j + w_s (Σ_j sat_j + time of k̂ at its cap). The regularisation
#: widths, the measurement-filter cutoffs and the adaptation's dead zone and leakage are tuned with the gains,
#: inside :data:`REGULARISATION_BOUNDS` (derivations/08, "Robust tuning").
ROBUST_TUNING = {"seeds": 2, "aggregate": "mean", "chatter": 0.1, "chatter_limit": 0.9, "saturation": 10.0,
                 "ga_budget": 1000, "pop_size": 50}


REGULARISATION_BOUNDS = {"fc_pos": (5.0, 100.0), "fc_att": (5.0, 100.0), "fe_pos": (0.05, 20.0),
                         "fe_att": (0.05, 20.0), "delta_pos": (1e-4, 0.05),
                         "delta_att": (1e-4, 0.05), "eps_pos": (0.01, 1.0), "eps_att": (0.01, 1.0),
                         "dead_zone_pos": (0.01, 1.0), "dead_zone_att": (0.01, 1.0),
                         "leakage_pos": (0.01, 1.0), "leakage_att": (0.01, 1.0), "wn_cmd": (8.0, 40.0),
                         "ff_cmd": (0.0, 1.0), "emax_pos": (0.05, 5.0), "fo_pos": (0.2, 20.0),
                         "fo_att": (0.2, 20.0)}


def robust_runs(vehicle, seeds):
    """The (scenario, seed) runs of the robust-tuning ensemble of ``vehicle``: S5 and S5-uncertain for each
    seed, S5-fast (a 1.6 m step, a 1.6 m/s circle) for the first, and (paper's vehicle) S1 for the first."""
    runs = [(s, seed) for s in ("S5", "S5-uncertain") for seed in seeds] + [("S5-fast", seeds[0])]
    return tuple(([("S1", seeds[0])] if vehicle == "paper" else []) + runs)


def robust_weights(vehicle, runs):
    """Per run of :func:`robust_runs`, its weight in the mean: on the paper's vehicle S1 counts as much as the
    S5 runs together (with weight 1 the mean gave S1's accuracy away for S5's smoothness: Σ position IAE
    0.67 → 2.36), elsewhere every run 1 (``None``)."""
    if vehicle != "paper":
        return None
    n_s5 = sum(1 for s, _ in runs if s != "S1")
    return tuple(float(n_s5) if s == "S1" else 1.0 for s, _ in runs)


#: where a regularisation setting starts when the start set has none inside its bounds (a filter nearly off,
#: widths near their lower bounds, derivations/01's command filter without its acceleration feed-forward, the error
#: saturation at 0.5 m, active on S5's 1 m steps: nearly off, its gradient is 0 where it starts and the NLP
#: never finds it; measured on the Crazyflie's AFOTISMC ensemble, from 2 m the NLP ended at 3.07, from 0.5 m
#: at 2.99, derivations/08)
REGULARISATION_START = {"fc": 100.0, "fe": 1.0, "delta": 1e-3, "eps": 0.05, "dead_zone": 0.05, "leakage": 0.05,
                        "wn_cmd": 40.0, "ff_cmd": 0.0, "emax": 0.5, "fo": 2.0, "dc": 0.5}


#: The deployed protocol (derivations/09, "Two protocols"): every compared law in the same cascade, every
#: add-on on and tuned (the command and measurement filters, the observer and its disturbance feed-in, the
#: law's own widths), by one tuner with one budget on the robust ensemble (:func:`robust_problem`), each law
#: starting from its paper-protocol set (``iae``: the GA's S1 set for the paper's objective, add-ons off) with
#: the add-ons at :data:`REGULARISATION_START`. The z and yaw ratios stay 1 for every law.
DEPLOYED = {"method": "cmaes", "budget": 3000, "start": "iae", "bounds": {"dc_pos": (0.0, 1.0), "dc_att": (0.0, 1.0)}}


#: vehicles whose robust tuning keeps the features their shipped sets have switched off (a switch gain at 0)
#: off: the Crazyflie's generated AFOTISMC step must stay within 2,000 M4F instructions (docs/codegen.md), and
#: the position estimate (~32) and the error saturation (~450, three tanh) would take it past that
HOLD_SWITCHES_OFF = ("crazyflie",)


def held_off(name, vehicle):
    """The regularisation settings of controller ``name`` that robust tuning on ``vehicle`` holds at 0: on a
    vehicle of :data:`HOLD_SWITCHES_OFF`, those its shipped set has at 0."""
    if vehicle not in HOLD_SWITCHES_OFF:
        return ()
    shipped = controllers.get(name, vehicle=vehicle)
    off = set(shipped.switches_off())
    return tuple(n for n in REGULARISATION_BOUNDS if n in off)


def robust_problem(name, vehicle="paper", seed=0, start=None, seeds=None, saturation=None, more_bounds=None):
    """The robust :class:`~afotis_casadi.tuning.TuningProblem` of controller ``name`` on ``vehicle``: the
    controller's tunable gains and its regularisation settings (:data:`REGULARISATION_BOUNDS`) over the
    ensemble :func:`robust_runs`, warm-started from ``start`` (settings outside their bounds start at
    :data:`REGULARISATION_START`; those :func:`held_off` held at 0). ``saturation`` replaces
    :data:`ROBUST_TUNING`'s weight of the time at the limits (0 for the NLP, which cannot differentiate a
    fraction of time); ``more_bounds`` adds settings to tune with their bounds (the deployed protocol's
    feed-in)."""
    rt = ROBUST_TUNING
    ctrl = controllers.get(name, tuned=False)
    held = held_off(name, vehicle)
    extra = {n: b for n, b in {**REGULARISATION_BOUNDS, **(more_bounds or {})}.items()
             if n in ctrl.gain_names and n not in held}
    names = tuple(n for n, gs in ctrl.gain_specs() if gs.tunable) + tuple(extra)
    start = {k: v for k, v in (start or {}).items() if k in ctrl.gain_names}
    start.update(dict.fromkeys(held, 0.0))
    for n, (lo, hi) in extra.items():
        if not lo <= start.get(n, -1.0) <= hi:
            start[n] = REGULARISATION_START[n if n.endswith("_cmd") else n.rsplit("_", 1)[0]]
    seeds = tuple(range(seed, seed + (seeds or rt["seeds"])))
    runs = robust_runs(vehicle, seeds)
    return tuning.TuningProblem(name, start=start, scenarios=tuple(dict.fromkeys(s for s, _ in runs)), seeds=seeds,
                                runs=runs, vehicle=vehicle, chatter=rt["chatter"],
                                saturation=rt["saturation"] if saturation is None else saturation,
                                chatter_limit=rt["chatter_limit"],
                                aggregate=rt["aggregate"], names=names, bounds=extra,
                                weights=robust_weights(vehicle, runs))


def deployed_problem(name, seed=0):
    """The deployed protocol's problem for controller ``name`` on the paper's vehicle (:data:`DEPLOYED`)."""
    start = controllers.get(name, tuned=DEPLOYED["start"]).gains()
    for n in (*REGULARISATION_BOUNDS, *DEPLOYED["bounds"]):  # the add-ons start where every law's start
        start.pop(n, None)
    return robust_problem(name, "paper", seed, start=start, more_bounds=DEPLOYED["bounds"])


def retune_deployed(out_dir=None, evaluator=None, seed=0, progress=None, controllers_=None, budget=None):
    """Tune every compared controller by the deployed protocol (:func:`deployed_problem`, one tuner and one
    budget for all) and write ``<name>.deployed.json`` into ``out_dir`` (default: the package's shipped sets)."""
    out_dir = Path(out_dir or controllers.tuned_path("x").parent)
    out_dir.mkdir(parents=True, exist_ok=True)
    budget = budget or DEPLOYED["budget"]
    written = []
    for c in controllers_ or COMPARED:
        t0 = time.perf_counter()
        problem = deployed_problem(c, seed)
        r = tuning.tune_cmaes(problem, budget=budget, seed=seed, evaluator=evaluator, progress=progress)
        command = (f"afotis retune --protocol deployed --seed {seed} --controllers {c}"
                   + (f" --budget {budget:g}" if budget != DEPLOYED["budget"] else ""))
        written.append(_write_set(out_dir / f"{c}.deployed.json", c, DEPLOYED["method"], r, t0, seed, command,
                                  progress, protocol="deployed"))
    return written


def _write_set(path, name, method, r, t0, seed, command, progress=None, **more):
    """Write a tuned set ``{"controller", "gains", "provenance"}`` of tuning result ``r`` to ``path``."""
    prov = {"method": method, **more, "cost": r.cost, "cost_default": r.cost_default, "evaluations": r.evaluations,
            "wall_s": time.perf_counter() - t0, "problem": r.problem, "seed": seed,
            "date": time.strftime("%Y-%m-%d", time.gmtime()), "command": command}
    path.write_text(json.dumps({"controller": name, "gains": r.gains, "provenance": prov}, indent=2,
                               default=float) + "\n")
    if progress:
        progress(f"{name} {more.get('protocol', method)}: cost {r.cost_default:.4g} -> {r.cost:.4g} "
                 f"({r.evaluations:.0f} evaluations, {r.wall:.0f} s) -> {path}")
    return path


def _shipped(name, out_dir, vehicle):
    path = Path(out_dir) / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else controllers.tuned_gains(name, vehicle=vehicle)


def warm_start(name, out_dir, vehicle):
    """FOTISMC and AFOTISMC share the surface and reaching law (only ``k → k̂`` differs), so one starts from
    the other's tuned set: its shared gains centre the box and seed the first population.

    * Per vehicle, AFOTISMC starts from the vehicle's FOTISMC. Measured: from the hand-set defaults the GA
      ended above FOTISMC's S5 cost on both vehicles (Crazyflie 4.60 vs 4.27) and slower on rotorpy's step
      than SE3.
    * On the paper's vehicle, FOTISMC starts from AFOTISMC's shared gains and its own shipped ``k``.
      Measured: from the hand-set defaults S1 Σ position IAE 0.811 (goal 0.70); warm-started 0.696.

    Other controllers start from the hand-set defaults."""
    if vehicle != "paper" and name == "afotismc":
        src, own = _shipped("fotismc", out_dir, vehicle), None
    elif vehicle == "paper" and name == "fotismc":
        src, own = _shipped("afotismc", out_dir, vehicle), _shipped("fotismc", out_dir, vehicle)
    else:
        return None
    if src is None:
        return None
    names = set(controllers.get(name, tuned=False).gain_names)
    start = {k: v for k, v in src["gains"].items() if k in names}
    if own is not None:
        start.update({k: v for k, v in own["gains"].items() if k in names and k not in start})
    return start


#: files of the methods' sets: ``<name>.json`` is the default (GA) set
SET_SUFFIX = {"ga": "", "nlp": ".nlp", "cmaes": ".cmaes"}


#: the NLP route's settings in :func:`retune`: budget (forward-run equivalents), starts, screening
NLP_RETUNE = {"budget": 600, "starts": 1, "screen": 0}


def retune(out_dir=None, methods=("ga",), evaluator=None, seed=0, progress=None, nlp_budget=None,
           ga_budget=None, vehicle="paper", controllers_=None):
    """Re-tune every compared controller on the robust problem (:func:`robust_problem`: S5 and S5-uncertain
    over two seeds, plus S1 on the paper's vehicle, the regularisation settings with the gains) and write
    ``<name>.json`` (GA), ``<name>.cmaes.json`` and ``<name>.nlp.json`` into ``out_dir`` (default: the
    package's shipped sets for ``vehicle``).

    Every method starts from the same point (:func:`warm_start` for FOTISMC/AFOTISMC, else the controller's
    shipped set) and minimises the same cost, except that the NLP's has no time-at-saturation term (it is
    not differentiable; the chattering hinge stands in for it).
    """
    for m in methods:
        if m not in SET_SUFFIX:
            raise ParameterError(f"unknown tuning method {m!r} (known: {', '.join(SET_SUFFIX)})")
    out_dir = Path(out_dir or controllers.tuned_path("x", vehicle=vehicle).parent)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    ga_budget = ga_budget or ROBUST_TUNING["ga_budget"]
    for c in controllers_ or COMPARED:
        own = _shipped(c, out_dir, vehicle)
        start = warm_start(c, out_dir, vehicle) or (own["gains"] if own else None)
        for m in methods:
            t0 = time.perf_counter()
            problem = robust_problem(c, vehicle, seed, start=start, saturation=0.0 if m == "nlp" else None)
            if m == "ga":
                r = tuning.tune_ga(problem, budget=ga_budget, seed=seed, evaluator=evaluator, progress=progress,
                                   pop_size=ROBUST_TUNING["pop_size"])
            elif m == "cmaes":
                r = tuning.tune_cmaes(problem, budget=ga_budget, seed=seed, evaluator=evaluator, progress=progress)
            else:
                r = tuning.tune_nlp(problem, budget=nlp_budget or NLP_RETUNE["budget"], starts=NLP_RETUNE["starts"],
                                    screen=NLP_RETUNE["screen"], seed=seed, evaluator=evaluator, progress=progress)
            command = (f"afotis retune --methods {m} --seed {seed} --controllers {c}"
                       + (f" --vehicle {vehicle}" if vehicle != "paper" else ""))
            written.append(_write_set(out_dir / f"{c}{SET_SUFFIX[m]}.json", c, m, r, t0, seed, command, progress))
    return written
