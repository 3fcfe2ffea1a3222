"""Monte Carlo campaigns: one controller, one scenario, many seeds (derivations/09's S2 generalised).

:func:`montecarlo_response` flies ``seeds`` runs through a :class:`~afotis_casadi.sim.batch.Evaluator` (serial,
local processes or Dask: the same numbers, each run is deterministic given its seed) and returns one row of
metrics per seed. Metrics are computed by each worker right after its run (:func:`batch.run_job`), so a
campaign of any size holds one time series per worker at a time, never all of them. :func:`summarise` gives
the median, p5, p95 and max of every metric over the runs that did not diverge, and the diverged runs with
their seeds; :func:`write` writes ``results.csv`` (one row per seed), ``summary.json`` and the figures of
:func:`afotis_casadi.analysis.plots.montecarlo_plot` into a folder, atomically.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..files import atomic_folder
from . import batch
from .metrics import ROW_COLUMNS

#: the columns of :meth:`RunMetrics.row` a row keeps, in ``results.csv`` order (besides ``seed`` and ``diverged``)
COLUMNS = [c for c in ROW_COLUMNS if c not in ("chattering_torques", "saturation_torques", "khat_at_cap")]
QUANTILES = (("median", 50), ("p5", 5), ("p95", 95))


def _row(seed, r) -> dict:
    """``results.csv``'s row of seed ``seed``: its :meth:`~afotis_casadi.sim.metrics.RunMetrics.row` columns."""
    full = r.row()
    return {"seed": seed, "diverged": r.diverged or "", **{c: full[c] for c in COLUMNS}}


def jobs(controller, scenario, seeds, vehicle="paper", duration=None, gains=None, gain_set="ga", jit=True):
    """The campaign's :class:`batch.Job` list, one per seed."""
    seeds = list(seeds)
    if not seeds:
        raise ParameterError("a Monte Carlo campaign needs at least one seed")
    return [batch.Job.make(controller, scenario, s, gains, duration=duration, vehicle=vehicle, gain_set=gain_set,
                           jit=jit) for s in seeds]


def montecarlo_response(controller, scenario, seeds, vehicle="paper", duration=None, gains=None, gain_set="ga",
                        evaluator=None, progress=None, jit=True) -> list:
    """Fly ``controller`` through ``scenario`` once per seed and return one metrics row per seed.

    Parameters
    ----------
    controller : str
        A registered controller or a design ``FILE.py:FACTORY``.
    scenario : str
        A scenario name (:data:`afotis_casadi.model.scenarios.SCENARIOS`).
    seeds : iterable of int
        The seeds of the disturbance (and noise, parameter) draws.
    vehicle : str
        The vehicle preset flown (its shipped gains with ``gain_set``).
    duration : float, optional
        Seconds to fly (default: the scenario's path).
    gains : dict, optional
        Gain overrides on top of ``gain_set``.
    gain_set : str
        ``ga`` (the shipped default), ``nlp``, ``iae`` or ``hand``.
    evaluator : batch.Evaluator, optional
        Where the runs fly (serial, local processes, Dask); default serial.
    progress : callable, optional
        ``progress(done, total)`` after each run.
    jit : bool
        Fly the compiled loop (default) or CasADi's VM.

    Returns
    -------
    list of dict
        Per seed: ``seed``, ``diverged`` (the message or ``""``) and the :data:`COLUMNS` of
        :meth:`~afotis_casadi.sim.metrics.RunMetrics.row`.
    """
    js = jobs(controller, scenario, seeds, vehicle, duration, gains, gain_set, jit)
    own = evaluator is None
    evaluator = evaluator or batch.Evaluator()
    try:
        results = evaluator.map(js, progress=progress)
    finally:
        if own:
            evaluator.close()
    return [_row(j.seed, r) for j, r in zip(js, results)]


def summarise(rows) -> dict:
    """Per metric: ``median``, ``p5``, ``p95``, ``max`` over the runs that did not diverge (``nan`` where a
    metric is undefined, e.g. a sliding variable that never reached its layer, is left out of that metric);
    ``diverged``: ``[{"seed", "message"}]``; ``runs``: the number of rows."""
    ok = [r for r in rows if not r["diverged"]]
    out = {"runs": len(rows),
           "diverged": [{"seed": r["seed"], "message": r["diverged"]} for r in rows if r["diverged"]],
           "metrics": {}}
    for c in COLUMNS:
        v = np.array([r[c] for r in ok], dtype=float)
        v = v[np.isfinite(v)]
        stats = {q: (float(np.percentile(v, p)) if v.size else math.nan) for q, p in QUANTILES}
        stats["max"] = float(v.max()) if v.size else math.nan
        stats["n"] = int(v.size)
        out["metrics"][c] = stats
    return out


def read_csv(path) -> list:
    """Rows of a ``results.csv`` written by :func:`write` (numbers as floats, ``seed`` as int)."""
    with open(path, newline="") as f:
        rows = []
        for rec in csv.DictReader(f):
            row = {"seed": int(rec["seed"]), "diverged": rec["diverged"]}
            row.update({c: float(rec[c]) for c in COLUMNS})
            rows.append(row)
    return rows


def write(out_dir, rows, summary, info, figures=None) -> Path:
    """``results.csv``, ``summary.json`` and ``figures`` (name → matplotlib figure, e.g.
    :func:`afotis_casadi.analysis.plots.montecarlo_plot`; each closed once saved) into ``out_dir``, written in a
    private sibling folder and renamed into place (:class:`afotis_casadi.files.atomic_folder`)."""
    with atomic_folder(out_dir) as tmp:
        with open(tmp / "results.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["seed", "diverged"] + COLUMNS)
            w.writeheader()
            for r in rows:
                w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
        (tmp / "summary.json").write_text(json.dumps({**info, **summary}, indent=2, default=float))
        if figures:
            import matplotlib.pyplot as plt

            for name, fig in figures.items():
                fig.savefig(tmp / f"{name}.png", dpi=100)
                plt.close(fig)
    return Path(out_dir)
