"""Batch evaluation of many closed-loop runs: serially, on local processes, or on a Dask cluster.

A :class:`Job` is a plain, picklable description of one run (controller, scenario, seed, gains, …);
:func:`run_job` flies it and returns its metrics (derivations/09) and the tuning cost (derivations/08). An
:class:`Evaluator` maps jobs over a backend and returns results in job order, so serial, process and Dask
evaluation give the same numbers for the same jobs (each job is deterministic given its seed).

Processes are used rather than CasADi's ``map(…, "thread")``: the jobs of a Monte Carlo campaign differ in
their disturbance data and may diverge individually, which a per-job Python driver handles cleanly; each
worker builds (and JIT-compiles) a simulator once and reuses it for every job with the same structure.
"""
from __future__ import annotations

import dataclasses
import math
import threading
import time

import numpy as np

from ..errors import ParameterError, SimulationDiverged
from .metrics import RunMetrics

#: Cost assigned to a run that diverged, plus a term that ranks later failures as better (derivations/08 GA cost).
DIVERGED_COST = 1e6


@dataclasses.dataclass(frozen=True)
class Job:
    """One closed-loop run.

    Attributes
    ----------
    controller : registered controller name.
    scenario : scenario name (derivations/09).
    seed : seed of every random draw.
    gains : ``((name, value), …)`` overrides of the controller's defaults.
    duration : seconds (``None``: the scenario's path length).
    ground_effect : ``None`` = the scenario's setting.
    effort : weight ``w_U`` of the effort term of the cost (see :func:`cost`).
    h, jit : step size and whether the step is compiled with the C compiler.
    plant : ``((symbol, value), …)`` overrides of the *true* plant parameters (derivations/01 symbols) for parameter
        sweeps; the controller keeps the nominal ones. Replaces the scenario's parametric draw.
    vehicle : vehicle preset (derivations/01); its shipped gain set is the base of ``gains``.
    chatter, saturation : weights of the chattering-index and time-at-saturation terms of the cost.
    chatter_limit : with a chattering term, also ``HINGE_WEIGHT · Σ_j max(0, CI_j − limit)`` (a soft bound).
    saturation_limit : the saturation term counts only the time at a limit beyond this fraction, per input.
    rotor_saturation : weight of the time with a rotor at a bound of its thrust range (beyond ``saturation_limit``
        when given), for vehicles with rotors (derivations/01, "Allocation").
    gain_set : ``ga``, ``nlp`` or ``hand``: the base gains ``gains`` override.
    moments : ``euler`` (the model's torques) or ``body`` (the body moments a generated controller commands).
    """
    controller: str
    scenario: str = "S1"
    seed: int = 0
    gains: tuple = ()
    duration: float | None = None
    ground_effect: bool | None = None
    effort: float = 0.0
    h: float = 1e-3
    jit: bool = False
    plant: tuple = ()
    vehicle: str = "paper"
    chatter: float = 0.0
    saturation: float = 0.0
    gain_set: str = "ga"
    chatter_limit: float | None = None
    moments: str = "euler"
    saturation_limit: float | None = None
    rotor_saturation: float = 0.0

    @staticmethod
    def make(controller, scenario="S1", seed=0, gains=None, plant=None, **kw) -> "Job":
        """A hashable job: ``gains`` and ``plant`` overrides as sorted tuples, ``seed`` an int."""
        return Job(controller, scenario, int(seed), tuple(sorted((gains or {}).items())),
                   plant=tuple(sorted((plant or {}).items())), **kw)


def effort_integral(U, h, hover_thrust) -> float:
    """``∫ (U1 − m g)² + U2² + U3² + U4² dt``: ISI measured from hover (U1's ISI is dominated by
    ``(m g)² T``, which no gain can change)."""
    dev = np.array(U, dtype=float, copy=True)
    dev[:, 0] -= hover_thrust
    return float(np.sum(dev ** 2) * h)


#: weight of the hinge ``Σ_j max(0, CI_j − limit)`` (cost units per swing per second over the limit)
HINGE_WEIGHT = 10.0


def cost(iae: dict, effort_value: float, weight: float, chatter=None, w_chatter=0.0, w_saturation=0.0,
         khat_at_cap=0.0, chatter_limit=None, saturation_limit=None, w_rotor=0.0, rotor_fraction=0.0) -> float:
    """Tuning cost ``Σ_i IAE_i + w_U · effort + w_c Σ_j CI_j + w_s (Σ_j sat_j + cap)`` (derivations/08 plus the
    chattering terms of derivations/09; the unsmoothed, true cost). ``chatter`` is
    :func:`afotis_casadi.sim.metrics.chattering`; ``cap`` the fraction of time an adaptive gain sits at its
    projection bound (a gain held by its cap is an actuator held at its limit, derivations/06). With
    ``chatter_limit``, ``HINGE_WEIGHT · Σ_j max(0, CI_j − chatter_limit)`` is added: a soft bound on every
    input's index. With ``saturation_limit``, ``Σ_j sat_j`` becomes ``Σ_j max(0, sat_j − saturation_limit)``:
    a soft bound on every input's time at its limit (a near-time-optimal manoeuvre keeps its time there).
    ``w_rotor · rotor_fraction`` (beyond ``saturation_limit`` when given) weighs the time with a rotor at a bound of
    its thrust range."""
    c = sum(iae.values()) + weight * effort_value
    if w_rotor:
        c += w_rotor * max(0.0, rotor_fraction - (saturation_limit or 0.0))
    if chatter is not None:
        sat = chatter["saturation"].values()
        if saturation_limit is not None:
            sat = [max(0.0, v - saturation_limit) for v in sat]
        c += w_chatter * sum(chatter["index"].values()) + w_saturation * (sum(sat) + khat_at_cap)
        if chatter_limit is not None:
            c += HINGE_WEIGHT * sum(max(0.0, v - chatter_limit) for v in chatter["index"].values())
    return float(c)


def rotor_at_limit(result):
    """Fraction of steps with a rotor (or, on an ideal actuator, an axis) at a bound: the record's ``at_limit``
    count > 0 (``None`` for a law that does not record it)."""
    if "at_limit" not in result.names:
        return None
    return float(np.mean(result.series("at_limit") > 0))


def khat_at_cap(result, caps: dict, rel=1e-9) -> float:
    """Fraction of steps at which any adaptive gain ``k̂_c`` is at its projection bound ``caps[c]``."""
    at = np.zeros(result.n_steps or len(result.t), dtype=bool)
    for c, cap in caps.items():
        name = f"khat_{c}"
        if name in result.names:
            at |= result.series(name) >= (1 - rel) * cap
    return float(at.mean()) if at.size else 0.0


_SIMULATORS: dict = {}


def _simulator(job: Job):
    from ..model import scenarios
    from . import simulate
    scen = scenarios.get(job.scenario)
    ground = scen.ground_effect if job.ground_effect is None else job.ground_effect
    # per thread: a Dask worker may run several jobs at once, and a simulator's buffers are not shared
    ctrl = _controller(job)
    # built for the set's switches that are 0 (its features left out of the step): a tuner's sets share them
    off = ctrl.switches_off(dict(job.gains))
    key = (job.controller, scen.reference, ground, job.h, job.jit, job.vehicle, scen.loop, job.gain_set,
           job.moments, off, threading.get_ident())
    if key not in _SIMULATORS:
        from ..model import vehicles
        _SIMULATORS[key] = simulate.Simulator.for_scenario(ctrl, scen, params=vehicles.params(job.vehicle), h=job.h,
                                                           ground=ground, jit=job.jit, moments=job.moments, off=off)
    return _SIMULATORS[key], scen


_CONTROLLERS: dict = {}


def _controller(job: Job):
    from ..control import controllers
    key = (job.controller, job.gain_set, job.vehicle)
    if key not in _CONTROLLERS:
        _CONTROLLERS[key] = controllers.get(job.controller, tuned=job.gain_set, vehicle=job.vehicle)
    return _CONTROLLERS[key]


def run_job(job: Job) -> RunMetrics:
    """Fly ``job``: its :class:`~afotis_casadi.sim.metrics.RunMetrics` (IAE, ISI, TV, chattering without the
    spectrum, reaching times, effort, k̂, cost, wall).

    A diverged run is not an error here (a GA explores unstable gains): ``diverged`` holds the message and
    ``cost`` is ``DIVERGED_COST · (2 − t_div/T)``, so runs that fail later rank better.
    """
    t0 = time.perf_counter()
    sim, scen = _simulator(job)
    T = job.duration or sim.reference.duration
    true_params = None
    if job.plant:
        from ..model.params import PARAM_NAMES
        unknown = sorted(set(dict(job.plant)) - set(PARAM_NAMES))
        if unknown:
            raise ParameterError(f"unknown parameter {unknown[0]!r} (known: {', '.join(PARAM_NAMES)})")
        true_params = dataclasses.replace(sim.params, **dict(job.plant))  # validated by QuadParams
    try:
        r = sim.run(duration=T, disturbances=scen.with_seed(job.seed), gains=dict(job.gains),
                    true_params=true_params, info={"scenario": scen.name, "seed": job.seed}, record="metrics")
    except SimulationDiverged as exc:
        return RunMetrics(diverged=str(exc), cost=DIVERGED_COST * (2.0 - exc.t / T), wall=time.perf_counter() - t0)
    khat = [n for n in r.names if n.startswith("khat_")]
    at_cap = khat_at_cap(r, sim.controller.khat_caps(sim.params)) if khat else 0.0
    m = RunMetrics.of(r, spectrum=False, effort=effort_integral(r.U, r.h, sim.params.m * sim.params.g),
                      khat_max=float(max(r.series(n).max() for n in khat)) if khat else None,
                      khat_at_cap=at_cap if khat else None)  # no FFT per run: the index and the time at a limit
    rotors = rotor_at_limit(r)
    m.rotor_at_limit = rotors
    m.cost = cost(m.IAE, m.effort, job.effort, m.chattering, job.chatter, job.saturation, at_cap, job.chatter_limit,
                  job.saturation_limit, job.rotor_saturation, rotors or 0.0)
    m.wall = time.perf_counter() - t0
    return m


class Evaluator:
    """Evaluate lists of :class:`Job` serially, on ``workers`` local processes, or on a Dask cluster.

    Parameters
    ----------
    workers : number of local worker processes (1 = in this process).
    dask : address of a Dask scheduler (``tcp://HOST:PORT``) or a ``distributed.Client``; overrides
        ``workers``.
    timeout : seconds to wait when connecting to the Dask scheduler.

    Use as a context manager so worker processes and connections are closed.
    """

    def __init__(self, workers: int = 1, dask=None, timeout: float = 5.0):
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ParameterError(f"workers must be an integer >= 1, got {workers!r}")
        import os
        most = 4 * (os.cpu_count() or 1)
        if dask is None and workers > most:
            raise ParameterError(f"workers = {workers} local processes on {os.cpu_count()} cores: at most {most} "
                                 f"(use --dask for a cluster)")
        self.workers, self._pool, self._client, self._own_client = workers, None, None, False
        if dask is not None:
            self._client, self._own_client = _connect(dask, timeout), isinstance(dask, str)
            self.backend = "dask"
        elif workers > 1:
            import concurrent.futures
            import multiprocessing
            # spawn: a fresh interpreter per worker, never a fork of a process holding CasADi or threads
            self._pool = concurrent.futures.ProcessPoolExecutor(workers,
                                                                mp_context=multiprocessing.get_context("spawn"))
            self.backend = "processes"
        else:
            self.backend = "serial"

    def map(self, jobs, progress=None) -> list:
        """Results of :func:`run_job` for ``jobs``, in order. ``progress(done, total)`` after each job."""
        jobs = list(jobs)
        n = len(jobs)
        if self.backend == "serial":
            out = []
            for i, job in enumerate(jobs):
                out.append(run_job(job))
                if progress:
                    progress(i + 1, n)
            return out
        if self.backend == "processes":
            import concurrent.futures
            futures = {self._pool.submit(run_job, job): i for i, job in enumerate(jobs)}
        else:
            from distributed import as_completed
            fl = self._client.map(run_job, jobs, pure=False)
            futures = {f: i for i, f in enumerate(fl)}
        out = [None] * n
        done = 0
        completed = (concurrent.futures.as_completed(futures) if self.backend == "processes"
                     else as_completed(list(futures)))
        for fut in completed:
            out[futures[fut]] = fut.result()
            done += 1
            if progress:
                progress(done, n)
        return out

    def close(self):
        """Shut the process pool down and close a Dask client this evaluator opened."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if self._client is not None and self._own_client:
            self._client.close()
        self._client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _connect(address, timeout):
    try:
        from distributed import Client
    except ImportError:
        raise ParameterError("--dask needs the 'distributed' package (pip install 'dask[distributed]')") from None
    if isinstance(address, Client):
        return address
    if not isinstance(address, str) or "://" not in address:
        raise ParameterError(f"Dask scheduler address must look like tcp://HOST:PORT, got {address!r}")
    # the Client's timeout covers the connect, not a peer that accepts and never speaks the protocol (an
    # HTTP server on the port): connect in a helper thread and give up after the same timeout
    box = {}

    def connect():
        try:
            box["client"] = Client(address, timeout=f"{timeout}s")
        except BaseException as exc:  # handed to the caller below
            box["error"] = exc
    helper = threading.Thread(target=connect, daemon=True)  # a daemon: a hung peer cannot hold up the exit
    helper.start()
    helper.join(2 * timeout + 1)
    if helper.is_alive():
        raise ParameterError(f"the Dask scheduler at {address!r} did not answer within {2 * timeout + 1:g} s "
                             f"(is a Dask scheduler listening there?)")
    exc = box.get("error")
    if exc is None:
        return box["client"]
    if isinstance(exc, (OSError, TimeoutError)):
        raise ParameterError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from None
    # a junk handshake: the protocol layer fails in its own ways
    raise ParameterError(f"the peer at {address!r} is not a Dask scheduler ({type(exc).__name__}: "
                         f"{str(exc)[:120]})") from None


def progress_counter(label, stream=None):
    """A ``progress(done, total)`` callback printing ``label: done/total`` (throttled to ~10 lines)."""
    import sys
    stream = stream or sys.stderr
    state = {"last": -1}

    def report(done, total):
        q = math.floor(10 * done / total)
        if q > state["last"] or done == total:
            state["last"] = q
            stream.write(f"{label}: {done}/{total}\n")
            stream.flush()
    return report


def progress_bar(label, stream=None):
    """A ``progress(done, total)`` callback drawing a bar with the elapsed time and an ETA (from the mean
    time per finished run) on a terminal, or throttled lines (~10 %) otherwise."""
    import sys
    stream = stream or sys.stderr
    tty = hasattr(stream, "isatty") and stream.isatty()
    t0 = time.perf_counter()
    state = {"last": -1}

    def report(done, total):
        elapsed = time.perf_counter() - t0
        eta = elapsed / done * (total - done) if done else math.nan
        text = f"{label} {done}/{total}, {elapsed:.0f} s elapsed, ETA {eta:.0f} s"
        if tty:
            n = int(30 * done / total)
            stream.write(f"\r{label} [{'#' * n}{' ' * (30 - n)}] {done}/{total}  {elapsed:5.0f} s  ETA {eta:5.0f} s")
            if done == total:
                stream.write("\n")
        else:
            q = math.floor(10 * done / total)
            if q <= state["last"] and done != total:
                return
            state["last"] = q
            stream.write(text + "\n")
        stream.flush()
    return report
