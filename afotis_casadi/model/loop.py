"""What a flight controller's loop adds to the plant (derivations/01): sampling, delay and sensor noise.

- **Sampling**: the controller runs every ``T_c = n h`` (``n`` whole) and its command is held (zero-order
  hold) between runs; its discretisation (operators, command filter, adaptive law) uses ``T_c``.
- **Delay**: a command computed at control instant ``j`` is applied at instant ``j + n_d`` (a transport /
  computation delay of ``n_d T_c``); before the first command arrives the hover command is applied.
- **Sensing**: the controller sees ``x + v``, ``v`` white Gaussian per group (position, velocity, attitude,
  rates; σ in m, m/s, rad, rad/s), plus an optional gyro bias random walk ``b_{k+1} = b_k + σ_b √h ξ_k``
  on the rates. Attitude and rate noise act on the Euler angles and their rates (near hover the rates
  are the body rates).

Everything is data of the rolled-out graph: a tick column (1 at control instants) and the 12 noise columns
are per-step inputs, so one graph serves every seed.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import ParameterError

#: the largest step accepted: a quadrotor's attitude loop needs tens of samples per 100 ms
MAX_STEP = 0.02
#: the smallest: 1 MHz, beyond any flight controller's loop (and far above float32's resolution of time)
MIN_STEP = 1e-6


def check_step(h):
    """Refuse a step size outside ``[MIN_STEP, MAX_STEP]`` (or not a finite number)."""
    if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h) or h <= 0:
        raise ParameterError(f"step size h must be a finite number > 0, got {h!r}")
    if h > MAX_STEP:
        raise ParameterError(f"step size h = {h!r} s is too coarse for a quadrotor's attitude dynamics "
                             f"(at most {MAX_STEP:g} s)")
    if h < MIN_STEP:
        raise ParameterError(f"step size h = {h!r} s is below {MIN_STEP:g} s (a 1 MHz loop), the finest "
                             f"supported")


def _sigma(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise ParameterError(f"sensor noise {name} must be a finite number >= 0, got {v!r}")
    return float(v)


@dataclasses.dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the measurement noise per group, and the gyro bias random-walk intensity.

    Defaults (:data:`TYPICAL`): motion capture gives position to about 1 mm and, differentiated and filtered,
    velocity to about 1 cm/s; an onboard attitude estimate is good to about 0.2° (3.5 mrad); a MEMS gyro
    such as the Crazyflie 2.1's BMI088 has a noise density of 0.014 °/s/√Hz, about 0.2 °/s (3.5 mrad/s)
    RMS over a 250 Hz band, and a bias random walk of the order of 1e-4 rad/s/√s.
    """
    position: float = 0.0
    velocity: float = 0.0
    attitude: float = 0.0
    rates: float = 0.0
    gyro_bias_rw: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _sigma(f.name, getattr(self, f.name)))

    def sigmas(self) -> np.ndarray:
        """σ of the 12 state components, in state order."""
        return np.repeat([self.position, self.attitude, self.velocity, self.rates], 3)

    def realise(self, n: int, h: float, seed: int) -> np.ndarray:
        """The ``(n, 12)`` noise added to the state the controller sees, seeded.

        The draw comes from the fourth child of ``SeedSequence(seed)`` (the disturbances use the first three),
        so switching noise on never changes any disturbance draw.
        """
        rng = np.random.default_rng(np.random.SeedSequence(int(seed)).spawn(4)[3])
        v = rng.standard_normal((n, 12)) * self.sigmas()
        if self.gyro_bias_rw > 0:
            steps = rng.standard_normal((n, 3)) * (self.gyro_bias_rw * math.sqrt(h))
            v[:, 9:12] += np.cumsum(steps, axis=0) - steps  # b_0 = 0
        return v


TYPICAL = SensorNoise(position=1e-3, velocity=1e-2, attitude=3.5e-3, rates=3.5e-3, gyro_bias_rw=1e-4)


@dataclasses.dataclass(frozen=True)
class LoopSettings:
    """Control period (``None``: every plant step), delay in control periods, and sensor noise."""
    control_period: float | None = None
    delay: int = 0
    noise: SensorNoise | None = None

    def __post_init__(self):
        if self.control_period is not None:
            v = self.control_period
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ParameterError(f"control period T_c must be a finite number > 0, got {v!r}")
            object.__setattr__(self, "control_period", float(v))
        if isinstance(self.delay, bool) or not isinstance(self.delay, (int, np.integer)) or self.delay < 0:
            raise ParameterError(f"delay must be a whole number of control periods >= 0, got {self.delay!r}")
        if self.noise is not None and not isinstance(self.noise, SensorNoise):
            raise ParameterError(f"noise must be a SensorNoise, got {self.noise!r}")

    def ratio(self, h: float) -> int:
        """``n = T_c / h``; refuses a control period that is not a whole multiple of ``h``."""
        if self.control_period is None:
            return 1
        n = round(self.control_period / h)
        if n < 1 or abs(n * h - self.control_period) > 1e-9 * self.control_period:
            raise ParameterError(f"control period T_c = {self.control_period!r} s is not a whole multiple of the "
                                 f"step h = {h!r} s")
        return int(n)

    def sampled(self, h: float) -> bool:
        """Whether the loop holds commands (slower control than the plant step, or a delay)."""
        return self.ratio(h) > 1 or self.delay > 0

    def ticks(self, n_steps: int, h: float) -> np.ndarray:
        """1 at the control instants ``k ≡ 0 (mod n)``, else 0."""
        return (np.arange(n_steps) % self.ratio(h) == 0).astype(float)

    def describe(self) -> dict:
        """The settings as a JSON-ready dict (control period, delay, noise levels)."""
        return {"control_period": self.control_period, "delay": self.delay,
                "noise": dataclasses.asdict(self.noise) if self.noise else None}


IDEAL = LoopSettings()
