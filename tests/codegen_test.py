"""Generated C controllers: strict builds, no heap, sanitizers, bit-identical closed loop, float, bad input."""
import json
import shutil
import subprocess

import numpy as np
import pytest

from afotis_casadi import codegen, controllers, references, scenarios, simulate
from afotis_casadi.cli import main
from afotis_casadi.errors import ParameterError
from afotis_casadi.params import NOMINAL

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
    _, Xc, Uc, stc = codegen.closed_loop(codegen.CompiledController(built[(name, "double")]), ref, dist)
    _, Xp, Up, stp = codegen.closed_loop(codegen.CasadiController(c), ref, dist)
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
    t, Xf, Uf, st = codegen.closed_loop(codegen.CompiledController(built[(name, "float")]), ref, dist)
    _, Xd, _, _ = codegen.closed_loop(codegen.CasadiController(controllers.get(name)), ref, dist)
    assert not st.any() and np.all(np.isfinite(Xf)) and np.abs(Xf[:, 3:5]).max() < 0.6
    rel = np.abs(_iae(t, Xf, ref) / _iae(t, Xd, ref) - 1)
    if name != "smc":
        assert np.all(rel <= 0.01), rel
    else:
        # The sign law's IAE is not defined to 1 % even in double: moving x(0) by 1e-12 m changes it by
        # ~5 % (its switching sequence is decided by s near 0). Float32 (3.3 % / 2.7 % in x / y) must stay
        # within that noise floor, measured here in the same run.
        sim = simulate.Simulator(controllers.get(name), ref, jit=True)
        base, moved = sim.run(disturbances=dist), None
        x0 = ref.x0.copy()
        x0[0] += 1e-12
        moved = sim.run(disturbances=dist, x0=x0)
        floor = np.abs(_iae(moved.t, moved.x, ref) / _iae(base.t, base.x, ref) - 1).max()
        assert floor > 0.01 and np.all(rel <= 1.5 * floor), (rel, floor)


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


def test_metadata_describes_the_controller(built):
    meta = json.loads((built[("afotismc", "double")] / "controller.json").read_text())
    assert meta["controller"] == "afotismc" and meta["h"] == 1e-3
    assert [n for n, _ in meta["memory_layout"]][-1] == "step_counter"
    assert len(meta["initial_memory"]) == sum(s for _, s in meta["memory_layout"])
    assert meta["gains"] == controllers.get("afotismc").gains()
    assert meta["moments"] == "euler"  # the paper's vehicle: SPEC §1 torques, as its plant takes them


def test_unknown_moments_are_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ParameterError, match="moments must be 'euler' .* got 'world'"):
        codegen.generate(controllers.get("smc"), tmp_path / "o", moments="world")
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.partial").exists()


@pytest.mark.parametrize("args, needle", [
    (["--controller", "afotismc", "--real", "half"], "--real must be double or float, got 'half'"),
    (["--controller", "afotismc", "--gain", "gamma_pos=1.5"], "gamma_pos = 1.5 is outside its domain (0, 1)"),
    (["--controller", "nope"], "unknown controller 'nope'"),
    (["--controller", "smc", "--h", "0"], "step size h must be a finite number > 0"),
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
