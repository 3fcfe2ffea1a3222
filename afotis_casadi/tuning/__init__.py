"""Gain tuning (derivations/08): IPOPT through the rolled-out closed loop, the paper's genetic baseline and CMA-ES.

Both tuners search the same box of a controller's tunable gains (:class:`GainBox`) for the same cost,
``Σ_i IAE_i + w_U ∫(U1 − mg)² + U2² + U3² + U4² dt`` over a set of scenario runs
(:func:`afotis_casadi.sim.batch.cost`):

* :func:`tune_nlp` minimises the true cost of the law that flies with IPOPT (limited-memory Hessian). The
  objective and its exact gradient come from :class:`RolloutCost`: the simulator's own step, augmented with
  the running cost, rolled out with ``mapaccum`` and differentiated in reverse mode. It needs a law with
  finite slopes (regularisation widths > 0, :func:`nondifferentiable`) and refuses one without.
* :func:`tune_ga` runs pymoo's genetic algorithm with the paper's budget (population 50, 25 generations)
  on the true cost, evaluating each generation with an :class:`afotis_casadi.sim.batch.Evaluator`.
* :func:`tune_cmaes` runs CMA-ES (the ``cma`` package) with the GA's budget accounting, box, objective and
  batch evaluation.

Both search the unit cube ``z ∈ [0, 1]ⁿ`` mapped to gains log-uniformly for gains on ``(0, ∞)`` and linearly
for gains with a finite domain (α, γ), so both methods see the same search space (derivations/08).

Modules: :mod:`.box` (search box), :mod:`.cost` (rolled-out cost of the deployed loop), :mod:`.problem` (problem,
result, true costs), :mod:`.nlp` (IPOPT), :mod:`.ga` (pymoo GA), :mod:`.cmaes` (CMA-ES).
"""
from .box import DECADE, UNIT_BOX, GainBox, gain_box
from .cmaes import tune_cmaes
from .cost import RolloutCost, nondifferentiable
from .ga import tune_ga
from .nlp import check_nlp, tune_nlp
from .problem import TuningProblem, TuningResult, _check_budget, active_bounds, true_cost, true_costs

__all__ = ["DECADE", "UNIT_BOX", "GainBox", "gain_box", "RolloutCost", "nondifferentiable", "tune_ga",
           "tune_nlp", "check_nlp", "tune_cmaes",
           "TuningProblem", "TuningResult", "true_cost", "true_costs", "_check_budget", "active_bounds"]
