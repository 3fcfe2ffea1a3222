"""The one verdict rule (afotis_casadi.report.claims) on constructed numbers: every branch of every verdict."""
import math

import pytest

from afotis_casadi.report import claims
from afotis_casadi.report.claims import Claim, verdict

RANGE = Claim("X", "range", "smc", "position", (12.0, 31.0))
SINGLE = Claim("Y", "single", "smc", "yaw", (53.0, 53.0))
UP_TO = Claim("Z", "up to", "fogsmc", "yaw", (0.0, 58.0))


@pytest.mark.parametrize("claim, meas, word, margin", [
    (RANGE, [("p", 40.0)], "reproduces", 28.0),          # beyond the range: still reproduced
    (RANGE, [("p", 12.0)], "reproduces", 0.0),           # exactly the smaller end
    (RANGE, [("p", 5.0)], "smaller", -7.0),              # same direction, smaller
    (RANGE, [("p", -5.0)], "does not hold", -17.0),      # worse
    (RANGE, [("p", 0.0)], "does not hold", -12.0),       # equal is not an improvement
    (RANGE, [("a", 20.0), ("b", -1.0)], "does not hold", -13.0),  # worse in one named channel
    (RANGE, [("a", 20.0), ("b", 3.0)], "smaller", -9.0),
    (SINGLE, [("ψ", 53.0)], "reproduces", 0.0),
    (SINGLE, [("ψ", 52.9)], "smaller", -0.1),
    # "up to 58 %" needs a reduction near 58 (0.8 · 58 = 46.4): the −13.4 % the issue measured is smaller
    (UP_TO, [("ψ", 13.4)], "smaller", 13.4 - 46.4),
    (UP_TO, [("ψ", 50.0)], "reproduces", 50.0 - 46.4),
    (UP_TO, [("ψ", -839.5)], "does not hold", -839.5 - 46.4),
])
def test_claim_verdict_every_branch(claim, meas, word, margin):
    v = verdict(claim, meas)
    assert v.word == word
    assert v.margin_pp == pytest.approx(margin)


def test_the_issue_cases_are_no_longer_partly():
    """C6 with ISI U4 +839.5 % worse, and U1 8,093 against 8,091 (worse by 0.02 %), must not hold."""
    c6 = next(c for c in claims.CLAIMS if c.id == "C6")
    meas = [("U1", claims.reduction(8093.0, 8091.0)), ("U2", 30.0), ("U3", 30.0), ("U4", 25.0)]
    assert verdict(c6, meas).word == "does not hold"
    meas = [("U1", 25.0), ("U2", 30.0), ("U3", 30.0), ("U4", -839.5)]
    assert verdict(c6, meas).word == "does not hold"
    c5 = next(c for c in claims.CLAIMS if c.id == "C5")
    assert c5.up_to and verdict(c5, [("ψ", 13.4)]).word == "smaller"


def _m(ci):
    return {"chattering": {"index": {"U1": 0.1, "U2": ci, "U3": ci / 2, "U4": ci / 3}}}


def _results(s1=0.5, s2=0.6, s5=None):
    res = {"S1": {c: _m(x) for c, x in (("afotismc", s1), ("smc", 50.0), ("fogsmc", 9.0))},
           "S2": {c: {"median": _m(x)} for c, x in (("afotismc", s2), ("smc", 40.0), ("fogsmc", 8.0))}}
    if s5 is not None:
        res["S5"] = {v: {"afotismc": {"median": {"chattering_torques": x}}, "smc": {"median": {"chattering_torques": 0.4}}}
                     for v, x in s5.items()}
    return res


def test_chattering_verdict_holds_only_where_it_holds_everywhere():
    v, places = claims.chattering_verdict(_results(s5={"crazyflie": 0.8, "hummingbird": 0.9}))
    assert v.word == "reproduces" and set(places) == {"S1", "S2 median", "S5 crazyflie", "S5 hummingbird"}
    v, _ = claims.chattering_verdict(_results(s5={"paper": 571.0, "crazyflie": 0.8}))
    assert v.word == "does not hold" and "S5 paper (571 /s)" in v.detail and "crazyflie" not in v.detail
    v, _ = claims.chattering_verdict(_results(s1=1.2))
    assert v.word == "does not hold" and "S1 (1.2 /s)" in v.detail and "not flown" in v.detail
    v, _ = claims.chattering_verdict(_results(s2=1.0, s5={"paper": 1.0}))  # the threshold itself is within
    assert v.word == "reproduces"
    # every S5 seed of a vehicle diverged: no median, so it cannot hold there
    res = _results(s5={"paper": 0.5})
    del res["S5"]["paper"]["afotismc"]["median"]
    v, places = claims.chattering_verdict(res)
    assert v.word == "does not hold" and places["S5 paper"]["afotismc"] == math.inf


def _s3(factors):
    return {c: {"off": {"IAE": {"z": 1.0}}, "on": {"IAE": {"z": f}}} for c, f in factors.items()}


@pytest.mark.parametrize("factors, word", [
    ({"afotismc": 1.05, "smc": 1.5, "fogsmc": 1.2}, "reproduces"),
    ({"afotismc": 1.3, "smc": 1.5, "fogsmc": 1.4}, "smaller"),
    ({"afotismc": 1.05, "smc": 1.01, "fogsmc": 1.2}, "does not hold"),
])
def test_ground_verdict(factors, word):
    assert claims.ground_verdict(_s3(factors)).word == word


def _s4(z, e, isi=(3, 2, 1), chatter=(0.5, 0.5, 0.5)):
    return {f"{a:g}": {"IAE": {"z": zz}, "effort": ee, "ISI": {"U1": ii},
                       "chattering": {"index": {"U2": cc, "U3": cc / 2, "U4": cc / 3}}}
            for a, zz, ee, ii, cc in zip((0.1, 0.5, 0.9), z, e, isi, chatter)}


@pytest.mark.parametrize("z, e, isi, chatter, word", [
    ((3, 2, 1), (3, 2, 1), (3, 2, 1), (0.5, 0.5, 0.5), "reproduces"),
    ((3, 4, 1), (3, 2, 1), (3, 2, 1), (0.5, 0.5, 0.5), "smaller"),           # lower at the largest α, not monotonic
    ((0.047, 0.1, 0.255), (3, 2, 1), (3, 2, 1), (0.5, 0.5, 0.5), "does not hold"),  # z IAE rises 5.4×
    ((3, 2, 1), (1, 2, 3), (3, 2, 1), (0.5, 0.5, 0.5), "does not hold"),
    # the energy ISI U1 rises at every α while effort falls: the claim on energy does not hold
    ((3, 2, 1), (3, 2, 1), (8091, 8093, 8095), (0.5, 0.5, 0.5), "does not hold"),
    # monotonic, but α 0.9 chatters at 1.14 /s: not flyable, so at most smaller
    ((3, 2, 1), (3, 2, 1), (3, 2, 1), (0.5, 0.8, 1.14), "smaller"),
])
def test_trend_verdict(z, e, isi, chatter, word):
    v = claims.trend_verdict(_s4(z, e, isi, chatter))
    assert v.word == word
    if word == "does not hold":
        assert "higher" in v.detail
    if max(chatter) > 1:
        assert "0.9 (1.14 /s)" in v.detail


def test_khat_verdict_counts_time_at_the_cap():
    assert claims.khat_verdict({"S1": (4.5, 0.0), "S5 paper": (18.1, 0.0)}).word == "reproduces"
    v = claims.khat_verdict({"S1": (5.95, 0.48), "S2": (5.46, 0.0)})
    assert v.word == "does not hold" and "S1 48.0%" in v.detail


def test_verdict_words_are_checked():
    with pytest.raises(ValueError, match="partly"):
        claims.Verdict("partly", None, "")


def _iae(**kw):
    base = {c: 0.05 for c in ("x", "y", "z", "phi", "theta", "psi")}
    base.update(kw)
    return {"IAE": base}


def test_baseline_flags_name_untracked_channels_only():
    from afotis_casadi.report import reproduce
    hand = {"smc": _iae(psi=1.39), "fogsmc": _iae(), "afotismc": _iae()}
    s1 = {"smc": _iae(psi=34.9, x=0.2), "fogsmc": _iae(z=0.09), "afotismc": _iae(psi=50.0)}
    # SMC's ψ is 25× its hand-set value: flagged; its x is 4× (below the factor); FOGSMC's z is 1.8× but
    # below the floor; AFOTISMC is not a baseline
    assert reproduce.baseline_flags(s1, hand) == [("smc", "psi", 34.9, 1.39)]
    assert reproduce.baseline_flags({"smc": _iae(x=0.3)}, {"smc": _iae(x=0.05)}) == [("smc", "x", 0.3, 0.05)]
    assert reproduce.baseline_flags({"smc": _iae(x=0.09)}, {"smc": _iae(x=0.001)}) == []


def test_gain_set_choices_are_the_shipped_variants_and_hand():
    from afotis_casadi.cli.options import GAIN_SETS
    from afotis_casadi.control import controllers
    assert GAIN_SETS == (*controllers.TUNED_VARIANTS, "hand")


def _run(scenario="S2", seed=0, T=155.0, diverged=None, **iae):
    base = {c: 0.01 * T for c in ("x", "y", "z", "phi", "theta", "psi")}
    base.update(iae)
    return {"scenario": scenario, "controller": "smc", "seed": seed, "IAE": base, "duration": T,
            "diverged": diverged}


def test_failure_rule_on_constructed_runs():
    """Grounded or flying away (mean |e| above 0.5 m in an axis), lost in yaw (0.5 rad), diverged: failed; a
    run just inside each bound: not failed."""
    from afotis_casadi.report import failures
    assert failures.failure(_run()) is None
    assert failures.failure(_run(z=0.49 * 155)) is None and failures.failure(_run(psi=0.49 * 155)) is None
    assert failures.failure(_run(z=100.0)) == "mean |e_z| 0.645 m > 0.5 m"   # the issue's grounded SMC
    assert "e_ψ" in failures.failure(_run(psi=0.51 * 155))
    assert failures.failure(_run(diverged="phi beyond π/2 at t = 3 s")).startswith("diverged")
    assert failures.failure({"IAE": _run()["IAE"]}, duration=155.0) is None
    with pytest.raises(ValueError, match="duration"):
        failures.failure({"IAE": _run()["IAE"]})


def test_a_baseline_failing_too_many_seeds_makes_its_claims_not_judged():
    """6 of 100 S2 seeds failed (above 5 %): every S2 claim against that baseline is *not judged*, the others
    are judged; 5 of 100 is within the rule."""
    from afotis_casadi.report import failures
    runs = [_run(seed=s, z=100.0 if s < 6 else 1.0) for s in range(100)]
    failed = failures.campaign_failures({"runs": runs})
    assert len(failed["S2"]["smc"]["failed"]) == 6 and failures.too_many(failed, "S2", "smc")
    assert not failures.too_many(failures.campaign_failures({"runs": runs[1:96] + runs[6:11]}), "S2", "smc")
    med = {"IAE": {c: 1.0 for c in ("x", "y", "z", "phi", "theta", "psi")}, "ISI": {u: 1.0 for u in
                                                                                    ("U1", "U2", "U3", "U4")}}
    better = {"IAE": {c: 0.1 for c in med["IAE"]}, "ISI": {u: 0.1 for u in med["ISI"]}}
    res = {"S2": {"afotismc": {"median": better}, "smc": {"median": med}, "fogsmc": {"median": med}}}
    rows = {r["id"]: r for r in claims.judge(res, "S2", failed)}
    against_smc = [c.id for c in claims.CLAIMS if c.baseline == "smc"]
    assert all(rows[i]["verdict"] == "not judged" and rows[i]["margin_pp"] is None for i in against_smc)
    assert "smc fails 6 of 100 S2 runs" in rows["C1"]["detail"]
    assert all(rows[c.id]["verdict"] == "reproduces" for c in claims.CLAIMS if c.baseline == "fogsmc")


def test_paired_bootstrap_on_known_answers():
    """A constant ratio gives its reduction exactly, interval included; on iid noise around a known reduction
    the 95 % interval covers the truth in about 95 % of repeated experiments (binomial bounds), it is paired
    (a shared per-seed factor does not widen it), and the same seed gives the same interval."""
    import numpy as np

    from afotis_casadi.report import statistics
    rng = np.random.default_rng(5)
    old = rng.lognormal(size=(3, 100))
    iv = statistics.reduction_interval(0.6 * old, old)
    assert iv.estimate == pytest.approx(40.0) and iv.low == pytest.approx(40.0) and iv.high == pytest.approx(40.0)
    assert not iv.within_noise
    covered, n_exp = 0, 200
    for k in range(n_exp):
        r = np.random.default_rng(100 + k)
        o = 1.0 + 0.2 * r.standard_normal(60)
        n = 0.8 + 0.2 * r.standard_normal(60)        # medians 1 and 0.8: a true reduction of 20 %
        iv = statistics.reduction_interval(n, o, seed=k, n_resamples=500)
        covered += iv.low <= 20.0 <= iv.high
    assert 0.88 * n_exp <= covered <= 0.995 * n_exp, covered
    shared = rng.lognormal(sigma=1.0, size=80)       # a per-seed difficulty both controllers see
    paired = statistics.reduction_interval(0.7 * shared * (1 + 0.01 * rng.standard_normal(80)), shared)
    assert paired.high - paired.low < 3.0 and not paired.within_noise
    a = statistics.reduction_interval(rng.normal(1, 0.1, 50), rng.normal(1, 0.1, 50))
    assert a.within_noise
    noisy = 0.7 * shared * (1 + 0.01 * rng.standard_normal(80))
    once, twice = (statistics.reduction_interval(noisy, shared, seed=3) for _ in range(2))
    assert once == twice and once != statistics.reduction_interval(noisy, shared, seed=4)
    assert statistics.reduction_interval([1.0, np.inf], [1.0, 2.0]) is None  # a diverged run: no interval


def test_protocol_records_read_the_sets_and_parity_names_every_difference():
    """The shipped paper-vehicle sets' records are their provenance and gains (tuner, runs, tuned names = the
    box's, edges by the tuners' own box), and parity lists exactly the differences those records hold."""
    from afotis_casadi.control import controllers
    from afotis_casadi.report import protocol
    from afotis_casadi.tuning import gain_box
    recs = {}
    for c in ("smc", "fogsmc", "fotismc", "afotismc"):
        ctrl = controllers.get(c)
        r = recs[c] = protocol.tuning_record(ctrl)
        prov = ctrl.provenance
        assert r["tuner"] == prov["method"] and r["runs"] == prov["evaluations"]
        assert r["tuned"] == sorted(prov["problem"]["bounds"])
        box = gain_box(ctrl, names=list(prov["problem"]["bounds"]), bounds=prov["problem"]["bounds"])
        z = dict(zip(box.names, box.to_unit([ctrl.gains()[n] for n in box.names])))
        assert [n for n, _, _ in r["edge"]] == [n for n in box.names if min(z[n], 1 - z[n]) <= 1e-3]
        g = ctrl.gains()
        assert r["addons_on"] == sorted(n for n in protocol.addons(ctrl) if g[n] > 0)
    diffs = protocol.parity(recs)
    kinds = {d.split(" differ")[0] for d in diffs}
    same = lambda key: len({repr(r[key]) for r in recs.values()}) == 1
    assert ("add-ons switched on" in kinds) == (not same("addons_on")) and ("tuner" in kinds) == (not same("tuner"))
    assert protocol.parity({"a": recs["smc"], "b": dict(recs["smc"])}) == []
    close = {"a": {**recs["smc"], "runs": 590.0}, "b": {**recs["smc"], "runs": 605.0}}
    assert protocol.parity(close) == []  # one budget of 600, stopped a few runs either side
    assert protocol.parity({"a": {**recs["smc"], "runs": 600.0}, "b": {**recs["smc"], "runs": 1250.0}})


@pytest.mark.parametrize("gain_set", ["iae", "deployed"])
def test_each_protocols_shipped_sets_are_like_for_like(gain_set):
    """The paper's protocol (iae) and the deployed protocol's shipped sets have one tuner, budget, objective,
    scenarios and add-on state for all four laws; the deployed sets have every add-on on, the paper's none."""
    from afotis_casadi.control import controllers
    from afotis_casadi.report import protocol
    recs = {c: protocol.tuning_record(controllers.get(c, tuned=gain_set)) for c in ("smc", "fogsmc", "fotismc",
                                                                                       "afotismc")}
    assert protocol.parity(recs) == [], protocol.parity(recs)
    addons = set(protocol.addons(controllers.get("smc")))
    for c, r in recs.items():
        assert set(r["addons_on"]) == (addons if gain_set == "deployed" else set()), (c, r["addons_on"])


def test_deployed_problems_tune_every_addon_alike():
    """The deployed protocol's problem of every law tunes every add-on with the same bounds and start, over the
    same runs, weights and objective."""
    from afotis_casadi.report import retune
    probs = {c: retune.deployed_problem(c) for c in ("smc", "fogsmc", "fotismc", "afotismc")}
    addons = ("fc_pos", "fc_att", "fe_pos", "fe_att", "fo_pos", "fo_att", "dc_pos", "dc_att")
    ref = probs["smc"]
    for c, p in probs.items():
        assert set(addons) <= set(p.names), c
        assert [p.start[a] for a in addons] == [ref.start[a] for a in addons]
        assert p.box.as_dict() and all(p.box.as_dict()[a] == ref.box.as_dict()[a] for a in addons)
        assert (p.cases, p.weights, p.chatter, p.saturation, p.chatter_limit, p.aggregate, p.effort) == \
               (ref.cases, ref.weights, ref.chatter, ref.saturation, ref.chatter_limit, ref.aggregate, ref.effort)
