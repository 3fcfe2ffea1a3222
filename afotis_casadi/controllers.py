"""Cascade controllers built from declarations (SPEC §2, §4).

A :class:`Design` is a declaration — surface + reaching law (+ adaptation) — applied to every channel of a
loop with common gains. A :class:`CascadeController` pairs a position design and an attitude design; the
derivation engine (:mod:`afotis_casadi.derive`) turns each into a law. The cascade itself (SPEC §2):

1. position loop: virtual controls ``u = (ux, uy, uz)`` for ``q̈ = f + u``, ``f = −(K/m) q̇``;
2. ``U1 = m√(ux² + uy² + max(uz + g, g_floor)²)``, ``φd = asin(clip(m(ux sψd − uy cψd)/U1, ±sin φmax))``,
   ``θd = atan2(ux cψd + uy sψd, max(uz + g, g_floor))`` clipped to ``±θmax`` — two deviations from the
   letter of SPEC §2, both documented in ``derivations/01``: the floor applies to U1 too (unfloored, a demand
   beyond free fall gives upward thrust), and ``(ux, uy)`` is first scaled so the thrust tilt stays within
   ``θmax`` (vertical priority; clipping the tilt after forming U1 turns a large horizontal demand into a
   climb);
3. a second-order command filter (ω_n = 40 rad/s, ζ = 1) gives ``φd, φ̇d, φ̈d, θd, θ̇d, θ̈d``;
4. attitude loop: ``η̈ = f_η + U/I`` with the gyroscopic term evaluated at the previous step's ``Ω̄r``
   (the current one depends on the torques being solved for — a one-step delay, documented choice);
5. actuator limits of SPEC §1 applied to ``U1..U4``.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from . import designs, plant
from .adaptation import AdaptiveGain
from .channel import ChannelContext
from .derive import derive
from .errors import ParameterError
from .fractional import OperatorSettings
from .gains import POSITIVE, GainSpec
from .names import ATTITUDE, CHANNELS, LOOP_SUFFIX, POSITION  # noqa: F401 (re-exported)
from .params import QuadParams
from .reaching import ReachingLaw
from .sensing import MeasurementFilter, check_cutoff
from .surfaces import FractionalGlobalSurface, FractionalTerminalIntegralSurface, LinearSurface, Surface

#: attitude gains that may differ on the yaw channel: the ψ channel uses ``<name>_att · <name>_yaw``, a ratio
#: (default 1: the law of SPEC §4 with one gain per loop). Yaw's authority ``U4_max/Iz`` is a fraction of
#: roll's and pitch's on every vehicle (0.2 on the paper's, 0.03 with the Crazyflie firmware's torque constant),
#: so one set of attitude gains is either too hard on yaw under sensor noise or too soft on roll and pitch.
#: Operator orders and exponents stay shared (the realised operators are built once per loop). Fixed settings
#: (``tunable=False``): a tuner moves them only when asked.
YAW_GAINS = ("lam", "lam1", "lam2", "k", "ks", "eps", "gamma_a", "dead_zone", "leakage")
G_FLOOR = 0.1  # m/s², floor of uz + g in θd (SPEC §2)


class SymbolicLaw(NamedTuple):
    """:meth:`Design.symbolic_law`: the derived law in its own symbolic context (a tuple in this order)."""
    law: Any        #: :class:`~afotis_casadi.derive.DerivedLaw` (``u``, ``s``, ``sdot``, …)
    ctx: Any        #: the :class:`~afotis_casadi.channel.ChannelContext` of its symbols
    memory: dict    #: memory name → SX symbol
    updates: dict   #: memory name → its next value
    signals: dict   #: recorded signal name → SX (``s``, operator outputs, ``khat``)


class LawTerms(NamedTuple):
    """:meth:`Design.law`: the law with the cascade's expressions bound (a tuple in this order)."""
    u: Any          #: the control, one entry per channel
    updates: dict   #: memory name → next value
    signals: dict   #: signal name → expression


@dataclasses.dataclass(frozen=True)
class Binding:
    """What the cascade binds to a design's symbols, per channel of a loop: errors ``e``, ``edot``, time
    ``t``, the drift ``f`` and input gain ``g`` of ``ë = f + g u − q̈_d``, the reference acceleration
    ``qdd_d``, the loop's channel ``names`` and the adaptation cap ``khat_max`` (``None``: uncapped)."""
    e: Any
    edot: Any
    t: Any
    f: Any
    g: Any
    qdd_d: Any
    names: tuple
    khat_max: Any = None

    @classmethod
    def of(cls, bind):
        """A :class:`Binding` from itself or from a mapping of the same names."""
        if isinstance(bind, cls):
            return bind
        try:
            return cls(**bind)
        except TypeError as exc:
            raise ParameterError(f"a binding needs e, edot, t, f, g, qdd_d, names (and khat_max): {exc}") from None


class ControllerStep(NamedTuple):
    """:meth:`CascadeController.step`: one controller step as SX (a tuple in this order)."""
    U: Any          #: ``[U1, U2, U3, U4]`` after the actuator limits
    mem_next: Any   #: the next controller memory (:meth:`CascadeController.memory_layout`)
    errors: Any     #: the six tracking errors
    signals: dict   #: recorded signal name → SX


@dataclasses.dataclass
class Design:
    """Declaration of one loop's law: a surface, a reaching law and optionally an adaptive switching gain.

    The law is derived once per build by :func:`afotis_casadi.derive.derive`; a declaration the engine
    cannot turn into a law (e.g. a surface without ``ė``) is refused when the Design is created.
    ``settings`` realise the operators a surface asks for with ``ctx.fractional`` (the built-in surfaces
    carry their own).
    """
    surface: Surface
    reaching: ReachingLaw
    adaptation: AdaptiveGain | None = None
    settings: OperatorSettings = OperatorSettings()

    def __post_init__(self):
        if not isinstance(self.surface, Surface):
            raise ParameterError(f"Design: surface must be a Surface, got {type(self.surface).__name__}")
        if not isinstance(self.reaching, ReachingLaw):
            raise ParameterError(f"Design: reaching must be a ReachingLaw, got {type(self.reaching).__name__}")
        if self.adaptation is not None and not isinstance(self.adaptation, AdaptiveGain):
            raise ParameterError(f"Design: adaptation must be an AdaptiveGain or None, got "
                                 f"{type(self.adaptation).__name__}")
        if (self.adaptation is not None) != self.reaching.adaptive:
            raise ParameterError("an adaptive gain needs ReachingLaw(adaptive=True), and vice versa")
        names = [g.name for g in self.gain_specs()]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ParameterError(f"Design: gain {dup[0]!r} is declared twice (surface, reaching law, adaptation)")
        self._ctx_memory = []
        # refuse non-derivable declarations before any simulation, and learn the memory ctx.fractional needs
        _, ctx, _, _, _ = self.symbolic_law(("c",))
        self._ctx_memory = [(name, n_state) for name, _, n_state, _ in ctx.memory]

    def gain_specs(self):
        """The design's :class:`~afotis_casadi.gains.GainSpec` s: the surface's, the reaching law's, then the
        adaptation's."""
        specs = tuple(self.surface.gains) + tuple(self.reaching.gains)
        return specs + (tuple(self.adaptation.gains) if self.adaptation else ())

    def memory(self, n):
        """``[(name, size, initial value)]`` of the memory the design keeps for ``n`` channels: the surface's,
        the context's fractional operators', then the adaptation's."""
        auto = [(name, n_state * n, 0.0) for name, n_state in getattr(self, "_ctx_memory", [])]
        return self.surface.memory(n) + auto + (self.adaptation.memory(n) if self.adaptation else [])

    def symbolic_law(self, names, gains=None, h=1e-3, opaque=False, khat_max=None):
        """Derive the law in a fresh symbolic context (symbols ``e, ė, t, f, g, q̈_d`` per channel).

        Returns a :class:`SymbolicLaw` ``(law, ctx, memory, updates, signals)``; ``gains`` maps gain names
        to expressions (fresh symbols named after the gains by default). Operator outputs and other context
        signals are still symbols in ``law`` (see :meth:`ChannelContext.bind_signals`).
        """
        ctx = ChannelContext.symbolic(names, h=h, opaque=opaque, settings=self.settings)
        k = gains if gains is not None else {g.name: ca.SX.sym(g.name) for g in self.gain_specs()}
        declared = self.surface.memory(ctx.n) + (self.adaptation.memory(ctx.n) if self.adaptation else [])
        mem = {name: ca.SX.sym(name, size) for name, size, _ in declared}
        s, updates = self.surface.expression(ctx, k, mem)
        for name, x, _, x_next in ctx.memory:  # operators of ctx.fractional
            if name in mem:
                raise ParameterError(f"ctx.fractional name {name!r} clashes with the surface's memory {name!r}")
            mem[name], updates[name] = x, x_next
        khat = mem["khat"] if self.adaptation else None
        law = derive(ctx, s, self.reaching.rate(s, k, khat))
        signals = {"s": s}
        signals.update({name: sym for name, sym, _, _ in ctx.signals})  # operator outputs, σ(0)
        if self.adaptation:
            updates["khat"] = self.adaptation.update(khat, s, k, h, khat_max)
            signals["khat"] = khat
        return SymbolicLaw(law, ctx, mem, updates, signals)

    def law(self, bind, k, mem, h):
        """The law with the cascade's expressions bound to the symbols.

        ``bind``: a :class:`Binding` (or a mapping of its names); ``mem`` maps memory names to the
        controller-memory slices. Returns :class:`LawTerms` ``(u, updates, signals)``.
        """
        bind = Binding.of(bind)
        law, ctx, mem_sym, updates, signals = self.symbolic_law(bind.names, k, h, khat_max=bind.khat_max)
        exprs = ctx.bind_signals([law.u] + [updates[n] for n in mem_sym] + list(signals.values()))
        src = [ctx.e, ctx.edot, ctx.t, ctx.f, ctx.g, ctx.qdd_d] + [mem_sym[n] for n in mem_sym]
        dst = [ca.densify(ca.SX(getattr(bind, n))) for n in ("e", "edot", "t", "f", "g", "qdd_d")] + \
            [mem[n] for n in mem_sym]
        out = ca.substitute(exprs, src, dst)
        upd = dict(zip(mem_sym, out[1:1 + len(mem_sym)]))
        sig = dict(zip(signals, out[1 + len(mem_sym):]))
        return LawTerms(out[0], upd, sig)


@dataclasses.dataclass
class CascadeController:
    """A cascade of a position design and an attitude design with common gains per loop.

    Attributes
    ----------
    name : registry name (``smc``, ``smc-sat``, …).
    position, attitude : :class:`Design` of each loop.
    defaults : default gains by full name (``lam_pos``, ``k_att``, …).
    filter_wn, filter_zeta : command-filter natural frequency and damping (SPEC §2).
    sensing : low-pass filter of the measured velocities and rates (:mod:`afotis_casadi.sensing`), with
        the per-loop cutoff gains ``fc_pos``, ``fc_att`` (0 = off); ``None`` = no filter in the graph.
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
            out += [(f"{self.sensing.gain.name}_{sfx}", self.sensing.gain) for sfx in LOOP_SUFFIX.values()]
        out.append(("wn_cmd", GainSpec("wn_cmd", **POSITIVE, tunable=False, default=self.filter_wn,
                                       doc="command filter's natural frequency ω_n (rad/s), SPEC §2")))
        out.append(("ff_cmd", GainSpec("ff_cmd", lower=0.0, upper=1.0, closed_lower=True, closed_upper=True,
                                       tunable=False,
                                       default=1.0, doc="share κ of the command filter's φ̈d, θ̈d fed forward "
                                                        "(1: SPEC §2; below 1 keeps its ω_n² off the noise)")))
        # ratios, fixed settings unless asked (tune --tune NAME_yaw,...); 1 = the attitude value
        out += [(f"{g.name}_yaw", GainSpec(f"{g.name}_yaw", lower=0.0, closed_lower=g.closed_lower, tunable=False,
                                           default=1.0, doc=f"ratio of the yaw channel's {g.name} to {g.name}_att "
                                                            f"(ψ uses {g.name}_att · {g.name}_yaw)"))
                for g in self.attitude.gain_specs() if g.name in YAW_GAINS]
        return out

    @property
    def gain_names(self):
        """The gains' names in the order of :meth:`gain_vector` (position, attitude, loop settings)."""
        return tuple(n for n, _ in self.gain_specs())

    @property
    def yaw_gain_names(self):
        """The yaw channel's gain ratios (``<name>_yaw``, :data:`YAW_GAINS`)."""
        return tuple(f"{g.name}_yaw" for g in self.attitude.gain_specs() if g.name in YAW_GAINS)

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
        Nyquist frequency."""
        g = self.gains(overrides)
        if period is not None and self.sensing is not None:
            for sfx in LOOP_SUFFIX.values():
                check_cutoff(f"fc_{sfx}", g[f"fc_{sfx}"], period)
        return np.array([g[n] for n in self.gain_names])

    # -- memory -----------------------------------------------------------------------------------
    def memory_layout(self):
        """``[(name, size)]`` of the controller memory, in state-vector order."""
        layout = [("cmd_filter", 4), ("omega_r", 1)]
        if self.sensing is not None:
            layout.append(("sensing", 2 * self.sensing.n_state(3)))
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
        parts = [np.zeros(4), np.zeros(1)]
        if self.sensing is not None:
            parts.append(np.zeros(2 * self.sensing.n_state(3)))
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

    def step(self, t, x, ref, mem, p_nom, gains, h, params: QuadParams):
        """One controller step as SX expressions.

        Parameters
        ----------
        t, x : time and plant state.
        ref : ``(r, ṙ, r̈)`` of ``[x_d, y_d, z_d, ψ_d]``.
        mem : controller memory (:meth:`memory_layout`).
        p_nom : nominal parameter vector (symbolic) the controller believes in.
        gains : gain vector (symbolic), :attr:`gain_names` order.
        h : step period (s).
        params : supplies the actuator limits (numbers fixed at build time).

        Returns
        -------
        ControllerStep
            ``(U, mem_next, errors (6), signals (dict name → SX))``
        """
        q = plant.unpack(p_nom)
        k = {n: gains[i] for i, n in enumerate(self.gain_names)}
        cascade = {"fc_pos", "fc_att", "wn_cmd", "ff_cmd"}
        kp = {n[:-4]: v for n, v in k.items() if n.endswith("_pos") and n not in cascade}
        ka = {n[:-4]: v for n, v in k.items() if n.endswith("_att") and n not in cascade}
        for n in self.yaw_gain_names:  # per channel (φ, θ, ψ): the laws act elementwise
            ka[n[:-4]] = ca.vertcat(ka[n[:-4]], ka[n[:-4]], ka[n[:-4]] * k[n])
        m = self._split_memory(mem)
        r, rd, rdd = ref
        sensing_next = []
        if self.sensing is not None:
            # the surfaces see filtered velocities and rates (a flight controller never uses them raw)
            ns = self.sensing.n_state(3)
            zs = m["sensing"]
            vel, z_vel = self.sensing.step(zs[:ns], x[6:9], k["fc_pos"], h)
            rates, z_rates = self.sensing.step(zs[ns:], x[9:12], k["fc_att"], h)
            x = ca.vertcat(x[0:6], vel, rates)
            sensing_next = [z_vel, z_rates]

        # position loop (SPEC §2 step 1)
        drag = ca.vertcat(q["K1"], q["K2"], q["K3"]) / q["m"]
        lim = params.lim
        khat_max_p, khat_max_a = self.channel_authority(q, lim)
        bind_p = Binding(e=x[0:3] - r[0:3], edot=x[6:9] - rd[0:3], t=t, f=-drag * x[6:9], g=ca.SX.ones(3),
                         qdd_d=rdd[0:3], names=POSITION, khat_max=khat_max_p)
        u_p, mem_p, sig_p = self.position.law(bind_p, kp, self._loop_memory(m, "position"), h)
        ux, uy, uz = u_p[0], u_p[1], u_p[2]

        # virtual controls → thrust and commanded tilt (SPEC §2 step 2)
        psi_d = r[3]
        # uz + g is floored in U1 as in θd (a demand beyond free fall must not become upward thrust), and
        # the horizontal demand is scaled to what the tilt limit allows before U1 is formed (vertical
        # priority): clipping the tilt after U1 turns a large horizontal demand into a climb
        uzg = ca.fmax(uz + q["g"], G_FLOOR)
        uh = ca.sqrt(ux ** 2 + uy ** 2 + 1e-12)
        scale_h = ca.fmin(1, uzg * math.tan(lim.tilt_max) / uh)
        ux, uy = ux * scale_h, uy * scale_h
        U1_raw = q["m"] * ca.sqrt(ux ** 2 + uy ** 2 + uzg ** 2)
        sin_max = math.sin(lim.tilt_max)
        ratio = q["m"] * (ux * ca.sin(psi_d) - uy * ca.cos(psi_d)) / U1_raw
        phi_d = ca.asin(ca.fmin(ca.fmax(ratio, -sin_max), sin_max))
        theta_d = ca.atan2(ux * ca.cos(psi_d) + uy * ca.sin(psi_d), uzg)
        theta_d = ca.fmin(ca.fmax(theta_d, -lim.tilt_max), lim.tilt_max)

        # command filter (SPEC §2 step 3), explicit Euler like the plant
        cf = m["cmd_filter"]
        wn, zeta = k["wn_cmd"], self.filter_zeta
        cmd = ca.vertcat(phi_d, theta_d)
        pos_f, vel_f = ca.vertcat(cf[0], cf[2]), ca.vertcat(cf[1], cf[3])
        acc_f = wn ** 2 * (cmd - pos_f) - 2 * zeta * wn * vel_f
        pos_n, vel_n = pos_f + h * vel_f, vel_f + h * acc_f
        cf_next = ca.vertcat(pos_n[0], vel_n[0], pos_n[1], vel_n[1])

        # attitude loop (SPEC §2 step 4)
        eta_d = ca.vertcat(pos_f, psi_d)
        deta_d = ca.vertcat(vel_f, rd[3])
        ddeta_d = ca.vertcat(k["ff_cmd"] * acc_f, rdd[3])
        inertia = ca.vertcat(q["Ix"], q["Iy"], q["Iz"])
        bind_a = Binding(e=x[3:6] - eta_d, edot=x[9:12] - deta_d, t=t,
                         f=plant.rotational_drift(x, p_nom, m["omega_r"][0]), g=1 / inertia, qdd_d=ddeta_d,
                         names=ATTITUDE, khat_max=khat_max_a)
        u_a, mem_a, sig_a = self.attitude.law(bind_a, ka, self._loop_memory(m, "attitude"), h)

        # actuator limits (SPEC §1)
        U1 = ca.fmin(ca.fmax(U1_raw, 0), params.U1_max)
        tau_max = ca.vertcat(lim.U2_max, lim.U3_max, lim.U4_max)
        tau = ca.fmin(ca.fmax(u_a, -tau_max), tau_max)
        U = ca.vertcat(U1, tau)
        # Ω_r only feeds the gyroscopic term Jr Ω_r: a vehicle modelled without rotor inertia does not need it
        omega_r = ca.SX(0.0) if params.Jr == 0 else plant.inverse_mixing(U, p_nom, params.config)[1]

        mem_next = [cf_next, omega_r] + sensing_next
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
                        "phi_ref": pos_f[0], "theta_ref": pos_f[1], "U1_raw": U1_raw})
        return ControllerStep(U, mem_next, errors, signals)


def smc(kind="sign") -> CascadeController:
    """Conventional SMC (SPEC §4.1): ``s = ė + λe``, ``ṡ_des = −k sign(s)`` (or ``sat(s/ε)``).

    Default gains: ``k_pos = 5`` satisfies SPEC §4's ``k ≥ ρ + η`` for S2, whose ±30 % mass gives a
    z-offset g(m_nom/m_true − 1) ∈ [−2.3, 4.2] m/s² plus 0.5 m/s² of wind (with k_pos = 1.5 a light seed
    climbs away: the law has no linear or integral term). The rest is the best of small scans on S1
    (seed 1) with the worst S2 error over 10 seeds as a check: sign — λ_pos ∈ {1, 2}, k_att ∈ {4, 8, 15},
    λ_att ∈ {15, 25}; sat — λ_pos ∈ {1, 2}, ε_pos ∈ {0.2, 0.5, 1}. The sign law's chattering (±k in the
    virtual control every step) passes through the command filter's ``ω_n²`` term into the torques, so its
    attitude loop needs a large ``k_att``: that is the conventional law's weakness, not a bug.
    """
    if kind == "sign":
        defaults = {"lam_pos": 1.0, "k_pos": 5.0, "lam_att": 25.0, "k_att": 15.0}
    else:
        defaults = {"lam_pos": 2.0, "k_pos": 5.0, "eps_pos": 0.5, "lam_att": 15.0, "k_att": 4.0, "eps_att": 0.05}
    name = "smc" if kind == "sign" else f"smc-{kind}"
    return CascadeController(name=name, position=Design(LinearSurface(), ReachingLaw(kind)),
                             attitude=Design(LinearSurface(), ReachingLaw(kind)), defaults=defaults,
                             description=f"conventional SMC, {kind} switching (derivations/03)",
                             sensing=MeasurementFilter())


def fogsmc(settings: OperatorSettings = OperatorSettings()) -> CascadeController:
    """FOGSMC (SPEC §4.2, Labbadi et al. 2021 reconstructed): global fractional surface, sign switching.

    ``S = ė + λ D^α e − σ(0) e^{−βt}``, ``ṡ_des = −ks S − k sign(S)`` (SPEC's ``k1 = ks``, ``k2 = k``), so
    ``u = g⁻¹[ẍd − f − λ d/dt(D^α e) − β σ(0) e^{−βt} − ks S − k sign(S)]``.

    Defaults: the best of a 16-point scan on S1, seed 1 (α_pos {0.1, 0.3} × β_pos {1, 5} × λ_pos {2, 4} ×
    α_att {0.1, 0.5}). Small α is needed because the refined operator has a zero at s = 0: for a constant
    error ``D^α e → 0`` (the true RL operator only decays like ``t^{−α}``), so at α = 0.5 the surface has
    almost no proportional action and position errors linger (S1 seed 1: x IAE 7.5, z 26 at α_pos = 0.5
    vs 0.97 and 1.07 at α_pos = 0.1).
    """
    design = lambda: Design(FractionalGlobalSurface(settings), ReachingLaw("sign", linear=True))
    defaults = {"lam_pos": 4.0, "alpha_pos": 0.1, "beta_pos": 5.0, "k_pos": 1.5, "ks_pos": 1.0,
                "lam_att": 15.0, "alpha_att": 0.1, "beta_att": 5.0, "k_att": 4.0, "ks_att": 5.0}
    return CascadeController("fogsmc", design(), design(), defaults,
                             description=f"fractional global SMC (derivations/04); {settings.describe()}",
                             sensing=MeasurementFilter())


# Surface and reaching-law defaults shared by FOTISMC and AFOTISMC (same surface, SPEC §4.3–4.4).
_FTIS_DEFAULTS = {"lam1_pos": 2.0, "lam2_pos": 1.0, "alpha_pos": 0.5, "gamma_pos": 0.5, "eps_pos": 0.05,
                  "ks_pos": 1.0, "lam1_att": 15.0, "lam2_att": 10.0, "alpha_att": 0.5, "gamma_att": 0.5,
                  "eps_att": 0.05, "ks_att": 5.0}


def fotismc(settings: OperatorSettings = OperatorSettings()) -> CascadeController:
    """FOTISMC (SPEC §4.3): fractional terminal integral surface with a known switching gain.

    ``s = ė + λ1 e + λ2 D^{α−1}[sig^γ(e)]``, ``ṡ_des = −ks s − k sat(s/ε)``, ``k ≥ ρ + η``.
    """
    design = lambda: Design(FractionalTerminalIntegralSurface(settings), ReachingLaw("sat", linear=True))
    defaults = {**_FTIS_DEFAULTS, "k_pos": 1.5, "k_att": 1.0}
    return CascadeController("fotismc", design(), design(), defaults,
                             description=f"fractional terminal integral SMC, known bound (derivations/05); "
                                         f"{settings.describe()}", sensing=MeasurementFilter())


def afotismc(settings: OperatorSettings = OperatorSettings(), dead_zone=0.05, leakage=0.0,
             k0=0.0, k_max="limits") -> CascadeController:
    """AFOTISMC (SPEC §4.4): the FOTISMC surface with an adaptive switching gain ``k̂``.

    ``k̂̇ = γa |s|`` (dead zone, leakage optional), ``k̂(0) = k0``; 12 tunable gains
    ``{λ1, λ2, α, γ, ks, γa} × {position, attitude}`` (ε is a fixed setting).

    Defaults: dead zone = ε = 0.05 (no adaptation inside the boundary layer), no leakage (k̂ is
    non-decreasing), γa = 1.0 / 0.5 (position / attitude) — the best of a 16-point scan on S1, seed 1, over
    dead zone {0, 0.05} × leakage {0, 0.1} × γa_pos {0.2, 1} × γa_att {0.5, 5}. Without the dead zone, or
    with γa_att = 5, k̂ winds up while the torques saturate (to k̂ > 100, where k̂h/ε > 2 makes the
    discrete boundary layer unstable).

    Bounded adaptation (beyond SPEC §4.4): ``k̂`` is projected onto ``[0, k̂_max]`` with ``k_max="limits"``
    (default): per channel the largest acceleration the actuators can give it (``g tan θmax``, ``U1_max/m −
    g``, ``U_j,max/I_j``) — a larger switching gain only saturates the actuator. Measured with the GA gains of
    issue 6 on S1, k̂_ψ reached 12.1 (S2: 13.8) against the yaw bound 0.05/0.0084 = 5.95 rad/s².
    """
    design = lambda: Design(FractionalTerminalIntegralSurface(settings), ReachingLaw("sat", linear=True, adaptive=True),
                            AdaptiveGain(dead_zone, leakage, k0, k_max=k_max))
    defaults = {**_FTIS_DEFAULTS, "gamma_a_pos": 1.0, "gamma_a_att": 0.5}
    return CascadeController("afotismc", design(), design(), defaults,
                             description=f"adaptive fractional terminal integral SMC (derivations/06); "
                                         f"{settings.describe()}", sensing=MeasurementFilter())


REGISTRY = {"smc": lambda: smc("sign"), "smc-sat": lambda: smc("sat"), "fogsmc": fogsmc, "fotismc": fotismc,
            "afotismc": afotismc}


#: Tuned gains shipped with the package: ``<name>.json``, the default set (``--gain-set ga``, the name kept for
#: compatibility: the GA's set, or the NLP's where it won the robust tuning — its provenance names the method
#: and the command), ``<name>.nlp.json`` (the paper vehicle's IPOPT route on S1) and ``<name>.iae.json`` (the
#: paper vehicle's sets for the paper's own objective, S1 Σ IAE + 0.01 effort without a chattering term, GA
#: at the paper's budget), each with provenance.
#: Regenerate: ``afotis retune`` / ``afotis tune``.
#: Other vehicles' sets live in ``<vehicle>/`` beside them (SPEC §11).
TUNED_DIR = Path(__file__).parent / "data" / "tuned"
TUNED_VARIANTS = ("ga", "nlp", "iae")


def tuned_path(name: str, variant: str = "ga", vehicle: str = "paper") -> Path:
    """Where the shipped ``variant`` gain set of ``name`` for ``vehicle`` lives."""
    if variant not in TUNED_VARIANTS:
        raise ParameterError(f"unknown tuned-gains variant {variant!r} (known: {', '.join(TUNED_VARIANTS)})")
    folder = TUNED_DIR if vehicle == "paper" else TUNED_DIR / vehicle
    return folder / (f"{name}.json" if variant == "ga" else f"{name}.{variant}.json")


def tuned_gains(name: str, variant: str = "ga", vehicle: str = "paper") -> dict | None:
    """The shipped tuned-gains record ``{"controller", "gains", "provenance"}`` of ``name``, or ``None``."""
    path = tuned_path(name, variant, vehicle)
    if not path.exists():
        return None
    import json
    return json.loads(path.read_text())


def get(name: str, settings: OperatorSettings | None = None, tuned: bool | str = True,
        vehicle: str = "paper") -> CascadeController:
    """The controller registered under ``name`` (fractional ones with operator ``settings``).

    ``tuned``: start from the shipped tuned gains (``True`` or ``"ga"``: the genetic-algorithm set, the
    default; ``"nlp"``: the IPOPT set) when they exist, else from the hand-set defaults (``False`` or
    ``"hand"``, the CLI's ``--gain-set`` values). ``controller.provenance`` says which. ``vehicle`` selects
    the set tuned for that vehicle preset (:mod:`afotis_casadi.vehicles`); a vehicle without a shipped set
    falls back to the hand-set defaults, and the provenance says so. ``name`` may also be a user's design,
    ``FILE.py:FACTORY`` or ``package.module:FACTORY`` (:mod:`afotis_casadi.designs`): its own defaults are the
    gains, whatever ``tuned`` says (no set is shipped for it).
    """
    if designs.is_spec(name):
        return designs.load(name)
    if name not in REGISTRY:
        raise ParameterError(f"unknown controller {name!r} (known: {', '.join(REGISTRY)}, or a design "
                             f"FILE.py:FACTORY)")
    if settings is not None and name.startswith(("smc",)):
        c = REGISTRY[name]()
    else:
        c = REGISTRY[name](settings) if settings is not None else REGISTRY[name]()
    c.provenance = {"source": "hand-set defaults (see the controller's docstring)"}
    variant = "ga" if tuned is True else tuned
    rec = tuned_gains(name, variant, vehicle) if tuned and tuned != "hand" else None
    if rec is not None:
        c.defaults.update(rec["gains"])
        method = rec.get("provenance", {}).get("method", variant)
        c.provenance = {"source": f"tuned ({method})" + ("" if vehicle == "paper" else f" for {vehicle}"),
                        **rec.get("provenance", {})}
    elif tuned and tuned != "hand" and vehicle != "paper":
        c.provenance = {"source": f"hand-set defaults (no {variant} set shipped for {vehicle})"}
    return c
