"""Rewrites of the C that CasADi's ``CodeGenerator`` writes, shared by the compiled simulation loops
(:mod:`afotis_casadi.sim.compiled`) and the embeddable controllers (:mod:`afotis_casadi.codegen`).

Each rewrite keeps the values of CasADi's own code (whenever the stated condition holds) and removes work
the compiler cannot remove itself: a libm call for fmax/fmin, a null test of a pointer the caller always
passes, an external copy of a helper nothing outside the file calls, the 0/1 arithmetic of an SX
``if_else``, and (in single-assignment code) an order of statements that keeps more values live than the
target has registers.
"""
from __future__ import annotations

import heapq
import re

# fmax/fmin as expressions (C99: a NaN argument gives the other one), so the compiler inlines them instead of
# calling libm ~50 times a step. Equal to glibc's bit for bit but where IEEE 754 leaves the choice open
# (which zero of fmax(0, -0); which NaN of two): the compiled loops equal CasADi's VM.
#: options of a generated SX Function that :func:`scheduled` may reorder: one variable per operation, and
#: common subexpressions eliminated (identical operations on identical operands give identical values)
SINGLE_ASSIGNMENT = {"live_variables": False, "cse": True}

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


_DEF = re.compile(r"^\s+(a\d+)=(.*);$")
_STORE = re.compile(r"^\s+(?:if \(res\[(\d+)\]!=0\) )?res\[(\d+)\]\[\d+\]=(a\d+);$")
_VAR = re.compile(r"\ba\d+\b")


def _function_body(source, fname):
    """``(start, end, declarations, statements, parsed)`` of function ``fname``'s body in ``source``
    (``source[start:end]`` is the body before its ``return 0;``), parsed by :func:`_statements`."""
    head = re.search(r"static int " + fname + r"\([^)]*\) \{\n", source)
    if not head:
        raise ValueError(f"no {fname} in the source")
    end = source.index("\n  return 0;\n", head.end())
    return (head.end(), end, *_statements(source[head.end():end]))


def _statements(body):
    """``(declarations, statements, parsed)`` of a single-assignment generated function's body; ``parsed[j]`` is
    ``(defined variable or None, used variables, output index or None)``."""
    decl, stmts, parsed, defined = [], [], [], set()
    for ln in body.split("\n"):
        if not ln.strip():
            continue
        if ln.lstrip().startswith("casadi_real ") and not stmts:
            decl.append(ln)
            continue
        m = _DEF.match(ln)
        if m:
            if m.group(1) in defined:
                raise ValueError(f"{m.group(1)} is assigned twice: scheduling needs single-assignment code "
                                 "(a Function built with live_variables=False)")
            defined.add(m.group(1))
            parsed.append((m.group(1), list(dict.fromkeys(_VAR.findall(m.group(2)))), None))
        else:
            m = _STORE.match(ln)
            if not m:
                raise ValueError(f"cannot schedule the statement {ln.strip()!r}")
            parsed.append((None, [m.group(3)], int(m.group(2))))
        stmts.append(ln)
    return decl, stmts, parsed


_SELECT = re.compile(r"^\((a\d+)\?(a\d+):0\)$")
_NOT = re.compile(r"^\(!(a\d+)\)$")
_SUM = re.compile(r"^\((a\d+)\+(a\d+)\)$")
_COMPARE = re.compile(r"^\(a\d+(?:<|<=|==|!=)a\d+\)$")


def fused_selects(source: str, fname: str = "casadi_f0") -> str:
    """Each ``if_else(c, a, b)`` of a single-assignment ``fname`` as one C conditional.

    An SX ``if_else`` is written ``(c ? a : 0) + (!c ? b : 0)``: a comparison stored as 0/1, its negation,
    two selects and an add, about 18 instructions on a Cortex-M4F; ``c ? a+0 : b+0``, with the comparison
    itself as ``c`` when nothing else reads it, is about five. The ``+0`` keeps the sum's values bit for bit
    (``-0 + 0`` is ``+0``). Sites whose parts are read elsewhere are left as they are."""
    start, end, decl, stmts, parsed = _function_body(source, fname)
    rhs = {}
    for ln, (v, _, _) in zip(stmts, parsed):
        if v:
            rhs[v] = _DEF.match(ln).group(2)
    uses = {}
    for _, used, _ in parsed:
        for u in used:
            uses[u] = uses.get(u, 0) + 1
    drop, new = set(), {}
    for v, r in rhs.items():
        m = _SUM.match(r)
        if not m:
            continue
        parts = [_SELECT.match(rhs.get(x, "")) for x in m.groups()]
        if not all(parts) or any(uses[x] != 1 for x in m.groups()):
            continue
        (c1, a1), (c2, a2) = (p.groups() for p in parts)
        negates = lambda n, c: (_NOT.match(rhs.get(n, "")) or [None, None])[1] == c and uses[n] == 1
        if negates(c2, c1):
            c, a, nc, b = c1, a1, c2, a2
        elif negates(c1, c2):
            c, a, nc, b = c2, a2, c1, a1
        else:
            continue
        inline = uses[c] == 2 and _COMPARE.match(rhs.get(c, ""))
        new[v] = f"({rhs[c] if inline else c}?{a}+0:{b}+0)"
        drop.update([*m.groups(), nc] + ([c] if inline else []))
    if not new:
        return source
    out = []
    for ln, (v, _, _) in zip(stmts, parsed):
        if v in drop:
            continue
        out.append(ln.replace(f"={rhs[v]};", f"={new[v]};") if v in new else ln)
    names = [n for ln in decl for n in _VAR.findall(ln) if n not in drop]
    decl = [f"  casadi_real {', '.join(names[i:i + 12])};" for i in range(0, len(names), 12)]
    return source[:start] + "\n".join(decl + out) + source[end:]


def live_values(statements) -> list[int]:
    """The number of computed values live after each statement of a list (loads and literals, which the
    compiler reloads or rematerialises, not counted); where it passes the target's registers (32 floats on
    a Cortex-M4F), the compiler spills."""
    _, _, parsed = _statements("\n".join(statements))
    pos = {v: j for j, (v, _, _) in enumerate(parsed) if v}
    last = {}
    for j, (_, uses, _) in enumerate(parsed):
        for u in uses:
            if parsed[pos[u]][1]:
                last[u] = j
    delta = [0] * (len(parsed) + 1)
    for u, j in last.items():
        delta[pos[u]] += 1
        delta[j] -= 1
    live, out = 0, []
    for d in delta[:-1]:
        live += d
        out.append(live)
    return out


def scheduled(source: str, last_output: int | None = None, fname: str = "casadi_f0") -> str:
    """The single-assignment function ``fname`` (CasADi's first, the step) with its statements reordered
    to keep few values live.

    CasADi emits the operations in depth-first order from the outputs, so values computed for one output
    wait, live, while others are built: AFOTISMC's step keeps up to 78 values live (mean 42), against 32
    float registers on a Cortex-M4F, and the compiler spills. A greedy list scheduler picks, among the
    statements whose operands exist, the one that ends the most live ranges net of the one it starts (the
    last use of a load or literal counting twice: the compiler then need not keep it in a register or
    reload it), ties going to the statement that uses the most recently computed value (depth-first
    locality), then to CasADi's order. Loads of inputs and literals go just before their first use.
    Measured on the M4F (``bench/bench_m4f.py``), Crazyflie AFOTISMC: 2,379 → 2,165 instructions a step.
    The statements, each an operation on named operands assigned once, are only permuted, so every value
    is bit-identical.
    Stores to output ``last_output`` keep their order at the end (the controller's check, which
    :func:`afotis_casadi.codegen.accumulate_check` completes there).
    """
    start, end, decl, stmts, parsed = _function_body(source, fname)
    defs = {v: j for j, (v, _, _) in enumerate(parsed) if v}
    deps = [[defs[u] for u in uses] for _, uses, _ in parsed]
    free = {j for j, d in enumerate(deps) if parsed[j][0] and not d}  # a load or a literal
    pinned = [j for j, (_, _, o) in enumerate(parsed) if o is not None and o == last_output]
    users = [[] for _ in stmts]
    for j, d in enumerate(deps):
        for i in d:
            users[i].append(j)
    left = [len(u) for u in users]  # uses not yet scheduled
    waiting = [sum(i not in free for i in d) for d in deps]
    done = [False] * len(stmts)
    when, out, placed, heap, current = {}, [], set(), [], {}

    def push(j):  # the key only grows while j waits (an operand's last use comes nearer): a lazy max-heap
        computed = [i for i in deps[j] if i not in free]
        ends = sum(left[i] == 1 for i in computed) + 2 * sum(left[i] == 1 for i in deps[j] if i in free)
        key = (ends - bool(users[j]), max((when[i] for i in computed), default=-1), -j)
        current[j] = key
        heapq.heappush(heap, (tuple(-k for k in key), j))

    for j in range(len(stmts)):
        if waiting[j] == 0 and j not in free and j not in pinned:
            push(j)
    while heap:
        negkey, best = heapq.heappop(heap)
        if done[best] or current[best] != tuple(-k for k in negkey):
            continue
        done[best] = True
        for i in deps[best]:
            if i in free and i not in placed:
                placed.add(i)
                out.append(stmts[i])
            left[i] -= 1
            if left[i] == 1:
                u = next(u for u in users[i] if not done[u] and u != best)
                if u in current and not done[u]:
                    push(u)
        when[best] = len(out)
        out.append(stmts[best])
        for u in users[best]:
            waiting[u] -= 1
            if waiting[u] == 0 and u not in pinned:
                push(u)
    for j in pinned:
        out.extend(stmts[i] for i in deps[j] if i in free and i not in placed)
        placed.update(deps[j])
        out.append(stmts[j])
    out += [stmts[j] for j in sorted(free - placed)]  # a load nothing uses (CasADi emits none)
    if len(out) != len(stmts):
        raise ValueError("scheduling lost statements (a dependency outside the body?)")
    return source[:start] + "\n".join(decl + out) + source[end:]
