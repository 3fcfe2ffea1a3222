"""Oustaloup and refined Oustaloup approximations of ``s^f`` and their realisation as a cascade of exact
integrators, first-order sections and exact differentiators (:class:`SectionOperator`)."""
from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from ..errors import ParameterError
from .base import (
    DISCRETISATIONS,
    Operator,
    _check_band,
    _check_h,
    _check_N,
    _check_order,
    _is_one,
    _is_symbolic,
    _is_zero,
    split_order,
)


def oustaloup(r, N=2, band=(0.02, 50.0)):
    """Oustaloup approximation of ``s^r`` (FOMCON convention, derivations/02 item 2).

    ``s^r ≈ ωh^r Π_{k=−N..N} (s + ω'_k)/(s + ω_k)``, ``ω'_k = ωb μ^{(k+N+(1−r)/2)/(2N+1)}``,
    ``ω_k = ωb μ^{(k+N+(1+r)/2)/(2N+1)}``, ``μ = ωh/ωb``. DC gain ``ωb^r``.

    Parameters
    ----------
    r : float
        The order.
    N : int
        2N + 1 zero/pole pairs.
    band : (float, float)
        [ωb, ωh] in rad/s.

    Returns
    -------
    gain : float
    zeros, poles : ndarray
        Of the sections ``(s + zeros_i)/(s + poles_i)``.
    """
    r = _check_order(r)
    N = _check_N(N)
    wb, wh = _check_band(band)
    mu = wh / wb
    if _is_symbolic(r):  # same formulas, kept as CasADi expressions of the order (tunable α)
        zeros = [wb * mu ** ((k + N + (1 - r) / 2) / (2 * N + 1)) for k in range(-N, N + 1)]
        poles = [wb * mu ** ((k + N + (1 + r) / 2) / (2 * N + 1)) for k in range(-N, N + 1)]
        return wh ** r, zeros, poles
    k = np.arange(-N, N + 1)
    zeros = wb * mu ** ((k + N + (1 - r) / 2) / (2 * N + 1))
    poles = wb * mu ** ((k + N + (1 + r) / 2) / (2 * N + 1))
    return wh ** r, zeros, poles


def refined_oustaloup(r, N=2, band=(0.02, 50.0), b=10.0, d=9.0, correction=False):
    """Refined (modified) Oustaloup approximation of ``s^r`` (Xue et al.; FOMCON ``new_fod``; derivations/02 item 3).

    ``(d ωh/b)^r (d s² + b ωh s)/(d(1−r) s² + b ωh s + d r) · Π (s + ω'_k)/(s + ω_k)``. Mid-band it equals
    ``(d/b)^r s^r`` (−0.46 dB at r = 0.5). Only valid for 0 < r < 1 (for r < 0 a pole moves to the right
    half-plane).

    Parameters
    ----------
    r : float
        The order, in (0, 1).
    N : int
        2N + 1 zero/pole pairs.
    band : (float, float)
        [ωb, ωh] in rad/s.
    b, d : float
        The refinement's weights (Xue et al.'s 10 and 9).
    correction : bool
        Multiply by ``(b/d)^r`` to remove the mid-band bias.

    Returns
    -------
    gain : float
    zeros, poles : ndarray
        Of first-order sections (the quadratic factor split into two).
    """
    r = _check_order(r)
    if not _is_symbolic(r) and not 0 < r < 1:
        raise ParameterError(f"refined Oustaloup approximates s^r only for 0 < r < 1, got r = {r!r} "
                             "(operator() splits other orders into an exact integer part and a fraction)")
    _, zeros, poles = oustaloup(r, N, band)
    wb, wh = _check_band(band)
    # d(1−r)s² + bωh s + dr = d(1−r)(s + q1)(s + q2); numerator d s (s + bωh/d)
    a2, a1, a0 = d * (1 - r), b * wh, d * r
    disc = ca.sqrt(a1 ** 2 - 4 * a2 * a0)
    q = [(a1 - disc) / (2 * a2), (a1 + disc) / (2 * a2)]
    gain = (d * wh / b) ** r * d / a2
    if correction:
        gain = gain * (b / d) ** r
    if _is_symbolic(r):
        return gain, list(zeros) + [0.0, b * wh / d], list(poles) + q
    return gain, np.concatenate([zeros, [0.0, b * wh / d]]), np.concatenate([poles, q])


@dataclasses.dataclass
class _Block:
    """One first-order block in discrete form, with the map back to its continuous state.

    Discrete: ``y = cd x + dd v``, ``x⁺ = ad x + bd v``; continuous state ``ξ = m x + n v`` with
    ``ξ̇ = a ξ + b v``, ``y = c ξ + d v``. ``kind`` is "section", "lowpass" (a strictly proper section),
    "integrator" or "difference".
    """
    kind: str
    a: float
    b: float
    c: float
    d: float
    ad: float
    bd: float
    cd: float
    dd: float
    m: float
    n: float


def _discretise(a, b, c, d, h, method, kind):
    """Closed-form discretisation of the scalar block ``ξ̇ = aξ + bv``, ``y = cξ + dv``.

    Written out (not ``control.c2d``) so the coefficients stay CasADi expressions when the order is a
    symbol; the tests check them against python-control's ``c2d``. Tustin is scipy's bilinear form
    (``ad = (1 + ah/2)/(1 − ah/2)``, ``bd = hb/(1 − ah/2)``, ``cd = c/(1 − ah/2)``,
    ``dd = d + (h/2) c b/(1 − ah/2)``); ZOH is exact (``ad = e^{ah}``, ``bd = b(e^{ah} − 1)/a``).
    """
    if method == "zoh":
        ead = ca.exp(a * h)
        bd = b * h if (not _is_symbolic(a) and a == 0) else b * (ead - 1) / a
        return _Block(kind, a, b, c, d, ead, bd, c, d, 1.0, 0.0)
    den = 1 - a * h / 2
    return _Block(kind, a, b, c, d, (1 + a * h / 2) / den, h * b / den, c / den, d + (h / 2) * c * b / den,
                  1.0 / den, (h / 2) * b / den)


@dataclasses.dataclass
class SectionOperator(Operator):
    """``D^r`` as exact integrators, a cascade of first-order sections, and exact differentiators.

    Parameters
    ----------
    order : r (any real).
    h : step (s).
    method : "oustaloup" or "refined" (the approximation of the fractional part).
    N, band : Oustaloup order and band [ωb, ωh] (rad/s).
    discretisation : "tustin" or "zoh" (per block).
    correction : refined only — remove the (d/b)^r mid-band bias.
    integer_part : required when ``order`` is a CasADi symbol (e.g. a tunable α): the integer part ``n``
        of the split, the fraction ``order − n`` being assumed in (0, 1) (its gain domain guarantees it).
    """
    order: float
    h: float
    method: str = "refined"
    N: int = 2
    band: tuple = (0.02, 50.0)
    discretisation: str = "tustin"
    correction: bool = False
    integer_part: int | None = None

    def __post_init__(self):
        self.order, self.h = _check_order(self.order), _check_h(self.h)
        if self.method not in ("oustaloup", "refined"):
            raise ParameterError(f"unknown approximation {self.method!r} (known: oustaloup, refined)")
        if self.discretisation not in DISCRETISATIONS:
            raise ParameterError(f"unknown discretisation {self.discretisation!r} (known: tustin, zoh)")
        self.N, self.band = _check_N(self.N), _check_band(self.band)
        if _is_symbolic(self.order):
            if self.integer_part is None:
                raise ParameterError("a symbolic order needs its integer_part")
            self.n_int_part, self.fraction = int(self.integer_part), self.order - int(self.integer_part)
        else:
            self.n_int_part, self.fraction = split_order(self.order)
        self.symbolic = _is_symbolic(self.fraction)
        if self.symbolic or self.fraction > 0:
            approx = oustaloup if self.method == "oustaloup" else refined_oustaloup
            kw = dict(correction=self.correction) if self.method == "refined" else {}
            self.gain, self.zeros, self.poles = approx(self.fraction, self.N, self.band, **kw)
        else:
            self.gain, self.zeros, self.poles = 1.0, np.zeros(0), np.zeros(0)
        n_integrators = max(-self.n_int_part, 0)
        self.n_differences = max(self.n_int_part, 0)
        pairs = list(zip(self.zeros, self.poles))
        # The refined approximation has a zero at s = 0: an exact integrator in front of it would be cancelled
        # (an unobservable state that grows with ∫u and costs float32 its resolution), so 1/s · s/(s + p) is
        # built as the one block 1/(s + p) — the same transfer function (and, with Tustin, the same discrete one).
        zero_at_0 = [i for i, (z, _) in enumerate(pairs) if not _is_symbolic(z) and z == 0]
        self.cancelled = bool(n_integrators and zero_at_0)
        lowpass = []
        if self.cancelled:
            n_integrators -= 1
            lowpass = [_discretise(-pairs.pop(zero_at_0[0])[1], 1.0, 1.0, 0.0, self.h, self.discretisation,
                                   "lowpass")]
        self.blocks = [_discretise(0.0, 1.0, 1.0, 0.0, self.h, self.discretisation, "integrator")
                       for _ in range(n_integrators)]
        self.blocks += lowpass
        self.blocks += [_discretise(-p, 1.0, z - p, 1.0, self.h, self.discretisation, "section")
                        for z, p in pairs]
        self.n_integrators = n_integrators
        self.n_state = len(self.blocks) + self.n_differences
        # the exact integrators and the merged 1/(s + p) (its pole is the band's slowest): the blocks that wind up
        self.integrating_states = tuple(range(n_integrators + (1 if self.cancelled else 0)))

    @property
    def exact(self):
        """True for integer orders: no approximation involved."""
        return not self.symbolic and self.fraction == 0

    def _numeric(self, what):
        if self.symbolic:
            raise ParameterError(f"{what} needs a numeric order; this operator's order is symbolic")

    def describe(self):
        fmt = (lambda v: str(v)) if self.symbolic else (lambda v: f"{v:g}")
        parts = []
        n_int = self.n_integrators
        if n_int:
            parts.append(f"{n_int} exact integrator(s)")
        if self.cancelled:
            parts.append("1/s merged with the approximation's zero at s = 0 into 1/(s + p)")
        if self.symbolic or self.fraction:
            parts.append(f"{self.method} s^{fmt(self.fraction)}, N = {self.N} ({len(self.zeros)} sections) on "
                         f"[{self.band[0]:g}, {self.band[1]:g}] rad/s")
        if self.n_differences:
            parts.append(f"{self.n_differences} exact differentiator(s) (backward difference)")
        return f"D^{fmt(self.order)} = " + (" → ".join(parts) if parts else "identity") + \
            f", {self.discretisation} at h = {self.h:g} s"

    def _scaled_blocks(self):
        """Per block ``(a_d, c_y, d_y, scale)`` of the form the step runs: the state ``z = x/scale`` with
        ``scale = b_d·g`` (``g`` the approximation's gain where it enters, else 1), so ``z⁺ = a_d z + v`` and
        ``y = c_y z + d_y v`` — one multiply fewer a block (two where the gain enters) than ``x⁺ = a_d x + b_d v``,
        ``y = c_d x + d_d v``; the same outputs to rounding."""
        n_int = self.n_integrators
        out = []
        for i, blk in enumerate(self.blocks):
            g = self.gain if i == n_int else 1.0
            scale = blk.bd * g
            out.append((blk.ad, blk.cd * scale, blk.dd * g, scale))
        return out

    def step(self, x, u):
        X, v = self._rows(x, u)
        rows = []
        for i, (ad, cy, dy, _) in enumerate(self._scaled_blocks()):
            zi = X[i, :]
            rows.append(zi + v if _is_one(ad) else ad * zi + v)
            v = cy * zi if _is_zero(dy) else cy * zi + dy * v
        if self.blocks and self.n_integrators == len(self.blocks):
            v = self.gain * v
        for j in range(self.n_differences):
            mem = X[len(self.blocks) + j, :]
            rows.append(v)
            v = (v - mem) / self.h
        x_next = ca.vec(ca.vertcat(*rows)) if rows else ca.SX(0, 1)
        return x_next, v.T

    @property
    def needs_udot(self):
        """True when the output has a direct term from ``u̇`` (the first block is biproper)."""
        return self.n_differences == 0 and bool(self.blocks) and not _is_zero(self.derivative_weights()[2])

    def derivative(self, x, u, udot=None):
        """``ẏ`` by the chain rule through the blocks: integrator ``ξ̇ = v``; section
        ``ξ̇ = −p ξ + v``, ``ẏ = (z − p) ξ̇ + v̇`` — with ``ξ`` the continuous state of each discrete block.

        ``ẏ`` is linear in the block states, the input and its derivative, so it is evaluated as
        ``Σ wᵢ xᵢ + w_u u + w_u̇ u̇`` with the weights of :meth:`derivative_weights`: one multiply-add a
        block instead of six on the MCU, the same value to rounding.
        """
        if self.n_differences:
            raise ParameterError(f"the derivative rule of D^{self.order:g} would need higher input "
                                 "derivatives; orders > 1 are not supported by the derivation engine")
        X, v = self._rows(x, u)
        if not self.blocks:
            if udot is None:
                raise ParameterError("the identity operator's derivative needs u̇")
            return self.gain * udot
        wx, wu, wudot = self.derivative_weights()
        if not _is_zero(wudot) and udot is None:
            raise ParameterError(f"the derivative of {self.describe()} needs u̇ (it is biproper)")
        dy = wu * v
        for i, w in enumerate(wx):
            if not _is_zero(w):
                dy = dy + w * X[i, :]
        if not _is_zero(wudot):
            dy = dy + wudot * ca.reshape(udot, 1, v.numel())
        return dy.T

    def derivative_weights(self):
        """``(w_z, w_u, w_u̇)`` with ``ẏ = Σ w_z[i] z_i + w_u u + w_u̇ u̇``, ``z_i`` the states the step keeps.

        Propagated through the cascade as coefficients of ``(x, u, u̇)``: a block with input ``v`` has the
        discrete output ``c_d x + d_d v`` and the output derivative ``c a m x + c (a n + b) v + d v̇``.
        """
        nb = len(self.blocks)
        n_int = self.n_integrators
        V, Vu = [0.0] * nb, 1.0                  # v = Σ V[j] x_j + Vu u
        D, Du, Dud = [0.0] * nb, 0.0, 1.0        # v̇ = Σ D[j] x_j + Du u + Dud u̇
        for i, blk in enumerate(self.blocks):
            if i == n_int:
                V, Vu = [self.gain * c for c in V], self.gain * Vu
                D, Du, Dud = [self.gain * c for c in D], self.gain * Du, self.gain * Dud
            k_x, k_v = blk.c * blk.a * blk.m, blk.c * (blk.a * blk.n + blk.b)
            D = [k_v * cv + blk.d * cd for cv, cd in zip(V, D)]
            D[i] = D[i] + k_x
            Du, Dud = k_v * Vu + blk.d * Du, blk.d * Dud
            V = [blk.dd * c for c in V]
            V[i] = V[i] + blk.cd
            Vu = blk.dd * Vu
        if n_int == nb:
            D, Du, Dud = [self.gain * c for c in D], self.gain * Du, self.gain * Dud
        D = [c * blk[3] for c, blk in zip(D, self._scaled_blocks())]   # x_i = scale_i z_i
        return D, Du, Dud

    def continuous_response(self, omega):
        """Response of the continuous realisation (before discretisation), exact integer parts included."""
        self._numeric("continuous_response")
        s = 1j * np.asarray(omega, dtype=float)
        H = self.gain * np.ones_like(s)
        for z, p in zip(self.zeros, self.poles):
            H = H * (s + z) / (s + p)
        return H * s ** self.n_int_part

    def frequency_response(self, omega):
        self._numeric("frequency_response")
        zinv = np.exp(-1j * np.asarray(omega, dtype=float) * self.h)
        H = self.gain * np.ones_like(zinv)
        for blk in self.blocks:
            H = H * (blk.dd + blk.cd * blk.bd * zinv / (1 - blk.ad * zinv))
        return H * ((1 - zinv) / self.h) ** self.n_differences

    def apply(self, signal):
        import scipy.signal
        self._numeric("apply")
        v = np.asarray(signal, dtype=float)
        n_int = self.n_integrators
        for i, blk in enumerate(self.blocks):
            if i == n_int:
                v = self.gain * v
            v = scipy.signal.lfilter([blk.dd, blk.cd * blk.bd - blk.dd * blk.ad], [1.0, -blk.ad], v)
        if n_int == len(self.blocks):
            v = self.gain * v
        for _ in range(self.n_differences):
            v = np.diff(v, prepend=0.0) / self.h
        return v
