"""Rewrites of the generated step's C: float32 literals and math, the controllers' own powf, sin/cos and
atan2, paired sin/cos, the output check, silenced unused parameters."""
from __future__ import annotations

import re

import numpy as np

from ..errors import CodegenError
from ..resources import template_text

INPUT_MAX = 1e6
_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh",
         "exp", "expm1", "log", "log1p", "log10", "sqrt", "pow", "fabs", "fmin", "fmax", "floor", "ceil", "fmod",
         "erf", "copysign", "hypot")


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
