"""Gain declarations with domains (derivations/03–06 "Domains"), shared by surfaces, reaching and adaptation laws."""
from __future__ import annotations

import dataclasses
import math

from ..errors import ParameterError


@dataclasses.dataclass(frozen=True)
class GainSpec:
    """A gain: its name, domain ``(lower, upper)`` (open ends unless ``closed_lower``) and meaning.

    ``default`` is the value a controller takes when its defaults do not name the gain (a regularisation
    width added to a law, whose 0 is the unregularised law); ``None`` means the controller must give it.
    ``tunable=False`` marks a fixed setting that tuning leaves alone unless asked. ``switch=True`` marks a gain
    whose 0 switches a feature off exactly (a filter cutoff, a regularisation width): a simulator built for a
    set with it at 0 leaves the feature out of its graph (:class:`~afotis_casadi.sim.simulate.Simulator`'s
    ``off``), with the same numbers.
    """
    name: str
    lower: float = 0.0
    upper: float = math.inf
    closed_lower: bool = False
    tunable: bool = True
    closed_upper: bool = False
    doc: str = ""
    default: float | None = None
    switch: bool = False

    def check(self, value, label=None):
        """``value`` as a float if it lies in the domain.

        Parameters
        ----------
        value : float
        label : str
            The name the error shows (e.g. ``lam_pos``).

        Returns
        -------
        float

        Raises
        ------
        ParameterError
            Naming ``label``, the value and the domain.
        """
        label = label or self.name
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParameterError(f"gain {label} must be a finite number, got {value!r}")
        low_ok = value >= self.lower if self.closed_lower else value > self.lower
        high_ok = value <= self.upper if self.closed_upper else value < self.upper
        if not low_ok or not high_ok:
            lo, hi = "[" if self.closed_lower else "(", "]" if self.closed_upper else ")"
            raise ParameterError(f"gain {label} = {value!r} is outside its domain "
                                 f"{lo}{self.lower:g}, {self.upper:g}{hi}")
        return float(value)


POSITIVE = dict(lower=0.0)
#: a width or rate whose 0 switches the feature off (regularisation widths, dead zones, leakage)
NONNEGATIVE = dict(lower=0.0, closed_lower=True)
UNIT_OPEN = dict(lower=0.0, upper=1.0)
