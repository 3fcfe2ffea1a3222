"""CMA-ES, the second derivative-free baseline (the ``cma`` package) on the true cost (derivations/08)."""
from __future__ import annotations

import math
import time

import numpy as np

from ..errors import ParameterError
from ..sim import batch
from .problem import TuningProblem, TuningResult, _check_budget, true_costs

#: initial step size in unit-cube coordinates (a third of the box: CMA-ES's usual choice for a bounded box)
SIGMA0 = 0.3


def tune_cmaes(problem: TuningProblem, budget=1250, pop_size=None, seed=0, evaluator=None, progress=None,
               sigma0=SIGMA0) -> TuningResult:
    """Tune with CMA-ES (``cma.CMAEvolutionStrategy``) on the true cost, with the GA's accounting.

    The search runs in the unit cube ``[0, 1]ⁿ`` both tuners use (bounds by ``cma``'s ``BoundTransform``),
    starting at the problem's start gains.

    Parameters
    ----------
    problem : TuningProblem
    budget : int
        Gain sets, as the GA counts them: ``budget // pop_size`` generations.
    pop_size : int, optional
        Default ``cma``'s ``4 + ⌊3 ln n⌋``.
    seed : int
        Seeds ``cma``'s sampler (as ``seed + 1``: ``cma`` reads 0 as "seed from the clock").
    evaluator : batch.Evaluator, optional
        Where each generation flies (one batch); default serial.
    progress : callable, optional
        ``progress(text)`` after each generation.
    sigma0 : float
        The initial step in the unit cube.

    Returns
    -------
    TuningResult
    """
    import cma

    _check_budget(budget)
    box = problem.box
    n = len(box.names)
    if pop_size is None:
        pop_size = 4 + int(3 * math.log(n))
    if isinstance(pop_size, bool) or not isinstance(pop_size, int) or pop_size < 2:
        raise ParameterError(f"population size must be an integer >= 2, got {pop_size!r}")
    if budget < pop_size:
        raise ParameterError(f"budget {budget!r} is smaller than one population of {pop_size}")
    if not (isinstance(sigma0, (int, float)) and 0 < sigma0 <= 1):
        raise ParameterError(f"sigma0 must be in (0, 1] (unit-cube coordinates), got {sigma0!r}")
    t_start = time.perf_counter()
    own = evaluator is None
    evaluator = evaluator or batch.Evaluator()
    z_default = problem.z_start
    generations = int(budget // pop_size)
    es = cma.CMAEvolutionStrategy(z_default.tolist(), sigma0,
                                  {"bounds": [0.0, 1.0], "popsize": pop_size, "seed": int(seed) + 1,
                                   "verbose": -9, "maxiter": generations, "tolfun": 0, "tolx": 0,
                                   "tolflatfitness": 10 ** 9, "tolstagnation": 10 ** 9})
    history = []
    runs = 0
    best = (math.inf, z_default)
    try:
        cost_default = float(true_costs(problem, [problem.full_gains(z_default)], evaluator)[0])
        runs += len(problem.cases)
        best = (cost_default, z_default) if math.isfinite(cost_default) else best
        for gen in range(generations):
            Z = np.clip(np.asarray(es.ask(), dtype=float), 0.0, 1.0)
            F = true_costs(problem, [problem.full_gains(z) for z in Z], evaluator)
            runs += len(Z) * len(problem.cases)
            # CMA-ES ranks; a diverged run's cost is already a large finite number (batch.DIVERGED_COST)
            es.tell(list(Z), [float(f) if math.isfinite(f) else 1e300 for f in F])
            i = int(np.argmin(F))
            if F[i] < best[0]:
                best = (float(F[i]), Z[i].copy())
            history.append({"evaluations": runs, "wall": time.perf_counter() - t_start, "cost": best[0]})
            if progress:
                progress(f"cmaes generation {gen + 1}/{generations}: best cost {best[0]:.6g}, {runs} evaluations, "
                         f"σ {es.sigma:.3g}, {time.perf_counter() - t_start:.1f} s")
    finally:
        if own:
            evaluator.close()
    gains = problem.full_gains(best[1])
    return TuningResult("cmaes", problem.as_dict(), gains, best[0], cost_default, runs,
                        time.perf_counter() - t_start, history,
                        {"generations": generations, "pop_size": pop_size, "seed": seed, "sigma0": sigma0,
                         "budget": budget, "backend": evaluator.backend, "workers": evaluator.workers,
                         "final_sigma": float(es.sigma)})
