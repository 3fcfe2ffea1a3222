"""CasADi Functions compiled with the system C compiler and cached across processes.

:class:`Rollout` writes a closed-loop step with CasADi's ``CodeGenerator``, adds a C loop around it and
compiles both to a shared library with ``cc -O3 -march=native -shared -fPIC`` (:data:`FLAGS` and
:mod:`~afotis_casadi.sim.toolchain`'s target flags: no fast-math, no fused multiply-add in the semantics or
in the instruction set, so the compiled loop is bit-identical to the VM on every CPU), loaded with ctypes. The library
is cached under the user's cache folder (``platformdirs``;
``AFOTIS_CACHE_DIR`` overrides it), keyed by the SHA-256 of the generated source, the compiler's identity
and the flags, so a second process with the same graph pays no compile. Building happens in a private
temporary folder inside the cache and the library is renamed into place, so an interrupted compile or two
processes compiling the same graph never leave a half-written library, and nothing is written to the
working directory.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import AfotisError
from ..resources import template_text
from . import csource, toolchain
from .csource import SINGLE_ASSIGNMENT, fused_selects, lean, scheduled

#: the loop's flags: -O3 and the value-safe ones (:data:`~afotis_casadi.sim.toolchain.VALUE_SAFE`); the
#: instruction-set flags (:func:`~afotis_casadi.sim.toolchain.target_flags`: this machine's, less every fused
#: multiply-add) are added per compiler, so the machine changes speed, not numbers
FLAGS = ("-O3", *toolchain.VALUE_SAFE)
#: the adjoint's flags: -O2 compiles the step and its vector-Jacobian product faster than -O3 (3.2 s against
#: 4.4 s for S1's AFOTISMC, -O1 2.4 s) and its gradient is as fast (7 % faster than -O1's); the numbers are
#: the same (no fast-math, no contraction)
ADJOINT_FLAGS = ("-O2",) + FLAGS[1:]


class CompileError(AfotisError):
    """The C compiler is missing or failed."""


def cache_dir() -> Path:
    """Where compiled loops are kept (``AFOTIS_CACHE_DIR`` or the platform's user cache folder)."""
    env = os.environ.get("AFOTIS_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    import platformdirs
    return Path(platformdirs.user_cache_dir("afotis-casadi")) / "compiled"


compiler = toolchain.compiler


#: ``madvise`` advice: fault pages in writable without touching their contents (Linux ≥ 5.14)
_MADV_POPULATE_WRITE = 23
_PAGE = 4096


def prefault(*arrays) -> threading.Thread | None:
    """Fault the pages of fresh output ``arrays`` in on another thread, ahead of the loop that writes them.

    A run's outputs are tens of MB of fresh memory (S1's metric columns alone are 27 MB); the kernel's page
    faults and zero-fill then land inside the loop, on its critical path. ``madvise(MADV_POPULATE_WRITE)``
    maps the pages without writing to them, so it may run while the loop writes (ctypes releases the GIL for
    the call). Returns the started thread (join it before freeing the arrays), or ``None`` where the advice
    is not available (the loop then faults the pages itself, as before).
    """
    if not sys.platform.startswith("linux"):
        return None
    libc = ctypes.CDLL(None, use_errno=True)
    ranges = []
    for a in arrays:
        start = -(-a.ctypes.data // _PAGE) * _PAGE
        end = (a.ctypes.data + a.nbytes) // _PAGE * _PAGE
        if end > start:
            ranges.append((start, end - start))
    if not ranges:
        return None
    libc.madvise.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]

    def populate():
        for start, n in ranges:
            if libc.madvise(start, n, _MADV_POPULATE_WRITE) != 0:
                return  # EINVAL on an older kernel: nothing prefaulted, nothing changed

    thread = threading.Thread(target=populate, name="afotis-prefault", daemon=True)
    thread.start()
    return thread


def build_library(name: str, source: str, flags=FLAGS, native=True, rewrite=None):
    """The path of the cached shared library of C ``source`` (compiled now if it is not in the cache), built
    with ``flags`` and, if ``native``, for this machine's instruction set less its fused multiply-adds
    (:func:`~afotis_casadi.sim.toolchain.target_flags`). ``rewrite(source)``, if given, is the text compiled;
    the cache key is ``source``, the rewrite's qualified name, the flags and the compiler's
    :func:`~afotis_casadi.sim.toolchain.identity` (its version and the expanded target), so a cached library
    costs no rewrite (the scheduler takes 0.03–0.1 s) and a cache folder shared between machines or
    compilers never hands one another's code."""
    cc = compiler()
    if cc is None:
        raise CompileError("no C compiler found (set CC, or install cc/gcc)")
    flags = (*flags, *(toolchain.target_flags(cc) if native else ()))
    tag = "" if rewrite is None else f"{rewrite.__module__}.{rewrite.__qualname__} {_REWRITES_HASH}"
    key = hashlib.sha256("\0".join([source, tag, toolchain.identity(cc, flags), *flags]).encode()).hexdigest()[:32]
    folder = cache_dir()
    lib = folder / f"{name}_{key}.so"
    if not lib.exists():
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=".build-", dir=folder) as tmp:
            c_file = Path(tmp) / f"{name}.c"
            c_file.write_text(source if rewrite is None else rewrite(source))
            so = Path(tmp) / "out.so"
            cmd = [cc, *flags, "-shared", "-fPIC", "-o", str(so), str(c_file), "-lm"]
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
            except (OSError, subprocess.SubprocessError) as exc:
                raise CompileError(f"{cc} failed to run: {exc}") from exc
            if proc.returncode != 0:
                tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
                raise CompileError(f"{cc} failed on the generated loop: {' | '.join(tail)}")
            os.replace(so, lib)
    return lib


#: part of the cache key of a rewritten source: the rewrites' own code, so a changed rewrite never meets a
#: library an older one produced
_REWRITES_HASH = hashlib.sha256(Path(csource.__file__).read_bytes()).hexdigest()[:16]


def _lean_scheduled(source):
    """:func:`~afotis_casadi.sim.csource.lean`, with every single-assignment generated function's ``if_else``
    fused and its statements scheduled (values unchanged, fewer spills: S1's loop ~8 % faster, the NLP's
    backward sweep ~12 %)."""
    for fn in dict.fromkeys(re.findall(r"static int (casadi_f\d+)\(", source)):
        source = scheduled(fused_selects(source, fn), fname=fn)
    return lean(source)


_DRIVER = template_text("loops/rollout.c.in")


_SAMPLER = template_text("loops/sampler.c.in")


class Sampler:
    """``f(t)`` (one scalar input, dense outputs) compiled with a loop over sample times, cached like the
    rollouts: ``sample(t)`` is ``f.map(len(t))`` without the VM's cost per call (a reference over S1's
    155,000 steps: about a second in the VM). The code is CasADi's own, so the numbers are the VM's."""

    def __init__(self, f: ca.Function, flags=FLAGS):
        if f.n_in() != 1 or f.nnz_in(0) != 1:
            raise CompileError(f"{f.name()}: a sampler needs one scalar input")
        t = f.mx_in(0)
        f = ca.Function(f.name(), [t], [ca.densify(o) for o in f.call([t])]).expand()
        self.widths = [f.nnz_out(i) for i in range(f.n_out())]
        offsets = np.cumsum([0] + self.widths[:-1])
        width = int(sum(self.widths))
        cg = ca.CodeGenerator("afotis_sampler.c", {"with_header": False})
        cg.add(f)
        res = "\n".join(f"    res[{i}] = out + k * {width} + {o};" for i, o in enumerate(offsets))
        source = lean(cg.dump()) + _SAMPLER.format(sz_arg=f.sz_arg(), sz_res=f.sz_res(),
                                                              sz_iw=f.sz_iw(), sz_w=f.sz_w(), res=res,
                                                              fname=f.name())
        lib = ctypes.CDLL(str(build_library(f"{f.name()}_sampler", source, flags)))
        dp = ctypes.POINTER(ctypes.c_double)
        self._fn = lib.afotis_sample
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.c_long, dp, dp]
        self._lib, self._dp, self.width = lib, dp, width

    def sample(self, t):
        """The outputs at the times ``t``: a list of arrays of shape (len(t), width of each output)."""
        t = np.ascontiguousarray(t, dtype=float)
        out = np.empty((t.size, self.width))
        if self._fn(t.size, t.ctypes.data_as(self._dp), out.ctypes.data_as(self._dp)):
            raise CompileError("the compiled sampler failed")
        cuts = np.cumsum(self.widths)[:-1]
        return np.split(out, cuts, axis=1)


class Rollout:
    """The closed-loop step compiled with a C driver loop: :meth:`run`.

    The step's inputs are ``(x, t, ref, exo, *consts)`` and outputs ``(x_next, y)``; arrays are C-ordered
    float64 with one row per step. The loop keeps what the caller asks (every N-th state and record row,
    chosen record columns at every step) and stops at the first state with a non-finite entry or an entry
    ``tilt`` (a slice of the state) beyond ``tilt_limit`` in magnitude. The step's code is CasADi's own
    (``CodeGenerator``), with its statements reordered to keep fewer values live and each ``if_else`` one
    conditional (:func:`~afotis_casadi.sim.csource.scheduled`, :func:`~afotis_casadi.sim.csource.fused_selects`: the
    same operations on the same operands), so the numbers are those of the VM; only the loop around it is ours (CasADi's
    ``mapaccum`` code copies every constant input and output at each level of its hierarchy, 9× slower
    than the step itself for AFOTISMC).
    """

    def __init__(self, step: ca.Function, flags=FLAGS, tilt=slice(0, 0), tilt_limit=float("inf")):
        t0 = time.perf_counter()
        sx = step.is_a("SXFunction")
        if sx:  # one variable per operation, so csource.scheduled may reorder it; repeated operations on the
            # same operands (the plant's and the law's sin ψ, ...) computed once: the same values
            step = ca.Function(step.name(), step.sx_in(), step.call(step.sx_in()), step.name_in(),
                               step.name_out(), SINGLE_ASSIGNMENT)
        cg = ca.CodeGenerator("afotis_rollout.c", {"with_header": False})
        cg.add(step)
        sizes = dict(n_in=step.n_in(), sz_iw=step.sz_iw(), sz_w=step.sz_w(), sz_arg=step.sz_arg(),
                     sz_res=step.sz_res(), nx=step.nnz_in(0), nr=step.nnz_in(2), ne=step.nnz_in(3),
                     ny=step.nnz_out(1), fname=step.name(), tilt0=tilt.start, tilt1=tilt.stop)
        source = cg.dump() + _DRIVER.format(**sizes)
        self._source, self._rewrite = source, _lean_scheduled if sx else lean
        self.library = build_library(f"{step.name()}_rollout", source, flags, rewrite=self._rewrite)
        self.n_const = step.n_in() - 4
        lib = ctypes.CDLL(str(self.library))
        dp = ctypes.POINTER(ctypes.c_double)
        lp = ctypes.POINTER(ctypes.c_long)
        self._fn = lib.afotis_rollout
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.c_long, ctypes.c_long, dp, dp, dp, dp, ctypes.POINTER(dp), ctypes.c_long,
                             lp, ctypes.c_long, ctypes.c_long, dp, dp, dp, dp, ctypes.c_double, lp]
        self._dp, self._lib, self._tilt_limit = dp, lib, float(tilt_limit)
        #: code generation, compile (or cache lookup) and load, seconds
        self.compile_s = time.perf_counter() - t0

    def c_text(self) -> str:
        """The C text the library was compiled from (the generated step, its rewrites and the loop)."""
        return self._rewrite(self._source)

    def run(self, n, k0, x0, t, ref, exo, consts, every, cols, X_kept, Y_kept, Y_cols, x_last):
        """``n`` steps from global step ``k0`` keeping, for every step ``g = k0 + k`` with ``g % every == 0``
        (``every`` > 0; 0 keeps no rows), the state before it and its record in rows ``g // every`` of
        ``X_kept`` and ``Y_kept``, and record columns ``cols`` of every step in column ``k`` of ``Y_cols``
        (shape ``(len(cols), ≥ n)``, e.g. a column slice of a C-ordered array: each series contiguous).
        ``x_last`` gets the state after the last step; returns ``None`` or the index ``k`` whose new state
        (then in ``x_last``) failed the check."""
        for a in (x0, t, ref, exo, X_kept, Y_kept, x_last, *consts):
            if a.dtype != np.float64 or not a.flags["C_CONTIGUOUS"]:
                raise ValueError("rollout arrays must be C-contiguous float64")
        if Y_cols.shape[0] != len(cols) or (len(cols) and (Y_cols.dtype != np.float64 or Y_cols.strides[1] != 8
                                                          or Y_cols.shape[1] < n)):
            raise ValueError("Y_cols must be float64 (len(cols), >= n) with contiguous rows")
        ptr = lambda a: a.ctypes.data_as(self._dp)
        cs = (self._dp * self.n_const)(*[ptr(c) for c in consts])
        cols = np.ascontiguousarray(cols, dtype=np.int64)
        bad = ctypes.c_long(-1)
        status = self._fn(n, k0, ptr(x0), ptr(t), ptr(ref), ptr(exo), cs, every,
                          cols.ctypes.data_as(ctypes.POINTER(ctypes.c_long)), cols.size,
                          Y_cols.strides[0] // 8 if cols.size else 0, ptr(X_kept), ptr(Y_kept), ptr(Y_cols),
                          ptr(x_last), self._tilt_limit, ctypes.byref(bad))
        if status == 3:
            return int(bad.value)
        if status:
            raise CompileError("the compiled closed-loop step reported an error")
        return None


_ADJOINT_DRIVER = template_text("loops/adjoint.c.in")


class AdjointRollout:
    """A rollout ``X[k+1] = f(X[k], t[k], ref[k], exo[k], *consts)`` and its discrete adjoint, compiled.

    ``f``'s inputs are ``(x, t, ref, exo, *consts)`` and its one output ``x_next``; ``diff`` lists the indices
    (into ``consts``) of the constants differentiated. The vector-Jacobian product of ``f`` is built in SX
    (``ca.jtimes``, transposed) and generated next to ``f`` by CasADi's ``CodeGenerator``, with a C driver
    for the forward sweep (every state kept: memory ``(n + 1) · nx`` doubles) and the backward sweep
    ``λ_k = (∂f/∂x)ᵀ λ_{k+1}``, ``∂J/∂c += (∂f/∂c)ᵀ λ_{k+1}``. CasADi's ``mapaccum`` reverse does the same
    but copies every constant at each level of its hierarchy; here one step costs one generated call.
    """

    def __init__(self, f: ca.Function, diff, flags=ADJOINT_FLAGS, tilt=slice(0, 0), tilt_limit=float("inf")):
        t0 = time.perf_counter()
        ins = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
        x_next = f.call(ins)[0]
        lam = ca.SX.sym("lam", f.nnz_out(0))
        self.diff = list(diff)
        wrt = ca.vertcat(ins[0], *[ins[4 + i] for i in self.diff])
        vjp = ca.jtimes(x_next, wrt, lam, True)
        nx = f.nnz_in(0)
        fwd = ca.Function("afotis_f", ins, [x_next], SINGLE_ASSIGNMENT)
        bwd = ca.Function("afotis_vjp", ins + [lam], [vjp[:nx], vjp[nx:]], SINGLE_ASSIGNMENT)
        cg = ca.CodeGenerator("afotis_adjoint.c", {"with_header": False})
        cg.add(fwd)
        cg.add(bwd)
        self.nc = int(vjp.numel() - nx)
        sizes = dict(n_in=f.n_in(), f_iw=fwd.sz_iw(), f_w=fwd.sz_w(), f_arg=fwd.sz_arg(), f_res=fwd.sz_res(),
                     b_iw=bwd.sz_iw(), b_w=bwd.sz_w(), b_arg=bwd.sz_arg(), b_res=bwd.sz_res(), nx=nx,
                     nr=f.nnz_in(2), ne=f.nnz_in(3), nc=self.nc, fname="afotis_f", bname="afotis_vjp",
                     tilt0=tilt.start, tilt1=tilt.stop)
        self._tilt_limit = float(tilt_limit)
        source = cg.dump() + _ADJOINT_DRIVER.format(**sizes)
        self._source, self._rewrite = source, _lean_scheduled
        self.library = build_library("afotis_adjoint", source, flags, rewrite=_lean_scheduled)
        self.nx, self.n_const = nx, f.n_in() - 4
        lib = ctypes.CDLL(str(self.library))
        dp = ctypes.POINTER(ctypes.c_double)
        self._fwd, self._bwd = lib.afotis_forward, lib.afotis_backward
        self._fwd.restype = self._bwd.restype = ctypes.c_int
        self._fwd.argtypes = [ctypes.c_long, dp, dp, dp, dp, ctypes.POINTER(dp), dp, ctypes.c_double,
                              ctypes.POINTER(ctypes.c_long)]
        self._bwd.argtypes = [ctypes.c_long, dp, dp, dp, ctypes.POINTER(dp), dp, dp, dp]
        self._dp, self._lib = dp, lib
        #: code generation, compile (or cache lookup) and load, seconds
        self.compile_s = time.perf_counter() - t0

    def c_text(self) -> str:
        """The C text the library was compiled from (the step, its vector-Jacobian product and the sweeps)."""
        return self._rewrite(self._source)

    def _ptr(self, a):
        if a.dtype != np.float64 or not a.flags["C_CONTIGUOUS"]:
            raise ValueError("rollout arrays must be C-contiguous float64")
        return a.ctypes.data_as(self._dp)

    def forward(self, n, x0, t, ref, exo, consts, X):
        """Fill ``X`` (``(n + 1) × nx``); ``None``, or the step index of the first non-finite state (or tilt
        beyond the limit)."""
        cs = (self._dp * self.n_const)(*[self._ptr(c) for c in consts])
        bad = ctypes.c_long(-1)
        status = self._fwd(n, self._ptr(x0), self._ptr(t), self._ptr(ref), self._ptr(exo), cs, self._ptr(X),
                           self._tilt_limit, ctypes.byref(bad))
        if status == 3:
            return int(bad.value)
        if status:
            raise CompileError("the compiled rollout reported an error")
        return None

    def backward(self, n, t, ref, exo, consts, X, lam):
        """``(λ_0, ∂J/∂c)`` from ``λ_n = lam`` over the states ``X`` of :meth:`forward`; ``∂J/∂c`` stacks the
        differentiated constants in the order of ``diff``."""
        cs = (self._dp * self.n_const)(*[self._ptr(c) for c in consts])
        lam = np.array(lam, dtype=np.float64, copy=True)
        adj = np.zeros(self.nc)
        status = self._bwd(n, self._ptr(t), self._ptr(ref), self._ptr(exo), cs, self._ptr(X), self._ptr(lam),
                           self._ptr(adj))
        if status:
            raise CompileError("the compiled adjoint reported an error")
        return lam, adj
