"""`afotis tune`, `reproduce`, `retune`: many runs through the batch evaluator."""
from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

from ..control import designs
from ..errors import ParameterError
from .common import _csv_list, _nonneg_int, _parse_bounds, _positive_float, _say, add_command, load_gains_file
from .options import (
    batch_options,
    compile_option,
    controller_option,
    gain_set_option,
    moments_option,
    scenario_option,
    seed_count_option,
    vehicle_option,
    vehicles_option,
)


def _add_tune(sub):
    p = add_command(sub, "tune", cmd_tune)
    controller_option(p)
    p.add_argument("--objective", choices=["flight", "paper"], default="flight",
                   help="flight (default): the robust ensemble the shipped sets are tuned on; paper: S1, "
                        "Σ IAE + w·effort (derivations/08)")
    scenario_option(p, several=True, help_text="scenario, or a comma-separated list (replaces the objective's runs)")
    p.add_argument("--method", choices=["nlp", "ga", "cmaes"], default="nlp")
    p.add_argument("--from", dest="start_from", choices=["tuned", "hand"], default="tuned",
                   help="start from the shipped set for --vehicle (default, what simulate flies) or the "
                        "hand-set defaults")
    p.add_argument("--horizon", type=_positive_float, help="seconds of each run (default: the full path)")
    p.add_argument("--budget", type=float,
                   help="closed-loop runs (nlp: a gradient counts 3); default nlp 600, "
                        "ga and cmaes 1250 gain sets")
    p.add_argument("--seed", type=_nonneg_int, default=0,
                   help="seed of the tuner (GA operators, CMA-ES sampler, screening) and of the disturbances")
    p.add_argument("--seeds", help="comma-separated disturbance seeds to sum the cost over (default: --seed)")
    p.add_argument("--aggregate", choices=["sum", "mean", "max"],
                   help="how the runs combine: sum, mean, or max = the worst case (default: the objective's)")
    p.add_argument("--starts", type=int, default=1, help="nlp: IPOPT starts (first = the start set)")
    p.add_argument("--wall", type=_positive_float, help="nlp: seconds for the whole tuning (with --budget, whichever "
                                                        "ends first)")
    p.add_argument("--screen", type=int, default=0,
                   help="nlp: Sobol points evaluated first; the extra starts are the best of them")
    p.add_argument("--prefix", type=_positive_float,
                   help="nlp: horizon continuation, IPOPT first on the first PREFIX seconds of every run, then "
                        "judged (and continued while budget and wall remain) on the whole runs (derivations/08)")
    p.add_argument("--watch", action="store_true",
                   help="nlp with --prefix: fly the prefix stage's point on the whole runs every few iterations "
                        "and end the stage when that stops improving")
    p.add_argument("--pop-size", type=int, help="ga / cmaes: population size (default ga 50, cmaes 4 + 3 ln n)")
    p.add_argument("--sigma0", type=_positive_float,
                   help="cmaes: initial step size in the box's unit-cube coordinates (default 0.3; 0.05 refines "
                        "around the start)")
    p.add_argument("--effort", type=float, default=0.01, help="weight of ∫(U1−mg)²+U2²+U3²+U4² dt (default 0.01)")
    p.add_argument("--chatter", type=float,
                   help="weight of the summed chattering index Σ_j TV_j/(T U_j,max) (default: the objective's)")
    p.add_argument("--saturation", type=float,
                   help="weight of the fraction of time at the input limits (default: the objective's; "
                        "ga and cmaes only)")
    p.add_argument("--saturation-limit", type=float, metavar="FRACTION",
                   help="ga / cmaes: count only each input's time at its limit beyond FRACTION (e.g. 0.01: a soft "
                        "bound of 1 %%)")
    p.add_argument("--rotor-saturation", type=float, default=0.0, metavar="W",
                   help="ga / cmaes: weight of the fraction of time with a rotor at a bound of its thrust range "
                        "(beyond --saturation-limit when given; vehicles with rotors; default 0)")
    vehicle_option(p, params=False)
    p.add_argument("--gains", help="JSON file of starting gains ({name: value} or {\"gains\": {...}})")
    p.add_argument("--tune", help="comma-separated gains to tune (default: the objective's)")
    p.add_argument("--bound", action="append", default=[], metavar="NAME=LO:HI", help="search bounds of a gain")
    p.add_argument("--weight", action="append", default=[], metavar="SCENARIO=W",
                   help="weight of every run of SCENARIO in the sum or mean (default: the objective's; the flight "
                        "objective weighs the paper vehicle's S1 as all its S5 runs together)")
    batch_options(p, workers=1)
    compile_option(p)
    moments_option(p)
    p.add_argument("--out", required=True, help="output folder (written only when tuning succeeded)")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")


def _parse_weights(items):
    out = {}
    for item in items:
        name, sep, w = item.partition("=")
        try:
            value = float(w)
        except ValueError:
            value = None
        if not sep or value is None or not math.isfinite(value) or value <= 0:
            raise ParameterError(f"--weight expects SCENARIO=W with W a positive number, got {item!r}")
        out[name.strip()] = value
    return out


def _weighted(problem, weights):
    """``problem`` with the runs of each scenario in ``weights`` weighted so (``--weight``)."""
    if not weights:
        return problem
    cases = problem.cases
    unknown = sorted(set(weights) - {s for s, _ in cases})
    if unknown:
        raise ParameterError(f"--weight {unknown[0]}: no run of that scenario in the objective (its runs: "
                             f"{', '.join(dict.fromkeys(s for s, _ in cases))})")
    if problem.aggregate == "max":
        raise ParameterError("--weight weighs runs in the sum or the mean, not with --aggregate max")
    base = problem.weights or (1.0,) * len(cases)
    return dataclasses.replace(problem, weights=tuple(weights.get(s, w) for (s, _), w in zip(cases, base)))


def _tune_problem(args, key, ctrl, start, seeds):
    """The :class:`TuningProblem` the options describe (see ``afotis tune --help``)."""
    problem = _weighted(_tune_problem_unweighted(args, key, ctrl, start, seeds), _parse_weights(args.weight))
    if args.saturation_limit is not None:
        if args.method == "nlp":
            raise ParameterError("--saturation-limit bounds the time at a limit, which the NLP cannot differentiate: "
                                 "use --method cmaes or ga")
        problem = dataclasses.replace(problem, saturation_limit=args.saturation_limit)
    if args.rotor_saturation:
        problem = dataclasses.replace(problem, rotor_saturation=args.rotor_saturation)
    return problem


def _tune_problem_unweighted(args, key, ctrl, start, seeds):
    from .. import tuning
    from ..report import retune
    derivative_free = args.method != "nlp"
    bounds = _parse_bounds(args.bound)
    names = tuple(_csv_list(args.tune, "--tune")) if args.tune else None
    if args.objective == "flight" and not args.scenario:
        rp = retune.robust_problem(key, args.vehicle, seeds[0], start=start)
        sat = args.saturation if args.saturation is not None else (rp.saturation if derivative_free else 0.0)
        runs = rp.runs if not args.seeds else retune.robust_runs(args.vehicle, tuple(seeds))
        aggregate = args.aggregate or rp.aggregate
        return dataclasses.replace(
            rp, start=rp.start, horizon=args.horizon, effort=args.effort, jit=not args.no_compile,
            chatter=rp.chatter if args.chatter is None else args.chatter, saturation=sat,
            aggregate=aggregate, names=names or rp.names, runs=runs,
            # the objective's own bounds of the gains tuned (a --tune list may leave some of its settings fixed)
            bounds={**{k: v for k, v in rp.bounds.items() if k in (names or rp.names)}, **bounds},
            weights=None if aggregate == "max" else retune.robust_weights(args.vehicle, runs), moments=args.moments)
    return tuning.TuningProblem(key, start=start,
                                scenarios=tuple(_csv_list(args.scenario or "S1", "--scenario")),
                                seeds=tuple(seeds), horizon=args.horizon, effort=args.effort, names=names,
                                bounds=bounds, jit=not args.no_compile, vehicle=args.vehicle,
                                chatter=args.chatter or 0.0, saturation=args.saturation or 0.0,
                                aggregate=args.aggregate or "sum", moments=args.moments)


def cmd_tune(args):
    """tune a controller's gains: IPOPT through the rolled-out loop, CMA-ES or a GA

    Tune a controller's gains (derivations/08). The default objective, flight, is the one the shipped sets are
    tuned on: the mean over S5 and S5-uncertain (two seeds; and S1, weighted as all of them, on the paper's
    vehicle) of Σ IAE + w·effort + chattering terms, with the regularisation settings tuned too. --objective
    paper is S1's Σ IAE + w·effort;
    --scenario picks runs yourself. nlp: IPOPT with exact gradients of the law that flies; cmaes: CMA-ES; ga:
    pymoo's genetic algorithm (both on the true cost, paper budget 1250). Starts from the set `afotis simulate`
    flies (the shipped one for --vehicle) unless --gains or --from hand. Writes gains.json (accepted by `afotis
    simulate --gains`), result.json, history.csv and history.png, only when tuning succeeded.
    """
    from .. import tuning
    from ..control import controllers
    from ..files import check_output_folder
    from ..sim import batch
    out = check_output_folder(args.out)
    seeds = _csv_list(args.seeds, "--seeds", int) if args.seeds else [args.seed]
    if any(s < 0 for s in seeds):
        raise ParameterError(f"--seeds must be non-negative integers, got {args.seeds!r}")
    budget = args.budget if args.budget is not None else (600 if args.method == "nlp" else 1250)
    tuning._check_budget(budget)
    from ..tuning.nlp import check_multistart
    check_multistart(args.starts, args.screen, budget, prefix="--")
    if args.pop_size is not None and args.pop_size < 2:
        raise ParameterError(f"--pop-size must be >= 2, got {args.pop_size}")
    if args.sigma0 is not None and (args.method != "cmaes" or args.sigma0 > 1):
        raise ParameterError(f"--sigma0 is CMA-ES's initial step in (0, 1]; got {args.sigma0:g} with --method "
                             f"{args.method}")
    hand = controllers.get(args.controller, tuned=False)
    key = hand.provenance.get("design", hand.name)  # a user's design is rebuilt from its file in every worker
    flown = controllers.get(args.controller, tuned=args.start_from == "tuned", vehicle=args.vehicle)
    if args.gains:
        start, source = load_gains_file(args.gains, hand), f"gains file {args.gains}"
    else:
        start = flown.gains() if args.start_from == "tuned" else {}
        pv = flown.provenance
        source = "hand-set defaults" if args.start_from == "hand" or "method" not in pv else \
            f"the shipped {pv['method']} set for {args.vehicle} ({pv.get('date', 'undated')}, what simulate flies)"
    problem = _tune_problem(args, key, hand, start, seeds)
    if args.method == "nlp":
        tuning.check_nlp(problem)  # one line before any graph is built
        if args.prefix is not None:
            from ..tuning.continuation import check_prefix
            check_prefix(problem, args.prefix)
        elif args.watch:
            raise ParameterError("--watch watches the horizon continuation: give --prefix SECONDS with it")
    elif args.prefix is not None or args.watch:
        flag = "--prefix" if args.prefix is not None else "--watch"
        raise ParameterError(f"{flag} is for the NLP's horizon continuation; --method {args.method} takes no {flag}")
    pop = args.pop_size or (50 if args.method == "ga" else None)
    if args.method == "ga" and budget < pop:
        raise ParameterError(f"--budget {budget:g} must be at least one population (--pop-size {pop})")
    progress = _say(args)
    with batch.Evaluator(workers=args.workers, dask=args.dask) as ev:
        if progress:
            progress(f"tuning {hand.name} ({args.method}, objective "
                     f"{'custom' if args.scenario else args.objective}) from: {source}")
        if args.method == "nlp":
            result = tuning.tune_nlp(problem, budget=budget, starts=args.starts, seed=args.seed, evaluator=ev,
                                     progress=progress, screen=args.screen, wall=args.wall,
                                     prefix=args.prefix, watch=args.watch)
        elif args.method == "cmaes":
            result = tuning.tune_cmaes(problem, budget=int(budget), pop_size=pop, seed=args.seed, evaluator=ev,
                                       progress=progress, **({"sigma0": args.sigma0} if args.sigma0 else {}))
        else:
            result = tuning.tune_ga(problem, budget=int(budget), pop_size=pop, seed=args.seed,
                                    evaluator=ev, progress=progress)
        result.details["active_bounds"] = tuning.active_bounds(problem, result.gains, result.cost, ev,
                                                               user_bounds=_parse_bounds(args.bound))
    result.details["provenance"] = {"command": "afotis " + " ".join(args.argv), "start": source,
                                    **({"design": designs.record(hand)} if designs.record(hand) else {})}
    result.write(out)
    if args.json:
        print(result.to_json())
    else:
        print(f"{args.method} tuning of {hand.name} on {', '.join(f'{s}/{k}' for s, k in problem.cases)} "
              f"({problem.aggregate}), horizon {args.horizon or 'full'}"
              f"{f' (the first {args.prefix:g} s first)' if args.prefix else ''}, from {source}: cost "
              f"{result.cost_default:.6g} (start) -> {result.cost:.6g}, {result.evaluations:.1f} evaluations, "
              f"{result.wall:.1f} s")
        defaults = problem.cascade.gains()
        for n in problem.box.names:
            lo, hi = problem.box.as_dict()[n]
            print(f"  {n:<14} {defaults[n]:10.5g} -> {result.gains[n]:10.5g}   [{lo:g}, {hi:g}]")
        for a in result.details["active_bounds"]:
            why = ("the cost falls beyond it: the box, not the law, set this gain" if a["slope"] == "outward"
                   else "the cost rises beyond it")
            print(f"  on its {a['side']} bound: {a['name']} = {a['bound']:g} ({a['set_by']}); {why}"
                  + (f"; widen it with --bound {a['name']}=LO:HI" if a["slope"] == "outward" else ""),
                  file=sys.stderr if a["slope"] == "outward" and a["set_by"] == "default box" else sys.stdout)
        print(f"wrote {out}/gains.json, result.json, history.csv, history.png "
              f"(use: afotis simulate --controller {key} --gains {out}/gains.json)")
    return 0


def _add_reproduce(sub):
    p = add_command(sub, "reproduce", cmd_reproduce)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quick", action="store_true", help="shortened campaign (20 s paths, 4 seeds) for CI")
    seed_count_option(p, help_text="S2 Monte Carlo seeds (default 100; 4 with --quick)")
    gain_set_option(p, lead="gains")
    vehicles_option(p, "comma-separated vehicles of the S5 section (default: every preset); S1–S4 are the "
                       "paper's vehicle")
    p.add_argument("--controllers", help="comma-separated controllers flown beside the paper's four in the S1, S2, "
                                         "S3 and S5 tables: your designs FILE.py:FACTORY or other registered names "
                                         "(the claims compare the paper's four, which are always flown)")
    batch_options(p, workers=2)


def cmd_reproduce(args):
    """rerun the paper's evaluation (S1–S4, and S5 on every vehicle) and write report.md

    Fly SMC, FOGSMC, FOTISMC and AFOTISMC with their shipped tuned gains through S1, S2 (Monte Carlo), S3
    (ground effect off/on), S4 (α sweep) and S5 (real vehicles: noise, delay, motors); write DIR/report.md with
    tables, the paper's claims and verdicts, figures, results.json and the exact settings.
    """
    import time

    from ..control import controllers
    from ..report import markdown, reproduce
    from ..sim import batch

    t0 = time.perf_counter()
    out = Path(args.out)
    from ..files import atomic_folder, check_output_folder
    check_output_folder(args.out)
    from ..model import vehicles
    plan = reproduce.Plan.quick() if args.quick else reproduce.Plan()
    if args.n_seeds is not None:
        plan = dataclasses.replace(plan, s2_seeds=tuple(range(args.n_seeds)))
    if args.controllers is not None:
        extra = []
        for c in _csv_list(args.controllers, "--controllers"):
            controllers.get(c, tuned=False)  # an unknown name or a broken design is named before any run
            extra.append(designs.normalise(c) if designs.is_spec(c) else c)
        plan = dataclasses.replace(plan, extra=tuple(extra))
    if args.vehicles is not None:
        chosen = tuple(_csv_list(args.vehicles, "--vehicles"))
        for v in chosen:
            vehicles.params(v)
        plan = dataclasses.replace(plan, s5_vehicles=chosen)
    say = _say(args) or (lambda text: None)
    with batch.Evaluator(workers=args.workers, dask=args.dask) as ev:
        say(f"reproduce: {'quick' if args.quick else 'full'} campaign on {ev.backend} ({ev.workers} workers)")
        results = reproduce.campaign(plan, ev, args.gain_set,
                                     progress=None if args.quiet else batch.progress_counter("runs"))
        results["S1_other_sets"] = reproduce.other_sets(plan, ev, args.gain_set)
        extra = markdown.other_sets_section(results["S1_other_sets"], results, args.gain_set)
        say("reproduce: S5, real vehicles")
        results["S5"] = reproduce.s5_campaign(plan, ev, args.gain_set,
                                              progress=None if args.quiet else batch.progress_counter("S5 runs"))
        extra += markdown.s5_section(results["S5"], plan)
        say("reproduce: the claims under the paper's and the deployed protocol")
        results["protocols"] = reproduce.protocol_campaigns(
            plan, ev, progress=None if args.quiet else batch.progress_counter("protocol runs"))
        if all(controllers.tuned_gains(c, "deployed") is not None for c in ("afotismc", "fotismc")):
            say("reproduce: ablation")
            results["ablation"] = reproduce.ablation_campaign(
                plan, ev, progress=None if args.quiet else batch.progress_counter("ablation runs"))
    say("reproduce: time series for the figures")
    ser = reproduce.series(plan, args.gain_set)
    from ..report import failures
    failed = failures.campaign_failures(results, plan.s5_duration or markdown.S5_DURATION)
    ser["failed"] = {c: dict((s, w) for s, w in e["failed"]) for c, e in failed.get("S2", {}).items()}
    ser["traces"] = reproduce.traces(plan, {c: list(f) for c, f in ser["failed"].items()}, args.gain_set)
    from ..report import environment
    with atomic_folder(out) as tmp:
        _, figs, wall = markdown.write_report(results, ser, tmp, plan, args.gain_set, t0=t0, extra=extra,
                                               environment=environment.record(args.argv), failed=failed)
    print(f"wrote {out / 'report.md'} ({len(figs)} figures, results.json) in {wall:.1f} s")
    return 0


def _add_retune(sub):
    p = add_command(sub, "retune", cmd_retune)
    p.add_argument("--out", help="folder (default: the package's shipped gains)")
    p.add_argument("--methods", help="comma-separated: ga, cmaes, nlp (default ga)")
    p.add_argument("--seed", type=_nonneg_int, default=0)
    vehicle_option(p, params=False)
    p.add_argument("--controllers", help="comma-separated subset of smc, fogsmc, fotismc, afotismc")
    p.add_argument("--protocol", choices=["robust", "deployed"], default="robust",
                   help="deployed: every law with every add-on tuned, one tuner and budget for all (the paper's "
                        "vehicle; writes <name>.deployed.json; --methods does not apply)")
    p.add_argument("--budget", type=float, help="deployed: gain sets per controller (default 3000)")
    batch_options(p, workers=2)


def cmd_retune(args):
    """regenerate the shipped tuned gains (robust ensemble; GA, CMA-ES, NLP)

    Tune SMC, FOGSMC, FOTISMC and AFOTISMC on the robust ensemble (S5 and S5-uncertain over two seeds, plus S1
    on the paper's vehicle; gains and regularisation settings) with each of --methods; write <name>.json (ga),
    <name>.cmaes.json, <name>.nlp.json.
    """
    from ..model import vehicles
    from ..report import reproduce, retune
    from ..sim import batch
    vehicles.params(args.vehicle)
    methods = _csv_list(args.methods or "ga", "--methods")
    for m in methods:
        if m not in retune.SET_SUFFIX:
            raise ParameterError(f"--methods: unknown method {m!r} (known: {', '.join(retune.SET_SUFFIX)})")
    ctrls = _csv_list(args.controllers, "--controllers") if args.controllers else None
    for c in ctrls or ():
        if c not in reproduce.COMPARED:
            raise ParameterError(f"--controllers: {c!r} is not a compared controller ({', '.join(reproduce.COMPARED)})")
    say = _say(args)
    if args.protocol == "deployed" and (args.vehicle != "paper" or args.methods):
        raise ParameterError("--protocol deployed tunes the paper's vehicle with CMA-ES: drop --vehicle and --methods")
    if args.budget is not None and (args.protocol != "deployed" or args.budget < 1):
        raise ParameterError(f"--budget {args.budget:g}: a positive number of gain sets, with --protocol deployed")
    with batch.Evaluator(workers=args.workers, dask=args.dask) as ev:
        if args.protocol == "deployed":
            paths = retune.retune_deployed(args.out, ev, args.seed, progress=say, controllers_=ctrls,
                                           budget=args.budget)
        else:
            paths = retune.retune(args.out, methods, ev, args.seed, progress=say, vehicle=args.vehicle,
                                  controllers_=ctrls)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _add_montecarlo(sub):
    p = add_command(sub, "montecarlo", cmd_montecarlo)
    controller_option(p)
    scenario_option(p, default="S2")
    seed_count_option(p, help_text="number of seeds (required)")
    p.add_argument("--first-seed", type=_nonneg_int, default=0, help="seeds first-seed … first-seed+N−1 (default 0)")
    p.add_argument("--duration", type=_positive_float, help="seconds of each run (default: the whole path)")
    gain_set_option(p)
    vehicle_option(p)
    compile_option(p)
    p.add_argument("--out", required=True, help="output folder (replaced atomically when the campaign is done)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    batch_options(p, workers=2)


def cmd_montecarlo(args):
    """one controller, one scenario, many seeds: distributions of the metrics

    Fly N seeds of a scenario (serially, on local processes or a Dask cluster) and write DIR/results.csv (one
    row per seed), DIR/summary.json (median, p5, p95, max per metric; the diverged runs and their seeds) and
    histograms and box plots. Metrics are computed right after each run, so memory does not grow with N.
    """
    import time

    from ..control import controllers
    from ..model import scenarios, vehicles
    from ..sim import batch, montecarlo
    if args.n_seeds is None:
        raise ParameterError("--n-seeds N is required: the number of seeds to fly")
    if args.params is not None:
        raise ParameterError("montecarlo flies the vehicle presets (--vehicle); --params is not supported here")
    from ..files import check_output_folder
    out = check_output_folder(args.out)
    scen = scenarios.get(args.scenario)
    vehicles.params(args.vehicle)
    ctrl = controllers.get(args.controller, tuned=args.gain_set, vehicle=args.vehicle)
    key = ctrl.provenance.get("design", ctrl.name)
    seeds = range(args.first_seed, args.first_seed + args.n_seeds)
    progress = None if args.quiet else batch.progress_bar(f"{ctrl.name} {scen.name}")
    t0 = time.perf_counter()
    with batch.Evaluator(workers=args.workers, dask=args.dask) as ev:
        rows = montecarlo.montecarlo_response(key, scen.name, seeds, vehicle=args.vehicle, duration=args.duration,
                                              gain_set=args.gain_set, evaluator=ev, progress=progress,
                                              jit=not args.no_compile)
        backend = ev.backend
    wall = time.perf_counter() - t0
    summary = montecarlo.summarise(rows)
    info = {"controller": ctrl.name, "scenario": scen.name, "vehicle": args.vehicle, "seeds": [seeds[0], seeds[-1]],
            "duration": args.duration, "gain_set": args.gain_set, "gains": ctrl.gains(),
            "gains_source": ctrl.provenance.get("source"), "backend": backend, "workers": args.workers,
            "wall_s": wall, "command": "afotis " + " ".join(args.argv),
            **({"design": designs.record(ctrl)} if designs.record(ctrl) else {})}
    figures = None
    if not args.no_plots:
        from ..analysis.plots import montecarlo_plot
        figures = montecarlo_plot(rows, title=f"{info.get('controller')} on {info.get('scenario')}")
    montecarlo.write(out, rows, summary, info, figures=figures)
    if args.json:
        print(json.dumps({**info, **summary}, indent=2, default=float))
        return 0
    m = summary["metrics"]
    print(f"{ctrl.name} on {scen.name} ({args.vehicle}), {summary['runs']} seeds, {len(summary['diverged'])} "
          f"diverged, {wall:.1f} s ({backend})")
    print(f"{'metric':<22} {'median':>10} {'p5':>10} {'p95':>10} {'max':>10}")
    for c in ["IAE_position", "IAE_psi"] + [f"chattering_{u}" for u in ("U2", "U3", "U4")] + \
             [f"reaching_time_{c}" for c in ("z", "psi")]:
        s = m[c]
        print(f"{c:<22} {s['median']:10.4g} {s['p5']:10.4g} {s['p95']:10.4g} {s['max']:10.4g}")
    for d in summary["diverged"][:10]:
        print(f"  diverged: seed {d['seed']}: {d['message']}")
    print(f"wrote {out}/results.csv, summary.json" + ("" if args.no_plots else ", histograms.png, boxplots.png"))
    return 0
