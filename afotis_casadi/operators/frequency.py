"""Frequency-response analysis of fractional operators through python-control (derivations/02 targets).

:func:`to_control` turns a realisation into a python-control system (continuous or discrete state space,
sections in series); :func:`error_response` compares its response with the ideal ``(jω)^r``;
:func:`error_table` reduces that to max/RMS over the band and its inner part; :func:`bode_plot` draws it.
"""
from __future__ import annotations

import math

import control
import numpy as np

from ..errors import ParameterError
from .fractional import GrunwaldLetnikov, SectionOperator, _check_band


def to_control(op, discrete=True):
    """The operator as a python-control LTI system.

    Returns ``(sys, extra)`` where the full response is ``sys(jω) · extra(ω)``: ``extra`` carries the exact
    differentiators ``(jω)^n`` of a continuous realisation (improper, so not a state space), else 1.
    """
    if isinstance(op, GrunwaldLetnikov):
        if not discrete:
            raise ParameterError("Grünwald–Letnikov is a discrete operator: analyse it with discrete=True")
        num = op.h ** (-op.order) * op.weights
        return control.tf(num, np.r_[1.0, np.zeros(op.memory)], op.h), (lambda w: 1.0)
    if not isinstance(op, SectionOperator):
        raise ParameterError(f"cannot analyse {op!r}")
    dt = op.h if discrete else 0
    systems = []
    for blk in op.blocks:
        if discrete:
            systems.append(control.ss(blk.ad, blk.bd, blk.cd, blk.dd, dt))
        else:
            systems.append(control.ss(blk.a, blk.b, blk.c, blk.d))
    sys = control.ss([], [], [], [[op.gain]], dt)
    for s in systems:
        sys = control.series(sys, s)
    if discrete:
        for _ in range(op.n_differences):
            sys = control.series(sys, control.ss(0, 1, -1 / op.h, 1 / op.h, dt))
        return sys, (lambda w: 1.0)
    return sys, (lambda w: (1j * np.asarray(w)) ** op.n_differences)


def error_response(op, omega, discrete=True):
    """Magnitude (dB) and phase (deg) error of ``op`` against ``(jω)^r`` at ``omega`` (rad/s)."""
    omega = np.asarray(omega, dtype=float)
    if discrete and np.any(omega >= math.pi / op.h):
        raise ParameterError(f"frequencies must stay below the Nyquist frequency π/h = {math.pi / op.h:g} rad/s")
    sys, extra = to_control(op, discrete)
    resp = control.frequency_response(sys, omega)
    H = np.asarray(resp.complex).ravel() * extra(omega)
    mag = 20 * np.log10(np.abs(H)) - 20 * op.order * np.log10(omega)
    phase = np.degrees(np.angle(H * np.exp(-1j * op.order * math.pi / 2)))
    return {"omega": omega, "H": H, "mag_db": mag, "phase_deg": phase}


def _stats(x):
    return {"max": float(np.max(np.abs(x))), "rms": float(np.sqrt(np.mean(x ** 2)))}


def inner_band(band):
    """The band one decade inside each end (``[10 ωb, ωh/10]``), or ``None`` if that is empty."""
    wb, wh = band
    return (10 * wb, wh / 10) if wh / wb > 100 else None


def error_table(op, band=None, n=2000, discrete=True):
    """Max and RMS error (dB, deg) of ``op`` against ``(jω)^r`` over ``band`` and its inner decade.

    Parameters
    ----------
    op : Operator
        A realised operator.
    band : (float, float), optional
        rad/s; default the operator's design band.
    n : int
        Points of the log grid.
    discrete : bool
        The discrete realisation (``z = e^{jωh}``) or the continuous approximation.

    Returns
    -------
    dict
        ``{label: {"band", "mag_db": {"max", "rms"}, "phase_deg": {"max", "rms"}}}`` for the full band and the
        inner decade (:func:`format_table` prints it).
    """
    band = _check_band(band if band is not None else getattr(op, "band", (0.02, 50.0)))
    rows = {}
    for label, b in (("full", band), ("inner", inner_band(band))):
        if b is None:
            continue
        r = error_response(op, np.logspace(math.log10(b[0]), math.log10(b[1]), n), discrete)
        rows[label] = {"band": list(b), "mag_db": _stats(r["mag_db"]), "phase_deg": _stats(r["phase_deg"])}
    return rows


def format_table(op, table):
    """The table of :func:`band_errors` as aligned text: max and RMS magnitude (dB) and phase (deg) error per band."""
    lines = [op.describe(), "",
             f"{'band [rad/s]':<20} {'max |dB|':>9} {'RMS dB':>9} {'max |deg|':>10} {'RMS deg':>9}"]
    for label, row in table.items():
        b = f"{label} [{row['band'][0]:g}, {row['band'][1]:g}]"
        lines.append(f"{b:<20} {row['mag_db']['max']:9.4f} {row['mag_db']['rms']:9.4f} "
                     f"{row['phase_deg']['max']:10.3f} {row['phase_deg']['rms']:9.3f}")
    return "\n".join(lines)


def bode_plot(op, band=None, discrete=True, n=600):
    """Bode magnitude and phase of ``op`` against the ideal ``(jω)^r``, two decades around ``band``.

    Parameters
    ----------
    op, band, discrete, n
        As for :func:`error_table` (``n`` points, default 600).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt
    band = _check_band(band if band is not None else getattr(op, "band", (0.02, 50.0)))
    hi = band[1] * 100
    if discrete:
        hi = min(hi, 0.9 * math.pi / op.h)
    w = np.logspace(math.log10(band[0] / 100), math.log10(hi), n)
    r = error_response(op, w, discrete)
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    a1.semilogx(w, 20 * np.log10(np.abs(r["H"])), label="realisation")
    a1.semilogx(w, 20 * op.order * np.log10(w), "k--", label=f"(jω)^{op.order:g}")
    a2.semilogx(w, np.degrees(np.angle(r["H"])), label="realisation")
    a2.semilogx(w, np.full_like(w, op.order * 90), "k--", label="ideal")
    for a in (a1, a2):
        a.axvspan(*band, color="0.9", zorder=0)
        a.grid(alpha=0.3, which="both")
    a1.set_ylabel("magnitude [dB]"), a2.set_ylabel("phase [deg]"), a2.set_xlabel("ω [rad/s]")
    a1.legend(fontsize=8)
    a1.set_title(op.describe(), fontsize=9)
    fig.tight_layout()
    return fig
