"""Disturbances of derivations/01, realised as seeded NumPy time series.

The closed-loop simulator takes them as exogenous, per-step inputs of its CasADi step function:
additive accelerations ``d`` (6 per step), a wind velocity (3 per step, Dryden) and per-step drag scale
factors (6 per step). Every random draw comes from :func:`numpy.random.default_rng` seeded from one
``seed`` through independent :class:`numpy.random.SeedSequence` children, so switching one disturbance
on or off never changes the draws of another.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import ParameterError
from .params import QuadParams

FT = 0.3048  # m per ft

#: R155 gust windows (derivations/01 choice): dx on [10, 30] ∪ [90, 110], dy on [10, 50] ∪ [110, 140].
R155_WINDOWS = {"x": ((10.0, 30.0), (90.0, 110.0)), "y": ((10.0, 50.0), (110.0, 140.0))}


def _in_windows(t, windows):
    if windows is None:
        return np.ones_like(t, dtype=bool)
    mask = np.zeros_like(t, dtype=bool)
    for a, b in windows:
        mask |= (t >= a) & (t <= b)
    return mask


_WIND_CACHE: dict = {}


def wind_like(t, windows=None) -> np.ndarray:
    """Labbadi's Eq. 73 wind-like accelerations (derivations/01), shape (len(t), 6).

    ``windows`` maps ``"x"``/``"y"`` to gust windows; ``None`` (or a missing key) means always on. A function
    of time only (no seed): the last few time grids are cached (a Monte Carlo campaign redraws only the rest).
    """
    t = np.asarray(t, dtype=float)
    windows = windows or {}
    key = (t.size, t.tobytes()[:64], t.tobytes()[-64:], repr(sorted(windows.items())))
    hit = _WIND_CACHE.get(key)
    if hit is not None and np.array_equal(hit[0], t):
        return hit[1].copy()
    d = _wind_like(t, windows)
    if len(_WIND_CACHE) >= 4:
        _WIND_CACHE.pop(next(iter(_WIND_CACHE)))
    _WIND_CACHE[key] = (t.copy(), d.copy())
    return d


def _wind_like(t, windows):
    d = np.zeros((t.size, 6))
    d[:, 0] = -(0.8 * np.sin(0.1013 * t - 3.0403) + 0.4 * np.sin(0.4488 * t - 13.464)
                + 0.08 * np.sin(1.5708 * t - 15 * np.pi) + 0.056 * np.sin(0.2856 * t - 8.568))
    d[:, 0] *= _in_windows(t, windows.get("x"))
    d[:, 1] = (0.5 * np.sin(0.4 * t) + 0.5 * np.cos(0.7 * t)) * _in_windows(t, windows.get("y"))
    d[:, 2] = 0.5 * np.cos(0.7 * t)
    d[:, 3] = 0.5 * np.cos(0.4 * t)
    d[:, 4] = 0.5 * np.sin(0.5 * t)
    d[:, 5] = 0.5 * np.sin(0.7 * t)
    return d


def drag_variation(t, rng, amplitude=0.5, period=5.0) -> np.ndarray:
    """Scale factors ``1 + a r_i(t)`` of ``K1..K6`` (derivations/01), shape (len(t), 6).

    ``r_i`` is piecewise-constant uniform on [−1, 1], redrawn every ``period`` s, for i ∈ {x, y, z, ψ}
    (K1, K2, K3, K6); K4 and K5 are not varied.
    """
    t = np.asarray(t, dtype=float)
    n_periods = int(np.floor(t.max() / period)) + 1 if t.size else 1
    r = rng.uniform(-1.0, 1.0, size=(n_periods, 4))
    idx = np.clip(np.floor(t / period).astype(int), 0, n_periods - 1)
    scale = np.ones((t.size, 6))
    scale[:, [0, 1, 2, 5]] = 1.0 + amplitude * r[idx]
    return scale


def parametric(params: QuadParams, rng, fraction=0.3) -> QuadParams:
    """True ``m, Ix, Iy, Iz`` = nominal × (1 + fraction·u), u ~ U[−1, 1] (derivations/01)."""
    u = rng.uniform(-1.0, 1.0, size=4)
    return params.replace(m=params.m * (1 + fraction * u[0]), Ix=params.Ix * (1 + fraction * u[1]),
                          Iy=params.Iy * (1 + fraction * u[2]), Iz=params.Iz * (1 + fraction * u[3]))


def dryden_scales(w20, altitude):
    """MIL-F-8785C low-altitude intensities and scale lengths (m, m/s) at ``altitude`` m.

    ``σ_w = 0.1 W20``, ``σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4``, ``L_w = h``,
    ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2`` with h in ft, floored at the model's 10 ft validity limit.
    """
    h = max(altitude / FT, 10.0)
    sigma_w = 0.1 * w20
    k = 0.177 + 0.000823 * h
    sigma_uv = sigma_w / k ** 0.4
    L_uv = h / k ** 1.2 * FT
    return np.array([sigma_uv, sigma_uv, sigma_w]), np.array([L_uv, L_uv, h * FT])


def dryden_filters(w20, altitude, airspeed):
    """Continuous Dryden shaping filters (u, v, w) as python-control transfer functions.

    Normalised for unit two-sided white noise, so the output standard deviation is σ:
    ``H_u = σ_u √(2T_u) / (1 + T_u s)``, ``H_{v,w} = σ √T (1 + √3 T s) / (1 + T s)²`` with ``T = L/V``.
    (MIL-F-8785C writes ``√(2L/(πV))`` for a one-sided PSD; the √π difference is that convention.)
    """
    import control
    sigma, L = dryden_scales(w20, altitude)
    T = L / airspeed
    tfs = [control.tf([sigma[0] * math.sqrt(2 * T[0])], [T[0], 1])]
    for i in (1, 2):
        num = sigma[i] * math.sqrt(T[i]) * np.array([math.sqrt(3) * T[i], 1])
        tfs.append(control.tf(num, np.polymul([T[i], 1], [T[i], 1])))
    return tfs, sigma


def dryden(t, rng, w20, altitude=2.0, airspeed=2.0) -> np.ndarray:
    """Dryden gust velocities (m/s), shape (len(t), 3), for a uniform step ``h = t[1] − t[0]``.

    Seeded white noise scaled by 1/√h drives each filter discretised by exact ZOH, so the realised RMS is
    σ whatever h (derivations/01). The filters are designed at a fixed ``altitude`` and ``airspeed`` (a hovering
    quadrotor has no meaningful airspeed; defaults 2 m and 2 m/s).
    """
    import control
    import scipy.signal  # here, not at import: it costs a CLI run about a second and a half
    t = np.asarray(t, dtype=float)
    if w20 < 0 or not math.isfinite(w20):
        raise ParameterError(f"wind speed W20 must be a finite number >= 0, got {w20!r}")
    if not (airspeed > 0 and math.isfinite(airspeed)):
        raise ParameterError(f"Dryden airspeed must be > 0, got {airspeed!r}")
    if t.size < 2:
        return np.zeros((t.size, 3))
    h = t[1] - t[0]
    tfs, _ = dryden_filters(w20, altitude, airspeed)
    noise = rng.standard_normal((t.size, 3)) / math.sqrt(h)
    out = np.zeros((t.size, 3))
    for i, H in enumerate(tfs):
        Hd = control.c2d(H, h, method="zoh")
        num, den = np.ravel(Hd.num[0][0]), np.ravel(Hd.den[0][0])
        out[:, i] = scipy.signal.lfilter(num, den, noise[:, i])
    return out


@dataclasses.dataclass(frozen=True)
class Disturbances:
    """Which disturbances act in a run (derivations/01), and their seed.

    Attributes
    ----------
    wind_like : bool
        Eq. 73 accelerations; ``windows`` gives the dx/dy gust windows (``None`` = always on).
    drag_variation : bool
        Piecewise-constant drag coefficient variation (scenario S1).
    parametric : float
        Fraction of uncertainty in m, Ix, Iy, Iz (0.3 in scenario S2); 0 = nominal plant.
    dryden_w20 : float or None
        Dryden turbulence with wind speed at 20 ft (m/s); ``None`` = off.
    dryden_cw : float
        Linear drag ``c_w`` (N·s/m) turning gust velocity into force ``c_w (v_wind − v)``.
    seed : int
    """
    wind_like: bool = False
    windows: dict | None = None
    drag_variation: bool = False
    parametric: float = 0.0
    dryden_w20: float | None = None
    dryden_cw: float = 0.25
    dryden_altitude: float = 2.0
    dryden_airspeed: float = 2.0
    seed: int = 0

    def __post_init__(self):
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ParameterError(f"seed must be a non-negative integer, got {self.seed!r}")
        if not (0 <= self.parametric < 1):
            raise ParameterError(f"parametric uncertainty fraction must be in [0, 1), got {self.parametric!r}")
        if self.dryden_cw < 0 or not math.isfinite(self.dryden_cw):
            raise ParameterError(f"Dryden drag c_w must be >= 0, got {self.dryden_cw!r}")

    def realise(self, t, params: QuadParams):
        """Draw the time series for the times ``t``.

        Returns
        -------
        d : (N, 6) additive accelerations
        v_wind : (N, 3) gust velocities (zero without Dryden)
        drag_scale : (N, 6) factors on K1..K6
        true_params : QuadParams of the plant (nominal unless ``parametric`` > 0)
        """
        t = np.asarray(t, dtype=float)
        ss = np.random.SeedSequence(int(self.seed))
        rng_drag, rng_param, rng_dryden = (np.random.default_rng(s) for s in ss.spawn(3))
        d = wind_like(t, self.windows) if self.wind_like else np.zeros((t.size, 6))
        scale = drag_variation(t, rng_drag) if self.drag_variation else np.ones((t.size, 6))
        true_params = parametric(params, rng_param, self.parametric) if self.parametric > 0 else params
        if self.dryden_w20 is not None:
            v_wind = dryden(t, rng_dryden, self.dryden_w20, self.dryden_altitude, self.dryden_airspeed)
        else:
            v_wind = np.zeros((t.size, 3))
        return d, v_wind, scale, true_params
