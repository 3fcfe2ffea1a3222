"""The rolled-out cost of a deployed closed loop with its exact gradient (derivations/08), and the check that
the law is differentiable."""
from __future__ import annotations

import math
import threading
import weakref

import casadi as ca
import numpy as np

from ..control.cascade import CascadeController
from ..errors import ParameterError
from ..model.disturbances import Disturbances
from ..model.names import CHANNELS
from ..model.params import PARAM_NAMES
from ..model.plant import INPUT_NAMES
from ..sim.batch import HINGE_WEIGHT
from ..sim.compiled import AdjointRollout, CompileError, prefault
from ..sim.hoisting import hoist_parameters
from ..sim.simulate import TILT_LIMIT


def nondifferentiable(controller: CascadeController, values: dict, box=None) -> list:
    """The regularisation widths at 0 that leave ``controller``'s law without a finite slope (derivations/08).

    The NLP differentiates the law that flies: ``sig^γ`` needs ``delta_<loop> > 0`` (its slope is infinite
    at 0 otherwise) and a ``sign`` reaching law ``eps_<loop> > 0`` (sign itself jumps). ``sat`` and ``tanh``
    laws, linear surfaces and the (continuous) adaptive dead zone are Lipschitz already. A width that is a
    decision variable counts as zero when its box reaches 0.
    """
    bad = []
    for design, loop in ((controller.position, "pos"), (controller.attitude, "att")):
        widths = [f"delta_{loop}"] if f"delta_{loop}" in controller.gain_names else []
        widths += [f"eps_{loop}"] if design.reaching.kind == "sign" else []
        for w in widths:
            low = box.lower[box.names.index(w)] if box is not None and w in box.names else values.get(w, 0.0)
            if not low > 0:
                bad.append(w)
    return bad


# -- the rolled-out cost -----------------------------------------------------------------------------------

class RolloutCost:
    """Cost of a closed loop over ``horizon`` seconds with its exact gradient.

    ``J(θ) = h Σ_k [Σ_i |e_i,k|_ε + w_U ((U1,k − mg)² + U2,k² + U3,k² + U4,k²)] + w_c Σ_j CI_j
    + w_h Σ_j max(0, CI_j − CI_lim)`` with ``CI_j = Σ_{k≥1} |U_j,k − U_j,k−1|_ε / (T U_j,max)`` (derivations/09, 08;
    ``w_h`` = :data:`afotis_casadi.sim.batch.HINGE_WEIGHT`). ``|x|_ε = √(x² + ε²)``, and ``ε = 0`` is ``|x|``
    itself: then ``J`` is, term for term, :func:`afotis_casadi.sim.batch.cost` of the run ``simulate`` flies (the
    NLP's objective is the deployed cost, derivations/08). The simulator's step is augmented with the running
    cost, the four total variations and the previous input as states, rolled out with ``mapaccum`` and
    differentiated in reverse mode (``ca.gradient``). Time series (references, disturbances) are inputs of
    the Function, not constants baked into its graph, so building is independent of the horizon.

    Parameters
    ----------
    simulator : :class:`afotis_casadi.sim.simulate.Simulator`.
    horizon : seconds rolled out.
    disturbances : the (seeded) disturbance realisation the cost is evaluated under.
    eps_abs : smoothing of ``|e|`` and ``|ΔU|`` (0: exact, the cost ``simulate`` reports).
    effort : weight ``w_U``, so the optimum is not "gains at their upper bound".
    chatter : weight ``w_c`` of the summed chattering index.
    chatter_limit : ``CI_lim`` of the hinge (``None``: no hinge).
    names : the gains that are decision variables (default: every tunable gain); ``gains`` fixes the others.
    jit : compile the cost step (and so its derivatives) with the C compiler (default: as the simulator).
    block : steps per inner ``mapaccum`` (see :func:`_blocked_rollout`).
    """

    def __init__(self, simulator, horizon, disturbances: Disturbances = Disturbances(), eps_abs=0.0, effort=0.0,
                 names=None, gains=None, jit=None, block=2000, chatter=0.0, chatter_limit=None):
        ctrl = simulator.controller
        self.names = list(names) if names is not None else [n for n, gs in ctrl.gain_specs() if gs.tunable]
        unknown = sorted(set(self.names) - set(ctrl.gain_names))
        if unknown:
            raise ParameterError(f"controller {ctrl.name} has no gain {unknown[0]!r}")
        n = int(round(horizon / simulator.h))
        if n < 1:
            raise ParameterError(f"horizon {horizon!r} is shorter than one step")
        jit = simulator.jit if jit is None else bool(jit)
        limit = None if chatter_limit is None else float(chatter_limit)
        settings = (n, float(eps_abs), float(effort), tuple(self.names), int(block), float(chatter), limit)
        base_values = ctrl.gain_vector(gains, period=simulator.h * simulator.loop.ratio(simulator.h))
        t = np.arange(n) * simulator.h
        exo, drawn = simulator.exogenous_samples(disturbances, n)
        refs = simulator.reference_samples(n)
        p = simulator.params
        x0v = np.concatenate([simulator.initial_state(), [0.0]] + ([np.zeros(4), [p.m * p.g, 0, 0, 0]]
                                                                   if _tracks_inputs(chatter, limit) else []))
        self._idx = np.array([ctrl.gain_names.index(k) for k in self.names], dtype=int)
        self.x0_gains = base_values[self._idx]
        self.n_steps = n
        self.compiled = _compiled_cost(simulator, *settings) if jit else None
        if self.compiled is not None:
            self._base = np.asarray(base_values, dtype=float)
            self._data = (np.ascontiguousarray(x0v, dtype=float), np.ascontiguousarray(t, dtype=float),
                          np.ascontiguousarray(refs, dtype=float), np.ascontiguousarray(exo, dtype=float),
                          np.ascontiguousarray(drawn.vector(), dtype=float),
                          np.ascontiguousarray(simulator.params.vector(), dtype=float))
            # the last forward sweep's states are kept, so a gradient at the gains just evaluated (IPOPT asks
            # the value at a trial point, then the gradient there) runs the backward sweep only: (n + 1) · n_x
            # doubles held between calls (None after release_trajectory: allocated per call), their pages
            # faulted in on another thread while the caller goes on (129 MB for S1's AFOTISMC)
            self._X = np.empty((n + 1, self.compiled.adjoint.nx))
            self._prefault = prefault(self._X)
            self._forward_of = None  # (full gain vector, final state's cost and its gradient) of self._X
            return
        self.function, self.gradient = _cost_functions(simulator, *settings)
        data = [x0v, t[None, :], refs.T, exo.T, drawn.vector(), simulator.params.vector(), base_values]
        self._value = _Buffered(self.function, data)
        self._value_grad = _Buffered(self.gradient, data)

    @property
    def trajectory_bytes(self) -> int:
        """Bytes of the forward sweep's states held between calls (0 on the VM path or when released)."""
        return 0 if self.compiled is None or self._X is None else self._X.nbytes

    def release_trajectory(self):
        """Stop holding the forward sweep's states between calls (each call allocates its own again)."""
        if self.compiled is not None:
            if self._prefault is not None:
                self._prefault.join()
            self._X, self._forward_of, self._prefault = None, None, None

    def __call__(self, values):
        if self.compiled is not None:
            return self.compiled(self, values, gradient=False)[0]
        return float(self._value(values)[0][0])

    def value_and_gradient(self, values):
        """``(J, ∂J/∂gains)`` at gain ``values``: the flown cost and its exact gradient (adjoint sweep)."""
        if self.compiled is not None:
            return self.compiled(self, values, gradient=True)
        J, g = self._value_grad(values)
        return float(J[0]), g.copy()


_COST_FUNCTIONS = weakref.WeakKeyDictionary()


def _tracks_inputs(chatter, chatter_limit):
    return bool(chatter) or chatter_limit is not None


def _abs(x, eps):
    return ca.fabs(x) if not np.any(eps) else ca.sqrt(x ** 2 + ca.DM(eps) ** 2)


def _augmented_step(simulator, n, eps_abs, effort, chatter, chatter_limit):
    """The simulator's step with the running cost as more states, ``(aug(X, t, ref, exo, p_true, p_nom,
    gains), final)``: ``final(X_n)`` is the cost at the last state (the chattering terms act on the totals)."""
    h, step = simulator.h, simulator.step
    ins = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
    X_next, Y = step.call(ins)
    rows = simulator.names
    e = Y[[rows.index(f"e_{c}") for c in CHANNELS]]
    U = Y[[rows.index(u) for u in INPUT_NAMES]]
    p_nom = ins[5]
    hover = ca.vertcat(p_nom[PARAM_NAMES.index("m")] * p_nom[PARAM_NAMES.index("g")], 0, 0, 0)
    J = ca.SX.sym("J")
    J_next = J + h * (ca.sum1(_abs(e, eps_abs)) + effort * ca.sumsqr(U - hover))
    state, state_next = [ins[0], J], [X_next, J_next]
    tracks = _tracks_inputs(chatter, chatter_limit)
    if tracks:
        u_max = simulator.params.u_max()
        TV, U_prev = ca.SX.sym("TV", 4), ca.SX.sym("U_prev", 4)
        first = ins[1] <= 0.5 * h  # the index counts U_k − U_{k−1} from k = 1 (np.diff)
        state += [TV, U_prev]
        state_next += [TV + ca.if_else(first, 0, _abs(U - U_prev, eps_abs * u_max)), U]
    aug = ca.Function("cost_step", [ca.vertcat(*state)] + ins[1:], [ca.vertcat(*state_next)],
                      step.name_in(), ["X_next"])
    X_end = ca.SX.sym("X_end", aug.size1_in(0))
    nx = step.size1_in(0)
    Jf = X_end[nx]
    if tracks:
        ci = X_end[nx + 1:nx + 5] / (n * h * u_max)
        Jf = Jf + chatter * ca.sum1(ci)
        if chatter_limit is not None:
            Jf = Jf + HINGE_WEIGHT * ca.sum1(ca.fmax(ci - chatter_limit, 0))
    final = ca.Function("final_cost", [X_end], [Jf, ca.gradient(Jf, X_end)])
    return aug, final


def _cost_functions(simulator, n, eps_abs, effort, names, block, chatter=0.0, chatter_limit=None):
    """``(J(θ, data…), [J, ∇J](θ, data…))`` for ``n`` steps of ``simulator``'s loop in CasADi's VM (nested
    ``mapaccum``, reverse mode), built once per simulator and settings: the disturbance realisation is data,
    so the runs of a multi-seed problem share one graph."""
    cache = _COST_FUNCTIONS.setdefault(simulator, {})
    key = (n, eps_abs, effort, names, block, chatter, chatter_limit)
    if key in cache:
        return cache[key]
    ctrl = simulator.controller
    aug, final = _augmented_step(simulator, n, eps_abs, effort, chatter, chatter_limit)
    aug_h, theta_fn = hoist_parameters(aug)
    rollout = _blocked_rollout(aug_h, n, block)
    # decision variables: the named gains; the rest of the gain vector is data
    idx = [ctrl.gain_names.index(k) for k in names]
    th = ca.MX.sym("gains", len(idx))
    base = ca.MX.sym("base_gains", len(ctrl.gain_names))
    full = ca.vertcat(*[th[idx.index(i)] if i in idx else base[i] for i in range(base.numel())])
    x0 = ca.MX.sym("x0", aug.size1_in(0))
    T, R, E = ca.MX.sym("t", 1, n), ca.MX.sym("ref", 12, n), ca.MX.sym("exo", aug.size1_in(3), n)
    pt, pn = ca.MX.sym("p_true", aug.size1_in(4)), ca.MX.sym("p_nom", aug.size1_in(5))
    Jf = final(rollout(x0, T, R, E, pt, pn, full, theta_fn(pt, pn, full)))[0]
    data_syms = [x0, T, R, E, pt, pn, base]
    cache[key] = (ca.Function("cost", [th] + data_syms, [Jf]),
                  ca.Function("cost_grad", [th] + data_syms, [Jf, ca.gradient(Jf, th)]))
    return cache[key]


_COMPILED = weakref.WeakKeyDictionary()


class _CompiledCost:
    """The cost and its gradient through :class:`afotis_casadi.sim.compiled.AdjointRollout`: the augmented step
    and its vector-Jacobian product in generated C, a forward sweep keeping every state and a backward sweep;
    ``θ = Θ(p_true, p_nom, gains)`` (the hoisted parameter terms) enters through its own VJP."""

    def __init__(self, simulator, n, eps_abs, effort, chatter, chatter_limit):
        aug, self.final = _augmented_step(simulator, n, eps_abs, effort, chatter, chatter_limit)
        aug_h, self.theta = hoist_parameters(aug)
        # a run simulate calls diverged (non-finite, or tilted past π/2) has no cost here: NaN
        self.adjoint = AdjointRollout(aug_h, diff=(2, 3), tilt=slice(3, 5), tilt_limit=TILT_LIMIT)
        pt, pn = ca.SX.sym("p_true", aug.size1_in(4)), ca.SX.sym("p_nom", aug.size1_in(5))
        g = ca.SX.sym("gains", aug.size1_in(6))
        th = self.theta(pt, pn, g)
        adj = ca.SX.sym("adj_theta", th.numel())
        self.theta_vjp = ca.Function("theta_vjp", [pt, pn, g, adj], [ca.jtimes(th, g, adj, True)])
        self.n, self.n_gains = n, aug.size1_in(6)
        # the small CasADi evaluations are serialised; the C sweeps (ctypes releases the GIL) run in parallel
        self._lock = threading.Lock()

    def __call__(self, cost, values, gradient):
        x0, t, ref, exo, pt, pn = cost._data
        full = cost._base.copy()
        full[cost._idx] = np.asarray(values, dtype=float).ravel()
        with self._lock:
            theta = np.asarray(self.theta(pt, pn, full), dtype=float).ravel()
        consts = [pt, pn, full, theta]
        kept = cost._forward_of
        if kept is not None and np.array_equal(kept[0], full):
            X, (J, dJ) = cost._X, kept[1]  # the states of this very forward sweep are at hand
        else:
            cost._forward_of = None
            X = cost._X if cost._X is not None else np.empty((self.n + 1, self.adjoint.nx))
            if self.adjoint.forward(self.n, x0, t, ref, exo, consts, X) is not None:
                return (math.nan, np.full(len(cost._idx), math.nan)) if gradient else (math.nan,)
            with self._lock:
                J, dJ = self.final(X[-1])
            J, dJ = float(J), np.asarray(dJ, dtype=float).ravel()
            if cost._X is not None:
                cost._forward_of = (full, (J, dJ))
        if not gradient:
            return (J,)
        _, adj = self.adjoint.backward(self.n, t, ref, exo, consts, X, dJ)
        with self._lock:
            total = adj[:self.n_gains] + np.asarray(self.theta_vjp(pt, pn, full, adj[self.n_gains:])).ravel()
        return J, total[cost._idx]


def _compiled_cost(simulator, n, eps_abs, effort, names, block, chatter, chatter_limit):
    """The :class:`_CompiledCost` of these settings (one per simulator and settings), or ``None`` without a
    C compiler (the VM path is used then)."""
    cache = _COMPILED.setdefault(simulator, {})
    key = (n, eps_abs, effort, chatter, chatter_limit)
    if key not in cache:
        try:
            cache[key] = _CompiledCost(simulator, n, eps_abs, effort, chatter, chatter_limit)
        except CompileError as exc:
            import sys
            sys.stderr.write(f"afotis: note: tuning cost in CasADi's VM ({exc})\n")
            cache[key] = None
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


