"""Software in the loop: a generated controller flown on the project's vehicle model, one step at a time.

:func:`closed_loop` calls the controller — the compiled generated C (:class:`~afotis_casadi.codegen.
CompiledController`, through ctypes) or its CasADi twin (:class:`~afotis_casadi.codegen.CasadiController`) —
at each control instant of a :class:`~afotis_casadi.model.loop.LoopSettings` and steps the vehicle
(:func:`~afotis_casadi.sim.step.vehicle_step`: rotor lag, mixer, plant) every plant step in between:

* the controller sees the state plus the loop's sensor noise (the simulator's draw for the same seed);
* it runs every ``n = T_c / h`` plant steps (its own period is ``T_c``); its command waits ``delay`` control
  periods in a delay line, then is held until the next instant (zero-order hold);
* before the first command arrives, the nominal hover command is held (as in the simulator).

This is the loop of :func:`afotis_casadi.sim.step.build_step`, written again around an external controller,
so a compiled C controller flies exactly the case the graph flies (test: the twin through this loop equals
the simulator's run).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import SimulationDiverged
from ..model import plant
from ..model.disturbances import Disturbances
from ..model.loop import IDEAL, LoopSettings
from ..model.params import NOMINAL, QuadParams
from ..sim import step
from . import CompiledController


@dataclasses.dataclass
class Flight:
    """A closed-loop flight of an external controller.

    Attributes
    ----------
    t : plant step times (s), shape (N,).
    states : true plant states at ``t``, (N, 12).
    inputs : the held command ``U`` applied over each step (before the rotors), (N, 4).
    status : the controller's status at each control instant (0 elsewhere), (N,).
    ticks : indices of the control instants.
    memory : the controller memory after each control instant, (len(ticks), n) — only with ``memory=True``.
    h : plant step (s); ``period`` : control period (s).
    """
    t: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    status: np.ndarray
    ticks: np.ndarray
    memory: np.ndarray | None
    h: float
    period: float


def closed_loop(controller, reference, disturbances: Disturbances | None = None, duration=None, h=1e-3,
                params: QuadParams = NOMINAL, ground=False, x0=None, loop: LoopSettings = IDEAL,
                memory=False, moments="euler") -> Flight:
    """Fly ``controller`` on ``reference`` through ``loop`` (module docstring); plant step ``h``.

    Parameters
    ----------
    controller : CompiledController or CasadiController
        The generated controller (its C, or its Python twin).
    reference : Reference
        The path flown.
    disturbances : Disturbances, optional
        What acts on the plant (seeded); default none.
    duration : float, optional
        Seconds (default: the reference's).
    h : float
        The plant step (s); the controller runs every ``loop`` control period.
    params : QuadParams
        The vehicle flown.
    ground : bool
        Ground effect on.
    x0 : array, optional
        The initial plant state (default: the reference's).
    loop : LoopSettings
        Control period, delay and sensor noise.
    memory : bool
        Keep the controller memory of every control step in the result.
    moments : {"euler", "body"}
        What the controller's ``U2..U4`` are (its ``controller.json``'s); body moments act on the model
        through :func:`~afotis_casadi.model.plant.euler_torques`.

    Returns
    -------
    Flight
        Times, states, commands, statuses (and memories).

    Raises
    ------
    SimulationDiverged
        At a state that becomes non-finite or a tilt beyond 90°, naming when and which state.
    """
    disturbances = disturbances or Disturbances()
    duration = reference.duration if duration is None else duration
    n = round(duration / h)
    ratio = loop.ratio(h)
    t = np.arange(n) * h
    exo, drawn = step.exogenous(disturbances, t, params)
    noise = loop.noise.realise(n, h, disturbances.seed) if loop.noise is not None else None
    r, rd, rdd = reference.evaluate(t)
    refs = np.ascontiguousarray(np.column_stack([r, rd, rdd]), dtype=controller.dtype)
    f = step.vehicle_step_function(h, params, ground, moments=moments)
    buf, trigger = f.buffer()
    x = np.array(reference.x0 if x0 is None else x0, dtype=float)
    U = np.zeros(4)
    omega = np.full(4, params.hover_speed() if params.motors else 0.0)
    e_row = np.zeros(exo.shape[1])
    p_true, p_nom = drawn.vector(), params.vector()
    x_next, om_next, U_act = np.zeros(12), np.zeros(4), np.zeros(4)
    for i, a in enumerate((x, U, omega, e_row, p_true, p_nom)):
        buf.set_arg(i, memoryview(a))
    for i, a in enumerate((x_next, om_next, U_act)):
        buf.set_res(i, memoryview(a))
    states, inputs, status = np.zeros((n, 12)), np.zeros((n, 4)), np.zeros(n, dtype=int)
    ticks = np.arange(0, n, ratio)
    mem_rec = np.zeros((ticks.size, len(controller.memory))) if memory else None
    hover = np.array([params.m * params.g, 0.0, 0.0, 0.0])
    line = [hover.copy() for _ in range(loop.delay)]  # commands on their way, oldest last
    held = hover.copy()
    seen = np.zeros(12)
    controller.init()
    if isinstance(controller, CompiledController):
        xc = np.zeros(12, dtype=controller.dtype)
        Uc = np.zeros(4, dtype=controller.dtype)
        ptr = controller._ptr
        xp, Up = xc.ctypes.data_as(ptr), Uc.ctypes.data_as(ptr)
        c_step, cbuf = controller.c_step, controller._buf

        def control(k):
            xc[:] = seen
            return c_step(cbuf, xp, refs[k].ctypes.data_as(ptr), Up), Uc.astype(float)
    else:
        def control(k):
            u, st = controller.step(seen, refs[k])
            return st, u
    i_tick = 0
    for k in range(n):
        states[k] = x
        if k % ratio == 0:
            seen[:] = x if noise is None else x + noise[k]
            status[k], u = control(k)
            if memory:
                mem_rec[i_tick] = controller.memory
            i_tick += 1
            if loop.delay:
                line.insert(0, np.array(u, dtype=float))
                held = line.pop()
            else:
                held = np.array(u, dtype=float)
        U[:] = held
        inputs[k] = U
        e_row[:] = exo[k]
        trigger()
        x[:], omega[:] = x_next, om_next
        bad = ~np.isfinite(x)
        bad[3:5] |= np.abs(x[3:5]) > np.pi / 2
        if bad.any():
            j = int(np.nonzero(bad)[0][0])
            raise SimulationDiverged(t[k] + h, plant.STATE_NAMES[j], x[j])
    return Flight(t, states, inputs, status, ticks, mem_rec, h, h * ratio)
