"""Measurement handling of a flight controller (derivations/01, "Measurement filter"): a low-pass filter of the
velocities and angular rates the surfaces use, a complementary filter of the positions and angles, and a
model-based observer of the velocities and rates.

A flight controller does not differentiate noisy measurements raw: the velocities ``ẋ, ẏ, ż`` (position
loop) and the Euler-angle rates ``φ̇, θ̇, ψ̇`` (attitude loop) pass through a low-pass filter at the control
rate before they form ``ė``. Per loop the cutoff ``f_c`` (Hz) is a gain (``fc_pos``, ``fc_att``; 0 = off,
the measurement itself), the order a setting:

* order 1: ``H(s) = ω_c/(s + ω_c)``;
* order 2 (Butterworth): ``H(s) = ω_c²/(s² + √2 ω_c s + ω_c²)``;

discretised by Tustin's rule with the cutoff pre-warped (``K = tan(π f_c T_c)``), so the discrete filter has
exactly the gain ``1/√2`` at ``f_c`` and a zero at the Nyquist frequency ``1/(2 T_c)``; ``f_c`` must lie below
it. Realised in transposed direct form II, state zero (the vehicle starts at rest):

    order 1:  b0 = K/(1 + K),          a1 = (K − 1)/(K + 1)
    order 2:  b0 = K²/(1 + √2K + K²),  b1 = 2 b0,  a1 = 2(K² − 1)/(1 + √2K + K²),  a2 = (1 − √2K + K²)/(1 + √2K + K²)
    y = b0 u + z1;  z1⁺ = b1 u − a1 y + z2;  z2⁺ = b0 u − a2 y          (order 1: z1⁺ = b0 u − a1 y)

The positions and angles themselves (the ``e`` of every surface) come from a complementary filter of the
measured value ``q_m`` and the measured rate ``v_m`` (the raw one: its noise is integrated, not amplified),
with the crossover ``f_e`` (Hz) a gain per loop (``fe_pos``, ``fe_att``; 0 = off, the measurement itself):

    q̂_k = z_k + k_e (q_m,k − z_k),   z_{k+1} = q̂_k + T_c v_m,k,   k_e = 1 − e^{−2π f_e T_c}

(``H(s) ≈ ω_e/(s + ω_e)`` on ``q_m`` plus ``1/(s + ω_e)`` on ``v_m``: unit gain at DC, exact for motion at
constant rate). The first step takes ``q̂ = q_m`` (a flag in the memory turns the gain to 1, and the prediction
starts at 0), so the estimate starts where the vehicle is. A flight controller's attitude estimator does the
same with the gyro and the accelerometer or a motion-capture fix; without it the angle noise reaches the
torques through the surfaces' proportional terms.

The velocities and rates may instead come from a **model-based observer** (beyond the reconstruction,
derivations/01), with the crossover ``f_o`` (Hz) a gain per loop (``fo_pos``, ``fo_att``; 0 = off). A low-pass
filter lags the motion it smooths; the observer predicts the motion from the command the controller itself sends
(the model's acceleration ``a(x̂, U)``, derivations/01) and takes only the slow part from the measurement ``v_m``,
with a disturbance estimate
``d̂`` so a steady unknown acceleration (wind, drag, a wrong mass) leaves no bias:

    ν_k = v_m,k − z_k,   v̂_k = z_k + k1 ν_k,   d̂_{k+1} = d̂_k + k2 ν_k,
    z_{k+1} = v̂_k + T_c (a(x̂_k, U_k) + d̂_{k+1}),   k1 = 1 − p²,  k2 = (1 − p)²/T_c,  p = e^{−2π f_o T_c}

Its estimation error obeys ``ε⁺ = [[1 − k1 − T_c k2, T_c], [−k2, 1]] ε`` (velocity and disturbance errors), whose
characteristic polynomial ``λ² − 2pλ + p²`` has the double pole ``p``: critically damped at ``f_o``, zero
steady-state error for a constant disturbance. The measurement enters with ``k1`` (0.05 at 2 Hz and 500 Hz),
so its white noise reaches the surfaces twenty times smaller, without the lag of a 2 Hz low-pass. On the
first step ``v̂ = v_m``. With a low-pass on too (``fc``), it filters the observer's estimate.

The disturbance estimate may also enter the law (``dc_pos``, ``dc_att`` ∈ [0, 1], 0 = off): the drift the
derivation sees becomes ``f + κ d̂``, so the equivalent control cancels the share ``κ`` of what the observer
has estimated, and the switching term is left with the rest (disturbance-observer-based SMC).
"""
from __future__ import annotations

import math

import casadi as ca

from ..errors import ParameterError
from .gains import NONNEGATIVE, GainSpec

ORDERS = (1, 2)
#: the observer's memory per loop: the predictions of 3 velocities (or rates) and 3 disturbance estimates
OBSERVER_STATES = 6
#: the complementary filter's memory: the predictions of 3 positions and 3 angles, and the started flag
ESTIMATE_STATES = 7


class MeasurementFilter:
    """Per-loop low-pass filter of the measured derivative signals (module docstring).

    Parameters
    ----------
    order : 1 or 2 (Butterworth).
    """
    gain = GainSpec("fc", **NONNEGATIVE, tunable=False, default=0.0, switch=True,
                    doc="cutoff (Hz) of the measurement low-pass on the loop's rates (0: off)")
    estimate_gain = GainSpec("fe", **NONNEGATIVE, tunable=False, default=0.0, switch=True,
                             doc="crossover (Hz) of the complementary filter of the loop's positions or angles "
                                 "with its rates (0: off)")
    observer_gain = GainSpec("fo", **NONNEGATIVE, tunable=False, default=0.0, switch=True,
                             doc="crossover (Hz) of the model-based observer of the loop's rates, from the "
                                 "commanded acceleration (0: off)")
    compensation_gain = GainSpec("dc", lower=0.0, upper=1.0, closed_lower=True, closed_upper=True, tunable=False,
                                 default=0.0, switch=True,
                                 doc="share of the observer's disturbance estimate d̂ the law treats as known "
                                     "drift (0: none; needs fo)")
    #: the gains per loop, in gain-vector order
    gains = (gain, estimate_gain, observer_gain, compensation_gain)

    def __init__(self, order: int = 2):
        if isinstance(order, bool) or order not in ORDERS:
            raise ParameterError(f"measurement filter order must be 1 or 2, got {order!r}")
        self.order = int(order)

    def n_state(self, n: int) -> int:
        """States for ``n`` filtered signals."""
        return self.order * n

    def coefficients(self, fc, T):
        """``(b0, b1, a1, a2)`` of the discrete filter at cutoff ``fc`` (Hz, number or SX) and period ``T``."""
        K = ca.tan(math.pi * fc * T)
        if self.order == 1:
            b0 = K / (1 + K)
            return b0, b0, (K - 1) / (K + 1), 0
        norm = 1 / (1 + math.sqrt(2) * K + K ** 2)
        b0 = K ** 2 * norm
        return b0, 2 * b0, 2 * (K ** 2 - 1) * norm, (1 - math.sqrt(2) * K + K ** 2) * norm

    def step(self, z, u, fc, T):
        """``(y, z⁺)``: the filtered signal now (``u`` itself when ``fc = 0``) and the next filter state (0 while
        the filter is off)."""
        n = u.numel()
        b0, b1, a1, a2 = self.coefficients(fc, T)
        z1 = z[0:n]
        y = b0 * u + z1
        if self.order == 1:
            z_next = b0 * u - a1 * y
        else:
            z2 = z[n:2 * n]
            z_next = ca.vertcat(b1 * u - a1 * y + z2, b0 * u - a2 * y)
        # off (fc = 0): the state rests at 0, so a generated step with the filter off stores constants instead
        # of updating a state nothing reads
        on = fc > 0
        return ca.if_else(on, y, u), ca.if_else(on, z_next, ca.SX.zeros(z_next.shape))

    @staticmethod
    def estimate(z, started, q, v, fe, T):
        """``(q̂, z⁺)``: the complementary filter's estimate of ``q`` now (``q`` itself when ``fe = 0`` or on the
        first step, ``started = 0``) and its next prediction (module docstring; 0 while the filter is off)."""
        k_e = 1 - ca.exp(-2 * math.pi * fe * T)
        # one scalar gain, 1 on the first step: then z = 0 (the initial memory) and z + 1·(q − 0) is q exactly;
        # no select a signal (a generated step with the estimate on pays 5 operations a signal)
        gain = 1 - started * (1 - k_e)
        on = fe > 0
        q_hat = ca.if_else(on, z + gain * (q - z), q)
        # off: the prediction rests at 0, so a generated step with the estimate off stores constants
        return q_hat, ca.if_else(on, q_hat + T * v, ca.SX.zeros(q.shape))

    @staticmethod
    def observer_gains(fo, T):
        """``(k1, k2)`` of the observer at crossover ``fo`` (Hz) and period ``T`` (module docstring)."""
        p = ca.exp(-2 * math.pi * fo * T)
        return 1 - p ** 2, (1 - p) ** 2 / T

    @classmethod
    def observe(cls, z, started, v, fo, T):
        """``(v̂, d̂⁺)``: the observer's estimate of the rates ``v`` now (``v`` itself when ``fo = 0`` or on the
        first step) and its next disturbance estimate; ``z`` holds the prediction and ``d̂``."""
        n = v.numel()
        k1, k2 = cls.observer_gains(fo, T)
        nu = v - z[0:n]
        on = fo > 0
        v_hat = ca.if_else(on, z[0:n] + (1 - started * (1 - k1)) * nu, v)
        return v_hat, ca.if_else(on, z[n:2 * n] + started * k2 * nu, ca.SX.zeros(n))

    @staticmethod
    def predict(v_hat, d_next, acc, fo, T):
        """The observer's next memory ``[z⁺, d̂⁺]``, ``z⁺ = v̂ + T (a + d̂⁺)`` (0 while it is off)."""
        z_next = ca.vertcat(v_hat + T * (acc + d_next), d_next)
        return ca.if_else(fo > 0, z_next, ca.SX.zeros(z_next.shape))

    def describe(self) -> str:
        """One line: the filter's order and discretisation."""
        kind = "Butterworth" if self.order == 2 else "first order"
        return f"measurement low-pass: order {self.order} ({kind}), Tustin; complementary filter of the " \
               f"positions and angles; model-based observer of the velocities and rates"


def check_cutoff(name: str, fc: float, period: float):
    """Refuse a cutoff (or crossover) at or above the Nyquist frequency ``1/(2 T_c)`` of the control rate."""
    nyquist = 0.5 / period
    if fc >= nyquist:
        what = {"fe_": "complementary filter crossover", "fo_": "observer crossover"}.get(
            name[:3], "measurement filter cutoff")
        raise ParameterError(f"{what} {name} = {fc:g} Hz is at or above the Nyquist frequency "
                             f"{nyquist:g} Hz of the {1 / period:g} Hz control rate")
