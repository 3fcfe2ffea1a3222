"""Rewrites of the C that CasADi's ``CodeGenerator`` writes, shared by the compiled simulation loops
(:mod:`afotis_casadi.compiled`) and the embeddable controllers (:mod:`afotis_casadi.codegen`).

Each rewrite keeps the values of CasADi's own code (whenever the stated condition holds) and removes work
the compiler cannot remove itself: a libm call for fmax/fmin, a null test of a pointer the caller always
passes, an external copy of a helper nothing outside the file calls.
"""
from __future__ import annotations

import re

# fmax/fmin as expressions (C99: a NaN argument gives the other one), so the compiler inlines them instead of
# calling libm ~50 times a step. Equal to glibc's bit for bit but where IEEE 754 leaves the choice open
# (which zero of fmax(0, -0); which NaN of two): the compiled loops equal CasADi's VM.
FMAX_EXACT = "x>y ? x : y>x ? y : x==y ? x : x!=x ? y : x"
FMIN_EXACT = "x<y ? x : y<x ? y : x==y ? x : x!=x ? y : x"
#: fmax/fmin of the generated controller: one comparison each. Equal to C99's (and glibc's, ties of ±0
#: included) whenever x is not NaN; a NaN x stays NaN where C99 would return y — so a NaN inside the law
#: reaches the output check and the step is rejected rather than hidden by a saturation.
FMAX_CTRL = "y>x ? y : x"
FMIN_CTRL = "y<x ? y : x"


def inline_min_max(source: str, exact: bool = True) -> str:
    """CasADi's fmax/fmin helpers as expressions, no libm call: ``exact`` C99's values (:data:`FMAX_EXACT`),
    else one comparison each with NaN kept (:data:`FMAX_CTRL`)."""
    hi, lo = (FMAX_EXACT, FMIN_EXACT) if exact else (FMAX_CTRL, FMIN_CTRL)
    return source.replace("return fmax(x, y);", f"return {hi};").replace("return fmin(x, y);", f"return {lo};")


def drop_null_checks(source: str) -> str:
    """``arg[i]? arg[i][j] : 0`` → ``arg[i][j]`` and ``if (res[i]!=0) res[i][j]=…`` → ``res[i][j]=…``: every
    caller here passes every input and output, and the tests (each reloading the pointer) cost a tenth of a
    step on a Cortex-M4 and 7 % of the simulation loop. Same values whenever the pointers are non-null."""
    source = re.sub(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0", r"arg[\1][\2]", source)
    return re.sub(r"if \(res\[(\d+)\]!=0\) (res\[\1\]\[\d+\]=)", r"\2", source)


def static_helpers(source: str) -> str:
    """CasADi's scalar helpers (``casadi_fmax``, ``casadi_sq``, …) as ``static inline``: nothing outside the
    file calls them, and the compiler may then inline every call and drop their external copies."""
    return re.sub(r"^casadi_real casadi_", "static inline casadi_real casadi_", source, flags=re.MULTILINE)


def lean(source: str) -> str:
    """The three value-exact rewrites together: C99 fmax/fmin inlined, no null tests, static helpers."""
    return static_helpers(drop_null_checks(inline_min_max(source, exact=True)))
