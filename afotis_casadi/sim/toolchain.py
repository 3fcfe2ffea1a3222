"""The C toolchain behind the compiled loops: the compiler, the flags that keep its numbers CasADi's, the
identity a cache keys on, and checks of what it emitted.

A compiled loop must give the numbers of CasADi's VM bit for bit: the VM evaluates one IEEE operation at a
time, so the C may neither fuse a multiply with an add (one rounding instead of two) nor reorder a sum.
:data:`VALUE_SAFE` forbids both in the compiler's semantics; :func:`target_flags` adds, per instruction set,
what removes the fused instructions from the set the compiler may choose from, because a semantic flag is
only as good as every optimisation pass that honours it (GCC 12's SLP vectoriser forms ``vfmsubadd`` from a
multiply and an add/sub pair despite ``-ffp-contract=off`` wherever AVX-512F is enabled: ``-mno-fma`` does
not remove it, since GCC's FMA patterns accept AVX-512F as their provider). docs/decisions.md says why each
flag is there; the tests compile for x86-64-v4, Zen 4 and Sapphire Rapids and for aarch64 and inspect the
code with :func:`fused_instructions` and :func:`value_changing_semantics`.
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
from collections.abc import Sequence

#: flags that keep every operation one IEEE operation: no contraction into FMA (``-ffp-contract=off``; ISO C
#: modes default to it in GCC, GNU C and Clang do not), no errno (``sqrt`` is then one correctly rounded
#: instruction, as the VM's), CasADi's exported helpers inlined rather than called through the PLT. No
#: ``-ffast-math`` or ``-fassociative-math``: sums are never reordered.
VALUE_SAFE = ("-fno-math-errno", "-fno-semantic-interposition", "-ffp-contract=off")

#: per instruction-set family, the flags that leave the compiler no fused multiply-add to emit:
#: ``-mno-fma`` (VEX FMA3, Haswell and Zen on), ``-mno-fma4`` (AMD's FMA4, Bulldozer), ``-mno-avx512f`` (the
#: EVEX FMAs come with AVX-512F and every AVX-512 subset depends on it; Clang ties AVX-512F to FMA already).
#: aarch64 and 32-bit Arm have FMA in the base ISA and no flag removes it: ``-ffp-contract=off`` alone holds
#: there (checked by inspection for the targets in the tests).
NO_FUSED_ISA = {"x86": ("-mno-fma", "-mno-fma4", "-mno-avx512f")}

#: what a fused multiply-add looks like in each family's assembly (AT&T x86 from ``-S``; aarch64's scalar,
#: vector and complex forms; Arm's VFPv4 ``vfma``/``vfms``/``vfnma``/``vfnms`` — ``vmla``, which rounds
#: twice, is not fused)
FUSED = {"x86": re.compile(r"\bvfn?m(?:add|sub)\w*"),
         "aarch64": re.compile(r"\b(?:fn?madd|fn?msub|fml[as]|fcmla)\b"),
         "arm": re.compile(r"\bvfn?m[as]\b")}

#: GCC options whose being on lets the compiler change a value (reported by ``-Q --help=optimizers``)
_GCC_UNSAFE = ("-fassociative-math", "-freciprocal-math", "-funsafe-math-optimizations", "-ffinite-math-only")
#: LLVM fast-math flags on an instruction, and the intrinsic contraction produces (an explicit ``fma()`` in
#: the source is ``llvm.fma``: one exactly specified IEEE operation, the same on every target, so not flagged)
_LLVM_FAST = re.compile(r"\b(?:fadd|fsub|fmul|fdiv|frem|fneg|fcmp|call|select|phi)\s+((?:(?:fast|reassoc|contract|nnan|"
                        r"ninf|nsz|arcp|afn)\s+)+)")
_LLVM_FMA = re.compile(r"@llvm\.fmuladd\.")

#: preprocessor definitions that turn the source's explicit ``fma``/``fmaf`` into calls the compiler does not
#: know, for :func:`fused_instructions` (inspection only: such an object file does not link)
OPAQUE_FMA = ("-Dfma=afotis_explicit_fma", "-Dfmaf=afotis_explicit_fmaf")

_CACHE: dict = {}


def compiler() -> str | None:
    """The C compiler used (``$CC``, else ``cc`` or ``gcc`` on PATH), or ``None``."""
    for cand in (os.environ.get("CC"), "cc", "gcc"):
        if cand and shutil.which(cand):
            return cand
    return None


def _argv(cc: str | Sequence[str]) -> list[str]:
    return [cc] if isinstance(cc, str) else list(cc)


def _run(cmd, timeout=30):
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
        return p.returncode, p.stdout + p.stderr
    except (OSError, subprocess.SubprocessError):
        return 1, ""


def _memo(key, fn):
    if key not in _CACHE:
        _CACHE[key] = fn()
    return _CACHE[key]


def accepts(cc: str | Sequence[str], flags: Sequence[str]) -> bool:
    """Whether the compiler takes ``flags`` (preprocessing an empty file with them succeeds, warnings as
    errors so that an ignored option counts as refused)."""
    cmd = [*_argv(cc), *flags, "-Werror", "-E", "-x", "c", os.devnull]
    return _memo(("accepts", *cmd), lambda: _run(cmd)[0] == 0)


def machine(cc: str | Sequence[str]) -> str:
    """The compiler's target triple (``-dumpmachine``), e.g. ``x86_64-linux-gnu``; ``""`` if it does not say."""
    cmd = [*_argv(cc), "-dumpmachine"]
    return _memo(("machine", *cmd), lambda: (_run(cmd)[1].strip().splitlines() or [""])[0])


def family(triple: str) -> str:
    """``x86``, ``aarch64``, ``arm`` or the triple's first field: the instruction-set family."""
    head = triple.split("-")[0]
    if head in ("x86_64", "amd64") or re.fullmatch(r"i[3-6]86", head):
        return "x86"
    if head in ("aarch64", "arm64"):
        return "aarch64"
    if head.startswith(("arm", "thumb")):
        return "arm"
    return head


def target_flags(cc: str | Sequence[str], march: str | None = "native") -> tuple[str, ...]:
    """The instruction-set flags for ``march`` (``native``: this machine's) that keep the numbers.

    ``-march=MARCH`` followed by :data:`NO_FUSED_ISA` for the compiler's family, where the compiler takes them
    all. If it takes ``-march`` but not the restrictions, the baseline of the family is used instead (plain
    x86-64 has no FMA); a compiler that takes no ``-march`` gets none. ``march=None`` means the baseline.
    """
    if march is None:
        return ()
    fam = family(machine(cc))
    arch = (f"-march={march}",)
    if not accepts(cc, arch):
        return ()
    restrict = NO_FUSED_ISA.get(fam, ())
    full = (*arch, *restrict)
    if restrict and not accepts(cc, full):
        return ()
    return full


def _cc1_line(cc, flags):
    """The compiler proper's command line for ``flags`` (GCC's ``cc1``, Clang's ``-cc1``), split."""
    code, out = _run([*_argv(cc), *flags, "-E", "-v", "-x", "c", os.devnull])
    if code:
        return None
    for ln in out.splitlines():
        if re.search(r"(?:^|[\s/\"])cc1(?:\s|\"|$)|\s-cc1\s", ln):
            return shlex.split(ln)
    return None


#: tokens of the compiler proper's line that name where it ran, not what it emits (followed by a value)
_WHERE = {"-dumpbase", "-main-file-name", "-dumpdir", "-auxbase", "-o"}


def identity(cc: str | Sequence[str], flags: Sequence[str]) -> str:
    """What decides the emitted code besides the source: the compiler's path and version, its target triple,
    and its compiler proper's expanded command line for ``flags`` (``-march=native`` spelt out as the CPU and
    every feature it turns on, with paths of the working folder and of the input left out). A cache keyed on
    it never hands one machine's library to another."""
    argv = _argv(cc)

    def compute():
        version = _run([*argv, "--version"])[1].splitlines()
        line = _cc1_line(argv, flags) or []
        cwd = os.getcwd()
        kept, skip = [], False
        for tok in line[1:]:
            if skip:
                skip = False
                continue
            if tok in _WHERE:
                skip = True
                continue
            if tok == os.devnull or (cwd != "/" and cwd in tok) or tok.startswith(("-fdebug-compilation-dir",
                                                                                   "-fcoverage-compilation-dir")):
                continue
            kept.append(tok)
        return " | ".join([f"{shutil.which(argv[0]) or argv[0]} {' '.join(argv[1:])}".strip(),
                           version[0] if version else "", machine(argv), " ".join(kept)])

    return _memo(("identity", *argv, "\0", *flags, os.getcwd()), compute)


def fused_instructions(assembly: str, triple: str) -> list[str]:
    """The fused multiply-add instructions in ``assembly`` (the compiler's ``-S`` output for ``triple``), each
    with its line; ``[]`` if none. Raises ``ValueError`` for a family it cannot read.

    An explicit ``fma()``/``fmaf()`` of the source compiles to the same instruction where the target has one
    (the float controller's range reductions use it: one exactly specified operation, the same everywhere);
    to see only what the compiler fused by itself, compile with :data:`OPAQUE_FMA`, which makes each explicit
    call an ordinary external one."""
    fam = family(triple)
    if fam not in FUSED:
        raise ValueError(f"no fused-instruction pattern for {triple!r} (known: {', '.join(FUSED)})")
    return [ln.strip() for ln in assembly.splitlines() if FUSED[fam].search(ln.split("#")[0].split("//")[0])]


def value_changing_semantics(cc: str | Sequence[str], flags: Sequence[str], source_file=None) -> list[str]:
    """What the compiler is allowed to do with ``flags`` that changes a value, beyond one IEEE operation at a
    time; ``[]`` if nothing.

    GCC: the value-changing optimisations it reports on (``-Q --help=optimizers``: reassociation, reciprocals,
    unsafe maths, finite maths) and ``-ffp-contract`` other than ``off``. Clang (``source_file`` given): the
    fast-math flags (``reassoc``, ``contract``, ...) on the floating-point instructions of the file's LLVM IR
    and any fused multiply-add intrinsic in it.
    """
    argv = _argv(cc)
    _, version = _run([*argv, "--version"])
    if "clang" in version.lower():
        if source_file is None:
            raise ValueError("a Clang check reads the LLVM IR of a source file: pass source_file")
        code, ir = _run([*argv, *flags, "-S", "-emit-llvm", "-o", "-", str(source_file)], timeout=300)
        if code:
            raise RuntimeError(f"{' '.join(argv)} could not emit LLVM IR: {ir[-500:]}")
        found = sorted({" ".join(m.group(1).split()) for m in _LLVM_FAST.finditer(ir)})
        return [f"fast-math flags: {f}" for f in found] + (["llvm.fmuladd (contraction)"] if _LLVM_FMA.search(ir)
                                                           else [])
    code, out = _run([*argv, *flags, "-Q", "--help=optimizers"])
    if code:
        raise RuntimeError(f"{' '.join(argv)} -Q --help=optimizers failed: {out[-500:]}")
    bad = []
    for ln in out.splitlines():
        parts = ln.split()
        if len(parts) >= 2 and parts[0] in _GCC_UNSAFE and parts[-1] == "[enabled]":
            bad.append(parts[0])
        if parts and parts[0].startswith("-ffp-contract=") and parts[-1] != "off":
            bad.append(f"-ffp-contract={parts[-1]}")
    return bad
