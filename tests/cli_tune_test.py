"""`afotis tune`: outputs usable by `afotis simulate`, one-line errors, nothing half-written."""
import json

import pytest

from afotis_casadi.cli import main


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_tune_ga_writes_gains_that_simulate_accepts(capsys, tmp_path):
    out = tmp_path / "ga"
    code, text, err = run_cli(capsys, "tune", "--controller", "smc", "--method", "ga", "--horizon", "0.4",
                              "--budget", "8", "--pop-size", "4", "--seed", "3", "--no-jit", "--out", out, "--json")
    assert code == 0, err
    res = json.loads(text)
    assert res["method"] == "ga" and res["evaluations"] == 8
    assert "ga generation 2/2" in err  # progress on screen
    gains = json.loads((out / "gains.json").read_text())
    assert gains["provenance"]["command"] == f"afotis tune --controller smc --method ga --horizon 0.4 " \
        f"--budget 8 --pop-size 4 --seed 3 --no-jit --out {out} --json"
    code, text, err = run_cli(capsys, "simulate", "--controller", "smc", "--gains", out / "gains.json",
                              "--duration", "0.4", "--json", "--quiet")
    assert code == 0, err
    sim = json.loads(text)
    assert sim["info"]["gains"] == gains["gains"]
    # the tuner's cost is the simulation's Σ IAE + w·effort: recompute Σ IAE from `simulate --json`
    assert sum(sim["IAE"].values()) <= res["cost"] + 1e-12


def test_tune_nlp_with_bounds_and_subset(capsys, tmp_path):
    out = tmp_path / "nlp"
    code, text, err = run_cli(capsys, "tune", "--controller", "fotismc", "--horizon", "0.5", "--budget", "12",
                              "--tune", "lam1_pos,k_pos", "--bound", "k_pos=1:3", "--no-jit", "--out", out,
                              "--json", "--quiet")
    assert code == 0, err
    res = json.loads(text)
    assert res["problem"]["bounds"] == {"lam1_pos": [0.2, 20.0], "k_pos": [1.0, 3.0]}
    assert 1.0 <= res["gains"]["k_pos"] <= 3.0
    assert res["gains"]["lam2_pos"] == 1.0  # untouched
    assert res["cost"] <= res["cost_default"]  # never worse than where it started (true cost)


@pytest.mark.parametrize("args, needle", [
    (["--bound", "k_pos=5:1"], "inverted"),
    (["--tune", "zeta"], "no gain 'zeta'"),
    (["--bound", "zeta=1:2"], "no gain 'zeta'"),
    (["--budget", "0"], "budget must be"),
    (["--budget", "-3"], "budget must be"),
    (["--dask", "tcp://127.0.0.1:9"], "cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'"),
    (["--method", "ga", "--budget", "10"], "at least one population"),
    (["--scenario", "S9"], "unknown scenario 'S9'"),
    (["--bound", "k_pos=1"], "NAME=LO:HI"),
    (["--workers", "0"], "workers must be"),
])
def test_tune_bad_input_one_line_nothing_written(capsys, tmp_path, args, needle):
    out = tmp_path / "never"
    code, text, err = run_cli(capsys, "tune", "--controller", "fotismc", "--horizon", "0.2", "--no-jit",
                              "--out", out, *args)
    assert code == 2
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_gains_file_of_another_controller_is_refused(capsys, tmp_path):
    f = tmp_path / "g.json"
    f.write_text(json.dumps({"controller": "fotismc", "gains": {"lam1_pos": 2.0}}))
    code, _, err = run_cli(capsys, "simulate", "--controller", "smc", "--gains", f, "--duration", "0.1")
    assert code == 2 and "holds gains of 'fotismc', not of 'smc'" in err
