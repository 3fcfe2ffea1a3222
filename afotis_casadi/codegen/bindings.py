"""The compiled controller through ctypes, with its prefixed C API."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .build import build
from .function import PREFIX


class CompiledController:
    """ctypes binding of a generated, compiled controller (``make shared``), through its prefixed C API."""

    def __init__(self, folder):
        import ctypes
        folder = Path(folder)
        meta = json.loads((folder / "controller.json").read_text())
        self.meta = meta
        self.real = meta["real"]
        self.prefix = p = meta.get("prefix", PREFIX)
        so = folder / f"lib{p}ctrl.so"
        if not so.exists():
            build(folder, "shared")
        self.lib = ctypes.CDLL(str(so))
        fn = lambda n: getattr(self.lib, f"{p}ctrl_{n}")
        self.ctype = ctypes.c_double if self.real == "double" else ctypes.c_float
        self.dtype = np.float64 if self.real == "double" else np.float32
        fn("size").restype = ctypes.c_size_t
        self._buf = ctypes.create_string_buffer(fn("size")())
        ptr = ctypes.POINTER(self.ctype)
        self.c_step = fn("step")
        self.c_step.argtypes = [ctypes.c_void_p, ptr, ptr, ptr]
        self._run = fn("run")
        self._run.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ptr, ptr, ptr]
        self._run.restype = ctypes.c_uint32
        self._memory = fn("memory")
        self._memory.argtypes, self._memory.restype = [ctypes.c_void_p], ptr
        self._time = fn("time")
        self._time.argtypes, self._time.restype = [ctypes.c_void_p], self.ctype
        self._set_steps = fn("set_steps")
        self._set_steps.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint32]
        self._init = fn("init")
        self._ptr = ptr
        self.init()

    def init(self):
        """Reset the controller (``{prefix}ctrl_init``): initial memory, step counter 0."""
        self._init(self._buf)

    @property
    def memory(self):
        """Copy of the controller memory (``{prefix}ctrl_memory``)."""
        n = len(self.meta["initial_memory"])
        return np.ctypeslib.as_array(self._memory(self._buf), shape=(n,)).astype(float)

    @property
    def time(self):
        """The time ``t = k h`` of the next step (``{prefix}ctrl_time``)."""
        return float(self._time(self._buf))

    def set_steps(self, k):
        """Set the step counter to ``k`` (0 ≤ k < 2⁶⁴)."""
        self._set_steps(self._buf, k >> 32, k & 0xFFFFFFFF)

    def step(self, state, ref):
        """One step; returns ``(U, status)``."""
        x = np.ascontiguousarray(state, dtype=self.dtype)
        r = np.ascontiguousarray(ref, dtype=self.dtype)
        U = np.zeros(4, dtype=self.dtype)
        st = self.c_step(self._buf, x.ctypes.data_as(self._ptr), r.ctypes.data_as(self._ptr),
                         U.ctypes.data_as(self._ptr))
        return U.astype(float), st

    def run(self, states, refs):
        """Consecutive steps over (n, 12) arrays; returns ``(U (n, 4), rejected count)``."""
        x = np.ascontiguousarray(states, dtype=self.dtype)
        r = np.ascontiguousarray(refs, dtype=self.dtype)
        U = np.zeros((x.shape[0], 4), dtype=self.dtype)
        bad = self._run(self._buf, x.shape[0], x.ctypes.data_as(self._ptr),
                        r.ctypes.data_as(self._ptr), U.ctypes.data_as(self._ptr))
        return U.astype(float), int(bad)


def step_time(k, h):
    """``t = k h`` computed as the generated C does (``k = k_hi 2³² + k_lo``, each word converted exactly)."""
    return (float(k >> 32) * 4294967296.0 + float(k & 0xFFFFFFFF)) * h
