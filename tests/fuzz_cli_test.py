"""Property-based CLI fuzz (issue 15): hypothesis generates parameter files, waypoint references and command-line
values for every command that reads them; every run must end with exit 0, or exit 2 and exactly one line on
stderr — never a traceback, an internal error, a hang (a per-run alarm) or a half-written output folder.

The search is derandomised (the same cases every run, so CI is deterministic) and its size is
``AFOTIS_FUZZ_EXAMPLES`` (default 150 per test); a larger number explores more.
"""
import math
import os
import signal

import pytest

hypothesis = pytest.importorskip("hypothesis")
from cli_test import run_cli  # noqa: E402
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

EXAMPLES = int(os.environ.get("AFOTIS_FUZZ_EXAMPLES", "150"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                suppress_health_check=list(HealthCheck))
PER_RUN_S = 60


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def check(capsys, tmp_path, argv, out=None):
    """Run ``afotis argv`` in-process under an alarm, in ``tmp_path`` (a generated value may be a relative
    output path); assert the exit contract; return (code, stderr)."""
    old, cwd = signal.signal(signal.SIGALRM, _alarm), os.getcwd()
    signal.alarm(PER_RUN_S)
    try:
        os.chdir(tmp_path)
        code, _, err = run_cli(capsys, *argv)
    except Hang:
        pytest.fail(f"hang (> {PER_RUN_S} s): afotis {' '.join(argv)}")
    finally:
        os.chdir(cwd)
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    event(f"{argv[0]} exit {code}" + (f": {err.split(':')[2].strip()[:40]}" if code else ""))
    assert "Traceback" not in err and "internal error" not in err, (argv, err)
    if code == 0:
        if out is not None and out.exists():
            assert (out / ".afotis-output").exists() and not list(out.parent.glob(".*tmp*")), argv
    else:
        assert code == 2, (argv, code, err)
        lines = [ln for ln in err.strip().splitlines() if not ln.startswith("afotis: note:")]
        assert len(lines) == 1 and lines[0].startswith(("afotis: error:", "usage:", "afotis ")), (argv, err)
        if out is not None:
            assert not out.exists(), (argv, err)  # nothing half-written
    return code, err


# -- TOML values: numbers of every kind (NaN, ±Inf, huge, tiny, negative), strings, booleans, arrays, tables
_floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(
    [0.0, -0.0, 1e-300, 1e300, 5e-324, -1.0, 0.74, 9.81, 1e-5, 2.0, 1e9]))
_ints = st.one_of(st.integers(-10 ** 30, 10 ** 30), st.sampled_from([0, 1, -1, 2 ** 63, 10 ** 400]))


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'


_scalar = st.one_of(_floats, _ints, st.booleans(), st.text(max_size=8), st.lists(_floats, max_size=3))
_param_keys = st.sampled_from(["m", "g", "l", "Ix", "Iy", "Iz", "Jr", "b", "d", "K1", "K3", "R", "config",
                               "tau_m", "omega_min", "omega_max", "bogus", "M"])
_limit_keys = st.sampled_from(["U1_max", "U2_max", "U4_max", "tilt_max", "U9_max"])


_NOMINAL = {"m": 0.74, "g": 9.81, "l": 0.2, "Ix": 0.004, "Iy": 0.004, "Iz": 0.0084, "Jr": 2.8e-5, "b": 3e-5,
            "d": 3.2e-7, "K1": 5.6e-4, "K3": 5.6e-4, "R": 0.1, "config": "x", "tau_m": 0.03, "omega_min": 100.0,
            "omega_max": 600.0, "U1_max": 15.0, "U2_max": 0.5, "U4_max": 0.05, "tilt_max": 0.5}


def _value_of(draw, key):
    """Mostly a plausible value scaled by up to 10^±3 (so runs get deep into the code), else anything."""
    if key in _NOMINAL and draw(st.integers(0, 9)) < 7:
        v = _NOMINAL[key]
        return v if isinstance(v, str) else v * 10 ** draw(st.floats(-3, 3))
    return draw(_scalar)


@st.composite
def param_files(draw):
    if draw(st.integers(0, 19)) == 0:  # raw bytes now and then: binary, non-UTF-8, truncated TOML
        return draw(st.binary(max_size=60))
    lines = [f"{k} = {_toml_value(_value_of(draw, k))}" for k in draw(st.lists(_param_keys, max_size=4, unique=True))]
    if draw(st.booleans()):
        lines.append("[limits]")
        lines += [f"{k} = {_toml_value(_value_of(draw, k))}"
                  for k in draw(st.lists(_limit_keys, max_size=3, unique=True))]
    return ("\n".join(lines) + "\n").encode()


@st.composite
def reference_files(draw):
    """Mostly well-formed waypoint lists (increasing t, every key) with now and then one entry broken:
    a missing or unknown key, a decreasing time, a hostile value; else raw bytes."""
    if draw(st.integers(0, 19)) == 0:
        return draw(st.binary(max_size=60))
    n = draw(st.integers(0, 5))
    out, t = [], 0.0
    for _ in range(n):
        out.append("[[waypoint]]")
        t += draw(st.floats(0.0, 0.05))
        wp = {"t": t, "x": draw(st.floats(-3, 3)), "y": draw(st.floats(-3, 3)), "z": draw(st.floats(0, 3)),
              "psi": draw(st.floats(-3, 3))}
        if draw(st.integers(0, 3)) == 0:
            k = draw(st.sampled_from(["t", "x", "y", "z", "psi", "speed"]))
            if draw(st.booleans()) and k in wp:
                del wp[k]
            else:
                wp[k] = draw(st.one_of(_floats, st.text(max_size=3)))
        out += [f"{k} = {_toml_value(v)}" for k, v in wp.items()]
    return ("\n".join(out) + "\n").encode()


_number_text = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.floats(1e-4, 0.03).map(repr),
                         st.sampled_from(["0", "-1", "1e-7", "1e9", "nan", "inf", "", "abc", "0x10", "1e400",
                                          "0.001", "0.002", "5", "1_000"]))


@FUZZ
@given(params=param_files())
def test_fuzz_parameter_files(params, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("p")
    f = tmp / "p.toml"
    f.write_bytes(params)
    check(capsys, tmp, ["simulate", "--params", str(f), "--duration", "0.05", "--quiet", "--no-compile"])
    out = tmp / "c"
    check(capsys, tmp, ["codegen", "--controller", "smc", "--params", str(f), "--no-preflight", "--out", str(out)], out)


@FUZZ
@given(ref=reference_files(), h=_number_text)
def test_fuzz_references_and_steps(ref, h, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("r")
    f = tmp / "ref.toml"
    f.write_bytes(ref)
    out = tmp / "o"
    check(capsys, tmp, ["simulate", "--controller", "smc-sat", "--reference", str(f), "--h", h,
                        "--quiet", "--no-compile", "--no-plots", "--out", str(out)], out)


def _options():
    """Each fuzzed command's value-taking options, read from the CLI's own parser."""
    import argparse

    from afotis_casadi.cli import build_parser
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    out = {}
    for name in _BASE:
        acts = sub.choices[name]._actions
        out[name] = sorted(o for a in acts if a.option_strings and a.nargs != 0 and a.dest not in ("out", "help")
                           for o in a.option_strings if o.startswith("--") and o not in _RESOURCES.get(name, ()))
    return out


#: options whose large values legitimately mean a long run (a budget, a wall, a flight's length, workers):
#: not fuzzed, so a request for a long run is not mistaken for a hang
_RESOURCES = {"tune": {"--budget", "--wall", "--workers", "--dask", "--horizon", "--pop-size"},
              "lyapunov": {"--duration"}}


_BASE = {"simulate": ["--duration", "0.05", "--quiet", "--no-compile"],
         "fracop": ["--order", "0.5"], "derive": ["--controller", "smc", "--channel", "z"],
         "codegen": ["--controller", "smc", "--no-preflight"],
         "montecarlo": ["--controller", "smc", "--scenario", "S2", "--n-seeds", "2", "--quiet", "--duration", "0.05"],
         "lyapunov": ["--controller", "smc", "--channel", "z", "--duration", "0.05", "--starts", "1", "--quiet"],
         "tune": ["--controller", "smc", "--horizon", "0.05", "--budget", "3", "--quiet"]}
_OPTIONS = _options()
_words = st.sampled_from(["smc", "afotismc", "fogsmc", "S1", "S2", "S9", "crazyflie", "paper", "x", "psi", "gl",
                          "oustaloup", "float", "double", "body", "euler", "dryden", "none", "typical", "rk4",
                          "-", "../", "", " ", "é", "1,2", "0 1"])


@FUZZ
@given(command=st.sampled_from(sorted(_BASE)), data=st.data())
def test_fuzz_command_line_values(command, data, tmp_path_factory, capsys):
    """Every value-taking option of each command (as its parser lists them), given numbers of every kind,
    known and unknown names; later options override the base ones."""
    tmp = tmp_path_factory.mktemp("v")
    argv = [command, *_BASE[command]]
    for _ in range(data.draw(st.integers(1, 3))):
        flag = data.draw(st.sampled_from(_OPTIONS[command]))
        argv += [flag, data.draw(st.one_of(_number_text, _words))]
        if flag in ("--band", "--judge"):
            argv.append(data.draw(_number_text))
    out = None
    if command in ("codegen", "montecarlo", "tune", "lyapunov"):
        out = tmp / "o"
        argv += ["--out", str(out)]
    check(capsys, tmp, argv, out)


_gain_keys = st.sampled_from(["lam1_pos", "lam2_att", "alpha_att", "gamma_pos", "delta_att", "eps_att", "k_pos",
                              "lam_pos", "kappa_pos", "bogus", "", "gains", "provenance"])


@st.composite
def gains_files(draw):
    """JSON gains files: objects of known, foreign (another design's) and unknown names with values of every
    kind, a ``{"gains": {…}}`` wrapper now and then; else a JSON array, a bare number or raw bytes."""
    import json
    kind = draw(st.integers(0, 19))
    if kind == 0:
        return draw(st.binary(max_size=40))
    if kind == 1:
        return json.dumps(draw(st.one_of(st.lists(_floats, max_size=3), _floats, st.text(max_size=4)))).encode()
    body = {draw(_gain_keys): draw(st.one_of(_floats, _ints, st.text(max_size=3), st.booleans(), st.none(),
                                             st.lists(_floats, max_size=2)))
            for _ in range(draw(st.integers(0, 3)))}
    if draw(st.booleans()):
        body = {"gains": body}
    return json.dumps(body).encode()  # NaN and Infinity as JSON's non-standard tokens, as Python writes them


@st.composite
def box_files(draw):
    """lyapunov --box TOML: known and unknown entries, intervals of every kind, rho and eta of every kind."""
    keys = st.sampled_from(["e", "edot", "mem", "f", "qdd_d", "khat", "rho", "eta", "bogus"])
    lines = []
    for k in draw(st.lists(keys, max_size=4, unique=True)):
        v = draw(st.one_of(_floats, st.lists(_floats, min_size=0, max_size=3), st.text(max_size=3)))
        lines.append(f"{k} = {_toml_value(v)}")
    return ("\n".join(lines) + "\n").encode()


@FUZZ
@given(gains=gains_files(), box=box_files(), controller=st.sampled_from(["afotismc", "smc"]))
def test_fuzz_gains_and_box_files(gains, box, controller, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("g")
    g, b = tmp / "g.json", tmp / "box.toml"
    g.write_bytes(gains)
    b.write_bytes(box)
    out = tmp / "s"
    check(capsys, tmp, ["simulate", "--controller", controller, "--gains", str(g), "--duration", "0.05", "--quiet",
                        "--no-compile", "--no-plots", "--out", str(out)], out)
    check(capsys, tmp, ["lyapunov", "--controller", "smc", "--channel", "z", "--duration", "0.05", "--starts", "1",
                        "--quiet", "--box", str(b)])
