"""The controller alone as a CasADi Function, with its gains, parameters and period baked in."""
from __future__ import annotations

import re

import casadi as ca
import numpy as np

from ..control.cascade import CascadeController
from ..errors import ParameterError
from ..model.loop import check_step
from ..model.params import NOMINAL, QuadParams
from ..model.plant import check_moments
from ..sim.csource import SINGLE_ASSIGNMENT

_MOMENTS_DOC = {"euler": "Euler-axis torques of the plant (the simulator's; afotis-casadi derivations/01)",
                "body": "body-frame moments for a rigid airframe (plant.body_moments)"}


PREFIX = "afotis_"


PREFIX = "afotis_"
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def check_prefix(prefix):
    """A prefix for every external C name: an identifier of at most 24 characters, not reserved by C
    (no leading ``__`` or ``_`` + capital)."""
    if not isinstance(prefix, str) or not _IDENT.match(prefix) or len(prefix) > 24 \
            or prefix.startswith("__") or re.match(r"_[A-Z]", prefix):
        raise ParameterError(f"--prefix must be a C identifier of at most 24 characters, not reserved (no "
                             f"leading __ or _ + capital), such as 'quad1_'; got {prefix!r}")
    return prefix


def controller_function(controller: CascadeController, gains=None, params: QuadParams = NOMINAL, h=1e-3,
                        moments="euler", prefix=PREFIX):
    """The controller as ``(state, ref, mem, t) → (U, mem_next, check)`` with everything else baked in;
    ``check`` is the sum of all outputs (the C wrapper's output test).

    ``moments="body"`` maps the law's Euler-axis torques to the body moments a rigid airframe needs
    (:func:`afotis_casadi.model.plant.body_moments`, derivations/01); either way the demand is allocated to the
    vehicle's rotors with priority (:mod:`afotis_casadi.model.allocation`).
    Returns ``(function, initial_memory, layout)``; ``layout`` lists ``(name, size)`` of ``mem``.
    """
    check_step(h)
    check_moments(moments)
    check_prefix(prefix)
    gvec = controller.gain_vector(gains, period=h)
    nm = controller.n_memory
    state, ref, mem, t = ca.SX.sym("state", 12), ca.SX.sym("ref", 12), ca.SX.sym("mem", nm), ca.SX.sym("t")
    U, mem_next, *_ = controller.step(t, state, (ref[0:4], ref[4:8], ref[8:12]), mem,
                                        ca.SX(params.vector()), ca.SX(ca.DM(gvec)), h, params, moments)
    # the sum of U here; the generated C adds each new memory entry as it stores it (accumulate_check), so
    # the wrapper's test covers every output at one add an entry, where the value is still in a register.
    # Non-finite iff an output is (or the sum overflows, which only a diverged law reaches).
    check = ca.sum1(U)
    # each repeated subexpression once (e.g. sin ψ_d and cos ψ_d, used by two loops), one variable per operation
    f = ca.Function(f"{prefix}ctrl_casadi", [state, ref, mem, t], [ca.densify(U), ca.densify(mem_next), check],
                    ["state", "ref", "mem", "t"], ["U", "mem_next", "check"], SINGLE_ASSIGNMENT)
    return f, np.asarray(controller.initial_memory(), dtype=float), controller.memory_layout()
