"""Which runs fail, by one stated rule, and what that does to a claim.

A run **fails** when it diverged (the simulator stopped it: a non-finite state or a tilt past π/2), or when its
mean absolute tracking error over the flight, ``IAE / duration``, is above :data:`FAIL_POSITION` in any position
axis or above :data:`FAIL_YAW` in yaw. That is a vehicle on the ground, flying away or lost, not one tracking
badly. On R155 a run at the threshold is about 50 times AFOTISMC's median error. The same rule holds for every
controller, every scenario and every vehicle.

A claim against a baseline that fails more than :data:`MAX_FAILED` of a scenario's runs is not judged there
(the word ``not judged``). The reduction against it would measure the failure, not the controller, so it is
never counted as a claim met.
"""
from __future__ import annotations

from ..model.names import POSITION

#: mean |error| (m) in a position axis above which a run has failed
FAIL_POSITION = 0.5
#: mean |error| (rad) in yaw above which a run has failed
FAIL_YAW = 0.5
#: the share of a scenario's runs a baseline may fail and still be compared against
MAX_FAILED = 0.05

RULE = (f"a run fails when it diverged, or its mean absolute error over the flight (IAE / duration) is above "
        f"{FAIL_POSITION:g} m in x, y or z or above {FAIL_YAW:g} rad in ψ (grounded, flying away or lost). A "
        f"claim against a baseline that fails more than {MAX_FAILED:.0%} of a scenario's runs is *not judged* "
        "there.")


def failure(metrics, duration=None) -> str | None:
    """Why the run of ``metrics`` (a :class:`~afotis_casadi.sim.metrics.RunMetrics` or its dict) failed, or
    ``None`` if it did not. ``duration`` (s) overrides the run's own (for records that do not keep it)."""
    if metrics.get("diverged"):
        return f"diverged: {metrics['diverged']}"
    T = duration if duration is not None else metrics.get("duration")
    if not T or T <= 0:
        raise ValueError(f"a run's duration must be positive to judge it, got {T!r}")
    iae = metrics["IAE"]
    for ch in POSITION:
        if iae[ch] / T > FAIL_POSITION:
            return f"mean |e_{ch}| {iae[ch] / T:.3g} m > {FAIL_POSITION:g} m"
    if iae["psi"] / T > FAIL_YAW:
        return f"mean |e_ψ| {iae['psi'] / T:.3g} rad > {FAIL_YAW:g} rad"
    return None


def campaign_failures(results, s5_duration=28.0) -> dict:
    """Every failed run of a campaign: ``{scenario: {controller: {"runs": n, "failed": [[seed, reason], ...]}}}``
    over S1–S4 (``results["runs"]``) and ``S5 <vehicle>`` (its per-seed records, ``s5_duration`` where a record
    has no duration)."""
    out: dict = {}
    for r in results.get("runs", []):
        entry = out.setdefault(r["scenario"], {}).setdefault(r["controller"], {"runs": 0, "failed": []})
        entry["runs"] += 1
        why = failure(r)
        if why:
            entry["failed"].append([r["seed"], why])
    for v, by_c in (results.get("S5") or {}).items():
        for c, m in by_c.items():
            entry = out.setdefault(f"S5 {v}", {}).setdefault(c, {"runs": 0, "failed": []})
            for seed, rec in m.get("runs", {}).items():
                entry["runs"] += 1
                why = failure(rec, rec.get("duration") or s5_duration)
                if why:
                    entry["failed"].append([int(seed), why])
    return out


def share_failed(entry) -> float:
    """The failed share of one ``campaign_failures`` entry."""
    return len(entry["failed"]) / entry["runs"] if entry["runs"] else 0.0


def too_many(failures, scenario, controller) -> bool:
    """Whether ``controller`` fails more than :data:`MAX_FAILED` of ``scenario``'s runs."""
    entry = failures.get(scenario, {}).get(controller)
    return entry is not None and share_failed(entry) > MAX_FAILED
