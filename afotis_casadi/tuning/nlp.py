"""The NLP route: IPOPT on the smoothed rolled-out cost with exact gradients (SPEC §9, derivations/08)."""
from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from ..errors import ParameterError
from .cost import RolloutCost, smoothed
from .problem import LSE_TEMPERATURE, TuningProblem, TuningResult, _check_budget, true_cost, true_costs


# -- NLP ---------------------------------------------------------------------------------------------------

class _Objective:
    """Σ over the problem's runs of :class:`RolloutCost`, in unit-cube coordinates, with evaluation counting.

    A gradient evaluation also yields the value; it is cached so IPOPT's value request at the same point
    costs nothing. ``evaluations`` counts forward runs plus gradients weighted by their measured cost
    (mean gradient time / mean forward time, both measured in this run).
    """

    def __init__(self, problem: TuningProblem):
        from .. import references, scenarios, simulate, vehicles
        self.problem = problem
        if problem.saturation:
            raise ParameterError("the NLP route does not take the time-at-saturation term (it is not "
                                 "differentiable): use --method ga, or --saturation 0")
        params = vehicles.params(problem.vehicle)
        ctrl = smoothed(problem._controller, problem.eps_sign, problem.eps_sig)
        sims, self.costs = {}, []
        t0 = time.perf_counter()
        for s, seed in problem.cases:
            scen = scenarios.get(s)
            key = (scen.reference, scen.ground_effect, scen.loop)
            if key not in sims:
                sims[key] = simulate.Simulator(ctrl, references.builtin(scen.reference), h=problem.h,
                                               ground=scen.ground_effect, params=params, loop=scen.loop)
            sim = sims[key]
            T = problem.horizon or sim.reference.duration
            self.costs.append(RolloutCost(sim, T, scen.with_seed(seed), problem.eps_abs, problem.effort,
                                          names=problem.box.names, jit=problem.jit, chatter=problem.chatter))
        self.build_time = time.perf_counter() - t0
        self.n_forward = self.n_gradient = 0
        self.t_forward = self.t_gradient = 0.0
        self._cache = None
        self.best_finite = (math.inf, None)  # best point whose gradient was finite (restart point)
        self.limit = math.inf  # evaluations allowed; beyond it values and gradients are NaN (IPOPT stops)

    def _combine(self, values):
        """Aggregate the runs' smoothed costs: ``(J, dJ/dJ_i weights)``; ``max`` becomes log-sum-exp."""
        v = np.asarray(values, dtype=float)
        agg = self.problem.aggregate
        if agg == "sum":
            return float(v.sum()), np.ones(v.size)
        if agg == "mean":
            return float(v.mean()), np.full(v.size, 1.0 / v.size)
        if not np.all(np.isfinite(v)):
            return float(np.max(v)), np.full(v.size, np.nan)
        tau = LSE_TEMPERATURE
        m = v.max()
        e = np.exp((v - m) / tau)
        return float(m + tau * np.log(e.sum())), e / e.sum()

    @property
    def ratio(self):
        """Measured cost of one gradient in forward runs (≥ 1)."""
        if self.n_gradient == 0 or self.n_forward == 0:
            return float("nan")
        return (self.t_gradient / self.n_gradient) / (self.t_forward / self.n_forward)

    def evaluations(self, ratio=None):
        r = self.ratio if ratio is None else ratio
        r = 3.0 if not math.isfinite(r) else r
        return len(self.costs) * (self.n_forward + r * self.n_gradient)

    def value(self, z):
        z = np.asarray(z, dtype=float).ravel()
        if self._cache is not None and np.array_equal(self._cache[0], z):
            return self._cache[1]
        if self.evaluations() + len(self.costs) > self.limit:
            return math.nan
        g = self.problem.box.to_gains(z)
        t0 = time.perf_counter()
        J, _ = self._combine([c(g) for c in self.costs])
        self.t_forward += time.perf_counter() - t0
        self.n_forward += 1
        self._cache = (z.copy(), J)
        return J

    def value_and_gradient(self, z):
        z = np.asarray(z, dtype=float).ravel()
        r = self.ratio if math.isfinite(self.ratio) else 3.0
        if self.evaluations() + r * len(self.costs) > self.limit:
            return math.nan, np.full(z.size, np.nan)
        g = self.problem.box.to_gains(z)
        t0 = time.perf_counter()
        parts = [c.value_and_gradient(g) for c in self.costs]
        J, w = self._combine([p[0] for p in parts])
        dJ = sum(wi * p[1] for wi, p in zip(w, parts))
        if not np.all(np.isfinite(dJ)):
            dJ[:] = np.nan  # IPOPT then stops with Invalid_Number_Detected and tune_nlp restarts
        elif J < self.best_finite[0]:
            self.best_finite = (J, z.copy())
        self.t_gradient += time.perf_counter() - t0
        self.n_gradient += 1
        self._cache = (z.copy(), J)
        return J, dJ * self.problem.box.dgains_dz(z)


class _Value(ca.Callback):
    def __init__(self, obj, n):
        ca.Callback.__init__(self)
        self.obj, self.n = obj, n
        self.construct("tuning_cost", {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1)

    def eval(self, arg):
        return [self.obj.value(np.array(arg[0]))]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _Gradient(self.obj, self.n, name)
        return self._jac


class _Gradient(ca.Callback):
    def __init__(self, obj, n, name):
        ca.Callback.__init__(self)
        self.obj, self.n = obj, n
        self.construct(name, {})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1) if i == 0 else ca.Sparsity.dense(1, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, self.n)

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
    return (obj.ratio if math.isfinite(obj.ratio) else 3.0) + 1.0


def tune_nlp(problem: TuningProblem, budget=100, starts=1, seed=0, evaluator=None, progress=None,
             ipopt_options=None, candidates=5) -> TuningResult:
    """Tune by IPOPT on the smoothed rolled-out cost, with exact gradients (SPEC §9).

    Parameters
    ----------
    budget : closed-loop evaluations (forward-run equivalents, gradients at their measured cost), shared
        by the starts; IPOPT is stopped when the next iteration would exceed it.
    starts : number of starts; the first is the controller's defaults, the others uniform in the unit cube
        (seeded by ``seed``). Each start's ``candidates`` best iterates (by smoothed cost) are re-evaluated on
        the true loop (counted in the budget), the truly best is kept if it beats the start point's true
        cost; the start with the lowest true cost wins, so the result is never worse than the defaults.
    evaluator : :class:`afotis_casadi.batch.Evaluator` for the true re-evaluations (default: serial).
    progress : ``progress(text)`` called once per iteration.
    """
    _check_budget(budget)
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        raise ParameterError(f"starts must be an integer >= 1, got {starts!r}")
    t_start = time.perf_counter()
    box = problem.box
    n = len(box.names)
    obj = _Objective(problem)
    rng = np.random.default_rng(seed)
    z_default = problem.z_start
    z_starts = [z_default] + [rng.uniform(0.0, 1.0, n) for _ in range(starts - 1)]
    history, finals = [], []
    spent_before = 0.0
    cost_default = true_cost(problem, problem.full_gains(z_default), evaluator)
    n_true = len(problem.cases)
    for k, z0 in enumerate(z_starts):
        allowance = spent_before + (budget - spent_before) / (starts - k)
        iterates = []

        def on_iteration(z, f, k=k, allowance=allowance, iterates=iterates):
            used = obj.evaluations() + n_true
            history.append({"evaluations": used, "wall": time.perf_counter() - t_start, "cost": f, "start": k})
            iterates.append((f, z.copy()))
            if progress:
                progress(f"nlp start {k + 1}/{starts} iter {len(history)}: smoothed cost {f:.6g}, "
                         f"{used:.1f}/{budget:g} evaluations, {time.perf_counter() - t_start:.1f} s")
            return used + _per_iteration(obj) * len(problem.cases) > allowance

        x = ca.MX.sym("z", n)
        value = _Value(obj, n)
        iteration = _Iteration(n, on_iteration)
        opts = {"iteration_callback": iteration, "print_time": False,
                "ipopt": {"hessian_approximation": "limited-memory", "print_level": 0, "sb": "yes",
                          "max_iter": 10000, "tol": 1e-8, **(ipopt_options or {})}}
        solver = ca.nlpsol("tuner", "ipopt", {"x": x, "f": value(x)}, opts)
        restarts, z_run = 0, np.asarray(z0, dtype=float)
        obj.best_finite = (math.inf, None)
        # room for the true re-evaluation of the candidates (and of a random start point)
        obj.limit = allowance - n_true - len(problem.cases) * (candidates + (0 if k == 0 else 1))
        while True:
            solver(x0=z_run, lbx=0.0, ubx=1.0)
            status = solver.stats()["return_status"]
            # a gradient that overflowed (the tangent dynamics of a chattering loop grow exponentially):
            # restart from the best point with a finite gradient while budget remains
            room = obj.evaluations() + n_true + 2 * _per_iteration(obj) * len(problem.cases) <= allowance
            z_next = obj.best_finite[1]
            if status != "Invalid_Number_Detected" or not room or restarts >= 3 or z_next is None \
                    or np.array_equal(z_next, z_run):
                break
            restarts += 1
            z_run = z_next
        obj.limit = math.inf
        status = solver.stats()["return_status"]
        # the `candidates` best iterates by smoothed cost, flown on the true loop in one batch: near a
        # chattering regime the smoothed ranking is not the true one (derivations/08)
        ranked = sorted(iterates, key=lambda fz: fz[0])[:candidates] or [(math.inf, np.asarray(z0))]
        costs = true_costs(problem, [problem.full_gains(z) for _, z in ranked], evaluator)
        n_true += len(ranked) * len(problem.cases)
        i_best = int(np.argmin(costs))
        gains, c_true = problem.full_gains(ranked[i_best][1]), float(costs[i_best])
        if k == 0:
            c_start = cost_default
        else:
            c_start = true_cost(problem, problem.full_gains(z0), evaluator)
            n_true += len(problem.cases)
        kept_start = c_start < c_true  # the smoothed optimum did not transfer: keep the start
        if kept_start:
            gains, c_true = problem.full_gains(z0), c_start
        finals.append({"start": k, "z0": np.asarray(z0).tolist(), "smoothed_cost": ranked[i_best][0], "cost": c_true,
                       "candidates": [{"smoothed": f, "true": float(c)} for (f, _), c in zip(ranked, costs)],
                       "start_cost": c_start, "kept_start": kept_start, "gains": gains, "ipopt_status": status,
                       "restarts": restarts})
        spent_before = obj.evaluations() + n_true
    win = min(finals, key=lambda f: f["cost"])
    evaluations = obj.evaluations() + n_true
    return TuningResult("nlp", problem.as_dict(), win["gains"], win["cost"], cost_default, evaluations,
                        time.perf_counter() - t_start, history,
                        {"starts": finals, "gradient_cost_in_forward_runs": obj.ratio,
                         "forward_runs": obj.n_forward * len(problem.cases),
                         "gradients": obj.n_gradient * len(problem.cases),
                         "true_runs": n_true, "build_s": obj.build_time, "seed": seed, "budget": budget})


