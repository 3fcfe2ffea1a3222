"""The NLP route: IPOPT on the deployed closed loop's cost with exact gradients (derivations/08, derivations/08)."""
from __future__ import annotations

import concurrent.futures
import math
import time

import casadi as ca
import numpy as np

from ..errors import ParameterError, TuningFailed
from ..model import scenarios, vehicles
from ..sim import simulate
from ..sim.batch import DIVERGED_COST
from . import continuation
from .cost import RolloutCost, nondifferentiable
from .problem import LSE_TEMPERATURE, TuningProblem, TuningResult, _check_budget, true_costs

#: IPOPT statuses that end a start normally: converged, or stopped by the budget or by a step too small
#: to change the cost. Any other status (``Invalid_Number_Detected``, ``Restoration_Failed``, …) is a failure.
#: IPOPT settings of the tuner: a limited-memory Hessian, and the barrier kept small from the start (monotone
#: μ from 1e-6, start points pushed only 1e-8 into the box, bound multipliers μ/slack rather than 1). IPOPT's
#: defaults (μ0 = 0.1, adaptive; push 1e-2) move the start towards the centre of the box first: measured on
#: the Crazyflie S5 ensemble, AFOTISMC from a cost of 11.2 its first step went to 31.7 and 600 evaluations
#: ended at the start, against 3.38 with these (derivations/08). Twenty L-BFGS pairs instead of IPOPT's six:
#: the same run reached 3.29 in the same 600 evaluations instead of 3.38.
IPOPT_OPTIONS = {"hessian_approximation": "limited-memory", "limited_memory_max_history": 20,
                 "mu_strategy": "monotone", "mu_init": 1e-6, "bound_push": 1e-8, "bound_frac": 1e-8,
                 "bound_mult_init_method": "mu-based",
                 "max_iter": 10000, "tol": 1e-8}

#: what one gradient counts in the budget, in forward runs: fixed, so that the same problem, budget and seed
#: stop at the same iterate on any machine (a measured ratio would make the result depend on the timings).
#: Measured with the compiled adjoint, Python included: 2.9–3.2 (``gradient_cost_in_forward_runs``).
GRADIENT_COST = 3.0

#: the share of a ``wall`` kept free besides the measured reserves: the VM's speed drifts within a run
WALL_MARGIN = 0.02

#: the first L-BFGS step's length in the unit cube (its largest component): IPOPT's first quasi-Newton matrix
#: is ``σ0 I`` with ``σ0 = ‖∇J(z0)‖∞ / FIRST_STEP`` (``limited_memory_init_val``; with the bound multipliers
#: starting μ-based, nothing else enters that first step). IPOPT's default σ0 = 1 ignores the gradient's
#: scale. Choice by measurement (derivations/08, item 4): paper-S1 from the shipped sets, 4.7 s of wall,
#: AFOTISMC on the whole runs 1.819 with σ0 = 1 and multipliers at 1, 1.753–1.789 with this; the Crazyflie's
#: ensemble as good or better for all four laws (0.2 cost FOGSMC half its progress there)
FIRST_STEP = 0.1

IPOPT_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "User_Requested_Stop", "Maximum_Iterations_Exceeded",
            "Search_Direction_Becomes_Too_Small", "Feasible_Point_Found")


def check_nlp(problem: TuningProblem):
    """Refuse, in one line, a problem the NLP cannot differentiate (the law or a cost term)."""
    if problem.saturation:
        raise ParameterError(f"the NLP route does not take the time-at-saturation term (saturation weight "
                             f"{problem.saturation:g}: a fraction of time is piecewise constant in the gains): "
                             f"use --method ga or --method cmaes, or --saturation 0")
    if problem.rotor_saturation:
        raise ParameterError(f"the NLP route does not take the rotors' time-at-limit term (weight "
                             f"{problem.rotor_saturation:g}: a fraction of time is piecewise constant in the gains): "
                             f"use --method ga or --method cmaes, or --rotor-saturation 0")
    values = problem.cascade.gains()
    bad = nondifferentiable(problem.cascade, values, problem.box)
    if bad:
        raise ParameterError(
            f"the NLP differentiates the law that flies, and {problem.controller}'s has "
            f"{', '.join(f'{b} = 0' for b in bad)} (no finite slope at 0): give {'them' if len(bad) > 1 else 'it'} "
            f"a width > 0 (a start set with one, or e.g. --bound {bad[0]}=1e-3:0.05), or use a derivative-free "
            f"method (--method ga or --method cmaes)")


#: the runs' forward-sweep states are kept between a value and the gradient at the same point up to this
#: much memory in all (S1's AFOTISMC: 129 MB a run); beyond it every gradient runs its forward sweep again
KEEP_TRAJECTORIES_BYTES = 2 << 30


class _Objective:
    """The problem's cost over its runs (:class:`RolloutCost` of the deployed loop), in unit-cube
    coordinates, with evaluation counting and a record of the best point seen.

    A gradient evaluation also yields the value, and both are cached: IPOPT's repeated requests at one point
    cost nothing (it asks the gradient at the start twice), and a gradient at the point whose value was just
    flown runs the backward sweep only (:class:`RolloutCost` keeps that forward sweep). ``evaluations``
    counts forward runs plus gradients at :data:`GRADIENT_COST` each; ``ratio`` is the measured one (mean
    gradient time / mean forward time in this run), reported only.
    """

    def __init__(self, problem: TuningProblem, threads=1):
        self.problem = problem
        params = vehicles.params(problem.vehicle)
        ctrl = problem.cascade
        # switches at 0 in the start set that the box does not move are left out of the graph, as simulate does
        off = tuple(n for n in ctrl.switches_off() if n not in problem.box.names)
        sims, self.costs = {}, []
        t0 = time.perf_counter()
        for s, seed in problem.cases:
            scen = scenarios.get(s)
            key = (scen.reference, scen.ground_effect, scen.loop)
            if key not in sims:
                sims[key] = simulate.Simulator.for_scenario(ctrl, scen, params=params, h=problem.h, jit=problem.jit,
                                                            moments=problem.moments, off=off)
            sim = sims[key]
            T = problem.horizon or sim.reference.duration
            plant = scen.with_seed(seed)
            self.costs.append(RolloutCost(sim, T, plant, problem.eps_abs, problem.effort,
                                          names=problem.box.names, jit=problem.jit, chatter=problem.chatter,
                                          chatter_limit=problem.chatter_limit))
        if sum(c.trajectory_bytes for c in self.costs) > KEEP_TRAJECTORIES_BYTES:
            for c in self.costs:
                c.release_trajectory()
        self.build_time = time.perf_counter() - t0
        # the runs are independent: the compiled sweeps release the GIL, so threads use the cores
        self.threads = max(1, min(int(threads), len(self.costs)))
        self._pool = None
        if self.threads > 1:
            from concurrent.futures import ThreadPoolExecutor
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="afotis-nlp")
        self.n_forward = self.n_gradient = 0
        self.t_forward = self.t_gradient = 0.0
        self._cache = self._grad_cache = None
        self.best = (math.inf, None)  # (true combined cost, z) of the best point evaluated
        self.best_finite = (math.inf, None)  # best point whose gradient was finite (restart point)
        self.limit = math.inf  # evaluations allowed; beyond it values and gradients are NaN (IPOPT stops)
        self.exhausted = False
        self.timed_out = self.stopped_by_monitor = False
        self.deadline = math.inf  # perf_counter time by which every evaluation must have ended
        self._took = {"value": [], "gradient": []}  # seconds of the evaluations that ran a sweep

    def _combine(self, values):
        """``(J, dJ/dJ_i weights)`` of the runs' costs; ``max`` becomes log-sum-exp for IPOPT."""
        v = np.asarray(values, dtype=float)
        agg = self.problem.aggregate
        if agg in ("sum", "mean"):
            w = self.problem.run_weights()
            return float(np.dot(w, v)), w
        if not np.all(np.isfinite(v)):
            return float(np.max(v)), np.full(v.size, np.nan)
        tau = LSE_TEMPERATURE
        m = v.max()
        e = np.exp((v - m) / tau)
        return float(m + tau * np.log(e.sum())), e / e.sum()

    def _map(self, f):
        return list(self._pool.map(f, self.costs)) if self._pool is not None else [f(c) for c in self.costs]

    def close(self):
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def _record(self, z, values):
        c = self.problem.combine(values)
        if math.isfinite(c) and c < self.best[0]:
            self.best = (c, z.copy())

    @property
    def ratio(self):
        """Measured cost of one gradient in forward runs (≥ 1)."""
        if self.n_gradient == 0 or self.n_forward == 0:
            return float("nan")
        return (self.t_gradient / self.n_gradient) / (self.t_forward / self.n_forward)

    def evaluations(self):
        """Forward-run equivalents spent: a gradient counts :data:`GRADIENT_COST`."""
        return len(self.costs) * (self.n_forward + GRADIENT_COST * self.n_gradient)

    def value(self, z):
        z = np.asarray(z, dtype=float).ravel()
        if self._cache is not None and np.array_equal(self._cache[0], z):
            return self._cache[1]
        if self.evaluations() + len(self.costs) > self.limit:
            self.exhausted = True
            return self._refused()
        if self._past_deadline("value"):
            return self._refused()
        g = self.problem.box.to_gains(z)
        t0 = time.perf_counter()
        values = self._map(lambda c: c(g))
        J, _ = self._combine(values)
        self._took["value"].append(time.perf_counter() - t0)
        self.t_forward += time.perf_counter() - t0
        self.n_forward += 1
        self._record(z, values)
        self._cache = (z.copy(), J)
        return J

    def expected(self, kind, reuses=True):
        """Seconds an evaluation of ``kind`` ("value" or "gradient") is expected to take: the longest of the
        last five (the first of a kind, which loads the code and touches fresh memory, only while it is the
        one there is); a gradient at a point not just flown also runs its forward sweep."""
        def longest(k):
            took = self._took[k]
            return max(took[1:][-5:] or took or [math.nan])
        t = longest(kind)
        if kind == "gradient":
            if not math.isfinite(t):
                t = GRADIENT_COST * longest("value")
            if not reuses:
                t += longest("value")
        return t

    def _past_deadline(self, kind, reuses=True):
        """Whether an evaluation started now would end after the deadline (then the wall ends this start:
        the evaluation is refused (:meth:`_refused`), IPOPT stops, and the best point flown is the result)."""
        if self.deadline == math.inf:
            return False
        t = self.expected(kind, reuses)
        if time.perf_counter() + (t if math.isfinite(t) else 0.0) > self.deadline:
            self.timed_out = True
        return self.timed_out

    def _refused(self):
        """The value returned for an evaluation the budget or the wall refuses. A NaN has IPOPT cut its step
        back (and then try a restoration) about a thousand times, 80 ms of calls on S1; a value it accepts has
        it ask the gradient next, whose NaN ends the solve at once. It is never recorded: the result is the
        best point flown (``best``)."""
        best = self.best[0]
        return best - abs(best) - 1.0 if math.isfinite(best) else -1.0

    def remember(self, z, values, seconds=None):
        """Cache the runs' ``values`` at ``z`` (flown outside :meth:`value`, e.g. the start's cost)."""
        self._cache = (np.asarray(z, dtype=float).ravel().copy(), self._combine(values)[0])
        if seconds is not None:
            self._took["value"].append(float(seconds))

    def value_and_gradient(self, z):
        z = np.asarray(z, dtype=float).ravel()
        if self._grad_cache is not None and np.array_equal(self._grad_cache[0], z):
            J, dz = self._grad_cache[1], self._grad_cache[2]
            if np.all(np.isfinite(dz)) and J < self.best_finite[0]:
                self.best_finite = (J, z.copy())
            return J, dz.copy()
        if self.evaluations() + GRADIENT_COST * len(self.costs) > self.limit:
            self.exhausted = True
            return math.nan, np.full(z.size, np.nan)
        if self._past_deadline("gradient", reuses=self._cache is not None and np.array_equal(self._cache[0], z)):
            return math.nan, np.full(z.size, np.nan)
        g = self.problem.box.to_gains(z)
        t0 = time.perf_counter()
        parts = self._map(lambda c: c.value_and_gradient(g))
        self._took["gradient"].append(time.perf_counter() - t0)
        J, w = self._combine([p[0] for p in parts])
        dJ = sum(wi * p[1] for wi, p in zip(w, parts))
        self._record(z, [p[0] for p in parts])
        if not np.all(np.isfinite(dJ)):
            dJ[:] = np.nan  # IPOPT then stops with Invalid_Number_Detected and tune_nlp restarts
        elif J < self.best_finite[0]:
            self.best_finite = (J, z.copy())
        self.t_gradient += time.perf_counter() - t0
        self.n_gradient += 1
        self._cache = (z.copy(), J)
        dz = dJ * self.problem.box.dgains_dz(z)
        self._grad_cache = (z.copy(), J, dz.copy())
        return J, dz

    def projected_gradient(self, z):
        """``‖P(z − ∇J) − z‖∞`` on the unit cube: 0 at a bound-constrained stationary point."""
        _, g = self.value_and_gradient(z)
        return float(np.max(np.abs(np.clip(z - g, 0.0, 1.0) - z)))


class _Dense(ca.Callback):
    """A CasADi Callback with dense inputs and outputs of the given ``(rows, cols)`` shapes."""

    def __init__(self, name, ins, outs):
        ca.Callback.__init__(self)
        self._ins, self._outs = ins, outs
        self.construct(name, {})

    def get_n_in(self):
        return len(self._ins)

    def get_n_out(self):
        return len(self._outs)

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(*self._ins[i])

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(*self._outs[i])


class _Value(_Dense):
    """``J(z)``, the flown cost, for IPOPT; its Jacobian is :class:`_Gradient`."""

    def __init__(self, obj, n):
        self.obj, self.n = obj, n
        super().__init__("tuning_cost", [(n, 1)], [(1, 1)])

    def eval(self, arg):
        return [self.obj.value(np.array(arg[0]))]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _Gradient(self.obj, self.n, name)
        return self._jac


class _Gradient(_Dense):
    """``∂J/∂z`` (a row) from the adjoint sweep; inputs ``z`` and the (unused) output ``J``."""

    def __init__(self, obj, n, name):
        self.obj = obj
        super().__init__(name, [(n, 1), (1, 1)], [(1, n)])

    def eval(self, arg):
        return [ca.DM(self.obj.value_and_gradient(np.array(arg[0]))[1]).T]


class _Iteration(ca.Callback):
    """IPOPT iteration callback: history, progress, and a stop once the budget is spent."""

    def __init__(self, n, on_iteration):
        ca.Callback.__init__(self)
        self.n, self.on_iteration = n, on_iteration
        self.construct("tuning_iteration", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.dense(1)
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.n)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        return [1 if self.on_iteration(np.array(arg[0]).ravel(), float(arg[1])) else 0]


def _per_iteration(obj):
    """Expected cost of one more IPOPT iteration in forward runs: a gradient and about one line-search value."""
    return GRADIENT_COST + 1.0


def screening_points(n, count, seed):
    """``count`` scrambled Sobol points in ``[0, 1]ⁿ`` (seeded): the multistart's candidates."""
    from scipy.stats import qmc
    if count <= 0:
        return np.zeros((0, n))
    return qmc.Sobol(n, scramble=True, seed=seed).random(count)


#: the most IPOPT starts and screened points one tune takes (each costs at least one closed-loop run)
MAX_STARTS = 1000
MAX_SCREEN = 100_000


def check_multistart(starts, screen, budget, prefix=""):
    """Refuse ``starts`` outside ``[1, min(budget, MAX_STARTS)]`` or ``screen`` outside ``[0, min(budget,
    MAX_SCREEN)]``: each start and each screened point costs at least one closed-loop run of the budget.
    ``prefix`` is put before the names in the message (``"--"`` for the command line)."""
    for label, v, lo, cap in (("starts", starts, 1, MAX_STARTS), ("screen", screen, 0, MAX_SCREEN)):
        top = min(cap, int(budget))
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= top:
            raise ParameterError(f"{prefix}{label} must lie in [{lo}, {top}] (at most the budget and {cap:,}), "
                                 f"got {v!r}")


def tune_nlp(problem: TuningProblem, budget=100, starts=1, seed=0, evaluator=None, progress=None,
             ipopt_options=None, screen=0, wall=None, prefix=None, watch=False) -> TuningResult:
    """Tune by IPOPT on the problem's cost of the deployed closed loop, with exact gradients (derivations/08).

    The objective is :class:`RolloutCost` of the law that flies (its regularisation widths > 0, checked by
    :func:`check_nlp`) with ``|e|`` and ``|ΔU|`` exact (``eps_abs = 0``), so every value IPOPT sees is the
    cost ``simulate`` reports for those gains (the ``max`` aggregate excepted: IPOPT sees its log-sum-exp
    bound, the result is ranked by the max itself).

    Parameters
    ----------
    budget : closed-loop evaluations (forward-run equivalents, gradients at their measured cost), shared
        by the screening and the starts; IPOPT is stopped when the next iteration would exceed it.
    starts : IPOPT starts; the first is the problem's start gains, the others the best points of the
        screening (or, without one, scrambled Sobol points). If the start gains diverge on a run (no
        gradient), every start comes from the screening.
    screen : Sobol points whose true cost is evaluated in one batch (in parallel through ``evaluator``)
        before the starts are chosen: a cheap global look at the box (multistart from a screening).
    evaluator : :class:`afotis_casadi.sim.batch.Evaluator` for the screening and the final check (default: serial);
        its number of local workers is also the number of threads the runs' rollouts use.
    progress : ``progress(text)`` called once per iteration.
    wall : seconds for the whole call (``None``: no limit), building and compiling included: IPOPT is
        stopped when the next iteration (as long as the longest so far) and the final check would not fit.
    prefix : seconds; horizon continuation (:mod:`afotis_casadi.tuning.continuation`): IPOPT first on the first
        ``prefix`` seconds of every run, its result judged (and, with budget and wall left, continued) on the
        whole runs. ``None``: the whole runs from the start.
    watch : with a ``prefix``, fly the prefix stage's point on the whole runs every few iterations and end the
        stage when that stops improving (:func:`afotis_casadi.tuning.continuation.tune_prefix_first`).

    Raises
    ------
    TuningFailed : every start ended with an IPOPT error status (the message names it).
    """
    _check_budget(budget)
    if wall is not None and (isinstance(wall, bool) or not isinstance(wall, (int, float))
                             or not math.isfinite(wall) or wall <= 0):
        raise ParameterError(f"wall must be a number of seconds > 0, got {wall!r}")
    check_multistart(starts, screen, budget)
    check_nlp(problem)
    t_start = time.perf_counter()
    threads = evaluator.workers if evaluator is not None and evaluator.backend == "processes" else 1

    def stage(prob, stage_budget, stage_wall, z_first, multistart=True, monitor=None, after=0.0):
        t0 = time.perf_counter()  # the stage's wall includes building its objective
        obj = _Objective(prob, threads)
        try:
            return _tune(prob, obj, stage_budget, starts if multistart else 1, seed, evaluator, progress,
                         ipopt_options, screen if multistart else 0, t0, stage_wall, z_first, monitor, after)
        finally:
            obj.close()

    if prefix is not None:  # (it checks the prefix first)
        return continuation.tune_prefix_first(
            problem, prefix, lambda p, b, w, z, monitor=None, after=0.0: stage(
                p, b, w, z, multistart=z is None, monitor=monitor, after=after),
            budget, wall, evaluator, progress, t_start, watched=watch)
    return stage(problem, budget, wall, None)


def _tune(problem, obj, budget, starts, seed, evaluator, progress, ipopt_options, screen, t_start, wall=None,
          z_first=None, monitor=None, after=0.0):
    box = problem.box
    n = len(box.names)
    z_default = problem.z_start if z_first is None else np.asarray(z_first, dtype=float)
    n_cases = len(problem.cases)
    g_default = box.to_gains(z_default)
    check = None
    if wall is not None:
        # the final check flies the winner on the batch path; its first use in a process loads the compiled
        # loop (about 1 s on S1), which would land after the deadline: pay it now, on the start, timed, while
        # this thread flies the start's cost
        def timed_check():
            t = time.perf_counter()
            true_costs(problem, [problem.full_gains(z_default)], evaluator)
            return time.perf_counter() - t
        pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="afotis-check")
        check = pool.submit(timed_check)
        pool.shutdown(wait=False)
    t0 = time.perf_counter()
    start_values = obj._map(lambda c: c(g_default))
    t_one = time.perf_counter() - t0  # one cost of every run
    cost_default = problem.combine(start_values)
    obj.remember(z_default, start_values, t_one)  # IPOPT's first request is this value
    start_flies = bool(np.all(np.isfinite(start_values)))
    t_check = check.result() if check is not None else 2 * t_one
    screened = []
    n_screen = n_cases  # the start's cost above; then the screening
    if screen:
        Z = screening_points(n, screen, seed)
        costs = true_costs(problem, [problem.full_gains(z) for z in Z], evaluator)
        n_screen += screen * n_cases
        screened = [Z[i] for i in np.argsort(costs) if costs[i] < DIVERGED_COST]
        if progress:
            progress(f"nlp screening: {screen} Sobol points, {len(screened)} fly, best cost "
                     f"{float(np.min(costs)):.6g}, {time.perf_counter() - t_start:.1f} s")
    if start_flies:
        z_starts = [z_default] + screened[:starts - 1]
    elif screened:
        z_starts = screened[:starts]  # a start that diverges has no gradient: the screening's best instead
    else:
        s, seed_ = problem.cases[int(np.argmax(~np.isfinite(start_values)))]
        raise ParameterError(f"the start gains of {problem.controller} diverge on {s} seed {seed_} (the NLP needs "
                             f"a start that flies): give a screening (--screen N: the best of N Sobol points "
                             f"start), other start gains (--gains), or use --method ga or --method cmaes")
    if len(z_starts) < starts:
        fill = screening_points(n, screen + starts, seed + 1)[screen:]
        z_starts += list(fill[:starts - len(z_starts)])
    history, finals = [], []
    spent_before = float(n_screen)
    for k, z0 in enumerate(z_starts):
        allowance = spent_before + (budget - spent_before) / (len(z_starts) - k)
        # the start point is evaluated already: the result is never worse than it
        obj.best = (cost_default, np.asarray(z_default, dtype=float)) if k == 0 and start_flies \
            else (math.inf, None)
        started = time.perf_counter() - t_start  # this start's beginning, for the wall stop

        def on_iteration(z, f, k=k, allowance=allowance):
            used = obj.evaluations() + n_screen
            history.append({"evaluations": used, "wall": time.perf_counter() - t_start, "cost": f, "start": k})
            if progress:
                progress(f"nlp start {k + 1}/{len(z_starts)} iter {len(history)}: cost {f:.6g}, "
                         f"{used:.1f}/{budget:g} evaluations, {time.perf_counter() - t_start:.1f} s")
            if obj.timed_out:  # an evaluation was refused for the wall: this start is over
                return True
            # the watch's check is waited for after the stage: none is sent that could not end by the deadline
            if monitor is not None and obj.best[1] is not None and time.perf_counter() + t_check <= obj.deadline \
                    and monitor(obj.best[1], k):
                obj.stopped_by_monitor = True
                return True
            return used + _per_iteration(obj) * n_cases > allowance

        restarts, z_run = 0, np.asarray(z0, dtype=float)
        obj.best_finite = (math.inf, None)
        obj.exhausted = obj.timed_out = obj.stopped_by_monitor = False
        obj.limit = allowance - n_screen
        if wall is not None:
            # this start's share of what is left, less the final check (1.5 times the start's, for the
            # VM's drift). The wall is held per evaluation (_Objective._past_deadline): one that would end
            # after the deadline is not begun, and the best point evaluated so far is the result, so no
            # partial iteration is lost (derivations/08, item 7)
            left = wall - started
            obj.deadline = t_start + started + left / (len(z_starts) - k) - (1.5 + after) * t_check \
                - WALL_MARGIN * wall
        first = {}
        if FIRST_STEP and "limited_memory_init_val" not in (ipopt_options or {}):
            _, g0 = obj.value_and_gradient(z_run)  # (cached: IPOPT's first request)
            gmax = float(np.max(np.abs(g0))) if np.all(np.isfinite(g0)) else 0.0
            if gmax > 0:
                first = {"limited_memory_init_val": gmax / FIRST_STEP}
        x = ca.MX.sym("z", n)
        value = _Value(obj, n)
        iteration = _Iteration(n, on_iteration)
        opts = {"iteration_callback": iteration, "print_time": False, "show_eval_warnings": False,
                "ipopt": {**IPOPT_OPTIONS, **first, "print_level": 0, "sb": "yes", **(ipopt_options or {})}}
        solver = ca.nlpsol("tuner", "ipopt", {"x": x, "f": value(x)}, opts)
        while True:
            solver(x0=z_run, lbx=0.0, ubx=1.0)
            status = solver.stats()["return_status"]
            # a gradient that overflowed (a diverging rollout): restart from the best point with a finite
            # gradient while budget remains
            room = obj.evaluations() + n_screen + 2 * _per_iteration(obj) * n_cases <= allowance
            z_next = obj.best_finite[1]
            if status != "Invalid_Number_Detected" or obj.exhausted or obj.timed_out or not room or restarts >= 3 \
                    or z_next is None or np.array_equal(z_next, z_run):
                break
            restarts += 1
            z_run = z_next
        obj.limit, obj.deadline = math.inf, math.inf
        if obj.exhausted or obj.timed_out or obj.stopped_by_monitor:
            status = "User_Requested_Stop"  # the budget, the wall or the monitor, not the solver, ended it
        c_best, z_best = obj.best
        if z_best is None:
            z_best = np.asarray(z0, dtype=float)
        finals.append({"start": k, "z0": np.asarray(z0).tolist(), "cost": c_best, "z": z_best.tolist(),
                       "stopped_by": "wall" if obj.timed_out else "budget" if obj.exhausted
                       else "monitor" if obj.stopped_by_monitor else "ipopt",
                       "gains": problem.full_gains(z_best), "ipopt_status": status, "ok": status in IPOPT_OK,
                       "restarts": restarts, "iterations": sum(1 for h in history if h["start"] == k)})
        spent_before = obj.evaluations() + n_screen
    ok = [f for f in finals if f["ok"] and math.isfinite(f["cost"])]
    if not ok:
        statuses = sorted({f["ipopt_status"] for f in finals if not f["ok"]} or {"no finite cost"})
        raise TuningFailed(f"IPOPT failed on every start of {problem.controller} ({', '.join(statuses)}); "
                           f"nothing was tuned")
    win = min(ok, key=lambda f: f["cost"])
    # the winner flown by the simulator (the batch path, as `simulate` flies it): the NLP's own cost of it
    # must be that number
    flown = float(true_costs(problem, [win["gains"]], evaluator)[0])
    evaluations = obj.evaluations() + n_screen + n_cases
    details = {"starts": finals, "gradient_cost_in_forward_runs": obj.ratio,
               "forward_runs": obj.n_forward * n_cases, "gradients": obj.n_gradient * n_cases,
               # the screening's runs, apart from the start's (both are in the evaluations)
               "screened": n_screen - n_cases, "start_runs": n_cases, "build_s": obj.build_time, "seed": seed,
               "budget": budget,
               "cost_nlp": win["cost"], "cost_flown": flown,
               "relative_difference": abs(flown - win["cost"]) / max(abs(flown), 1e-300)}
    win_z = np.asarray(win["z"])
    details["projected_gradient"] = obj.projected_gradient(win_z) if np.allclose(win_z, z_default) else None
    if not start_flies:  # the batch path's cost of a diverged run (finite, ranked by when it failed)
        cost_default = float(true_costs(problem, [problem.full_gains(z_default)], evaluator)[0])
    return TuningResult("nlp", problem.as_dict(), win["gains"], flown, cost_default, evaluations,
                        time.perf_counter() - t_start, history, details)
