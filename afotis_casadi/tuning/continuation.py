"""Horizon continuation for the NLP: IPOPT first on the first seconds of every run, then on the whole runs.

An iteration of the NLP costs a forward run and an adjoint sweep over every step of every run, so on a long
path (S1: 155 s, 155,000 steps) a wall of a few seconds buys only a few iterations. On the first ``prefix``
seconds the same law and the same cost, only shorter, give as many more iterations as the horizon is
shorter. The prefix stage's result is then judged, and continued when budget and wall remain, on the whole
runs. Every value IPOPT sees is the cost ``simulate`` reports for its horizon (the prefix's, then the
whole run's), and the result is ranked by the whole runs' flown cost (derivations/08, "Horizon
continuation").
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import math
import time

import numpy as np

from ..errors import ParameterError
from ..model import references, scenarios
from .problem import TuningProblem, TuningResult, true_costs


def run_horizon(problem: TuningProblem) -> float:
    """The shortest run of ``problem`` in seconds (its horizon, or its shortest scenario path)."""
    if problem.horizon is not None:
        return float(problem.horizon)
    return min(references.builtin(scenarios.get(s).reference).duration for s, _ in problem.cases)


def check_prefix(problem: TuningProblem, prefix):
    """``prefix`` as a float if it is a number of seconds in (0, the runs' horizon); else a one-line error."""
    if isinstance(prefix, bool) or not isinstance(prefix, (int, float)) or not math.isfinite(prefix) \
            or prefix <= 0:
        raise ParameterError(f"prefix must be a number of seconds > 0, got {prefix!r}")
    T = run_horizon(problem)
    if prefix >= T:
        raise ParameterError(f"prefix {prefix:g} s is not shorter than the runs' horizon {T:g} s (continuation "
                             f"needs a shorter first stage; leave the prefix out to tune on the whole runs)")
    return float(prefix)


#: the prefix stage's point is flown on the whole runs every MONITOR_EVERY iterations; after MONITOR_PATIENCE
#: such checks without a better whole-run cost the prefix stage ends and the whole runs continue from the best
#: point seen (measured on S1, AFOTISMC from the flight ensemble's optimum: its prefix points fly the whole run
#: at 1.824 after 4 iterations and 1.845, 1.854 after 9 and 19, against 1.844 at the start)
MONITOR_EVERY = 3
MONITOR_PATIENCE = 2


def tune_prefix_first(problem: TuningProblem, prefix, stage, budget, wall, evaluator, progress, t_start,
                      watched=False):
    """Run ``stage`` on the first ``prefix`` seconds (with ``watched``: watched on the whole runs), then on
    the whole runs.

    The prefix stage's result is flown on the whole runs. When the stage ended before the budget and the wall
    did (IPOPT converged, or the watch ended it), the whole runs continue from the best point by whole-run
    cost (the start, a watched point or the prefix stage's result) if there is room for an iteration.

    The watch (``watched``): every :data:`MONITOR_EVERY` iterations the prefix stage's best point is flown on
    the whole runs, on another thread beside the stage; when :data:`MONITOR_PATIENCE` checks in a row do not
    improve the best whole-run cost, the prefix stage ends there (its optimum no longer carries over). Off by
    default: the whole-run cost along the prefix iterates is not monotone, and on S1 it ended stages that
    were still carrying (derivations/08, item 7).

    Parameters
    ----------
    stage : ``stage(problem, budget, wall, z_first, monitor=None, after=0.0) -> TuningResult``, one NLP
        stage (``z_first``: its start in unit coordinates of ``problem``'s box, ``None`` for the problem's
        start; ``monitor(z, start) -> bool`` is called with the stage's best point and the IPOPT start's index
        after each iteration, ``True`` ends that start; ``after``: time to leave at the end of ``wall`` for
        work after the stage, in units of the stage's own final check).
    budget : forward-run equivalents of whole runs; a prefix run counts ``prefix / T`` of one.
    wall : seconds for everything (``None``: no limit), measured from ``t_start``.

    Returns
    -------
    TuningResult
        The best of the start, the watched points, the prefix stage's point and the whole-run stage's point
        by the whole runs' flown cost; ``details["stages"]`` keeps each stage's figures, ``details["watch"]``
        the checks.
    """
    prefix = check_prefix(problem, prefix)
    ratio = prefix / run_horizon(problem)
    short = dataclasses.replace(problem, horizon=prefix)
    z_start = problem.z_start

    def fly(z, gains=None):  # the whole runs' flown cost of unit point z (or of these gains), and its seconds
        t = time.perf_counter()
        gains = problem.full_gains(z) if gains is None else gains
        return float(true_costs(problem, [gains], evaluator)[0]), time.perf_counter() - t

    # the start's whole-run cost and the watch's checks fly on another thread (the evaluator's workers, or
    # the second core), beside the prefix stage: the watch costs IPOPT no time
    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="afotis-watch")
    try:
        first = pool.submit(fly, z_start)
        watch = {"start": None, "iterations": 0, "since": 0, "best": None, "checks": [], "pending": None}

        def settle():
            """Take in the pending check (waiting for it if it has not ended)."""
            if watch["best"] is None:
                c0, _ = first.result()
                watch["best"] = (c0, np.asarray(z_start, dtype=float))
            pending = watch["pending"]
            if pending is None:
                return
            iteration, fut, z = pending
            watch["pending"] = None
            c, _ = fut.result()
            watch["checks"].append({"iteration": iteration, "cost": c})
            if c < watch["best"][0]:
                watch["best"], watch["since"] = (c, z), 0
            else:
                watch["since"] += 1

        def monitor(z, start):
            if start != watch["start"]:  # a new IPOPT start of the stage: its own count and patience
                settle()
                watch.update(start=start, iterations=0, since=0)
            watch["iterations"] += 1
            if watch["iterations"] % MONITOR_EVERY:
                return False
            # the check submitted MONITOR_EVERY iterations ago is taken in now (it has flown beside them), so
            # the stage ends at the same iteration however fast the checks run: same problem, same result
            settle()
            if watch["since"] >= MONITOR_PATIENCE:
                return True
            zc = np.asarray(z, dtype=float).copy()
            watch["pending"] = (watch["iterations"], pool.submit(fly, zc), zc)
            return False

        left = None if wall is None else wall - (time.perf_counter() - t_start)
        spent = 2.0  # the start's and the prefix result's whole-run costs
        # the stage leaves room for its result's whole-run flight after it: about 1/ratio of its own final
        # check (a flight of the prefix), with the same margin
        r1 = stage(short, max(1.0, (budget - spent) / ratio), left, None, monitor=monitor if watched else None,
                   after=1.5 / ratio)
        z1 = problem.box.to_unit([r1.gains[k] for k in problem.box.names])
        c1, t1 = fly(z1, r1.gains)  # the very gains returned
        settle()
        c_start, t_full = first.result()
    finally:
        pool.shutdown(wait=True)
    t_full = min(t_full, t1)  # (the first flight may include loading the compiled loop)
    spent += r1.evaluations * ratio + len(watch["checks"])
    if progress:
        progress(f"nlp prefix {prefix:g} s: cost {r1.cost:.6g} there, {c1:.6g} on the whole runs (start "
                 f"{c_start:.6g}, best watched {watch['best'][0]:.6g}), {time.perf_counter() - t_start:.1f} s")
    # (whole-run cost, gains, which, unit point)
    candidates = [(c_start, problem.full_gains(z_start), "start", z_start), (c1, r1.gains, "prefix", z1)]
    if watch["best"][0] < c_start:
        candidates.append((watch["best"][0], problem.full_gains(watch["best"][1]), "watched", watch["best"][1]))
    stages = [{"horizon": prefix, **_stage_figures(r1)}]
    history = [{**h, "evaluations": h["evaluations"] * ratio, "horizon": prefix} for h in r1.history]
    ended = {s["stopped_by"] for s in r1.details["starts"]} <= {"ipopt", "monitor"}
    # an iteration on the whole runs, estimated from the prefix stage's (building and checks left out)
    steps = np.diff([h["wall"] for h in r1.history])
    per_iteration = (float(np.median(steps)) if steps.size else r1.wall) / ratio
    left = None if wall is None else wall - (time.perf_counter() - t_start)
    # the whole-run stage builds its objective, flies its start (the batch check beside it) and takes its
    # first gradient before its first iteration; it is worth starting when one iteration and the final check
    # fit after that (the wall is held per evaluation, so a partial iteration's points still count)
    ratio_g = r1.details.get("gradient_cost_in_forward_runs", math.nan)  # a gradient in forward runs, measured
    first = r1.details["build_s"] + (1 + (ratio_g if math.isfinite(ratio_g) else 3.0)) * t_full
    if ended and budget - spent > 0 and (left is None or left > first + per_iteration + 1.5 * t_full):
        # from the best point on the whole runs so far: a prefix optimum that does not carry over is no start
        z_from = min(candidates, key=lambda c: c[0])[3]
        r2 = stage(problem, budget - spent, left, z_from)
        spent += r2.evaluations
        candidates.append((r2.cost, r2.gains, "whole", None))
        stages.append({"horizon": run_horizon(problem), **_stage_figures(r2)})
        offset = history[-1]["evaluations"] if history else 0.0
        history += [{**h, "evaluations": h["evaluations"] + offset, "horizon": None} for h in r2.history]
    cost, gains, which, _ = min(candidates, key=lambda c: c[0])
    last = r2 if which == "whole" else r1
    details = {**last.details, "prefix": prefix, "stages": stages, "winner": which, "watch": watch["checks"],
               "relative_difference": max(s["relative_difference"] for s in stages),
               "starts": [f for s in stages for f in s["starts"]],
               "build_s": sum(s["build_s"] for s in stages)}
    if which == "start":  # no stage improved on it: its gradient is the prefix stage's (reported as such)
        details["projected_gradient"] = r1.details.get("projected_gradient")
    return TuningResult("nlp", {**problem.as_dict(), "prefix": prefix}, gains, cost, c_start, spent,
                        time.perf_counter() - t_start, history, details)


def _stage_figures(r: TuningResult) -> dict:
    d = r.details
    return {"gains": r.gains, "cost": r.cost, "cost_default": r.cost_default, "evaluations": r.evaluations,
            "wall": r.wall,
            "relative_difference": d["relative_difference"], "starts": d["starts"], "build_s": d["build_s"],
            "iterations": len(r.history)}
