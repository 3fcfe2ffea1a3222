"""The generated Function evaluated by CasADi in Python: the twin the C code is checked against."""
from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..model.params import NOMINAL, QuadParams
from .bindings import step_time
from .function import check_runtime_gains, controller_functions, runtime_values
from .generate import INPUT_MAX


class CasadiController:
    """The generated controller Function evaluated by CasADi in Python — the reference the C code is checked
    against (same graph, same constants); mirrors :class:`CompiledController`'s validation, memory commit
    and step counter (advanced by every call, rejected or not)."""

    def __init__(self, controller, gains=None, params: QuadParams = NOMINAL, h=1e-3, moments="euler", tunable=(),
                 log=False):
        self.fns = controller_functions(controller, gains, params, h, moments, tunable=tunable, log=log)
        self.f, self.mem0 = self.fns.step, self.fns.initial_memory
        self.tunable, self.log_names = self.fns.tunable, self.fns.log_names
        self.h = h
        self.safe = np.array([params.m * params.g, 0, 0, 0])
        self.dtype = np.float64
        self._buf, self._trigger = self.f.buffer()
        self._x, self._r, self._t = np.zeros(12), np.zeros(12), np.zeros(1)
        self._mem, self._mem_next, self._U = self.mem0.copy(), np.zeros_like(self.mem0), np.zeros(4)
        for i, a in enumerate((self._x, self._r, self._mem, self._t)):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self._U))
        self._buf.set_res(1, memoryview(self._mem_next))
        self._check = np.zeros(1)
        self._buf.set_res(2, memoryview(self._check))
        self._log = np.zeros(len(self.log_names))
        if self.log_names:
            self._buf.set_res(3, memoryview(self._log))
        self._gains = self.fns.gains0.copy()
        self._theta = np.zeros(self.fns.theta.nnz_out(0) if self.tunable else 0)
        if self.tunable:
            self._buf.set_arg(4, memoryview(self._theta))
            self.set_gains({})
        self.k = 0

    def init(self):
        """Reset to the initial memory and step counter 0, as ``{prefix}ctrl_init``."""
        self._mem[:] = self.mem0
        self.k = 0

    @property
    def memory(self):
        """Copy of the controller memory."""
        return self._mem.copy()

    @property
    def gains(self):
        """The runtime gains in force, by name."""
        return dict(zip(self.tunable, self._gains))

    @property
    def log(self):
        """The law's internals of the last step, by name."""
        return dict(zip(self.log_names, self._log))

    def set_gains(self, values):
        """Set runtime gains (a dict; the others keep theirs) as ``{prefix}ctrl_set_gains`` does: each checked
        against its domain (a :class:`~afotis_casadi.errors.ParameterError` names a bad one), the derived values
        ``theta`` computed, the memory kept."""
        g = check_runtime_gains(self.fns, runtime_values(self.tunable, self._gains, values), self.h)
        theta = np.asarray(self.fns.theta(g)).ravel()
        if not np.all(np.isfinite(theta)):
            raise ParameterError(f"the runtime gains {dict(zip(self.tunable, g))} give non-finite derived values")
        self._gains[:], self._theta[:] = g, theta

    def step(self, state, ref):
        """One step ``(U, status)`` as the C wrapper computes it: the safe command and status 1/2 for a
        non-finite or out-of-range state/reference, 3 for a non-finite output or memory (the memory then
        kept), 0 otherwise."""
        k, self.k = self.k, (self.k + 1) % 2 ** 64
        for v in (state, ref):
            if not np.all(np.isfinite(v)) or np.max(np.abs(v)) > INPUT_MAX:
                return self.safe.copy(), 1 if v is state else 2
        self._x[:], self._r[:], self._t[0] = state, ref, step_time(k, self.h)
        self._trigger()
        # the C wrapper's test: the sum of U and the new memory (the C adds the memory as it stores it)
        if not (np.isfinite(self._check[0]) and np.all(np.isfinite(self._mem_next))):
            return self.safe.copy(), 3
        self._mem[:] = self._mem_next
        return self._U.copy(), 0
