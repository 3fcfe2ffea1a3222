"""Per-rollout constants taken out of the closed-loop step.

A step ``(X, t, ref, exo, p_true, p_nom, gains) → (X⁺, Y)`` has sub-graphs that depend only on the last
three inputs (parameters and gains): Oustaloup coefficients of a tunable α, inverse inertias, the
boundary-layer switches. :func:`hoist_parameters` computes them once per rollout, as ``θ = Θ(p_true, p_nom,
gains)``, and gives the step ``θ`` as an extra input. :func:`strength_reduced` first turns every
division by such a constant, ``a / b``, into ``a · r`` with ``r = 1/b`` one of the hoisted values: a
multiplication instead of a division in every step (46 divisions a step for AFOTISMC, ~6 % of the
simulation loop), and every power ``x^y`` of a base known positive from the operations that made it (sig's
``|e| + 1e-300``) into ``exp(y log x)``, a third of libm's ``pow`` (the six powers were a quarter of the
loop). A reciprocal differs from ``a / b`` by at most one rounding, ``exp(y log x)`` from ``x^y`` by about
``|y log x|`` roundings (a few for any error a flight meets), so the hoisted step flies the same law as the
step it came from (tests: 1e-13 on random states, 1e-9 over a 2 s flight with noise and delay); the compiled
loop and CasADi's VM evaluate the very same hoisted graph, bit for bit. The generated embedded C
(:mod:`afotis_casadi.codegen`) is built from the controller's own graph, not from this one.
"""
from __future__ import annotations

import casadi as ca

#: inputs from this index on are constant over a rollout (p_true, p_nom, gains)
FIRST_CONSTANT = 4


#: unary operations whose value is >= 0 (exp: > 0) whatever their argument (NaN aside)
_NONNEGATIVE = {ca.OP_FABS, ca.OP_SQ, ca.OP_SQRT, ca.OP_EXP}


def _sign_of(op, sa, sb):
    """1 (> 0), 0 (>= 0) or None (unknown) for a binary operation of operands known that way."""
    if sa is None and sb is None:
        return None
    if op == ca.OP_ADD and sa is not None and sb is not None:
        return max(sa, sb)
    if op == ca.OP_MUL and sa is not None and sb is not None:
        return min(sa, sb)
    if op == ca.OP_FMAX:
        return max(v for v in (sa, sb) if v is not None)
    return None


def strength_reduced(f: ca.Function, first_constant: int = FIRST_CONSTANT):
    """``(inputs, outputs, r, r_of)``: ``f``'s graph rebuilt on fresh ``inputs`` with every ``a / b`` whose
    divisor depends only on inputs ``first_constant…`` and constants (and whose dividend does not) written
    ``a · r_j``, and every ``x^y`` of a known-positive, non-constant ``x`` written ``exp(y log x)``; ``r``
    are new symbols, one per distinct divisor, and ``r_of`` their values ``1 / b`` in the
    constant inputs. A function that is not an SX graph comes back unchanged (``r`` empty)."""
    ins = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    if not f.is_a("SXFunction"):
        return ins, f.call(ins), [], []
    nz = [ca.vertsplit(ca.vec(s)) if s.nnz() else [] for s in ins]
    outs = [[ca.SX(0)] * f.nnz_out(j) for j in range(f.n_out())]
    w, fixed, recip = {}, {}, {}
    sign = {}  # 1: known > 0, 0: known >= 0 (from the operations that made the value), absent: unknown
    for k in range(f.n_instructions()):
        op, i, o = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            w[o[0]], fixed[o[0]] = nz[i[0]][i[1]], i[0] >= first_constant
        elif op == ca.OP_OUTPUT:
            outs[o[0]][o[1]] = w[i[0]]
        elif op == ca.OP_CONST:
            c = f.instruction_constant(k)
            w[o[0]], fixed[o[0]] = ca.SX(c), True
            if c >= 0:
                sign[o[0]] = int(c > 0)
        elif len(i) == 1:
            w[o[0]], fixed[o[0]] = ca.SX.unary(op, w[i[0]]), fixed[i[0]]
            if op in _NONNEGATIVE:
                sign[o[0]] = 1 if op == ca.OP_EXP else 0
        elif len(i) == 2:
            a, b = w[i[0]], w[i[1]]
            sa, sb = sign.get(i[0]), sign.get(i[1])
            if op == ca.OP_DIV and fixed[i[1]] and not fixed[i[0]]:
                # a fresh symbol: CasADi would fold a * (1/b) straight back into a / b
                r = recip.setdefault(b.element_hash(), (ca.SX.sym(f"r{len(recip)}"), 1 / b))[0]
                w[o[0]] = a * r
            elif op == ca.OP_POW and sa == 1 and not fixed[i[0]]:
                # x^y of an x > 0 (sig's |e| + 1e-300): exp(y log x), a third of libm's pow
                w[o[0]] = ca.exp(b * ca.log(a))
            else:
                w[o[0]] = ca.SX.binary(op, a, b)
            fixed[o[0]] = fixed[i[0]] and fixed[i[1]]
            s_out = _sign_of(op, sa, sb)
            if s_out is not None:
                sign[o[0]] = s_out
        else:  # an operation of another arity (an embedded call): leave the graph as it is
            return ins, f.call(ins), [], []
    outputs = []
    for j, vals in enumerate(outs):
        sp = f.sparsity_out(j)
        outputs.append(ca.SX(sp, ca.vertcat(*vals)) if vals else ca.SX(sp))
    return ins, outputs, [s for s, _ in recip.values()], [v for _, v in recip.values()]


def hoist_parameters(step: ca.Function):
    """Split ``step(X, t, ref, exo, p_true, p_nom, gains)`` into ``step_h(…, θ)`` and
    ``θ = Θ(p_true, p_nom, gains)``: CasADi's ``extract_parametric`` takes the sub-graphs that depend only
    on parameters and gains out of the step, and the reciprocals of :func:`strength_reduced` join them,
    so each is computed once per rollout instead of once per step."""
    ins, outs, r, r_of = strength_reduced(step)
    par = ca.vertcat(*ins[FIRST_CONSTANT:])
    outs_h, syms, parametric = ca.extract_parametric(outs, par)
    theta = ca.vertcat(*syms, *r)
    theta_expr = ca.vertcat(*parametric, *r_of)
    if theta.numel() == 0:
        theta, theta_expr = ca.SX(0, 1), ca.SX(0, 1)
    step_h = ca.Function("closed_loop_step_hoisted", ins + [theta], outs_h, step.name_in() + ["theta"],
                         step.name_out())
    theta_fn = ca.Function("theta", ins[FIRST_CONSTANT:], [theta_expr], step.name_in()[FIRST_CONSTANT:],
                           ["theta"])
    return step_h, theta_fn
