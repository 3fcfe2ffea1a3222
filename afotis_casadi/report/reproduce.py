"""The paper's evaluation campaign (derivations/09).

:func:`campaign` flies every controller through S1–S4 with its shipped tuned gains (batch evaluation:
parallel on one machine or on Dask), :func:`s5_campaign` the real vehicles, :func:`other_sets` the other gain
sets; :func:`series` flies the runs whose time series the figures need, and :func:`claims` compares AFOTISMC's
% changes with the paper's claims. :func:`afotis_casadi.report.markdown.write_report` writes ``report.md``,
``results.json`` and the figures; :func:`afotis_casadi.report.retune.retune` regenerates the shipped gains.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..control import controllers
from ..errors import SimulationDiverged
from ..model import scenarios, vehicles
from ..model.names import CHANNELS
from ..sim import batch, simulate
from ..sim.metrics import RunMetrics
from . import claims as _claims
from .failures import failure

#: The compared controllers (FOTISMC too: AFOTISMC without adaptation).
COMPARED = ("smc", "fogsmc", "fotismc", "afotismc")


ALPHAS = (0.1, 0.3, 0.5, 0.7, 0.9)


@dataclasses.dataclass(frozen=True)
class Plan:
    """What a campaign flies. ``duration=None`` = the whole path."""
    s1_duration: float | None = None
    s2_seeds: tuple = tuple(range(100))
    s2_duration: float | None = None
    s3_duration: float | None = None
    alphas: tuple = ALPHAS
    seed: int = 0
    s5_seeds: tuple = tuple(range(10))
    s5_duration: float | None = None
    s5_vehicles: tuple = ("paper", "crazyflie", "hummingbird")
    #: more controllers flown beside the compared four (S1, S2, S3, S5 tables): users' designs
    #: (``FILE.py:FACTORY``) or other registered ones; the claims still compare the paper's four
    extra: tuple = ()

    @property
    def controllers(self):
        """The compared controllers, then the extra ones asked for."""
        return COMPARED + tuple(c for c in self.extra if c not in COMPARED)

    @staticmethod
    def full():
        """The paper's campaign: full durations and seeds."""
        return Plan()

    @staticmethod
    def quick():
        """For CI and the notebook: 20 s of R155, 4 Monte Carlo seeds, 15 s of landing, three α, S5 2 × 12 s."""
        return Plan(s1_duration=20.0, s2_seeds=(0, 1, 2, 3), s2_duration=20.0, s3_duration=15.0,
                    alphas=(0.1, 0.5, 0.9), s5_seeds=(0, 1), s5_duration=12.0)


def gains_of(name, gain_set="ga") -> dict:
    """The gains a campaign uses for ``name``: the shipped tuned set, or the hand-set defaults."""
    return controllers.get(name, tuned=gain_set).gains()


def _jobs(plan: Plan, gain_set="ga", jit=True):
    jobs = {}
    for c in plan.controllers:
        g = gains_of(c, gain_set)
        jobs[("S1", c, plan.seed)] = batch.Job.make(c, "S1", plan.seed, g, duration=plan.s1_duration, jit=jit)
        for s in plan.s2_seeds:
            jobs[("S2", c, s)] = batch.Job.make(c, "S2", s, g, duration=plan.s2_duration, jit=jit)
        for ge in (False, True):
            jobs[("S3-GE" if ge else "S3", c, plan.seed)] = batch.Job.make(
                c, "S3", plan.seed, g, duration=plan.s3_duration, ground_effect=ge, jit=jit)
    g = gains_of("afotismc", gain_set)
    for a in plan.alphas:
        jobs[("S4", f"afotismc:alpha={a:g}", plan.seed)] = batch.Job.make(
            "afotismc", "S3", plan.seed, {**g, "alpha_pos": a, "alpha_att": a}, duration=plan.s3_duration,
            ground_effect=True, jit=jit)
    return jobs


def campaign(plan: Plan = Plan(), evaluator=None, gain_set="ga", progress=None) -> dict:
    """Fly every run of ``plan`` (S1–S4) and summarise them.

    Parameters
    ----------
    plan : Plan
        Durations, seeds, α values and the controllers.
    evaluator : batch.Evaluator, optional
        Where the runs fly; default serial.
    gain_set : str
        The shipped set flown (``ga``, ``nlp``, ``iae``, ``hand``).
    progress : callable, optional
        ``progress(done, total)``.

    Returns
    -------
    dict
        ``{"runs": [...], "S1": {c: metrics}, "S2": {c: {"median", "p95", "samples", ...}}, "S3": {c: {"off",
        "on"}}, "S4": {α: metrics}}``, every metrics entry of the one run schema
        (:class:`~afotis_casadi.sim.metrics.RunMetrics`).
    """
    jobs = _jobs(plan, gain_set)
    keys = list(jobs)
    own = evaluator is None
    evaluator = evaluator or batch.Evaluator()
    try:
        results = evaluator.map([jobs[k] for k in keys], progress=progress)
    finally:
        if own:
            evaluator.close()
    runs = {k: r for k, r in zip(keys, results)}
    out = {"runs": [{"scenario": k[0], "controller": k[1], "seed": k[2], "job": dataclasses.asdict(jobs[k]),
                     **r.to_dict()} for k, r in runs.items()]}
    out["S1"] = {c: _metrics(runs[("S1", c, plan.seed)]) for c in plan.controllers}
    out["S2"] = {}
    for c in plan.controllers:
        rs = [runs[("S2", c, s)].or_infinite() for s in plan.s2_seeds]
        out["S2"][c] = {q: RunMetrics.percentile(rs, p).to_dict() for q, p in (("median", 50), ("p95", 95))}
        out["S2"][c]["samples"] = {kind: {n: [r[kind][n] for r in rs] for n in rs[0][kind]} for kind in ("IAE", "ISI")}
        out["S2"][c]["khat_max"] = max((r["khat_max"] for r in rs if r["khat_max"] is not None), default=None)
        out["S2"][c]["khat_at_cap"] = max((r["khat_at_cap"] for r in rs if r["khat_at_cap"] is not None),
                                          default=None)
        out["S2"][c]["diverged"] = [s for s, r in zip(plan.s2_seeds, rs) if r["diverged"]]
    out["S3"] = {c: {"off": _metrics(runs[("S3", c, plan.seed)]), "on": _metrics(runs[("S3-GE", c, plan.seed)])}
                 for c in plan.controllers}
    out["S4"] = {f"{a:g}": _metrics(runs[("S4", f"afotismc:alpha={a:g}", plan.seed)]) for a in plan.alphas}
    return out


def _metrics(r):
    """A run's metrics as the report keeps them (:meth:`~afotis_casadi.sim.metrics.RunMetrics.or_infinite`: a
    diverged run ranks last)."""
    return r.or_infinite().to_dict()


def claims(results, scenario="S1", failed=None) -> list:
    """Each claim against the campaign's ``scenario`` (``S1`` single run, ``S2`` medians):
    :func:`afotis_casadi.report.claims.judge` (``failed``: the campaign's failed runs)."""
    return _claims.judge(results, scenario, failed)


def series(plan: Plan, gain_set="ga"):
    """The runs the figures need, with full time series: S1 per controller, S3 off/on per controller.

    They are flown again here because batch jobs return metrics only (a 155 s series is ~70 MB to ship
    back from a worker). A diverged flight is reported in the tables; the figures leave it out.
    """

    def fly(ctrl, name, duration, ground):
        scen = scenarios.get(name)
        try:
            return simulate.Simulator.for_scenario(ctrl, scen, ground=ground, off=ctrl.switches_off()).run(
                duration=duration, disturbances=scen.with_seed(plan.seed))
        except SimulationDiverged:
            return None

    out = {"S1": {}, "S3": {}}
    for c in plan.controllers:
        ctrl = controllers.get(c, tuned=gain_set)
        r1 = fly(ctrl, "S1", plan.s1_duration, False)
        r3 = {"off": fly(ctrl, "S3", plan.s3_duration, False), "on": fly(ctrl, "S3", plan.s3_duration, True)}
        if r1 is not None:
            out["S1"][c] = r1
        if None not in r3.values():
            out["S3"][c] = r3
    return out


def traces(plan: Plan, failed_seeds=None, gain_set="ga", n_seeds=4, n_failed=2):
    """The time series the reviewer's figures need, flown here (batch jobs return metrics only):
    ``{"S2": {controller: {seed: result}}, "S5": {vehicle: {controller: result}}}``. S2: the first ``n_seeds``
    seeds and up to ``n_failed`` of the seeds a controller failed (``failed_seeds``: ``{controller: [seed,
    ...]}``, by the failure rule); S5: seed 0 of each vehicle. A flight that diverges is left out (the tables
    report it)."""
    failed = failed_seeds or {}
    out = {"S2": {}, "S5": {}}
    scen2 = scenarios.get("S2")
    for c in COMPARED:
        ctrl = controllers.get(c, tuned=gain_set)
        sim = simulate.Simulator.for_scenario(ctrl, scen2, off=ctrl.switches_off(), jit=True)
        first = list(plan.s2_seeds[:n_seeds])
        seeds = first + [s for s in failed.get(c, [])[:n_failed] if s not in first]
        out["S2"][c] = {}
        for seed in seeds:
            try:
                # every 10th step: a 155 s flight's full record is 60 MB, its figure needs no more
                out["S2"][c][seed] = sim.run(duration=plan.s2_duration, disturbances=scen2.with_seed(seed),
                                             record=10)
            except SimulationDiverged:
                pass
    scen5 = scenarios.get("S5")
    for v in plan.s5_vehicles:
        out["S5"][v] = {}
        for c in COMPARED:
            ctrl = controllers.get(c, tuned=gain_set, vehicle=v)
            try:
                # as s5_campaign's jobs fly it (the model's Euler torques)
                sim = simulate.Simulator.for_scenario(ctrl, scen5, params=vehicles.params(v), jit=True,
                                                      off=ctrl.switches_off())
                out["S5"][v][c] = sim.run(duration=plan.s5_duration, disturbances=scen5.with_seed(0), record=5)
            except SimulationDiverged:
                pass
    return out


def other_sets(plan: Plan, evaluator, gain_set="ga") -> dict:
    """S1 with every other gain set (``hand``, ``ga``, ``nlp``, ``iae``; those shipped for all four compared
    controllers): ``{set: {controller: metrics}}``. It separates tuning from structure, and the hand-set run
    is the reference of :func:`baseline_flags`."""
    others = [g for g in ("hand", "ga", "nlp", "iae") if g != gain_set
              and (g == "hand" or all(controllers.tuned_gains(c, g) is not None for c in COMPARED))]
    keys = [(g, c) for g in others for c in COMPARED]
    jobs = [batch.Job.make(c, "S1", plan.seed, gains_of(c, g), duration=plan.s1_duration, jit=True) for g, c in keys]
    sets = {g: {} for g in others}
    for (g, c), r in zip(keys, evaluator.map(jobs)):  # one batch: every worker busy
        sets[g][c] = _metrics(r)
    return sets


#: a baseline "does not track" a channel when its S1 IAE there is above this multiple of its hand-set value
#: and above :data:`TRACK_FLOOR` (a tenth of a unit·s: below that every controller tracks)
TRACK_FACTOR = 5.0


TRACK_FLOOR = 0.1


def baseline_flags(s1, hand) -> list:
    """The sanity check of the compared baselines (SMC, FOGSMC) on S1: ``[(controller, channel, IAE, hand IAE)]``
    for every channel whose IAE is above :data:`TRACK_FACTOR` × its hand-set value and :data:`TRACK_FLOOR`."""
    out = []
    for c in ("smc", "fogsmc"):
        if c not in s1 or c not in hand:
            continue
        for ch in CHANNELS:
            v, h = s1[c]["IAE"][ch], hand[c]["IAE"][ch]
            if v > TRACK_FLOOR and v > TRACK_FACTOR * h:
                out.append((c, ch, float(v), float(h)))
    return out


#: what S5 keeps of each seed's run (the failure rule and the claims read IAE, ISI and the duration)
S5_KEPT = ("IAE", "ISI", "chattering", "khat_max", "khat_at_cap", "duration", "diverged")
#: the :meth:`~afotis_casadi.sim.metrics.RunMetrics.row` columns of S5's table (median and max over the seeds)
S5_COLUMNS = ("IAE_position", "IAE_psi", "chattering_torques", "saturation_torques", "khat_max", "khat_at_cap")


def s5_campaign(plan: Plan, evaluator, gain_set="ga", progress=None) -> dict:
    """S5 (derivations/01) for every vehicle × controller over ``plan.s5_seeds``, each vehicle with its own shipped
    gains: ``{vehicle: {controller: {"median": …, "max": …, "diverged": [(seed, message)]}}}``."""
    keys, jobs, sources = [], [], {}
    for v in plan.s5_vehicles:
        for c in plan.controllers:
            ctrl = controllers.get(c, tuned=gain_set, vehicle=v)
            g, sources[(v, c)] = ctrl.gains(), ctrl.provenance.get("source")
            for s in plan.s5_seeds:
                keys.append((v, c, s))
                jobs.append(batch.Job.make(c, "S5", s, g, duration=plan.s5_duration, jit=True, vehicle=v,
                                           gain_set=gain_set))
    res = dict(zip(keys, evaluator.map(jobs, progress=progress)))
    out = {}
    for v in plan.s5_vehicles:
        out[v] = {}
        for c in plan.controllers:
            rs = [res[(v, c, s)] for s in plan.s5_seeds]
            ok = [r for r in rs if not r["diverged"]]
            summ = {"diverged": [[s, r["diverged"]] for s, r in zip(plan.s5_seeds, rs) if r["diverged"]],
                    "gains_source": sources[(v, c)],
                    "runs": {str(s): {k: r.get(k) for k in S5_KEPT}
                             for s, r in zip(plan.s5_seeds, rs)}}
            if ok:
                rows = [r.row() for r in ok]
                q = {k: [row[k] for row in rows if not math.isnan(row[k])] for k in S5_COLUMNS}
                summ["median"] = {k: float(np.median(x)) for k, x in q.items() if x}
                summ["max"] = {k: float(np.max(x)) for k, x in q.items() if x}
            out[v][c] = summ
    return out


#: the two protocols the claims are judged under (derivations/09, "Two protocols"): the gain set each flies
#: on the paper's vehicle. ``paper``: the laws as published (every add-on off), each tuned by the GA at the
#: paper's budget on S1 for the paper's objective. ``deployed``: every add-on on for every law, tuned by one
#: tuner with one budget on the robust ensemble (``afotis retune --protocol deployed``).
PROTOCOLS = {"paper": "iae", "deployed": "deployed"}


def protocol_campaigns(plan: Plan, evaluator, progress=None) -> dict:
    """S1–S4 and S5 on the paper's vehicle for the compared controllers under each protocol of
    :data:`PROTOCOLS` whose sets are shipped for all four: ``{protocol: {"gain_set", "runs", "S1", "S2", "S3",
    "S4", "S5"}}`` (the :func:`campaign` and :func:`s5_campaign` schema)."""
    out = {}
    own = dataclasses.replace(plan, extra=(), s5_vehicles=("paper",))
    for name, gs in PROTOCOLS.items():
        if not all(controllers.tuned_gains(c, gs) is not None for c in COMPARED):
            continue
        res = campaign(own, evaluator, gs, progress=progress)
        res["S5"] = s5_campaign(own, evaluator, gs)
        out[name] = {"gain_set": gs, **res}
    return out


#: AFOTISMC against itself (derivations/09, "Ablation"): each variant is a controller and gain overrides on
#: its set; the structural variants keep every other gain of the set
ABLATION = {"AFOTISMC": ("afotismc", {}),
            "adaptation frozen (k̂ = k0)": ("afotismc", {"gamma_a_pos": 1e-12, "gamma_a_att": 1e-12}),
            "FOTISMC (no adaptation, tuned alike)": ("fotismc", {}),
            # the integer-order twin: D^(α−1) → I¹ as α → 0 (the terminal integral surface), to the operator's band
            "integer order (α → 0: the integral)": ("afotismc", {"alpha_pos": 1e-6, "alpha_att": 1e-6}),
            "no disturbance feed-in": ("afotismc", {"dc_pos": 0.0, "dc_att": 0.0}),
            "no observer (nor feed-in)": ("afotismc", {"fo_pos": 0.0, "fo_att": 0.0, "dc_pos": 0.0, "dc_att": 0.0}),
            "no rate low-pass": ("afotismc", {"fc_pos": 0.0, "fc_att": 0.0}),
            "no complementary filter": ("afotismc", {"fe_pos": 0.0, "fe_att": 0.0})}


def _variant_gains(controller, overrides, gain_set, vehicle):
    ctrl = controllers.get(controller, tuned=gain_set, vehicle=vehicle)
    g = ctrl.gains()
    return {**g, **{k: v for k, v in overrides.items() if k in g}}, ctrl.provenance.get("source")


def ablation_campaign(plan: Plan, evaluator, gain_set="deployed", progress=None) -> dict:
    """Every :data:`ABLATION` variant on S1, the S2 seeds and S5 over every vehicle of the plan (the paper's
    vehicle with ``gain_set``, the others with their shipped sets): ``{variant: {"controller", "overrides",
    "S1": metrics, "S2": {"median", "samples", "failed"}, "S5": {vehicle: {"median", "samples"}}}}``.
    A variant whose override is not a gain of its controller drops it (FOTISMC has no adaptation)."""
    keys, jobs = [], []
    for label, (c, over) in ABLATION.items():
        g, _ = _variant_gains(c, over, gain_set, "paper")
        keys.append((label, "S1", None, plan.seed))
        jobs.append(batch.Job.make(c, "S1", plan.seed, g, duration=plan.s1_duration, jit=True))
        for s in plan.s2_seeds:
            keys.append((label, "S2", None, s))
            jobs.append(batch.Job.make(c, "S2", s, g, duration=plan.s2_duration, jit=True))
        for v in plan.s5_vehicles:
            gv, _ = _variant_gains(c, over, gain_set if v == "paper" else "ga", v)
            gs = gain_set if v == "paper" else "ga"
            for s in plan.s5_seeds:
                keys.append((label, "S5", v, s))
                jobs.append(batch.Job.make(c, "S5", s, gv, duration=plan.s5_duration, jit=True, vehicle=v,
                                           gain_set=gs))
    res = dict(zip(keys, evaluator.map(jobs, progress=progress)))
    out = {}
    for label, (c, over) in ABLATION.items():
        entry = {"controller": c, "overrides": over, "S1": _metrics(res[(label, "S1", None, plan.seed)])}
        rs = [res[(label, "S2", None, s)] for s in plan.s2_seeds]
        entry["S2"] = {"median": RunMetrics.percentile([r.or_infinite() for r in rs], 50).to_dict(),
                       "samples": _samples([r.or_infinite() for r in rs]),
                       "failed": [[s, w] for s, r in zip(plan.s2_seeds, rs) if (w := failure(r.to_dict()))]}
        entry["S5"] = {}
        for v in plan.s5_vehicles:
            rv = [res[(label, "S5", v, s)] for s in plan.s5_seeds]
            entry["S5"][v] = {"median": RunMetrics.percentile([r.or_infinite() for r in rv], 50).to_dict(),
                              "samples": _samples([r.or_infinite() for r in rv]),
                              "failed": [[s, w] for s, r in zip(plan.s5_seeds, rv) if (w := failure(r.to_dict()))]}
        out[label] = entry
    return out


def _samples(rs):
    return {kind: {n: [r[kind][n] for r in rs] for n in rs[0][kind]} for kind in ("IAE", "ISI")}
