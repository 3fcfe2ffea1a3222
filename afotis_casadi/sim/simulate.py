"""Closed-loop simulation (:class:`Simulator`): the step of :mod:`afotis_casadi.sim.step` rolled out in chunks,
compiled with the C compiler (:mod:`afotis_casadi.sim.compiled`) or with CasADi's ``mapaccum``; between chunks the
run is checked for divergence and progress is reported.
"""
from __future__ import annotations

import collections
import dataclasses
import hashlib
import math
import os
import sys
import threading
import time

import casadi as ca
import numpy as np

from ..control.cascade import CascadeController
from ..errors import ParameterError, SimulationDiverged
from ..model import plant
from ..model.disturbances import Disturbances
from ..model.loop import IDEAL, LoopSettings
from ..model.params import NOMINAL, PARAM_NAMES, QuadParams
from ..model.references import Reference, builtin
from .compiled import CompileError, Rollout, Sampler, prefault
from .hoisting import hoist_parameters
from .result import SimulationResult
from .step import TILT_LIMIT, LoopLayout, build_step, exogenous


def _available_memory():
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 8 * 2 ** 30


#: the last few exogenous and reference sample arrays, shared by every simulator of this process: a tuner or
#: a rematch builds one simulator per controller for the same scenario and seed, and realising S1's 155,000
#: steps of reference, gusts and noise costs ~0.3 s each time (the arrays are read-only)
_SHARED = collections.OrderedDict()
_SHARED_SIZE = 8
_SHARED_LOCK = threading.Lock()


def _shared(key, make):
    with _SHARED_LOCK:
        if key in _SHARED:
            _SHARED.move_to_end(key)
            return _SHARED[key]
    value = make()
    with _SHARED_LOCK:
        _SHARED[key] = value
        while len(_SHARED) > _SHARED_SIZE:
            _SHARED.popitem(last=False)
    return value


class Simulator:
    """A compiled closed loop for one controller, reference and plant configuration.

    Building the graph costs a few hundred ms; :meth:`run` can then be called for many gains, parameter
    sets and disturbance draws without rebuilding. :meth:`for_scenario` builds the one of a scenario.

    Parameters
    ----------
    controller : CascadeController
    reference : Reference
        The path flown.
    h : float
        The plant step (s); the controller runs every ``loop`` control period.
    params : QuadParams
        The vehicle: the controller's nominal parameters, and the plant's unless :meth:`run` is given others.
    ground : bool
        Ground effect on.
    integrator : {"euler", "rk4"}
    chunk : int
        Steps a chunk: CasADi's VM holds ``chunk`` steps at a time, and progress is reported a chunk at a time.
    jit : bool
        Fly the loop compiled with the C compiler (:class:`~afotis_casadi.sim.compiled.Rollout`, cached
        across processes) instead of CasADi's VM; the numbers are the same.
    loop : LoopSettings
        Control period, delay and sensor noise.
    moments : {"euler", "body"}
        What the controller commands: the model's Euler-axis torques (derivations/01), or the body moments a
        generated controller for a real airframe commands (:func:`~afotis_casadi.sim.step.build_step`).
    off : names of switch gains built as a constant 0 (``controller.switches_off(gains)``): the features they
        switch off leave the step (S1's AFOTISMC step: the measurement filters and ``sig``'s finite-slope
        regions), the numbers are the same; :meth:`run` then refuses a set with one of them non-zero.
    """

    def __init__(self, controller: CascadeController, reference: Reference, h: float = 1e-3,
                 params: QuadParams = NOMINAL, ground: bool = False, integrator: str = "euler",
                 chunk: int = 5000, jit: bool = False, loop: LoopSettings = IDEAL, moments: str = "euler",
                 off=()):
        t0 = time.perf_counter()
        self.controller, self.reference, self.h, self.params = controller, reference, float(h), params
        self.ground, self.integrator, self.jit, self.loop = ground, integrator, bool(jit), loop
        self.moments, self.off = moments, tuple(off)
        self.step, self.names, self.layout = build_step(controller, reference, h, params, ground, integrator,
                                                        loop=loop, moments=moments, off=self.off)
        self._step_hoisted, self._theta = hoist_parameters(self.step)
        self.chunk = int(chunk)
        if self.chunk < 1:
            raise ParameterError(f"chunk must be >= 1, got {chunk!r}")
        self._rollouts, self._buffers, self._compiled = {}, {}, None
        self.build_time = time.perf_counter() - t0
        #: build, compile (of the rolled-out loop, when ``jit``) and run times of the last :meth:`run`
        self.timing = {"build_s": self.build_time, "compile_s": 0.0, "run_s": 0.0, "steps": 0}

    @classmethod
    def for_scenario(cls, controller: CascadeController, scenario, params: QuadParams = NOMINAL,
                     h: float = 1e-3, ground: bool | None = None, reference: Reference | None = None, **kw):
        """The simulator of ``scenario`` (a :class:`~afotis_casadi.model.scenarios.Scenario`): its builtin
        reference, ground effect and loop (control period, delay, sensor noise).

        Parameters
        ----------
        controller, params, h
            As for the constructor (``params``: the vehicle flown).
        ground
            Ground effect; ``None`` takes the scenario's.
        reference
            A reference other than the scenario's (``simulate --reference FILE``).
        **kw
            ``integrator``, ``chunk``, ``jit``, ``loop`` (a loop other than the scenario's), ``moments``.

        Returns
        -------
        Simulator
        """
        kw.setdefault("loop", scenario.loop)
        return cls(controller, builtin(scenario.reference) if reference is None else reference, h=h, params=params,
                   ground=scenario.ground_effect if ground is None else ground, **kw)

    def rollout(self, n):
        """``mapaccum`` of ``n`` steps with constant inputs (parameters, gains) given once (cached).

        The purely parametric part of the step (e.g. Oustaloup coefficients as functions of a tunable α)
        is evaluated once per call, not once per step.
        """
        if n not in self._rollouts:
            acc = self._step_hoisted.mapaccum(f"mapaccum_{n}", n)
            ins = [ca.MX.sym(self.step.name_in(i), self.step.size1_in(i), n if i in (1, 2, 3) else 1)
                   for i in range(self.step.n_in())]
            theta = self._theta(*ins[4:])
            self._rollouts[n] = ca.Function(f"rollout_{n}", ins, acc(*ins, theta),
                                            self.step.name_in(), ["X_traj", "Y"])
        return self._rollouts[n]

    def _reference_key(self):
        """What the reference samples depend on besides the steps (the reference's graph, the step)."""
        if getattr(self, "_ref_key", None) is None:
            graph = hashlib.sha256(self.reference.function().serialize().encode()).hexdigest()
            self._ref_key = (graph, self.h, self.jit)
        return self._ref_key

    def _exogenous_key(self):
        """What the exogenous samples depend on besides the disturbances and the steps."""
        return (self.h, self.params.vector().tobytes(), repr(self.loop), self.layout.sampled, self.layout.noise)

    def exogenous(self, disturbances: Disturbances, t):
        """Per-step exogenous samples of this loop ``(exo (N, n_exo), true parameters)``: the disturbances
        (:func:`exogenous`), then the control-instant ticks and the sensor noise when the loop has them."""
        exo, drawn = exogenous(disturbances, t, self.params)
        lay = self.layout
        cols = [exo]
        if lay.sampled:
            cols.append(self.loop.ticks(t.size, self.h)[:, None])
        if lay.noise:
            cols.append(self.loop.noise.realise(t.size, self.h, disturbances.seed))
        return (np.ascontiguousarray(np.column_stack(cols)) if len(cols) > 1 else exo), drawn

    def _exogenous_cached(self, disturbances, n_steps, t):
        """:meth:`exogenous` for the run's steps, from the process's shared samples: a tuner flies many gain
        sets through one scenario and seed, and realising its gusts and noise again each time was a sixth of
        a run. The arrays are read-only (every run reads them; none writes them)."""
        def make():
            exo, drawn = self.exogenous(disturbances, t)
            exo.flags.writeable = False
            return exo, drawn
        # the disturbances' fields hold dicts: their exact repr is the key
        return _shared(("exo", repr(disturbances), n_steps, *self._exogenous_key()), make)

    def exogenous_samples(self, disturbances: Disturbances, n_steps: int):
        """:meth:`exogenous` at the first ``n_steps`` step times, read-only, shared with every simulator of
        this process with the same step, parameters and loop."""
        return self._exogenous_cached(disturbances, n_steps, np.arange(n_steps) * self.h)

    def initial_state(self, x0=None):
        """``X(0)``: the plant state (default: the reference's), the controller's initial memory, rotors at the
        nominal hover speed, and the nominal hover command held and in the delay line."""
        x0 = self.reference.x0 if x0 is None else np.asarray(x0, dtype=float)
        if x0.shape != (plant.N_STATE,) or not np.all(np.isfinite(x0)):
            raise ParameterError(f"initial state must be 12 finite numbers, got {x0!r}")
        if getattr(self, "_memory0", None) is None:  # building the operators to size it costs ~30 ms
            self._memory0 = self.controller.initial_memory()
        parts = [x0, self._memory0]
        lay = self.layout
        if lay.motors:
            parts.append(np.full(4, self.params.hover_speed()))
        if lay.sampled:
            hover = np.array([self.params.m * self.params.g, 0.0, 0.0, 0.0])
            parts.append(np.tile(hover, 1 + lay.delay))
        return np.concatenate(parts)

    def reference_samples(self, n_steps):
        """``[r, ṙ, r̈]`` at the ``n_steps`` step times, shape (n_steps, 12), read-only (from the process's
        shared samples)."""
        return _shared(("ref", n_steps, *self._reference_key()), lambda: self._reference_samples(n_steps))

    def _reference_samples(self, n_steps):
        t = np.arange(n_steps) * self.h
        r = None
        if self.jit:  # compiled (cached across processes): the VM's map costs ~1 s for S1
            try:
                r, rd, rdd = Sampler(self.reference.function()).sample(t)
            except CompileError:
                r = None
        if r is None:
            r, rd, rdd = self.reference.evaluate(t)
        out = np.ascontiguousarray(np.column_stack([r, rd, rdd]))
        out.flags.writeable = False
        return out

    def compiled(self):
        """The loop compiled with the C compiler (:class:`afotis_casadi.sim.compiled.Rollout`, cached across
        processes), or ``None`` — no compiler, or ``jit`` off — to run in CasADi's VM. A missing or failing
        compiler gives a one-line note on stderr."""
        if self.jit and self._compiled is None:
            try:
                self._compiled = Rollout(self._step_hoisted, tilt=slice(3, 5), tilt_limit=TILT_LIMIT)
                self.timing["compile_s"] = self._compiled.compile_s
            except CompileError as exc:
                sys.stderr.write(f"afotis: note: running in CasADi's VM ({exc})\n")
                self.jit = False
        return self._compiled

    def _evaluate(self, n, args, results):
        """Evaluate the n-step rollout from NumPy buffers into NumPy buffers (no DM conversion)."""
        if n not in self._buffers:
            self._buffers[n] = self.rollout(n).buffer()
        buf, trigger = self._buffers[n]
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a.reshape(-1)))
        for i, r in enumerate(results):
            buf.set_res(i, memoryview(r.reshape(-1)))
        trigger()

    def run(self, duration=None, disturbances: Disturbances = Disturbances(), gains=None, x0=None,
            true_params: QuadParams | None = None, progress=None, info=None, record="full") -> SimulationResult:
        """Simulate ``duration`` seconds (default: the reference's).

        Parameters
        ----------
        disturbances : what acts on the plant (seeded).
        gains : dict of gain overrides (validated against the controller's domains).
        x0 : initial plant state (default: the reference's).
        true_params : plant parameters if different from the controller's (overrides parametric draws).
        progress : callable ``progress(fraction)`` called after each chunk, or ``None``.
        record : what the result keeps. ``"full"`` (default): every step. An integer ``N``: states and records
            every N-th step (``t[::N]``), plus the columns the metrics read (inputs, errors, sliding variables,
            adaptive gains) at every step, so :mod:`afotis_casadi.sim.metrics` gives exactly the full run's
            numbers. ``"metrics"``: only those columns (the batch runs of ``reproduce`` and ``montecarlo``).
            Either way memory is O(chunk) plus what is kept.

        Raises
        ------
        SimulationDiverged
            at the first step whose state is non-finite or whose roll/pitch exceeds π/2.
        """
        duration = self.reference.duration if duration is None else duration
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not math.isfinite(duration) \
                or duration <= 0:
            raise ParameterError(f"duration must be a finite number > 0, got {duration!r}")
        if duration / self.h > 1e15:  # beyond any memory and any patience (and int() of inf)
            raise ParameterError(f"duration {duration:g} s at h = {self.h:g} s is {duration / self.h:.3g} steps: "
                                 f"shorten --duration (or the reference) or enlarge --h")
        n_steps = int(round(duration / self.h))
        if n_steps < 1:
            raise ParameterError(f"duration {duration!r} is shorter than one step h = {self.h!r}")
        every = _record_every(record)
        need = self._memory_needed(n_steps, every)
        if need > 0.8 * _available_memory():
            raise ParameterError(f"duration {duration:g} s at h = {self.h:g} s is {n_steps} steps, whose time "
                                 f"series need {need / 2 ** 30:.1f} GiB of memory ({_available_memory() / 2 ** 30:.1f} "
                                 f"GiB available): shorten --duration, enlarge --h, keep every N-th step "
                                 f"(--decimate N) or only what the metrics read (record='metrics')")
        gvec = self.controller.gain_vector(gains, period=self.h * self.loop.ratio(self.h))
        if self.off:
            on = [(n, v) for n, v in zip(self.controller.gain_names, gvec) if n in self.off and v != 0]
            if on:
                raise ParameterError(f"this simulator is built with {on[0][0]} = 0 (its feature left out); "
                                     f"{on[0][0]} = {on[0][1]:g} needs one built without it in `off`")
        t = np.arange(n_steps) * self.h
        exo, drawn = self._exogenous_cached(disturbances, n_steps, t)
        p_true = (true_params or drawn).vector()
        X = self.initial_state(x0)
        p_nom = self.params.vector()

        t_row = np.ascontiguousarray(t)
        refs = self.reference_samples(n_steps)
        consts = [np.ascontiguousarray(v, dtype=float) for v in (p_true, p_nom, gvec)]
        fast = self.compiled()
        t_run = time.perf_counter()
        if fast is not None:
            theta = np.ascontiguousarray(np.asarray(self._theta(*consts), dtype=float).ravel())
        keep = self._metric_columns() if every != 1 else []
        cols = np.empty((len(keep), n_steps))  # a contiguous series a column: the metrics read them so
        n_out = n_steps if every == 1 else 0 if every is None else -(-n_steps // every)
        xs, rec = np.empty((n_out + 1, X.size)), np.empty((n_out, len(self.names)))
        filling = prefault(cols, xs, rec) if fast is not None else None
        x_now = X
        if fast is not None:  # the C loop keeps the rows and columns itself and stops at a diverged state
            keep_c, x_last = np.asarray(keep, dtype=np.int64), np.empty(X.size)
            kx, kr = (xs, rec) if every is not None else (np.empty((1, X.size)), np.empty((1, len(self.names))))
        else:  # CasADi's VM writes whole chunks: into the result for every step, else into reused buffers
            xs_c, rec_c = (None, None) if every == 1 else self._chunk_buffers(X.size)
        for start in range(0, n_steps, self.chunk):
            n = min(self.chunk, n_steps - start)
            ins = [np.ascontiguousarray(x_now), t_row[start:start + n], refs[start:start + n], exo[start:start + n]]
            if fast is not None:
                bad = fast.run(n, start, *ins, consts + [theta], every or 0, keep_c, kx, kr,
                               cols[:, start:start + n], x_last)
                if bad is not None:
                    _check_divergence(x_last[None, :], t[start + bad:start + bad + 1] + self.h, self.layout)
                x_now = x_last.copy()
            else:
                if every == 1:
                    xs[start] = x_now
                    out_x, out_r = xs[start + 1:start + 1 + n], rec[start:start + n]
                else:
                    xs_c[0] = x_now
                    out_x, out_r = xs_c[1:n + 1], rec_c[:n]
                # (for CasADi, column-major, an n×N output is the C-ordered (N, n) block)
                self._evaluate(n, ins + consts, [out_x, out_r])
                _check_divergence(out_x, t[start:start + n] + self.h, self.layout)
                if every != 1:
                    cols[:, start:start + n] = out_r[:, keep].T
                    if every is not None:
                        first = -(-start // every) * every  # first kept step in this chunk
                        ks = np.arange(first, start + n, every)
                        xs[ks // every] = xs_c[ks - start]
                        rec[ks // every] = rec_c[ks - start]
                x_now = out_x[n - 1].copy()
            if progress:
                progress((start + n) / n_steps)
        xs[-1] = x_now
        full = None
        if every != 1:
            full = {self.names[i]: cols[j] for j, i in enumerate(keep)}
            t = t[::every] if every is not None else t[:0]
        if filling is not None:
            filling.join()  # done long before: it is only faulting pages in
        self.timing.update(run_s=time.perf_counter() - t_run, steps=n_steps)
        run_info = {"controller": self.controller.name, "reference": self.reference.name, "h": self.h,
                    "duration": n_steps * self.h, "integrator": self.integrator, "ground_effect": self.ground,
                    "gains": dict(zip(self.controller.gain_names, gvec.tolist())),
                    "disturbances": dataclasses.asdict(disturbances),
                    "true_params": dict(zip(PARAM_NAMES, p_true.tolist())),
                    "limits": dataclasses.asdict(self.params.lim)}
        if self.params.motors or self.params.config != "+":
            run_info["rotors"] = {"config": self.params.config, "tau_m": self.params.tau_m,
                                  "omega_min": self.params.omega_min, "omega_max": self.params.omega_max}
        if self.loop != IDEAL:
            run_info["loop"] = self.loop.describe()
        if self.moments != "euler":
            run_info["moments"] = self.moments
        run_info.update(info or {})
        return SimulationResult(t=t, x=xs[:-1, :plant.N_STATE], x_final=xs[-1, :plant.N_STATE],
                                record=rec, names=list(self.names),
                                memory_final=xs[-1, plant.N_STATE:self.layout.i_omega], info=run_info,
                                full=full, n_steps=n_steps, stride=every or 1)

    def _metric_columns(self):
        """Indices of the record columns the metrics read at every step (inputs, errors, s, k̂, rotors at a bound)."""
        return [i for i, n in enumerate(self.names) if n in plant.INPUT_NAMES or n.startswith(_METRIC_PREFIXES)
                or n == "at_limit"]

    def _memory_needed(self, n_steps, every):
        """Bytes a run of ``n_steps`` keeps: the inputs (time, references, exogenous rows), then every state
        and record row (``every`` = 1), every N-th plus the metric columns, or the metric columns only."""
        row = self.initial_state().size + len(self.names)
        kept = n_steps * row if every == 1 else n_steps * len(self._metric_columns()) + \
            (0 if every is None else -(-n_steps // every) * row)
        return 8 * (n_steps * 30 + kept)

    def _chunk_buffers(self, nx):
        if getattr(self, "_chunk_bufs", None) is None or self._chunk_bufs[0].shape[1] != nx:
            self._chunk_bufs = (np.empty((self.chunk + 1, nx)), np.empty((self.chunk, len(self.names))))
        return self._chunk_bufs


#: record columns every metric needs at the full rate (besides the inputs U1..U4)
_METRIC_PREFIXES = ("e_", "s_", "khat_")


def _record_every(record):
    """``record`` → 1 (every step), N (every N-th step) or ``None`` (metric columns only)."""
    if record == "full":
        return 1
    if record == "metrics":
        return None
    if isinstance(record, bool) or not isinstance(record, int) or record < 1:
        raise ParameterError(f"record must be 'full', 'metrics' or a decimation N >= 1, got {record!r}")
    return record


def _check_divergence(Xs, t_after, layout=None):
    # a row sum is non-finite iff an entry is (or the entries are ~1e308, diverged anyway): one pass
    bad_rows = ~np.isfinite(Xs.sum(axis=1)) | (np.abs(Xs[:, 3:5]) > TILT_LIMIT).any(axis=1)
    rows = np.nonzero(bad_rows)[0]
    if rows.size:
        k = rows[0]
        bad = ~np.isfinite(Xs[k])
        bad[3:5] |= np.abs(Xs[k, 3:5]) > TILT_LIMIT
        j = int(np.nonzero(bad)[0][0]) if bad.any() else int(np.argmax(np.abs(Xs[k])))
        layout = layout or LoopLayout(Xs.shape[1] - plant.N_STATE, False, False, 0, False)
        name = layout.state_name(j)
        raise SimulationDiverged(t_after[k], name, Xs[k, j])


def progress_printer(label, stream=None):
    """A ``progress(fraction)`` callback printing a bar on a terminal, or 25 % steps otherwise."""
    stream = stream or sys.stderr
    tty = stream.isatty()
    state = {"last": -1}

    def report(frac):
        if tty:
            n = int(frac * 30)
            stream.write(f"\r{label} [{'#' * n}{' ' * (30 - n)}] {frac * 100:5.1f}%")
            if frac >= 1:
                stream.write("\n")
            stream.flush()
        else:
            q = int(frac * 4)
            if q > state["last"]:
                state["last"] = q
                stream.write(f"{label}: {frac * 100:.0f}%\n")
                stream.flush()
    return report
