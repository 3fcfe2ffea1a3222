"""Lyapunov conditions checked numerically from the controller's own graphs (derivations/03–06).

For one channel of a controller, :func:`channel_conditions` builds from :meth:`Design.symbolic_law` — no
second hand-written copy — the closed-loop sliding dynamics with the lumped disturbance Δ as an explicit
input (``ë = f + g u + Δ − q̈d``, so ``ṡ = ṡ|_{u = law} + (∂s/∂ė) Δ``), the reaching function
``R = s ṡ + η|s|`` (the reaching condition is ``R ≤ 0``) and ``V = s²/2`` (+ ``(k̂ − k*)²/(2γa)`` for the
adaptive law, with ``V̇ = s ṡ + (k̂ − k*)|s|``).

* :func:`along_trajectory` evaluates them over a simulated run, with ṡ the finite difference of the
  recorded ``s`` (the true closed loop, every disturbance and coupling included).
* :func:`worst_case` maximises ``R`` with IPOPT (multi-start, seeded) over a box of errors, operator
  memory, channel drift and disturbances ``|Δ| ≤ ρ`` outside the boundary layer; :func:`smallest_gain`
  bisects the switching gain for the smallest violation-free value, to compare with ``k ≥ ρ + η``.
"""
from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np

from ..control.cascade import CascadeController
from ..errors import ParameterError
from ..files import read_toml
from ..model.names import ATTITUDE, CHANNELS, POSITION
from ..model.params import NOMINAL
from ..sim.metrics import reaching_time

DEFAULT_BOX = {"e": (-1.0, 1.0), "edot": (-2.0, 2.0), "mem": (-1.0, 1.0), "f": (-5.0, 5.0), "qdd_d": (-5.0, 5.0),
               "khat": (0.0, 10.0)}


def check_channel(channel):
    """``channel`` if it is one of :data:`CHANNELS`, else a :class:`ParameterError` naming it."""
    if channel not in CHANNELS:
        raise ParameterError(f"unknown channel {channel!r} (known: {', '.join(CHANNELS)})")
    return channel


def check_box(box, rho):
    """Validate a box ``{name: (lo, hi)}`` and the disturbance bound ρ (clear errors)."""
    if isinstance(rho, bool) or not isinstance(rho, (int, float)) or not math.isfinite(rho) or rho < 0:
        raise ParameterError(f"disturbance bound rho must be a finite number >= 0, got {rho!r}")
    out = dict(DEFAULT_BOX)
    unknown = sorted(set(box or {}) - set(DEFAULT_BOX))
    if unknown:
        raise ParameterError(f"unknown box entry {unknown[0]!r} (known: {', '.join(DEFAULT_BOX)})")
    for name, bounds in (box or {}).items():
        try:
            lo, hi = (float(v) for v in bounds)
        except (TypeError, ValueError):
            raise ParameterError(f"box entry {name} must be [lo, hi], got {bounds!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ParameterError(f"box entry {name} must be finite, got [{lo}, {hi}]")
        if lo > hi:
            raise ParameterError(f"box entry {name} is inverted: [{lo}, {hi}]")
        if lo == hi:
            raise ParameterError(f"box entry {name} is empty: [{lo}, {hi}]")
        out[name] = (lo, hi)
    return out


@dataclasses.dataclass
class ChannelConditions:
    """Symbolic conditions of one channel; ``variables`` maps names to SX symbols of the search space."""
    controller: str
    channel: str
    s: ca.SX
    sdot: ca.SX
    R: ca.SX
    V: ca.SX
    Vdot: ca.SX
    variables: dict
    k_switch: ca.SX          # the switching-gain parameter (a symbol for the known-bound laws)
    layer: float             # boundary-layer half-width outside which the condition is checked
    adaptive: bool
    g_value: float

    def function(self):
        """``(variables…, k) → (s, ṡ, R, V, V̇)`` as one CasADi Function, the variables in :attr:`variables` order."""
        names = list(self.variables)
        return ca.Function("lyapunov", [self.variables[n] for n in names] + [self.k_switch],
                           [self.s, self.sdot, self.R, self.V, self.Vdot], names + ["k"],
                           ["s", "sdot", "R", "V", "Vdot"])


def input_gain(channel, params):
    """``g`` of the channel at the given parameters: 1 for position (virtual control), 1/I for attitude."""
    if channel in POSITION:
        return 1.0
    return 1.0 / (params.Ix, params.Iy, params.Iz)[ATTITUDE.index(channel)]


def _loop(controller, channel):
    return ("pos", controller.position) if channel in POSITION else ("att", controller.attitude)


#: the most starts of a worst-case NLP (each is one IPOPT solve)
MAX_STARTS = 1000
#: the largest η accepted: a margin beyond any switching gain a quadrotor's channel can have
MAX_ETA = 1e6


def check_eta(eta):
    """Refuse an η of the reaching condition that is not a finite number in [0, :data:`MAX_ETA`]."""
    if isinstance(eta, bool) or not (isinstance(eta, (int, float)) and math.isfinite(eta) and 0 <= eta <= MAX_ETA):
        raise ParameterError(f"eta must be a finite number in [0, {MAX_ETA:g}], got {eta!r}")


def channel_conditions(controller: CascadeController, channel: str, eta: float, gains=None, k_star=None,
                       h=1e-3, params=None) -> ChannelConditions:
    """V, V̇ and R = s ṡ + η|s| for one channel, with the lumped disturbance Δ an explicit input.

    Parameters
    ----------
    controller : CascadeController
    channel : str
        ``x``, ``y``, ``z``, ``phi``, ``theta`` or ``psi``.
    eta : float
        The reaching margin η > 0.
    gains : dict, optional
        Gain overrides (default the controller's); the switching gain stays a symbol ``k``.
    k_star : float, optional
        A reference switching gain recorded with the conditions.
    h : float
        The control period the operators are realised at (s).
    params : QuadParams, optional
        The vehicle (default the paper's).

    Returns
    -------
    ChannelConditions
        The symbolic ``s``, ``ṡ``, ``R``, ``V``, ``V̇`` and their variables.
    """
    check_channel(channel)
    check_eta(eta)
    params = params or NOMINAL
    suffix, design = _loop(controller, channel)
    g_all = controller.gains(gains)
    k_sym = ca.SX.sym("k")
    kk = {}
    def of(name):  # the channel's value: ψ scales the attitude gain by its yaw ratio
        return g_all[f"{name}_{suffix}"] * (g_all.get(f"{name}_yaw", 1.0) if channel == "psi" else 1.0)
    for gs in design.gain_specs():
        kk[gs.name] = k_sym if gs.name == "k" else ca.SX(of(gs.name))
    law, ctx, mem, _, _ = design.symbolic_law((channel,), gains=kk, h=h)
    delta = ca.SX.sym("Delta")
    sdot = ca.substitute(law.sdot, ctx.u, law.u) + ca.mtimes(ca.jacobian(law.s, ctx.edot), delta)
    s, sdot = ctx.bind_signals([law.s, sdot])
    g_val = input_gain(channel, params)  # the law cancels f exactly; g enters through ∂ṡ/∂u
    s, sdot = (ca.substitute(v, ctx.g, ca.DM(g_val)) for v in (s, sdot))
    variables = {"e": ctx.e, "edot": ctx.edot, "f": ctx.f, "qdd_d": ctx.qdd_d, "Delta": delta, "t": ctx.t}
    for name, sym in mem.items():
        if name == "fresh":
            s, sdot = (ca.substitute(v, sym, ca.DM(0.0)) for v in (s, sdot))  # after the first step
            continue
        variables[name] = sym
    R = s * sdot + eta * ca.fabs(s)
    V, Vdot = 0.5 * s ** 2, s * sdot
    adaptive = design.adaptation is not None
    if adaptive:
        ga = of("gamma_a")
        ks = k_star if k_star is not None else k_sym
        khat = variables["khat"]
        V = V + (khat - ks) ** 2 / (2 * ga)
        Vdot = Vdot + (khat - ks) * ca.fabs(s)
    eps = of("eps") if f"eps_{suffix}" in g_all else 0.0
    layer = max(eps, of("dead_zone") if adaptive and f"dead_zone_{suffix}" in g_all else
                (design.adaptation.dead_zone if adaptive else 0.0), 1e-3)
    return ChannelConditions(controller.name, channel, s, sdot, R, V, Vdot, variables, k_sym, layer, adaptive, g_val)


@dataclasses.dataclass
class WorstCase:
    """The worst reaching-condition value over a box (:func:`worst_case`): ``value`` = max R outside the
    boundary layer (≤ 0: no violation), its ``maximiser``, the switching gain ``k``, and how many IPOPT
    ``starts`` ran and ``solved``."""
    value: float            # max of R over the box outside the layer (≤ 0: no violation)
    maximiser: dict         # variable → value at the maximum
    k: float
    starts: int
    solved: int


def worst_case(cond: ChannelConditions, k, rho, box=None, starts=8, seed=0, tol=1e-6) -> WorstCase:
    """Maximise ``R`` with IPOPT over the box, ``|Δ| ≤ ρ``, ``|s| ≥ layer``, multi-start (seeded).

    Parameters
    ----------
    cond : ChannelConditions
        From :func:`channel_conditions`.
    k : float
        The switching gain (k̂'s level for the adaptive law).
    rho : float
        The disturbance bound.
    box : dict, optional
        ``{variable: (lo, hi)}`` bounds of the search (defaults: :func:`check_box`).
    starts : int
        IPOPT starts, drawn uniform in the box.
    seed : int
        Seed of the starts.
    tol : float
        IPOPT's tolerance.

    Returns
    -------
    WorstCase
    """
    bx = check_box(box, rho)
    if cond.adaptive:  # the adaptive law's switching gain is k̂: check it at the level k
        bx["khat"] = (float(k), float(k))
    names = [n for n in cond.variables if n != "t"]
    w = ca.vertcat(*[ca.vec(cond.variables[n]) for n in names])
    t_fixed = ca.substitute([cond.R, cond.s], [cond.variables["t"]], [ca.DM(10.0)])  # global terms decayed
    R, s = t_fixed
    lo, hi = [], []
    for n in names:
        size = cond.variables[n].numel()
        if n == "Delta":
            b = (-rho, rho)
        elif n in bx:
            b = bx[n]
        else:  # operator memory, σ(0)
            b = bx["mem"]
        lo += [b[0]] * size
        hi += [b[1]] * size
    lo, hi = np.array(lo), np.array(hi)
    nlp = {"x": w, "p": cond.k_switch, "f": -R, "g": s ** 2}
    solver = ca.nlpsol("worst", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-10,
                                               "ipopt.max_iter": 300, "ipopt.sb": "yes"})
    rng = np.random.default_rng(seed)
    Rf = ca.Function("R", [w, cond.k_switch], [R, s])
    best, best_x, solved = -np.inf, None, 0
    for _ in range(starts):
        x0 = lo + (hi - lo) * rng.uniform(size=lo.size)
        # a hair outside the layer: at |s| = ε exactly sat(s/ε) has its kink
        sol = solver(x0=x0, p=k, lbx=lo, ubx=hi, lbg=(cond.layer * (1 + 1e-4)) ** 2, ubg=np.inf)
        solved += bool(solver.stats()["success"])
        # any feasible point bounds the maximum below: the solution, and the start itself (a sign law's
        # discontinuous ṡ can leave IPOPT a hair inside the layer)
        for x in (np.clip(np.array(sol["x"]).ravel(), lo, hi), x0):
            val, sv = (float(v) for v in Rf(x, k))
            if abs(sv) >= cond.layer * (1 - 1e-6) and val > best:
                best, best_x = val, x
    if best_x is None:
        raise ParameterError(f"the worst-case search found no feasible point (box too small for |s| >= {cond.layer})")
    maxim, i = {}, 0
    for n in names:
        size = cond.variables[n].numel()
        maxim[n] = best_x[i] if size == 1 else best_x[i:i + size].copy()
        i += size
    return WorstCase(value=best if abs(best) > tol else 0.0, maximiser=maxim, k=float(k), starts=starts, solved=solved)


def smallest_gain(cond: ChannelConditions, rho, box=None, k_hi=None, rel_tol=1e-4, starts=6, seed=0):
    """Bisect the switching gain for the smallest value with no violation (worst case ≤ 0).

    Parameters
    ----------
    cond, rho, box, starts, seed
        As for :func:`worst_case`.
    k_hi : float, optional
        The upper end of the bisection (default ``4 (ρ + 1)``); refused if it still violates.
    rel_tol : float
        Relative width at which the bisection stops.

    Returns
    -------
    float
        The smallest violation-free gain found (the upper end of the last bracket).
    """
    lo, hi = 0.0, k_hi if k_hi is not None else 4 * (rho + 1.0)
    if worst_case(cond, hi, rho, box, starts, seed).value > 0:
        raise ParameterError(f"even k = {hi:g} violates the reaching condition in this box")
    if worst_case(cond, 0.0, rho, box, starts, seed).value <= 0:
        return 0.0
    while hi - lo > rel_tol * max(hi, 1e-9):
        mid = 0.5 * (lo + hi)
        if worst_case(cond, mid, rho, box, starts, seed).value > 0:
            lo = mid
        else:
            hi = mid
    return hi


def replay(controller: CascadeController, channel, maximiser, k, steps=50, h=1e-3, gains=None):
    """Simulate the channel from the maximiser under its constant Δ with the same law and operator updates;
    returns ``(s trajectory, R along it)`` with ṡ from finite differences."""
    suffix, design = _loop(controller, channel)
    g_all = controller.gains(gains)
    kk = {gs.name: (ca.SX(k) if gs.name == "k" else ca.SX(g_all[f"{gs.name}_{suffix}"])) for gs in design.gain_specs()}
    law, ctx, mem, updates, _ = design.symbolic_law((channel,), gains=kk, h=h)
    g_val = input_gain(channel, NOMINAL)
    exprs = ctx.bind_signals([law.s, law.u] + [updates[n] for n in mem])
    exprs = [ca.substitute(v, ctx.g, ca.DM(g_val)) for v in exprs]
    mem_names = list(mem)
    F = ca.Function("ch", [ctx.e, ctx.edot, ctx.t, ctx.f, ctx.qdd_d] + [mem[n] for n in mem_names], exprs)
    e, ed = float(maximiser["e"]), float(maximiser["edot"])
    f, qdd, delta = float(maximiser["f"]), float(maximiser["qdd_d"]), float(maximiser["Delta"])
    m = {n: np.atleast_1d(np.array(maximiser.get(n, 0.0), dtype=float)) for n in mem_names}
    if "fresh" in m:
        m["fresh"] = np.zeros(1)
    s_traj = []
    for i in range(steps):
        out = F(e, ed, 10.0 + i * h, f, qdd, *[m[n] for n in mem_names])
        s_val, u = float(out[0]), float(out[1])
        s_traj.append(s_val)
        for j, n in enumerate(mem_names):
            m[n] = np.array(out[2 + j]).ravel()
        e, ed = e + h * ed, ed + h * (f + g_val * u + delta - qdd)
    s_traj = np.array(s_traj)
    return s_traj, s_traj[:-1] * np.diff(s_traj) / h


def along_trajectory(result, controller: CascadeController, eta, channels=CHANNELS, gains=None) -> dict:
    """Reaching condition, V and V̇ along a simulated run, per channel (ṡ by finite differences).

    Parameters
    ----------
    result : SimulationResult
        A run that recorded ``s_<channel>`` (and ``khat_<channel>`` for an adaptive law).
    controller : CascadeController
        The controller flown (its gains set the boundary layer).
    eta : float
        The reaching margin η.
    channels : sequence of str
        The channels checked.
    gains : dict, optional
        The gains flown, if not the controller's.

    Returns
    -------
    dict
        Per channel: the boundary layer, the fraction of time outside it and of that where the condition
        holds, the worst violation and when, the reaching time and its bound ``|s(0)|/η``, the lumped
        disturbance measured (max, 99th percentile), ``V`` along the run, and for an adaptive law k̂'s final and
        largest values against ``k* = ρ₉₉ + η``.
    """
    h = result.h
    g_all = controller.gains(gains)
    out = {}
    for ch in channels:
        check_channel(ch)
        suffix, design = _loop(controller, ch)
        s = result[f"s_{ch}"]
        sdot = np.diff(s) / h
        s0 = s[:-1]
        eps = g_all.get(f"eps_{suffix}", 0.0)
        dead = g_all.get(f"dead_zone_{suffix}", design.adaptation.dead_zone) if design.adaptation else 0.0
        layer = max(eps, dead, 1e-3)
        R = s0 * sdot + eta * np.abs(s0)
        outside = np.abs(s0) > layer
        # lumped disturbance seen by the surface: measured ṡ minus the reaching law's value
        if design.adaptation:
            ksw = result[f"khat_{ch}"][:-1]
        else:
            ksw = g_all.get(f"k_{suffix}", 0.0)
        kind = design.reaching.kind
        sw = np.sign(s0) if kind == "sign" and eps == 0 else np.clip(s0 / max(eps, 1e-300), -1, 1)
        des = -g_all.get(f"ks_{suffix}", 0.0) * s0 - ksw * sw
        rho = float(np.max(np.abs(sdot - des)))
        rho_typical = float(np.percentile(np.abs(sdot - des), 99))
        worst_i = int(np.argmax(np.where(outside, R, -np.inf))) if outside.any() else None
        t_reach = reaching_time(result.t, s, layer)
        bound = abs(s[0]) / eta if eta > 0 else math.inf
        entry = {"layer": layer, "fraction_outside": float(outside.mean()),
                 "holds_fraction": float(np.mean(R[outside] <= 0)) if outside.any() else 1.0,
                 "worst_violation": float(R[worst_i]) if worst_i is not None else 0.0,
                 "worst_time": float(result.t[worst_i]) if worst_i is not None else None,
                 "reaching_time": t_reach, "reaching_bound": bound, "s0": float(s[0]),
                 "rho_measured_max": rho, "rho_measured_p99": rho_typical}
        V = 0.5 * s ** 2
        if design.adaptation:
            kh = result[f"khat_{ch}"]
            k_star = rho_typical + eta
            V = V + (kh - k_star) ** 2 / (2 * g_all[f"gamma_a_{suffix}"])
            above = np.nonzero(kh >= k_star)[0]
            entry.update({"khat_final": float(kh[-1]), "khat_max": float(kh.max()), "k_star": k_star,
                          "khat_reaches_k_star_at": float(result.t[above[0]]) if above.size else None})
        entry["V"] = V
        entry["Vdot"] = np.r_[np.diff(V) / h, np.nan]
        out[ch] = entry
    return out


#: along a flight, the reaching condition "holds except …" while it fails at most this fraction of the time
#: outside the boundary layer; beyond it, it is "violated"
HOLDS_EXCEPT = 0.10


def channel_verdict(entry, worst_case=None) -> str:
    """The plain-words verdict of one channel (:func:`along_trajectory`'s entry, and :func:`worst_case`'s
    maximum of ``R`` over the box if given).

    * Along the flight: *holds* (``s ṡ ≤ −η|s|`` at every step outside the boundary layer), *holds except
      X %* (fails at most :data:`HOLDS_EXCEPT` of that time), or *violated X %*. The worst point is named.
    * Over the box: *holds* when ``max R ≤ 0``, else *violated* with ``max R``.
    """
    fail = 1.0 - entry["holds_fraction"]
    where = (f"worst s·ṡ + η|s| = {entry['worst_violation']:.3g} at t = {entry['worst_time']:.3f} s"
             if entry.get("worst_time") is not None else "never outside the layer")
    if fail <= 0:
        text = "holds along the flight (every step outside the layer)"
    elif fail <= HOLDS_EXCEPT:
        text = f"holds except {fail:.1%} of the time outside the layer ({where})"
    else:
        text = f"violated {fail:.1%} of the time outside the layer ({where})"
    if worst_case is not None:
        text += ("; holds over the whole box" if worst_case <= 0 else
                 f"; violated somewhere in the box (max s·ṡ + η|s| = {worst_case:.3g})")
    return text


def load_box(path):
    """A box file (TOML): entries ``e, edot, mem, f, qdd_d, khat = [lo, hi]`` and optional ``rho``, ``eta``."""
    data = read_toml(path, "box")
    rho, eta = data.pop("rho", None), data.pop("eta", None)
    return data, rho, eta


def lyapunov_plot(result, report, channel):
    """s(t), V(t), V̇(t) and, for the adaptive law, k̂(t) against k* for one channel."""
    import matplotlib.pyplot as plt
    entry = report[channel]
    adaptive = "khat_final" in entry
    fig, axes = plt.subplots(4 if adaptive else 3, 1, sharex=True, figsize=(8, 8 if adaptive else 6.5))
    t = result.t
    axes[0].plot(t, result[f"s_{channel}"], lw=0.7)
    axes[0].axhspan(-entry["layer"], entry["layer"], color="0.9")
    axes[0].set_ylabel(f"s_{channel}")
    axes[1].semilogy(t, np.maximum(entry["V"], 1e-12), lw=0.7)
    axes[1].set_ylabel("V")
    vd = entry["Vdot"]
    axes[2].plot(t, vd, lw=0.5)
    axes[2].set_ylabel("V̇")
    # symlog so that the worst point is on the axis and the typical values stay readable
    finite = np.abs(vd[np.isfinite(vd)])
    if finite.size and finite.max() > 0:
        # linear up to the 95th percentile (or 1e-4 of the peak, so at most ~5 decades are logarithmic),
        # logarithmic beyond: the peaks stay on the axis
        axes[2].set_yscale("symlog", linthresh=max(float(np.percentile(finite, 95)), 1e-4 * float(finite.max())))
        i = int(np.nanargmax(vd))
        axes[2].plot(t[i], vd[i], "rv", ms=6, label=f"max V̇ = {vd[i]:.3g} at t = {t[i]:.2f} s")
        axes[2].legend(fontsize=8, loc="upper right")
    if adaptive:
        axes[3].plot(t, result[f"khat_{channel}"], label="k̂")
        axes[3].axhline(entry["k_star"], color="k", ls="--", lw=1, label="k* = ρ + η")
        axes[3].set_ylabel("k̂")
        axes[3].legend(fontsize=8)
    for a in axes:
        a.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    import textwrap
    fig.suptitle("\n".join(textwrap.wrap(f"Lyapunov check — {result.info.get('controller')}, channel {channel}: "
                                         "reaching condition " + channel_verdict(entry), 110)), fontsize=8)
    fig.tight_layout()
    return fig
