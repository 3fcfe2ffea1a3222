"""Quadrotor parameters and actuator limits (derivations/01).

:class:`QuadParams` holds the nominal table of derivations/01 by default, validates every field, loads from TOML
and packs into the vector ``p`` that the symbolic plant takes as an input (so uncertainty and tuning can
vary it without rebuilding graphs). The rotor model of derivations/01 — configuration ``+``/``x``, motor time
constant ``tau_m`` and rotor-speed range ``[omega_min, omega_max]`` — is fixed at build time (not in ``p``);
``tau_m = None`` (the default) is derivations/01's ideal actuator.

Limits left unset follow from the vehicle: with a rotor-speed bound, each rotor's thrust range
``[f(Ω_min), f(Ω_max)]`` on its curve ``f(Ω) = b Ω² + b1 Ω``, ``U1_max = 4 f_max``, and each torque limit is the
largest torque the rotors can produce about that axis while holding hover thrust with the other torques zero
(a small linear programme over ``fᵢ ∈ [f_min, f_max]``); without one, derivations/01's ``2 m g``, 0.5, 0.5,
0.05. A preset may give the thrust range (``thrust_min``, ``thrust_max``, N per rotor) instead of the speeds.
"""
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from ..errors import ParameterError

#: Order of the parameter vector ``p`` taken by the symbolic plant.
PARAM_NAMES = ("m", "g", "l", "Ix", "Iy", "Iz", "Jr", "b", "d",
               "K1", "K2", "K3", "K4", "K5", "K6", "R")
LIMIT_NAMES = ("U1_max", "U2_max", "U3_max", "U4_max", "tilt_max")
#: Build-time rotor fields (derivations/01), not part of ``p``: the configuration, the spin-up and spin-down time
#: constants, the rotor-speed range (or the per-rotor thrust range it follows from) and the linear terms of the
#: thrust and torque curves ``f(Ω) = b Ω² + b1 Ω``, ``Q(Ω) = d Ω² + d1 Ω``.
ROTOR_NAMES = ("config", "tau_m", "tau_down", "omega_min", "omega_max", "thrust_min", "thrust_max", "b1", "d1")
CONFIGS = ("+", "x")
#: derivations/01 torque limits used when no rotor-speed bound defines them.
NOMINAL_TORQUE_LIMITS = (0.5, 0.5, 0.05)

# Fields that must be strictly positive; the others (Jr, drag) may be zero.
_POSITIVE = {"m", "g", "l", "Ix", "Iy", "Iz", "b", "d", "R"}

#: Plausible ranges (SI units) of a multirotor from a 1 g toy to a 10 t heavy lifter, on any body from a
#: comet to Jupiter. Values outside are refused: they are typing errors (a unit slip, a missing exponent),
#: and the simulation would only overflow. The rule is written in docs/files.md ("Plausible parameters").
PLAUSIBLE = {"m": (1e-3, 1e4), "g": (0.1, 100.0), "l": (1e-3, 20.0), "Ix": (1e-9, 1e5), "Iy": (1e-9, 1e5),
             "Iz": (1e-9, 1e5), "Jr": (0.0, 10.0), "b": (1e-12, 10.0), "d": (1e-15, 10.0), "R": (1e-3, 20.0),
             **{f"K{i}": (0.0, 1e3) for i in range(1, 7)},
             "tau_m": (0.0, 2.0), "tau_down": (0.0, 2.0), "omega_max": (1.0, 1e5), "omega_min": (0.0, 1e5),
             "b1": (0.0, 10.0), "d1": (0.0, 10.0), "thrust_min": (0.0, 1e5), "thrust_max": (1e-4, 1e5)}
#: radius of gyration sqrt(I/m) of each axis, m: a rigid body's mass sits within this distance of its axis
GYRATION = (1e-3, 20.0)
#: largest thrust-to-weight ratio U1_max / (m g) accepted (racing quadrotors reach about 10)
MAX_THRUST_TO_WEIGHT = 100.0


def _check_plausible(name, value, key=None):
    lo, hi = PLAUSIBLE[key or name]
    if not lo <= value <= hi:
        raise ParameterError(f"parameter {name} = {value!r} is outside its plausible range [{lo:g}, {hi:g}] "
                             f"(SI units; see docs/files.md, 'Plausible parameters')")
    return value


def _check_number(name, value, positive=False, nonnegative=False):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(f"parameter {name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"parameter {name} must be finite, got {value!r}")
    if positive and value <= 0:
        raise ParameterError(f"parameter {name} must be > 0, got {value!r}")
    if nonnegative and value < 0:
        raise ParameterError(f"parameter {name} must be >= 0, got {value!r}")
    return value


@dataclasses.dataclass(frozen=True)
class Limits:
    """Actuator and tilt limits, identical for every controller (derivations/01).

    ``None`` means "follow from the vehicle" (see the module docstring): ``2 m g`` / derivations/01's torques for an
    ideal-actuator vehicle, the rotor-derived values when ``omega_max`` is set. :attr:`QuadParams.lim` holds
    the resolved numbers.
    """
    U1_max: float | None = None
    U2_max: float | None = None
    U3_max: float | None = None
    U4_max: float | None = None
    tilt_max: float = 0.5

    def __post_init__(self):
        for name in LIMIT_NAMES:
            v = getattr(self, name)
            if v is None and name != "tilt_max":
                continue
            object.__setattr__(self, name, _check_number(f"limits.{name}", v, positive=True))
        if self.tilt_max >= math.pi / 2:
            raise ParameterError(f"parameter limits.tilt_max must be < pi/2, got {self.tilt_max!r}")


@dataclasses.dataclass(frozen=True)
class QuadParams:
    """Physical parameters of the quadrotor (derivations/01 nominal table by default).

    Attributes are the plant symbols; ``R`` is the rotor radius used by the ground-effect model.
    """
    m: float = 0.74
    g: float = 9.81
    l: float = 0.2
    Ix: float = 0.004
    Iy: float = 0.004
    Iz: float = 0.0084
    Jr: float = 2.8385e-5
    b: float = 2.9842e-5
    d: float = 3.232e-7
    K1: float = 5.567e-4
    K2: float = 5.567e-4
    K3: float = 5.567e-4
    K4: float = 5.567e-4
    K5: float = 5.567e-4
    K6: float = 5.567e-4
    R: float = 0.1
    limits: Limits = dataclasses.field(default_factory=Limits)
    config: str = "+"
    tau_m: float | None = None
    omega_min: float = 0.0
    omega_max: float | None = None
    tau_down: float | None = None
    b1: float = 0.0
    d1: float = 0.0
    thrust_min: float | None = None
    thrust_max: float | None = None

    def __post_init__(self):
        for name in PARAM_NAMES:
            v = _check_number(name, getattr(self, name), positive=name in _POSITIVE, nonnegative=True)
            object.__setattr__(self, name, _check_plausible(name, v))
        for axis in ("Ix", "Iy", "Iz"):
            k = math.sqrt(getattr(self, axis) / self.m)
            if not GYRATION[0] <= k <= GYRATION[1]:
                raise ParameterError(f"parameters {axis} = {getattr(self, axis)!r} and m = {self.m!r} give a radius "
                                     f"of gyration sqrt({axis}/m) = {k:.3g} m, outside the plausible "
                                     f"[{GYRATION[0]:g}, {GYRATION[1]:g}] m")
        if not isinstance(self.limits, Limits):
            raise ParameterError(f"parameter limits must be a Limits, got {self.limits!r}")
        if self.config not in CONFIGS:
            raise ParameterError(f"unknown rotor configuration config = {self.config!r} (known: + , x)")
        if self.tau_m is not None:
            object.__setattr__(self, "tau_m", _check_plausible(
                "tau_m", _check_number("tau_m", self.tau_m, nonnegative=True)))
        self._check_rotor_curves()
        object.__setattr__(self, "omega_min", _check_plausible(
            "omega_min", _check_number("omega_min", self.omega_min, nonnegative=True)))
        if self.omega_max is not None:
            object.__setattr__(self, "omega_max", _check_plausible(
                "omega_max", _check_number("omega_max", self.omega_max, positive=True)))
            if self.omega_min >= self.omega_max:
                raise ParameterError(f"parameter omega_min = {self.omega_min!r} must be < omega_max = "
                                     f"{self.omega_max!r}")
        hover = self.m * self.g
        if self.omega_max is not None and 4 * self.rotor_thrust(self.omega_max) <= hover:
            raise ParameterError(f"parameters cannot hover: m g = {hover:.6g} N but four rotors at omega_max = "
                                 f"{self.omega_max:g} rad/s give 4 f(omega_max) = "
                                 f"{4 * self.rotor_thrust(self.omega_max):.6g} N")
        if 4 * self.rotor_thrust(self.omega_min) >= hover:
            raise ParameterError(f"parameters cannot hover: four rotors at omega_min = {self.omega_min:g} rad/s "
                                 f"already give {4 * self.rotor_thrust(self.omega_min):.6g} N >= m g = {hover:.6g} N")
        if self.lim.U1_max <= hover:
            raise ParameterError(f"parameters cannot hover: limits.U1_max = {self.lim.U1_max:.6g} N is not above "
                                 f"m g = {hover:.6g} N")
        if self.lim.U1_max > MAX_THRUST_TO_WEIGHT * hover:
            raise ParameterError(f"limits.U1_max = {self.lim.U1_max:.6g} N is {self.lim.U1_max / hover:.3g} times "
                                 f"the weight m g = {hover:.6g} N (at most {MAX_THRUST_TO_WEIGHT:g} is plausible)")
        torque_cap = MAX_THRUST_TO_WEIGHT * hover * self.l
        for name in LIMIT_NAMES[1:4]:
            v = getattr(self.lim, name)
            if v > torque_cap:
                raise ParameterError(f"limits.{name} = {v:.6g} N m is above {MAX_THRUST_TO_WEIGHT:g} m g l = "
                                     f"{torque_cap:.6g} N m, more torque than any plausible rotor arm gives")

    @property
    def U1_max(self) -> float:
        """The thrust limit ``U1_max`` (N) of :attr:`lim`."""
        return self.lim.U1_max

    @property
    def motors(self) -> bool:
        """Whether the first-order motor model of derivations/01 is on (``tau_m`` set)."""
        return self.tau_m is not None

    def _check_rotor_curves(self):
        """Validate the rotor fields added to derivations/01's model and resolve a thrust range to speeds."""
        for name in ("b1", "d1"):
            object.__setattr__(self, name, _check_plausible(name, _check_number(name, getattr(self, name),
                                                                                nonnegative=True)))
        if self.tau_down is not None:
            if self.tau_m is None:
                raise ParameterError(f"tau_down = {self.tau_down!r} s needs the motor model: set tau_m (the spin-up "
                                     f"time constant) too")
            object.__setattr__(self, "tau_down", _check_plausible(
                "tau_down", _check_number("tau_down", self.tau_down, nonnegative=True)))
        for name, speed in (("thrust_min", "omega_min"), ("thrust_max", "omega_max")):
            f = getattr(self, name)
            if f is None:
                continue
            f = _check_plausible(name, _check_number(name, f, nonnegative=True))
            given = getattr(self, speed)
            omega = self.rotor_speed_for(f)
            if given not in (None, 0.0) and not math.isclose(given, omega, rel_tol=1e-9):
                raise ParameterError(f"{name} = {f!r} N gives {speed} = {omega:.6g} rad/s through the thrust curve, "
                                     f"but {speed} = {given!r} is set too: give one of them")
            object.__setattr__(self, name, f)
            object.__setattr__(self, speed, omega)

    def rotor_thrust(self, omega) -> float:
        """One rotor's thrust ``f(Ω) = b Ω² + b1 Ω`` (N) at speed ``Ω`` (rad/s)."""
        return self.b * omega ** 2 + self.b1 * omega

    def rotor_speed_for(self, thrust) -> float:
        """The speed (rad/s) at which one rotor gives ``thrust`` (N): the root ``Ω ≥ 0`` of ``b Ω² + b1 Ω = f``."""
        return 2 * thrust / (self.b1 + math.sqrt(self.b1 ** 2 + 4 * self.b * thrust)) if thrust > 0 else 0.0

    @property
    def rotor_thrust_range(self) -> tuple | None:
        """``(f_min, f_max)``, one rotor's thrust range (N, as given, or on the curve at the speed range), or
        ``None`` for an unbounded (ideal) actuator."""
        if self.omega_max is None:
            return None
        lo = self.thrust_min if self.thrust_min is not None else self.rotor_thrust(self.omega_min)
        hi = self.thrust_max if self.thrust_max is not None else self.rotor_thrust(self.omega_max)
        return lo, hi

    @property
    def thrust_to_torque(self) -> float:
        """``κ = d/b`` (m): the yaw moment per newton of rotor thrust the allocation assumes (the firmware's
        THRUST2TORQUE); the curves' linear terms make the true ratio speed-dependent."""
        return self.d / self.b

    def force_mixer(self) -> np.ndarray:
        """``F`` with ``[U1, τx, τy, τz] = F f`` for the rotor thrusts ``f`` (:func:`rotor_geometry`'s layout,
        yaw through :attr:`thrust_to_torque`)."""
        pos, spin = rotor_geometry(self.config, self.l)
        return np.vstack([np.ones(4), pos[:, 1], -pos[:, 0], self.thrust_to_torque * spin])

    @functools.cached_property
    def lim(self) -> Limits:
        """The limits with every unset value resolved from the vehicle (module docstring)."""
        typed = self.limits
        if self.omega_max is None:
            u1 = 2.0 * self.m * self.g
            torques = NOMINAL_TORQUE_LIMITS
        else:
            u1 = 4 * self.rotor_thrust_range[1]
            torques = rotor_torque_limits(self)
        values = [u1 if typed.U1_max is None else typed.U1_max]
        values += [t if v is None else v for t, v in zip(torques, (typed.U2_max, typed.U3_max, typed.U4_max))]
        return Limits(*values, tilt_max=typed.tilt_max)

    def u_max(self) -> np.ndarray:
        """Upper bounds of ``[U1, U2, U3, U4]`` (U1 ≥ 0, the torques symmetric)."""
        lim = self.lim
        return np.array([lim.U1_max, lim.U2_max, lim.U3_max, lim.U4_max])

    def mixing_matrix(self) -> np.ndarray:
        """``M`` with ``U = M [Ω1², …, Ω4²]`` for this configuration (see :func:`rotor_geometry`)."""
        pos, spin = rotor_geometry(self.config, self.l)
        return np.vstack([self.b * np.ones(4), self.b * pos[:, 1], -self.b * pos[:, 0], self.d * spin])

    def hover_speed(self) -> float:
        """Rotor speed (rad/s) at which four rotors carry ``m g``."""
        return math.sqrt(self.m * self.g / (4 * self.b))

    def vector(self) -> np.ndarray:
        """The parameter vector ``p`` in :data:`PARAM_NAMES` order."""
        return np.array([getattr(self, n) for n in PARAM_NAMES], dtype=float)

    def replace(self, **changes) -> "QuadParams":
        """A copy with ``changes`` (field → value) applied and validated again."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: dict, base: "QuadParams | None" = None) -> "QuadParams":
        """Build from a mapping of plant symbols, rotor fields (:data:`ROTOR_NAMES`) and an optional ``limits``
        table.

        Missing keys keep their value in ``base`` (default: the derivations/01 nominal vehicle); unknown keys are an
        error. ``limits`` entries override ``base``'s typed limits one by one.
        """
        data = dict(data)
        limits = data.pop("limits", {})
        data.pop("about", None)  # a preset's provenance table
        unknown = sorted(set(data) - set(PARAM_NAMES) - set(ROTOR_NAMES))
        if unknown:
            raise ParameterError(f"unknown parameter {unknown[0]!r} (known: {', '.join(PARAM_NAMES + ROTOR_NAMES)}, "
                                 f"[limits])")
        if not isinstance(limits, dict):
            raise ParameterError(f"[limits] must be a table, got {limits!r}")
        unknown = sorted(set(limits) - set(LIMIT_NAMES))
        if unknown:
            raise ParameterError(f"unknown limit {unknown[0]!r} (known: {', '.join(LIMIT_NAMES)})")
        if "config" in data and not isinstance(data["config"], str):
            raise ParameterError(f"parameter config must be '+' or 'x', got {data['config']!r}")
        base = base or cls()
        typed = {**dataclasses.asdict(base.limits), **limits}
        merged = {n: getattr(base, n) for n in PARAM_NAMES + ROTOR_NAMES}
        for thrust, speed in (("thrust_min", "omega_min"), ("thrust_max", "omega_max")):
            if speed in data and thrust not in data:
                merged[thrust] = None  # a speed given now replaces the base's thrust range
            elif merged[thrust] is not None or thrust in data:
                merged[speed] = 0.0 if speed == "omega_min" else None  # recomputed from the thrust (new curve)
        merged.update(data)
        return cls(**merged, limits=Limits(**typed))

    @classmethod
    def from_toml(cls, path, base: "QuadParams | None" = None) -> "QuadParams":
        """Load from a TOML file whose keys are the plant symbols (see :meth:`from_dict`)."""
        from ..files import read_toml
        return cls.from_dict(read_toml(path, "parameter"), base)

    @classmethod
    def from_vector(cls, p, limits: Limits | None = None) -> "QuadParams":
        """Parameters from a vector in :data:`PARAM_NAMES` order (the plant graph's ``p``), with ``limits``."""
        p = np.asarray(p, dtype=float).ravel()
        if p.size != len(PARAM_NAMES):
            raise ParameterError(f"parameter vector must have {len(PARAM_NAMES)} entries, got {p.size}")
        return cls(**dict(zip(PARAM_NAMES, p.tolist())), limits=limits or Limits())


def rotor_geometry(config: str, arm: float):
    """Rotor positions ``(4, 2)`` in the body x-y plane and spin signs (derivations/01).

    ``+`` (derivations/01): rotor 1 front ``(l, 0)``, 2 right ``(0, −l)``, 3 back ``(−l, 0)``, 4 left ``(0, l)``.
    ``x`` (Crazyflie, numbered as rotorpy's vehicle files): 1 ``(a, a)``, 2 ``(a, −a)``, 3 ``(−a, −a)``,
    4 ``(−a, a)`` with ``a = l/√2``. Both spin as ``(+, −, +, −)``: yaw moment ``d Σ sᵢ Ωᵢ²`` and
    ``Ω̄r = Σ sᵢ Ωᵢ``. Torques are ``(Σ yᵢ Fᵢ, −Σ xᵢ Fᵢ)`` with ``Fᵢ = b Ωᵢ²`` (thrust along body z).
    """
    if config == "+":
        pos = np.array([[arm, 0.0], [0.0, -arm], [-arm, 0.0], [0.0, arm]])
    elif config == "x":
        a = arm / math.sqrt(2.0)
        pos = np.array([[a, a], [a, -a], [-a, -a], [-a, a]])
    else:
        raise ParameterError(f"unknown rotor configuration {config!r} (known: + , x)")
    return pos, np.array([1.0, -1.0, 1.0, -1.0])


def rotor_torque_limits(params: "QuadParams"):
    """Largest ``|U2|, |U3|, |U4|`` the rotors give at hover thrust with the other torques zero: a linear
    programme over the rotor thrusts ``fᵢ ∈ [f_min, f_max]`` and :meth:`QuadParams.force_mixer`."""
    from scipy.optimize import linprog
    M = params.force_mixer()
    lo, hi = params.rotor_thrust_range
    out = []
    for j in (1, 2, 3):
        rows = [0] + [i for i in (1, 2, 3) if i != j]
        rhs = [params.m * params.g, 0.0, 0.0]
        res = linprog(-M[j], A_eq=M[rows], b_eq=rhs, bounds=[(lo, hi)] * 4, method="highs")
        if res.status != 0:
            raise ParameterError(f"rotor limits leave no torque about axis {j} at hover (linear programme: "
                                 f"{res.message})")
        out.append(float(-res.fun))
    return tuple(out)


NOMINAL = QuadParams()
