"""Readable forms of CasADi SX expressions: conversion to sympy for pretty text and LaTeX.

The SX graph is walked instruction by instruction (``Function.instruction_*``) and rebuilt in sympy, so
what is printed is exactly what is evaluated. sympy is used only here, for rendering.
"""
from __future__ import annotations

import re

import casadi as ca
import sympy as sp

_UNARY = {ca.OP_NEG: lambda a: -a, ca.OP_SQ: lambda a: a ** 2, ca.OP_SQRT: sp.sqrt, ca.OP_SIN: sp.sin,
          ca.OP_COS: sp.cos, ca.OP_TAN: sp.tan, ca.OP_EXP: sp.exp, ca.OP_LOG: sp.log, ca.OP_FABS: sp.Abs,
          ca.OP_SIGN: sp.sign, ca.OP_TANH: sp.tanh, ca.OP_ASIN: sp.asin, ca.OP_ACOS: sp.acos,
          ca.OP_ATAN: sp.atan, ca.OP_INV: lambda a: 1 / a, ca.OP_TWICE: lambda a: 2 * a,
          ca.OP_NOT: sp.Not, ca.OP_LOG1P: lambda a: sp.log(1 + a), ca.OP_EXPM1: lambda a: sp.exp(a) - 1,
          ca.OP_SINH: sp.sinh, ca.OP_COSH: sp.cosh, ca.OP_ERF: sp.erf, ca.OP_FLOOR: sp.floor,
          ca.OP_CEIL: sp.ceiling, ca.OP_ASINH: sp.asinh, ca.OP_ACOSH: sp.acosh, ca.OP_ATANH: sp.atanh}
_BINARY = {ca.OP_ADD: lambda a, b: a + b, ca.OP_SUB: lambda a, b: a - b, ca.OP_MUL: lambda a, b: a * b,
           ca.OP_DIV: lambda a, b: a / b, ca.OP_POW: lambda a, b: a ** b, ca.OP_CONSTPOW: lambda a, b: a ** b,
           ca.OP_FMIN: sp.Min, ca.OP_FMAX: sp.Max, ca.OP_ATAN2: sp.atan2,
           ca.OP_LT: lambda a, b: sp.Lt(a, b), ca.OP_LE: lambda a, b: sp.Le(a, b),
           ca.OP_EQ: lambda a, b: sp.Eq(a, b), ca.OP_NE: lambda a, b: sp.Ne(a, b),
           ca.OP_AND: sp.And, ca.OP_OR: sp.Or, ca.OP_HYPOT: lambda a, b: sp.sqrt(a ** 2 + b ** 2),
           ca.OP_IF_ELSE_ZERO: lambda c, x: sp.Piecewise((x, sp.Ne(c, 0) if not isinstance(c, sp.logic.boolalg.Boolean)
                                                          else c), (0, True)),
           ca.OP_COPYSIGN: lambda a, b: sp.Abs(a) * sp.sign(b)}

_NAMES = {"edot": r"\dot e", "qdd_d": r"\ddot q_d", "lam": r"\lambda", "lam1": r"\lambda_1", "lam2": r"\lambda_2",
          "alpha": r"\alpha", "beta": r"\beta", "gamma": r"\gamma", "gamma_a": r"\gamma_a", "eps": r"\varepsilon",
          "ks": "k_s", "khat": r"\hat k", "sigma0": r"\sigma(0)", "Dalpha_e": r"D^{\alpha} e",
          "d_Dalpha_e": r"\tfrac{d}{dt} D^{\alpha} e", "Ifrac_sig_e": r"D^{\alpha-1}\mathrm{sig}^{\gamma}(e)",
          "d_Ifrac_sig_e": r"\tfrac{d}{dt} D^{\alpha-1}\mathrm{sig}^{\gamma}(e)",
          "dead_zone": r"\varepsilon_{\mathrm{dz}}", "leakage": r"\sigma_k"}


def to_sympy(exprs, symbols=None):
    """Convert SX expressions (a list, or one) to sympy; free SX symbols become sympy symbols by name."""
    single = not isinstance(exprs, (list, tuple))
    exprs = [exprs] if single else list(exprs)
    exprs = [ca.SX(e) for e in exprs]
    syms = symbols if symbols is not None else ca.symvar(ca.vertcat(*[ca.vec(e) for e in exprs]))
    f = ca.Function("render", syms, exprs)
    names = [str(s) for s in syms]
    sp_syms = [sp.Symbol(n, real=True) for n in names]
    w = {}
    outs = [[sp.Integer(0)] * e.numel() for e in exprs]
    for k in range(f.n_instructions()):
        op, o, i = f.instruction_id(k), f.instruction_output(k), f.instruction_input(k)
        if op == ca.OP_INPUT:
            w[o[0]] = sp_syms[i[0]]  # each input is one scalar symbol
        elif op == ca.OP_CONST:
            c = f.instruction_constant(k)
            w[o[0]] = sp.Integer(int(c)) if float(c).is_integer() and abs(c) < 1e12 else sp.Float(c, 12)
        elif op == ca.OP_OUTPUT:
            outs[o[0]][o[1]] = w[i[0]]
        elif op in _UNARY:
            w[o[0]] = _UNARY[op](w[i[0]])
        elif op in _BINARY:
            w[o[0]] = _BINARY[op](w[i[0]], w[i[1]])
        elif op == ca.OP_ASSIGN:
            w[o[0]] = w[i[0]]
        else:
            w[o[0]] = sp.Function(f"op{op}")(*[w[j] for j in i if j >= 0])
    res = [o[0] if len(o) == 1 else sp.Matrix(o) for o in outs]
    return res[0] if single else res


def latex(expr):
    """LaTeX of an SX or sympy expression, with the project's symbol names (λ1, ė, k̂, …)."""
    e = to_sympy(expr) if isinstance(expr, (ca.SX, ca.DM)) else expr
    return sp.latex(e, symbol_names={s: latex_name(s.name) for s in e.free_symbols})


_GREEK = {"alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "iota", "kappa", "lambda", "mu",
          "nu", "xi", "pi", "rho", "sigma", "tau", "upsilon", "phi", "chi", "psi", "omega", "Gamma", "Delta",
          "Theta", "Lambda", "Xi", "Pi", "Sigma", "Phi", "Psi", "Omega"}


def latex_name(name: str) -> str:
    """LaTeX for a symbol name: the project's own (``lam1`` → λ₁, ``edot`` → ė, …), Greek words (``kappa``,
    ``Omega_r``), a plant parameter or constant with a trailing index (``Iy`` → I_y, ``K5`` → K_5), an Euler
    rate ``dphi`` → φ̇, a time derivative ``d_y`` → d/dt y (``d_int_e`` → d/dt ∫e dt), an integral
    ``int_e`` → ∫e dt; anything else
    upright, so no raw identifier is set in math italics."""
    if name in _NAMES:
        return _NAMES[name]
    if name.startswith("d_") and len(name) > 2:
        return r"\tfrac{d}{dt} " + latex_name(name[2:])
    if name.startswith("int_") and len(name) > 4:
        return r"\textstyle\int " + latex_name(name[4:]) + r"\,dt"
    if name in ("dphi", "dtheta", "dpsi"):
        return rf"\dot\{name[1:]}"
    if name in ("dx", "dy", "dz"):  # the plant's velocity states
        return rf"\dot {name[1]}"
    if name in _GREEK:
        return "\\" + name
    base, sep, idx = name.partition("_")
    if sep and base and idx:
        head = latex_name(base)
        head = f"{{{head}}}" if "_" in head else head  # U1_max: {U_{1}}_{max}, never a double subscript
        return f"{head}_{{{idx if len(idx) == 1 or idx.isdigit() else latex_name(idx)}}}"
    m = re.fullmatch(r"([A-Za-z])([A-Za-z0-9])", name)  # Ix, Jr, K5: one letter and its index
    if m:
        return f"{m.group(1)}_{{{m.group(2)}}}"
    if len(name) == 1:
        return name
    return r"\mathrm{" + name.replace("_", r"\_") + "}"


def text(expr):
    """Plain one-line text of an SX or sympy expression (parseable by :func:`sympy.sympify`)."""
    e = to_sympy(expr) if isinstance(expr, (ca.SX, ca.DM)) else expr
    return sp.sstr(e)
