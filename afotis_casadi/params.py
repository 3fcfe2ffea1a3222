"""Quadrotor parameters and actuator limits (SPEC §1).

:class:`QuadParams` holds the nominal table of SPEC §1 by default, validates every field, loads from TOML
and packs into the vector ``p`` that the symbolic plant takes as an input (so uncertainty and tuning can
vary it without rebuilding graphs).
"""
from __future__ import annotations

import dataclasses
import math
import numpy as np

from .errors import ParameterError

#: Order of the parameter vector ``p`` taken by the symbolic plant.
PARAM_NAMES = ("m", "g", "l", "Ix", "Iy", "Iz", "Jr", "b", "d",
               "K1", "K2", "K3", "K4", "K5", "K6", "R")
LIMIT_NAMES = ("U1_max", "U2_max", "U3_max", "U4_max", "tilt_max")

# Fields that must be strictly positive; the others (Jr, drag) may be zero.
_POSITIVE = {"m", "g", "l", "Ix", "Iy", "Iz", "b", "d", "R"}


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
    """Actuator and tilt limits, identical for every controller (SPEC §1).

    ``U1_max=None`` means ``2 m g`` of the parameter set it belongs to.
    """
    U1_max: float | None = None
    U2_max: float = 0.5
    U3_max: float = 0.5
    U4_max: float = 0.05
    tilt_max: float = 0.5

    def __post_init__(self):
        for name in LIMIT_NAMES:
            v = getattr(self, name)
            if v is None and name == "U1_max":
                continue
            object.__setattr__(self, name, _check_number(f"limits.{name}", v, positive=True))
        if self.tilt_max >= math.pi / 2:
            raise ParameterError(f"parameter limits.tilt_max must be < pi/2, got {self.tilt_max!r}")


@dataclasses.dataclass(frozen=True)
class QuadParams:
    """Physical parameters of the quadrotor (SPEC §1 nominal table by default).

    Attributes are the SPEC symbols; ``R`` is the rotor radius used by the ground-effect model.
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

    def __post_init__(self):
        for name in PARAM_NAMES:
            v = _check_number(name, getattr(self, name), positive=name in _POSITIVE, nonnegative=True)
            object.__setattr__(self, name, v)
        if not isinstance(self.limits, Limits):
            raise ParameterError(f"parameter limits must be a Limits, got {self.limits!r}")

    @property
    def U1_max(self) -> float:
        lim = self.limits.U1_max
        return 2.0 * self.m * self.g if lim is None else lim

    def u_max(self) -> np.ndarray:
        """Upper bounds of ``[U1, U2, U3, U4]`` (U1 ≥ 0, the torques symmetric)."""
        return np.array([self.U1_max, self.limits.U2_max, self.limits.U3_max, self.limits.U4_max])

    def vector(self) -> np.ndarray:
        """The parameter vector ``p`` in :data:`PARAM_NAMES` order."""
        return np.array([getattr(self, n) for n in PARAM_NAMES], dtype=float)

    def replace(self, **changes) -> "QuadParams":
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: dict) -> "QuadParams":
        """Build from a mapping of SPEC symbols plus an optional ``limits`` table.

        Missing keys keep their nominal value; unknown keys are an error.
        """
        data = dict(data)
        limits = data.pop("limits", {})
        unknown = sorted(set(data) - set(PARAM_NAMES))
        if unknown:
            raise ParameterError(f"unknown parameter {unknown[0]!r} (known: {', '.join(PARAM_NAMES)}, [limits])")
        if not isinstance(limits, dict):
            raise ParameterError(f"[limits] must be a table, got {limits!r}")
        unknown = sorted(set(limits) - set(LIMIT_NAMES))
        if unknown:
            raise ParameterError(f"unknown limit {unknown[0]!r} (known: {', '.join(LIMIT_NAMES)})")
        return cls(**data, limits=Limits(**limits))

    @classmethod
    def from_toml(cls, path) -> "QuadParams":
        """Load from a TOML file whose keys are the SPEC symbols (see :meth:`from_dict`)."""
        from .files import read_toml
        return cls.from_dict(read_toml(path, "parameter"))

    @classmethod
    def from_vector(cls, p, limits: Limits | None = None) -> "QuadParams":
        p = np.asarray(p, dtype=float).ravel()
        if p.size != len(PARAM_NAMES):
            raise ParameterError(f"parameter vector must have {len(PARAM_NAMES)} entries, got {p.size}")
        return cls(**dict(zip(PARAM_NAMES, p.tolist())), limits=limits or Limits())


NOMINAL = QuadParams()
