"""Gain tuning building blocks (SPEC §9): the rolled-out closed-loop cost with exact gradients.

:func:`smoothed` turns a controller into its tuning variant (``sign → tanh(s/ε_t)``, SPEC §9), and
:class:`RolloutCost` builds ``J(gains) = Σ_k Σ_i √(e_i² + ε²) h + w_U Σ_k Σ_j U_j² h`` over a horizon from
the simulator's own ``mapaccum`` rollout, as a CasADi Function with its exact gradient (reverse mode through
the rollout). The NLP (IPOPT) and genetic (pymoo) tuners of issue 5 are built on these; the gradient is
checked against central finite differences in the tests.
"""
from __future__ import annotations

import copy

import casadi as ca
import numpy as np

from .controllers import CascadeController
from .disturbances import Disturbances
from .errors import ParameterError
from .reaching import ReachingLaw


def smoothed(controller: CascadeController, eps=0.05) -> CascadeController:
    """A copy of ``controller`` whose ``sign`` switching is replaced by ``tanh(s/ε)`` (SPEC §9 tuning form).

    ``sat`` and ``tanh`` laws are kept (they are Lipschitz); the new boundary-layer gains ``eps_pos`` and
    ``eps_att`` default to ``eps`` and are not tunable.
    """
    c = copy.deepcopy(controller)
    for design in (c.position, c.attitude):
        r = design.reaching
        if r.kind == "sign":
            design.reaching = ReachingLaw("tanh", linear=r.linear, adaptive=r.adaptive)
            for loop in ("pos", "att"):
                c.defaults.setdefault(f"eps_{loop}", eps)
    c.name = controller.name + "-smooth"
    return c


class RolloutCost:
    """Smoothed IAE (+ effort) of a closed loop over ``horizon`` seconds, as a differentiable Function.

    Parameters
    ----------
    simulator : :class:`afotis_casadi.simulate.Simulator` (its controller should be :func:`smoothed`).
    horizon : seconds rolled out (one ``mapaccum`` of ``horizon/h`` steps).
    disturbances : the (seeded) disturbance realisation the cost is evaluated under.
    eps_abs : smoothing of ``|e| → √(e² + ε²)``.
    effort : weight ``w_U`` of ``Σ U²`` (ISI), so the optimum is not "gains at their upper bound".
    names : the gains that are decision variables (default: every tunable gain); the others stay fixed.
    """

    def __init__(self, simulator, horizon, disturbances: Disturbances = Disturbances(), eps_abs=1e-3, effort=0.0,
                 names=None, gains=None):
        ctrl = simulator.controller
        self.names = list(names) if names is not None else [n for n, gs in ctrl.gain_specs() if gs.tunable]
        unknown = sorted(set(self.names) - set(ctrl.gain_names))
        if unknown:
            raise ParameterError(f"controller {ctrl.name} has no gain {unknown[0]!r}")
        n = int(round(horizon / simulator.h))
        if n < 1:
            raise ParameterError(f"horizon {horizon!r} is shorter than one step")
        base = ctrl.gain_vector(gains)
        t = np.arange(n) * simulator.h
        from .simulate import exogenous
        exo, drawn = exogenous(disturbances, t, simulator.params)
        refs = simulator.reference_samples(n)
        x0 = np.concatenate([simulator.reference.x0, ctrl.initial_memory()])
        theta = ca.MX.sym("gains", len(self.names))
        idx = [ctrl.gain_names.index(k) for k in self.names]
        full = ca.MX(ca.DM(base))
        for j, i in enumerate(idx):
            full[i] = theta[j]
        roll = simulator.rollout(n)
        _, Y = roll(ca.DM(x0), ca.DM(t).T, ca.DM(refs).T, ca.DM(exo).T, ca.DM(drawn.vector()),
                    ca.DM(simulator.params.vector()), full)
        names = simulator.names
        e_rows = [names.index(f"e_{c}") for c in ("x", "y", "z", "phi", "theta", "psi")]
        u_rows = [names.index(u) for u in ("U1", "U2", "U3", "U4")]
        h = simulator.h
        J = ca.sum2(ca.sum1(ca.sqrt(Y[e_rows, :] ** 2 + eps_abs ** 2))) * h
        if effort:
            J = J + effort * ca.sum2(ca.sum1(Y[u_rows, :] ** 2)) * h
        self.function = ca.Function("cost", [theta], [J], ["gains"], ["J"])
        self.gradient = ca.Function("grad", [theta], [J, ca.gradient(J, theta)], ["gains"], ["J", "dJ"])
        self.x0_gains = base[idx]

    def __call__(self, values):
        return float(self.function(np.asarray(values, dtype=float)))

    def value_and_gradient(self, values):
        J, g = self.gradient(np.asarray(values, dtype=float))
        return float(J), np.array(g).ravel()
