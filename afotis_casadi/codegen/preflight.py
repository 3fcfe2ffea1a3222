"""Preflight: the generated C flown on its vehicle before anything is written for it.

``afotis codegen`` (every target) generates the controller's host C with the very settings of the request
(gains, ``real``, ``h``, moments, prefix), compiles it, and flies that library in the loop
(:func:`afotis_casadi.codegen.sil.closed_loop`) on the vehicle's own flight case:

* a vehicle with rotor dynamics (the real vehicles): S5 — sensor noise, one control period of delay, wind
  and parametric draws — on seeds 0, 1, 2, with the code's period as the control period;
* the paper's vehicle (no rotor model; its sets are tuned on S1): S1 (seed 0: without sensor noise S1's
  seeds give the same flight);
* and the setpoint cases a flight controller meets, in the same loop (its sensor noise, no wind): ``hover``
  (hold where it starts), ``stop`` (moving at 1 m/s when the setpoint becomes "hold here", the Crazyflie's level-out), a
  ``velocity`` ramp (0.5 m/s for 4 s, then hold) and ``yaw180`` (ψd through 180°, 170° → 190°, as the
  Crazyflie adapter unwraps it).

It refuses (:class:`PreflightError`, one line) on the first of: a divergence; a torque that swings more than
:data:`BOUNDS` ``chattering`` full ranges a second (the flyability bound a shipped set meets on its worst S5
seed); a torque at its
limit more than ``saturation`` of the time; an adaptive gain k̂ at its projection cap at any control instant
(bounded by the cap, not by its law); a hover whose tilt wanders (standard deviation of φ, θ over its last
half above ``hover_tilt_std`` rad: a limit cycle); a setpoint case that sinks more than ``sink`` m below its
start; a yaw case more than ``yaw_error`` rad off its setpoint. ``--no-preflight`` skips it, and the
generated header, README and ``controller.json`` then say so.
"""
from __future__ import annotations

import dataclasses
import math
import tempfile

import casadi as ca
import numpy as np

from .. import codegen
from ..errors import AfotisError, SimulationDiverged
from ..model import references, scenarios
from ..model.disturbances import Disturbances
from ..model.loop import LoopSettings
from ..model.params import NOMINAL
from ..model.references import Reference
from ..sim.metrics import TORQUES, chattering_index, saturation_fraction
from . import sil

#: refusal bounds (module docstring)
BOUNDS = {"chattering": 2.0, "saturation": 0.02, "hover_tilt_std": 0.05, "sink": 0.3, "yaw_error": math.radians(30)}
SEEDS = (0, 1, 2)


class PreflightError(AfotisError):
    """The generated controller failed its preflight."""


@dataclasses.dataclass
class PreflightResult:
    """What the preflight flew and found.

    Attributes
    ----------
    scenario : the flight case (``S5`` or ``S1``); ``period`` : control period (s).
    runs : one dict per flight: ``case``, ``seed``, ``diverged`` (text or ``None``), ``chattering`` (largest
        torque index, /s), ``worst_input``, ``saturation`` (largest torque fraction at its limit),
        ``khat_at_cap`` (fraction of control instants with a k̂ at its cap), ``sink`` (m below the start),
        ``tilt_std`` (hover), ``yaw_error`` (yaw case, rad), ``position_iae`` (Σ x, y, z).
    failures : one line per failed bound, in the order flown.
    """
    scenario: str
    period: float
    runs: list
    failures: list

    @property
    def passed(self) -> bool:
        """True when no flight broke a bound."""
        return not self.failures

    def to_dict(self) -> dict:
        """The record ``controller.json`` keeps: the case, the bounds, every run and the failures."""
        return {"flown": True, "passed": self.passed, "scenario": self.scenario, "period": self.period,
                "bounds": BOUNDS, "runs": self.runs, "failures": self.failures}


def _hold(name, x0, duration=6.0) -> Reference:
    p = [float(v) for v in x0[:3]]
    return Reference(name, duration, lambda t: ca.vertcat(p[0], p[1], p[2], float(x0[5])), np.array(x0, float),
                     ())


def _ramp(name, speed=0.5, t_ramp=4.0, duration=8.0) -> Reference:
    x0 = np.zeros(12)
    x0[2] = 1.0

    def expr(t):
        s = ca.fmin(t, t_ramp) * speed
        return ca.vertcat(s, 0.0, 1.0, 0.0)
    return Reference(name, duration, expr, x0, (t_ramp,))


def _yaw(name, a_deg=170.0, b_deg=190.0, t0=1.0, t1=3.0, duration=6.0) -> Reference:
    a, b = math.radians(a_deg), math.radians(b_deg)
    x0 = np.zeros(12)
    x0[2], x0[5] = 1.0, a

    def expr(t):
        w = ca.fmin(ca.fmax((t - t0) / (t1 - t0), 0.0), 1.0)
        return ca.vertcat(0.0, 0.0, 1.0, a + (b - a) * w)
    return Reference(name, duration, expr, x0, (t0, t1))


def cases():
    """``[(name, reference)]`` of the setpoint cases (module docstring)."""
    hover = np.zeros(12)
    hover[2] = 1.0
    moving = hover.copy()
    moving[6] = 1.0
    return [("hover", _hold("hover", hover)), ("stop", _hold("stop", moving)),
            ("velocity", _ramp("velocity")), ("yaw180", _yaw("yaw180"))]


def flight_case(params):
    """``(scenario name, its Scenario)``: S5 for a vehicle with rotor dynamics, else S1."""
    name = "S5" if params.motors else "S1"
    return name, scenarios.get(name)


def _plant_step(period):
    n = max(1, round(period / 1e-3))
    return period / n


def fly(compiled, controller, params, period, moments="euler") -> PreflightResult:
    """Fly ``compiled`` (a :class:`~afotis_casadi.codegen.CompiledController` or its twin) on the preflight
    cases; ``controller`` is the :class:`~afotis_casadi.control.cascade.CascadeController` it was generated from
    (for the k̂ caps); ``period`` its control period."""
    scen_name, scen = flight_case(params)
    h = _plant_step(period)
    loop = LoopSettings(control_period=period, delay=scen.loop.delay, noise=scen.loop.noise)
    u_max = np.array([params.U1_max, params.lim.U2_max, params.lim.U3_max, params.lim.U4_max])
    layout = getattr(compiled, "meta", {}).get("memory_layout") or controller.memory_layout()
    caps = controller.khat_caps(params)
    offsets, at = {}, 0
    for name, size in layout:
        offsets[name] = (at, size)
        at += size
    seeds = SEEDS if loop.noise is not None else SEEDS[:1]  # without sensor noise S1 is the same on every seed
    flights = [(scen_name, references.builtin(scen.reference), seed, scen.with_seed(seed)) for seed in seeds]
    flights += [(name, ref, 0, Disturbances(seed=0)) for name, ref in cases()]
    runs, failures = [], []
    for case, ref, seed, dist in flights:
        label = f"{case} seed {seed}" if case == scen_name else case
        row = {"case": case, "seed": seed, "diverged": None}
        try:
            fl = sil.closed_loop(compiled, ref, dist, h=h, params=params, ground=scen.ground_effect, loop=loop,
                                 memory=bool(caps), moments=moments)
        except SimulationDiverged as exc:
            row["diverged"] = str(exc)
            runs.append(row)
            failures.append(f"{label}: diverged ({exc})")
            continue
        ci = chattering_index(fl.inputs, h, u_max)[1:]
        sat = saturation_fraction(fl.inputs, u_max)[1:]
        j = int(np.argmax(ci))
        row.update(chattering=float(ci[j]), worst_input=TORQUES[j], saturation=float(sat.max()))
        r_d = ref.evaluate(fl.t)[0]
        e = fl.states[:, 0:3] - r_d[:, 0:3]
        row["position_iae"] = float(np.abs(e).sum() * h)
        row["sink"] = float(max(0.0, ref.x0[2] - fl.states[:, 2].min()))
        at_cap = np.zeros(fl.ticks.size, dtype=bool)
        for loop_name, chans in (("khat_pos", ("x", "y", "z")), ("khat_att", ("phi", "theta", "psi"))):
            if loop_name in offsets and any(c in caps for c in chans):
                i0, size = offsets[loop_name]
                kh = fl.memory[:, i0:i0 + size]
                cap = np.array([caps.get(c, np.inf) for c in chans])
                at_cap |= (kh >= (1 - 1e-6) * cap).any(axis=1)
        row["khat_at_cap"] = float(at_cap.mean())
        if ci[j] > BOUNDS["chattering"]:
            failures.append(f"{label}: {TORQUES[j]} swings through its range {ci[j]:.3g} times a second "
                            f"(bound {BOUNDS['chattering']:g} /s)")
        if sat.max() > BOUNDS["saturation"]:
            failures.append(f"{label}: {TORQUES[int(np.argmax(sat))]} is at its limit {100 * sat.max():.3g} % of "
                            f"the time (bound {100 * BOUNDS['saturation']:g} %)")
        if row["khat_at_cap"] > 0:
            failures.append(f"{label}: an adaptive gain k̂ is at its projection cap "
                            f"{100 * row['khat_at_cap']:.3g} % of the time (bounded by the cap, not its law)")
        if case == "hover":
            half = fl.states[fl.t.size // 2:, 3:5]
            row["tilt_std"] = float(half.std(axis=0).max())
            if row["tilt_std"] > BOUNDS["hover_tilt_std"]:
                failures.append(f"hover: the tilt wanders (σ {row['tilt_std']:.3g} rad over its last half, bound "
                                f"{BOUNDS['hover_tilt_std']:g} rad): a limit cycle")
        if case != scen_name and row["sink"] > BOUNDS["sink"]:  # the setpoint cases hold their altitude
            failures.append(f"{case}: sinks {row['sink']:.3g} m below its start (bound {BOUNDS['sink']:g} m)")
        if case == "yaw180":
            row["yaw_error"] = float(np.abs(fl.states[:, 5] - r_d[:, 3]).max())
            if row["yaw_error"] > BOUNDS["yaw_error"]:
                failures.append(f"yaw180: {math.degrees(row['yaw_error']):.3g}° off its setpoint (bound "
                                f"{math.degrees(BOUNDS['yaw_error']):g}°)")
        runs.append(row)
    return PreflightResult(scen_name, period, runs, failures)


def preflight(controller, gains=None, real="double", h=1e-3, params=None, moments="euler", prefix="afotis_",
              progress=None, tunable=None, log=None) -> PreflightResult:
    """Generate the host C of the request in a private temporary folder, compile it and :func:`fly` it.

    Parameters
    ----------
    controller : CascadeController
        The controller ``afotis codegen`` is asked to generate.
    gains, real, h, params, moments, prefix, tunable, log
        As for :func:`afotis_casadi.codegen.generate.generate` (``params``: default the paper's vehicle): the
        code flown is the code written, runtime gains and log included.
    progress : callable, optional
        ``progress(text)`` at each stage (compiling, flying).

    Returns
    -------
    PreflightResult
        The flights, the bounds and the failures (``passed`` when there are none).
    """
    params = params or NOMINAL
    with tempfile.TemporaryDirectory(prefix="afotis-preflight-") as tmp:
        if progress:
            progress("compiling the generated C")
        folder = codegen.generate(controller, f"{tmp}/c", gains=gains, real=real, h=h, params=params,
                                  moments=moments, prefix=prefix, tunable=tunable, log=log)
        compiled = codegen.CompiledController(folder)
        if progress:
            progress("flying it")
        return fly(compiled, controller, params, h, moments)


def refusal(result: PreflightResult, retune: str | None = None) -> str:
    """The one-line refusal of a failed preflight; ``retune``, the command that tunes the loop this code
    flies, is named when given."""
    more = f" (and {len(result.failures) - 1} more)" if len(result.failures) > 1 else ""
    how = f"`{retune}` tunes the loop this code flies; " if retune else ""
    return (f"preflight failed on {result.scenario}: {result.failures[0]}{more}; nothing written "
            f"({how}--no-preflight generates anyway)")
