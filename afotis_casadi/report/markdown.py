"""The campaign's report (``report.md``): the metric tables, the claims and their verdicts, the chattering,
the other gain sets and S5 sections, the settings."""
from __future__ import annotations

import dataclasses
import json
import platform
from pathlib import Path

from ..control import controllers
from ..model import scenarios
from ..model.names import CHANNELS
from ..model.params import NOMINAL
from ..model.plant import INPUT_NAMES
from ..operators.fractional import OperatorSettings
from ..tuning.box import EDGE_TOL
from . import claims as _claims
from . import failures, protocol, report_figures, statistics
from .claims import CHATTER_THRESHOLD, CLAIMS, TORQUES
from .environment import LIBRARIES
from .reproduce import COMPARED, TRACK_FACTOR, TRACK_FLOOR, Plan, baseline_flags, claims
from .retune import DEPLOYED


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


#: what a shortened campaign's every verdict carries
SHORTENED = "shortened run: not the paper's campaign"


def is_quick(plan: Plan) -> bool:
    """Whether ``plan`` is shorter than the paper's campaign (durations, seeds or α values; the extra
    controllers and the S5 vehicles do not count)."""
    return dataclasses.replace(plan, extra=(), s5_vehicles=Plan.full().s5_vehicles) != Plan.full()


def _verdict_cell(row, quick):
    margin = f" ({row['margin_pp']:+.1f} pp)" if row.get("margin_pp") is not None else ""
    return f"**{row['verdict']}**{margin}" + (f" — *{SHORTENED}*" if quick else "")


def _changes_with_intervals(row):
    """S2's measured changes with their 95 % paired-bootstrap intervals (as changes: negative = lower)."""
    ivs = dict((k, iv) for k, iv in row.get("intervals", []))
    parts = []
    for k, v in row["measured"]:
        iv = ivs.get(k)
        text = f"{k} {-v:+.1f} %"
        if iv is not None:
            text += f" [{-iv['high']:+.1f}, {-iv['low']:+.1f}]" + (" (within noise)" if iv["within_noise"] else "")
        parts.append(text.replace("-", "−"))
    return ", ".join(parts)


def write_report(results, ser, out, plan: Plan, gain_set="ga", t0=None, extra=None, environment=None, failed=None):
    """Write ``report.md``, ``results.json`` and ``figures/*.png`` into ``out``; returns ``(report path,
    figures, wall)``: the wall time (s) from ``t0`` (a ``time.perf_counter()`` reading at the command's start)
    to the report's text, the one the report, ``results.json`` and the command state. ``failed``: the campaign's
    :func:`~afotis_casadi.report.failures.campaign_failures` (computed here if not given)."""
    import time

    out = Path(out)
    figdir = out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    caps = controllers.get("afotismc").khat_caps(NOMINAL) if "afotismc" in ser["S1"] else None
    if failed is None:
        failed = failures.campaign_failures(results, plan.s5_duration or S5_DURATION)
    figs = report_figures.all_figures(results, ser, figdir, plan, khat_caps=caps,
                                      s2_failed={c: len(e["failed"]) for c, e in failed.get("S2", {}).items()})
    c1, c2 = claims(results, "S1", failed), claims(results, "S2", failed)
    c5 = {v: claims(results, f"S5 {v}", failed) for v in (results.get("S5") or {})}
    qual = qualitative_verdicts(results)
    quick = is_quick(plan)
    conclusions = {"rule": _claims.RULE, "failure_rule": failures.RULE,
                   "claims": c1 + c2 + [row for rows in c5.values() for row in rows],
                   "scenario_claims": {k: dataclasses.asdict(v) for k, v in qual.items()},
                   "failures": failed, "quick": quick}
    sets = results.get("S1_other_sets") or {}
    if sets:
        conclusions["claims_by_gain_set"] = {g: claims({"S1": res}, "S1") for g, res in sets.items()}
        conclusions["khat_by_gain_set"] = {g: dataclasses.asdict(_claims.khat_verdict(
            {"S1": (res["afotismc"].get("khat_max"), res["afotismc"].get("khat_at_cap"))}))
            for g, res in sets.items() if "afotismc" in res}
    if "hand" in sets:
        conclusions["baseline_flags"] = [{"controller": c, "channel": ch, "IAE": v, "hand_IAE": h}
                                         for c, ch, v, h in baseline_flags(results["S1"], sets["hand"])]
    proto = protocol.campaign_protocol(("paper", *[v for v in plan.s5_vehicles if v != "paper"]), COMPARED, gain_set)
    conclusions["protocol"] = proto
    two_L, conclusions["protocols"] = protocols_section(results.get("protocols"), plan, quick)
    abl_L, conclusions["ablation"] = ablation_section(results.get("ablation"), quick)
    if conclusions["ablation"]:
        figs.append(report_figures.ablation_figure(conclusions["ablation"], figdir / "ablation.png"))
        abl_L += ["![ablation](figures/ablation.png)", ""]
    wall = time.perf_counter() - t0 if t0 is not None else None
    (out / "results.json").write_text(json.dumps({"plan": dataclasses.asdict(plan), "gain_set": gain_set,
                                                  "quick": quick, "wall_s": wall, "environment": environment,
                                                  "conclusions": conclusions, **results}, indent=2, default=float))
    kind = "QUICK (shortened) run" if quick else "full run"
    L = [f"# Reproduction of the paper's evaluation — {kind}",
         "",
         "Generated by `afotis reproduce`. Controllers: " + ", ".join(plan.controllers) + ". Every number below is "
         "what `afotis simulate --json` gives for the same controller, scenario and seed "
         "(see *Settings* for the exact command). Every verdict is also in `results.json` (`conclusions`).", ""]
    if quick:
        L += [f"**This is a {SHORTENED}** (20 s paths, a few seeds): its verdicts say what this run measured, "
              "not what the paper's campaign gives.", ""]
    if wall is not None:
        L += [f"Wall time: {wall:.1f} s (from the command's start to this report; the process's start and imports "
              "are not included).", ""]
    L += ["## Claims (derivations/09) — AFOTISMC's % change against the baseline", "",
          "Changes as the paper states them: negative = AFOTISMC lower. S2: the change of the medians over the "
          "seeds, with its 95 % paired-bootstrap interval over the seeds in brackets (*within noise* when it "
          "contains 0). Rule: " + _claims.RULE, ""]
    rows = []
    for a, b in zip(c1, c2):
        rows.append([a["id"], a["claim"], _claimed(a["claimed"]), _changes(a["measured"]), _verdict_cell(a, quick),
                     _changes_with_intervals(b), _verdict_cell(b, quick)])
    L += [_table(["id", "claim", "paper", "S1 measured", "S1 verdict", "S2 median measured [95 % interval]",
                  "S2 verdict"], rows), ""]
    if c5:
        L += ["Every vehicle (S5, section *S5*): the same claims on the medians over its seeds, each vehicle with "
              "its own shipped gains, 95 % paired-bootstrap intervals over the seeds:", ""]
        rows = [[r["id"], v, _changes_with_intervals(r), _verdict_cell(r, quick)]
                for v, rs in c5.items() for r in rs]
        L += [_table(["id", "vehicle", "S5 median measured [95 % interval]", "verdict"], rows), ""]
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
    L += protocol_section(proto) + failures_section(failed, plan) + two_L + abl_L
    L += ["## S1 — R155 with wind-like gusts and drag variation (seed %d)" % plan.seed, "",
          _metric_table(results["S1"]), "", "![tracking errors: position and yaw](figures/s1_positions.png)", "",
          "![attitude errors](figures/s1_angles.png)", "", "![sliding variables](figures/s1_sliding.png)", "",
          "![path 2-D](figures/s1_path2d.png) ![path 3-D](figures/s1_path3d.png)",
          "", "![inputs](figures/s1_inputs.png)", "", "![adaptation](figures/s1_adaptation.png)", ""]
    div = {c: v["diverged"] for c, v in results["S2"].items() if v["diverged"]}
    s2_failed = {c: e for c, e in failed.get("S2", {}).items() if e["failed"]}
    L += [f"## S2 — R155 with ±30 % mass/inertia uncertainty, Monte Carlo over {len(plan.s2_seeds)} seeds", "",
          ("Diverged runs (counted as ∞): " + "; ".join(f"{c}: {len(v)} of {len(plan.s2_seeds)} (seeds "
                                                          f"{', '.join(map(str, v[:10]))}{'…' if len(v) > 10 else ''})"
                                                          for c, v in div.items()) + "." if div else
           "No run diverged.")
          + (" Failed runs (section *Failed runs*): " + "; ".join(f"{c} {len(e['failed'])} of {e['runs']}"
                                                                 for c, e in s2_failed.items()) + "."
             if s2_failed else " No run failed (section *Failed runs*)."), "",
          "Median:", "", _metric_table({c: v["median"] for c, v in results["S2"].items()}), "",
          "95th percentile:", "", _metric_table({c: v["p95"] for c, v in results["S2"].items()}), "",
          "![S2 distribution](figures/s2_distribution.png)", ""]
    if (out / "figures" / "s2_altitude.png").exists():
        L += ["![S2 altitude over seeds](figures/s2_altitude.png)", ""]
    rows = [[c, _f(v["off"]["IAE"]["z"]), _f(v["on"]["IAE"]["z"]), _f(v["off"]["ISI"]["U1"]), _f(v["on"]["ISI"]["U1"])]
            for c, v in results["S3"].items()]
    L += ["## S3 — landing, wind-like disturbances, ground effect off / on", "",
          _table(["controller", "IAE z (off)", "IAE z (on)", "ISI U1 (off)", "ISI U1 (on)"], rows), "",
          "![landing](figures/s3_landing.png)", ""]
    rows = [[a, _f(m["IAE"]["z"]), _f(m["ISI"]["U1"]), _f(m["effort"]),
             _f(max(m["chattering"]["index"][u] for u in TORQUES))]
            + [_f(m["IAE"][c]) for c in CHANNELS if c != "z"]
            for a, m in s4.items()]
    L += ["## S4 — landing with ground effect, AFOTISMC, α swept (both loops)", "",
          _table(["α", "IAE z", "ISI U1", "effort ∫(U1−mg)²+ΣU²", "torque chattering /s"]
                 + [f"IAE {c}" for c in CHANNELS if c != "z"], rows), "",
          "![alpha](figures/s4_alpha.png)", ""]
    L += chattering_section(results)
    if "khat_by_gain_set" in conclusions:
        L += ["k̂ bounded by the law with every gain set (S1): " + "; ".join(
            f"`{g}` **{v['word']}** ({v['detail']})" for g, v in conclusions["khat_by_gain_set"].items()) + ".", ""]
    if extra:
        L += extra
    L += _settings_section(plan, gain_set, environment)
    (out / "report.md").write_text("\n".join(L) + "\n")
    return out / "report.md", figs, wall


def protocol_section(proto) -> list:
    """Report lines: each compared set's tuner, budget, runs, tuned names, box-edge hits and add-ons, per
    vehicle, and where the sets are not like for like."""
    L = ["## Protocol — how each compared set was tuned", "",
         "Like for like means the same cascade (the same add-ons: command and measurement filters, observer, "
         "disturbance feed-in) and the same tuning (tuner, budget, objective, runs). Edge: tuned gains within "
         f"{EDGE_TOL:g} of a bound in the tuners' unit coordinates (log-scaled for gains on (0, ∞)): the box, not "
         "the law, may have set them.", ""]
    for v, entry in proto.items():
        rows = [[c, r["tuner"], "—" if r["runs"] is None else f"{r['runs']:.0f}",
                 ", ".join(r["scenarios"] or []) or "—", r["n_tuned"],
                 ", ".join(f"{n} ({side})" for n, side, _ in r["edge"]) or "none",
                 ", ".join(r["addons_on"]) or "none"] for c, r in entry["records"].items()]
        L += [f"Vehicle `{v}`:", "", _table(["controller", "tuner", "runs", "tuned on", "names tuned", "on the edge",
                                              "add-ons on"], rows), ""]
        L += ([f"**Not like for like on `{v}`**: " + "; ".join(entry["parity"]) + ". The claims above compare "
               "these sets as shipped; read them with this in mind."] if entry["parity"] else
              [f"Like for like on `{v}`: the same add-ons, tuner, budget, objective and scenarios."]) + [""]
    return L


#: S5's path length (s) when the plan flies the whole of it
S5_DURATION = 28.0


def failures_section(failed, plan: Plan) -> list:
    """Report lines: the failure rule and every failed run, per scenario and controller."""
    L = ["## Failed runs", "", "Rule: " + failures.RULE, ""]
    rows = [[sc, c, f"{len(e['failed'])} / {e['runs']}",
             "; ".join(f"seed {seed}: {why}" for seed, why in e["failed"][:4])
             + ("; …" if len(e["failed"]) > 4 else "")]
            for sc, by_c in failed.items() for c, e in by_c.items() if e["failed"]]
    if rows:
        L += [_table(["scenario", "controller", "failed", "first failures"], rows), ""]
        many = [(sc, c) for sc, by_c in failed.items() for c in by_c if failures.too_many(failed, sc, c)]
        L += ["More than {:.0%} failed: ".format(failures.MAX_FAILED) + ", ".join(f"{c} on {sc}" for sc, c in many)
              + ". A claim against such a baseline there is *not judged*; its failure is a result about that "
              "law with these gains, not a win.", ""]
    else:
        L += ["No run failed: every controller tracks every scenario it flew.", ""]
    return L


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
            ch = m["chattering"]
            rows.append([label, c] + [_f(ch["index"][u]) for u in INPUT_NAMES]
                        + [("∞" if ch["saturation"][u] == float("inf") else f"{ch['saturation'][u]:.1%}")
                           for u in TORQUES])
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


def _settings_section(plan, gain_set, environment=None):
    import casadi

    L = ["## Settings (to repeat this run)", "",
         f"- Plan: S1/S2 duration {plan.s1_duration or 'full (155 s)'}, S2 seeds "
         f"{plan.s2_seeds[0]}…{plan.s2_seeds[-1]} ({len(plan.s2_seeds)}), S3/S4 duration "
         f"{plan.s3_duration or 'full (40 s)'}, seed {plan.seed}, α {list(plan.alphas)}.",
         "- Integration: explicit Euler, h = 1 ms (derivations/01); runs JIT-compiled (bit-identical to the VM).",
         f"- Fractional operators: {OperatorSettings().describe()}.",
         "- Parameters (the paper's vehicle, derivations/01): "
         + ", ".join(f"{k} = {v:g}" for k, v in dataclasses.asdict(NOMINAL).items() if isinstance(v, float)) + ".",
         (f"- Environment: afotis-casadi {environment['afotis_casadi']} (commit {environment['commit']}), Python "
          f"{environment['python']}, " + ", ".join(f"{k} {environment[k]}" for k in LIBRARIES)
          + f"; C compiler {environment['compiler']} (`{environment['compiler_flags']}`); {environment['machine']}; "
          f"command `{environment['command']}`." if environment else
          f"- Versions: Python {platform.python_version()}, CasADi {casadi.__version__}, {platform.machine()}."),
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
            rows.append([v, c, cell("IAE_position"), cell("IAE_psi"), cell("chattering_torques"),
                         "{:.4g}".format(mx["chattering_torques"]) if "chattering_torques" in mx else "—",
                         cell("saturation_torques", "{:.1%}") if "saturation_torques" in med else "—",
                         _f(mx["khat_max"]) if "khat_max" in mx else "—",
                         "{:.2%}".format(mx["khat_at_cap"]) if "khat_at_cap" in mx else "—",
                         f"{len(m['diverged'])} / {len(plan.s5_seeds)}", m["gains_source"]])
            div += [f"{v} {c} seed {s}: {msg}" for s, msg in m["diverged"]]
    L += [_table(["vehicle", "controller", "Σ IAE x,y,z", "IAE ψ", "chattering /s", "worst seed", "at limit",
                  "max k̂", "k̂ at cap", "diverged", "gains"], rows), ""]
    L += (["Diverged runs:", ""] + [f"- {d}" for d in div] + [""]) if div else ["No S5 run diverged.", ""]
    L += ["![S5 per vehicle](figures/s5_vehicles.png)", ""]
    return L


def protocols_section(protos, plan: Plan, quick=False) -> tuple[list, dict]:
    """Report lines and ``results.json`` conclusions for the claims under each protocol
    (:func:`~afotis_casadi.report.reproduce.protocol_campaigns`)."""
    if not protos:
        return [], {}
    concl, by = {}, {}
    for name, res in protos.items():
        failed = failures.campaign_failures(res, plan.s5_duration or S5_DURATION)
        rows = claims(res, "S1", failed) + claims(res, "S2", failed)
        qual = qualitative_verdicts(res)
        rec = protocol.campaign_protocol(("paper",), COMPARED, res["gain_set"])["paper"]
        concl[name] = {"gain_set": res["gain_set"], "claims": rows, "failures": failed, "protocol": rec,
                       "scenario_claims": {k: dataclasses.asdict(v) for k, v in qual.items()}}
        by[name] = {(r["id"], r["scenario"]): r for r in rows}
    names = list(protos)
    L = ["## The claims under two protocols", "",
         "The same campaign (S1, S2, S3, S4, S5 on the paper's vehicle) flown with two sets of the four laws: "
         "*paper*, the laws as published with every add-on off, each tuned by the GA at the paper's budget "
         "(1,250 runs) on S1 for the paper's objective (`--gain-set iae`); *deployed*, every add-on on and tuned "
         f"for every law (filters, observer, feed-in, the law's own widths) by one tuner and budget (CMA-ES, "
         f"{DEPLOYED['budget']:,} sets) on the robust ensemble (`--gain-set deployed`, `afotis retune --protocol "
         "deployed`). Verdicts by the rule above; S2 with its 95 % intervals.", ""]
    header = ["id", "claim"] + [f"{n}: {sc}" for n in names for sc in ("S1", "S2")]
    rows = []
    for cl in CLAIMS:
        row = [cl.id, _claimed(cl.claimed)]
        for n in names:
            for sc in ("S1", "S2"):
                r = by[n].get((cl.id, sc))
                cell = "—" if r is None else (_changes(r["measured"]) if sc == "S1" else _changes_with_intervals(r))
                row.append("—" if r is None else f"{cell} {_verdict_cell(r, quick)}")
        rows.append(row)
    L += [_table(header, rows), ""]
    for n in names:
        c = concl[n]
        L += [f"*{n}* protocol (`{c['gain_set']}`): " + "; ".join(
            f"{k.replace('_', ' ')} **{v['word']}**" for k, v in c["scenario_claims"].items()) + "."]
        fl = [f"{ctl} fails {len(e['failed'])} / {e['runs']} on {sc}" for sc, by_c in c["failures"].items()
              for ctl, e in by_c.items() if e["failed"]]
        L += ["Failed runs: " + ("; ".join(fl) if fl else "none") + "."]
        L += [("Not like for like: " + "; ".join(c["protocol"]["parity"])) if c["protocol"]["parity"]
              else "Like for like: the same add-ons, tuner, budget, objective and scenarios for every law.", ""]
    return L, concl


def ablation_section(abl, quick=False) -> tuple[list, dict]:
    """Report lines and conclusions for :func:`~afotis_casadi.report.reproduce.ablation_campaign`: every variant's
    S1, S2 and S5 figures, and its S2 and S5 changes against the whole AFOTISMC with 95 % intervals."""
    if not abl:
        return [], {}
    full = next(iter(abl))
    pos = [("IAE", c) for c in ("x", "y", "z")]
    vehicles = list(abl[full]["S5"])

    def change(entry, base, names):
        new = [entry[k][n] for k, n in names]
        old = [base[k][n] for k, n in names]
        iv = statistics.reduction_interval(new, old)
        return None if iv is None else iv.to_dict()

    concl, rows = {}, []
    for label, e in abl.items():
        s1 = e["S1"]["IAE"]
        d = {"S2 position": change(e["S2"]["samples"], abl[full]["S2"]["samples"], pos),
             "S2 yaw": change(e["S2"]["samples"], abl[full]["S2"]["samples"], [("IAE", "psi")])}
        for v in vehicles:
            d[f"S5 {v} position"] = change(e["S5"][v]["samples"], abl[full]["S5"][v]["samples"], pos)
        concl[label] = {"changes_vs_full": d, "S2_failed": len(e["S2"]["failed"]),
                        "S5_failed": {v: len(e["S5"][v]["failed"]) for v in vehicles}}
        cell = lambda iv: "—" if iv is None else (f"{-iv['estimate']:+.1f} % [{-iv['high']:+.1f}, {-iv['low']:+.1f}]"
                                                  .replace("-", "−") + (" ~" if iv["within_noise"] else ""))
        # (numbers only: the labels keep their hyphens)
        med = e["S2"]["median"]["IAE"]
        rows.append([label, _f(s1["x"] + s1["y"] + s1["z"]), _f(s1["psi"]), _f(med["x"] + med["y"] + med["z"]),
                     _f(med["psi"]), "" if label == full else cell(d["S2 position"]),
                     "" if label == full else cell(d["S2 yaw"])]
                    + ["" if label == full else cell(d[f"S5 {v} position"]) for v in vehicles]
                    + [f"{len(e['S2']['failed'])} / " + ", ".join(str(len(e['S5'][v]['failed'])) for v in vehicles)])
    L = ["## Ablation — AFOTISMC against itself", "",
         f"The deployed AFOTISMC set with one part removed, every other gain kept (FOTISMC: its own set, tuned by "
         f"the same protocol). Changes against the whole AFOTISMC, paired over the seeds, with 95 % intervals "
         f"(positive = worse without the part; ~ = within noise). S5 on {', '.join(vehicles)}: each vehicle's "
         "own set (the paper's vehicle: the deployed one) with the same part removed.", ""]
    L += [_table(["variant", "S1 Σ pos IAE", "S1 ψ IAE", "S2 median Σ pos", "S2 median ψ", "S2 pos change",
                  "S2 ψ change"] + [f"S5 {v} pos change" for v in vehicles] + ["failed S2 / S5 runs"], rows), ""]
    earns = []
    for label, c in concl.items():
        if label == full:
            continue
        iv = c["changes_vs_full"]["S2 position"]
        if iv is not None and not iv["within_noise"]:
            earns.append(f"{label}: S2 position " + f"{-iv['estimate']:+.1f} %".replace("-", "−"))
    L += ["What each change does to S2's position error, where it is outside noise: " + ("; ".join(earns) if earns else
                                                                  "no removed part changes it beyond noise") + ".",
          ""]
    return L, concl
