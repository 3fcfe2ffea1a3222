"""Scenarios of derivations/09 (and S5, derivations/01): a reference, the disturbances acting, the plant configuration
and the flight controller's loop (sampling, delay, sensor noise)."""
from __future__ import annotations

import dataclasses

from ..errors import ParameterError
from .disturbances import R155_WINDOWS, Disturbances
from .loop import IDEAL, TYPICAL, LoopSettings


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A named test flight.

    Attributes
    ----------
    name, description : identification.
    reference : builtin reference name (R155, L80, LAND).
    disturbances : :class:`Disturbances` with seed 0 (the run's seed replaces it).
    ground_effect : plant includes ground effect.
    loop : control period, delay and sensor noise (derivations/01); the vehicle (``--vehicle``) brings its motors.
    """
    name: str
    description: str
    reference: str
    disturbances: Disturbances
    ground_effect: bool = False
    loop: LoopSettings = IDEAL

    def with_seed(self, seed) -> Disturbances:
        """The scenario's disturbances drawn with ``seed``."""
        return dataclasses.replace(self.disturbances, seed=seed)


_WIND = dict(wind_like=True, windows=R155_WINDOWS)
#: S5 gust windows on AGILE (choice): dx during the step and the circle's second lap, dy during the circle.
AGILE_WINDOWS = {"x": ((4.0, 8.0), (16.0, 23.0)), "y": ((10.0, 20.0),)}

SCENARIOS = {
    "S1": Scenario("S1", "R155, wind-like gusts + drag variation (derivations/09)", "R155",
                   Disturbances(**_WIND, drag_variation=True)),
    "S2": Scenario("S2", "R155, wind-like gusts + 30 % mass/inertia uncertainty (derivations/09)", "R155",
                   Disturbances(**_WIND, parametric=0.3)),
    "S3": Scenario("S3", "LAND, wind-like disturbances, ground effect off (--ground-effect turns it on)", "LAND",
                   Disturbances(wind_like=True)),
    "L80": Scenario("L80", "Labbadi's 80 s path, no disturbance", "L80", Disturbances()),
    # derivations/01: what a flight controller sees. The agile path (steps, a 1 m/s circle, a yaw step) with gusts
    # and drag variation, flown with the vehicle's motors, 500 Hz control, one period of delay and typical
    # mocap + IMU noise
    "S5": Scenario("S5", "realistic: AGILE (steps, circle, yaw step) + gusts + drag variation, vehicle motors, "
                         "500 Hz control, one period of delay, mocap + IMU noise (docs/vehicles.md)", "AGILE",
                   Disturbances(wind_like=True, windows=AGILE_WINDOWS, drag_variation=True),
                   loop=LoopSettings(0.002, 1, TYPICAL)),
    # S5 without the sensor noise: what the vehicle's dynamics alone (motors, sampling, delay) make of the
    # controller, so noise-driven and dynamic chattering can be told apart
    "S5-quiet": Scenario("S5-quiet", "S5 without sensor noise (motors, 500 Hz control, one period of delay)",
                         "AGILE", Disturbances(wind_like=True, windows=AGILE_WINDOWS, drag_variation=True),
                         loop=LoopSettings(0.002, 1, None)),
    # S5 on a larger step and a faster circle (1.6 m, 1.6 m/s): the robust-tuning ensemble's member that keeps
    # the gains from being tuned for one speed (derivations/08); the held-out set and rotorpy fly others
    "S5-fast": Scenario("S5-fast", "S5 on AGILE_FAST (a 1.6 m step, a 1.6 m/s circle; robust tuning)", "AGILE_FAST",
                        Disturbances(wind_like=True, windows=AGILE_WINDOWS, drag_variation=True),
                        loop=LoopSettings(0.002, 1, TYPICAL)),
    # S5 with the model wrong: ±20 % mass and inertia (seeded, derivations/01 parametric), for robust tuning; the
    # held-out validation (bench/validate_heldout.py) flies ±30 %
    "S5-uncertain": Scenario("S5-uncertain", "S5 with ±20 % mass and inertia uncertainty (seeded)", "AGILE",
                             Disturbances(wind_like=True, windows=AGILE_WINDOWS, drag_variation=True,
                                          parametric=0.2),
                             loop=LoopSettings(0.002, 1, TYPICAL)),
    # the actuators' edge (derivations/01, "Allocation"): a climbing step and a yaw step in S5's loop, no wind
    "STEP": Scenario("STEP", "a 1 s smoothed 0.5 m forward + 0.5 m up step from hover, vehicle motors, 500 Hz "
                             "control, one period of delay, mocap + IMU noise", "STEP", Disturbances(),
                     loop=LoopSettings(0.002, 1, TYPICAL)),
    "YAW90": Scenario("YAW90", "a 90° yaw step in hover, vehicle motors, 500 Hz control, one period of delay, "
                               "mocap + IMU noise", "YAW90", Disturbances(), loop=LoopSettings(0.002, 1, TYPICAL)),
}


def get(name: str) -> Scenario:
    """The scenario ``name`` (:data:`SCENARIOS`), or a :class:`ParameterError` naming the known ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ParameterError(f"unknown scenario {name!r} (known: {', '.join(SCENARIOS)})") from None
