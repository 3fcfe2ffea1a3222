"""The compiled controller through ctypes, with its prefixed C API."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .build import build
from .function import PREFIX, runtime_values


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
        self.tunable = tuple(g["name"] for g in meta.get("runtime_gains", ()))
        self.log_names = tuple(meta.get("log", ()))
        if self.tunable:
            self._set_gains = fn("set_gains")
            self._set_gains.argtypes = [ctypes.c_void_p, ptr, ctypes.POINTER(ctypes.c_uint32)]
            self._gains = fn("gains")
            self._gains.argtypes, self._gains.restype = [ctypes.c_void_p], ptr
        if self.log_names:
            self._log = fn("log")
            self._log.argtypes, self._log.restype = [ctypes.c_void_p], ptr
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

    @property
    def gains(self):
        """The runtime gains in force (``{prefix}ctrl_gains``), by name."""
        if not self.tunable:
            return {}
        v = np.ctypeslib.as_array(self._gains(self._buf), shape=(len(self.tunable),)).astype(float)
        return dict(zip(self.tunable, v))

    def set_gains(self, values):
        """``{prefix}ctrl_set_gains`` with ``values`` (a dict of runtime gains; the others keep theirs); returns
        ``(status, index of the first bad gain or None)``."""
        import ctypes
        g = np.array(runtime_values(self.tunable, self.gains.values(), values), dtype=self.dtype)
        which = ctypes.c_uint32(0)
        st = self._set_gains(self._buf, g.ctypes.data_as(self._ptr), ctypes.byref(which))
        return st, (int(which.value) if st else None)

    @property
    def log(self):
        """The law's internals of the last step (``{prefix}ctrl_log``), by name."""
        if not self.log_names:
            return {}
        v = np.ctypeslib.as_array(self._log(self._buf), shape=(len(self.log_names),)).astype(float)
        return dict(zip(self.log_names, v))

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
