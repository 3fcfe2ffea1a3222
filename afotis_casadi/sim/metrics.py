"""Performance metrics (SPEC §8).

``IAE_i = ∫|e_i| dt`` (attitude errors against the attitude loop's commanded reference: the command-filter
output for φ, θ and the path's ψd), ``ISI_j = ∫U_j² dt``, total variation ``TV_j = Σ|U_{k+1} − U_k|`` and
the reaching time of each sliding variable. Integrals use the rectangle rule of the fixed-step simulation
(the input is held over each step).

Chattering (SPEC §8), per input ``j`` with limit ``U_j,max`` (the vehicle's resolved limits):

* chattering index ``CI_j = TV_j / (T · U_j,max)``: full-range swings per second (a smooth law stays near or
  below 1 /s; a sign law at 1 kHz reaches ~10³ /s);
* time at saturation: the fraction of steps with ``|U_j| ≥ (1 − 10⁻⁶) U_j,max`` (U1 also at 0);
* high-frequency power: the fraction of the power of ``U_j − mean(U_j)`` above ``f_c`` (default 10 Hz),
  from the periodogram (``numpy.fft.rfft``) of the whole run.
"""
from __future__ import annotations

import numpy as np

from ..model.names import CHANNELS, INPUT_NAMES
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


#: SPEC §8: a smooth, flyable controller's chattering index stays near or below 1 full-range swing per second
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


def summary(result, tol=1e-2) -> dict:
    """All metrics of a run as a JSON-ready dict."""
    return {"IAE": iae(result), "ISI": isi(result), "TV": total_variation(result),
            "chattering": chattering(result),
            "reaching_time": reaching_times(result, tol), "reaching_tol": tol,
            "duration": float(result.t_full[-1] + result.h)}
