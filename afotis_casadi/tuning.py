"""Gain tuning (SPEC §9): IPOPT through the rolled-out closed loop, and the paper's genetic baseline.

Both tuners search the same box of a controller's tunable gains (:class:`GainBox`) for the same cost,
``Σ_i IAE_i + w_U ∫(U1 − mg)² + U2² + U3² + U4² dt`` over a set of scenario runs
(:func:`afotis_casadi.batch.cost`):

* :func:`tune_nlp` minimises the smoothed cost (``|e| → √(e² + ε²)``, ``sign → tanh``, :func:`smoothed`)
  with IPOPT (limited-memory Hessian). The objective and its exact gradient come from
  :class:`RolloutCost`: the simulator's own step, augmented with the running cost, rolled out with
  ``mapaccum`` and differentiated in reverse mode. The result is re-evaluated on the true closed loop.
* :func:`tune_ga` runs pymoo's genetic algorithm with the paper's budget (population 50, 25 generations)
  on the true, unsmoothed cost, evaluating each generation with an :class:`afotis_casadi.batch.Evaluator`.

Both search the unit cube ``z ∈ [0, 1]ⁿ`` mapped to gains log-uniformly for gains on ``(0, ∞)`` and linearly
for gains with a finite domain (α, γ), so both methods see the same search space (derivations/08).
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import time
import weakref
from pathlib import Path

import casadi as ca
import numpy as np

from . import batch
from .controllers import CHANNELS, CascadeController
from .disturbances import Disturbances
from .errors import ParameterError
from .params import PARAM_NAMES
from .plant import INPUT_NAMES
from .reaching import ReachingLaw

#: Default box around a gain default ``d`` on (0, ∞): ``[d/DECADE, d·DECADE]``.
DECADE = 10.0
#: Default box for gains with domain (0, 1) (fractional orders α, terminal exponents γ).
UNIT_BOX = (0.05, 0.95)


def smoothed(controller: CascadeController, eps=0.05, eps_sig=(1e-3, 1e-4), eps_dead_zone=1e-2) -> CascadeController:
    """A copy of ``controller`` in its tuning form (SPEC §9, derivations/08).

    * ``sign(s) → tanh(s/ε)``; the new boundary-layer gains ``eps_pos``/``eps_att`` default to ``eps`` and are
      not tunable. ``sat`` and ``tanh`` laws are kept (they are Lipschitz).
    * ``sig^γ(e) → e (e² + ε_sig²)^{(γ−1)/2}`` in terminal surfaces (an extension of SPEC §9's list: the slope
      of ``|e|^γ`` is infinite at 0, and without this the rolled-out gradient is dominated by whichever
      sample falls nearest a zero crossing).
    * the adaptive dead-zone indicator → a logistic step of width ``eps_dead_zone``.
    """
    c = copy.deepcopy(controller)
    eps_sig = eps_sig if isinstance(eps_sig, (tuple, list)) else (eps_sig, eps_sig)
    for design, es in zip((c.position, c.attitude), eps_sig):
        if hasattr(design.surface, "smooth"):
            design.surface.smooth = es
        if design.adaptation is not None:
            design.adaptation.smooth = eps_dead_zone
        r = design.reaching
        if r.kind == "sign":
            design.reaching = ReachingLaw("tanh", linear=r.linear, adaptive=r.adaptive)
            for loop in ("pos", "att"):
                c.defaults.setdefault(f"eps_{loop}", eps)
    c.name = controller.name + "-smooth"
    return c


# -- search box -------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class GainBox:
    """Bounds of the tuned gains and the unit-cube map both tuners search in.

    ``log[i]``: gain ``i`` is ``lower·(upper/lower)^z`` (gains on (0, ∞)); otherwise
    ``lower + (upper − lower)·z``.
    """
    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    log: np.ndarray

    def to_gains(self, z) -> np.ndarray:
        z = np.clip(np.asarray(z, dtype=float), 0.0, 1.0)
        lg = self.lower * (self.upper / self.lower) ** z
        return np.where(self.log, lg, self.lower + (self.upper - self.lower) * z)

    def dgains_dz(self, z) -> np.ndarray:
        z = np.clip(np.asarray(z, dtype=float), 0.0, 1.0)
        lg = self.lower * (self.upper / self.lower) ** z * np.log(self.upper / self.lower)
        return np.where(self.log, lg, self.upper - self.lower)

    def to_unit(self, values) -> np.ndarray:
        v = np.clip(np.asarray(values, dtype=float), self.lower, self.upper)
        zl = np.log(v / self.lower) / np.log(self.upper / self.lower)
        return np.where(self.log, zl, (v - self.lower) / (self.upper - self.lower))

    def as_dict(self):
        return {n: [float(lo), float(hi)] for n, lo, hi in zip(self.names, self.lower, self.upper)}


def gain_box(controller: CascadeController, names=None, bounds=None) -> GainBox:
    """The search box of ``controller``'s tunable gains (or ``names``), with ``bounds`` overrides.

    Defaults: ``[d/10, 10·d]`` around the default ``d`` for gains on (0, ∞), ``[0.05, 0.95]`` for gains on
    (0, 1). ``bounds`` maps a name to ``(lower, upper)``; inverted bounds, bounds outside the gain's domain,
    unknown or non-tunable names are refused with a :class:`ParameterError` naming them.
    """
    specs = dict(controller.gain_specs())
    tunable = [n for n, gs in controller.gain_specs() if gs.tunable]
    names = list(names) if names is not None else tunable
    bounds = dict(bounds or {})
    for n in list(names) + list(bounds):
        if n not in specs:
            raise ParameterError(f"controller {controller.name} has no gain {n!r} (tunable: {', '.join(tunable)})")
    for n in names:
        if not specs[n].tunable:
            raise ParameterError(f"gain {n} of {controller.name} is not tunable (a fixed setting such as a "
                                 f"boundary-layer width); tunable: {', '.join(tunable)}")
    for n in bounds:
        if n not in names:
            raise ParameterError(f"bounds given for {n!r}, which is not among the tuned gains ({', '.join(names)})")
    if not names:
        raise ParameterError("no gains to tune")
    defaults = controller.gains()
    lo, hi, log = [], [], []
    for n in names:
        gs = specs[n]
        if n in bounds:
            try:
                a, b = (float(v) for v in bounds[n])
            except (TypeError, ValueError):
                raise ParameterError(f"bounds of {n} must be two numbers, got {bounds[n]!r}") from None
            if not (math.isfinite(a) and math.isfinite(b)):
                raise ParameterError(f"bounds of {n} must be finite, got [{a!r}, {b!r}]")
            if not a < b:
                raise ParameterError(f"bounds of {n} are inverted or empty: lower {a!r} >= upper {b!r}")
            gs.check(a, f"{n} (lower bound)")
            gs.check(b, f"{n} (upper bound)")
        elif math.isfinite(gs.upper):
            a, b = gs.lower + (gs.upper - gs.lower) * UNIT_BOX[0], gs.lower + (gs.upper - gs.lower) * UNIT_BOX[1]
        else:
            a, b = defaults[n] / DECADE, defaults[n] * DECADE
        lo.append(a)
        hi.append(b)
        log.append(not math.isfinite(gs.upper) and a > 0)
    return GainBox(tuple(names), np.array(lo), np.array(hi), np.array(log))


# -- the rolled-out cost -----------------------------------------------------------------------------------

class RolloutCost:
    """Smoothed cost of a closed loop over ``horizon`` seconds with its exact gradient.

    ``J(θ) = h Σ_k [Σ_i √(e_i,k² + ε²) + w_U ((U1,k − mg)² + U2,k² + U3,k² + U4,k²)]``: the simulator's step
    is augmented with the running cost as one more state, rolled out with ``mapaccum`` and differentiated
    in reverse mode (``ca.gradient``). Time series (references, disturbances) are inputs of the Function, not
    constants baked into its graph, so building is independent of the horizon.

    Parameters
    ----------
    simulator : :class:`afotis_casadi.simulate.Simulator` (its controller should be :func:`smoothed`).
    horizon : seconds rolled out.
    disturbances : the (seeded) disturbance realisation the cost is evaluated under.
    eps_abs : smoothing of ``|e| → √(e² + ε²)``.
    effort : weight ``w_U``, so the optimum is not "gains at their upper bound".
    names : the gains that are decision variables (default: every tunable gain); ``gains`` fixes the others.
    jit : compile the cost step (and so its derivatives) with the C compiler (default: as the simulator).
    block : steps per inner ``mapaccum`` (see :func:`_blocked_rollout`).
    """

    def __init__(self, simulator, horizon, disturbances: Disturbances = Disturbances(), eps_abs=1e-3, effort=0.0,
                 names=None, gains=None, jit=None, block=2000):
        ctrl = simulator.controller
        self.names = list(names) if names is not None else [n for n, gs in ctrl.gain_specs() if gs.tunable]
        unknown = sorted(set(self.names) - set(ctrl.gain_names))
        if unknown:
            raise ParameterError(f"controller {ctrl.name} has no gain {unknown[0]!r}")
        n = int(round(horizon / simulator.h))
        if n < 1:
            raise ParameterError(f"horizon {horizon!r} is shorter than one step")
        jit = simulator.jit if jit is None else bool(jit)
        self.function, self.gradient = _cost_functions(simulator, n, float(eps_abs), float(effort),
                                                       tuple(self.names), jit, int(block))
        base_values = ctrl.gain_vector(gains)
        t = np.arange(n) * simulator.h
        exo, drawn = simulator.exogenous(disturbances, t)
        refs = simulator.reference_samples(n)
        x0v = np.concatenate([simulator.initial_state(), [0.0]])
        data = [x0v, t[None, :], refs.T, exo.T, drawn.vector(), simulator.params.vector(), base_values]
        self._value = _Buffered(self.function, data)
        self._value_grad = _Buffered(self.gradient, data)
        self.x0_gains = base_values[[ctrl.gain_names.index(k) for k in self.names]]
        self.n_steps = n

    def __call__(self, values):
        return float(self._value(values)[0][0])

    def value_and_gradient(self, values):
        J, g = self._value_grad(values)
        return float(J[0]), g.copy()


_COST_FUNCTIONS = weakref.WeakKeyDictionary()


def _cost_functions(simulator, n, eps_abs, effort, names, jit, block):
    """``(J(θ, data…), [J, ∇J](θ, data…))`` for ``n`` steps of ``simulator``'s loop, built (and JIT-compiled)
    once per simulator and settings: the disturbance realisation is data, so the runs of a multi-seed
    problem share one graph."""
    from .simulate import hoist_parameters
    cache = _COST_FUNCTIONS.setdefault(simulator, {})
    key = (n, eps_abs, effort, names, jit, block)
    if key in cache:
        return cache[key]
    h, ctrl, step = simulator.h, simulator.controller, simulator.step
    ins = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
    X_next, Y = step.call(ins)
    rows = simulator.names
    e = Y[[rows.index(f"e_{c}") for c in CHANNELS]]
    U = Y[[rows.index(u) for u in INPUT_NAMES]]
    p_nom = ins[5]
    hover = ca.vertcat(p_nom[PARAM_NAMES.index("m")] * p_nom[PARAM_NAMES.index("g")], 0, 0, 0)
    J = ca.SX.sym("J")
    J_next = J + h * (ca.sum1(ca.sqrt(e ** 2 + eps_abs ** 2)) + effort * ca.sumsqr(U - hover))
    aug = ca.Function("cost_step", [ca.vertcat(ins[0], J)] + ins[1:], [ca.vertcat(X_next, J_next)],
                      step.name_in(), ["X_next"])
    aug_h, theta_fn = hoist_parameters(aug)
    if jit:
        from .simulate import _jit
        aug_h = _jit(aug_h)
    rollout = _blocked_rollout(aug_h, n, block)
    # decision variables: the named gains; the rest of the gain vector is data
    idx = [ctrl.gain_names.index(k) for k in names]
    th = ca.MX.sym("gains", len(idx))
    base = ca.MX.sym("base_gains", len(ctrl.gain_names))
    full = ca.vertcat(*[th[idx.index(i)] if i in idx else base[i] for i in range(base.numel())])
    x0 = ca.MX.sym("x0", aug.size1_in(0))
    T, R, E = ca.MX.sym("t", 1, n), ca.MX.sym("ref", 12, n), ca.MX.sym("exo", aug.size1_in(3), n)
    pt, pn = ca.MX.sym("p_true", aug.size1_in(4)), ca.MX.sym("p_nom", aug.size1_in(5))
    Jf = rollout(x0, T, R, E, pt, pn, full, theta_fn(pt, pn, full))[-1]
    data_syms = [x0, T, R, E, pt, pn, base]
    cache[key] = (ca.Function("cost", [th] + data_syms, [Jf]),
                  ca.Function("cost_grad", [th] + data_syms, [Jf, ca.gradient(Jf, th)]))
    return cache[key]


def _blocked_rollout(step, n, block):
    """``X_n`` after ``n`` steps of ``step(X, t, ref, exo, p_true, p_nom, gains, θ)`` as two nested
    ``mapaccum``: ``block`` steps inside, ``n // block`` blocks outside (plus a shorter tail block).

    One flat ``mapaccum`` over 155,000 steps takes about a minute to differentiate symbolically; nested,
    building is independent of ``n``, and reverse mode stores only block endpoints and recomputes inside
    a block (checkpointing), so memory is ``O(n/block + block)`` instead of ``O(n)``.
    """
    sizes = [step.size1_in(i) for i in range(step.n_in())]
    X = ca.MX.sym("X", sizes[0])
    consts = [ca.MX.sym(step.name_in(i), sizes[i]) for i in range(4, step.n_in())]

    def inner(m):
        T, R, E = ca.MX.sym("t", sizes[1], m), ca.MX.sym("ref", sizes[2], m), ca.MX.sym("exo", sizes[3], m)
        traj = step.mapaccum(f"steps_{m}", m)(X, T, R, E, *consts)
        return ca.Function(f"block_{m}", [X, T, R, E] + consts, [traj[:, -1]])

    K, tail = divmod(n, block)
    T, R, E = ca.MX.sym("t", sizes[1], n), ca.MX.sym("ref", sizes[2], n), ca.MX.sym("exo", sizes[3], n)
    x = X
    if K:
        ends = inner(block).mapaccum("blocks", K)(x, T[:, :K * block], R[:, :K * block], E[:, :K * block], *consts)
        x = ends[:, -1]
    if tail:
        s = slice(K * block, n)
        x = inner(tail)(x, T[:, s], R[:, s], E[:, s], *consts)
    return ca.Function("rollout", [X, T, R, E] + consts, [x])


class _Buffered:
    """Evaluate ``f(θ, *data)`` through CasADi's buffer interface: the (large) data arrays are handed over
    once as column-major memory, not converted to DM on every call (that conversion costs more than the
    155,000-step rollout itself)."""

    def __init__(self, f, data):
        self._buf, self._trigger = f.buffer()
        self._args = [np.zeros(f.nnz_in(0))] + [np.asarray(d, dtype=float).ravel(order="F").copy() for d in data]
        self._res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, theta):
        self._args[0][:] = np.asarray(theta, dtype=float).ravel()
        self._trigger()
        return self._res


# -- problem and result ------------------------------------------------------------------------------------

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
    eps_abs, eps_sign, eps_sig : NLP smoothing of ``|e|``, ``sign`` and ``sig^γ`` (see :func:`smoothed`).
    jit : compile step functions with the C compiler (both tuners).
    vehicle : vehicle preset flown (SPEC §11: its motors; the scenario brings sampling and noise).
    chatter, saturation : weights of ``Σ_j CI_j`` and ``Σ_j sat_j`` in the true cost (GA only for now:
        the NLP route refuses them).
    """
    controller: str
    start: dict | None = None
    scenarios: tuple = ("S1",)
    seeds: tuple = (0,)
    horizon: float | None = None
    effort: float = 0.01
    names: tuple | None = None
    bounds: dict | None = None
    eps_abs: float = 1e-4
    eps_sign: float = 0.05
    eps_sig: tuple = (1e-3, 1e-4)
    h: float = 1e-3
    jit: bool = True
    vehicle: str = "paper"
    chatter: float = 0.0
    saturation: float = 0.0

    def __post_init__(self):
        from . import controllers, scenarios, vehicles
        vehicles.params(self.vehicle)  # refuse an unknown vehicle up front
        for label, w in (("chatter", self.chatter), ("saturation", self.saturation)):
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w >= 0):
                raise ParameterError(f"{label} weight must be a finite number >= 0, got {w!r}")
        # hand-set defaults, not the shipped tuned gains: re-tuning must not depend on a previous tuning
        self._controller = controllers.get(self.controller, tuned=False)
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

    @property
    def cases(self):
        return [(s, seed) for s in self.scenarios for seed in self.seeds]

    @property
    def z_start(self) -> np.ndarray:
        """The start gains (hand-set defaults or ``start``) in unit-cube coordinates."""
        g = self._controller.gains()
        return self.box.to_unit([g[k] for k in self.box.names])

    def full_gains(self, z) -> dict:
        g = self._controller.gains()
        g.update(zip(self.box.names, self.box.to_gains(z).tolist()))
        return g

    def jobs(self, gains: dict, horizon="tuning"):
        T = self.horizon if horizon == "tuning" else horizon
        return [batch.Job.make(self.controller, s, seed, gains, duration=T, effort=self.effort, h=self.h,
                               jit=self.jit, vehicle=self.vehicle, chatter=self.chatter,
                               saturation=self.saturation) for s, seed in self.cases]

    def as_dict(self):
        return {"controller": self.controller, "start": self.start, "scenarios": list(self.scenarios), "seeds": list(self.seeds),
                "horizon": self.horizon, "effort": self.effort, "bounds": self.box.as_dict(),
                "eps_abs": self.eps_abs, "eps_sign": self.eps_sign, "eps_sig": self.eps_sig, "h": self.h,
                "jit": self.jit, "vehicle": self.vehicle, "chatter": self.chatter, "saturation": self.saturation}


@dataclasses.dataclass
class TuningResult:
    """Outcome of a tuner.

    Attributes
    ----------
    method : ``"nlp"`` or ``"ga"``.
    gains : every gain of the controller (tuned ones replaced).
    cost : true (unsmoothed) cost of ``gains`` on the problem's runs; ``cost_default`` that of the defaults.
    evaluations : closed-loop evaluations used, in forward-run equivalents (a gradient counts as its
        measured cost in forward runs).
    wall : seconds, including graph building and JIT compilation.
    history : ``[{"evaluations", "wall", "cost"}]`` (NLP: smoothed cost per iteration; GA: best true cost per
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
        return json.dumps(dataclasses.asdict(self), indent=2, default=float)

    def write(self, out):
        """Write ``gains.json`` (accepted by ``afotis simulate --gains``), ``result.json``, ``history.csv``
        and ``history.png`` into ``out``. Files are written to a temporary folder first and moved in only
        when all of them exist, so an error never leaves a half-written result."""
        import os
        import tempfile
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=out.parent, prefix=f".{out.name}.tmp") as tmp:
            tmp = Path(tmp)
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
            from .plots import tuning_history_plot
            tuning_history_plot([self], tmp / "history.png")
            out.mkdir(exist_ok=True)
            for f in tmp.iterdir():
                os.replace(f, out / f.name)
        return out


def true_costs(problem: TuningProblem, gain_sets, evaluator=None, horizon="tuning") -> np.ndarray:
    """True (unsmoothed) cost of each gain set, summed over the problem's runs, all runs in one batch."""
    nc = len(problem.cases)
    jobs = [j for g in gain_sets for j in problem.jobs(g, horizon)]
    res = evaluator.map(jobs) if evaluator is not None else [batch.run_job(j) for j in jobs]
    return np.array([sum(r["cost"] for r in res[i * nc:(i + 1) * nc]) for i in range(len(gain_sets))])


def true_cost(problem: TuningProblem, gains: dict, evaluator=None, horizon="tuning") -> float:
    """True (unsmoothed) cost of ``gains`` on the problem's runs."""
    return float(true_costs(problem, [gains], evaluator, horizon)[0])


def _check_budget(budget, minimum=1):
    if isinstance(budget, bool) or not isinstance(budget, (int, float)) or not math.isfinite(budget) \
            or budget < minimum:
        raise ParameterError(f"budget must be a number of evaluations >= {minimum}, got {budget!r}")


# -- NLP ---------------------------------------------------------------------------------------------------

class _Objective:
    """Σ over the problem's runs of :class:`RolloutCost`, in unit-cube coordinates, with evaluation counting.

    A gradient evaluation also yields the value; it is cached so IPOPT's value request at the same point
    costs nothing. ``evaluations`` counts forward runs plus gradients weighted by their measured cost
    (mean gradient time / mean forward time, both measured in this run).
    """

    def __init__(self, problem: TuningProblem):
        from . import references, scenarios, simulate, vehicles
        self.problem = problem
        if problem.chatter or problem.saturation:
            raise ParameterError("the NLP route does not take the chattering and saturation terms yet; "
                                 "use --method ga, or weights 0")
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
                                          names=problem.box.names, jit=problem.jit))
        self.build_time = time.perf_counter() - t0
        self.n_forward = self.n_gradient = 0
        self.t_forward = self.t_gradient = 0.0
        self._cache = None
        self.best_finite = (math.inf, None)  # best point whose gradient was finite (restart point)
        self.limit = math.inf  # evaluations allowed; beyond it values and gradients are NaN (IPOPT stops)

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
        J = sum(c(g) for c in self.costs)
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
        J, dJ = 0.0, np.zeros(z.size)
        for c in self.costs:
            Jc, dc = c.value_and_gradient(g)
            J, dJ = J + Jc, dJ + dc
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


# -- genetic baseline --------------------------------------------------------------------------------------

def tune_ga(problem: TuningProblem, budget=1250, pop_size=50, seed=0, evaluator=None, progress=None) -> TuningResult:
    """Tune with pymoo's genetic algorithm on the true cost (the paper's baseline, SPEC §9).

    ``budget // pop_size`` generations of ``pop_size`` (default 25 × 50 = 1250 simulations). The initial
    population is seeded uniform in the unit cube with the controller's defaults as one member, so the GA
    starts from at least what the NLP starts from. Operators are pymoo's GA defaults (tournament selection,
    SBX crossover, polynomial mutation); ``seed`` fixes them and the initial population.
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
                        {"generations": int(res.algorithm.n_gen), "pop_size": pop_size, "seed": seed,
                         "budget": budget, "backend": evaluator.backend, "workers": evaluator.workers})
