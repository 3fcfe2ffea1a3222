"""The cascade (derivations/01): a position and an attitude design flown as one controller.

A :class:`Design` is a declaration — surface + reaching law (+ adaptation) — applied to every channel of a
loop with common gains. A :class:`CascadeController` pairs a position design and an attitude design; the
derivation engine (:mod:`afotis_casadi.design.derive`) turns each into a law. The cascade itself (derivations/01):

1. position loop: virtual controls ``u = (ux, uy, uz)`` for ``q̈ = f + u``, ``f = −(K/m) q̇``;
2. ``U1 = m√(ux² + uy² + max(uz + g, g_floor)²)``, ``φd = asin(clip(m(ux sψd − uy cψd)/U1, ±sin φmax))``,
   ``θd = atan2(ux cψd + uy sψd, max(uz + g, g_floor))`` clipped to ``±θmax`` — two deviations from the
   letter of derivations/01, both documented in ``derivations/01``: the floor applies to U1 too (unfloored, a demand
   beyond free fall gives upward thrust), and ``(ux, uy)`` is first scaled so the thrust tilt stays within
   ``θmax`` (vertical priority; clipping the tilt after forming U1 turns a large horizontal demand into a
   climb);
3. a second-order command filter (ω_n = 40 rad/s, ζ = 1) gives ``φd, φ̇d, φ̈d, θd, θ̇d, θ̈d``;
4. attitude loop: ``η̈ = f_η + U/I`` with the gyroscopic term evaluated at the previous step's ``Ω̄r``
   (the current one depends on the torques being solved for — a one-step delay, documented choice);
5. the allocation (:mod:`~afotis_casadi.model.allocation`): the rotors' thrust range with priority roll/pitch,
   thrust, yaw (box limits for an ideal actuator), and anti-windup (:mod:`~afotis_casadi.control.windup`): the
   integrating states hold while their channel's demand is cut.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from ..design.declaration import Binding, Design
from ..design.gains import POSITIVE, GainSpec
from ..design.sensing import ESTIMATE_STATES, OBSERVER_STATES, MeasurementFilter, check_cutoff
from ..design.surfaces import is_off
from ..errors import ParameterError
from ..model import allocation, plant
from ..model.names import ATTITUDE, CHANNELS, LOOP_SUFFIX, POSITION  # noqa: F401 (re-exported)
from ..model.params import QuadParams
from .shaping import yaw_reference
from .windup import hold_integrators

#: attitude gains that may differ on the yaw channel: the ψ channel uses ``<name>_att · <name>_yaw``, a ratio
#: (default 1: the law of derivations/03–06 with one gain per loop). Yaw's authority ``U4_max/Iz`` is a fraction of
#: roll's and pitch's on every vehicle (0.2 on the paper's, 0.03 with the Crazyflie firmware's torque constant),
#: so one set of attitude gains is either too hard on yaw under sensor noise or too soft on roll and pitch.
#: Operator orders and exponents stay shared (the realised operators are built once per loop). Fixed settings
#: (``tunable=False``): a tuner moves them only when asked.
YAW_GAINS = ("lam", "lam1", "lam2", "k", "ks", "eps", "gamma_a", "dead_zone", "leakage")
#: position gains that may differ on the vertical channel: z uses ``<name>_pos · <name>_z``, a ratio (default 1).
#: The vertical channel's authority (``U1_max/m − g``) is not the horizontal one's (``g tan θmax``), and the
#: horizontal channels are what reaches the torques: a take-off wants a stiff z, a noisy velocity a soft x, y.
#: ``emax_z = 0`` leaves the vertical error unsaturated.
VERTICAL_GAINS = YAW_GAINS + ("emax",)
#: the channel ratios: suffix → (loop, the channel's index in the loop, the gains that may have one, its name,
#: its symbol)
CHANNEL_RATIOS = {"yaw": ("attitude", 2, YAW_GAINS, "yaw", "ψ"), "z": ("position", 2, VERTICAL_GAINS, "vertical", "z")}
G_FLOOR = 0.1  # m/s², floor of uz + g in θd (derivations/01)


class ControllerStep(NamedTuple):
    """:meth:`CascadeController.step`: one controller step as SX (a tuple in this order)."""
    U: Any          #: ``[U1, U2, U3, U4]`` after the actuator limits
    mem_next: Any   #: the next controller memory (:meth:`CascadeController.memory_layout`)
    errors: Any     #: the six tracking errors
    signals: dict   #: recorded signal name → SX
    desired: Any = None  #: the positions and angles the errors are taken from (``x_d, y_d, z_d, φ_f, θ_f, ψ_d``)


@dataclasses.dataclass
class CascadeController:
    """A cascade of a position design and an attitude design with common gains per loop.

    Attributes
    ----------
    name : registry name (``smc``, ``smc-sat``, …).
    position, attitude : :class:`Design` of each loop.
    defaults : default gains by full name (``lam_pos``, ``k_att``, …).
    filter_wn, filter_zeta : command-filter natural frequency and damping (derivations/01).
    sensing : low-pass filter of the measured velocities and rates and complementary filter of the positions and
        angles (:mod:`afotis_casadi.design.sensing`), with the per-loop cutoffs ``fc_pos``, ``fc_att`` and
        crossovers ``fe_pos``, ``fe_att`` (0 = off); ``None`` = no filter in the graph.
    """
    name: str
    position: Design
    attitude: Design
    defaults: dict
    filter_wn: float = 40.0
    filter_zeta: float = 1.0
    description: str = ""
    provenance: dict = dataclasses.field(default_factory=dict)
    sensing: MeasurementFilter | None = None

    # -- gains ------------------------------------------------------------------------------------
    def gain_specs(self):
        """``[(full name, GainSpec)]`` in gain-vector order."""
        out = []
        for loop, design in (("position", self.position), ("attitude", self.attitude)):
            out += [(f"{g.name}_{LOOP_SUFFIX[loop]}", g) for g in design.gain_specs()]
        if self.sensing is not None:
            out += [(f"{g.name}_{sfx}", g) for g in self.sensing.gains for sfx in LOOP_SUFFIX.values()]
        out.append(("wn_cmd", GainSpec("wn_cmd", **POSITIVE, tunable=False, default=self.filter_wn,
                                       doc="command filter's natural frequency ω_n (rad/s), derivations/01")))
        out.append(("ff_cmd", GainSpec("ff_cmd", lower=0.0, upper=1.0, closed_lower=True, closed_upper=True,
                                       tunable=False,
                                       default=1.0, doc="share κ of the command filter's φ̈d, θ̈d fed forward "
                                                        "(1: derivations/01; below 1 keeps its ω_n² off the noise)")))
        out.append(("antiwindup", GainSpec("antiwindup", lower=0.0, upper=1.0, closed_lower=True, closed_upper=True,
                                           tunable=False, switch=True, default=1.0,
                                           doc="1: the integrators (fractional and terminal integrals, k̂) hold "
                                               "while their channel's demand is cut (control.windup); 0: off")))
        out.append(("vertical_priority", GainSpec("vertical_priority", lower=0.0, upper=1.0, closed_lower=True,
                                                  closed_upper=True, tunable=False, switch=True, default=1.0,
                                                  doc="1: the horizontal demand is cut to the thrust left once "
                                                      "the vertical one is met (U1_max); 0: the tilt cap only")))
        out.append(("yaw_shaper", GainSpec("yaw_shaper", lower=0.0, upper=1.0, closed_lower=True, closed_upper=True,
                                           tunable=False, switch=True, default=0.7,
                                           doc="share κ of the yaw authority U4_max/I_z the yaw command shaper "
                                               "plans a jump of ψ_d with (control/shaping.py); 0: off")))
        out.append(("ff_body", GainSpec("ff_body", lower=0.0, upper=1.0, closed_lower=True, closed_upper=True,
                                        tunable=False, default=1.0,
                                        doc="share κ of the roll and pitch motion's coupling the body-moment map "
                                            "feeds into the yaw moment (1: the exact map; 0: yaw de-prioritised, "
                                            "τ_z from the yaw law alone; body moments only)")))
        # ratios, fixed settings unless asked (tune --tune NAME_yaw,...); 1 = the loop's value
        for sfx, (loop, _, allowed, label, symbol) in CHANNEL_RATIOS.items():
            lsfx = LOOP_SUFFIX[loop]
            out += [(f"{g.name}_{sfx}", GainSpec(f"{g.name}_{sfx}", lower=0.0,
                                                 closed_lower=g.closed_lower or g.name == "emax", tunable=False,
                                                 default=1.0, doc=f"ratio of the {label} channel's {g.name} to "
                                                                  f"{g.name}_{lsfx} ({symbol} uses {g.name}_{lsfx} · "
                                                                  f"{g.name}_{sfx})"))
                    for g in self._design(loop).gain_specs() if g.name in allowed]
        return out

    @property
    def gain_names(self):
        """The gains' names in the order of :meth:`gain_vector` (position, attitude, loop settings)."""
        return tuple(n for n, _ in self.gain_specs())

    def _design(self, loop):
        return self.position if loop == "position" else self.attitude

    def ratio_names(self, sfx):
        """The gain ratios ``<name>_<sfx>`` of one channel (:data:`CHANNEL_RATIOS`: ``yaw``, ``z``)."""
        loop, _, allowed, _, _ = CHANNEL_RATIOS[sfx]
        return tuple(f"{g.name}_{sfx}" for g in self._design(loop).gain_specs() if g.name in allowed)

    @property
    def yaw_gain_names(self):
        """The yaw channel's gain ratios (``<name>_yaw``, :data:`YAW_GAINS`)."""
        return self.ratio_names("yaw")

    def switches_off(self, overrides=None) -> tuple:
        """The switch gains (:class:`~afotis_casadi.design.gains.GainSpec` ``switch``) that are 0 in the set
        ``overrides`` updates: features a graph built for that set may leave out."""
        g = self.gains(overrides)
        return tuple(n for n, spec in self.gain_specs() if spec.switch and g[n] == 0)

    def gains(self, overrides=None) -> dict:
        """Validated gains: the defaults updated by ``overrides`` (unknown names are an error)."""
        overrides = dict(overrides or {})
        unknown = sorted(set(overrides) - set(self.gain_names))
        if unknown:
            raise ParameterError(f"controller {self.name} has no gain {unknown[0]!r} "
                                 f"(gains: {', '.join(self.gain_names)})")
        values = {**self.defaults, **overrides}
        missing = [n for n, spec in self.gain_specs() if n not in values and spec.default is None]
        if missing:
            raise ParameterError(f"controller {self.name} has no value for gain {missing[0]!r} (its defaults "
                                 f"must name every gain without a default of its own)")
        return {n: spec.check(values.get(n, spec.default), n) for n, spec in self.gain_specs()}

    def gain_vector(self, overrides=None, period=None) -> np.ndarray:
        """The gain vector; with the control ``period`` (s), also refuses filter cutoffs at or above its
        Nyquist frequency. A disturbance compensation without its observer (``dc_* > 0``, ``fo_* = 0``: no
        estimate to compensate) is refused too."""
        g = self.gains(overrides)
        if self.sensing is not None:
            for sfx in LOOP_SUFFIX.values():
                if g[f"dc_{sfx}"] > 0 and g[f"fo_{sfx}"] == 0:
                    raise ParameterError(f"dc_{sfx} = {g[f'dc_{sfx}']:g} compensates the observer's disturbance "
                                         f"estimate, but fo_{sfx} = 0 (the observer is off): set fo_{sfx} > 0")
                if period is not None:
                    for n in ("fc", "fe", "fo"):
                        check_cutoff(f"{n}_{sfx}", g[f"{n}_{sfx}"], period)
        return np.array([g[n] for n in self.gain_names])

    # -- memory -----------------------------------------------------------------------------------
    def memory_layout(self):
        """``[(name, size)]`` of the controller memory, in state-vector order."""
        layout = [("cmd_filter", 4), ("omega_r", 1), ("yaw_shaper", 4)]
        if self.sensing is not None:
            layout += [("sensing", 2 * self.sensing.n_state(3)), ("estimate", ESTIMATE_STATES),
                       ("observer", 2 * OBSERVER_STATES)]
        for loop, design in (("position", self.position), ("attitude", self.attitude)):
            layout += [(f"{name}_{LOOP_SUFFIX[loop]}", size) for name, size, _ in design.memory(3)]
        return layout

    @property
    def n_memory(self):
        """The number of reals of the controller memory (:meth:`memory_layout`)."""
        return sum(size for _, size in self.memory_layout())

    def initial_memory(self) -> np.ndarray:
        """The controller memory at the start of a flight, in :meth:`memory_layout` order (zeros but for
        the designs' own initial values, e.g. k̂ = k0)."""
        parts = [np.zeros(4), np.zeros(1), np.zeros(4)]
        if self.sensing is not None:
            parts += [np.zeros(2 * self.sensing.n_state(3)), np.zeros(ESTIMATE_STATES), np.zeros(2 * OBSERVER_STATES)]
        for design in (self.position, self.attitude):
            parts += [np.broadcast_to(np.asarray(init, float), (size,)) for _, size, init in design.memory(3)]
        return np.concatenate(parts)

    def _loop_memory(self, split, loop):
        suffix = "_" + LOOP_SUFFIX[loop]
        return {n[:-len(suffix)]: v for n, v in split.items() if n.endswith(suffix)}

    def _split_memory(self, mem):
        out, i = {}, 0
        for name, size in self.memory_layout():
            out[name] = mem[i:i + size]
            i += size
        return out

    # -- the law ----------------------------------------------------------------------------------
    @staticmethod
    def channel_authority(q, lim):
        """The largest acceleration the actuators give each channel — ``g tan θmax`` (x, y),
        ``U1_max/m − g`` (z), ``U_j,max/I_j`` (φ, θ, ψ) — the bound of an adaptive gain ``k_max="limits"``.
        ``q`` maps parameter symbols to values (numbers or SX); returns (position 3, attitude 3)."""
        tilt_acc = q["g"] * math.tan(lim.tilt_max)
        pos = ca.vertcat(tilt_acc, tilt_acc, lim.U1_max / q["m"] - q["g"])
        att = ca.vertcat(lim.U2_max / q["Ix"], lim.U3_max / q["Iy"], lim.U4_max / q["Iz"])
        return pos, att

    def khat_caps(self, params: QuadParams) -> dict:
        """``{channel: k̂_max}`` of the adaptive channels whose bound is ``"limits"`` (numbers)."""
        q = {n: getattr(params, n) for n in ("g", "m", "Ix", "Iy", "Iz")}
        pos, att = (np.asarray(ca.DM(v)).ravel() for v in self.channel_authority(q, params.lim))
        out = {}
        for design, chans, caps in ((self.position, POSITION, pos), (self.attitude, ATTITUDE, att)):
            if design.adaptation is not None:
                km = design.adaptation.k_max
                if km == "limits":
                    out.update({c: float(v) for c, v in zip(chans, caps)})
                elif km is not None:
                    out.update({c: float(km) for c in chans})
        return out

    def step(self, t, x, ref, mem, p_nom, gains, h, params: QuadParams, moments="euler"):
        """One controller step as SX expressions.

        Parameters
        ----------
        t, x : time and plant state.
        ref : ``(r, ṙ, r̈)`` of ``[x_d, y_d, z_d, ψ_d]``.
        mem : controller memory (:meth:`memory_layout`).
        p_nom : nominal parameter vector (symbolic) the controller believes in.
        gains : gain vector (symbolic), :attr:`gain_names` order.
        h : step period (s).
        params : supplies the actuator limits and the rotors (numbers fixed at build time).
        moments : ``"euler"``: ``U2..U4`` are the model's Euler-axis torques; ``"body"``: the body moments a rigid
            airframe needs (:func:`~afotis_casadi.model.plant.body_moments`), what a generated controller for a real
            vehicle sends.
            Either way the demand goes through the allocation (:func:`~afotis_casadi.model.allocation.allocate`)
            and the integrators see what it delivers (:mod:`~afotis_casadi.control.windup`).

        Returns
        -------
        ControllerStep
            ``(U, mem_next, errors (6), signals (dict name → SX))``
        """
        mem = ca.SX(mem)
        if not mem.is_valid_input():  # numbers or expressions: anti-windup's Jacobians need the memory as symbols
            sym = ca.SX.sym("mem", mem.numel())
            out = self.step(t, x, ref, sym, p_nom, gains, h, params, moments)
            exprs = ca.substitute([out.U, out.mem_next, out.errors, out.desired, *out.signals.values()], [sym], [mem])
            return ControllerStep(exprs[0], exprs[1], exprs[2], dict(zip(out.signals, exprs[4:])), exprs[3])
        q = plant.unpack(p_nom)
        x_measured = x  # the body-moment map takes the state as measured (below, x becomes the estimate)
        k = {n: gains[i] for i, n in enumerate(self.gain_names)}
        # the measurement settings carry the loop suffixes too, but belong to the cascade, not to a loop's law
        cascade = {f"{g.name}_{sfx}" for g in MeasurementFilter.gains for sfx in LOOP_SUFFIX.values()}
        kp = {n[:-4]: v for n, v in k.items() if n.endswith("_pos") and n not in cascade}
        ka = {n[:-4]: v for n, v in k.items() if n.endswith("_att") and n not in cascade}
        # a gain with a channel ratio becomes one value per channel (the laws act elementwise)
        for sfx, (loop, i, *_) in CHANNEL_RATIOS.items():
            loop_gains = ka if loop == "attitude" else kp
            for n in self.ratio_names(sfx):
                g = loop_gains[n[:-len(sfx) - 1]]
                loop_gains[n[:-len(sfx) - 1]] = ca.vertcat(*[g * k[n] if j == i else g for j in range(3)])
        m = self._split_memory(mem)
        r, rd, rdd = ref
        sensing_next = []
        known_p = known_a = 0  # the observer's disturbance estimates the law takes as known drift (dc_*)
        if self.sensing is not None:
            # the surfaces see filtered velocities and rates (a flight controller never uses them raw) and
            # positions and angles fused with the raw rates (its estimator)
            ns, no = self.sensing.n_state(3), OBSERVER_STATES
            zs, ze, zo = m["sensing"], m["estimate"], m["observer"]
            # the observer first (it corrects its prediction with the raw measurement), then the low-pass
            vel_o, d_vel = self.sensing.observe(zo[:no], ze[6], x[6:9], k["fo_pos"], h)
            rates_o, d_rates = self.sensing.observe(zo[no:], ze[6], x[9:12], k["fo_att"], h)
            vel, z_vel = self.sensing.step(zs[:ns], vel_o, k["fc_pos"], h)
            rates, z_rates = self.sensing.step(zs[ns:], rates_o, k["fc_att"], h)
            pos, z_pos = self.sensing.estimate(ze[0:3], ze[6], x[0:3], x[6:9], k["fe_pos"], h)
            ang, z_ang = self.sensing.estimate(ze[3:6], ze[6], x[3:6], x[9:12], k["fe_att"], h)
            x_obs = ca.vertcat(pos, ang, vel_o, rates_o)  # the state the observer predicts from
            known_p, known_a = k["dc_pos"] * d_vel, k["dc_att"] * d_rates
            x = ca.vertcat(pos, ang, vel, rates)
            sensing_next = [z_vel, z_rates, z_pos, z_ang, ca.SX(1.0)]  # (the started flag)

        # position loop (derivations/01 step 1)
        drag = ca.vertcat(q["K1"], q["K2"], q["K3"]) / q["m"]
        lim = params.lim
        khat_max_p, khat_max_a = self.channel_authority(q, lim)
        bind_p = Binding(e=x[0:3] - r[0:3], edot=x[6:9] - rd[0:3], t=t, f=-drag * x[6:9] + known_p, g=ca.SX.ones(3),
                         qdd_d=rdd[0:3], names=POSITION, khat_max=khat_max_p)
        u_p, mem_p, sig_p = self.position.law(bind_p, kp, self._loop_memory(m, "position"), h)
        ux, uy, uz = u_p[0], u_p[1], u_p[2]

        # virtual controls → thrust and commanded tilt (derivations/01 step 2)
        psi_raw = r[3]
        # the yaw reference the law tracks: the planner's, or shaped to the yaw authority (control/shaping.py)
        if is_off(k["yaw_shaper"]):
            psi_d, dpsi_d, ddpsi_d, shaper_next = psi_raw, rd[3], rdd[3], m["yaw_shaper"]
        else:
            # (a share of 0 given at run time passes the planner's reference through: fhan needs r > 0)
            on = k["yaw_shaper"] > 0
            authority = ca.fmax(k["yaw_shaper"], 1e-6) * lim.U4_max / q["Iz"]
            # rotors much slower than the loop (τ ≥ 10 h) are planned for; faster ones are the ideal actuator
            lag = params.tau_m if params.tau_m is not None and params.tau_m >= 10 * h else 0.0
            # started at the vehicle's heading: a setpoint away from it at the first step is shaped too
            shaped = yaw_reference(m["yaw_shaper"], psi_raw, rd[3], rdd[3], authority, h, lag, (x[5], x[11]))
            psi_d, dpsi_d, ddpsi_d = (ca.if_else(on, v, raw) for v, raw in zip(shaped[:3], (psi_raw, rd[3], rdd[3])))
            shaper_next = shaped[3]
        # uz + g is floored in U1 as in θd (a demand beyond free fall must not become upward thrust), and
        # the horizontal demand is scaled to what the tilt limit allows before U1 is formed (vertical
        # priority): clipping the tilt after U1 turns a large horizontal demand into a climb
        uzg = ca.fmax(uz + q["g"], G_FLOOR)
        uh = ca.sqrt(ux ** 2 + uy ** 2 + 1e-12)
        # the tilt cap, and the thrust the rotors have left once the vertical demand is met (vertical priority:
        # a horizontal demand beyond it would saturate the thrust and cost height)
        tilt_room = uzg * math.tan(lim.tilt_max)
        if not is_off(k["vertical_priority"]):
            a_max = lim.U1_max / q["m"]
            # (floored at 1e-12 m²/s⁴ inside the root: at 0 its slope is infinite and the NLP's gradient NaN)
            room = ca.sqrt(ca.fmax(a_max ** 2 - uzg ** 2, 1e-12)) + (1 - k["vertical_priority"]) * 1e300
            tilt_room = ca.fmin(tilt_room, room)
        scale_h = ca.fmin(1, tilt_room / uh)
        ux, uy = ux * scale_h, uy * scale_h
        U1_raw = q["m"] * ca.sqrt(ux ** 2 + uy ** 2 + uzg ** 2)
        sin_max = math.sin(lim.tilt_max)
        ratio = q["m"] * (ux * ca.sin(psi_d) - uy * ca.cos(psi_d)) / U1_raw
        phi_d = ca.asin(ca.fmin(ca.fmax(ratio, -sin_max), sin_max))
        theta_d = ca.atan2(ux * ca.cos(psi_d) + uy * ca.sin(psi_d), uzg)
        theta_d = ca.fmin(ca.fmax(theta_d, -lim.tilt_max), lim.tilt_max)

        # command filter (derivations/01 step 3), explicit Euler like the plant
        cf = m["cmd_filter"]
        wn, zeta = k["wn_cmd"], self.filter_zeta
        cmd = ca.vertcat(phi_d, theta_d)
        pos_f, vel_f = ca.vertcat(cf[0], cf[2]), ca.vertcat(cf[1], cf[3])
        acc_f = wn ** 2 * (cmd - pos_f) - 2 * zeta * wn * vel_f
        pos_n, vel_n = pos_f + h * vel_f, vel_f + h * acc_f
        cf_next = ca.vertcat(pos_n[0], vel_n[0], pos_n[1], vel_n[1])

        # attitude loop (derivations/01 step 4)
        eta_d = ca.vertcat(pos_f, psi_d)
        deta_d = ca.vertcat(vel_f, dpsi_d)
        ddeta_d = ca.vertcat(k["ff_cmd"] * acc_f, ddpsi_d)
        inertia = ca.vertcat(q["Ix"], q["Iy"], q["Iz"])
        bind_a = Binding(e=x[3:6] - eta_d, edot=x[9:12] - deta_d, t=t,
                         f=plant.rotational_drift(x, p_nom, m["omega_r"][0]) + known_a, g=1 / inertia, qdd_d=ddeta_d,
                         names=ATTITUDE, khat_max=khat_max_a)
        u_a, mem_a, sig_a = self.attitude.law(bind_a, ka, self._loop_memory(m, "attitude"), h)

        # the actuators (derivations/01, "Allocation"): the demand in the moments sent, within the vehicle's
        # limits per axis, then allocated to the rotors with priority
        demand = ca.vertcat(U1_raw, u_a)
        within = allocation.box(demand, params).wrench
        sent = within if moments == "euler" else plant.body_moments(x_measured, within, p_nom, k["ff_body"])
        alloc = allocation.allocate(allocation.box(sent, params).wrench, params)
        U = alloc.wrench
        # the demand not delivered (0 where the rotors give what was asked); in body moments the cut after the
        # map is taken about the body axes, the Euler axes' to first order near level flight
        cut = demand - within + (sent - U)
        if not is_off(k["antiwindup"]):
            # the position loop's delivered acceleration (the thrust's share of its demand along the commanded
            # direction) and the attitude loop's delivered moments: the integrators see them
            # (the vertical one compared as uz + g: exactly 0 when nothing is cut, where uz − (uz + g − g) is not)
            rho = U[0] / U1_raw
            cut_p = ca.vertcat(u_p[0] - rho * ux, u_p[1] - rho * uy, (u_p[2] + q["g"]) - rho * uzg)
            on = k["antiwindup"]
            mem_p, held_p = hold_integrators(u_p, self._loop_memory(m, "position"), mem_p,
                                             self.position.integrating(3), on * cut_p, sig_p["s"])
            mem_a, held_a = hold_integrators(u_a, self._loop_memory(m, "attitude"), mem_a,
                                             self.attitude.integrating(3), on * cut[1:4], sig_a["s"])
            held = {"held_pos": held_p, "held_att": held_a}
        else:  # the same record either way (a switch built off flies the same numbers and columns)
            held = {"held_pos": ca.SX(0), "held_att": ca.SX(0)}
        U_euler = ca.vertcat(U[0], within[1:4] - (sent - U)[1:4])  # what the observer predicts from
        # Ω_r only feeds the gyroscopic term Jr Ω_r: a vehicle modelled without rotor inertia does not need it
        omega_r = ca.SX(0.0) if params.Jr == 0 else plant.inverse_mixing(U_euler, p_nom, params.config)[1]

        if self.sensing is not None:
            # the model's accelerations under the command sent now (derivations/01, no ground effect, Ω_r of this
            # command): what the observer predicts the rates from
            acc = plant.dynamics(x_obs, U_euler, ca.SX.zeros(6), p_nom, omega_r=omega_r)[6:12]
            # the horizontal acceleration from the tilt and the vertical one the observer believes
            # (a_h = (dir_h/dir_z)(a_z + g + d̂_z)): a wrong mass or thrust constant, which d̂_z takes up in
            # hover, then does not scale the horizontal prediction (with U1/m it did: −29 % mass drove a roll
            # limit cycle at 6 /s on S2)
            direction = plant.translational_direction(x_obs[3], x_obs[4], x_obs[5])
            vert = direction[2] * U[0] / q["m"] + d_vel[2]
            acc_h = direction[0:2] / ca.fmax(direction[2], 0.1) * vert - drag[0:2] * vel_o[0:2]
            acc = ca.vertcat(acc_h, acc[2:6])
            sensing_next += [self.sensing.predict(vel_o, d_vel, acc[0:3], k["fo_pos"], h),
                             self.sensing.predict(rates_o, d_rates, acc[3:6], k["fo_att"], h)]
        mem_next = [cf_next, omega_r, shaper_next] + sensing_next
        for design, upd in ((self.position, mem_p), (self.attitude, mem_a)):
            mem_next += [upd[name] for name, _, _ in design.memory(3)]
        mem_next = ca.vertcat(*mem_next)
        errors = ca.vertcat(bind_p.e, bind_a.e)
        signals = {}
        for ch, sig in ((POSITION, sig_p), (ATTITUDE, sig_a)):
            for key, val in sig.items():
                for i, c in enumerate(ch):
                    signals[f"{key}_{c}"] = val[i]
        signals.update({"u_x": ux, "u_y": uy, "u_z": uz, "phi_cmd": phi_d, "theta_cmd": theta_d,
                        "phi_ref": pos_f[0], "theta_ref": pos_f[1], "psi_ref": psi_d, "U1_raw": U1_raw})
        if alloc.thrusts is not None:
            signals.update({f"f{i + 1}": alloc.thrusts[i] for i in range(4)})
        signals["at_limit"] = ca.sum1(ca.densify(ca.SX(alloc.at_limit)))  # rotors (or axes) at a bound
        signals.update(held)  # integrator entries anti-windup held this step, per loop
        # the record's yaw error is to the planner's ψ_d: a shaper's lag is counted
        return ControllerStep(U, mem_next, errors, signals, ca.vertcat(r[0:3], pos_f, psi_raw))
