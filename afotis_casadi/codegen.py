"""Embeddable C controllers generated from the same graphs (templates in the repository's ``codegen/``).

:func:`controller_function` builds the controller alone as a CasADi Function
``(state[12], ref[12], mem) → (U[4], mem⁺)`` with the gains, nominal parameters and step period baked in
as constants (CasADi folds every gain-dependent coefficient, e.g. the Oustaloup sections of a tunable α).
The memory is the controller memory of :meth:`CascadeController.memory_layout` plus a step counter ``k``
(time ``t = k h``: an integer count stays exact in float32 up to 2²⁴ steps, where a float clock summing
``h`` would drift).

:func:`generate` writes a self-contained C99 folder: ``afotis_ctrl_casadi.c/.h`` (CasADi ``CodeGenerator``),
``afotis_ctrl.h`` (the ``afotis_ctrl_t`` struct, statically allocatable), ``afotis_ctrl.c`` (validation,
safe command, memory commit), ``main.c`` (CSV demo), ``fuzz.c`` (seeded fuzz driver), a ``Makefile`` and
``controller.json`` (what was generated). ``real="float"`` rewrites the generated code to float literals
and float math (``sinf``, ``sqrtf``, …) — checked by compiling with ``-Wdouble-promotion -Wfloat-conversion``.
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np

from . import __version__
from .controllers import CascadeController
from .errors import AfotisError, ParameterError
from .params import NOMINAL, QuadParams
from .plant import body_moments

def _templates() -> Path:
    """The C templates: inside the installed package (a wheel), or ``codegen/templates`` of a source tree."""
    here = Path(__file__).resolve().parent
    for cand in (here / "templates", here.parent / "codegen" / "templates"):
        if (cand / "afotis_ctrl.h.in").is_file():
            return cand
    return here / "templates"


TEMPLATES = _templates()
REALS = ("double", "float")
INPUT_MAX = 1e6
_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh",
         "exp", "expm1", "log", "log1p", "log10", "sqrt", "pow", "fabs", "fmin", "fmax", "floor", "ceil", "fmod",
         "erf", "copysign", "hypot")


class CodegenError(AfotisError):
    """Code generation or its compilation failed."""


MOMENTS = ("euler", "body")
_MOMENTS_DOC = {"euler": "Euler-axis torques of SPEC 1 (the simulator's plant)",
                "body": "body-frame moments for a rigid airframe (plant.body_moments)"}


def check_moments(moments):
    if moments not in MOMENTS:
        raise ParameterError(f"moments must be 'euler' (SPEC §1 Euler-axis torques) or 'body' (rigid-body "
                             f"moments), got {moments!r}")
    return moments


def controller_function(controller: CascadeController, gains=None, params: QuadParams = NOMINAL, h=1e-3,
                        moments="euler"):
    """The controller as ``(state, ref, mem) → (U, mem_next)`` with everything else baked in.

    ``moments="body"`` maps the law's Euler-axis torques to the body moments a rigid airframe needs
    (:func:`afotis_casadi.plant.body_moments`, SPEC §11), clipped to the same torque limits.
    Returns ``(function, initial_memory, layout)``; ``layout`` lists ``(name, size)`` of ``mem``.
    """
    from .simulate import check_step
    check_step(h)
    check_moments(moments)
    gvec = controller.gain_vector(gains)
    nm = controller.n_memory
    state, ref, mem = ca.SX.sym("state", 12), ca.SX.sym("ref", 12), ca.SX.sym("mem", nm + 1)
    k = mem[nm]
    U, mem_next, _, _ = controller.step(k * h, state, (ref[0:4], ref[4:8], ref[8:12]), mem[:nm],
                                        ca.SX(params.vector()), ca.SX(ca.DM(gvec)), h, params)
    if moments == "body":
        lim = params.lim
        tau_max = ca.DM([lim.U2_max, lim.U3_max, lim.U4_max])
        U = body_moments(state, U, ca.SX(params.vector()))
        U = ca.vertcat(U[0], ca.fmin(ca.fmax(U[1:4], -tau_max), tau_max))
    k_next = ca.fmin(k + 1, 2.0 ** 24)  # exact in float32; t freezes at 4.6 h of 1 kHz steps
    f = ca.Function("afotis_ctrl_casadi", [state, ref, mem], [ca.densify(U), ca.densify(ca.vertcat(mem_next, k_next))],
                    ["state", "ref", "mem"], ["U", "mem_next"])
    layout = controller.memory_layout() + [("step_counter", 1)]
    return f, np.concatenate([controller.initial_memory(), [0.0]]), layout


def _literal(v, real):
    s = repr(float(v))
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s + ("f" if real == "float" else "")


def to_float(source: str) -> str:
    """Rewrite CasADi-generated C for float32: float literals and float math functions."""
    source = re.sub(r"#define casadi_real double", "#define casadi_real float", source)
    # floating literals such as 7.3999999999999999e-01, 1., 2.5 (not inside identifiers)
    def lit(m):
        v = float(m.group(1))
        if 0 < v < 1.17549435e-38:  # below FLT_MIN (e.g. sig^γ's AD-safety floor 1e-300): floor at FLT_MIN
            return "1.17549435e-38f"
        if v > 3.40282347e38:
            return "3.40282347e+38f"
        return m.group(1) + "f"

    source = re.sub(r"(?<![\w.])(\d+\.\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+)(?![\w.])", lit, source)
    source = re.sub(r"\b(" + "|".join(_MATH) + r")\(", lambda m: m.group(1) + "f(", source)
    return source


_FUNC_DEF = re.compile(r"^(?:[A-Za-z_][\w\s\*]*?)\b([A-Za-z_]\w*)\(([^()]*)\)\s*\{\s*$")


def silence_unused_parameters(source: str) -> str:
    """Add ``(void)p;`` for every parameter of each multi-line function definition, so the generated code
    builds under ``-Wall -Wextra -Werror`` without suppression flags (CasADi passes work pointers that a
    given function may not use)."""
    lines = []
    for line in source.splitlines():
        lines.append(line)
        m = _FUNC_DEF.match(line)
        if m and m.group(1) not in ("if", "for", "while", "switch"):
            names = [re.findall(r"[A-Za-z_]\w*", p)[-1] for p in m.group(2).split(",")
                     if p.strip() and p.strip() != "void"]
            if names:
                lines.append("  " + " ".join(f"(void){n};" for n in names))
    return "\n".join(lines) + "\n"


def generate(controller: CascadeController, out_dir, gains=None, real="double", h=1e-3,
             params: QuadParams = NOMINAL, moments="euler") -> Path:
    """Write the C controller folder to ``out_dir`` (created; refused if it holds other files).

    ``moments``: ``"euler"`` outputs SPEC §1's Euler-axis torques (the simulator's plant), ``"body"`` the
    rigid-body moments of :func:`afotis_casadi.plant.body_moments` (what a real airframe needs).
    """
    if real not in REALS:
        raise ParameterError(f"--real must be double or float, got {real!r}")
    if not TEMPLATES.is_dir():
        raise CodegenError(f"C templates not found at {TEMPLATES} (a broken installation: reinstall afotis-casadi)")
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ParameterError(f"output folder {str(out)!r} exists and is not empty")
    f, mem0, layout = controller_function(controller, gains, params, h, moments)
    from .files import atomic_folder
    with atomic_folder(out, "output folder") as tmp:
        _write(tmp, controller, f, mem0, layout, gains, real, h, params, moments)
    return out


def _write(out, controller, f, mem0, layout, gains, real, h, params, moments):
    cg = ca.CodeGenerator("afotis_ctrl_casadi.c", {"with_header": True, "casadi_real": "double"})
    cg.add(f)
    cg.generate(str(out) + "/")
    for name in ("afotis_ctrl_casadi.c", "afotis_ctrl_casadi.h"):
        p = out / name
        text = p.read_text()
        if name.endswith(".c"):
            text = silence_unused_parameters(text)
        if real == "float":
            text = to_float(text)
        p.write_text(text)
    lit = lambda v: _literal(v, real)
    lim = params.lim
    fields = dict(version=__version__, controller=controller.name, real=real, h=repr(h), h_lit=lit(h),
                  n_mem=len(mem0), sz_w=int(f.sz_w()), sz_iw=int(f.sz_iw()), input_max_lit=lit(INPUT_MAX),
                  memory_layout=", ".join(f"{n}[{s}]" for n, s in layout),
                  mem0=", ".join(lit(v) for v in mem0),
                  safe_command=", ".join(lit(v) for v in (params.m * params.g, 0, 0, 0)),
                  U1_max=repr(params.U1_max), U2_max=repr(lim.U2_max), U3_max=repr(lim.U3_max),
                  U4_max=repr(lim.U4_max), moments=_MOMENTS_DOC[moments],
                  uint_type="uint32_t" if real == "float" else "uint64_t",
                  exponent_mask="0x7f800000u" if real == "float" else "0x7ff0000000000000u",
                  extra_warnings="-Wdouble-promotion -Wfloat-conversion" if real == "float" else "")
    for tpl in TEMPLATES.glob("*.in"):
        (out / tpl.name[:-3]).write_text(tpl.read_text().format(**fields))
    meta = {"controller": controller.name, "description": controller.description, "real": real, "h": h,
            "moments": moments,
            "gains": controller.gains(gains), "memory_layout": layout, "initial_memory": mem0.tolist(),
            "safe_command": [params.m * params.g, 0, 0, 0], "input_max": INPUT_MAX, "instructions": f.n_instructions(),
            "generator": f"afotis-casadi {__version__}, CasADi {ca.__version__}"}
    from .designs import record
    if record(controller):
        meta["design"] = record(controller)
    (out / "controller.json").write_text(json.dumps(meta, indent=2))


def build(folder, target="all", cc="gcc", cflags=None) -> None:
    """Run ``make target`` in a generated folder; raise :class:`CodegenError` with the compiler output."""
    if shutil.which("make") is None or shutil.which(cc) is None:
        raise CodegenError(f"building needs make and {cc} on PATH")
    cmd = ["make", "-C", str(folder), target, f"CC={cc}"]
    if cflags is not None:
        cmd.append(f"CFLAGS={cflags}")
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise CodegenError(f"make {target} failed in {folder}:\n{p.stdout[-4000:]}{p.stderr[-4000:]}")


class CompiledController:
    """ctypes binding of a generated, compiled controller (``make shared``)."""

    def __init__(self, folder):
        import ctypes
        folder = Path(folder)
        meta = json.loads((folder / "controller.json").read_text())
        self.meta = meta
        self.real = meta["real"]
        so = folder / "libafotis_ctrl.so"
        if not so.exists():
            build(folder, "shared")
        self.lib = ctypes.CDLL(str(so))
        self.ctype = ctypes.c_double if self.real == "double" else ctypes.c_float
        self.dtype = np.float64 if self.real == "double" else np.float32
        self.lib.afotis_ctrl_size.restype = ctypes.c_size_t
        self._buf = ctypes.create_string_buffer(self.lib.afotis_ctrl_size())
        ptr = ctypes.POINTER(self.ctype)
        self.lib.afotis_ctrl_step.argtypes = [ctypes.c_void_p, ptr, ptr, ptr]
        self.lib.afotis_ctrl_run.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ptr, ptr, ptr]
        self.lib.afotis_ctrl_run.restype = ctypes.c_ulong
        self._ptr = ptr
        self.init()

    def init(self):
        self.lib.afotis_ctrl_init(self._buf)

    @property
    def memory(self):
        """Copy of the controller memory (the struct's first field)."""
        n = len(self.meta["initial_memory"])
        return np.frombuffer(self._buf, dtype=self.dtype, count=n).astype(float)

    def step(self, state, ref):
        """One step; returns ``(U, status)``."""
        x = np.ascontiguousarray(state, dtype=self.dtype)
        r = np.ascontiguousarray(ref, dtype=self.dtype)
        U = np.zeros(4, dtype=self.dtype)
        st = self.lib.afotis_ctrl_step(self._buf, x.ctypes.data_as(self._ptr), r.ctypes.data_as(self._ptr),
                                       U.ctypes.data_as(self._ptr))
        return U.astype(float), st

    def run(self, states, refs):
        """Consecutive steps over (n, 12) arrays; returns ``(U (n, 4), rejected count)``."""
        x = np.ascontiguousarray(states, dtype=self.dtype)
        r = np.ascontiguousarray(refs, dtype=self.dtype)
        U = np.zeros((x.shape[0], 4), dtype=self.dtype)
        bad = self.lib.afotis_ctrl_run(self._buf, x.shape[0], x.ctypes.data_as(self._ptr),
                                       r.ctypes.data_as(self._ptr), U.ctypes.data_as(self._ptr))
        return U.astype(float), int(bad)


class CasadiController:
    """The generated controller Function evaluated by CasADi in Python — the reference the C code is checked
    against (same graph, same constants); mirrors :class:`CompiledController`'s validation and memory commit."""

    def __init__(self, controller, gains=None, params: QuadParams = NOMINAL, h=1e-3, moments="euler"):
        self.f, self.mem0, _ = controller_function(controller, gains, params, h, moments)
        self.safe = np.array([params.m * params.g, 0, 0, 0])
        self.dtype = np.float64
        self._buf, self._trigger = self.f.buffer()
        self._x, self._r = np.zeros(12), np.zeros(12)
        self._mem, self._mem_next, self._U = self.mem0.copy(), np.zeros_like(self.mem0), np.zeros(4)
        for i, a in enumerate((self._x, self._r, self._mem)):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self._U))
        self._buf.set_res(1, memoryview(self._mem_next))

    def init(self):
        self._mem[:] = self.mem0

    def step(self, state, ref):
        for v in (state, ref):
            if not np.all(np.isfinite(v)) or np.max(np.abs(v)) > INPUT_MAX:
                return self.safe.copy(), 1 if v is state else 2
        self._x[:], self._r[:] = state, ref
        self._trigger()
        if not (np.all(np.isfinite(self._U)) and np.all(np.isfinite(self._mem_next))):
            return self.safe.copy(), 3
        self._mem[:] = self._mem_next
        return self._U.copy(), 0


def closed_loop(compiled, reference, disturbances=None, duration=None, h=1e-3,
                params: QuadParams = NOMINAL, ground=False, x0=None):
    """Fly a controller (:class:`CompiledController` or :class:`CasadiController`) in closed loop with the
    simulator's plant graph and disturbances.

    Returns ``(t, states (N, 12), U (N, 4), status (N,))``; the plant step is evaluated through a CasADi
    buffer and the controller through ctypes (or CasADi), one step at a time.
    """
    from . import simulate
    from .disturbances import Disturbances
    disturbances = disturbances or Disturbances()
    duration = reference.duration if duration is None else duration
    n = int(round(duration / h))
    t = np.arange(n) * h
    exo, drawn = simulate.exogenous(disturbances, t, params)
    r, rd, rdd = reference.evaluate(t)
    refs = np.ascontiguousarray(np.column_stack([r, rd, rdd]), dtype=compiled.dtype)
    f = simulate.plant_step_function(h, ground)
    buf, trigger = f.buffer()
    x = np.array(reference.x0 if x0 is None else x0, dtype=float)
    U = np.zeros(4)
    e_row = np.zeros(16)
    p_true = drawn.vector()
    x_next = np.zeros(12)
    for i, a in enumerate((x, U, e_row, p_true)):
        buf.set_arg(i, memoryview(a))
    buf.set_res(0, memoryview(x_next))
    states, inputs, status = np.zeros((n, 12)), np.zeros((n, 4)), np.zeros(n, dtype=int)
    compiled.init()
    if isinstance(compiled, CompiledController):
        xc = np.zeros(12, dtype=compiled.dtype)
        Uc = np.zeros(4, dtype=compiled.dtype)
        ptr = compiled._ptr
        xp, Up = xc.ctypes.data_as(ptr), Uc.ctypes.data_as(ptr)
        c_step, cbuf = compiled.lib.afotis_ctrl_step, compiled._buf

        def control(k):
            xc[:] = x
            st = c_step(cbuf, xp, refs[k].ctypes.data_as(ptr), Up)
            U[:] = Uc
            return st
    else:
        def control(k):
            u, st = compiled.step(x, refs[k])
            U[:] = u
            return st
    for k in range(n):
        states[k] = x
        status[k] = control(k)
        inputs[k] = U
        e_row[:] = exo[k]
        trigger()
        x[:] = x_next
        if not np.all(np.isfinite(x)):
            raise ParameterError(f"compiled closed loop diverged at t = {t[k] + h:.3f} s")
    return t, states, inputs, status
