"""The time series of one closed-loop run, and what it saves (:class:`SimulationResult`)."""
from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ..errors import ParameterError
from ..model import plant
from ..model.loop import IDEAL, MAX_STEP, MIN_STEP, LoopSettings, check_step  # noqa: F401 (re-exported)
from ..model.names import CHANNELS


@dataclasses.dataclass
class SimulationResult:
    """Time series of one closed-loop run (index k: time ``t[k]``, input held on ``[t[k], t[k+1])``).

    Attributes
    ----------
    t : (N,) times.
    x : (N, 12) plant states at ``t``; ``x_final`` the state after the last step.
    record : (N, n) per-step record; columns by name with :meth:`__getitem__`.
    names : record column names (references ``x_d…``, inputs ``U1…U4``, errors ``e_x…``, signals).
    memory_final : controller memory after the last step.
    info : run settings (controller, gains, scenario, seed, h, …).
    """
    t: np.ndarray
    x: np.ndarray
    x_final: np.ndarray
    record: np.ndarray
    names: list
    memory_final: np.ndarray
    info: dict
    full: dict | None = None
    n_steps: int | None = None
    #: the steps between two rows of ``t``/``x``/``record`` (1: every step)
    stride: int = 1

    def series(self, name):
        """Signal ``name`` at every step: the full-rate metric column of a decimated run, else the record."""
        if self.full is not None and name in self.full:
            return self.full[name]
        return self[name]

    @property
    def t_full(self):
        """The time of every step (also for a decimated run)."""
        return self.t if self.full is None else np.arange(self.n_steps) * self.h

    def __getitem__(self, name):
        if name in plant.STATE_NAMES:
            return self.x[:, plant.STATE_NAMES.index(name)]
        try:
            return self.record[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"no signal {name!r} (states: {', '.join(plant.STATE_NAMES)}; "
                           f"record: {', '.join(self.names)})") from None

    @functools.cached_property
    def U(self):
        """(N, 4) inputs at every step (a C-ordered copy, made once: every metric reads it, and sums in
        the same order whether the run was decimated or not)."""
        if self.full is not None:
            return np.column_stack([self.full[n] for n in plant.INPUT_NAMES])
        return np.ascontiguousarray(self.record[:, [self.names.index(n) for n in plant.INPUT_NAMES]])

    @functools.cached_property
    def errors(self):
        """(N, 6) tracking errors at every step (a copy, made once)."""
        if self.full is not None:
            return np.column_stack([self.full[f"e_{c}"] for c in CHANNELS])
        return np.ascontiguousarray(self.record[:, [self.names.index(f"e_{c}") for c in CHANNELS]])

    @property
    def h(self):
        """The step size (s) of the run."""
        return self.info["h"]

    def save(self, path, every: int = 1, dtype=None):
        """Write the series to a compressed ``.npz`` (keys: t, x, x_final, record, names, info as JSON).

        ``every``: keep every n-th row; ``dtype``: e.g. ``np.float32`` for the state and record columns
        (``t`` and ``x_final`` stay float64; a record with values beyond that type stays float64).
        ``info["saved"]`` says what was kept.
        """
        import json
        every = int(every)
        if every < 1:
            raise ParameterError(f"every must be >= 1, got {every!r}")
        x, rec = self.x[::every], self.record[::every]
        if dtype is not None:  # values a float32 cannot hold (a flight gone wild) keep the file in float64
            top = np.finfo(dtype).max
            if any(np.any(np.abs(a[np.isfinite(a)]) > top) for a in (x, rec)):
                dtype = None
        cast = (lambda a: a) if dtype is None else (lambda a: np.asarray(a, dtype=dtype))
        info = {**self.info, "saved": {"every": every * self.stride, "dtype": np.dtype(dtype or self.x.dtype).name}}
        np.savez_compressed(path, t=self.t[::every], x=cast(x), x_final=self.x_final,
                            record=cast(rec), names=np.array(self.names),
                            info=json.dumps(info, default=str))
