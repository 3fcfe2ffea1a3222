"""Performance metrics (derivations/09).

``IAE_i = ∫|e_i| dt`` (attitude errors against the attitude loop's commanded reference: the command-filter
output for φ, θ and the path's ψd), ``ISI_j = ∫U_j² dt``, total variation ``TV_j = Σ|U_{k+1} − U_k|`` and
the reaching time of each sliding variable. Integrals use the rectangle rule of the fixed-step simulation
(the input is held over each step).

Chattering (derivations/09), per input ``j`` with limit ``U_j,max`` (the vehicle's resolved limits):

* chattering index ``CI_j = TV_j / (T · U_j,max)``: full-range swings per second (a smooth law stays near or
  below 1 /s; a sign law at 1 kHz reaches ~10³ /s);
* time at saturation: the fraction of steps with ``|U_j| ≥ (1 − 10⁻⁶) U_j,max`` (U1 also at 0);
* high-frequency power: the fraction of the power of ``U_j − mean(U_j)`` above ``f_c`` (default 10 Hz),
  from the periodogram (``numpy.fft.rfft``) of the whole run.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from ..model.names import CHANNELS, INPUT_NAMES, POSITION
from ..model.params import NOMINAL


def iae(result) -> dict:
    """``IAE`` per channel (x, y, z, phi, theta, psi)."""
    e = result.errors
    return {c: float(np.sum(np.abs(e[:, i])) * result.h) for i, c in enumerate(CHANNELS)}


def isi(result) -> dict:
    """``ISI`` per input (U1..U4)."""
    U = result.U
    return {n: float(np.sum(U[:, j] ** 2) * result.h) for j, n in enumerate(INPUT_NAMES)}


def total_variation(result) -> dict:
    """``Σ|U_{k+1} − U_k|`` per input: a chattering index."""
    U = result.U
    return {n: float(np.sum(np.abs(np.diff(U[:, j])))) for j, n in enumerate(INPUT_NAMES)}


def input_limits(result) -> np.ndarray:
    """``[U1_max, U2_max, U3_max, U4_max]`` the run was flown with (``info["limits"]``)."""
    lim = result.info.get("limits")
    if lim is None:
        return NOMINAL.u_max()
    return np.array([lim[n] for n in ("U1_max", "U2_max", "U3_max", "U4_max")], dtype=float)


#: derivations/09: a smooth, flyable controller's chattering index stays near or below 1 full-range swing per second
CHATTER_THRESHOLD = 1.0


def chattering_index(U, h, u_max) -> np.ndarray:
    """``TV_j / (T · U_j,max)`` per column of ``U`` (``T = len(U) h``)."""
    U = np.asarray(U, dtype=float)
    tv = np.sum(np.abs(np.diff(U, axis=0)), axis=0)
    return tv / (U.shape[0] * h * np.asarray(u_max, dtype=float))


def saturation_fraction(U, u_max, rel=1e-6) -> np.ndarray:
    """Fraction of samples at a limit: ``|U_j| ≥ (1 − rel) U_j,max`` (column 0, thrust, also at ``≤ 0``)."""
    U = np.asarray(U, dtype=float)
    u_max = np.asarray(u_max, dtype=float)
    at = np.abs(U) >= (1 - rel) * u_max
    at[:, 0] |= U[:, 0] <= 0
    return at.mean(axis=0)


def high_frequency_fraction(U, h, cutoff=10.0) -> np.ndarray:
    """Fraction of the power of ``U_j − mean`` above ``cutoff`` Hz (0 for a constant input)."""
    U = np.asarray(U, dtype=float)
    P = np.abs(np.fft.rfft(U - U.mean(axis=0), axis=0)) ** 2
    f = np.fft.rfftfreq(U.shape[0], h)
    total = P.sum(axis=0)
    high = P[f > cutoff].sum(axis=0)
    return np.where(total > 0, high / np.where(total > 0, total, 1), 0.0)


def chattering(result, cutoff=10.0, spectrum=True) -> dict:
    """``{"index", "saturation", "hf_power", "cutoff_hz"}`` per input (module docstring); without
    ``spectrum`` only the index and the saturation (no FFT: what a tuner's cost reads)."""
    U, lim = result.U, input_limits(result)
    names = list(INPUT_NAMES)
    out = {"index": dict(zip(names, chattering_index(U, result.h, lim).tolist())),
           "saturation": dict(zip(names, saturation_fraction(U, lim).tolist()))}
    if spectrum:
        out.update(hf_power=dict(zip(names, high_frequency_fraction(U, result.h, cutoff).tolist())), cutoff_hz=cutoff)
    return out


def reaching_time(t, s, tol) -> float:
    """First time ``|s| ≤ tol`` (``nan`` if never)."""
    idx = np.nonzero(np.abs(np.asarray(s)) <= tol)[0]
    return float(t[idx[0]]) if idx.size else float("nan")


def reaching_times(result, tol=1e-2) -> dict:
    """Reaching time of every sliding variable ``s_<channel>`` in the record."""
    return {c: reaching_time(result.t_full, result.series(f"s_{c}"), tol) for c in CHANNELS
            if f"s_{c}" in result.names}


#: the torque inputs, whose chattering the claims and the S5 tables judge
TORQUES = ("U2", "U3", "U4")
#: the columns of :meth:`RunMetrics.row`, in order
ROW_COLUMNS = ([f"IAE_{c}" for c in CHANNELS] + ["IAE_position"] + [f"ISI_{u}" for u in INPUT_NAMES]
               + [f"chattering_{u}" for u in INPUT_NAMES] + [f"saturation_{u}" for u in INPUT_NAMES]
               + [f"reaching_time_{c}" for c in CHANNELS]
               + ["chattering_torques", "saturation_torques", "khat_max", "khat_at_cap"])


@dataclasses.dataclass
class RunMetrics(Mapping):
    """The metrics of one run: the one schema ``simulate --json``, the batch evaluator, Monte Carlo and the
    report share. It reads as its JSON does: ``m["IAE"]["x"]``; ``m[field]`` of a field not set is ``None``
    (as ``m.field``), while iteration, ``len`` and ``in`` see the set fields only (what :meth:`to_dict` writes).

    Attributes
    ----------
    IAE, ISI, TV : dict
        Per channel (``x … psi``) and per input (``U1 … U4``), :func:`iae`, :func:`isi`, :func:`total_variation`.
    chattering : dict
        :func:`chattering`: ``{"index", "saturation"}`` per input (and ``hf_power``, ``cutoff_hz`` when the
        spectrum was taken).
    reaching_time, reaching_tol : dict, float
        :func:`reaching_times` and its tolerance.
    duration : float
        Seconds flown.
    effort, khat_max, khat_at_cap, rotor_at_limit, cost : float
        The batch evaluator's: effort from hover, the largest adaptive gain and its time at the cap, the time
        with a rotor at a bound, and the tuning cost (``None`` where not computed).
    diverged : str
        The divergence message (every metric ``None`` then), or ``None``.
    wall : float
        Seconds the evaluation took.
    """
    IAE: dict | None = None
    ISI: dict | None = None
    TV: dict | None = None
    chattering: dict | None = None
    reaching_time: dict | None = None
    reaching_tol: float | None = None
    duration: float | None = None
    effort: float | None = None
    khat_max: float | None = None
    khat_at_cap: float | None = None
    rotor_at_limit: float | None = None
    cost: float | None = None
    diverged: str | None = None
    wall: float | None = None

    @classmethod
    def of(cls, result, tol=1e-2, spectrum=True, **extra) -> "RunMetrics":
        """The metrics of a :class:`~afotis_casadi.sim.result.SimulationResult`; ``extra`` sets the other
        fields (``effort``, ``khat_max``, …)."""
        return cls(IAE=iae(result), ISI=isi(result), TV=total_variation(result),
                   chattering=chattering(result, spectrum=spectrum), reaching_time=reaching_times(result, tol),
                   reaching_tol=tol, duration=float(result.t_full[-1] + result.h), **extra)

    def __getitem__(self, key):
        if key not in self._fields():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self):
        return (k for k in self._fields() if getattr(self, k) is not None)

    def __len__(self):
        return sum(1 for _ in self)

    def __contains__(self, key):
        return key in self._fields() and getattr(self, key) is not None

    @classmethod
    def _fields(cls):
        return cls.__dataclass_fields__

    def to_dict(self) -> dict:
        """The set fields as a JSON-ready dict (``metrics.json``, ``results.json``)."""
        return dict(self.items())

    @property
    def iae_position(self) -> float:
        """``Σ IAE`` over x, y, z."""
        return sum(self.IAE[c] for c in POSITION)

    @property
    def torque_chattering(self) -> float:
        """The largest chattering index of the torques U2–U4."""
        return max(self.chattering["index"][u] for u in TORQUES)

    @property
    def torque_saturation(self) -> float:
        """The largest time-at-limit fraction of the torques U2–U4."""
        return max(self.chattering["saturation"][u] for u in TORQUES)

    def row(self) -> dict:
        """The metrics flat, one column each (:data:`ROW_COLUMNS`: ``results.csv`` of Monte Carlo, the S5
        table's quantiles); NaN for a diverged run."""
        if self.diverged:
            return dict.fromkeys(ROW_COLUMNS, math.nan)
        nan = lambda v: math.nan if v is None else v  # noqa: E731
        row = {f"IAE_{c}": self.IAE[c] for c in CHANNELS}
        row["IAE_position"] = self.iae_position
        row.update({f"ISI_{u}": self.ISI[u] for u in INPUT_NAMES})
        row.update({f"chattering_{u}": self.chattering["index"][u] for u in INPUT_NAMES})
        row.update({f"saturation_{u}": self.chattering["saturation"][u] for u in INPUT_NAMES})
        row.update({f"reaching_time_{c}": (self.reaching_time or {}).get(c, math.nan) for c in CHANNELS})
        row.update(chattering_torques=self.torque_chattering, saturation_torques=self.torque_saturation,
                   khat_max=nan(self.khat_max), khat_at_cap=nan(self.khat_at_cap))
        return row

    def or_infinite(self) -> "RunMetrics":
        """Itself, or for a diverged run the same with every IAE, ISI, TV, chattering and effort ``inf`` (so a
        table or a claim ranks it last)."""
        if not self.diverged:
            return self
        inf = float("inf")
        per_input = dict.fromkeys(INPUT_NAMES, inf)
        return dataclasses.replace(self, IAE=dict.fromkeys(CHANNELS, inf), ISI=dict(per_input), TV=dict(per_input),
                                   chattering={"index": dict(per_input), "saturation": dict(per_input)},
                                   effort=inf)

    @staticmethod
    def percentile(runs, q) -> "RunMetrics":
        """The ``q``-th percentile over ``runs`` of each IAE, ISI, TV, chattering index and time at a limit."""
        pick = {"IAE": lambda m: m.IAE, "ISI": lambda m: m.ISI, "TV": lambda m: m.TV,
                "index": lambda m: m.chattering["index"], "saturation": lambda m: m.chattering["saturation"]}
        p = {k: {n: float(np.percentile([f(m)[n] for m in runs], q)) for n in f(runs[0])} for k, f in pick.items()}
        return RunMetrics(IAE=p["IAE"], ISI=p["ISI"], TV=p["TV"],
                          chattering={"index": p["index"], "saturation": p["saturation"]})


def summary(result, tol=1e-2) -> dict:
    """All metrics of a run as a JSON-ready dict (:meth:`RunMetrics.of` ``.to_dict()``)."""
    return RunMetrics.of(result, tol).to_dict()
