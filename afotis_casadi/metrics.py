"""Performance metrics (SPEC §8).

``IAE_i = ∫|e_i| dt`` (attitude errors against the attitude loop's commanded reference: the command-filter
output for φ, θ and the path's ψd), ``ISI_j = ∫U_j² dt``, total variation ``Σ|U_{k+1} − U_k|`` (chattering
index) and the reaching time of each sliding variable. Integrals use the rectangle rule of the fixed-step
simulation (the input is held over each step).
"""
from __future__ import annotations

import numpy as np

from .controllers import CHANNELS
from .plant import INPUT_NAMES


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


def reaching_time(t, s, tol) -> float:
    """First time ``|s| ≤ tol`` (``nan`` if never)."""
    idx = np.nonzero(np.abs(np.asarray(s)) <= tol)[0]
    return float(t[idx[0]]) if idx.size else float("nan")


def reaching_times(result, tol=1e-2) -> dict:
    """Reaching time of every sliding variable ``s_<channel>`` in the record."""
    return {c: reaching_time(result.t, result[f"s_{c}"], tol) for c in CHANNELS if f"s_{c}" in result.names}


def summary(result, tol=1e-2) -> dict:
    """All metrics of a run as a JSON-ready dict."""
    return {"IAE": iae(result), "ISI": isi(result), "TV": total_variation(result),
            "reaching_time": reaching_times(result, tol), "reaching_tol": tol,
            "duration": float(result.t[-1] + result.h)}
