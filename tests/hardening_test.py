"""Hardening (issue 15, first part): hostile files, unwritable outputs, a closed pipe and nonsense sizes give
one line naming the problem (exit 2), never a traceback or a hang."""
import os
import subprocess
import sys

import pytest
from cli_test import run_cli


def _one_line(code, err, needle):
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert needle in err, err


@pytest.mark.parametrize("content, needle", [
    (b"\xff\xfe\x00m = 1", "is not UTF-8 text (byte 0)"),
    (b"m = " + b"9" * 400 + b"\n", "holds an integer too large for a float"),
    (b"a = " + b"[" * 3000 + b"]" * 3000 + b"\n", "nested too deeply"),
    (b"m = = 1\n", "malformed TOML"),
])
def test_hostile_parameter_files(tmp_path, capsys, content, needle):
    f = tmp_path / "p.toml"
    f.write_bytes(content)
    code, _, err = run_cli(capsys, "simulate", "--params", str(f), "--duration", "1", "--quiet")
    _one_line(code, err, needle)


def test_a_fifo_or_a_device_is_refused_without_hanging(tmp_path, capsys):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    for path in (fifo, "/dev/zero", tmp_path):
        code, _, err = run_cli(capsys, "simulate", "--params", str(path), "--duration", "1", "--quiet")
        _one_line(code, err, "is not a regular file")


def test_gains_and_reference_files_get_the_same_checks(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_bytes(b"\x80\x81")
    code, _, err = run_cli(capsys, "simulate", "--gains", str(bad), "--duration", "1", "--quiet")
    _one_line(code, err, "is not UTF-8 text")
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 5000 + "]" * 5000)
    code, _, err = run_cli(capsys, "codegen", "--controller", "smc", "--gains", str(deep), "--out", str(tmp_path / "c"))
    _one_line(code, err, "nested too deeply")
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("out, needle", [
    ("/proc/afotis-out", "cannot write --out '/proc/afotis-out'"),
    ("{tmp}/file/sub", "Not a directory"),
    ("", "--out must name a folder, got ''"),
])
def test_unwritable_outputs(tmp_path, capsys, out, needle):
    (tmp_path / "file").write_text("x")
    code, _, err = run_cli(capsys, "simulate", "--duration", "1", "--quiet", "--no-plots", "--out",
                           out.format(tmp=tmp_path))
    _one_line(code, err, needle)


def test_closed_pipe_and_full_disk():
    p = subprocess.run(f"{sys.executable} -m afotis_casadi list | head -c 10 > /dev/null", shell=True,
                       capture_output=True, text=True, timeout=120)
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr
    if os.path.exists("/dev/full"):
        with open("/dev/full", "w") as full:
            p = subprocess.run([sys.executable, "-m", "afotis_casadi", "list"], stdout=full, stderr=subprocess.PIPE,
                               text=True, timeout=120)
        assert p.returncode == 2 and "No space left on device" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.parametrize("argv, needle", [
    (["simulate", "--h", "1e-9", "--duration", "1"], "is below 1e-06 s (a 1 MHz loop)"),
    (["codegen", "--controller", "smc", "--h", "1e-50", "--out", "{tmp}/c"], "h = 1e-50 s is below 1e-06 s"),
    (["simulate", "--h", "1e-6", "--duration", "1e5"], "GiB of memory"),
    (["simulate", "--duration", "1e9"], "GiB of memory"),
    (["simulate", "--h", "0.5"], "too coarse for a quadrotor's attitude dynamics"),
    (["codegen", "--controller", "smc", "--h", "100", "--out", "{tmp}/c"], "h = 100.0 s is too coarse"),
    (["fracop", "--order", "1e9"], "fractional order 1000000000.0 is outside [-10, 10]"),
    (["simulate", "--wind", "dryden", "--wind-speed", "1e9"], "--wind-speed must be a number in [0, 60]"),
    (["reproduce", "--quick", "--workers", "1000", "--out", "{tmp}/r"], "workers = 1000 local processes"),
    (["fracop", "--order", "0.5", "--method", "gl", "--memory", "10000000"], "GL memory L = 10000000 is above"),
])
def test_nonsense_sizes_are_refused_up_front(tmp_path, capsys, argv, needle):
    code, _, err = run_cli(capsys, *[a.format(tmp=tmp_path) for a in argv])
    _one_line(code, err, needle)
    assert not any(tmp_path.iterdir())


def test_interrupted_output_leaves_nothing_half_written(tmp_path, capsys, monkeypatch):
    """Ctrl-C while the figures are written: no output folder, no temporary sibling; a previous complete
    output of the same folder survives untouched."""
    from afotis_casadi.analysis import plots
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "simulate", "--duration", "1", "--quiet", "--no-plots", "--out", str(out))
    assert code == 0, err
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = plots.save_figures

    def interrupted(result, folder, dpi=110):
        (folder / "position.png").write_bytes(b"half")
        raise KeyboardInterrupt
    monkeypatch.setattr(plots, "save_figures", interrupted)
    code, _, err = run_cli(capsys, "simulate", "--duration", "2", "--quiet", "--out", str(out))
    assert code == 130 and "interrupted" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    monkeypatch.setattr(plots, "save_figures", real)


def test_reusing_an_output_folder_replaces_it_whole(tmp_path, capsys):
    out = tmp_path / "run"
    assert run_cli(capsys, "simulate", "--duration", "1", "--quiet", "--csv", "--out", str(out))[0] == 0
    assert (out / "timeseries.csv").exists() and (out / "inputs.png").exists()
    assert run_cli(capsys, "simulate", "--duration", "1", "--quiet", "--no-plots", "--out", str(out))[0] == 0
    assert sorted(p.name for p in out.iterdir()) == [".afotis-output", "metrics.json", "timeseries.npz"]


def test_a_folder_with_foreign_files_is_refused_and_kept(tmp_path, capsys):
    (tmp_path / "thesis.tex").write_text("precious")
    code, _, err = run_cli(capsys, "simulate", "--duration", "1", "--quiet", "--out", str(tmp_path))
    _one_line(code, err, "holds files afotis did not write")
    assert (tmp_path / "thesis.tex").read_text() == "precious" and len(list(tmp_path.iterdir())) == 1


def test_two_writers_of_one_folder_leave_one_complete_output(tmp_path):
    import numpy as np
    out = tmp_path / "run"
    procs = [subprocess.Popen([sys.executable, "-m", "afotis_casadi", "simulate", "--duration", "3", "--quiet",
                               "--no-plots", "--seed", str(s), "--out", str(out)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for s in (1, 2)]
    for p in procs:
        assert p.wait(timeout=300) == 0, p.stderr.read()
    with np.load(out / "timeseries.npz") as d:  # a CRC error would raise here
        assert d["x"].shape == (300, 12)  # the default light record: 100 samples/s
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.parametrize("name", ["smc", "fogsmc"])
def test_lyapunov_of_the_sign_laws_runs_with_defaults(capsys, name):
    """The sign laws' discontinuous ṡ once left every IPOPT start inside the layer ("no feasible point")."""
    import json
    code, text, err = run_cli(capsys, "lyapunov", "--controller", name, "--duration", "3", "--json", "--quiet")
    assert code == 0, err
    for ch, v in json.loads(text)["channels"].items():
        w = v["worst_case"]
        assert w["violation"] == (w["k"] < w["k_min_numeric"]), ch
        # the analytic ρ + η bounds the numeric minimum from above (to IPOPT's tolerance: 3e-6 relative seen), and
        # closely (within 15 %: 0.92–1.0 measured)
        analytic = w["k_analytic_rho_plus_eta"]
        assert 0.85 * analytic <= w["k_min_numeric"] <= analytic * (1 + 1e-4), ch


def test_a_huge_waypoint_reference_is_refused_quickly(tmp_path, capsys):
    f = tmp_path / "wp.toml"
    f.write_text("".join(f"[[waypoint]]\nt = {i}\nx = 0\ny = 0\nz = 1\n" for i in range(50_000)))
    code, _, err = run_cli(capsys, "simulate", "--reference", str(f), "--duration", "1", "--quiet")
    _one_line(code, err, "at most 2,000 waypoints, got 50,000")


def test_interrupt_inside_casadi_and_internal_errors_are_one_line(capsys, monkeypatch):
    """Ctrl-C landing inside CasADi's C++ code reaches Python as a SystemError caused by KeyboardInterrupt;
    any other unexpected exception is one line (exit 3) with the traceback only on --traceback."""
    from afotis_casadi.cli import flight

    def interrupted_in_c(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise SystemError("<method 'get' of 'dict' objects> returned a result with an exception set") from exc
    monkeypatch.setattr(flight, "simulate_from_args", interrupted_in_c)
    code, _, err = run_cli(capsys, "simulate", "--quiet")
    assert code == 130 and err.strip() == "afotis: interrupted"

    def bug(args):
        raise ZeroDivisionError("oops")
    monkeypatch.setattr(flight, "simulate_from_args", bug)
    code, _, err = run_cli(capsys, "simulate", "--quiet")
    assert code == 3 and len(err.strip().splitlines()) == 1 and "internal error: ZeroDivisionError: oops" in err
    code, _, err = run_cli(capsys, "--traceback", "simulate", "--quiet")
    assert code == 3 and "Traceback (most recent call last)" in err


@pytest.mark.parametrize("content, needle", [
    ("m = 1e300", "parameter m = 1e+300 is outside its plausible range [0.001, 10000]"),
    ("m = 1e-9", "parameter m = 1e-09 is outside its plausible range"),
    ("Ix = 1e-30", "parameter Ix = 1e-30 is outside its plausible range"),
    ("K1 = 1e6", "parameter K1 = 1000000.0 is outside its plausible range [0, 1000]"),
    ("g = 1000", "parameter g = 1000.0 is outside its plausible range"),
    ("m = 5000\nIx = 1e-5", "radius of gyration sqrt(Ix/m)"),
    ("[limits]\nU1_max = 1", "cannot hover: limits.U1_max = 1 N is not above m g = 7.2594 N"),
    ("[limits]\nU1_max = 1e6", "times the weight m g = 7.2594 N (at most 100"),
    ("[limits]\nU2_max = 1e4", "limits.U2_max = 10000 N m is above 100 m g l"),
    ("tau_m = 50", "parameter tau_m = 50.0 is outside its plausible range [0, 2]"),
])
def test_implausible_parameters_are_refused(tmp_path, capsys, content, needle):
    """Parseable but physically absurd parameters (a unit slip, a missing exponent) are refused with the
    documented plausible range, in every command that takes --params."""
    f = tmp_path / "p.toml"
    f.write_text(content + "\n")
    for argv in (["simulate", "--duration", "0.1", "--quiet"], ["codegen", "--controller", "smc",
                                                               "--out", str(tmp_path / "c")]):
        code, _, err = run_cli(capsys, *argv, "--params", str(f))
        _one_line(code, err, needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml"]


def test_the_shipped_vehicles_are_plausible():
    """Every vehicle preset lies inside the plausible ranges (the rule refuses typing errors, not vehicles),
    and its radii of gyration are ten times above the smallest accepted."""
    from afotis_casadi.model import params, vehicles
    for name in vehicles.names():
        p = vehicles.params(name)
        for field, (lo, hi) in params.PLAUSIBLE.items():
            v = getattr(p, field)
            if v is not None:
                assert lo <= v <= hi, (name, field, v)
        assert params.GYRATION[0] * 10 <= min((p.Ix / p.m) ** 0.5, (p.Iz / p.m) ** 0.5)


@pytest.mark.parametrize("plot, needle", [
    ("0.0", "unsupported extension '.0'"), ("bode.xyz", "unsupported extension '.xyz'"),
    ("{tmp}", "unsupported extension '(none)'"), ("{tmp}/missing/b.png", "does not exist"),
    ("", "--plot must name a file"),
])
def test_fracop_plot_path_is_checked_before_the_work(tmp_path, capsys, plot, needle):
    """A --plot the figure cannot be saved to (the fuzz test found '0.0') is one line, before any work; a good
    one is written atomically (no partial sibling left) with the usual permissions."""
    code, _, err = run_cli(capsys, "fracop", "--order", "0.5", "--plot", plot.format(tmp=tmp_path))
    _one_line(code, err, needle)
    good = tmp_path / "bode.png"
    code, _, _ = run_cli(capsys, "fracop", "--order", "0.5", "--plot", str(good))
    assert code == 0 and good.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bode.png"] and good.stat().st_mode & 0o044


def test_tune_codegen_build_and_simulate_jit_leave_the_working_folder_clean(tmp_path):
    """Issue 15's check: after `tune` (JIT derivatives), `codegen --build` and `simulate --jit`, the working
    folder holds exactly the three output folders — no jit_tmp*.c, *.so or build leftovers."""
    env = {**os.environ, "AFOTIS_CACHE_DIR": str(tmp_path.parent / (tmp_path.name + "-cache"))}
    work = tmp_path / "work"
    work.mkdir()
    for argv in (["tune", "--controller", "smc", "--horizon", "0.2", "--budget", "3", "--out", "o", "--quiet"],
                 ["codegen", "--controller", "smc", "--build", "--no-preflight", "--out", "c"],
                 ["simulate", "--jit", "--duration", "0.5", "--out", "s", "--quiet"]):
        p = subprocess.run([sys.executable, "-m", "afotis_casadi", *argv], capture_output=True, text=True,
                           cwd=work, env=env, timeout=600)
        assert p.returncode == 0, p.stderr
    assert sorted(x.name for x in work.iterdir()) == ["c", "o", "s"]


@pytest.mark.parametrize("cmd", [["simulate", "--controller", "smc", "--duration", "0.1", "--no-plots", "--quiet"],
                                 ["codegen", "--controller", "smc", "--no-preflight"]])
@pytest.mark.parametrize("out", [".", "./", "sub/.."])
def test_out_as_the_current_folder_is_refused_and_leaves_nothing(tmp_path, capsys, monkeypatch, cmd, out):
    """`--out .` in an empty folder used to fail with "Device or resource busy" after the flight and leave a
    complete `..partial-*` folder behind: now one line before any work, and the folder stays empty."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    code, _, err = run_cli(capsys, *cmd, "--out", out)
    _one_line(code, err, "is the current folder or holds it")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sub"]
    # a folder inside the current one is written as before
    code, _, err = run_cli(capsys, *cmd, "--out", "run1")
    assert code == 0 and (tmp_path / "run1").is_dir(), err


@pytest.mark.skipif(not __import__("os").path.isdir("/sys"), reason="needs a read-only /sys")
@pytest.mark.parametrize("cmd", [["codegen", "--controller", "smc"], ["simulate", "--duration", "0.1"],
                                 ["montecarlo", "--controller", "smc", "--n-seeds", "1", "--duration", "0.1"]])
def test_an_unwritable_out_is_refused_before_any_work(cmd, capsys):
    """--out in a folder that cannot be written (/sys, read-only even for root) is refused at once, naming it,
    before the preflight or any flight (a probe that can be written here is skipped)."""
    import os
    import tempfile
    import time
    try:
        os.rmdir(tempfile.mkdtemp(dir="/sys"))
        pytest.skip("/sys is writable here")
    except OSError:
        pass
    from afotis_casadi.cli import main
    t0 = time.perf_counter()
    assert main([*cmd, "--out", "/sys/afotis-out"]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and "'/sys/afotis-out'" in err and "Traceback" not in err
    assert time.perf_counter() - t0 < 2.0  # no preflight (about 6 s) or flight ran first
