"""A tuning problem (controller, runs, cost weights, box), its result, and true-cost evaluation."""
from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from ..analysis.plots import tuning_history_plot
from ..control import controllers
from ..errors import ParameterError
from ..files import atomic_folder
from ..model import plant, scenarios, vehicles
from ..sim import batch
from .box import gain_box

# -- problem and result ------------------------------------------------------------------------------------

AGGREGATES = ("sum", "mean", "max")
#: Temperature of the NLP's smooth maximum (cost units: IAE sums are O(1)).
LSE_TEMPERATURE = 0.05


@dataclasses.dataclass
class TuningProblem:
    """What to tune: a controller's gains for the cost of a set of scenario runs.

    Attributes
    ----------
    controller : registered name.
    start : gains to start from (and centre the default box on) instead of the controller's defaults.
    scenarios, seeds : every (scenario, seed) pair is one run of the cost.
    horizon : seconds of each run (``None``: the full path).
    effort : weight ``w_U`` of the effort term (default 0.01; AFOTISMC's S1 effort ≈ 17 gives 7 % of its
        cost, so it regularises without dominating).
    names, bounds : tuned gains (default: all tunable) and box overrides, see :func:`gain_box`.
    eps_abs : NLP smoothing of ``|e|`` and ``|ΔU|`` in the cost (default 0: the NLP minimises the true cost).
    jit : compile step functions with the C compiler (both tuners).
    vehicle : vehicle preset flown (derivations/01: its motors; the scenario brings sampling and noise).
    chatter, saturation : weights of ``Σ_j CI_j`` and ``Σ_j sat_j`` in the true cost (the NLP route refuses
        ``saturation``: a fraction of time is piecewise constant in the gains).
    runs : explicit (scenario, seed) pairs instead of every scenario × seed.
    chatter_limit : soft bound on each input's chattering index (see :func:`afotis_casadi.sim.batch.cost`).
    saturation_limit : the saturation term counts each input's time at its limit beyond this fraction only.
    moments : ``"body"`` tunes what a generated controller for a real airframe commands (body moments at
        the measured state, :func:`afotis_casadi.sim.step.build_step`); default the model's Euler torques.
    aggregate : how the runs' costs combine: ``"sum"`` (default, as before), ``"mean"`` or ``"max"`` (the worst
        case; the NLP route minimises its smooth upper bound ``m + τ log Σ exp((J_i − m)/τ)``, ``τ`` =
        :data:`LSE_TEMPERATURE`, within ``τ log n`` of the max).
    weights : per run (in :attr:`cases` order) the weight of its cost in ``sum`` (``Σ w_i J_i``) and ``mean``
        (``Σ w_i J_i / Σ w_i``); ``None``: every run 1. Not with ``max``.
    """
    controller: str
    start: dict | None = None
    scenarios: tuple = ("S1",)
    seeds: tuple = (0,)
    horizon: float | None = None
    effort: float = 0.01
    names: tuple | None = None
    bounds: dict | None = None
    eps_abs: float = 0.0
    h: float = 1e-3
    jit: bool = True
    vehicle: str = "paper"
    chatter: float = 0.0
    saturation: float = 0.0
    aggregate: str = "sum"
    runs: tuple | None = None
    chatter_limit: float | None = None
    saturation_limit: float | None = None
    moments: str = "euler"
    weights: tuple | None = None
    rotor_saturation: float = 0.0

    @property
    def cascade(self):
        """The controller this problem tunes: its hand-set defaults updated with the start gains."""
        return self._controller

    def __post_init__(self):
        vehicles.params(self.vehicle)  # refuse an unknown vehicle up front
        plant.check_moments(self.moments)
        if self.aggregate not in AGGREGATES:
            raise ParameterError(f"unknown aggregate {self.aggregate!r} (known: {', '.join(AGGREGATES)})")
        for label, w in (("chatter", self.chatter), ("saturation", self.saturation),
                         ("rotor saturation", self.rotor_saturation)):
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w >= 0):
                raise ParameterError(f"{label} weight must be a finite number >= 0, got {w!r}")
        lim = self.saturation_limit
        if lim is not None and (isinstance(lim, bool) or not isinstance(lim, (int, float)) or not 0 <= lim < 1):
            raise ParameterError(f"saturation limit must be a fraction of time in [0, 1), got {lim!r}")
        # hand-set defaults, not the shipped tuned gains: re-tuning must not depend on a previous tuning
        self._controller = controllers.get(self.controller, tuned=False)  # public as .cascade
        self._controller.defaults.update(self._controller.gains(self.start))
        self.scenarios = tuple(self.scenarios)
        self.seeds = tuple(int(s) for s in self.seeds)
        for s in self.scenarios:
            scenarios.get(s)
        if not self.scenarios or not self.seeds:
            raise ParameterError("a tuning problem needs at least one scenario and one seed")
        if self.horizon is not None and (not math.isfinite(self.horizon) or self.horizon <= 0):
            raise ParameterError(f"horizon must be a finite number > 0, got {self.horizon!r}")
        if not (math.isfinite(self.effort) and self.effort >= 0):
            raise ParameterError(f"effort weight must be a finite number >= 0, got {self.effort!r}")
        self.box = gain_box(self._controller, self.names, self.bounds)
        if self.weights is not None:
            w = tuple(self.weights)
            if len(w) != len(self.cases):
                raise ParameterError(f"weights: {len(w)} for {len(self.cases)} runs")
            for x in w:
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not (math.isfinite(x) and x > 0):
                    raise ParameterError(f"a run's weight must be a finite number > 0, got {x!r}")
            if self.aggregate == "max":
                raise ParameterError("run weights combine with the sum or the mean, not the max")
            self.weights = tuple(float(x) for x in w)

    @property
    def cases(self):
        """The (scenario, seed) runs: every pair of :attr:`scenarios` × :attr:`seeds`, or :attr:`runs`."""
        if self.runs is not None:
            return [(s, int(seed)) for s, seed in self.runs]
        return [(s, seed) for s in self.scenarios for seed in self.seeds]

    @property
    def z_start(self) -> np.ndarray:
        """The start gains (hand-set defaults or ``start``) in unit-cube coordinates."""
        g = self._controller.gains()
        return self.box.to_unit([g[k] for k in self.box.names])

    def full_gains(self, z) -> dict:
        """Every gain of the controller, the box's taken from unit coordinates ``z``."""
        g = self._controller.gains()
        g.update(zip(self.box.names, self.box.to_gains(z).tolist()))
        return g

    def jobs(self, gains: dict, horizon="tuning"):
        """The batch jobs that fly ``gains`` on every (scenario, seed) case, over the tuning horizon (or
        ``horizon`` s)."""
        T = self.horizon if horizon == "tuning" else horizon
        return [batch.Job.make(self.controller, s, seed, gains, duration=T, effort=self.effort, h=self.h,
                               jit=self.jit, vehicle=self.vehicle, chatter=self.chatter,
                               saturation=self.saturation, chatter_limit=self.chatter_limit, moments=self.moments,
                               saturation_limit=self.saturation_limit, rotor_saturation=self.rotor_saturation)
                for s, seed in self.cases]

    def as_dict(self):
        """The problem as a JSON-ready dict (the provenance of a tuned set)."""
        return {"controller": self.controller, "start": self.start, "scenarios": list(self.scenarios),
                "seeds": list(self.seeds),
                "horizon": self.horizon, "effort": self.effort, "bounds": self.box.as_dict(),
                "eps_abs": self.eps_abs, "h": self.h,
                "jit": self.jit, "vehicle": self.vehicle, "chatter": self.chatter, "saturation": self.saturation,
                "aggregate": self.aggregate, "runs": [list(r) for r in self.cases],
                "chatter_limit": self.chatter_limit, "moments": self.moments,
                **({"saturation_limit": self.saturation_limit} if self.saturation_limit is not None else {}),
                **({"rotor_saturation": self.rotor_saturation} if self.rotor_saturation else {}),
                **({"weights": list(self.weights)} if self.weights is not None else {})}

    def run_weights(self) -> np.ndarray:
        """``dJ/dJ_i`` of :meth:`combine` for ``sum`` and ``mean`` (the runs' weights, normalised for the mean)."""
        w = np.ones(len(self.cases)) if self.weights is None else np.asarray(self.weights)
        return w / w.sum() if self.aggregate == "mean" else w

    def combine(self, costs) -> float:
        """The problem's cost from its runs' costs (:attr:`aggregate`, :attr:`weights`)."""
        costs = np.asarray(costs, dtype=float)
        if self.aggregate == "max":
            return float(np.max(costs))
        return float(np.dot(self.run_weights(), costs))


@dataclasses.dataclass
class TuningResult:
    """Outcome of a tuner.

    Attributes
    ----------
    method : ``"nlp"``, ``"cmaes"`` or ``"ga"``.
    gains : every gain of the controller (tuned ones replaced).
    cost : true (unsmoothed) cost of ``gains`` on the problem's runs; ``cost_default`` that of the defaults.
    evaluations : closed-loop evaluations used, in forward-run equivalents (a gradient counts as its
        fixed cost in forward runs, :data:`afotis_casadi.tuning.nlp.GRADIENT_COST`).
    wall : seconds, including graph building and JIT compilation.
    history : ``[{"evaluations", "wall", "cost"}]`` (NLP: cost per iteration; GA, CMA-ES: best cost per
        generation).
    details : method-specific figures (IPOPT status, gradient/forward cost ratio, generations, …).
    """
    method: str
    problem: dict
    gains: dict
    cost: float
    cost_default: float
    evaluations: float
    wall: float
    history: list
    details: dict

    def to_json(self):
        """The result as indented JSON (``result.json``)."""
        return json.dumps(dataclasses.asdict(self), indent=2, default=float)

    def write(self, out):
        """Write ``gains.json`` (accepted by ``afotis simulate --gains``), ``result.json``, ``history.csv``
        and ``history.png`` into ``out``. Files are written to a temporary folder first and moved in only
        when all of them exist, so an error never leaves a half-written result."""
        with atomic_folder(out) as tmp:
            provenance = {"method": self.method, "cost": self.cost, "evaluations": self.evaluations,
                          "wall_s": self.wall, "problem": self.problem,
                          "date": time.strftime("%Y-%m-%d", time.gmtime()), **self.details.get("provenance", {})}
            (tmp / "gains.json").write_text(json.dumps({"controller": self.problem["controller"],
                                                        "gains": self.gains, "provenance": provenance},
                                                       indent=2, default=float))
            (tmp / "result.json").write_text(self.to_json())
            lines = ["evaluations,wall_s,cost"] + [f"{h['evaluations']:.3f},{h['wall']:.3f},{h['cost']:.9g}"
                                                  for h in self.history]
            (tmp / "history.csv").write_text("\n".join(lines) + "\n")
            tuning_history_plot([self], tmp / "history.png")
        return Path(out)


def true_costs(problem: TuningProblem, gain_sets, evaluator=None, horizon="tuning") -> np.ndarray:
    """True (unsmoothed) cost of each gain set, summed over the problem's runs, all runs in one batch."""
    nc = len(problem.cases)
    jobs = [j for g in gain_sets for j in problem.jobs(g, horizon)]
    res = evaluator.map(jobs) if evaluator is not None else [batch.run_job(j) for j in jobs]
    return np.array([problem.combine([r["cost"] for r in res[i * nc:(i + 1) * nc]]) for i in range(len(gain_sets))])


def true_cost(problem: TuningProblem, gains: dict, evaluator=None, horizon="tuning") -> float:
    """True (unsmoothed) cost of ``gains`` on the problem's runs."""
    return float(true_costs(problem, [gains], evaluator, horizon)[0])


def _check_budget(budget, minimum=1):
    if isinstance(budget, bool) or not isinstance(budget, (int, float)) or not math.isfinite(budget) \
            or budget < minimum:
        raise ParameterError(f"budget must be a number of evaluations >= {minimum}, got {budget!r}")




#: how far inward (unit coordinates) :func:`active_bounds` steps to read the cost's slope at a bound
EDGE_STEP = 0.01


def active_bounds(problem: TuningProblem, gains: dict, cost: float, evaluator=None, user_bounds=()) -> list:
    """The gains of a result that sit on a bound of the problem's box, with the cost's slope there.

    For each gain on a bound (:meth:`~afotis_casadi.tuning.box.GainBox.edges`), the true cost is flown once
    with that gain moved :data:`EDGE_STEP` of the box inward. The cost rising inward means it would fall
    beyond the bound: the box, not the law, set the result (``"outward"``). ``user_bounds``: the names whose
    bounds the user set. Returns ``[{"name", "side", "bound", "set_by", "cost_inward", "slope"}]``.
    """
    edges = problem.box.edges(gains)
    if not edges:
        return []
    box = problem.box
    moved = []
    for name, side, _ in edges:
        z = box.to_unit([gains[n] for n in box.names])
        i = box.names.index(name)
        z[i] = EDGE_STEP if side == "lower" else 1.0 - EDGE_STEP
        moved.append({**gains, **dict(zip(box.names, box.to_gains(z).tolist()))})
    inward = true_costs(problem, moved, evaluator)
    return [{"name": n, "side": side, "bound": b, "set_by": "--bound" if n in user_bounds else "default box",
             "cost_inward": float(c), "slope": "outward" if c > cost else "inward"}
            for (n, side, b), c in zip(edges, inward)]
