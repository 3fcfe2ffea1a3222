"""Embeddable C controllers generated from the same graphs (templates in the repository's ``codegen/``).

:func:`controller_function` builds the controller alone as a CasADi Function
``(state[12], ref[12], mem, t) → (U[4], mem⁺)`` with the gains, nominal parameters and step period baked in
as constants (CasADi folds every gain-dependent coefficient, e.g. the Oustaloup sections of a tunable α).
The memory is the controller memory of :meth:`CascadeController.memory_layout`; the time ``t = k h`` comes
from an integer step counter ``k`` kept in two 32-bit words by the C wrapper (it never freezes: 2⁶⁴ steps
is 5.8e8 years at 1 kHz, and a float clock summing ``h`` would drift).

:func:`generate` writes a self-contained C99 folder (names shown for the default prefix ``afotis_``; every
external symbol, type, macro and file carries the prefix): ``afotis_ctrl_casadi.c/.h`` (CasADi
``CodeGenerator``), ``afotis_ctrl.h`` (the ``afotis_ctrl_t`` struct, statically allocatable),
``afotis_ctrl.c`` (validation, safe command, memory commit), ``main.c`` (CSV demo), ``fuzz.c`` (seeded fuzz
driver), a ``Makefile`` and ``controller.json`` (what was generated). ``real="float"`` rewrites the
generated code to float literals and float math (``sinf``, ``sqrtf``, …) — checked by compiling with
``-Wdouble-promotion -Wfloat-conversion``.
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
from .csource import drop_null_checks, fused_selects, inline_min_max, scheduled, static_helpers
from .errors import AfotisError, ParameterError
from .params import NOMINAL, QuadParams
from .plant import body_moments
from .resources import template_text, templates

TEMPLATES = templates()
REALS = ("double", "float")
INPUT_MAX = 1e6
_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh",
         "exp", "expm1", "log", "log1p", "log10", "sqrt", "pow", "fabs", "fmin", "fmax", "floor", "ceil", "fmod",
         "erf", "copysign", "hypot")


class CodegenError(AfotisError):
    """Code generation or its compilation failed."""


MOMENTS = ("euler", "body")
_MOMENTS_DOC = {"euler": "Euler-axis torques of the plant (the simulator's; afotis-casadi derivations/01)",
                "body": "body-frame moments for a rigid airframe (plant.body_moments)"}


def check_moments(moments):
    if moments not in MOMENTS:
        raise ParameterError(f"moments must be 'euler' (the plant's Euler-axis torques) or 'body' (rigid-body "
                             f"moments), got {moments!r}")
    return moments


PREFIX = "afotis_"
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def check_prefix(prefix):
    """A prefix for every external C name: an identifier of at most 24 characters, not reserved by C
    (no leading ``__`` or ``_`` + capital)."""
    if not isinstance(prefix, str) or not _IDENT.match(prefix) or len(prefix) > 24 \
            or prefix.startswith("__") or re.match(r"_[A-Z]", prefix):
        raise ParameterError(f"--prefix must be a C identifier of at most 24 characters, not reserved (no "
                             f"leading __ or _ + capital), such as 'quad1_'; got {prefix!r}")
    return prefix


def controller_function(controller: CascadeController, gains=None, params: QuadParams = NOMINAL, h=1e-3,
                        moments="euler", prefix=PREFIX):
    """The controller as ``(state, ref, mem, t) → (U, mem_next, check)`` with everything else baked in;
    ``check`` is the sum of all outputs (the C wrapper's output test).

    ``moments="body"`` maps the law's Euler-axis torques to the body moments a rigid airframe needs
    (:func:`afotis_casadi.plant.body_moments`, SPEC §11), clipped to the same torque limits.
    Returns ``(function, initial_memory, layout)``; ``layout`` lists ``(name, size)`` of ``mem``.
    """
    from .loop import check_step
    check_step(h)
    check_moments(moments)
    check_prefix(prefix)
    gvec = controller.gain_vector(gains, period=h)
    nm = controller.n_memory
    state, ref, mem, t = ca.SX.sym("state", 12), ca.SX.sym("ref", 12), ca.SX.sym("mem", nm), ca.SX.sym("t")
    U, mem_next, _, _ = controller.step(t, state, (ref[0:4], ref[4:8], ref[8:12]), mem,
                                        ca.SX(params.vector()), ca.SX(ca.DM(gvec)), h, params)
    if moments == "body":
        lim = params.lim
        tau_max = ca.DM([lim.U2_max, lim.U3_max, lim.U4_max])
        U = body_moments(state, U, ca.SX(params.vector()))
        U = ca.vertcat(U[0], ca.fmin(ca.fmax(U[1:4], -tau_max), tau_max))
    # the sum of U here; the generated C adds each new memory entry as it stores it (accumulate_check), so
    # the wrapper's test covers every output at one add an entry, where the value is still in a register.
    # Non-finite iff an output is (or the sum overflows, which only a diverged law reaches).
    check = ca.sum1(U)
    # cse: one evaluation of each repeated subexpression (e.g. sin ψ_d and cos ψ_d, used by two loops)
    f = ca.Function(f"{prefix}ctrl_casadi", [state, ref, mem, t], [ca.densify(U), ca.densify(mem_next), check],
                    ["state", "ref", "mem", "t"], ["U", "mem_next", "check"],
                    {"cse": True, "live_variables": False})  # single assignment: csource.scheduled reorders it
    return f, np.asarray(controller.initial_memory(), dtype=float), controller.memory_layout()


def _literal(v, real):
    """The shortest decimal that reads back as ``v`` in the real type (float32's own shortest for float)."""
    s = str(np.float32(v)) if real == "float" else repr(float(v))
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s + ("f" if real == "float" else "")


_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+)(?![\w.])")


def shortest_literals(source: str) -> str:
    """CasADi's 17-digit literals (``7.3999999999999999e-01``) as the shortest that round-trips (``0.74``): the
    same doubles, readable code."""
    return _LITERAL.sub(lambda m: _literal(float(m.group(1)), "double"), source)


def to_float(source: str) -> str:
    """Rewrite CasADi-generated C for float32: float literals (the shortest that round-trips in float32) and
    float math functions."""
    source = re.sub(r"#define casadi_real double", "#define casadi_real float", source)

    def lit(m):
        v = float(m.group(1))
        if 0 < v < 1.17549435e-38:  # below FLT_MIN (e.g. sig^γ's AD-safety floor 1e-300): floor at FLT_MIN
            return "1.1754944e-38f"
        if v > 3.40282347e38:
            return "3.4028235e+38f"
        return _literal(v, "float")

    source = _LITERAL.sub(lit, source)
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


TARGETS = ("host", "crazyflie")
#: the Crazyflie's stabilizer loop rate (RATE_MAIN_LOOP), Hz
CRAZYFLIE_LOOP_HZ = 1000


def check_target(target, real=None, h=None):
    """A known target, with what it needs (when ``real`` and ``h`` are given): the Crazyflie app is float32
    (its M4F has no double FPU) and runs every N ticks of the 1 kHz stabilizer loop, so h must be a whole
    number of milliseconds."""
    if target not in TARGETS:
        raise ParameterError(f"unknown --target {target!r} (known: {', '.join(TARGETS)})")
    if target == "crazyflie" and real is not None:
        if real != "float":
            raise ParameterError(f"--target crazyflie needs --real float (the Cortex-M4F has no double FPU), "
                                 f"got {real!r}")
        ticks = h * CRAZYFLIE_LOOP_HZ
        if abs(ticks - round(ticks)) > 1e-9 or round(ticks) < 1:
            raise ParameterError(f"--target crazyflie runs on the 1 kHz stabilizer loop: --h must be a whole "
                                 f"number of milliseconds, got {h!r}")
    return target


def check_output_folder(out_dir) -> Path:
    """The output folder of :func:`generate`, refused if it is (or holds) the current folder or is not empty."""
    from .files import refuse_current_folder
    out = refuse_current_folder(out_dir, "output folder")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ParameterError(f"output folder {str(out)!r} exists and is not empty")
    return out


def generate(controller: CascadeController, out_dir, gains=None, real="double", h=1e-3,
             params: QuadParams = NOMINAL, moments="euler", prefix=PREFIX, target="host", preflight=None) -> Path:
    """Write the C controller folder to ``out_dir`` (created; refused if it holds other files).

    ``moments``: ``"euler"`` outputs SPEC §1's Euler-axis torques (the simulator's plant), ``"body"`` the
    rigid-body moments of :func:`afotis_casadi.plant.body_moments` (what a real airframe needs).
    ``prefix`` starts every external C symbol, type and file name (``afotis_ctrl_step`` → ``quad1_ctrl_step``)
    and, upper-cased, every macro, so several controllers link into one image. ``target="crazyflie"`` writes
    a Crazyflie out-of-tree controller app instead (``Makefile``, ``Kbuild``, ``app-config``, ``README.md``,
    ``src/`` with the controller and its adapter ``PREFIXcf_controller.c``).
    ``preflight``: the record of :mod:`afotis_casadi.preflight` (``PreflightResult.to_dict()``, or
    ``{"flown": False}``), stated in ``controller.json``, the header and the Crazyflie README.
    """
    if real not in REALS:
        raise ParameterError(f"--real must be double or float, got {real!r}")
    if not TEMPLATES.is_dir():
        raise CodegenError(f"C templates not found at {TEMPLATES} (a broken installation: reinstall afotis-casadi)")
    out = check_output_folder(out_dir)
    check_target(target, real, h)
    f, mem0, layout = controller_function(controller, gains, params, h, moments, prefix)
    from .files import atomic_folder
    with atomic_folder(out, "output folder") as tmp:
        if target == "host":
            _write(tmp, controller, f, mem0, layout, gains, real, h, params, moments, prefix, preflight=preflight)
        else:
            _write_crazyflie(tmp, controller, f, mem0, layout, gains, real, h, params, moments, prefix, preflight)
    return out


def _write_crazyflie(out, controller, f, mem0, layout, gains, real, h, params, moments, prefix, preflight=None):
    """The Crazyflie app folder: the controller's C in ``src/`` with the adapter, the OOT build files."""
    src = out / "src"
    src.mkdir()
    _write(src, controller, f, mem0, layout, gains, real, h, params, moments, prefix, host_tools=False,
           preflight=preflight)
    (src / "controller.json").replace(out / "controller.json")
    meta = json.loads((out / "controller.json").read_text())
    divider = int(round(h * CRAZYFLIE_LOOP_HZ))
    meta["target"] = {"name": "crazyflie", "divider": divider, "loop_hz": CRAZYFLIE_LOOP_HZ}
    (out / "controller.json").write_text(json.dumps(meta, indent=2))
    n_alloc = max(1, len(mem0))
    fields = dict(version=__version__, controller=controller.name, p=prefix, P=prefix.upper(), h=repr(h),
                  divider=divider, rate_hz=f"{CRAZYFLIE_LOOP_HZ / divider:g}", moments=_MOMENTS_DOC[moments],
                  struct_bytes=4 * (2 * n_alloc + 4), preflight=preflight_text(preflight, markdown=True))
    tpl = TEMPLATES / "crazyflie"
    for name, target in (("Makefile.in", out / "Makefile"), ("Kbuild.in", out / "Kbuild"),
                         ("app-config.in", out / "app-config"), ("README.md.in", out / "README.md"),
                         ("src_Kbuild.in", src / "Kbuild"), ("cf_app.c.in", src / f"{prefix}cf_app.c"),
                         ("cf_controller.c.in", src / f"{prefix}cf_controller.c")):
        target.write_text((tpl / name).read_text().format(**fields))


def accumulate_check(source: str, prefix: str) -> str:
    """In the step ``casadi_f0``: add each new memory entry to the check as it is stored (``res[1][k]=a…;``)
    and the total to the check output ``res[2][0]`` at the end, so the wrapper's finiteness test covers the
    memory without reloading it (one add an entry; summing after the stores costs two)."""
    head = re.search(r"static int casadi_f0\([^)]*\) \{\n", source)
    if not head:
        raise CodegenError("no casadi_f0 in the generated code (CasADi changed its output?)")
    end = source.index("\n}\n", head.end())
    body = source[head.end():end]
    var = f"{prefix}chk"
    body, n = re.subn(r"(res\[1\]\[\d+\]=(a\d+);)", lambda m: f"{m.group(1)} {var}+={m.group(2)};", body)
    body, k = re.subn(r"res\[2\]\[0\]=(a\d+);\n(\s+return 0;)$", lambda m: f"res[2][0]={m.group(1)}+{var};\n"
                      f"{m.group(2)}", body.rstrip()) if n else (body, 1)
    if not k:
        raise CodegenError("the check output is not the step's last statement (CasADi changed its output?)")
    return source[:head.end()] + f"  casadi_real {var}=0;\n" + body + source[end:]



def _work_sizes(source, name):
    """(sz_w, sz_iw) as the generated code declares them in ``NAME_work`` — SX code keeps its temporaries
    in locals, so these are usually 0 where ``Function.sz_w()`` (the VM's needs) is not."""
    m = re.search(name + r"_work\(.*?\{(.*?)\n\}", source, re.S)
    if not m:
        raise CodegenError(f"no {name}_work() in the generated code (CasADi changed its output?)")
    get = lambda key: int(re.search(r"\*" + key + r" = (\d+);", m.group(1)).group(1))
    return get("sz_w"), get("sz_iw")


#: float32 x^y without libm's powf (about 240 instructions on a Cortex-M4F, and 2.5 KB of code): 2^(y log2 x)
#: with log2 of the mantissa m in [√½, √2) an odd minimax polynomial in z = (m − 1)/(m + 1) (three terms,
#: |error| ≤ 3e-8), y·e with its exact rounding error, 2^f from a degree-6 minimax polynomial on [-½, ½]
#: (relative error ≤ 2e-9). Relative error against the exact power, measured in
#: tests/codegen_test.py over every normal float result (|log2 x| ≤ 149, |y| ≤ 2): ≤ 2.5e-7 (1.6e-7 seen),
#: 4 float32 roundings. x ≤ 0 and non-finite x follow C99's pow (a negative base needs an integral y). The
#: controllers' case (x in [2^-126, 2^64), |y| ≤ 1, y a constant at the call) skips every range test.
FAST_POWF = template_text("math/powf.c")


def fast_powf(source: str, prefix: str) -> str:
    """Use :data:`FAST_POWF` for every ``powf`` of a float rewrite (inserted after ``<math.h>``)."""
    if "powf(" not in source:
        return source
    source = re.sub(r"\bpowf\(", f"{prefix}powf(", source)
    return source.replace("#include <math.h>\n", "#include <math.h>\n" + FAST_POWF.replace("PREFIX", prefix), 1)


#: float32 sin and cos without libm (whose range reduction alone is 4 KB of code and tables on a Cortex-M4F):
#: x = k π/2 + r by Cody–Waite in three fused multiply-adds (one VFMA each on an M4F), then Taylor
#: polynomials on |r| ≤ π/4 (truncation ≤ 2e-9). Absolute error against the exact sin/cos of the float
#: argument, measured in tests/codegen_test.py over |x| ≤ 1e6 (the wrapper's input bound): ≤ 1.5e-7 (8e-8
#: seen), about one float32 rounding. NaN and ±Inf give NaN.
FAST_TRIG = template_text("math/trig.c")

#: float32 atan2 and asin without libm: atan of a ratio in [0, 1] reduced by the nearest of tan(0),
#: tan(π/8), tan(π/4) to |u| ≤ tan(π/16), then the Taylor polynomial to u^9 (truncation ≤ 2e-9);
#: asin(x) = atan2(x, √((1−x)(1+x))). Absolute error against the exact value, measured in
#: tests/codegen_test.py: ≤ 3e-7 rad (2.6e-7 seen). Out-of-domain asin and NaN give NaN; zeros and
#: infinities follow C99 (atan2(±0, −0) = ±π, …).
FAST_ATAN = template_text("math/atan.c")


def pair_sincos(source: str, prefix: str) -> str:
    """One ``sincosf`` for a ``sinf`` and a ``cosf`` of the same variable in the step (the second reads the
    value the first computed): one argument reduction and no second pair of polynomials on the MCU. The
    values are those of the separate calls, bit for bit (the same operations)."""
    lines = source.split("\n")
    call = re.compile(r"^(\s+)(a\d+)=" + prefix + r"(sin|cos)f\((a\d+)\);$")
    assign = re.compile(r"^\s+(a\d+)=")
    pending, pairs = {}, []
    for i, ln in enumerate(lines):
        m = call.match(ln)
        if m:
            arg, kind = m.group(4), m.group(3)
            first = pending.get(arg)
            if first is not None and first[1] != kind:
                pairs.append((first[0], i))
                pending.pop(arg)
            else:
                pending[arg] = (i, kind)
        a = assign.match(ln)
        if a:  # a reassigned argument ends its pending pair (the results are copies, free to be reused)
            pending.pop(a.group(1), None)
    if not pairs:
        return source
    for k, (i, j) in enumerate(pairs):
        for n in (i, j):
            ind, dest, kind, arg = call.match(lines[n]).groups()
            var = f"{prefix}sc{k}_{kind}"
            lines[n] = (f"{ind}{prefix}sincosf({arg}, &{prefix}sc{k}_sin, &{prefix}sc{k}_cos); {dest}={var};"
                        if n == i else f"{ind}{dest}={var};")
    text = "\n".join(lines)
    decl = "".join(f"  casadi_real {prefix}sc{k}_sin, {prefix}sc{k}_cos;\n" for k in range(len(pairs)))
    head = re.search(r"static int casadi_f0\([^)]*\) \{\n", text)
    return text[:head.end()] + decl + text[head.end():]


def fast_trig(source: str, prefix: str) -> str:
    """Use :data:`FAST_TRIG` and :data:`FAST_ATAN` for every ``sinf``/``cosf``/``atan2f``/``asinf`` of a float
    rewrite (inserted after ``<math.h>``), a sine and cosine of one value as one ``sincosf``."""
    pieces = []
    for names, code in (("sinf|cosf", FAST_TRIG), ("atan2f|asinf", FAST_ATAN)):
        call = re.compile(r"\b(" + names + r")\(")
        if call.search(source):
            source = call.sub(lambda m: f"{prefix}{m.group(1)}(", source)
            pieces.append(code)
    if not pieces:
        return source
    source = pair_sincos(source, prefix)
    head = "#include <stdint.h>\n#include <string.h>\n" + "".join(pieces).replace("PREFIX", prefix)
    return source.replace("#include <math.h>\n", "#include <math.h>\n" + head, 1)


def _bits(v, real):
    return int(np.array(v, dtype=np.float32 if real == "float" else np.float64).view(
        np.uint32 if real == "float" else np.uint64))


#: the host tools among the templates (left out of a firmware app's sources)
HOST_TOOLS = ("main.c.in", "fuzz.c.in", "Makefile.in")


def preflight_text(record, markdown=False) -> str:
    """What the generated files say of the preflight (``record``: :mod:`afotis_casadi.preflight`'s)."""
    if record is None:
        return "not flown (generated through the Python API, without afotis codegen's preflight)"
    if not record.get("flown"):
        return "NOT FLOWN: generated with --no-preflight; nothing checked that this controller flies"
    runs = [r for r in record["runs"] if r.get("chattering") is not None]
    ci = max(r["chattering"] for r in runs)
    sat = max(r["saturation"] for r in runs)
    cases = ", ".join(dict.fromkeys(r["case"] for r in record["runs"]))
    text = (f"passed — this code flown on its vehicle ({cases}; {len(record['runs'])} flights, control period "
            f"{record['period']:g} s): no divergence, largest torque chattering index {ci:.3g} /s, torques at a "
            f"limit at most {100 * sat:.3g} % of the time, k̂ never at its cap (numbers in controller.json)")
    return ("**" + text.replace(" — ", "** — ", 1)) if markdown else text


def _write(out, controller, f, mem0, layout, gains, real, h, params, moments, prefix=PREFIX, host_tools=True,
           preflight=None):
    name = f"{prefix}ctrl_casadi"
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": True, "casadi_real": "double", "casadi_int": "int"})
    cg.add(f)
    cg.generate(str(out) + "/")
    for fname in (f"{name}.c", f"{name}.h"):
        p = out / fname
        text = p.read_text()
        is_c = fname.endswith(".c")
        if fname.endswith("ctrl_casadi.c"):
            text = scheduled(fused_selects(text), last_output=2)
        if is_c:
            text = static_helpers(drop_null_checks(inline_min_max(silence_unused_parameters(text), exact=False)))
            if fname.endswith("ctrl_casadi.c"):
                text = accumulate_check(text, prefix)
        if real == "float":
            text = to_float(text)
            if is_c:
                text = fast_trig(fast_powf(text, prefix), prefix)
        else:
            text = shortest_literals(text)
        p.write_text(text)
    lit = lambda v: _literal(v, real)
    lim = params.lim
    P = prefix.upper()
    sz_w, sz_iw = _work_sizes((out / f"{name}.c").read_text(), name)
    work = (f"    {prefix}real w[{sz_w}];           /* work vector of the generated step */\n" if sz_w else "") + \
           (f"    int iw[{sz_iw}];                  /* its integer work vector */\n" if sz_iw else "")
    u = "u" if real == "float" else "ull"
    fields = dict(version=__version__, controller=controller.name, real=real, h=repr(h), h_lit=lit(h),
                  p=prefix, P=P, n_mem=len(mem0), n_mem_alloc=max(1, len(mem0)), work_fields=work,
                  w_arg="c->w" if sz_w else "0", iw_arg="c->iw" if sz_iw else "0",
                  input_max_lit=lit(INPUT_MAX),
                  abs_mask=("0x7fffffff" if real == "float" else "0x7fffffffffffffff") + u,
                  input_max_bits=f"{_bits(INPUT_MAX, real):#x}{u}", sign_shift=31 if real == "float" else 63,
                  memory_layout=", ".join(f"{n}[{s}]" for n, s in layout) or "none",
                  mem0=", ".join(lit(v) for v in mem0) or lit(0),
                  safe_command=", ".join(lit(v) for v in (params.m * params.g, 0, 0, 0)),
                  U1_max=repr(params.U1_max), U2_max=repr(lim.U2_max), U3_max=repr(lim.U3_max),
                  U4_max=repr(lim.U4_max), moments=_MOMENTS_DOC[moments],
                  uint_type="uint32_t" if real == "float" else "uint64_t",
                  exponent_mask="0x7f800000u" if real == "float" else "0x7ff0000000000000ull",
                  subnormal="1e-39" if real == "float" else "1e-309",
                  extra_warnings="-Wdouble-promotion -Wfloat-conversion" if real == "float" else "",
                  preflight=preflight_text(preflight).replace("*/", "* /"),
                  # a law that does not read t (all but FOGSMC) skips the counter's conversion each step
                  time_line=f"t = {prefix}ctrl_time(c);" if f.which_depends("t", ["U", "mem_next"])[0]
                  else "t = 0; /* this law does not read t */")
    for tpl in TEMPLATES.glob("*.in"):
        if not host_tools and tpl.name in HOST_TOOLS:
            continue
        target = tpl.name[:-3]
        if target.startswith(PREFIX):
            target = prefix + target[len(PREFIX):]
        (out / target).write_text(tpl.read_text().format(**fields))
    meta = {"controller": controller.name, "description": controller.description, "real": real, "h": h,
            "moments": moments, "prefix": prefix, "time": "t = k h, k = k_hi 2^32 + k_lo (uint32 words)",
            "gains": controller.gains(gains), "memory_layout": layout, "initial_memory": mem0.tolist(),
            "safe_command": [params.m * params.g, 0, 0, 0], "input_max": INPUT_MAX, "instructions": f.n_instructions(),
            "generator": f"afotis-casadi {__version__}, CasADi {ca.__version__}"}
    if preflight is not None:
        meta["preflight"] = preflight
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
        self._mem[:] = self.mem0
        self.k = 0

    @property
    def memory(self):
        return self._mem.copy()

    def step(self, state, ref):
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
