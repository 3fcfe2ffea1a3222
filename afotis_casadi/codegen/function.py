"""The controller alone as a CasADi Function, with its parameters and period baked in, and its gains baked
in or (the tunable ones) runtime data."""
from __future__ import annotations

import dataclasses
import math
import re

import casadi as ca
import numpy as np

from ..control.cascade import CascadeController
from ..design.sensing import check_cutoff
from ..errors import ParameterError
from ..model.loop import check_step
from ..model.params import NOMINAL, QuadParams
from ..model.plant import check_moments
from ..sim.csource import SINGLE_ASSIGNMENT

_MOMENTS_DOC = {"euler": "Euler-axis torques of the plant (the simulator's; afotis-casadi derivations/01)",
                "body": "body-frame moments for a rigid airframe (plant.body_moments)"}

PREFIX = "afotis_"
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")

#: the law's internals a generated controller can log, in this order, where the law has them: sliding
#: variables per channel, adaptive gains (from the memory), rotor thrusts, the number of rotors (or axes) at a
#: bound, and the integrator entries anti-windup held this step
LOG_SIGNALS = ("s_x", "s_y", "s_z", "s_phi", "s_theta", "s_psi", "f1", "f2", "f3", "f4", "at_limit", "held_pos",
               "held_att")
#: cutoff gains: their runtime value must stay below the control rate's Nyquist frequency too
_CUTOFFS = ("fc_", "fe_")


def check_prefix(prefix):
    """A prefix for every external C name: an identifier of at most 24 characters, not reserved by C
    (no leading ``__`` or ``_`` + capital)."""
    if not isinstance(prefix, str) or not _IDENT.match(prefix) or len(prefix) > 24 \
            or prefix.startswith("__") or re.match(r"_[A-Z]", prefix):
        raise ParameterError(f"--prefix must be a C identifier of at most 24 characters, not reserved (no "
                             f"leading __ or _ + capital), such as 'quad1_'; got {prefix!r}")
    return prefix


def default_tunable(controller: CascadeController) -> tuple:
    """The gains a firmware exposes by default: those tuning adjusts (``GainSpec.tunable``), but for switches and
    for orders and exponents (a domain within (0, 1], such as α and γ). Those reshape the fractional operators and
    the powers: at run time their coefficients cost the Crazyflie's AFOTISMC step 144 more M4F instructions and
    its image 8 KB (``bench/bench_m4f.py --tunable``), against 25 for the other eight gains; name them to have
    them anyway."""
    return tuple(n for n, s in controller.gain_specs() if s.tunable and not s.switch and not s.upper <= 1.0)


def check_tunable(controller: CascadeController, tunable) -> tuple:
    """``tunable`` as a tuple of gain names: ``"default"`` (:func:`default_tunable`), ``"none"``, ``"all"``
    (every gain but the switches) or names; refuses unknown names and switches (a switch's 0 takes its
    feature out of the graph, so it cannot change at run time)."""
    if tunable is None or tunable == "none":
        return ()
    specs = dict(controller.gain_specs())
    if tunable == "default":
        return default_tunable(controller)
    if tunable == "all":
        return tuple(n for n, s in specs.items() if not s.switch)
    names = tuple(tunable.split(",")) if isinstance(tunable, str) else tuple(tunable)
    for n in names:
        if n not in specs:
            raise ParameterError(f"--tunable: controller {controller.name} has no gain {n!r} "
                                 f"(gains: {', '.join(specs)})")
        if specs[n].switch:
            raise ParameterError(f"--tunable: {n} is a switch (its 0 takes a feature out of the generated code), "
                                 f"so it cannot change at run time; leave it out")
    if len(set(names)) != len(names):
        raise ParameterError(f"--tunable names a gain twice: {','.join(names)}")
    bad = [n for n in names if not _IDENT.match(n)]
    if bad:  # it names a C macro and a firmware parameter
        raise ParameterError(f"--tunable: gain {bad[0]!r} is not a C identifier, so it cannot be a runtime gain")
    return names


def runtime_values(tunable, current, values) -> list:
    """The runtime gains' values after setting ``values`` (a dict; the others keep ``current``, in ``tunable``'s
    order): what ``set_gains`` of the compiled controller and of its twin pass on; a name that is not a runtime
    gain is an error naming it."""
    unknown = sorted(set(values) - set(tunable))
    if unknown:
        raise ParameterError(f"{unknown[0]!r} is not a runtime gain of this controller (runtime gains: "
                             f"{', '.join(tunable) or 'none'})")
    return [values.get(n, v) for n, v in zip(tunable, current)]


@dataclasses.dataclass
class GainDomain:
    """Where a runtime gain may go: ``lower < g < upper`` (``<=`` where closed), as the C check tests it."""
    name: str
    lower: float
    upper: float
    closed_lower: bool
    closed_upper: bool


@dataclasses.dataclass
class ControllerFunctions:
    """The generated law's Functions.

    Attributes
    ----------
    step : casadi.Function
        ``(state, ref, mem, t[, theta]) → (U, mem_next, check[, log])``.
    theta : casadi.Function or None
        ``gains → theta``: every sub-graph of the step that depends on the runtime gains alone (CasADi's
        ``extract_parametric``), computed when the gains change, not every step. ``None`` without runtime gains.
    initial_memory : numpy.ndarray
    layout : list of (name, size)
        The memory layout.
    tunable : tuple of str
        The runtime gains, in the order of ``theta``'s input.
    gains0 : numpy.ndarray
        Their generated values.
    domains : list of GainDomain
    log_names : tuple of str
        The entries of ``log`` (empty without it).
    """
    step: ca.Function
    theta: ca.Function | None
    initial_memory: np.ndarray
    layout: list
    tunable: tuple
    gains0: np.ndarray
    domains: list
    log_names: tuple


def gain_domains(controller: CascadeController, tunable, h) -> list:
    """The :class:`GainDomain` of each runtime gain; cutoffs also below the Nyquist frequency ``1/(2h)``."""
    specs = dict(controller.gain_specs())
    out = []
    for n in tunable:
        s = specs[n]
        upper, closed_upper = s.upper, s.closed_upper
        if n.startswith(_CUTOFFS) and 0.5 / h <= upper:
            upper, closed_upper = 0.5 / h, False
        out.append(GainDomain(n, s.lower, upper, s.closed_lower, closed_upper))
    return out


def check_runtime_gains(functions: ControllerFunctions, values, h) -> np.ndarray:
    """``values`` (one per runtime gain) checked as the generated C checks them; a :class:`ParameterError`
    names the first bad one."""
    v = np.asarray(values, dtype=float).ravel()
    if v.size != len(functions.tunable):
        raise ParameterError(f"{len(functions.tunable)} runtime gains expected, got {v.size}")
    for d, x in zip(functions.domains, v):
        ok = math.isfinite(x) and (x >= d.lower if d.closed_lower else x > d.lower) and \
            (x <= d.upper if d.closed_upper else x < d.upper)
        if not ok:
            lo, hi = "[" if d.closed_lower else "(", "]" if d.closed_upper else ")"
            raise ParameterError(f"gain {d.name} = {x!r} is outside its domain {lo}{d.lower:g}, {d.upper:g}{hi}")
        if d.name.startswith(_CUTOFFS):
            check_cutoff(d.name, x, h)
    return v


def controller_functions(controller: CascadeController, gains=None, params: QuadParams = NOMINAL, h=1e-3,
                         moments="euler", prefix=PREFIX, tunable=(), log=False) -> ControllerFunctions:
    """The controller as ``(state, ref, mem, t[, theta]) → (U, mem_next, check[, log])`` with everything but the
    ``tunable`` gains baked in; ``check`` is the sum of ``U`` (the C wrapper's output test, completed with the
    memory by :func:`~afotis_casadi.codegen.accumulate_check`), ``log`` the law's internals of
    :data:`LOG_SIGNALS` and the adaptive gains (with ``log=True``).

    ``moments="body"`` maps the law's Euler-axis torques to the body moments a rigid airframe needs
    (:func:`afotis_casadi.model.plant.body_moments`, derivations/01); either way the demand is allocated to the
    vehicle's rotors with priority (:mod:`afotis_casadi.model.allocation`).
    """
    check_step(h)
    check_moments(moments)
    check_prefix(prefix)
    tunable = check_tunable(controller, tunable)
    gvec = controller.gain_vector(gains, period=h)
    names = controller.gain_names
    g_sym = ca.SX.sym("gains", len(tunable))
    where = {n: i for i, n in enumerate(tunable)}
    gexpr = ca.vertcat(*[g_sym[where[n]] if n in where else ca.SX(float(v)) for n, v in zip(names, gvec)])
    nm = controller.n_memory
    state, ref, mem, t = ca.SX.sym("state", 12), ca.SX.sym("ref", 12), ca.SX.sym("mem", nm), ca.SX.sym("t")
    out = controller.step(t, state, (ref[0:4], ref[4:8], ref[8:12]), mem, ca.SX(params.vector()), gexpr, h, params,
                          moments)
    U, mem_next = out.U, out.mem_next
    # the sum of U here; the generated C adds each new memory entry as it stores it (accumulate_check), so
    # the wrapper's test covers every output at one add an entry, where the value is still in a register.
    # Non-finite iff an output is (or the sum overflows, which only a diverged law reaches).
    outs, out_names = [ca.densify(U), ca.densify(mem_next), ca.sum1(U)], ["U", "mem_next", "check"]
    log_names = ()
    if log:
        log_names, entries = _log_entries(controller, out.signals, mem_next)
        outs.append(ca.densify(ca.vertcat(*entries)))
        out_names.append("log")
    ins, in_names, theta_fn = [state, ref, mem, t], ["state", "ref", "mem", "t"], None
    if tunable:
        # theta = the gains themselves (where the step reads them bare), then the gain-only sub-graphs
        outs, syms, parametric = ca.extract_parametric(outs, g_sym)
        theta = ca.vertcat(g_sym, *syms)
        theta_fn = ca.Function(f"{prefix}ctrl_gains_casadi", [g_sym], [ca.densify(ca.vertcat(g_sym, *parametric))],
                               ["gains"], ["theta"], SINGLE_ASSIGNMENT)
        ins, in_names = ins + [theta], in_names + ["theta"]
    # each repeated subexpression once (e.g. sin ψ_d and cos ψ_d, used by two loops), one variable per operation
    f = ca.Function(f"{prefix}ctrl_casadi", ins, outs, in_names, out_names, SINGLE_ASSIGNMENT)
    return ControllerFunctions(f, theta_fn, np.asarray(controller.initial_memory(), dtype=float),
                               controller.memory_layout(), tunable,
                               np.array([gvec[names.index(n)] for n in tunable], dtype=float),
                               gain_domains(controller, tunable, h), log_names)


def _log_entries(controller, signals, mem_next):
    """(names, SX entries) of the log: :data:`LOG_SIGNALS` the law records, then ``khat_<channel>`` from the
    new memory (what the memory holds after the step)."""
    names, entries = [], []
    for n in LOG_SIGNALS:
        if n in signals:
            names.append(n)
            entries.append(signals[n])
    offset = 0
    for block, size in controller.memory_layout():
        if block.startswith("khat_"):
            loop = block[len("khat_"):]
            channels = ("x", "y", "z") if loop == "pos" else ("phi", "theta", "psi")
            for i in range(size):
                names.append(f"khat_{channels[i]}" if size == 3 else f"{block}{i}")
                entries.append(mem_next[offset + i])
        offset += size
    return tuple(names), entries


def controller_function(controller: CascadeController, gains=None, params: QuadParams = NOMINAL, h=1e-3,
                        moments="euler", prefix=PREFIX):
    """The controller as ``(state, ref, mem, t) → (U, mem_next, check)`` with everything else baked in
    (:func:`controller_functions` without runtime gains or log). Returns ``(function, initial_memory, layout)``;
    ``layout`` lists ``(name, size)`` of ``mem``."""
    fns = controller_functions(controller, gains, params, h, moments, prefix)
    return fns.step, fns.initial_memory, fns.layout
