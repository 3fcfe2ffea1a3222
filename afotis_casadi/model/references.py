"""Reference trajectories as symbolic functions of time (derivations/01).

A :class:`Reference` holds ``r(t) = [x_d, y_d, z_d, ψ_d]`` as a CasADi expression in ``t``; its exact first
and second derivatives come from CasADi's AD of that expression (piecewise: the derivative of the active
piece; corners are the zero-measure jumps the reconstruction expects).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import ReferenceError_
from ..files import read_toml

REF_NAMES = ("x_d", "y_d", "z_d", "psi_d")


def piecewise(t, breaks, pieces):
    """``pieces[i]`` on ``[breaks[i-1], breaks[i])``; the last piece holds from ``breaks[-1]`` on."""
    if len(pieces) != len(breaks) + 1:
        raise ValueError("piecewise needs one more piece than breakpoints")
    expr = pieces[-1]
    for tb, piece in zip(reversed(breaks), reversed(pieces[:-1])):
        expr = ca.if_else(t < tb, piece, expr)
    return expr


@dataclasses.dataclass(frozen=True)
class Reference:
    """A reference path.

    Attributes
    ----------
    name : str
    duration : float
        Default run length in seconds.
    expr : callable
        ``expr(t) -> SX (4,)`` giving ``[x_d, y_d, z_d, ψ_d]`` for a symbolic ``t``.
    x0 : ndarray (12,)
        Initial plant state used with this reference.
    breaks : tuple
        Times where pieces change (for tests and plots).
    """
    name: str
    duration: float
    expr: object
    x0: np.ndarray
    breaks: tuple = ()

    def derivatives(self, t):
        """``(r, ṙ, r̈)`` as SX expressions of ``t`` (each 4×1)."""
        r = self.expr(t)
        rd = ca.jacobian(r, t)
        return r, rd, ca.jacobian(rd, t)

    def function(self) -> ca.Function:
        """``t → (r, ṙ, r̈)`` as a CasADi Function (each output ``[x_d, y_d, z_d, ψ_d]``)."""
        t = ca.SX.sym("t")
        r, rd, rdd = self.derivatives(t)
        return ca.Function(f"ref_{self.name}", [t], [r, rd, rdd], ["t"], ["r", "rdot", "rddot"])

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Numeric ``(r, ṙ, r̈)`` at the times ``t`` (arrays of shape (len(t), 4))."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        F = self.function().map(t.size)
        r, rd, rdd = F(t[None, :])
        return np.array(r).T, np.array(rd).T, np.array(rdd).T


def _at_rest(x, y, z=0.0, psi=0.0):
    x0 = np.zeros(12)
    x0[[0, 1, 2, 5]] = x, y, z, psi
    return x0


def r155() -> Reference:
    """The paper-like 155 s path (derivations/01, R155)."""
    zc = 1 + math.pi / 2
    w = 2 * math.pi / 30
    pi = math.pi
    breaks = (4 * pi, 20, 30, 40, 70, 80, 90, 100, 110, 130)

    def expr(t):
        s = ca.sin(w * (t - 40))
        xs = [0.5 * ca.cos(t / 2), 0.5, 0.25 * t - 4.5, 3, 2 + ca.cos(w * (t - 40)), 3, 3 - 0.3 * (t - 80), 0, 0, 0, 0]
        ys = [0.5 * ca.sin(t / 2), 0.25 * t - pi, 5 - pi, (5 - pi) - (5.5 - pi) * (t - 30) / 10, -0.5 + s,
              -0.5 + 0.25 * (t - 70), 2, 2 - 0.25 * (t - 90), -0.5 + 0.05 * (t - 100), 0, 0]
        zs = [1 + 0.125 * t, zc, zc, zc, zc + 0.5 * s, zc, zc, zc, zc + (1.5 - zc) * (t - 100) / 10, 1.5,
              1.5 * ca.exp(-0.2 * (t - 130))]
        psis = [0.5, 0.5, 0.5, 0.5, 0.5 + 0.5 * s, 0.5, 1.0, 0.0, 0.0, 0.3 * ca.sin(2 * pi * (t - 110) / 10), 0.0]
        return ca.vertcat(*(piecewise(t, breaks, [ca.SX(v) if not isinstance(v, ca.SX) else v for v in c])
                            for c in (xs, ys, zs, psis)))

    return Reference("R155", 155.0, expr, _at_rest(0.5, 0.0), breaks)


def l80() -> Reference:
    """Labbadi's 80 s path (derivations/01, L80). The reconstruction's constant 8.944 leaves a 6e-4 m step in z
    at t = 40."""
    pi = math.pi

    def expr(t):
        x = piecewise(t, (4 * pi, 20, 30), [0.5 * ca.cos(t / 2), 0.5, 0.25 * t - 4.5, 3])
        y = piecewise(t, (4 * pi, 20, 30, 40),
                      [0.5 * ca.sin(t / 2), 0.25 * t - pi, 5 - pi, (5 - pi) - (5.5 - pi) * (t - 30) / 10, -0.5])
        z = piecewise(t, (4 * pi, 40), [1 + 0.125 * t, 1 + pi / 2, ca.exp(-0.2 * t + 8.944)])
        return ca.vertcat(*(ca.SX(v) if not isinstance(v, ca.SX) else v for v in (x, y, z, 0.5)))

    return Reference("L80", 80.0, expr, _at_rest(0.5, 0.0), (4 * pi, 20, 30, 40))


def land() -> Reference:
    """Vertical landing (derivations/01, LAND): hover at (0, 0, 2) for 5 s, then exponential descent to 0.02 m."""
    def expr(t):
        z = piecewise(t, (5,), [2.0, 0.02 + 1.98 * ca.exp(-0.25 * (t - 5))])
        return ca.vertcat(ca.SX(0), ca.SX(0), z if isinstance(z, ca.SX) else ca.SX(z), ca.SX(0))

    return Reference("LAND", 40.0, expr, _at_rest(0.0, 0.0, 2.0), (5.0,))


def agile(step=1.0, speed=1.0, name="AGILE") -> Reference:
    """AGILE, the path of scenario S5 (derivations/01 choice: "a shorter agile path"), 28 s, starting in hover.

    Hover at (0, 0, 1) until 2 s; a waypoint step to (1, 0.5, 1.5) until 8 s; a step back to (1, 0, 1) until
    10 s; two laps of the circle ``(cos(t − 10), sin(t − 10), 1)`` (1 m at 1 rad/s: 1 m/s, 1 m/s²) until
    10 + 4π s; then hover at (1, 0, 1) with a yaw step ψ_d 0 → 0.5 rad at 24 s. Steps and the circle's
    start are deliberate jumps: what a flight controller gets from a waypoint planner.

    ``step`` scales the waypoint step (to ``(step, step/2, 1 + step/2)``) and ``speed`` the circle's rate
    (``speed`` m/s on the same 1 m circle, for the same 4π s): ``AGILE_FAST`` (1.6, 1.6) is the robust-tuning
    ensemble's large-and-fast member (derivations/08).
    """
    tc = 10 + 4 * math.pi
    # the circle's end point, where it hovers (exactly (1, 0) for whole laps)
    xe, ye = (1.0, 0.0) if speed == 1.0 else (math.cos(speed * 4 * math.pi), math.sin(speed * 4 * math.pi))

    def expr(t):
        x = piecewise(t, (2, 8, 10, tc), [0.0, step, 1.0, ca.cos(speed * (t - 10)), xe])
        y = piecewise(t, (2, 8, 10, tc), [0.0, step / 2, 0.0, ca.sin(speed * (t - 10)), ye])
        z = piecewise(t, (2, 8), [1.0, 1.0 + step / 2, 1.0])
        psi = piecewise(t, (24,), [0.0, 0.5])
        return ca.vertcat(x, y, z, psi)
    x0 = np.zeros(12)
    x0[2] = 1.0
    return Reference(name, 28.0, expr, x0, (2.0, 8.0, 10.0, tc, 24.0))


def smoothstep(t, t0, T):
    """The quintic ``0 → 1`` over ``[t0, t0 + T]`` (``10τ³ − 15τ⁴ + 6τ⁵``, zero slope and curvature at both ends)."""
    tau = ca.fmin(ca.fmax((t - t0) / T, 0), 1)
    return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)


def step(dx=0.5, dz=0.5, rise=1.0, name="STEP") -> Reference:
    """STEP, the actuators' edge (derivations/01): hover at (0, 0, 1), then at 1 s a move of ``dx`` forward and
    ``dz`` up smoothed over ``rise`` seconds (:func:`smoothstep`: a climb that asks for thrust and tilt at
    once), 6 s in all."""
    def expr(t):
        a = smoothstep(t, 1.0, rise)
        return ca.vertcat(dx * a, ca.SX(0), 1.0 + dz * a, ca.SX(0))
    x0 = np.zeros(12)
    x0[2] = 1.0
    return Reference(name, 6.0, expr, x0, (1.0, 1.0 + rise))


def yaw_step(angle=math.pi / 2, name="YAW90") -> Reference:
    """YAW90: hover at (0, 0, 1) and at 1 s a jump of ψ_d by ``angle`` (90°), 5 s in all: what the yaw
    torque allows (the time-optimal response is bang-bang at ``U4_max/I_z``)."""
    def expr(t):
        return ca.vertcat(ca.SX(0), ca.SX(0), ca.SX(1.0), piecewise(t, (1.0,), [0.0, angle]))
    x0 = np.zeros(12)
    x0[2] = 1.0
    return Reference(name, 5.0, expr, x0, (1.0,))


BUILTIN = {"R155": r155, "L80": l80, "LAND": land, "AGILE": agile,
           "AGILE_FAST": lambda: agile(1.6, 1.6, "AGILE_FAST"), "STEP": step, "YAW90": yaw_step}


def builtin(name: str) -> Reference:
    """The builtin reference ``name`` (:data:`BUILTIN`: R155, L80, LAND, AGILE, AGILE_FAST, STEP, YAW90), or an
    error naming the known ones."""
    try:
        return BUILTIN[name]()
    except KeyError:
        raise ReferenceError_(f"unknown reference {name!r} (known: {', '.join(BUILTIN)})") from None


#: the most waypoints a reference may have (the symbolic path is a piecewise expression with one piece each)
MAX_WAYPOINTS = 2000


def waypoints(points, name="waypoints") -> Reference:
    """Piecewise-linear reference through waypoints, held before the first and after the last.

    ``points`` is a sequence of mappings with keys ``t``, ``x``, ``y``, ``z`` and optional ``psi`` (0).
    The run lasts until the last waypoint; the vehicle starts at rest on the ground below the first one.
    """
    if isinstance(points, (list, tuple)) and len(points) > MAX_WAYPOINTS:
        raise ReferenceError_(f"a waypoint reference may have at most {MAX_WAYPOINTS:,} waypoints, got "
                              f"{len(points):,} (each is a piece of the symbolic path)")
    if not isinstance(points, (list, tuple)) or len(points) < 2:
        raise ReferenceError_(f"a waypoint reference needs at least 2 [[waypoint]] entries, got "
                              f"{len(points) if isinstance(points, (list, tuple)) else points!r}")
    allowed = {"t", "x", "y", "z", "psi"}
    rows = []
    for i, wp in enumerate(points):
        if not isinstance(wp, dict):
            raise ReferenceError_(f"waypoint {i} must be a table, got {wp!r}")
        extra = sorted(set(wp) - allowed)
        if extra:
            raise ReferenceError_(f"waypoint {i}: unknown key {extra[0]!r} (known: t, x, y, z, psi)")
        row = []
        for key in ("t", "x", "y", "z", "psi"):
            if key not in wp:
                if key == "psi":
                    row.append(0.0)
                    continue
                raise ReferenceError_(f"waypoint {i}: missing key {key!r}")
            v = wp[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ReferenceError_(f"waypoint {i}: {key} must be a finite number, got {v!r}")
            row.append(float(v))
        rows.append(row)
    data = np.array(rows)
    tt = data[:, 0]
    bad = np.nonzero(np.diff(tt) <= 0)[0]
    if bad.size:
        k = int(bad[0]) + 1
        raise ReferenceError_(f"waypoint times must increase: waypoint {k} has t = {tt[k]:g} after t = {tt[k-1]:g}")
    if tt[0] < 0:
        raise ReferenceError_(f"waypoint times must be >= 0, got t = {tt[0]:g}")

    def expr(t):
        cols = []
        for j in range(1, 5):
            v = data[:, j]
            segs = [ca.SX(v[0])]
            for k in range(len(tt) - 1):
                slope = (v[k + 1] - v[k]) / (tt[k + 1] - tt[k])
                segs.append(v[k] + slope * (t - tt[k]))
            segs.append(ca.SX(v[-1]))
            cols.append(piecewise(t, tuple(tt), segs))
        return ca.vertcat(*cols)

    return Reference(name, float(tt[-1]), expr, _at_rest(data[0, 1], data[0, 2], 0.0, data[0, 4]), tuple(tt))


def from_toml(path) -> Reference:
    """Load a waypoint reference: an array of ``[[waypoint]]`` tables with ``t, x, y, z, psi``."""
    path = Path(path)
    data = read_toml(path, "reference", ReferenceError_)
    extra = sorted(set(data) - {"waypoint"})
    if extra:
        raise ReferenceError_(f"{str(path)!r}: unknown top-level key {extra[0]!r} (expected [[waypoint]] tables)")
    if "waypoint" not in data:
        raise ReferenceError_(f"{str(path)!r}: no [[waypoint]] tables")
    return waypoints(data["waypoint"], name=path.stem)
