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


def _s4(z, e):
    return {f"{a:g}": {"IAE": {"z": zz}, "effort": ee} for a, zz, ee in zip((0.1, 0.5, 0.9), z, e)}


@pytest.mark.parametrize("z, e, word", [
    ((3, 2, 1), (3, 2, 1), "reproduces"),
    ((3, 4, 1), (3, 2, 1), "smaller"),           # lower at the largest α, not monotonic
    ((0.047, 0.1, 0.255), (3, 2, 1), "does not hold"),  # z IAE rises 5.4×: the issue's case
    ((3, 2, 1), (1, 2, 3), "does not hold"),
])
def test_trend_verdict(z, e, word):
    v = claims.trend_verdict(_s4(z, e))
    assert v.word == word
    if word == "does not hold":
        assert "higher" in v.detail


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
