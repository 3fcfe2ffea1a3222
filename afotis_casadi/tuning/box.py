"""Search box of the tuned gains and the unit-cube map both tuners search (derivations/08)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..control.cascade import CascadeController
from ..errors import ParameterError

#: Default box around a gain default ``d`` on (0, ∞): ``[d/DECADE, d·DECADE]``.
DECADE = 10.0
#: Default box for gains with domain (0, 1) (fractional orders α, terminal exponents γ).
UNIT_BOX = (0.05, 0.95)
#: a tuned gain within this distance of a bound, in unit coordinates, is "on the edge" of its box
EDGE_TOL = 1e-3


# -- search box -------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class GainBox:
    """Bounds of the tuned gains and the unit-cube map both tuners search in.

    ``log[i]``: gain ``i`` is ``lower·(upper/lower)^z`` (gains on (0, ∞)); otherwise
    ``lower + (upper − lower)·z``.
    """
    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    log: np.ndarray

    def to_gains(self, z) -> np.ndarray:
        """Gains from unit coordinates ``z`` ∈ [0, 1]ⁿ (clipped): log-spaced where :attr:`log`, else linear."""
        z = np.clip(np.asarray(z, dtype=float), 0.0, 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):  # the log branch of a linear gain is discarded
            lg = self.lower * (self.upper / self.lower) ** z
        return np.where(self.log, lg, self.lower + (self.upper - self.lower) * z)

    def dgains_dz(self, z) -> np.ndarray:
        """``∂gain/∂z`` at ``z``, entry by entry (the chain rule from the gains' gradient to the box's)."""
        z = np.clip(np.asarray(z, dtype=float), 0.0, 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            lg = self.lower * (self.upper / self.lower) ** z * np.log(self.upper / self.lower)
        return np.where(self.log, lg, self.upper - self.lower)

    def to_unit(self, values) -> np.ndarray:
        """Unit coordinates of gain ``values`` (clipped to the box): the inverse of :meth:`to_gains`."""
        v = np.clip(np.asarray(values, dtype=float), self.lower, self.upper)
        with np.errstate(divide="ignore", invalid="ignore"):
            zl = np.log(v / self.lower) / np.log(self.upper / self.lower)
        return np.where(self.log, zl, (v - self.lower) / (self.upper - self.lower))

    def edges(self, gains: dict, tol=None) -> list:
        """``[(name, "lower" | "upper", bound)]`` for every gain of ``gains`` within ``tol`` of a bound in unit
        coordinates (of the log width for a log-spaced gain; ``tol`` default :data:`EDGE_TOL`): the gains the box,
        not the cost, may have stopped."""
        tol = EDGE_TOL if tol is None else tol
        z = self.to_unit([gains[n] for n in self.names])
        out = []
        for n, zi, lo, hi in zip(self.names, z, self.lower, self.upper):
            if zi <= tol:
                out.append((n, "lower", float(lo)))
            elif zi >= 1.0 - tol:
                out.append((n, "upper", float(hi)))
        return out

    def as_dict(self):
        """``{name: [lower, upper]}``."""
        return {n: [float(lo), float(hi)] for n, lo, hi in zip(self.names, self.lower, self.upper)}


def gain_box(controller: CascadeController, names=None, bounds=None) -> GainBox:
    """The search box of ``controller``'s tunable gains (or ``names``), with ``bounds`` overrides.

    Defaults: ``[d/10, 10·d]`` around the default ``d`` for gains on (0, ∞), ``[0.05, 0.95]`` for gains on
    (0, 1). ``bounds`` maps a name to ``(lower, upper)``; inverted bounds, bounds outside the gain's domain,
    unknown or non-tunable names are refused with a :class:`ParameterError` naming them.
    """
    specs = dict(controller.gain_specs())
    tunable = [n for n, gs in controller.gain_specs() if gs.tunable]
    names = list(names) if names is not None else tunable
    bounds = dict(bounds or {})
    for n in list(names) + list(bounds):
        if n not in specs:
            raise ParameterError(f"controller {controller.name} has no gain {n!r} (tunable: {', '.join(tunable)})")
    for n in names:
        if not specs[n].tunable and n not in bounds:  # a fixed setting is tuned only inside bounds given for it
            raise ParameterError(f"gain {n} of {controller.name} is not tunable (a fixed setting such as a "
                                 f"boundary-layer width) unless --bound gives it a range; tunable: "
                                 f"{', '.join(tunable)}")
    for n in bounds:
        if n not in names:
            raise ParameterError(f"bounds given for {n!r}, which is not among the tuned gains ({', '.join(names)})")
    if not names:
        raise ParameterError("no gains to tune")
    defaults = controller.gains()
    lo, hi, log = [], [], []
    for n in names:
        gs = specs[n]
        if n in bounds:
            try:
                a, b = (float(v) for v in bounds[n])
            except (TypeError, ValueError):
                raise ParameterError(f"bounds of {n} must be two numbers, got {bounds[n]!r}") from None
            if not (math.isfinite(a) and math.isfinite(b)):
                raise ParameterError(f"bounds of {n} must be finite, got [{a!r}, {b!r}]")
            if not a < b:
                raise ParameterError(f"bounds of {n} are inverted or empty: lower {a!r} >= upper {b!r}")
            gs.check(a, f"{n} (lower bound)")
            gs.check(b, f"{n} (upper bound)")
        elif math.isfinite(gs.upper):
            a, b = gs.lower + (gs.upper - gs.lower) * UNIT_BOX[0], gs.lower + (gs.upper - gs.lower) * UNIT_BOX[1]
        else:
            a, b = defaults[n] / DECADE, defaults[n] * DECADE
        lo.append(a)
        hi.append(b)
        log.append(not math.isfinite(gs.upper) and a > 0)
    return GainBox(tuple(names), np.array(lo), np.array(hi), np.array(log))


