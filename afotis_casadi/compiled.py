"""CasADi Functions compiled with the system C compiler and cached across processes.

:class:`Rollout` writes a closed-loop step with CasADi's ``CodeGenerator``, adds a C loop around it and
compiles both to a shared library with ``cc -O3 -march=native -shared -fPIC`` (:data:`FLAGS`; no ``-ffast-math``
and no FMA contraction: the compiled loop must be bit-identical to the VM), loaded with ctypes. The library is cached under the user's cache folder (``platformdirs``;
``AFOTIS_CACHE_DIR`` overrides it), keyed by the SHA-256 of the generated source, the compiler's identity
and the flags, so a second process with the same graph pays no compile. Building happens in a private
temporary folder inside the cache and the library is renamed into place, so an interrupted compile or two
processes compiling the same graph never leave a half-written library, and nothing is written to the
working directory.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import ctypes

import casadi as ca
import numpy as np

from .errors import AfotisError

# Value-safe flags: errno only (sqrt becomes one instruction); CasADi's exported helpers (casadi_fabs, ...)
# inlined rather than called through the PLT; no FMA contraction, so this machine's instruction set
# (-march=native, added when the compiler knows it) changes speed, not numbers. The cache key holds what
# "native" expands to, so a cache folder shared by different machines never hands one another's code.
FLAGS = ("-O3", "-fno-math-errno", "-fno-semantic-interposition", "-ffp-contract=off")
NATIVE = "-march=native"


class CompileError(AfotisError):
    """The C compiler is missing or failed."""


def cache_dir() -> Path:
    """Where compiled loops are kept (``AFOTIS_CACHE_DIR`` or the platform's user cache folder)."""
    env = os.environ.get("AFOTIS_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    import platformdirs
    return Path(platformdirs.user_cache_dir("afotis-casadi")) / "compiled"


def compiler() -> str | None:
    """The C compiler used (``$CC``, else ``cc`` or ``gcc`` on PATH), or ``None``."""
    for cand in (os.environ.get("CC"), "cc", "gcc"):
        if cand and shutil.which(cand):
            return cand
    return None


_JIT_DIR: list = []


def jit_directory() -> str:
    """A private per-process folder for CasADi's own JIT (derivative functions of the tuner), removed at
    exit, so its ``jit_tmp*.c`` and ``*.so`` never land in the working directory."""
    if not _JIT_DIR:
        import atexit
        d = tempfile.mkdtemp(prefix="afotis-jit-")
        atexit.register(shutil.rmtree, d, True)
        _JIT_DIR.append(d)
    return _JIT_DIR[0] + os.sep


_IDENTITY: dict = {}


def _run(cmd):
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL)
        return p.returncode, p.stdout + p.stderr
    except (OSError, subprocess.SubprocessError):
        return 1, ""


def _compiler_identity(cc):
    """(identity text, native target text or None): the compiler's path and version, and the target options
    ``-march=native`` expands to on this machine (``None`` if the compiler does not take it)."""
    if cc not in _IDENTITY:
        _, version = _run([cc, "--version"])
        code, probe = _run([cc, NATIVE, "-E", "-v", "-x", "c", os.devnull])
        lines = [ln for ln in probe.splitlines() if "cc1" in ln or "-target-cpu" in ln]
        native = " ".join(ln.split(os.devnull)[-1] for ln in lines) if code == 0 and lines else None
        _IDENTITY[cc] = (f"{shutil.which(cc)} {version.splitlines()[0] if version else ''}", native)
    return _IDENTITY[cc]


def build_library(name: str, source: str, flags=FLAGS, native=True):
    """The path of the cached shared library of C ``source`` (compiled now if it is not in the cache), built
    with ``flags`` and, if ``native`` and the compiler supports it, for this machine's instruction set."""
    cc = compiler()
    if cc is None:
        raise CompileError("no C compiler found (set CC, or install cc/gcc)")
    identity, target = _compiler_identity(cc)
    if native and target is not None:
        flags = (*flags, NATIVE)
    key = hashlib.sha256("\0".join([source, identity, target or "", *flags]).encode()).hexdigest()[:32]
    folder = cache_dir()
    lib = folder / f"{name}_{key}.so"
    if not lib.exists():
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=".build-", dir=folder) as tmp:
            c_file = Path(tmp) / f"{name}.c"
            c_file.write_text(source)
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


_DRIVER = r"""
#include <stdlib.h>
#include <float.h>
/* afotis-casadi: n steps of the closed loop, one call of the CasADi-generated step per step, states and
   records written in place (row k = step k); inputs that do not change over the run are passed once.
   The loop stops at the first state row with a non-finite entry or a tilt entry beyond tilt_limit
   (*bad = its index, status 3), so a diverged run costs no further steps and Python needs no pass over
   the rows to find it. */
#define AFOTIS_NI {n_in}
static int afotis_row_ok(const casadi_real* x, casadi_real tilt_limit) {{
  int i, ok = 1;
  for (i = 0; i < {nx}; ++i) ok &= (x[i] >= -DBL_MAX) & (x[i] <= DBL_MAX);  /* false for NaN and ±Inf */
  for (i = {tilt0}; i < {tilt1}; ++i) ok &= (x[i] >= -tilt_limit) & (x[i] <= tilt_limit);
  return ok;
}}
int afotis_rollout(long n, const casadi_real* x0, const casadi_real* t, const casadi_real* ref,
                   const casadi_real* exo, const casadi_real* const* consts, casadi_real* X, casadi_real* Y,
                   casadi_real tilt_limit, long* bad) {{
  casadi_int* iw = (casadi_int*)malloc(sizeof(casadi_int) * ({sz_iw} + 1));
  casadi_real* w = (casadi_real*)malloc(sizeof(casadi_real) * ({sz_w} + 1));
  const casadi_real* arg[{sz_arg} + 1];
  casadi_real* res[{sz_res} + 1];
  long k;
  int i, status = 0;
  if (!iw || !w) {{ free(iw); free(w); return 2; }}
  for (k = 0; k < n && !status; ++k) {{
    arg[0] = k ? X + (k - 1) * {nx} : x0;
    arg[1] = t + k;
    arg[2] = ref + k * {nr};
    arg[3] = exo + k * {ne};
    for (i = 4; i < AFOTIS_NI; ++i) arg[i] = consts[i - 4];
    res[0] = X + k * {nx};
    res[1] = Y + k * {ny};
    status = {fname}(arg, res, iw, w, 0) ? 1 : 0;
    if (!status && !afotis_row_ok(res[0], tilt_limit)) {{ *bad = k; status = 3; }}
  }}
  free(iw);
  free(w);
  return status;
}}
"""


# fmax/fmin as expressions (C99: a NaN argument gives the other one), so the compiler inlines them instead of
# calling libm ~50 times a step; CasADi's helpers call fmax/fmin in C99 mode. Equal to glibc's bit for bit but
# where IEEE 754 leaves the choice open (which zero of fmax(0, -0); which NaN of two), checked in
# tests/simulate_test.py; the bit-identity test over S1 covers the rest.
FMAX_EXPR = "x>y ? x : y>x ? y : x==y ? x : x!=x ? y : x"
FMIN_EXPR = "x<y ? x : y<x ? y : x==y ? x : x!=x ? y : x"


def _inline_min_max(source):
    return source.replace("return fmax(x, y);", f"return {FMAX_EXPR};").replace(
        "return fmin(x, y);", f"return {FMIN_EXPR};")


class Rollout:
    """The closed-loop step compiled with a C driver loop: ``run(n, x0, t, ref, exo, consts, X, Y)``.

    The step's inputs are ``(x, t, ref, exo, *consts)`` and outputs ``(x_next, y)``; arrays are C-ordered
    float64 with one row per step. ``run`` returns ``None``, or the index of the first state row with a
    non-finite entry or an entry ``tilt`` (a slice of the state) beyond ``tilt_limit`` in magnitude; the
    loop stops there. The step's code is CasADi's own (``CodeGenerator``), so the numbers are
    those of the VM; only the loop around it is ours (CasADi's ``mapaccum`` code copies every constant input
    and output at each level of its hierarchy, 9× slower than the step itself for AFOTISMC).
    """

    def __init__(self, step: ca.Function, flags=FLAGS, tilt=slice(0, 0), tilt_limit=float("inf")):
        t0 = time.perf_counter()
        cg = ca.CodeGenerator("afotis_rollout.c", {"with_header": False})
        cg.add(step)
        sizes = dict(n_in=step.n_in(), sz_iw=step.sz_iw(), sz_w=step.sz_w(), sz_arg=step.sz_arg(),
                     sz_res=step.sz_res(), nx=step.nnz_in(0), nr=step.nnz_in(2), ne=step.nnz_in(3),
                     ny=step.nnz_out(1), fname=step.name(), tilt0=tilt.start, tilt1=tilt.stop)
        source = _inline_min_max(cg.dump()) + _DRIVER.format(**sizes)
        self.library = build_library(f"{step.name()}_rollout", source, flags)
        self.n_const = step.n_in() - 4
        lib = ctypes.CDLL(str(self.library))
        dp = ctypes.POINTER(ctypes.c_double)
        self._fn = lib.afotis_rollout
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.c_long, dp, dp, dp, dp, ctypes.POINTER(dp), dp, dp, ctypes.c_double,
                             ctypes.POINTER(ctypes.c_long)]
        self._dp, self._lib, self._tilt_limit = dp, lib, float(tilt_limit)
        #: code generation, compile (or cache lookup) and load, seconds
        self.compile_s = time.perf_counter() - t0

    def run(self, n, x0, t, ref, exo, consts, X, Y):
        for a in (x0, t, ref, exo, X, Y, *consts):
            if a.dtype != np.float64 or not a.flags["C_CONTIGUOUS"]:
                raise ValueError("rollout arrays must be C-contiguous float64")
        ptr = lambda a: a.ctypes.data_as(self._dp)
        cs = (self._dp * self.n_const)(*[ptr(c) for c in consts])
        bad = ctypes.c_long(-1)
        status = self._fn(n, ptr(x0), ptr(t), ptr(ref), ptr(exo), cs, ptr(X), ptr(Y), self._tilt_limit,
                          ctypes.byref(bad))
        if status == 3:
            return int(bad.value)
        if status:
            raise CompileError("the compiled closed-loop step reported an error")
        return None
