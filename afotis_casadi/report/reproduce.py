"""Reproduce the paper's evaluation (SPEC §7, §8, §10): campaign, claims, report.

:func:`campaign` flies every controller through S1–S4 with its shipped tuned gains (batch evaluation:
parallel on one machine or on Dask), :func:`series` flies the runs whose time series the figures need,
:func:`claims` compares AFOTISMC's % changes with the paper's claims, and :func:`write_report` writes
``report.md``, ``results.json`` and the figures. :func:`retune` regenerates the shipped gains.
"""
from __future__ import annotations

import dataclasses
import json
import platform
import time
from pathlib import Path

import numpy as np

from .. import tuning
from ..control import controllers
from ..errors import ParameterError, SimulationDiverged
from ..model import scenarios
from ..model.names import CHANNELS, POSITION
from ..model.params import NOMINAL
from ..model.plant import INPUT_NAMES
from ..operators.fractional import OperatorSettings
from ..sim import batch, simulate
from . import claims as _claims
from . import report_figures
from .claims import CHATTER_THRESHOLD, CLAIMS, TORQUES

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
    """Metrics of every run of the plan: ``{(scenario, controller, seed): run_job result}`` plus summaries.

    Returns ``{"runs": [...], "S1": {c: metrics}, "S2": {c: {"median": …, "p95": …}}, "S3": {c: {"off", "on"}},
    "S4": {α: metrics}}``.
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
    out = {"runs": [{"scenario": k[0], "controller": k[1], "seed": k[2], "job": dataclasses.asdict(jobs[k]), **r}
                    for k, r in runs.items()]}
    out["S1"] = {c: _metrics(runs[("S1", c, plan.seed)]) for c in plan.controllers}
    out["S2"] = {}
    for c in plan.controllers:
        rs = [_metrics(runs[("S2", c, s)]) for s in plan.s2_seeds]
        out["S2"][c] = {q: {kind: {n: float(np.percentile([r[kind][n] for r in rs], p)) for n in rs[0][kind]}
                            for kind in ("IAE", "ISI", "CI", "SAT")} for q, p in (("median", 50), ("p95", 95))}
        out["S2"][c]["samples"] = {kind: {n: [r[kind][n] for r in rs] for n in rs[0][kind]}
                                   for kind in ("IAE", "ISI", "CI", "SAT")}
        out["S2"][c]["khat_max"] = max((r["khat_max"] for r in rs if r["khat_max"] is not None), default=None)
        out["S2"][c]["khat_at_cap"] = max((r["khat_at_cap"] for r in rs if r["khat_at_cap"] is not None),
                                          default=None)
        out["S2"][c]["diverged"] = [s for s, r in zip(plan.s2_seeds, rs) if r["diverged"]]
    out["S3"] = {c: {"off": _metrics(runs[("S3", c, plan.seed)]), "on": _metrics(runs[("S3-GE", c, plan.seed)])}
                 for c in plan.controllers}
    out["S4"] = {f"{a:g}": _metrics(runs[("S4", f"afotismc:alpha={a:g}", plan.seed)]) for a in plan.alphas}
    return out


def _metrics(r):
    """A run's metrics; a diverged run counts as infinite IAE/ISI (so a median tolerates a few, a p95 shows them)."""
    if r["diverged"]:
        inf = float("inf")
        return {"IAE": {c: inf for c in CHANNELS}, "ISI": {u: inf for u in INPUT_NAMES},
                "TV": {u: inf for u in INPUT_NAMES}, "CI": {u: inf for u in INPUT_NAMES},
                "SAT": {u: inf for u in INPUT_NAMES}, "effort": inf, "khat_max": None, "khat_at_cap": None,
                "diverged": r["diverged"]}
    return {"IAE": r["IAE"], "ISI": r["ISI"], "TV": r["TV"], "CI": r["chattering"]["index"],
            "SAT": r["chattering"]["saturation"], "effort": r["effort"], "khat_max": r.get("khat_max"),
            "khat_at_cap": r.get("khat_at_cap"), "diverged": None}


# -- claims (afotis_casadi.report.claims: the claims and the one verdict rule) -------------------------------------

def claims(results, scenario="S1") -> list:
    """Each claim against the campaign's ``scenario`` (``S1`` single run, ``S2`` medians):
    :func:`afotis_casadi.report.claims.judge`."""
    return _claims.judge(results, scenario)


# -- time series for the figures ---------------------------------------------------------------------------

def series(plan: Plan, gain_set="ga"):
    """The runs the figures need, with full time series: S1 per controller, S3 off/on per controller.

    They are flown again here because batch jobs return metrics only (a 155 s series is ~70 MB to ship
    back from a worker). A diverged flight is reported in the tables; the figures leave it out.
    """

    def fly(ctrl, name, duration, ground):
        scen = scenarios.get(name)
        try:
            return simulate.Simulator.for_scenario(ctrl, scen, ground=ground).run(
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


# -- report ------------------------------------------------------------------------------------------------

def _f(v):
    return "∞ (diverged)" if v == float("inf") else f"{v:.4g}"


def _table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return "\n".join(lines)


def _metric_table(by_controller):
    header = ["controller"] + [f"IAE {c}" for c in CHANNELS] + [f"ISI {u}" for u in INPUT_NAMES]
    rows = [[c] + [_f(m["IAE"][ch]) for ch in CHANNELS] + [_f(m["ISI"][u]) for u in INPUT_NAMES]
            for c, m in by_controller.items()]
    return _table(header, rows)


def write_report(results, ser, out, plan: Plan, gain_set="ga", wall=None, extra=None):
    """Write ``report.md``, ``results.json`` and ``figures/*.png`` into ``out``."""
    out = Path(out)
    figdir = out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    caps = controllers.get("afotismc").khat_caps(NOMINAL) if "afotismc" in ser["S1"] else None
    figs = report_figures.all_figures(results, ser, figdir, plan, khat_caps=caps)
    c1, c2 = claims(results, "S1"), claims(results, "S2")
    qual = qualitative_verdicts(results)
    conclusions = {"rule": _claims.RULE, "claims": c1 + c2,
                   "scenario_claims": {k: dataclasses.asdict(v) for k, v in qual.items()}}
    sets = results.get("S1_other_sets") or {}
    if sets:
        conclusions["claims_by_gain_set"] = {g: claims({"S1": res}, "S1") for g, res in sets.items()}
    if "hand" in sets:
        conclusions["baseline_flags"] = [{"controller": c, "channel": ch, "IAE": v, "hand_IAE": h}
                                         for c, ch, v, h in baseline_flags(results["S1"], sets["hand"])]
    (out / "results.json").write_text(json.dumps({"plan": dataclasses.asdict(plan), "gain_set": gain_set,
                                                  "conclusions": conclusions, **results}, indent=2, default=float))
    kind = "QUICK (shortened) run" if dataclasses.replace(plan, extra=()) != Plan.full() else "full run"
    L = [f"# Reproduction of the paper's evaluation — {kind}",
         "",
         "Generated by `afotis reproduce`. Controllers: " + ", ".join(plan.controllers) + ". Every number below is "
         "what `afotis simulate --json` gives for the same controller, scenario and seed "
         "(see *Settings* for the exact command). Every verdict is also in `results.json` (`conclusions`).", ""]
    if wall is not None:
        L += [f"Wall time: {wall:.1f} s.", ""]
    L += ["## Claims (derivations/09) — AFOTISMC's % change against the baseline", "",
          "Changes as the paper states them: negative = AFOTISMC lower. Rule: " + _claims.RULE, ""]
    rows = []
    for a, b in zip(c1, c2):
        rows.append([a["id"], a["claim"], _claimed(a["claimed"]), _changes(a["measured"]),
                     f"**{a['verdict']}** ({a['margin_pp']:+.1f} pp)", _changes(b["measured"]),
                     f"**{b['verdict']}** ({b['margin_pp']:+.1f} pp)"])
    L += [_table(["id", "claim", "paper", "S1 measured", "S1 verdict", "S2 median measured", "S2 verdict"], rows), ""]
    for f in conclusions.get("baseline_flags", []):
        L += [f"**Baseline check failed: {f['controller']} does not track {f['channel']}** (S1 IAE {f['IAE']:.4g} "
              f"against {f['hand_IAE']:.4g} with its hand-set gains); the claims against it hold on an untracked "
              "channel. Section *Baseline check*, and *S1 with the other gain sets* for the claims judged on the "
              "sets tuned for the paper's objective.", ""]
    ge = results["S3"]["afotismc"]
    a_lo, a_hi = min(results["S4"], key=float), max(results["S4"], key=float)
    s4 = results["S4"]
    L += ["Scenario claims (the same words: *reproduces*, *smaller* = same direction, smaller, *does not hold*):", "",
          f"- *Ground effect raises thrust near the ground; the adaptive law compensates* — AFOTISMC z IAE "
          f"{_f(ge['off']['IAE']['z'])} without / {_f(ge['on']['IAE']['z'])} with ground effect, ISI U1 "
          f"{_f(ge['off']['ISI']['U1'])} / {_f(ge['on']['ISI']['U1'])} (the rotors give more thrust per command, "
          f"so less U1 is commanded; table S3, figure `s3_landing.png`): " + _say(qual["ground_effect"]),
          f"- *Larger α lowers energy and altitude error* — α {a_lo} → {a_hi}: z IAE {_f(s4[a_lo]['IAE']['z'])} → "
          f"{_f(s4[a_hi]['IAE']['z'])}, ISI U1 {_f(s4[a_lo]['ISI']['U1'])} → {_f(s4[a_hi]['ISI']['U1'])}, "
          f"effort {_f(s4[a_lo]['effort'])} → {_f(s4[a_hi]['effort'])}: " + _say(qual["alpha_trend"]),
          "- *Eliminates chattering* (abstract), judged on S1, S2 and S5 for every vehicle flown (section "
          f"*Chattering*; threshold {CHATTER_THRESHOLD:g} /s): " + _say(qual["chattering"]),
          "- *The adaptive gains stay bounded* (by the law, not by the projection cap): " + _say(qual["khat"]), ""]
    L += ["## S1 — R155 with wind-like gusts and drag variation (seed %d)" % plan.seed, "",
          _metric_table(results["S1"]), "", "![tracking errors: position and yaw](figures/s1_positions.png)", "",
          "![attitude errors](figures/s1_angles.png)", "",
          "![path 2-D](figures/s1_path2d.png) ![path 3-D](figures/s1_path3d.png)",
          "", "![inputs](figures/s1_inputs.png)", "", "![adaptation](figures/s1_adaptation.png)", ""]
    div = {c: v["diverged"] for c, v in results["S2"].items() if v["diverged"]}
    L += [f"## S2 — R155 with ±30 % mass/inertia uncertainty, Monte Carlo over {len(plan.s2_seeds)} seeds", "",
          ("Diverged runs (counted as ∞): " + "; ".join(f"{c}: {len(v)} of {len(plan.s2_seeds)} (seeds "
                                                          f"{', '.join(map(str, v[:10]))}{'…' if len(v) > 10 else ''})"
                                                          for c, v in div.items()) + "." if div else
           "No run diverged."), "",
          "Median:", "", _metric_table({c: v["median"] for c, v in results["S2"].items()}), "",
          "95th percentile:", "", _metric_table({c: v["p95"] for c, v in results["S2"].items()}), "",
          "![S2 distribution](figures/s2_distribution.png)", ""]
    rows = [[c, _f(v["off"]["IAE"]["z"]), _f(v["on"]["IAE"]["z"]), _f(v["off"]["ISI"]["U1"]), _f(v["on"]["ISI"]["U1"])]
            for c, v in results["S3"].items()]
    L += ["## S3 — landing, wind-like disturbances, ground effect off / on", "",
          _table(["controller", "IAE z (off)", "IAE z (on)", "ISI U1 (off)", "ISI U1 (on)"], rows), "",
          "![landing](figures/s3_landing.png)", ""]
    rows = [[a, _f(m["IAE"]["z"]), _f(m["ISI"]["U1"]), _f(m["effort"])]
            + [_f(m["IAE"][c]) for c in CHANNELS if c != "z"]
            for a, m in s4.items()]
    L += ["## S4 — landing with ground effect, AFOTISMC, α swept (both loops)", "",
          _table(["α", "IAE z", "ISI U1", "effort ∫(U1−mg)²+ΣU²"] + [f"IAE {c}" for c in CHANNELS if c != "z"],
                 rows), "",
          "![alpha](figures/s4_alpha.png)", ""]
    L += chattering_section(results)
    if extra:
        L += extra
    L += _settings_section(plan, gain_set)
    (out / "report.md").write_text("\n".join(L) + "\n")
    return out / "report.md", figs


def khat_places(results) -> dict:
    """AFOTISMC's ``{place: (largest k̂, worst fraction of time at the cap)}`` on S1, S2 (every seed) and S5
    (every vehicle flown, every seed)."""
    out = {}
    if "afotismc" in results["S1"]:
        out["S1"] = (results["S1"]["afotismc"].get("khat_max"), results["S1"]["afotismc"].get("khat_at_cap"))
    if "afotismc" in results["S2"]:
        out["S2"] = (results["S2"]["afotismc"].get("khat_max"), results["S2"]["afotismc"].get("khat_at_cap"))
    for v, by_c in (results.get("S5") or {}).items():
        mx = by_c.get("afotismc", {}).get("max", {})
        out[f"S5 {v}"] = (mx.get("khat_max"), mx.get("khat_at_cap"))
    return out


def qualitative_verdicts(results) -> dict:
    """The scenario claims (:mod:`afotis_casadi.report.claims`): ``{name: Verdict}``."""
    return {"ground_effect": _claims.ground_verdict(results["S3"]),
            "alpha_trend": _claims.trend_verdict(results["S4"]),
            "chattering": _claims.chattering_verdict(results)[0],
            "khat": _claims.khat_verdict(khat_places(results))}


def _say(v) -> str:
    return f"**{v.word}** — {v.detail}."


def chattering_section(results):
    """Report lines: chattering index and time at the limit per controller × scenario, and the verdict."""
    L = ["## Chattering (derivations/09) — and the claim \"eliminates chattering\"", "",
         "Chattering index = total variation per second in units of the input's limit (full-range swings per "
         f"second); threshold for *flyable*: {CHATTER_THRESHOLD:g} /s. At limit = fraction of time at "
         "the limit. S2: medians over the seeds. S5 (real vehicles): section *S5*.", ""]
    header = ["scenario", "controller"] + [f"index {u}" for u in INPUT_NAMES] + [f"at limit {u}" for u in TORQUES]
    rows = []
    for c in results["S1"]:
        for label, m in (("S1", results["S1"][c]), ("S2 median", results["S2"][c]["median"]),
                         ("S3 (GE off)", results["S3"][c]["off"]), ("S3 (GE on)", results["S3"][c]["on"])):
            rows.append([label, c] + [_f(m["CI"][u]) for u in INPUT_NAMES] +
                        [("∞" if m["SAT"][u] == float("inf") else f"{m['SAT'][u]:.1%}") for u in TORQUES])
    L += [_table(header, rows), ""]
    v, places = _claims.chattering_verdict(results)
    rows = [[p] + [f"{d[c]:.3g}" if c in d else "—" for c in ("afotismc", "smc", "fogsmc")]
            for p, d in places.items()]
    L += ["Largest torque chattering index (/s) where the claim is judged:", "",
          _table(["where", "AFOTISMC", "SMC", "FOGSMC"], rows), "",
          f"**Eliminates chattering: {v.word}** — {v.detail}. Rule: *reproduces* only when AFOTISMC is at most "
          f"{CHATTER_THRESHOLD:g} /s on every torque on S1, on the S2 median and on the S5 median of every "
          "vehicle flown; otherwise *does not hold*, with the places it fails.", ""]
    kv = _claims.khat_verdict(khat_places(results))
    L += [f"**Adaptive gains bounded by the law: {kv.word}** — {kv.detail}. The projection onto [0, k̂_max] "
          "(k̂_max from the actuator limits) is a safety net: time at it means the gain was held by the cap.", ""]
    return L


def _claimed(c):
    lo, hi = c
    return f"−{lo:g} %" if lo == hi else (f"up to −{hi:g} %" if lo == 0 else f"−{lo:g}…−{hi:g} %")


def _changes(measured):
    return ", ".join(f"{k} {-v:+.1f} %".replace("-", "−") for k, v in measured)


def _settings_section(plan, gain_set):
    import casadi

    L = ["## Settings (to repeat this run)", "",
         f"- Plan: S1/S2 duration {plan.s1_duration or 'full (155 s)'}, S2 seeds "
         f"{plan.s2_seeds[0]}…{plan.s2_seeds[-1]} ({len(plan.s2_seeds)}), S3/S4 duration "
         f"{plan.s3_duration or 'full (40 s)'}, seed {plan.seed}, α {list(plan.alphas)}.",
         "- Integration: explicit Euler, h = 1 ms (derivations/01); runs JIT-compiled (bit-identical to the VM).",
         f"- Fractional operators: {OperatorSettings().describe()}.",
         "- Parameters (the paper's vehicle, derivations/01): "
         + ", ".join(f"{k} = {v:g}" for k, v in dataclasses.asdict(NOMINAL).items() if isinstance(v, float)) + ".",
         f"- Versions: Python {platform.python_version()}, CasADi {casadi.__version__}, {platform.machine()}.",
         f"- Gain set: `{gain_set}`.", ""]
    for c in plan.controllers:
        ctrl = controllers.get(c, tuned=gain_set)
        prov = ctrl.provenance
        L += [f"**{c}** — {prov.get('source')}" + (f"; {prov.get('method')} on {prov['problem']['scenarios']}, "
                                                   f"seed {prov.get('seed', prov['problem'].get('seeds'))}, cost "
                                                   f"{prov.get('cost'):.4g}, "
                                                   f"{prov.get('evaluations'):.0f} evaluations, "
                                                   f"{prov.get('date')}, `{prov.get('command')}`"
                                                   if "problem" in prov else ""), "",
              "`" + ", ".join(f"{k}={v:.6g}" for k, v in ctrl.gains().items()) + "`", ""]
    L += ["Reproduce one number: `afotis simulate --controller afotismc --scenario S2 --seed 7 --json` "
          "(add `--duration T` for a quick run; S3 with `--ground-effect`; S4: `--scenario S3 --ground-effect "
          "--gain alpha_pos=A --gain alpha_att=A`)."]
    return L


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


def other_sets_section(sets, results, gain_set="ga") -> list:
    """Report lines: the baseline check, and S1 with the other gain sets with the claims judged on each."""
    L = []
    if "hand" in sets:
        flags = baseline_flags(results["S1"], sets["hand"])
        L += ["## Baseline check", "",
              f"A baseline that does not track a channel makes any claim against it easy: here a channel is "
              f"flagged when its S1 IAE is above {TRACK_FACTOR:g}× the same controller's hand-set value (and above "
              f"{TRACK_FLOOR:g}).", ""]
        L += ([f"- **{c} ({gain_set}) does not track {ch}**: IAE {v:.4g} against {h:.4g} with its hand-set gains "
               f"(×{v / h:.3g}). The claims against {c} are judged on the other gain sets too (below)."
               for c, ch, v, h in flags] or ["Every baseline tracks every channel within that bound."]) + [""]
    if not sets:
        return L
    L += ["## S1 with the other gain sets", "",
          "The same S1 flight with other gains, to separate tuning from the controller structure "
          "(`--gain-set`): `hand` = the hand-set defaults, `ga` = the default sets (S1 with a chattering term), "
          "`nlp` = the NLP's S1 sets, `iae` = the paper's own objective (Σ IAE + 0.01 effort, no chattering "
          "term, GA at the paper's budget).", ""]
    for g, res in sets.items():
        L += [f"Gain set `{g}`:", "", _metric_table(res), ""]
        rows = [[cl.id, _claimed(cl.claimed), _changes(r["measured"]), f"{r['verdict']} ({r['margin_pp']:+.1f} pp)"]
                for cl, r in zip(CLAIMS, claims({"S1": res}, "S1"))]
        L += [_table(["claim", "paper", "measured change (S1)", "verdict"], rows), ""]
    return L


# -- S5: real vehicles ------------------------------------------------------------------------------------

def s5_campaign(plan: Plan, evaluator, gain_set="ga", progress=None) -> dict:
    """S5 (SPEC §11) for every vehicle × controller over ``plan.s5_seeds``, each vehicle with its own shipped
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
                    "runs": {str(s): {k: r.get(k) for k in ("IAE", "chattering", "khat_max", "khat_at_cap", "diverged")}
                             for s, r in zip(plan.s5_seeds, rs)}}
            if ok:
                q = {"IAE_pos": [sum(r["IAE"][ch] for ch in POSITION) for r in ok],
                     "IAE_psi": [r["IAE"]["psi"] for r in ok],
                     "chatter_torque": [max(r["chattering"]["index"][u] for u in ("U2", "U3", "U4")) for r in ok],
                     "saturation_torque": [max(r["chattering"]["saturation"][u] for u in ("U2", "U3", "U4"))
                                           for r in ok],
                     "khat_max": [r["khat_max"] for r in ok if r["khat_max"] is not None],
                     "khat_at_cap": [r["khat_at_cap"] for r in ok if r.get("khat_at_cap") is not None]}
                summ["median"] = {k: float(np.median(x)) for k, x in q.items() if x}
                summ["max"] = {k: float(np.max(x)) for k, x in q.items() if x}
            out[v][c] = summ
    return out


def s5_section(s5, plan: Plan):
    """Report lines for :func:`s5_campaign`'s results."""
    loop = scenarios.get("S5").loop
    L = ["## S5 — real vehicles (docs/vehicles.md)", "",
         "The AGILE path (a waypoint step, a 1 m/s circle, a yaw step; 28 s) with gusts and drag variation, each "
         f"vehicle's motors, control every {loop.control_period * 1e3:g} ms "
         f"with {loop.delay} period of delay, sensor noise σ = {loop.noise.position:g} m, {loop.noise.velocity:g} m/s, "
         f"{loop.noise.attitude:g} rad, {loop.noise.rates:g} rad/s (+ gyro bias walk {loop.noise.gyro_bias_rw:g} "
         f"rad/s/√s); {len(plan.s5_seeds)} seeds, {plan.s5_duration or 'full 28'} s. Each vehicle flies its own "
         "shipped gains (tuned for that vehicle on the robust ensemble: S5 and S5-uncertain over two seeds and "
         "S5-fast; the paper's vehicle ships its S1 sets). Medians over the seeds that did not diverge, and the "
         "worst seed; chattering = the "
         "largest torque chattering index (full-range swings per second); at limit = the largest torque's fraction "
         "of time at its limit; k̂ at cap = the worst fraction of time an adaptive gain sits at its projection "
         "bound.", ""]
    rows, div = [], []
    for v, by_c in s5.items():
        for c, m in by_c.items():
            med = m.get("median", {})
            cell = lambda k, fmt="{:.4g}", med=med: fmt.format(med[k]) if k in med else "—"
            mx = m.get("max", {})
            rows.append([v, c, cell("IAE_pos"), cell("IAE_psi"), cell("chatter_torque"),
                         "{:.4g}".format(mx["chatter_torque"]) if "chatter_torque" in mx else "—",
                         cell("saturation_torque", "{:.1%}") if "saturation_torque" in med else "—",
                         _f(mx["khat_max"]) if "khat_max" in mx else "—",
                         "{:.2%}".format(mx["khat_at_cap"]) if "khat_at_cap" in mx else "—",
                         f"{len(m['diverged'])} / {len(plan.s5_seeds)}", m["gains_source"]])
            div += [f"{v} {c} seed {s}: {msg}" for s, msg in m["diverged"]]
    L += [_table(["vehicle", "controller", "Σ IAE x,y,z", "IAE ψ", "chattering /s", "worst seed", "at limit",
                  "max k̂", "k̂ at cap", "diverged", "gains"], rows), ""]
    L += (["Diverged runs:", ""] + [f"- {d}" for d in div] + [""]) if div else ["No S5 run diverged.", ""]
    return L


# -- the shipped gains -------------------------------------------------------------------------------------

#: The paper's vehicle (issue 13): full S1, seed 0, cost Σ IAE + 0.01 effort + w_c Σ_j CI_j (derivations/08);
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
REGULARISATION_BOUNDS = {"fc_pos": (5.0, 100.0), "fc_att": (5.0, 100.0), "delta_pos": (1e-4, 0.05),
                         "delta_att": (1e-4, 0.05), "eps_pos": (0.01, 1.0), "eps_att": (0.01, 1.0),
                         "dead_zone_pos": (0.01, 1.0), "dead_zone_att": (0.01, 1.0),
                         "leakage_pos": (0.01, 1.0), "leakage_att": (0.01, 1.0), "wn_cmd": (8.0, 40.0),
                         "ff_cmd": (0.0, 1.0)}


def robust_runs(vehicle, seeds):
    """The (scenario, seed) runs of the robust-tuning ensemble of ``vehicle``: S5 and S5-uncertain for each
    seed, S5-fast (a 1.6 m step, a 1.6 m/s circle) for the first, and (paper's vehicle) S1 for the first."""
    runs = [(s, seed) for s in ("S5", "S5-uncertain") for seed in seeds] + [("S5-fast", seeds[0])]
    return tuple(([("S1", seeds[0])] if vehicle == "paper" else []) + runs)


#: where a regularisation setting starts when the start set has none inside its bounds (a filter nearly off,
#: widths near their lower bounds, SPEC §2's command filter without its acceleration feed-forward)
REGULARISATION_START = {"fc": 100.0, "delta": 1e-3, "eps": 0.05, "dead_zone": 0.05, "leakage": 0.05,
                        "wn_cmd": 40.0, "ff_cmd": 0.0}


def robust_problem(name, vehicle="paper", seed=0, start=None, seeds=None, saturation=None):
    """The robust :class:`~afotis_casadi.tuning.TuningProblem` of controller ``name`` on ``vehicle``: the
    controller's tunable gains and its regularisation settings (:data:`REGULARISATION_BOUNDS`) over the
    ensemble :func:`robust_runs`, warm-started from ``start`` (settings outside their bounds start at
    :data:`REGULARISATION_START`). ``saturation`` replaces :data:`ROBUST_TUNING`'s weight of the time at the
    limits (0 for the NLP, which cannot differentiate a fraction of time)."""
    rt = ROBUST_TUNING
    ctrl = controllers.get(name, tuned=False)
    extra = {n: b for n, b in REGULARISATION_BOUNDS.items() if n in ctrl.gain_names}
    names = tuple(n for n, gs in ctrl.gain_specs() if gs.tunable) + tuple(extra)
    start = {k: v for k, v in (start or {}).items() if k in ctrl.gain_names}
    for n, (lo, hi) in extra.items():
        if not lo <= start.get(n, -1.0) <= hi:
            start[n] = REGULARISATION_START[n if n.endswith("_cmd") else n.rsplit("_", 1)[0]]
    seeds = tuple(range(seed, seed + (seeds or rt["seeds"])))
    runs = robust_runs(vehicle, seeds)
    return tuning.TuningProblem(name, start=start, scenarios=tuple(dict.fromkeys(s for s, _ in runs)), seeds=seeds,
                                runs=runs, vehicle=vehicle, chatter=rt["chatter"],
                                saturation=rt["saturation"] if saturation is None else saturation,
                                chatter_limit=rt["chatter_limit"],
                                aggregate=rt["aggregate"], names=names, bounds=extra)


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
            prov = {"method": m, "cost": r.cost, "cost_default": r.cost_default, "evaluations": r.evaluations,
                    "wall_s": time.perf_counter() - t0, "problem": r.problem, "seed": seed,
                    "date": time.strftime("%Y-%m-%d", time.gmtime()),
                    "command": f"afotis retune --methods {m} --seed {seed} --controllers {c}"
                               + (f" --vehicle {vehicle}" if vehicle != "paper" else "")}
            path = out_dir / f"{c}{SET_SUFFIX[m]}.json"
            path.write_text(json.dumps({"controller": c, "gains": r.gains, "provenance": prov}, indent=2,
                                       default=float) + "\n")
            written.append(path)
            if progress:
                progress(f"{c} {m}: cost {r.cost_default:.4g} -> {r.cost:.4g} ({r.evaluations:.0f} evaluations, "
                         f"{r.wall:.0f} s) -> {path}")
    return written
