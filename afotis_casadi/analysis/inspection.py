"""Inspect a derived control law: surface, ṡ, equivalent control and law of one channel (``afotis derive``).

Laws are shown in the channel symbols of derivations/03–06 (``e, ė, f, g, q̈_d``, the gains, operator outputs and —
as named symbols ``d_<name>`` — their time derivatives), followed by what those symbols stand for in the
cascade: ``f`` and ``g`` from the plant of derivations/01, each operator's realisation and derivation rule.
"""
from __future__ import annotations

import dataclasses

import casadi as ca

from ..control.cascade import CascadeController
from ..design import render
from ..errors import ParameterError
from ..model import plant
from ..model.names import ATTITUDE, CHANNELS, LOOP_SUFFIX, POSITION
from ..model.params import PARAM_NAMES


def channel_model(channel):
    """``(f, g)`` of one channel as SX in named scalar state/parameter symbols (derivations/01)."""
    x = ca.vertcat(*[ca.SX.sym(n) for n in plant.STATE_NAMES])
    p = ca.vertcat(*[ca.SX.sym(n) for n in PARAM_NAMES])
    q = plant.unpack(p)
    if channel in POSITION:
        i = POSITION.index(channel)
        return -q[f"K{i + 1}"] / q["m"] * x[6 + i], ca.SX(1)
    j = ATTITUDE.index(channel)
    drift = plant.rotational_drift(x, p, ca.SX.sym("Omega_r"))
    return drift[j], 1 / q[("Ix", "Iy", "Iz")[j]]


def law_report(controller: CascadeController, channel: str, h: float = 1e-3) -> dict:
    """Everything ``afotis derive`` prints, as a dict of strings and numbers.

    Parameters
    ----------
    controller : CascadeController
    channel : str
        The channel shown.
    h : float
        The control period the operators are realised at (s).

    Returns
    -------
    dict
        The surface, ṡ, the equivalent control and the law (text and LaTeX), the operators and the operation
        counts.
    """
    if channel not in CHANNELS:
        raise ParameterError(f"unknown channel {channel!r} (known: {', '.join(CHANNELS)})")
    loop = "position" if channel in POSITION else "attitude"
    design = controller.position if loop == "position" else controller.attitude
    # the law the controller's set flies: a switch gain at 0 there is its feature left out (e.g. sat_E(e) = e)
    sfx = LOOP_SUFFIX[loop]
    switched_off = set(controller.switches_off())
    off = [gs.name for gs in design.gain_specs() if f"{gs.name}_{sfx}" in switched_off]
    gains = {gs.name: ca.SX(0) if gs.name in off else ca.SX.sym(gs.name) for gs in design.gain_specs()}
    law, ctx, mem, updates, _ = design.symbolic_law((channel,), gains=gains, h=h, opaque=True)
    law, exact = _exact_rules(law, ctx, mem)
    f, g = channel_model(channel)

    def both(expr):
        return {"text": render.text(expr), "latex": render.latex(expr)}

    operators = []
    for name, _sym, _deriv, value in ctx.signals:
        rule = ctx.rules.get(name)
        entry = {"symbol": name, "value_ops": ca.Function("v", [ca.vertcat(*ca.symvar(ca.SX(value)))],
                                                          [value]).n_instructions() if ca.symvar(ca.SX(value)) else 0}
        if name in exact:
            entry["derivative_exact"] = both(exact[name])
        elif rule is not None:
            entry["derivative_symbol"] = str(rule[0])
            entry["derivative_rule_ops"] = ca.Function("r", [ca.vertcat(*ca.symvar(rule[1]))],
                                                       [rule[1]]).n_instructions()
        operators.append(entry)
    builtin = [o for o in operators if "derivative_symbol" in o and o["symbol"] not in ctx.realisations]
    definition = {"text": design.surface.text(), "latex": design.surface.latex()}
    for desc, entry in zip(design.surface.operators(), builtin):
        entry["realisation"] = desc
    for entry in operators:  # operators a surface asked for with ctx.fractional
        if entry["symbol"] in ctx.realisations:
            entry["realisation"] = ctx.realisations[entry["symbol"]]
    # operation counts of the law as evaluated (operators realised, bound in the loop's 3 channels)
    full, full_ctx, *_ = design.symbolic_law(("a", "b", "c"), gains=gains, h=h)
    bound = full_ctx.bind_signals([full.u])[0]
    counts = {k: ca.Function(k, [ca.vertcat(*ca.symvar(v))], [v]).n_instructions()
              for k, v in (("s", law.s), ("sdot", law.sdot), ("u_eq", law.u_eq), ("u", law.u))}
    counts["u_realised_loop_of_3"] = ca.Function("u", [ca.vertcat(*ca.symvar(bound))], [bound]).n_instructions()
    report = {
        "controller": controller.name, "description": controller.description, "channel": channel, "loop": loop,
        "gains": [f"{gs.name}_{sfx}" for gs in design.gain_specs()], "off": [f"{n}_{sfx}" for n in off],
        "surface": both(law.s), "sdot": both(law.sdot), "dsdot_du": both(law.b), "u_eq": both(law.u_eq),
        "u": both(law.u), "f": both(f), "g": both(g), "operators": operators, "operation_counts": counts,
        "reaching_law": _both_forms(design.reaching), "definition": definition,
    }
    if design.adaptation:
        report["adaptation"] = _both_forms(design.adaptation)
    return report


def _exact_rules(law, ctx, mem):
    """``(law, {signal: ẏ})``: the law with the derivative symbol ``d_<y>`` of every signal whose derivation
    rule reads no operator memory (the exact integrator: d/dt ∫e dt = e) replaced by that rule, so the
    printed law says ``e`` where it would say ``d_int_e``."""
    state = ca.vertcat(*[ca.vec(v) for v in mem.values()]) if mem else ca.SX(0, 1)
    exact = {name: rule for name, (sym, rule) in ctx.rules.items()
             if state.numel() == 0 or not ca.depends_on(ca.SX(rule), state)}
    if not exact:
        return law, {}
    syms = [ctx.rules[n][0] for n in exact]
    vals = [ca.SX(exact[n]) for n in exact]
    sub = lambda e: ca.substitute([e], syms, vals)[0]
    return dataclasses.replace(law, **{f.name: sub(getattr(law, f.name)) for f in dataclasses.fields(law)}), exact


def _both_forms(piece):
    """``{"text", "latex"}`` of a reaching law or adaptation law (a design's own piece may offer only
    ``latex()``: then both are that)."""
    tex = piece.latex() if hasattr(piece, "latex") else str(piece)
    return {"text": piece.text() if hasattr(piece, "text") else tex, "latex": tex}


#: the report's left-hand sides, plain and LaTeX
_LHS = (("s", r"s", "surface"), ("ṡ", r"\dot s", "sdot"), ("∂ṡ/∂u", r"\partial \dot s / \partial u", "dsdot_du"),
        ("u_eq", r"u_{\mathrm{eq}}", "u_eq"), ("u", r"u", "u"))


def format_report(rep, latex=False):
    """The report as text: plain (sympy's one-line form) or, with ``latex``, every expression as inline
    LaTeX math ``$…$`` (the prose around it plain)."""
    key = "latex" if latex else "text"
    m = (lambda tex: f"${tex}$") if latex else (lambda txt: txt)
    lines = [f"{rep['controller']} — channel {rep['channel']} ({rep['loop']} loop; common gains "
             f"{', '.join(rep['gains'])})", rep["description"]]
    if rep.get("off"):
        lines.append(f"off in the set shown (0, features left out of the law): {', '.join(rep['off'])}")
    lines.append("")
    definition = rep.get("definition", {}).get(key)
    if definition:
        lines += [f"surface (as declared): {m(definition)}", ""]
    for plain, tex, k in _LHS:
        lines.append(f"${tex} = {rep[k][key]}$" if latex else f"{plain:<6} = {rep[k][key]}")
    lines += ["", f"reaching law: {m(rep['reaching_law'][key])}"]
    if "adaptation" in rep:
        lines.append(f"adaptation:   {m(rep['adaptation'][key])}")
    lines += ["", "where", f"  {m('f = ' + rep['f'][key])}", f"  {m('g = ' + rep['g'][key])}"]
    for op in rep["operators"]:
        sym = m(render.latex_name(op["symbol"])) if latex else op["symbol"]
        if "derivative_exact" in op:
            lines.append(f"  {sym}: {op.get('realisation', '')}; its derivative is "
                         f"{m(op['derivative_exact'][key])} exactly")
        elif "derivative_symbol" in op:
            dsym = m(render.latex_name(op["derivative_symbol"])) if latex else op["derivative_symbol"]
            lines.append(f"  {sym}: {op.get('realisation', '')}; {dsym} = its derivation rule (derivations/02), "
                         f"{op['derivative_rule_ops']} operations")
        else:
            lines.append(f"  {sym}: captured at the first step, constant ({op['value_ops']} operations)")
    c = rep["operation_counts"]
    lines += ["", "operation counts: " + ", ".join(f"{k} {v}" for k, v in c.items())]
    return "\n".join(lines)
