"""The closed-loop step: plant + cascade controller + controller memory in one CasADi function
``(X, t, ref, exo, p_true, p_nom, gains) → (X⁺, Y)``.

``X`` stacks the plant state and the controller memory; ``ref`` is the reference sample
``[r, ṙ, r̈]`` of ``[x_d, y_d, z_d, ψ_d]`` (evaluated from the symbolic reference once per time grid);
``exo`` carries the per-step disturbance samples (derivations/01); ``Y`` is the per-step record (references,
inputs, errors, internal signals).

Integration is fixed-step explicit Euler (``h = 1 ms``, as the paper's ode1) or RK4 with the input held
over the step (derivations/09). Ground contact (derivations/01): ``z`` is kept ≥ 0 and downward velocity is zeroed on
contact.

Real vehicles (derivations/01), each part optional and in the same graph: rotor speeds become states when the
vehicle has a motor model (:mod:`afotis_casadi.model.actuators`); :class:`~afotis_casadi.model.loop.LoopSettings` adds
the control period with zero-order hold, a delay and sensor noise (:mod:`afotis_casadi.model.loop`). With all of
it off the graph is exactly derivations/01's loop. ``X = [plant state (12), controller memory, rotor speeds (4,
motor model), held command (4) and delay line (4 n_d) (sampled loop)]``; ``exo`` gets a tick column
(sampled loop) and 12 noise columns (noise on).
"""
from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np

from ..control.cascade import CascadeController
from ..errors import ParameterError
from ..model import actuators, plant
from ..model.disturbances import Disturbances
from ..model.loop import IDEAL, MAX_STEP, MIN_STEP, LoopSettings, check_step  # noqa: F401 (re-exported)
from ..model.names import CHANNELS
from ..model.params import NOMINAL, PARAM_NAMES, QuadParams
from ..model.references import REF_NAMES, Reference

N_EXO = 16  # d (6), wind velocity (3), drag scale on K1..K6 (6), c_w (1); + tick, noise (derivations/01)
INTEGRATORS = ("euler", "rk4")
_K_INDEX = [PARAM_NAMES.index(f"K{i}") for i in range(1, 7)]
TILT_LIMIT = math.pi / 2


def record_names(controller: CascadeController, signal_names):
    """Column names of the per-step record ``Y``."""
    ref = [f"{n}{suffix}" for suffix in ("", "_dot", "_ddot") for n in REF_NAMES]
    return ref + list(plant.INPUT_NAMES) + [f"e_{c}" for c in CHANNELS] + list(signal_names)


def plant_step(x, U, exo, p_true, h, ground=False, integrator="euler", smooth=None, omega_r=None, config="+"):
    """One plant step with the input held: drag scaling, Dryden wind force, Euler/RK4, ground contact.

    ``exo`` = [d (6), wind velocity (3), drag scale on K1..K6 (6), c_w (1)] (derivations/01). ``omega_r`` and
    ``config``: see :func:`afotis_casadi.model.plant.dynamics`.
    """
    # plant parameters of this step: drag coefficients scaled (derivations/01 drag variation)
    scale = ca.SX.ones(plant.N_PARAM)
    for j, idx in enumerate(_K_INDEX):
        scale[idx] = exo[9 + j]
    p_step = p_true * scale
    m_true = p_true[PARAM_NAMES.index("m")]

    def xdot(xx):
        wind_force = exo[15] / m_true * (exo[6:9] - xx[6:9])  # Dryden: c_w (v_wind − v) / m
        d = exo[0:6] + ca.vertcat(wind_force, ca.SX.zeros(3))
        return plant.dynamics(xx, U, d, p_step, ground=ground, smooth=smooth, omega_r=omega_r, config=config)

    if integrator == "euler":
        x_next = x + h * xdot(x)
    else:
        k1 = xdot(x)
        k2 = xdot(x + h / 2 * k1)
        k3 = xdot(x + h / 2 * k2)
        k4 = xdot(x + h * k3)
        x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    # ground contact (derivations/01 choice)
    z_next = ca.fmax(x_next[2], 0)
    vz_next = ca.if_else(ca.logic_and(x_next[2] <= 0, x_next[8] < 0), 0, x_next[8])
    return ca.vertcat(x_next[0:2], z_next, x_next[3:8], vz_next, x_next[9:12])


def plant_step_function(h, ground=False, integrator="euler", config="+"):
    """:func:`plant_step` as a CasADi Function ``(x, U, exo, p_true) → x_next``."""
    check_step(h)
    x, U = ca.SX.sym("x", plant.N_STATE), ca.SX.sym("U", plant.N_INPUT)
    exo, p = ca.SX.sym("exo", N_EXO), ca.SX.sym("p_true", plant.N_PARAM)
    x_next = plant_step(x, U, exo, p, h, ground, integrator, config=config)
    return ca.Function("plant_step", [x, U, exo, p], [ca.densify(x_next)], ["x", "U", "exo", "p_true"], ["x_next"])


def exogenous(disturbances: Disturbances, t, params: QuadParams):
    """Per-step exogenous samples ``(exo (N, 16), true parameters)`` for the step times ``t``."""
    d, v_wind, scale, drawn = disturbances.realise(t, params)
    # the wind-drag c_w (v_wind − v) exists only with Dryden turbulence on; otherwise it would add
    # a linear drag the controllers do not model
    c_w = disturbances.dryden_cw if disturbances.dryden_w20 is not None else 0.0
    return np.ascontiguousarray(np.column_stack([d, v_wind, scale, np.full(t.size, c_w)])), drawn


@dataclasses.dataclass(frozen=True)
class LoopLayout:
    """Where the parts of the closed-loop state ``X`` and of ``exo`` sit (derivations/01 parts optional)."""
    n_memory: int
    motors: bool
    sampled: bool
    delay: int
    noise: bool

    @property
    def i_omega(self):
        """Index in ``X`` of the first rotor speed (after the plant state and the controller memory)."""
        return plant.N_STATE + self.n_memory

    @property
    def i_hold(self):
        """Index in ``X`` of the held command (after the rotor speeds, if any)."""
        return self.i_omega + (4 if self.motors else 0)

    @property
    def n_x(self):
        """Length of ``X``."""
        return self.i_hold + ((4 + 4 * self.delay) if self.sampled else 0)

    @property
    def n_exo(self):
        """Width of a per-step exogenous row: disturbances, then the tick and the 12 noise columns if on."""
        return N_EXO + (1 if self.sampled else 0) + (12 if self.noise else 0)

    def state_name(self, j):
        """A readable name of entry ``j`` of ``X`` (for divergence messages)."""
        if j < plant.N_STATE:
            return plant.STATE_NAMES[j]
        if j < self.i_omega:
            return f"controller memory[{j - plant.N_STATE}]"
        if j < self.i_hold:
            return f"rotor speed Omega{j - self.i_omega + 1}"
        return f"held command[{j - self.i_hold}]"


def vehicle_step(x, U, omega, exo, p_true, p_nom, h, params: QuadParams, ground=False, integrator="euler",
                 smooth=None, moments="euler"):
    """One plant step of the vehicle for the held command ``U``: ``(x_next, Ω_next, U_act)``.

    With rotors (``omega`` given, ``params.motors``), the mixer turns ``U`` into speed commands for the
    nominal vehicle, the rotors follow them with their lag and the true rotors make the wrench ``U_act``;
    without, ``U_act = U`` and ``Ω_next`` is ``None``. ``moments="body"``: ``U`` holds body moments (what a
    deployed controller commands, :func:`~afotis_casadi.model.plant.body_moments`), turned into the model's
    Euler-axis torques by :func:`~afotis_casadi.model.plant.euler_torques` at the current state.
    """
    if omega is None:
        U_act, omega_next, omega_r = U, None, None
    else:
        omega_cmd = actuators.motor_command(U, p_nom, params)
        omega_next, omega_mean, omega_sq = actuators.motor_step(omega, omega_cmd, h, params.tau_m,
                                                                params.tau_down)
        U_act = actuators.rotor_wrench(omega_sq, omega_mean, p_true, params)  # the true rotors make the wrench
        omega_r = plant.gyroscopic_speed(omega_mean)
    U_model = plant.euler_torques(x, U_act, p_true) if moments == "body" else U_act
    x_next = plant_step(x, U_model, exo, p_true, h, ground, integrator, smooth, omega_r, params.config)
    return x_next, omega_next, U_act


def vehicle_step_function(h, params: QuadParams, ground=False, integrator="euler", moments="euler"):
    """:func:`vehicle_step` as a CasADi Function ``(x, U, Ω, exo, p_true, p_nom) → (x_next, Ω_next, U_act)``
    (``Ω`` has 4 entries; ignored, and ``Ω_next = Ω``, for a vehicle without rotor dynamics)."""
    check_step(h)
    x, U, om = ca.SX.sym("x", plant.N_STATE), ca.SX.sym("U", plant.N_INPUT), ca.SX.sym("omega", 4)
    exo, pt, pn = ca.SX.sym("exo", N_EXO), ca.SX.sym("p_true", plant.N_PARAM), ca.SX.sym("p_nom", plant.N_PARAM)
    x_next, om_next, U_act = vehicle_step(x, U, om if params.motors else None, exo, pt, pn, h, params, ground,
                                          integrator, moments=moments)
    return ca.Function("vehicle_step", [x, U, om, exo, pt, pn],
                       [ca.densify(x_next), ca.densify(om_next if om_next is not None else om), ca.densify(U_act)],
                       ["x", "U", "omega", "exo", "p_true", "p_nom"], ["x_next", "omega_next", "U_act"])


def build_step(controller: CascadeController, reference: Reference, h: float, params: QuadParams = NOMINAL,
               ground: bool = False, integrator: str = "euler", smooth: float | None = None,
               loop: LoopSettings = IDEAL, moments: str = "euler", off=()):
    """The closed-loop step function and the names of its record columns.

    ``off`` names switch gains (:meth:`CascadeController.switches_off`) the law is built with at a constant 0:
    the features they switch off leave the graph (CasADi folds each select on them), the numbers stay those
    of the gain at 0, and the step's ``gains`` input ignores their entries.

    ``moments="body"`` flies what a generated controller for a real airframe commands: the law's Euler-axis
    torques mapped to body moments at the measured state with the nominal parameters and allocated to the
    rotors (:meth:`~afotis_casadi.control.cascade.CascadeController.step`, as ``afotis codegen --moments body``),
    acting on the model through :func:`~afotis_casadi.model.plant.euler_torques` at the true state. The
    record's ``U1..U4`` are then the commanded thrust and body moments.

    Returns
    -------
    step : casadi.Function ``(X, t, ref, exo, p_true, p_nom, gains) → (X_next, Y)``
    names : list of the ``Y`` row names
    layout : :class:`LoopLayout` of ``X`` and ``exo``
    """
    check_step(h)
    if integrator not in INTEGRATORS:
        raise ParameterError(f"unknown integrator {integrator!r} (known: {', '.join(INTEGRATORS)})")
    plant.check_moments(moments)
    n_ratio = loop.ratio(h)
    lay = LoopLayout(controller.n_memory, params.motors, loop.sampled(h), loop.delay, loop.noise is not None)
    Tc = h * n_ratio
    nm = controller.n_memory
    X = ca.SX.sym("X", lay.n_x)
    t = ca.SX.sym("t")
    ref_in = ca.SX.sym("ref", 12)
    exo = ca.SX.sym("exo", lay.n_exo)
    p_true = ca.SX.sym("p_true", plant.N_PARAM)
    p_nom = ca.SX.sym("p_nom", plant.N_PARAM)
    gains = ca.SX.sym("gains", len(controller.gain_names))
    switches = {n for n, spec in controller.gain_specs() if spec.switch}
    for name in off:
        if name not in switches:
            raise ParameterError(f"{name!r} is not a switch gain of {controller.name} (switches: "
                                 f"{', '.join(sorted(switches)) or 'none'})")
    g_law = ca.vertcat(*[ca.SX(0.0) if n in off else gains[i] for i, n in enumerate(controller.gain_names)])
    x, mem = X[:plant.N_STATE], X[plant.N_STATE:plant.N_STATE + nm]
    noise = exo[N_EXO + (1 if lay.sampled else 0):] if lay.noise else None
    x_seen = x + noise if lay.noise else x

    ref = (ref_in[0:4], ref_in[4:8], ref_in[8:12])
    cs = controller.step(t, x_seen, ref, mem, p_nom, g_law, Tc, params, moments)
    U, mem_next, signals = cs.U, cs.mem_next, cs.signals
    # the record's errors are the true ones, x − desired (the law's own e is taken from what it measured or
    # estimated); without noise and estimate the law's e is this very expression
    errors = x[0:6] - cs.desired

    extra_next, extra_rec, extra_names = [], [], []
    if lay.sampled:
        # zero-order hold and an n_d-period delay line, advanced only at control instants
        tick = exo[N_EXO]
        hold = X[lay.i_hold:lay.i_hold + 4]
        line = X[lay.i_hold + 4:lay.n_x]
        if lay.delay:
            arriving, line_next = line[-4:], ca.vertcat(U, line[:-4])
        else:
            arriving, line_next = U, line
        U = ca.if_else(tick, arriving, hold)
        mem_next = ca.if_else(tick, mem_next, mem)
        hold_next = ca.vertcat(U, ca.if_else(tick, line_next, line))
    omega = X[lay.i_omega:lay.i_omega + 4] if lay.motors else None
    x_next, omega_next, U_act = vehicle_step(x, U, omega, exo[:N_EXO], p_true, p_nom, h, params, ground,
                                             integrator, smooth, moments)
    if lay.motors:
        extra_next.append(omega_next)
        extra_rec += [U_act, omega]
        extra_names += [f"{n}_act" for n in plant.INPUT_NAMES] + [f"Omega{i}" for i in range(1, 5)]
    if lay.sampled:
        extra_next.append(hold_next)
    Y = ca.vertcat(ref[0], ref[1], ref[2], U, errors, *signals.values(), *extra_rec)
    step = ca.Function("closed_loop_step", [X, t, ref_in, exo, p_true, p_nom, gains],
                       [ca.densify(ca.vertcat(x_next, mem_next, *extra_next)), ca.densify(Y)],
                       ["X", "t", "ref", "exo", "p_true", "p_nom", "gains"], ["X_next", "Y"])
    return step, record_names(controller, signals.keys()) + extra_names, lay
