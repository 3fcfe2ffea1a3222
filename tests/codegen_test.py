"""Generated C controllers: strict builds, no heap, sanitizers, bit-identical closed loop, float, bad input."""
import json
import shutil
import subprocess

import numpy as np
import pytest

from afotis_casadi import codegen
from afotis_casadi.cli import main
from afotis_casadi.codegen import sil
from afotis_casadi.control import controllers
from afotis_casadi.errors import ParameterError
from afotis_casadi.model import references, scenarios
from afotis_casadi.model.params import NOMINAL
from afotis_casadi.sim import simulate

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                                reason="needs gcc and make")
NAMES = ["smc", "fogsmc", "fotismc", "afotismc"]
STRICT = "-std=c99 -O2 -Wall -Wextra -Werror -pedantic"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("cg")
    out = {}
    for name in NAMES:
        for real in ("double", "float"):
            folder = codegen.generate(controllers.get(name), root / f"{name}_{real}", real=real)
            flags = STRICT + (" -Wdouble-promotion -Wfloat-conversion" if real == "float" else "")
            codegen.build(folder, "all", cflags=flags)  # the demo and the static library, strict flags
            codegen.build(folder, "shared", cflags=flags)
            out[(name, real)] = folder
    return out


@pytest.fixture(scope="module")
def s1():
    return references.r155(), scenarios.get("S1").with_seed(1)


def test_strict_builds_and_no_heap(built):
    for (name, real), folder in built.items():
        assert (folder / "afotis_demo").exists() and (folder / "libafotis_ctrl.a").exists()
        syms = subprocess.run(["nm", "-u", str(folder / "libafotis_ctrl.a")], capture_output=True, text=True).stdout
        undefined = {line.split()[-1] for line in syms.splitlines() if line.strip() and not line.endswith(":")}
        assert not undefined & {"malloc", "calloc", "realloc", "free"}, (name, real, undefined)
        if real == "float":  # float math only
            assert not undefined & {"sin", "cos", "sqrt", "exp", "tanh", "atan2", "asin", "pow", "fabs"}, undefined


@pytest.mark.parametrize("name", ["smc", "afotismc"])
@pytest.mark.parametrize("real", ["double", "float"])
def test_fuzz_under_address_and_ub_sanitizers(built, name, real):
    folder = built[(name, real)]
    codegen.build(folder, "fuzz")
    p = subprocess.run([str(folder / "afotis_fuzz"), "100000", "7"], capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    steps, rejected = (int(w) for w in p.stdout.split()[0:3:2])
    assert steps == 100000 and 0 < rejected < steps  # both paths exercised
    assert "runtime error" not in p.stderr and "AddressSanitizer" not in p.stderr


@pytest.mark.parametrize("real", ["double", "float"])
def test_nonfinite_inputs_are_rejected_under_fast_math(tmp_path, real):
    """-ffast-math lets the compiler assume no NaN/Inf, deleting `v != v` tests: the checks work on bit
    patterns instead, so the fuzz driver (NaN, ±Inf, huge inputs) still sees only finite, bounded commands."""
    folder = codegen.generate(controllers.get("afotismc"), tmp_path / "c", real=real)
    flags = STRICT + " -ffast-math" + (" -Wdouble-promotion -Wfloat-conversion" if real == "float" else "")
    codegen.build(folder, "fuzz", cflags=flags)
    p = subprocess.run([str(folder / "afotis_fuzz"), "50000", "3"], capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    steps, rejected = (int(w) for w in p.stdout.split()[0:3:2])
    assert steps == 50000 and rejected > 0.05 * steps  # ~10 % of steps carry a NaN, ±Inf or > 1e6 input


@pytest.mark.parametrize("name", NAMES)
def test_double_closed_loop_is_bit_identical(built, s1, name):
    ref, dist = s1
    c = controllers.get(name)
    fc = sil.closed_loop(codegen.CompiledController(built[(name, "double")]), ref, dist)
    Uc, stc = fc.inputs, fc.status
    fp = sil.closed_loop(codegen.CasadiController(c), ref, dist)
    Up, stp = fp.inputs, fp.status
    assert Uc.shape == (155000, 4) and not stc.any() and not stp.any()
    assert np.max(np.abs(Uc - Up)) <= 1e-9
    # and the simulator's own controller (gains as graph inputs, constants not folded) gives the same
    # commands on the same states to rounding level
    sim = simulate.Simulator(c, ref)
    cc = codegen.CompiledController(built[(name, "double")])
    r = sim.run(disturbances=dist)
    U_replay, bad = cc.run(r.x, sim.reference_samples(r.t.size))
    assert bad == 0 and np.max(np.abs(U_replay - r.U)) <= 1e-9


def _iae(t, X, ref):
    r, _, _ = ref.evaluate(t)
    e = np.column_stack([X[:, :3] - r[:, :3], X[:, 5] - r[:, 3]])
    return np.abs(e).sum(0) * (t[1] - t[0])


@pytest.mark.parametrize("name", NAMES)
def test_float_closed_loop_is_stable_and_close(built, s1, name):
    ref, dist = s1
    ff = sil.closed_loop(codegen.CompiledController(built[(name, "float")]), ref, dist)
    t, Xf, st = ff.t, ff.states, ff.status
    Xd = sil.closed_loop(codegen.CasadiController(controllers.get(name)), ref, dist).states
    assert not st.any() and np.all(np.isfinite(Xf)) and np.abs(Xf[:, 3:5]).max() < 0.6
    rel = np.abs(_iae(t, Xf, ref) / _iae(t, Xd, ref) - 1)
    if name != "smc":
        assert np.all(rel <= 0.01), rel
    else:
        # The sign law's IAE is not defined to 1 % even in double: moving x(0) by 1e-9 or 1e-6 m changes its x
        # IAE by up to ~300 % (its switching sequence is decided by s near 0; S1 SMC is chaotic in x, y); how
        # much depends on the gains (the shipped set gives a few to ten per cent).
        # Float32 must stay within that noise floor, measured here in the same run over a family of offsets,
        # and within 1 % where the floor is below it (z, ψ).
        sim = simulate.Simulator(controllers.get(name), ref, jit=True)
        base = sim.run(disturbances=dist)
        devs = []
        for i in (0, 1):  # float rounding perturbs every axis, every step: offsets of x(0) and y(0)
            for d in (1e-12, 1e-9, -1e-9, 1e-6, -1e-6):
                x0 = ref.x0.copy()
                x0[i] += d
                moved = sim.run(disturbances=dist, x0=x0)
                devs.append(np.abs(_iae(moved.t, moved.x, ref) / _iae(base.t, base.x, ref) - 1))
        # and the gains rounded to float32, what the float build bakes in
        g32 = {k: float(np.float32(v)) for k, v in controllers.get(name).gains().items()}
        moved = sim.run(disturbances=dist, gains=g32)
        devs.append(np.abs(_iae(moved.t, moved.x, ref) / _iae(base.t, base.x, ref) - 1))
        floor = np.max(devs, axis=0)
        # (11 perturbations sample the floor; float's own deviation has measured up to 2.1× their largest, y
        # with the yaw shaper on, 1.2× before it)
        assert floor.max() > 0.01 and np.all(rel <= np.maximum(2.5 * floor, 0.01)), (rel, floor)


def test_bad_input_returns_safe_command_and_keeps_memory(built):
    cc = codegen.CompiledController(built[("afotismc", "float")])
    ref = np.zeros(12)
    ref[2] = 1.0
    state = np.zeros(12)
    for _ in range(50):
        U, st = cc.step(state, ref)
        assert st == 0
    mem = cc.memory
    safe = [NOMINAL.m * NOMINAL.g, 0, 0, 0]
    for bad_state, bad_ref, code in [(np.r_[np.nan, np.zeros(11)], ref, 1), (np.r_[np.zeros(5), np.inf, np.zeros(6)], ref, 1),
                                     (state, np.r_[ref[:3], -np.inf, ref[4:]], 2), (np.full(12, 1e7), ref, 1)]:
        U, st = cc.step(bad_state, bad_ref)
        assert st == code and np.allclose(U, safe, rtol=1e-6)
        assert np.array_equal(cc.memory, mem)  # memory untouched
    U, st = cc.step(state, ref)
    assert st == 0 and np.all(np.isfinite(U))


def test_demo_main_reproduces_python(built, tmp_path):
    c = controllers.get("fotismc")
    sim = simulate.Simulator(c, references.l80())
    r = sim.run(duration=2.0)
    rows = np.column_stack([r.x, sim.reference_samples(r.t.size)])
    np.savetxt(tmp_path / "in.csv", rows, delimiter=",", header=",".join(f"c{i}" for i in range(24)), comments="")
    p = subprocess.run([str(built[("fotismc", "double")] / "afotis_demo"), str(tmp_path / "in.csv"),
                        str(tmp_path / "out.csv")], capture_output=True, text=True)
    assert p.returncode == 0 and "2000 steps, 0 rejected" in p.stderr
    out = np.loadtxt(tmp_path / "out.csv", delimiter=",", skiprows=1)
    # the demo runs the generated controller (gains folded in as constants), the simulator its own loop graph
    # (gains hoisted): the same law, rounded differently, and sig^γ's slope |e|^(γ−1) near e = 0 amplifies
    # the rounding (measured 2.2e-12 N·m on U4 with the tuned FOTISMC, λ1_att = 155): so rounding level
    # relative to each input's limit, not bit-identity (that holds against the controller's own graph)
    assert np.max(np.abs(out[:, :4] - r.U) / NOMINAL.u_max()) < 1e-9 and not out[:, 4].any()


def test_demo_csv_reader_is_strict_and_names_the_line(built, tmp_path):
    """The demo reads exactly 24 numbers a line (spaces and tabs allowed around them, a header first, blank
    lines skipped); anything else stops it with file:line and what is wrong, and no output file is left."""
    demo = str(built[("fotismc", "double")] / "afotis_demo")
    row = ",".join(["0.5"] * 24)
    cases = {
        "header and padding": (f"x,y,z\n  {row}\n\t{row} \n\n{row}\n", None),
        "25 numbers": (f"{row}\n{row},1\n", ":2: more than 24 numbers"),
        "23 numbers": (f"{row}\n{','.join(['1'] * 23)}\n", ":2: 23 numbers, expected 24"),
        "junk inside": (f"{row}\n{row}\n1,2,x,4\n", ":3: not a comma-separated list of numbers near 'x,4"),
        "a second header": (f"a,b\n{row}\nc,d\n", ":3: not a comma-separated list of numbers near 'c,d"),
        "overlong line": (f"{row}\n{'1,' * 3000}1\n", ":2: line longer than 4095 characters"),
    }
    for name, (text, err) in cases.items():
        (tmp_path / "in.csv").write_text(text)
        out = tmp_path / "out.csv"
        p = subprocess.run([demo, str(tmp_path / "in.csv"), str(out)], capture_output=True, text=True)
        if err is None:
            assert p.returncode == 0 and "3 steps, 0 rejected" in p.stderr, (name, p.stderr)
            assert len(out.read_text().splitlines()) == 4
            out.unlink()
        else:
            assert p.returncode == 2 and err in p.stderr and len(p.stderr.splitlines()) == 1, (name, p.stderr)
            assert p.stderr.startswith(str(tmp_path / "in.csv") + ":")
        assert sorted(f.name for f in tmp_path.iterdir()) == ["in.csv"], name  # no output, no .part


def test_float_rewrite_leaves_no_double_literals(built):
    text = (built[("afotismc", "float")] / "afotis_ctrl_casadi.c").read_text()
    import re
    assert "#define casadi_real float" in text
    literals = re.findall(r"(?<![\w.])\d+\.\d*(?:[eE][-+]?\d+)?[fF]?(?![\w.])", text)
    assert literals and all(lit.endswith("f") for lit in literals)
    assert not re.search(r"\b(sin|cos|sqrt|tanh|exp|atan2|asin)\(", text)


def test_literals_are_the_shortest_that_round_trip(built):
    """Every constant of the generated step is written as the shortest decimal that reads back as the same
    value in its real type (float32's shortest for float), and the double ones are the graph's doubles."""
    import re
    for real in ("double", "float"):
        text = (built[("afotismc", real)] / "afotis_ctrl_casadi.c").read_text()
        lits = re.findall(r"^\s+a\d+=(-?[0-9][0-9.e+-]*)(f?);$", text, re.M)
        assert len(lits) > 50
        for lit, suffix in lits:
            assert (suffix == "f") == (real == "float"), lit
            v = float(lit)
            short = str(np.float32(v)) if real == "float" else repr(v)
            assert lit in (short, short + ".0") or lit == short.replace(".0e", "e"), (lit, short)


def test_metadata_describes_the_controller(built):
    meta = json.loads((built[("afotismc", "double")] / "controller.json").read_text())
    assert meta["controller"] == "afotismc" and meta["h"] == 1e-3
    assert meta["memory_layout"] == [list(e) for e in controllers.get("afotismc").memory_layout()]
    assert len(meta["initial_memory"]) == sum(s for _, s in meta["memory_layout"]) and meta["prefix"] == "afotis_"
    assert meta["gains"] == controllers.get("afotismc").gains()
    assert meta["moments"] == "euler"  # the paper's vehicle: derivations/01 torques, as its plant takes them


def test_unknown_moments_are_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ParameterError, match="moments must be 'euler' .* got 'world'"):
        codegen.generate(controllers.get("smc"), tmp_path / "o", moments="world")
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.partial").exists()


@pytest.mark.parametrize("args, needle", [
    (["--controller", "afotismc", "--real", "half"], "--real must be double or float, got 'half'"),
    (["--controller", "afotismc", "--gain", "gamma_pos=1.5"], "gamma_pos = 1.5 is outside its domain (0, 1)"),
    (["--controller", "nope"], "unknown controller 'nope'"),
    (["--controller", "smc", "--h", "0"], "step size h must be a finite number > 0"),
    (["--controller", "smc", "--h=-1e-3", "--real", "float"], "step size h must be a finite number > 0"),
    (["--controller", "smc", "--h", "1e-60", "--real", "float"], "h = 1e-60 s is below 1e-06 s"),
    (["--controller", "smc", "--prefix", "2fast"], "--prefix must be a C identifier"),
    (["--controller", "smc", "--prefix", "a-b_"], "got 'a-b_'"),
    (["--controller", "smc", "--prefix", "_Quad"], "not reserved"),
    (["--controller", "smc", "--prefix", ""], "--prefix must be a C identifier"),
])
def test_codegen_cli_bad_input(tmp_path, capsys, args, needle):
    code = main(["codegen", *args, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.partial").exists()


def test_codegen_cli_refuses_non_empty_folder(tmp_path, capsys):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "keep.txt").write_text("x")
    assert main(["codegen", "--controller", "smc", "--out", str(tmp_path / "o")]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert (tmp_path / "o" / "keep.txt").read_text() == "x"


LINK_MAIN = r"""
#include <stdio.h>
#include "smc_ctrl.h"
#include "afo_ctrl.h"
static smc_ctrl_t a;
static afo_ctrl_t b;
int main(void) {
    double v[24];
    smc_ctrl_init(&a);
    afo_ctrl_init(&b);
    while (1) {
        int i, sa, sb;
        double Ua[4], Ub[4];
        for (i = 0; i < 24; ++i) if (scanf("%lf", v + i) != 1) return 0;
        sa = smc_ctrl_step(&a, v, v + 12, Ua);
        sb = afo_ctrl_step(&b, v, v + 12, Ub);
        printf("%d %d", sa, sb);
        for (i = 0; i < 4; ++i) printf(" %.17g", Ua[i]);
        for (i = 0; i < 4; ++i) printf(" %.17g", Ub[i]);
        printf("\n");
    }
}
"""


def test_two_prefixed_controllers_link_into_one_program(tmp_path):
    """--prefix: smc and afotismc generated with different prefixes compile and link into one program with
    -Wl,--no-allow-shlib-undefined and no multiple definitions, and each gives its Python twin's commands bit
    for bit over a short flight's states."""
    folders = {}
    for name, pre in (("smc", "smc_"), ("afotismc", "afo_")):
        folders[pre] = codegen.generate(controllers.get(name), tmp_path / name, prefix=pre)
        text = (folders[pre] / f"{pre}ctrl.h").read_text()
        assert "afotis_" not in text.replace("afotis-casadi", "") and "AFOTIS_" not in text
    (tmp_path / "main.c").write_text(LINK_MAIN)
    srcs = [str(folders[p] / f"{p}{f}.c") for p in folders for f in ("ctrl", "ctrl_casadi")]
    exe = tmp_path / "both"
    cmd = ["gcc", *STRICT.split(), "-I", str(folders["smc_"]), "-I", str(folders["afo_"]), "-o", str(exe),
           str(tmp_path / "main.c"), *srcs, "-lm"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    ref = references.r155()
    sim = simulate.Simulator(controllers.get("afotismc"), ref)
    r = sim.run(duration=0.5, disturbances=scenarios.get("S1").with_seed(0))
    rows = np.column_stack([r.x, sim.reference_samples(r.t.size)])
    text = "\n".join(" ".join(repr(float(v)) for v in row) for row in rows) + "\n"
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True).stdout.split("\n")
    twins = [codegen.CasadiController(controllers.get("smc")), codegen.CasadiController(controllers.get("afotismc"))]
    for row, line in zip(rows, out):
        vals = line.split()
        for j, twin in enumerate(twins):
            U, st = twin.step(row[:12], row[12:])
            assert int(vals[j]) == st
            assert [float(v) for v in vals[2 + 4 * j:6 + 4 * j]] == U.tolist()
    assert len([ln for ln in out if ln]) == rows.shape[0]


COUNTER_MAIN = r"""
#include <stdio.h>
#include <stdint.h>
#include "afotis_ctrl.h"
static afotis_ctrl_t c;
int main(void) {
    afotis_real x[12] = {0}, r[12] = {0}, U[4];
    int i;
    x[2] = r[2] = (afotis_real)1;
    afotis_ctrl_init(&c);
    afotis_ctrl_set_steps(&c, 0xFFFFFFFFu, 0xFFFFFFFEu);  /* two steps before 2^64 */
    for (i = 0; i < 4; ++i) {
        int st = afotis_ctrl_step(&c, x, r, U);
        printf("%d %u %u %.9g\n", st, (unsigned)c.k_hi, (unsigned)c.k_lo, (double)afotis_ctrl_time(&c));
    }
    afotis_ctrl_set_steps(&c, 0u, 0xFFFFFFFFu);             /* the low word's wrap */
    afotis_ctrl_step(&c, x, r, U);
    printf("%u %u %.17g\n", (unsigned)c.k_hi, (unsigned)c.k_lo, (double)afotis_ctrl_time(&c));
    afotis_ctrl_set_steps(&c, 0u, 16777216u);               /* 2^24: where a float counter froze */
    {
        double t0 = (double)afotis_ctrl_time(&c);
        for (i = 0; i < 1000; ++i) afotis_ctrl_step(&c, x, r, U);
        printf("%.9g %.9g\n", t0, (double)afotis_ctrl_time(&c));
    }
    return 0;
}
"""


@pytest.mark.parametrize("real", ["double", "float"])
def test_step_counter_never_freezes_and_wraps_safely(tmp_path, real):
    """The integer step counter (two uint32 words) carries into its high word, wraps at 2^64 without
    undefined behaviour (UBSan), and time keeps growing past 2^24 steps, where the old float counter froze;
    FOGSMC, whose surface uses t, gives its twin's commands bit for bit at k = 2^40 + 5 (double)."""
    folder = codegen.generate(controllers.get("fogsmc"), tmp_path / "c", real=real)
    (folder / "counter.c").write_text(COUNTER_MAIN)
    exe = folder / "counter"
    p = subprocess.run(["gcc", *STRICT.split(), "-fsanitize=undefined", "-fno-sanitize-recover=all", "-o",
                        str(exe), str(folder / "counter.c"), str(folder / "afotis_ctrl.c"),
                        str(folder / "afotis_ctrl_casadi.c"), "-lm"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    p = subprocess.run([str(exe)], capture_output=True, text=True)
    assert p.returncode == 0 and "runtime error" not in p.stderr, p.stderr
    lines = p.stdout.splitlines()
    words = [ln.split() for ln in lines[:4]]
    assert [w[:3] for w in words] == [["0", "4294967295", "4294967295"], ["0", "0", "0"], ["0", "0", "1"],
                                      ["0", "0", "2"]]
    assert float(words[0][3]) == pytest.approx(2.0 ** 64 * 1e-3, rel=1e-6) and float(words[2][3]) == pytest.approx(1e-3)
    hi, lo, t = lines[4].split()
    assert (hi, lo) == ("1", "0") and float(t) == pytest.approx(2.0 ** 32 * 1e-3, rel=1e-7)
    t0, t1 = (float(v) for v in lines[5].split())
    assert t1 - t0 == pytest.approx(1.0, rel=1e-2)  # 1000 steps of 1 ms, at 4.7 h of flight
    if real == "double":
        cc, twin = codegen.CompiledController(folder), codegen.CasadiController(controllers.get("fogsmc"))
        k = 2 ** 40 + 5
        cc.set_steps(k)
        twin.k = k
        x, r = np.zeros(12), np.zeros(12)
        x[2], r[2], x[6] = 1.0, 1.2, 0.1
        for _ in range(3):
            (Uc, sc), (Ut, st) = cc.step(x, r), twin.step(x, r)
            assert sc == st == 0 and np.array_equal(Uc, Ut)
        assert cc.time == codegen.step_time(k + 3, 1e-3)


def _float_math(tmp_path, snippet, wrappers):
    """Compile one of the float rewrite's own math snippets (prefix t_) with C wrappers into a shared
    library; returns the ctypes library with float signatures set for every wrapper ``name(args…)``."""
    import ctypes
    src = "#include <stdint.h>\n#include <string.h>\n#include <math.h>\n" + snippet.replace("PREFIX", "t_")
    src += "".join(f"float {n}({', '.join(f'float a{i}' for i in range(k))}) {{ return {body}; }}\n"
                   for n, k, body in wrappers)
    (tmp_path / "m.c").write_text(src)
    so = tmp_path / "m.so"
    subprocess.run(["gcc", "-O2", "-fno-math-errno", "-Wall", "-Werror", "-shared", "-fPIC", "-o", str(so),
                    str(tmp_path / "m.c"), "-lm"], check=True)
    lib = ctypes.CDLL(str(so))
    for n, k, _ in wrappers:
        fn = getattr(lib, n)
        fn.restype, fn.argtypes = ctypes.c_float, [ctypes.c_float] * k
    return lib


def test_fast_powf_error_bound(tmp_path):
    """The float rewrite's own x^y (no libm powf) against the exact power: the bounds its docstring states,
    and C99 pow's special cases (zero, negative base with integral y, Inf, NaN)."""
    f = _float_math(tmp_path, codegen.FAST_POWF, [("t_call", 2, "t_powf(a0, a1)")]).t_call
    rng = np.random.default_rng(0)

    def worst(lo, hi, ylo, yhi, n=20000):
        x = np.float32(2.0) ** rng.uniform(lo, hi, n).astype(np.float32)
        y = rng.uniform(ylo, yhi, n).astype(np.float32)
        got = np.array([f(a, b) for a, b in zip(x.tolist(), y.tolist())])
        exact = np.power(x.astype(float), y.astype(float))
        normal = (exact > 1.18e-38) & (exact < 3.4e38)  # results float32 can hold at full precision
        assert np.all(got[exact >= 3.5e38] == np.inf) and np.all(np.abs(got[exact < 1e-46]) == 0)
        return np.max(np.abs(got[normal] / exact[normal] - 1))
    assert worst(np.log2(1e-6), np.log2(1e6), 1e-3, 1.0) < 2.5e-7
    assert worst(-126, 126, -2.0, 2.0) < 2.5e-7
    assert worst(-149, -126, 0.1, 1.0) < 2.5e-7  # subnormal bases
    inf, nan = float("inf"), float("nan")
    assert f(0.0, 0.5) == 0.0 and f(0.0, -1.0) == inf and f(5.0, 0.0) == 1.0 and f(-2.0, 3.0) == -8.0
    assert f(-2.0, 2.0) == 4.0 and np.isnan(f(-2.0, 0.5)) and np.isnan(f(nan, 1.0)) and f(inf, 0.5) == inf
    assert f(inf, -1.0) == 0.0 and f(1e30, 10.0) == inf and f(1e-30, 10.0) == 0.0 and f(1.0, 7.3) == 1.0


def test_sincos_pairs_equal_the_separate_calls_bit_for_bit(tmp_path):
    """pair_sincos's one reduction gives exactly FAST_TRIG's sinf and cosf, over a wide range and the
    quadrant boundaries; and in a step it pairs only a sine and cosine of an argument not reassigned between."""
    lib = _float_math(tmp_path, codegen.FAST_TRIG, [("t_s", 1, "t_sinf(a0)"), ("t_c", 1, "t_cosf(a0)"),
                                                     ("t_ps", 1, "({float s, c; t_sincosf(a0, &s, &c); s;})"),
                                                     ("t_pc", 1, "({float s, c; t_sincosf(a0, &s, &c); c;})")])
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-1e4, 1e4, 4000), rng.uniform(-7, 7, 4000), np.arange(-8, 9) * np.pi / 4,
                        [0.0, -0.0, np.inf, -np.inf, np.nan]]).astype(np.float32).tolist()
    bits = lambda v: np.float32(v).view(np.uint32)
    assert all(bits(lib.t_s(v)) == bits(lib.t_ps(v)) and bits(lib.t_c(v)) == bits(lib.t_pc(v)) for v in x
               if not np.isnan(lib.t_s(v))) and all(np.isnan(lib.t_ps(v)) for v in x if np.isnan(lib.t_s(v)))
    src = ("static int casadi_f0(const casadi_real** arg) {\n  a1=p_cosf(a0);\n  a2=p_sinf(a0);\n"
           "  a3=p_sinf(a5);\n  a5=a3;\n  a4=p_cosf(a5);\n}")
    out = codegen.pair_sincos(src, "p_")
    assert out.count("p_sincosf(") == 1 and "p_sincosf(a0," in out and "a4=p_cosf(a5);" in out


ARM = shutil.which("arm-none-eabi-gcc")
M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-O2", "-fno-math-errno", "-std=c99",
       "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-pedantic"]


@pytest.mark.skipif(ARM is None, reason="needs arm-none-eabi-gcc (.ci/run installs it)")
@pytest.mark.parametrize("name", ["smc", "smc-sat", "fogsmc", "fotismc", "afotismc"])
def test_cortex_m4f_float_build_uses_no_double(tmp_path, name):
    """Every controller in float cross-compiles for a Cortex-M4F under -Werror -Wdouble-promotion and
    references no double-precision or soft-float helper (__aeabi_d*, __aeabi_f2d), no double libm, no
    fmaxf/fminf/powf call and no heap."""
    folder = codegen.generate(controllers.get(name), tmp_path / name, real="float")
    objs = []
    for src in ("afotis_ctrl.c", "afotis_ctrl_casadi.c"):
        obj = tmp_path / (src + ".o")
        p = subprocess.run([ARM, *M4F, "-c", str(folder / src), "-o", str(obj)], capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
        objs.append(str(obj))
    nm = subprocess.run(["arm-none-eabi-nm", "-u", *objs], capture_output=True, text=True).stdout
    undefined = {ln.split()[-1] for ln in nm.splitlines() if ln.strip().startswith("U")}
    doubles = {"sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sqrt", "pow", "exp", "log", "tanh", "fabs",
               "fmax", "fmin", "floor"}
    assert not {s for s in undefined if s.startswith(("__aeabi_d", "__aeabi_f2d", "__aeabi_l2", "__aeabi_ul2"))}
    assert not undefined & (doubles | {"fmaxf", "fminf", "powf", "malloc", "free"}), undefined
    assert undefined <= {"afotis_ctrl_casadi", "memcpy", "memset", "sinf", "cosf", "asinf", "atan2f", "tanhf",
                         "sqrtf", "expf", "atanf", "fabsf", "tanf"}, undefined


@pytest.mark.skipif(ARM is None, reason="needs arm-none-eabi-gcc (.ci/run installs it)")
def test_emulated_cortex_m4f_bench_matches_the_host(tmp_path):
    """bench/bench_m4f.py's harness on one controller: the image links (startup, FPU enable, linker script),
    runs in Unicorn's Cortex-M4 to its end, and its commands equal the host float build's to float rounding;
    instructions per step, struct and stack are measured (and below the issue's SMC targets)."""
    pytest.importorskip("unicorn")
    import importlib.util
    import pathlib
    spec = importlib.util.spec_from_file_location("bench_m4f", pathlib.Path(__file__).parent.parent / "bench" / "bench_m4f.py")
    b = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(b)
    folder = codegen.generate(controllers.get("smc"), tmp_path / "smc", real="float")
    states, refs = b.recorded_flight("smc", 30)
    b.write_data(folder, states, refs)
    _, sizes, syms = b.cross_compile(folder)
    per_step, U, status, depth = b.emulate(folder, syms, 30)
    host = codegen.CompiledController(folder)
    Uh, sh = zip(*(host.step(x, r) for x, r in zip(states, refs)))
    assert list(status) == list(sh) and len(per_step) == 30
    assert np.max(np.abs(U - np.array(Uh)) / NOMINAL.u_max()) < 1e-5
    assert 100 < per_step.mean() <= 1000 and 0 < depth < 1024 and syms["ctrl"][1] + depth <= 2048
    assert sizes[".text"] <= 16 * 1024


def test_fast_sin_cos_error_bound(tmp_path):
    """The float rewrite's own sinf/cosf against double sin/cos: the absolute error its docstring states over
    |x| ≤ 1e6 (the wrapper's input bound), exact quadrant handling at multiples of π/2, NaN for NaN/±Inf."""
    lib = _float_math(tmp_path, codegen.FAST_TRIG, [("t_s", 1, "t_sinf(a0)"), ("t_c", 1, "t_cosf(a0)")])
    rng = np.random.default_rng(1)
    small = rng.uniform(-4 * np.pi, 4 * np.pi, 20000).astype(np.float32)
    large = (rng.uniform(-1, 1, 20000) * 10 ** rng.uniform(0, 6, 20000)).astype(np.float32)
    for xs in (small, large):
        xd = xs.astype(float)
        es = np.abs(np.array([lib.t_s(v) for v in xs.tolist()]) - np.sin(xd))
        ec = np.abs(np.array([lib.t_c(v) for v in xs.tolist()]) - np.cos(xd))
        assert es.max() <= 1.5e-7 and ec.max() <= 1.5e-7, (es.max(), ec.max())
    assert lib.t_s(0.0) == 0.0 and lib.t_c(0.0) == 1.0
    assert all(np.isnan(f(v)) for f in (lib.t_s, lib.t_c) for v in (float("nan"), float("inf"), -float("inf")))


def test_fast_atan2_asin_error_bound(tmp_path):
    """The float rewrite's own atan2f/asinf against double atan2/asin: ≤ 3e-7 rad over ratios spanning 12
    decades and the whole asin domain; C99's special cases (signed zeros, infinities, NaN, |x| > 1)."""
    lib = _float_math(tmp_path, codegen.FAST_ATAN, [("t_a2", 2, "t_atan2f(a0, a1)"), ("t_as", 1, "t_asinf(a0)")])
    rng = np.random.default_rng(2)
    y = (rng.normal(size=20000) * 10 ** rng.uniform(-3, 3, 20000)).astype(np.float32)
    x = (rng.normal(size=20000) * 10 ** rng.uniform(-3, 3, 20000)).astype(np.float32)
    got = np.array([lib.t_a2(a, b) for a, b in zip(y.tolist(), x.tolist())])
    assert np.abs(got - np.arctan2(y.astype(float), x.astype(float))).max() <= 3e-7
    u = rng.uniform(-1, 1, 20000).astype(np.float32)
    assert np.abs(np.array([lib.t_as(v) for v in u.tolist()]) - np.arcsin(u.astype(float))).max() <= 3e-7
    special = [0.0, -0.0, 1.0, -1.0, np.inf, -np.inf]
    for a in special:
        for b in special:
            want = np.float32(np.arctan2(a, b))
            r = lib.t_a2(a, b)
            assert r == want and np.signbit(r) == np.signbit(want), (a, b, r, want)
    assert np.isnan(lib.t_a2(np.nan, 1.0)) and np.isnan(lib.t_as(1.5)) and np.isnan(lib.t_as(np.nan))
    assert lib.t_as(1.0) == np.float32(np.pi / 2) and np.signbit(lib.t_as(-0.0))


def test_generated_estimate_is_its_graph_bit_for_bit(tmp_path):
    """The complementary filter in the generated double C (both loops on, Crazyflie, body moments with yaw
    de-prioritised, ``ff_body`` 0.4) gives its CasADi twin's commands and memory bit for bit, step after step on
    noisy measurements; its first step starts the estimate at the measurement."""
    from afotis_casadi.model import vehicles
    cf = vehicles.params("crazyflie")
    c = controllers.get("afotismc", vehicle="crazyflie")
    g = {"fe_pos": 2.0, "fe_att": 3.0, "ff_body": 0.4}
    folder = codegen.generate(c, tmp_path / "c", gains=g, h=2e-3, params=cf, moments="body")
    codegen.build(folder, "shared")
    cc = codegen.CompiledController(folder)
    twin = codegen.CasadiController(c, gains=g, params=cf, h=2e-3, moments="body")
    rng = np.random.default_rng(5)
    x, r = np.zeros(12), np.zeros(12)
    x[2], r[2] = 0.5, 1.0
    for k in range(300):
        xs = x + rng.normal(0, [1e-3] * 3 + [3.5e-3] * 3 + [1e-2] * 3 + [3.5e-3] * 3)
        (Uc, sc), (Ut, st) = cc.step(xs, r), twin.step(xs, r)
        assert sc == st == 0 and np.array_equal(Uc, Ut), k
        x[6:9] += 1e-3 * (r[0:3] - x[0:3])
        x[0:3] += 2e-3 * x[6:9]
    assert np.array_equal(cc.memory, twin.memory)
    layout = dict(c.memory_layout())
    assert list(layout)[:5] == ["cmd_filter", "omega_r", "yaw_shaper", "sensing", "estimate"]
    i0 = 4 + 1 + layout["yaw_shaper"] + layout["sensing"]
    assert cc.memory[i0 + 6] == 1.0  # started
