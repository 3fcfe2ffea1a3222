"""Confidence intervals for the Monte Carlo % changes the claims use: a paired bootstrap over seeds.

A claim on S2 compares medians over the same seeds: seed ``i`` flies the same mass and inertia draw and the
same gusts for both controllers, so the two samples are paired. :func:`reduction_interval` resamples the seeds
with replacement (the same seeds for both controllers and for every channel of a claim) and recomputes the
claim's statistic, the % reduction of the summed per-channel medians (:func:`afotis_casadi.report.claims.
measured`'s quantity). The interval is the resamples' 2.5th and 97.5th percentiles (``scipy.stats.bootstrap``,
percentile method, a fixed seed: the same numbers on every run). A difference whose interval contains 0 is
*within noise*.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy import stats

#: resamples of every interval
N_RESAMPLES = 2000
#: the interval's level
LEVEL = 0.95


@dataclasses.dataclass(frozen=True)
class Interval:
    """A statistic and its bootstrap interval (``low``, ``high``); ``within_noise`` when it contains 0."""
    estimate: float
    low: float
    high: float

    @property
    def within_noise(self) -> bool:
        """Whether the interval contains 0 (the sign of the change is not established)."""
        return self.low <= 0.0 <= self.high

    def to_dict(self) -> dict:
        """The interval for ``results.json``: ``estimate``, ``low``, ``high`` and ``within_noise``."""
        return {"estimate": self.estimate, "low": self.low, "high": self.high, "within_noise": self.within_noise}


def _reduction(k):
    def stat(*samples, axis=-1):
        new = sum(np.median(s, axis=axis) for s in samples[:k])
        old = sum(np.median(s, axis=axis) for s in samples[k:])
        return 100.0 * (old - new) / old
    return stat


def reduction_interval(new, old, seed=0, n_resamples=N_RESAMPLES, level=LEVEL) -> Interval | None:
    """The % reduction ``100 (Σ median old − Σ median new) / Σ median old`` and its paired-bootstrap interval.

    Parameters
    ----------
    new, old : array_like, shape (channels, seeds) or (seeds,)
        The per-seed values of the compared controller and of the baseline, seed for seed.
    seed : int
        The resampling seed.

    Returns
    -------
    Interval or None
        ``None`` when a value is not finite (a diverged run) or there are fewer than two seeds.
    """
    new, old = np.atleast_2d(np.asarray(new, dtype=float)), np.atleast_2d(np.asarray(old, dtype=float))
    if new.shape != old.shape:
        raise ValueError(f"paired samples must have one shape, got {new.shape} and {old.shape}")
    if new.shape[1] < 2 or not (np.all(np.isfinite(new)) and np.all(np.isfinite(old))):
        return None
    stat = _reduction(new.shape[0])
    data = (*new, *old)
    est = float(stat(*data))
    if np.allclose(np.vstack(data), np.vstack(data)[:, :1]):  # every seed the same: no spread to resample
        return Interval(est, est, est)
    res = stats.bootstrap(data, stat, paired=True, vectorized=True, n_resamples=n_resamples,
                          confidence_level=level, method="percentile", rng=np.random.default_rng(seed))
    return Interval(est, float(res.confidence_interval.low), float(res.confidence_interval.high))
