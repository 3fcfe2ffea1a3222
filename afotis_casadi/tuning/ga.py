"""The genetic baseline: pymoo GA on the true cost at the paper's budget (derivations/08)."""
from __future__ import annotations

import time

import numpy as np

from ..errors import ParameterError
from ..sim import batch
from .problem import TuningProblem, TuningResult, _check_budget, true_costs

# -- genetic baseline --------------------------------------------------------------------------------------

def tune_ga(problem: TuningProblem, budget=1250, pop_size=50, seed=0, evaluator=None, progress=None) -> TuningResult:
    """Tune with pymoo's genetic algorithm on the true cost (the paper's baseline, derivations/08).

    The initial population is seeded uniform in the unit cube with the start gains as one member, so the GA
    starts from at least what the NLP starts from. Operators are pymoo's GA defaults (tournament selection,
    SBX crossover, polynomial mutation).

    Parameters
    ----------
    problem : TuningProblem
        The controller, the box, the runs and the cost.
    budget : int
        Simulations: ``budget // pop_size`` generations of ``pop_size`` (default 25 × 50 = 1250).
    pop_size : int
        The population.
    seed : int
        Fixes the operators and the initial population.
    evaluator : batch.Evaluator, optional
        Where each generation flies (one batch); default serial.
    progress : callable, optional
        ``progress(text)`` after each generation.

    Returns
    -------
    TuningResult
    """
    from pymoo.algorithms.soo.nonconvex.ga import GA
    from pymoo.core.callback import Callback
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    _check_budget(budget)
    if isinstance(pop_size, bool) or not isinstance(pop_size, int) or pop_size < 2:
        raise ParameterError(f"population size must be an integer >= 2, got {pop_size!r}")
    if budget < pop_size:
        raise ParameterError(f"budget {budget!r} is smaller than one population of {pop_size}")
    t_start = time.perf_counter()
    box = problem.box
    n = len(box.names)
    own = evaluator is None
    evaluator = evaluator or batch.Evaluator()
    z_default = problem.z_start
    rng = np.random.default_rng(seed)
    initial = np.vstack([z_default, rng.uniform(0.0, 1.0, (pop_size - 1, n))])
    counter = {"runs": 0}

    class _P(Problem):
        def __init__(self):
            super().__init__(n_var=n, n_obj=1, xl=0.0, xu=1.0)

        def _evaluate(self, Z, out, *args, **kwargs):
            F = true_costs(problem, [problem.full_gains(z) for z in Z], evaluator)
            counter["runs"] += len(Z) * len(problem.cases)
            counter.setdefault("default", F[0])  # the first population starts with the defaults
            out["F"] = F[:, None]

    history = []

    class _Progress(Callback):
        def notify(self, algorithm):
            f = float(algorithm.opt.get("F").min())
            history.append({"evaluations": counter["runs"], "wall": time.perf_counter() - t_start, "cost": f})
            if progress:
                progress(f"ga generation {algorithm.n_gen}/{budget // pop_size}: best cost {f:.6g}, "
                         f"{counter['runs']} evaluations, {time.perf_counter() - t_start:.1f} s")

    try:
        res = minimize(_P(), GA(pop_size=pop_size, sampling=initial, eliminate_duplicates=True),
                       ("n_gen", int(budget // pop_size)), seed=seed, callback=_Progress(), verbose=False)
    finally:
        if own:
            evaluator.close()
    z = np.asarray(res.X, dtype=float).ravel()
    gains = problem.full_gains(z)
    return TuningResult("ga", problem.as_dict(), gains, float(res.F[0]), float(counter["default"]), counter["runs"],
                        time.perf_counter() - t_start, history,
                        # generations flown (one callback each): pymoo's n_gen is already the next one's number
                        {"generations": len(history), "pop_size": pop_size, "seed": seed,
                         "budget": budget, "backend": evaluator.backend, "workers": evaluator.workers})
