"""The tuning form of a controller and the rolled-out smoothed cost with its exact gradient (SPEC §9)."""
from __future__ import annotations

import copy
import weakref

import casadi as ca
import numpy as np

from ..controllers import CHANNELS, CascadeController
from ..disturbances import Disturbances
from ..errors import ParameterError
from ..params import PARAM_NAMES
from ..plant import INPUT_NAMES
from ..reaching import ReachingLaw


def smoothed(controller: CascadeController, eps=0.05, eps_sig=(1e-3, 1e-4), eps_dead_zone=1e-2) -> CascadeController:
    """A copy of ``controller`` in its tuning form (SPEC §9, derivations/08).

    * ``sign(s) → tanh(s/ε)``; the new boundary-layer gains ``eps_pos``/``eps_att`` default to ``eps`` and are
      not tunable. ``sat`` and ``tanh`` laws are kept (they are Lipschitz).
    * ``sig^γ(e) → e (e² + ε_sig²)^{(γ−1)/2}`` in terminal surfaces (an extension of SPEC §9's list: the slope
      of ``|e|^γ`` is infinite at 0, and without this the rolled-out gradient is dominated by whichever
      sample falls nearest a zero crossing).
    * the adaptive dead-zone indicator → a logistic step of width ``eps_dead_zone``.

    A loop whose law is already regularised — ``delta > 0`` for a terminal surface, ``eps > 0`` for a sign
    law (derivations/05) — is left as it flies: its slopes are finite, so the NLP differentiates the very law
    ``simulate`` and ``codegen`` use.
    """
    c = copy.deepcopy(controller)
    eps_sig = eps_sig if isinstance(eps_sig, (tuple, list)) else (eps_sig, eps_sig)
    values = c.gains()
    for design, es, loop in zip((c.position, c.attitude), eps_sig, ("pos", "att")):
        r = design.reaching
        widths = [values.get(f"delta_{loop}", 0.0)] if hasattr(design.surface, "smooth") else []
        widths += [values.get(f"eps_{loop}", 0.0)] if r.kind == "sign" else []
        if widths and min(widths) > 0:
            continue
        if hasattr(design.surface, "smooth"):
            design.surface.smooth = es
        if design.adaptation is not None:
            design.adaptation.smooth = eps_dead_zone
        if r.kind == "sign":
            design.reaching = ReachingLaw("tanh", linear=r.linear, adaptive=r.adaptive)
            if not c.defaults.get(f"eps_{loop}"):  # a sign law's width 0 is sign itself
                c.defaults[f"eps_{loop}"] = eps
    c.name = controller.name + "-smooth"
    return c


# -- the rolled-out cost -----------------------------------------------------------------------------------

class RolloutCost:
    """Smoothed cost of a closed loop over ``horizon`` seconds with its exact gradient.

    ``J(θ) = h Σ_k [Σ_i √(e_i,k² + ε²) + w_U ((U1,k − mg)² + U2,k² + U3,k² + U4,k²)]
    + w_c/T Σ_k Σ_j √((U_j,k − U_j,k−1)² + ε_j²)/U_j,max``: the simulator's step is augmented with the running
    cost as one more state (and, with ``w_c > 0``, the previous input as four more, ``U_{−1}`` = hover), rolled out with ``mapaccum`` and differentiated
    in reverse mode (``ca.gradient``). Time series (references, disturbances) are inputs of the Function, not
    constants baked into its graph, so building is independent of the horizon.

    Parameters
    ----------
    simulator : :class:`afotis_casadi.simulate.Simulator` (its controller should be :func:`smoothed`).
    horizon : seconds rolled out.
    disturbances : the (seeded) disturbance realisation the cost is evaluated under.
    eps_abs : smoothing of ``|e| → √(e² + ε²)``.
    effort : weight ``w_U``, so the optimum is not "gains at their upper bound".
    chatter : weight ``w_c`` of the smoothed chattering index ``Σ_j TV_j/(T U_j,max)`` (SPEC §8), with
        ``ε_j = 10⁻⁴ U_j,max`` per step (a bias below 0.1 /s per input at h = 1 ms).
    names : the gains that are decision variables (default: every tunable gain); ``gains`` fixes the others.
    jit : compile the cost step (and so its derivatives) with the C compiler (default: as the simulator).
    block : steps per inner ``mapaccum`` (see :func:`_blocked_rollout`).
    """

    def __init__(self, simulator, horizon, disturbances: Disturbances = Disturbances(), eps_abs=1e-3, effort=0.0,
                 names=None, gains=None, jit=None, block=2000, chatter=0.0):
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
                                                       tuple(self.names), jit, int(block), float(chatter))
        base_values = ctrl.gain_vector(gains, period=simulator.h * simulator.loop.ratio(simulator.h))
        t = np.arange(n) * simulator.h
        exo, drawn = simulator.exogenous(disturbances, t)
        refs = simulator.reference_samples(n)
        p = simulator.params
        x0v = np.concatenate([simulator.initial_state(), [0.0]] + ([[p.m * p.g, 0, 0, 0]] if chatter else []))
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


def _cost_functions(simulator, n, eps_abs, effort, names, jit, block, chatter=0.0):
    """``(J(θ, data…), [J, ∇J](θ, data…))`` for ``n`` steps of ``simulator``'s loop, built (and JIT-compiled)
    once per simulator and settings: the disturbance realisation is data, so the runs of a multi-seed
    problem share one graph."""
    from ..simulate import hoist_parameters
    cache = _COST_FUNCTIONS.setdefault(simulator, {})
    key = (n, eps_abs, effort, names, jit, block, chatter)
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
    state, state_next = [ins[0], J], [X_next, J_next]
    if chatter:
        u_max = simulator.params.u_max()
        U_prev = ca.SX.sym("U_prev", 4)
        tv = ca.sqrt((U - U_prev) ** 2 + (1e-4 * u_max) ** 2) / u_max
        state_next[1] = J_next + chatter / (n * h) * ca.sum1(tv)
        state.append(U_prev)
        state_next.append(U)
    aug = ca.Function("cost_step", [ca.vertcat(*state)] + ins[1:], [ca.vertcat(*state_next)],
                      step.name_in(), ["X_next"])
    aug_h, theta_fn = hoist_parameters(aug)
    if jit:
        from ..simulate import _jit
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
    Jf = rollout(x0, T, R, E, pt, pn, full, theta_fn(pt, pn, full))[step.size1_in(0)]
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


