import json
import subprocess
import sys

import numpy as np
import pytest

from afotis_casadi.cli import main


def run_cli(capsys, *argv):
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse errors
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture
def bad_files(tmp_path):
    files = {}
    for name, text in {"neg_mass": "m = -0.74\n", "zero_inertia": "Ix = 0.0\n", "nan_field": "Iy = nan\n",
                       "malformed": "m = [1,\n"}.items():
        files[name] = tmp_path / f"{name}.toml"
        files[name].write_text(text)
    files["waypoints"] = tmp_path / "wp.toml"
    files["waypoints"].write_text("[[waypoint]]\nt = 1\nx = 0\ny = 0\nz = 1\n[[waypoint]]\nt = 0.5\nx = 1\ny = 0\nz = 1\n")
    return files


@pytest.mark.parametrize("args, needle", [
    (["--params", "{neg_mass}"], "m must be > 0, got -0.74"),
    (["--params", "{zero_inertia}"], "Ix must be > 0, got 0.0"),
    (["--params", "{nan_field}"], "Iy must be finite, got nan"),
    (["--params", "{malformed}"], "malformed TOML"),
    (["--reference", "{waypoints}"], "waypoint times must increase: waypoint 1 has t = 0.5 after t = 1"),
    (["--scenario", "S9"], "unknown scenario 'S9'"),
    (["--controller", "pid"], "unknown controller 'pid'"),
    (["--h", "0"], "step size h must be a finite number > 0, got 0.0"),
    (["--h", "-0.001"], "step size h must be a finite number > 0"),
    (["--duration", "-3"], "must be a finite number > 0, got '-3'"),
    (["--seed", "x"], "expected a non-negative integer, got 'x'"),
    (["--gain", "lam_pos=-2"], "lam_pos = -2.0 is outside its domain"),
    (["--gain", "zeta=1"], "has no gain 'zeta'"),
])
def test_bad_input_gives_one_line_error(capsys, bad_files, tmp_path, args, needle):
    args = [a.format(**bad_files) for a in args]
    code, out, err = run_cli(capsys, "simulate", "--duration", "0.1", "--quiet", "--out", str(tmp_path / "o"), *args)
    assert code != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0]
    assert not (tmp_path / "o").exists()  # nothing written on failure


def test_subprocess_error_has_no_traceback(tmp_path, bad_files):
    p = subprocess.run([sys.executable, "-m", "afotis_casadi", "simulate", "--params", str(bad_files["neg_mass"])],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and p.stderr.strip() == "afotis: error: parameter m must be > 0, got -0.74"


def test_simulate_writes_consistent_outputs(capsys, tmp_path):
    out = tmp_path / "run"
    code, stdout, _ = run_cli(capsys, "simulate", "--scenario", "S1", "--controller", "smc-sat", "--duration", "3",
                              "--seed", "2", "--out", str(out), "--json", "--quiet", "--csv", "--record", "full")
    assert code == 0
    printed = json.loads(stdout)
    saved = json.loads((out / "metrics.json").read_text())
    assert printed["IAE"] == saved["IAE"]
    # recompute IAE from the saved series: two independent paths to the same number
    series = np.load(out / "timeseries.npz")
    names = list(series["names"])
    e_x = series["record"][:, names.index("e_x")]
    assert np.isclose(np.abs(e_x).sum() * 1e-3, saved["IAE"]["x"], rtol=1e-12)
    assert series["t"].size == 3000
    csv = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    assert csv.shape[0] == 3000 and np.allclose(csv[:, 0], series["t"])
    for fig in ("position", "attitude", "path3d", "inputs", "sliding"):
        assert (out / f"{fig}.png").stat().st_size > 10_000


def test_dryden_option_changes_the_flight(capsys):
    _, a, _ = run_cli(capsys, "simulate", "--scenario", "L80", "--controller", "smc-sat", "--duration", "4", "--json",
                      "--quiet")
    _, b, _ = run_cli(capsys, "simulate", "--scenario", "L80", "--controller", "smc-sat", "--duration", "4", "--json",
                      "--quiet", "--wind", "dryden", "--wind-speed", "15")
    assert json.loads(a)["IAE"]["x"] != json.loads(b)["IAE"]["x"]


def test_list_names_every_controller(capsys):
    code, out, _ = run_cli(capsys, "list")
    assert code == 0 and "smc-sat" in out and "S3" in out


def test_fracop_json_reproduces_spec_target(capsys):
    code, out, _ = run_cli(capsys, "fracop", "--order", "0.5", "--method", "oustaloup", "--N", "2", "--band", "0.02",
                           "50", "--json")
    assert code == 0
    data = json.loads(out)
    assert abs(data["errors"]["full"]["mag_db"]["max"] - 1.31) < 0.01
    assert abs(data["errors"]["inner"]["phase_deg"]["max"] - 2.55) < 0.02
    assert data["discrete"] is False


def test_fracop_table_and_plot(capsys, tmp_path):
    code, out, _ = run_cli(capsys, "fracop", "--order", "-0.5", "--method", "refined", "--h", "0.001", "--plot",
                           str(tmp_path / "b.png"))
    assert code == 0 and "1/s merged with the approximation" in out and "inner [0.2, 5]" in out
    assert (tmp_path / "b.png").stat().st_size > 10_000


@pytest.mark.parametrize("args, needle", [
    (["--order", "nan"], "finite real number, got nan"),
    (["--order", "0.5", "--band", "50", "0.02"], "0 < ωb < ωh"),
    (["--order", "0.5", "--N", "0"], "N must be an integer >= 1, got 0"),
    (["--order", "0.5", "--method", "gl", "--memory", "0"], "memory L must be an integer >= 1, got 0"),
    (["--order", "0.5", "--h", "-1"], "step size h must be a finite number > 0, got -1.0"),
    (["--order", "0.5", "--method", "fft"], "unknown fractional method 'fft'"),
])
def test_fracop_bad_input(capsys, args, needle):
    code, _, err = run_cli(capsys, "fracop", *args)
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err


@pytest.mark.parametrize("controller", ["smc", "smc-sat", "fogsmc", "fotismc", "afotismc"])
def test_derive_prints_law(capsys, controller):
    code, out, _ = run_cli(capsys, "derive", "--controller", controller, "--channel", "theta")
    assert code == 0 and "u_eq" in out and "operation counts" in out and "g = 1/Iy" in out


def test_derive_json_and_latex(capsys):
    code, out, _ = run_cli(capsys, "derive", "--controller", "afotismc", "--channel", "z", "--json")
    data = json.loads(out)
    assert code == 0 and data["loop"] == "position" and "lam1_pos" in data["gains"]
    code, out, _ = run_cli(capsys, "derive", "--controller", "fogsmc", "--channel", "x", "--latex")
    assert code == 0 and r"\sigma(0)" in out


@pytest.mark.parametrize("args, needle", [(["--controller", "afotismc", "--channel", "w"], "unknown channel 'w'"),
                                          (["--controller", "lqr", "--channel", "x"], "unknown controller 'lqr'")])
def test_derive_bad_input(capsys, args, needle):
    code, _, err = run_cli(capsys, "derive", *args)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1


def test_light_record_is_the_full_one_decimated_with_the_same_metrics_and_figures(capsys, tmp_path):
    """The default --record light keeps every 10th row at 1 kHz (100 samples/s) in float32: those rows equal
    the full record's cast to float32, and metrics.json (computed from every step) is the same number for
    number; the figures are drawn from every step in both."""
    runs = {}
    for rec in ("light", "full"):
        out = tmp_path / rec
        code, _, _ = run_cli(capsys, "simulate", "--scenario", "S2", "--controller", "afotismc", "--duration", "2",
                             "--seed", "4", "--out", str(out), "--quiet", "--record", rec, "--csv")
        assert code == 0
        runs[rec] = out
    light, full = (np.load(runs[r] / "timeseries.npz") for r in ("light", "full"))
    assert light["t"].size == 200 and full["t"].size == 2000
    assert light["x"].dtype == np.float32 and full["x"].dtype == np.float64
    assert np.array_equal(light["t"], full["t"][::10])
    assert np.array_equal(light["x"], full["x"][::10].astype(np.float32))
    assert np.array_equal(light["record"], full["record"][::10].astype(np.float32))
    assert np.array_equal(light["x_final"], full["x_final"])
    assert json.loads(str(light["info"]))["saved"] == {"every": 10, "dtype": "float32"}
    m = [json.loads((runs[r] / "metrics.json").read_text()) for r in ("light", "full")]
    for key in ("IAE", "ISI", "TV", "chattering"):
        assert m[0][key] == m[1][key]
    assert np.loadtxt(runs["light"] / "timeseries.csv", delimiter=",", skiprows=1).shape[0] == 200
    assert (runs["light"] / "timeseries.npz").stat().st_size < (runs["full"] / "timeseries.npz").stat().st_size / 5
    for fig in ("position", "inputs"):
        assert abs((runs["light"] / f"{fig}.png").stat().st_size - (runs["full"] / f"{fig}.png").stat().st_size) \
            < 0.02 * (runs["full"] / f"{fig}.png").stat().st_size
    # without figures the run keeps only the saved rows (and the metric columns): the same file and metrics
    out = tmp_path / "bare"
    code, _, _ = run_cli(capsys, "simulate", "--scenario", "S2", "--controller", "afotismc", "--duration", "2",
                         "--seed", "4", "--out", str(out), "--quiet", "--no-plots")
    assert code == 0
    bare = np.load(out / "timeseries.npz")
    for key in ("t", "x", "record", "x_final", "names"):
        assert np.array_equal(bare[key], light[key]) and bare[key].dtype == light[key].dtype
    assert json.loads(str(bare["info"]))["saved"] == {"every": 10, "dtype": "float32"}
    mb = json.loads((out / "metrics.json").read_text())
    assert all(mb[key] == m[0][key] for key in ("IAE", "ISI", "TV", "chattering", "reaching_time"))


@pytest.mark.parametrize("controller", ["fogsmc", "fotismc", "afotismc"])
def test_simulate_every_controller_writes_sliding_and_khat(capsys, tmp_path, controller):
    out = tmp_path / controller
    code, _, _ = run_cli(capsys, "simulate", "--scenario", "S3", "--ground-effect", "--controller", controller,
                         "--duration", "2", "--out", str(out), "--quiet")
    assert code == 0
    series = np.load(out / "timeseries.npz")
    names = list(series["names"])
    assert "s_z" in names and (("khat_z" in names) == (controller == "afotismc"))
    assert (out / "sliding.png").stat().st_size > 10_000
    assert json.loads((out / "metrics.json").read_text())["info"]["ground_effect"] is True


def test_gains_file_is_applied_and_validated(capsys, tmp_path):
    good = tmp_path / "g.json"
    good.write_text(json.dumps({"gains": {"lam_pos": 3.0, "k_att": 2.5}}))
    code, out, _ = run_cli(capsys, "simulate", "--controller", "smc-sat", "--scenario", "L80", "--duration", "0.5",
                           "--gains", str(good), "--json", "--quiet")
    info = json.loads(out)["info"]
    assert code == 0 and info["gains"]["lam_pos"] == 3.0 and info["gains"]["k_att"] == 2.5
    bad = tmp_path / "b.json"
    bad.write_text("{lam_pos: 3")
    code, _, err = run_cli(capsys, "simulate", "--gains", str(bad), "--duration", "0.5", "--quiet")
    assert code == 2 and "malformed JSON in gains file" in err and len(err.strip().splitlines()) == 1


def test_flight_warnings_name_the_input_and_why():
    from afotis_casadi.cli.flight import flight_warnings
    m = {"chattering": {"index": {"U1": 0.2, "U2": 1.5, "U3": 0.3, "U4": 0.9},
                        "saturation": {"U1": 0.0, "U2": 0.0, "U3": 0.25, "U4": 0.1}}}
    w = flight_warnings(m)
    assert len(w) == 2
    assert w[0].startswith("warning: U2 swings through its range 1.5 times a second")
    assert w[1] == "warning: U3 is at its limit 25% of the time"
    assert flight_warnings({"chattering": {"index": {"U1": 1.0}, "saturation": {"U1": 0.1}}}) == []


def test_simulate_warns_when_a_flight_chatters_and_prints_significant_digits(capsys):
    """The sign-law SMC at 1 kHz chatters: one stderr line per offending input; the Crazyflie's torques'
    ISI (~1e-7) is printed with significant digits, not 0.0000."""
    assert main(["simulate", "--controller", "smc", "--gain-set", "hand", "--duration", "2", "--quiet"]) == 0
    cap = capsys.readouterr()
    assert any(l.startswith("warning: U2 swings") for l in cap.err.splitlines())
    assert main(["simulate", "--controller", "fotismc", "--vehicle", "crazyflie", "--scenario", "S5",
                 "--duration", "2", "--quiet"]) == 0
    out = capsys.readouterr().out
    row = next(l for l in out.splitlines() if l.startswith("U2 "))
    assert row.split()[1] != "0.0000" and float(row.split()[1]) > 0


def test_shared_options_mean_one_thing_and_old_spellings_warn(capsys, tmp_path):
    """The shared option declarations: scenario help from the registry, --n-seeds a count, and the old
    spellings (--seeds N in montecarlo, --no-jit, --jit) doing what the new ones do with a one-line warning."""
    from afotis_casadi.cli import build_parser
    from afotis_casadi.model import scenarios
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    for cmd in ("simulate", "lyapunov", "montecarlo", "tune"):
        text = " ".join(sub[cmd].format_help().split())
        assert all(f" {name}," in text or f" {name} " in text or f" {name};" in text
                   for name in scenarios.SCENARIOS), cmd
    args = parser.parse_args(["montecarlo", "--controller", "smc", "--seeds", "3", "--out", "x", "--no-jit"])
    err = capsys.readouterr().err.strip().splitlines()
    assert args.n_seeds == 3 and args.no_compile is True
    assert err == ["afotis: warning: --seeds is deprecated: use --n-seeds N (--seeds lists seeds, in `afotis tune`)",
                   "afotis: warning: --no-jit is deprecated: use --no-compile"]
    args = parser.parse_args(["tune", "--controller", "smc", "--seeds", "0,2", "--out", "x"])
    assert args.seeds == "0,2" and capsys.readouterr().err == ""
    args = parser.parse_args(["reproduce", "--out", "x", "--vehicle", "paper,crazyflie", "--n-seeds", "2"])
    assert args.vehicles == "paper,crazyflie" and args.n_seeds == 2
    assert "--vehicles" in capsys.readouterr().err
    code, _, err = run_cli(capsys, "montecarlo", "--controller", "smc", "--out", str(tmp_path / "m"))
    assert code == 2 and err.strip() == "afotis: error: --n-seeds N is required: the number of seeds to fly"
    assert not (tmp_path / "m").exists()


def test_version_prints_the_package_version():
    """`afotis --version` prints the installed package's version and exits 0, without importing CasADi."""
    import subprocess
    import sys
    from importlib import metadata
    p = subprocess.run([sys.executable, "-c", "import sys; from afotis_casadi.cli import main\n"
                        "try:\n    main(['--version'])\nexcept SystemExit as e:\n    code = e.code\n"
                        "print('casadi' in sys.modules, code)"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines()[0] == f"afotis {metadata.version('afotis-casadi')} (afotis-casadi)"
    assert p.stdout.splitlines()[-1] == "False 0"
