"""`--vehicle`, S5 and the realistic-loop options through the CLI; bad input gives one line and exit 2."""
import json
import shutil

import numpy as np
import pytest
from cli_test import run_cli  # the CLI runner shared by the CLI tests

from afotis_casadi import codegen
from afotis_casadi.control import controllers
from afotis_casadi.model import scenarios, vehicles
from afotis_casadi.sim import simulate


def test_simulate_s5_on_a_vehicle_reports_the_loop_and_chattering(capsys):
    code, out, err = run_cli(capsys, "simulate", "--scenario", "S5", "--vehicle", "hummingbird", "--controller",
                             "fotismc", "--duration", "2", "--json", "--quiet")
    assert code == 0, err
    m = json.loads(out)
    assert m["info"]["rotors"]["tau_m"] == 0.005 and m["info"]["rotors"]["config"] == "x"
    assert m["info"]["loop"]["control_period"] == 0.002 and m["info"]["loop"]["delay"] == 1
    assert m["info"]["limits"]["U2_max"] == pytest.approx(vehicles.params("hummingbird").lim.U2_max)
    ci = m["chattering"]["index"]
    assert set(ci) == {"U1", "U2", "U3", "U4"} and all(v >= 0 for v in ci.values())
    # the CLI's figure is the metric recomputed from the flight itself
    params = vehicles.params("hummingbird")
    ctrl = controllers.get("fotismc", vehicle="hummingbird")
    from afotis_casadi.model import references
    s5 = scenarios.get("S5")
    sim = simulate.Simulator(ctrl, references.builtin(s5.reference), params=params, loop=s5.loop)
    r = sim.run(duration=2, disturbances=s5.with_seed(0))
    U = r.U
    expected = np.sum(np.abs(np.diff(U[:, 1]))) / (2.0 * params.lim.U2_max)
    assert ci["U2"] == pytest.approx(expected, rel=1e-12)


def test_params_apply_on_top_of_a_preset(tmp_path, capsys):
    f = tmp_path / "p.toml"
    f.write_text("tau_m = 0.01\n")
    code, out, err = run_cli(capsys, "simulate", "--vehicle", "crazyflie", "--params", str(f), "--duration", "0.5",
                             "--json", "--quiet", "--gain-set", "hand", "--controller", "fotismc")
    assert code == 0, err
    info = json.loads(out)["info"]
    assert info["rotors"]["tau_m"] == 0.01 and info["true_params"]["m"] == 0.03


@pytest.fixture
def files(tmp_path):
    out = {}
    for name, text in {"neg_tau": "tau_m = -0.01\n", "omega_range": "omega_min = 3000.0\nomega_max = 2500.0\n",
                       "config": "config = 'y'\n", "heavy": "m = 0.1\n", "config_num": "config = 4\n",
                       "low_u1": "[limits]\nU1_max = 1.0\n"}.items():
        out[name] = tmp_path / f"{name}.toml"
        out[name].write_text(text)
    return out


@pytest.mark.parametrize("args, needle", [
    (["--vehicle", "crazyflie", "--params", "{neg_tau}"], "tau_m must be >= 0, got -0.01"),
    (["--vehicle", "crazyflie", "--params", "{omega_range}"], "omega_min = 3000.0 must be < omega_max = 2500.0"),
    (["--params", "{config}"], "unknown rotor configuration config = 'y'"),
    (["--params", "{config_num}"], "config must be '+' or 'x', got 4"),
    (["--vehicle", "crazyflie", "--params", "{heavy}"], "cannot hover"),
    (["--params", "{low_u1}"], "cannot hover: limits.U1_max = 1"),
    (["--vehicle", "boeing"], "unknown vehicle 'boeing'"),
    (["--control-period", "0.0015"], "not a whole multiple of the step h = 0.001"),
    (["--control-period", "-1"], "control period T_c must be a finite number > 0, got -1.0"),
    (["--delay", "-2"], "delay must be a whole number of control periods >= 0, got -2"),
])
def test_simulate_bad_vehicle_input(files, capsys, tmp_path, args, needle):
    args = [a.format(**files) for a in args]
    out = tmp_path / "never"
    code, _, err = run_cli(capsys, "simulate", "--duration", "0.1", "--quiet", "--out", str(out), *args)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


@pytest.mark.parametrize("argv, needle", [
    (["codegen", "--controller", "smc", "--vehicle", "zeppelin", "--out", "{out}"], "unknown vehicle 'zeppelin'"),
    (["tune", "--controller", "smc", "--vehicle", "zeppelin", "--out", "{out}"], "unknown vehicle 'zeppelin'"),
    (["lyapunov", "--controller", "smc", "--vehicle", "zeppelin"], "unknown vehicle 'zeppelin'"),
    # refused before the flight (no progress line first), not after it or never
    (["lyapunov", "--controller", "smc", "--starts", "1000000000"], "--starts must lie in [1, 1000]"),
    (["lyapunov", "--controller", "smc", "--eta", "1e300"], "eta must be a finite number in [0, 1e+06], got 1e+300"),
    (["lyapunov", "--controller", "smc", "--eta", "nan"], "eta must be a finite number"),
    (["reproduce", "--quick", "--vehicles", "paper,zeppelin", "--out", "{out}"], "unknown vehicle 'zeppelin'"),
    (["retune", "--vehicle", "zeppelin", "--out", "{out}"], "unknown vehicle 'zeppelin'"),
    (["retune", "--vehicle", "crazyflie", "--methods", "bfgs", "--out", "{out}"], "unknown method 'bfgs' (known: ga, nlp, cmaes)"),
    (["tune", "--controller", "smc", "--chatter", "-1", "--out", "{out}"], "chatter weight must be"),
    (["tune", "--controller", "smc", "--method", "nlp", "--saturation", "0.1", "--budget", "5", "--out", "{out}"],
     "does not take the time-at-saturation term"),
])
def test_other_commands_refuse_bad_vehicle_input(tmp_path, capsys, argv, needle):
    out = tmp_path / "never"
    argv = [a.format(out=out) for a in argv]
    code, _, err = run_cli(capsys, *argv, *([] if argv[0] in ("lyapunov",) else []))
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


@pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None, reason="needs gcc and make")
def test_codegen_for_an_x_vehicle_matches_the_graph(tmp_path, capsys):
    """The generated C for the Crazyflie (x mixing in the Ω̄r estimate, its limits, 500 Hz, body moments by
    default) gives the same commands as the CasADi controller built for that vehicle, on the states of a
    flight."""
    out = tmp_path / "cf"
    code, text, err = run_cli(capsys, "codegen", "--controller", "afotismc", "--vehicle", "crazyflie", "--out",
                              str(out))
    assert code == 0, err
    meta = json.loads((out / "controller.json").read_text())
    assert meta["h"] == 0.002 and meta["moments"] == "body"
    params = vehicles.params("crazyflie")
    assert meta["safe_command"][0] == pytest.approx(params.m * params.g)
    ctrl = controllers.get("afotismc", vehicle="crazyflie")
    compiled = codegen.CompiledController(out)
    ref_model = codegen.CasadiController(ctrl, params=params, h=0.002, moments="body")
    euler_model = codegen.CasadiController(ctrl, params=params, h=0.002)
    from afotis_casadi.model import references
    sim = simulate.Simulator(ctrl, references.builtin("R155"), params=params, loop=scenarios.get("S5").loop)
    r = sim.run(duration=3, disturbances=scenarios.get("S1").with_seed(0))
    refs = np.column_stack([r[n] for n in r.names[:12]])
    moved, same = 0.0, 0
    for k in range(0, r.t.size, 2):
        uc, st = compiled.step(r.x[k], refs[k])
        up, sp = ref_model.step(r.x[k], refs[k])
        ue, _ = euler_model.step(r.x[k], refs[k])
        assert st == sp == 0
        assert np.max(np.abs(uc - up)) <= 1e-12 * max(1.0, np.max(np.abs(up)))
        if max(uc[0], ue[0]) < 0.95 * params.U1_max:  # near the top the allocation trades thrust for moments
            assert uc[0] == ue[0]
            same += 1
        moved = max(moved, np.max(np.abs(uc[1:] - ue[1:]) / params.u_max()[1:]))
    assert moved > 1e-3  # the map is not the identity along a flight
    assert same > 100
    assert np.all(np.abs(uc[1:]) <= params.u_max()[1:] * (1 + 1e-12))
