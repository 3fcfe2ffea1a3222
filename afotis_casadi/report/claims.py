"""The paper's claims (derivations/09) and the one rule that judges them.

The same three words, computed here, appear in ``report.md`` and in ``results.json`` (``conclusions``):

* ``reproduces``: in *every* channel the claim names, AFOTISMC improves by at least the claimed figure. That
  is the smaller end of a range. For an "up to X %" claim it is :data:`NEAR` · X, because a claim of "up to
  −58 %" is not reproduced by −13 %.
* ``smaller``: *same direction, smaller*. Every named channel improves, but some by less than that.
* ``does not hold``: in at least one named channel, AFOTISMC is worse than the baseline, or equal to it.
* ``not judged``: the baseline fails more than 5 % of the scenario's runs (:mod:`afotis_casadi.report.failures`):
  a reduction against it measures its failure, so it is never counted as a claim met.

The margin is the smallest measured reduction minus the threshold, in percentage points. It is negative when
short of the claim.

The claims that are not percentages follow the same words:

* :func:`chattering_verdict`, "eliminates chattering": ``reproduces`` only when AFOTISMC's largest torque
  chattering index is at most :data:`CHATTER_THRESHOLD` on S1, on the S2 median and on the S5 median of every
  vehicle flown. Otherwise ``does not hold``, naming where it fails.
* :func:`ground_verdict`, "the adaptive law compensates the ground effect":
  * ``reproduces``: AFOTISMC's z-IAE factor (ground effect on / off) is the smallest of all and within 10 %;
  * ``smaller``: it is the smallest, but above 1.1;
  * ``does not hold``: some controller degrades less.
* :func:`trend_verdict`, "larger α lowers energy and altitude error", on z IAE, the energy ISI U1 and the
  effort about hover:
  * ``reproduces``: all fall monotonically, and no α chatters above the threshold;
  * ``smaller``: all are lower at the largest α, but not monotonically (or an α chatters);
  * ``does not hold``: one is higher at the largest α.
* :func:`khat_verdict`, "the adaptive gains stay bounded": ``reproduces`` only when no k̂ ever sits at its
  projection cap. A gain held by the cap is bounded by the cap, not by the law.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..model.names import CHANNELS, INPUT_NAMES, POSITION
from ..sim.metrics import CHATTER_THRESHOLD, TORQUES
from . import failures, statistics

#: an "up to X %" claim is reproduced by a reduction of at least NEAR · X
NEAR = 0.8
WORDS = ("reproduces", "smaller", "does not hold", "not judged")

#: the rule, as the report states it
RULE = ("*reproduces*: every channel the claim names improves by at least the claimed figure (the smaller "
        f"end of a range; for \"up to X %\", at least {NEAR:g}·X). *smaller* (same direction, smaller): every "
        "named channel improves, some by less. *does not hold*: AFOTISMC is worse than (or equal to) the "
        "baseline in at least one named channel. Margin: the smallest measured reduction minus that "
        "threshold, in percentage points (negative = short of the claim). *not judged*: the baseline fails more "
        "than 5 % of the scenario's runs (failure rule below), so the claim is not counted either way.")


@dataclasses.dataclass(frozen=True)
class Claim:
    """A claim of the paper (derivations/09): AFOTISMC's % change against ``baseline`` on a ``quantity``."""
    id: str
    text: str
    baseline: str
    quantity: str        # "position", "yaw", "all-states", "ISI"
    claimed: tuple       # claimed reduction in %, (low, high); a single figure has low == high; (0, X): up to X

    @property
    def up_to(self) -> bool:
        """True for an "up to X %" claim (its claimed range starts at 0)."""
        return self.claimed[0] == 0 and self.claimed[1] > 0

    @property
    def threshold(self) -> float:
        """The reduction (%) that reproduces the claim."""
        return NEAR * self.claimed[1] if self.up_to else self.claimed[0]


CLAIMS = (
    Claim("C1", "vs SMC: position IAE −53 % (abstract)", "smc", "position", (53.0, 53.0)),
    Claim("C2", "vs SMC: yaw IAE −77 % (abstract)", "smc", "yaw", (77.0, 77.0)),
    Claim("C3", "vs SMC: IAE −62…−84 % over all states (body text)", "smc", "all-states", (62.0, 84.0)),
    Claim("C4", "vs FOGSMC: position IAE −12…−31 %", "fogsmc", "position", (12.0, 31.0)),
    Claim("C5", "vs FOGSMC: yaw IAE up to −58 %", "fogsmc", "yaw", (0.0, 58.0)),
    Claim("C6", "vs SMC: control energy ISI −20…−40 % in all channels", "smc", "ISI", (20.0, 40.0)),
    Claim("C7", "vs FOGSMC: control energy ISI −20…−40 % in all channels", "fogsmc", "ISI", (20.0, 40.0)),
)


@dataclasses.dataclass(frozen=True)
class Verdict:
    """One claim judged: the word (:data:`WORDS`), the margin in percentage points (``None`` for the claims
    that are not percentages) and what decided it."""
    word: str
    margin_pp: float | None
    detail: str

    def __post_init__(self):
        if self.word not in WORDS:
            raise ValueError(f"verdict word must be one of {WORDS}, got {self.word!r}")


def reduction(new, old):
    """% reduction of ``new`` against ``old`` (positive = AFOTISMC lower)."""
    return 100.0 * (old - new) / old


def measured(m_new, m_old, quantity):
    """The measured reductions of a claim's ``quantity``: a list of ``(channel label, %)``."""
    if quantity == "position":
        return [("x+y+z", reduction(sum(m_new["IAE"][c] for c in POSITION), sum(m_old["IAE"][c] for c in POSITION)))]
    if quantity == "yaw":
        return [("ψ", reduction(m_new["IAE"]["psi"], m_old["IAE"]["psi"]))]
    if quantity == "all-states":
        return [(c, reduction(m_new["IAE"][c], m_old["IAE"][c])) for c in CHANNELS]
    return [(u, reduction(m_new["ISI"][u], m_old["ISI"][u])) for u in INPUT_NAMES]


def verdict(claim: Claim, meas) -> Verdict:
    """Judge ``claim`` on its measured reductions ``meas`` (``[(label, %)]``) by :data:`RULE`."""
    label, worst = min(meas, key=lambda kv: kv[1])
    margin = float(worst - claim.threshold)
    if worst <= 0:
        word = "does not hold"
    elif worst >= claim.threshold:
        word = "reproduces"
    else:
        word = "smaller"
    return Verdict(word, margin, f"weakest channel {label}: {-worst:+.1f} % against the threshold "
                                 f"−{claim.threshold:g} %")


def channels(quantity):
    """The channels a claim's ``quantity`` names, as :func:`measured` groups them: ``[(label, [(kind, name)])]``."""
    if quantity == "position":
        return [("x+y+z", [("IAE", c) for c in POSITION])]
    if quantity == "yaw":
        return [("ψ", [("IAE", "psi")])]
    if quantity == "all-states":
        return [(c, [("IAE", c)]) for c in CHANNELS]
    return [(u, [("ISI", u)]) for u in INPUT_NAMES]


def intervals(samples_new, samples_old, quantity, seed=0):
    """The paired-bootstrap interval of each measured reduction of ``quantity`` over the seeds
    (:func:`afotis_casadi.report.statistics.reduction_interval`); ``samples_*`` are an S2 entry's ``samples``
    (``{"IAE": {ch: [per seed]}, "ISI": {...}}``). ``[(label, Interval or None)]``."""
    out = []
    for label, names in channels(quantity):
        new = [samples_new[k][n] for k, n in names]
        old = [samples_old[k][n] for k, n in names]
        out.append((label, statistics.reduction_interval(new, old, seed=seed)))
    return out


def s5_samples(results, vehicle) -> dict:
    """Per controller, S5's per-seed IAE and ISI on ``vehicle`` (a diverged seed counts as ∞, as on S2):
    ``{controller: {"IAE": {ch: [per seed]}, "ISI": {u: [...]}}}``."""
    out = {}
    for c, m in results["S5"][vehicle].items():
        runs = [m["runs"][k] for k in sorted(m["runs"], key=int)]
        if not runs or any(r.get("ISI") is None for r in runs):
            continue
        out[c] = {kind: {n: [float("inf") if r["diverged"] else r[kind][n] for r in runs] for n in names}
                  for kind, names in (("IAE", CHANNELS), ("ISI", INPUT_NAMES))}
    return out


def scenario_data(results, scenario):
    """``(medians, samples)`` per controller of ``scenario``: ``S1`` (the run; no samples), ``S2`` (medians and
    per-seed samples) or ``S5 <vehicle>`` (the same over the vehicle's seeds)."""
    if scenario == "S1":
        return results["S1"], None
    if scenario == "S2":
        return ({c: v["median"] for c, v in results["S2"].items()},
                {c: v["samples"] for c, v in results["S2"].items() if "samples" in v})
    if scenario.startswith("S5 "):
        samples = s5_samples(results, scenario[3:])
        medians = {c: {kind: {n: float(np.median(x)) for n, x in by.items()} for kind, by in smp.items()}
                   for c, smp in samples.items()}
        return medians, samples
    raise ValueError(f"no claims are judged on {scenario!r} (S1, S2 or 'S5 <vehicle>')")


def judge(results, scenario="S1", failed=None) -> list:
    """Every claim against ``scenario`` (``S1``: the single run; ``S2`` or ``S5 <vehicle>``: the medians over
    the seeds, with the paired-bootstrap interval of each reduction), as dicts for ``results.json`` and the
    report. ``failed``: the campaign's :func:`~afotis_casadi.report.failures.campaign_failures`; a baseline
    failing too many of the scenario's runs makes the claims against it *not judged*."""
    medians, samples = scenario_data(results, scenario)
    rows = []
    for cl in CLAIMS:
        if "afotismc" not in medians or cl.baseline not in medians:
            continue
        meas = measured(medians["afotismc"], medians[cl.baseline], cl.quantity)
        v = verdict(cl, meas)
        if failed is not None and failures.too_many(failed, scenario, cl.baseline):
            e = failed[scenario][cl.baseline]
            v = Verdict("not judged", None, f"{cl.baseline} fails {len(e['failed'])} of {e['runs']} {scenario} runs "
                                            f"(more than {failures.MAX_FAILED:.0%}): {v.detail}")
        row = {"id": cl.id, "claim": cl.text, "claimed": list(cl.claimed), "threshold": cl.threshold,
               "measured": [[k, float(x)] for k, x in meas], "verdict": v.word, "margin_pp": v.margin_pp,
               "detail": v.detail, "scenario": scenario}
        if samples and "afotismc" in samples and cl.baseline in samples:
            ivs = intervals(samples["afotismc"], samples[cl.baseline], cl.quantity)
            row["intervals"] = [[k, None if iv is None else iv.to_dict()] for k, iv in ivs]
        rows.append(row)
    return rows


def _worst_torque(m):
    return max(m["chattering"]["index"][u] for u in TORQUES)  # a run or an S2 percentile, one schema


def chattering_verdict(results) -> tuple[Verdict, dict]:
    """"Eliminates chattering", judged where the controllers fly: S1, the S2 median and the S5 median of every
    vehicle in ``results["S5"]``. Returns the verdict and the largest torque index per place and controller."""
    places = {"S1": {c: _worst_torque(results["S1"][c]) for c in results["S1"]},
              "S2 median": {c: _worst_torque(results["S2"][c]["median"]) for c in results["S2"]}}
    for v, by_c in (results.get("S5") or {}).items():
        places[f"S5 {v}"] = {c: m["median"]["chattering_torques"] for c, m in by_c.items() if "median" in m}
        if "afotismc" not in places[f"S5 {v}"]:
            places[f"S5 {v}"]["afotismc"] = float("inf")  # every seed diverged
    above = [(p, d["afotismc"]) for p, d in places.items() if d["afotismc"] > CHATTER_THRESHOLD]
    where = ", ".join(places)
    if above:
        word = "does not hold"
        detail = "above {:g} /s on ".format(CHATTER_THRESHOLD) + ", ".join(f"{p} ({x:.3g} /s)" for p, x in above)
    else:
        word = "reproduces"
        detail = f"at most {CHATTER_THRESHOLD:g} /s on every torque on {where}"
    if not results.get("S5"):
        detail += "; S5 (real vehicles) was not flown, so this is judged on S1 and S2 only"
    return Verdict(word, None, detail), places


def ground_degradation(s3):
    """``IAE_z(ground effect on) / IAE_z(off)`` per controller."""
    return {c: v["on"]["IAE"]["z"] / v["off"]["IAE"]["z"] for c, v in s3.items()}


def ground_verdict(s3) -> Verdict:
    """S3's verdict from :func:`ground_degradation`: AFOTISMC's z IAE grows least with ground effect on
    (reproduces when it grows by at most 10 %, smaller beyond), else does not hold."""
    d = ground_degradation(s3)
    best = min(d, key=d.get)
    a = d["afotismc"]
    if best != "afotismc":
        word = "does not hold"
    else:
        word = "reproduces" if a <= 1.1 else "smaller"
    others = ", ".join(f"{c} ×{r:.3g}" for c, r in d.items() if c != "afotismc")
    return Verdict(word, None, f"ground effect multiplies AFOTISMC's z IAE by ×{a:.3g} ({others}); "
                               "reproduces = the smallest factor of all and within 10 %")


#: S4's quantities: altitude error, the paper's energy (ISI of U1) and the effort about hover
TREND = (("z IAE", lambda m: m["IAE"]["z"]), ("ISI U1", lambda m: m["ISI"]["U1"]), ("effort", lambda m: m["effort"]))


def trend_verdict(s4) -> Verdict:
    """S4's verdict, "larger α lowers energy and altitude error": z IAE, the energy ISI U1 and the effort about
    hover all fall monotonically as α grows (reproduces), or all end lower (smaller); one higher at the largest
    α: does not hold. An α whose largest torque chattering index is above :data:`CHATTER_THRESHOLD` does not
    fly, so a trend that needs one is at most *smaller*, and the detail names it."""
    a = sorted(s4, key=float)
    series = [(name, [get(s4[k]) for k in a]) for name, get in TREND if all(_has(s4[k], get) for k in a)]
    mono = all(all(v[i + 1] <= v[i] for i in range(len(v) - 1)) for _, v in series)
    lower = all(v[-1] < v[0] for _, v in series)
    higher = [n for n, v in series if v[-1] >= v[0]]
    loud = [(k, _worst_torque(s4[k])) for k in a if "chattering" in s4[k] and _worst_torque(s4[k]) > CHATTER_THRESHOLD]
    word = "reproduces" if mono else ("smaller" if lower else "does not hold")
    if word == "reproduces" and loud:
        word = "smaller"
    detail = (f"α {a[0]} → {a[-1]}: " + ", ".join(f"{n} ×{v[-1] / v[0]:.3g}" for n, v in series)
              + ("" if mono else ", not monotonic" if lower else " (" + " and ".join(higher) + " higher)")
              + ("; torque chattering above {:g} /s at α ".format(CHATTER_THRESHOLD)
                 + ", ".join(f"{k} ({x:.3g} /s)" for k, x in loud) if loud else ""))
    return Verdict(word, None, detail)


def _has(m, get):
    try:
        get(m)
        return True
    except (KeyError, TypeError):
        return False


def khat_verdict(places) -> Verdict:
    """``places``: ``{place: (largest k̂, worst fraction of time at the cap)}`` for AFOTISMC."""
    held = [(p, cap) for p, (_, cap) in places.items() if cap is not None and cap > 0]
    kmax = ", ".join(f"{p} {k:.3g}" for p, (k, _) in places.items() if k is not None)
    if held:
        return Verdict("does not hold", None, "k̂ sits at its projection cap: " + ", ".join(
            f"{p} {cap:.1%} of the time" for p, cap in held) + f" (largest k̂: {kmax})")
    return Verdict("reproduces", None, f"no k̂ ever at its projection cap (largest k̂: {kmax})")
