"""The generated Function evaluated by CasADi in Python: the twin the C code is checked against."""
from __future__ import annotations

import numpy as np

from ..model.params import NOMINAL, QuadParams
from .bindings import step_time
from .function import controller_function
from .generate import INPUT_MAX


class CasadiController:
    """The generated controller Function evaluated by CasADi in Python — the reference the C code is checked
    against (same graph, same constants); mirrors :class:`CompiledController`'s validation, memory commit
    and step counter (advanced by every call, rejected or not)."""

    def __init__(self, controller, gains=None, params: QuadParams = NOMINAL, h=1e-3, moments="euler"):
        self.f, self.mem0, _ = controller_function(controller, gains, params, h, moments)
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
        self.k = 0

    def init(self):
        """Reset to the initial memory and step counter 0, as ``{prefix}ctrl_init``."""
        self._mem[:] = self.mem0
        self.k = 0

    @property
    def memory(self):
        """Copy of the controller memory."""
        return self._mem.copy()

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
