"""`afotis tune`: outputs usable by `afotis simulate`, one-line errors, nothing half-written."""
import json

import numpy as np
import pytest

from afotis_casadi.cli import main


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_tune_ga_writes_gains_that_simulate_accepts(capsys, tmp_path):
    out = tmp_path / "ga"
    code, text, err = run_cli(capsys, "tune", "--controller", "smc", "--method", "ga", "--objective", "paper",
                              "--horizon", "0.4", "--budget", "8", "--pop-size", "4", "--seed", "3", "--no-compile",
                              "--out", out, "--json")
    assert code == 0, err
    res = json.loads(text)
    assert res["method"] == "ga" and res["evaluations"] == 8
    assert "ga generation 2/2" in err  # progress on screen
    assert "from: the shipped ga set for paper" in err
    gains = json.loads((out / "gains.json").read_text())
    assert gains["provenance"]["command"] == f"afotis tune --controller smc --method ga --objective paper " \
        f"--horizon 0.4 --budget 8 --pop-size 4 --seed 3 --no-compile --out {out} --json"
    assert gains["provenance"]["start"].startswith("the shipped ga set for paper")  # it started from the shipped set simulate flies
    code, text, err = run_cli(capsys, "simulate", "--controller", "smc", "--gains", out / "gains.json",
                              "--duration", "0.4", "--json", "--quiet")
    assert code == 0, err
    sim = json.loads(text)
    assert sim["info"]["gains"] == gains["gains"]
    # the tuner's cost is the simulation's Σ IAE + w·effort: recompute Σ IAE from `simulate --json`
    assert sum(sim["IAE"].values()) <= res["cost"] + 1e-12


def test_tune_nlp_with_bounds_and_subset(capsys, tmp_path):
    from afotis_casadi.control import controllers
    start = controllers.get("fotismc", vehicle="crazyflie").gains()
    out = tmp_path / "nlp"
    code, text, err = run_cli(capsys, "tune", "--controller", "fotismc", "--vehicle", "crazyflie", "--scenario",
                              "S5", "--horizon", "0.5", "--budget", "12", "--tune", "lam1_pos,ks_pos",
                              "--bound", "ks_pos=1:3", "--no-compile", "--out", out, "--json", "--quiet")
    assert code == 0, err
    res = json.loads(text)
    lo, hi = res["problem"]["bounds"]["lam1_pos"]
    assert (lo, hi) == pytest.approx((start["lam1_pos"] / 10, start["lam1_pos"] * 10))  # centred on the start
    assert res["problem"]["bounds"]["ks_pos"] == [1.0, 3.0] and 1.0 <= res["gains"]["ks_pos"] <= 3.0
    assert res["gains"]["lam2_pos"] == start["lam2_pos"]  # untouched: the shipped crazyflie set
    assert res["cost"] <= res["cost_default"]  # never worse than where it started (true cost)
    assert res["details"]["relative_difference"] <= 1e-9


def test_flight_objective_with_a_tune_subset_keeps_its_other_settings_fixed(capsys, tmp_path):
    """--tune on the flight objective tunes that subset inside the objective's own bounds and leaves its other
    regularisation settings (here the complementary filter's) where the start set has them."""
    from afotis_casadi.control import controllers
    start = controllers.get("fotismc", vehicle="hummingbird").gains()
    out = tmp_path / "ga"
    code, text, err = run_cli(capsys, "tune", "--controller", "fotismc", "--vehicle", "hummingbird", "--method", "ga",
                              "--horizon", "0.3", "--budget", "4", "--pop-size", "4", "--tune", "lam1_pos,fc_att",
                              "--no-compile", "--out", out, "--json", "--quiet")
    assert code == 0, err
    res = json.loads(text)
    assert set(res["problem"]["bounds"]) == {"lam1_pos", "fc_att"} and res["problem"]["bounds"]["fc_att"] == [5, 100]
    assert res["gains"]["fe_att"] == start["fe_att"] == 2.0 and res["gains"]["fe_pos"] == start["fe_pos"]


def test_tune_nlp_failure_is_a_failure(capsys, tmp_path, monkeypatch):
    """An IPOPT error status on every start: exit 2, one line with the status, nothing written, no NaN flood."""
    from afotis_casadi.tuning import nlp

    def nan_gradient(self, z):
        return float("nan"), np.full(len(z), np.nan)
    monkeypatch.setattr(nlp._Objective, "value_and_gradient", nan_gradient)
    out = tmp_path / "never"
    code, text, err = run_cli(capsys, "tune", "--controller", "fotismc", "--vehicle", "crazyflie", "--scenario",
                              "S5", "--horizon", "0.2", "--budget", "20", "--no-compile", "--out", out, "--quiet")
    assert code == 2 and text == ""
    assert err.count("\n") == 1 and "IPOPT failed on every start" in err and "Invalid_Number_Detected" in err
    assert "NaN" not in err.replace("Invalid_Number", "")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_tune_nlp_refuses_the_paper_law_naming_the_alternatives(capsys, tmp_path):
    out = tmp_path / "never"
    code, _, err = run_cli(capsys, "tune", "--controller", "fotismc", "--objective", "paper", "--horizon", "0.2",
                           "--from", "hand", "--no-compile", "--out", out)
    assert code == 2 and err.count("\n") == 1
    assert "delta_pos = 0" in err and "--method ga or --method cmaes" in err
    assert not out.exists()


@pytest.mark.parametrize("args, needle", [
    (["--bound", "k_pos=5:1"], "inverted"),
    (["--tune", "zeta"], "no gain 'zeta'"),
    (["--bound", "zeta=1:2"], "no gain 'zeta'"),
    (["--budget", "0"], "budget must be"),
    (["--budget", "-3"], "budget must be"),
    (["--dask", "tcp://127.0.0.1:9"], "cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'"),
    (["--method", "ga", "--budget", "10"], "at least one population"),
    (["--method", "cmaes", "--pop-size", "1"], "--pop-size must be >= 2"),
    (["--starts", "0"], "--starts must lie in [1, 600]"),
    (["--starts", "100000000"], "--starts must lie in [1, 600] (at most the budget and 1,000)"),
    (["--screen", "1000000000"], "--screen must lie in [0, 600]"),
    (["--method", "nlp", "--saturation", "1"], "time-at-saturation"),
    (["--scenario", "S9"], "unknown scenario 'S9'"),
    (["--bound", "k_pos=1"], "NAME=LO:HI"),
    (["--workers", "0"], "workers must be"),
    (["--prefix", "0.2"], "prefix 0.2 s is not shorter than the runs' horizon 0.2 s"),
    (["--method", "ga", "--prefix", "0.1"], "--method ga takes no --prefix"),
    (["--watch"], "--watch watches the horizon continuation: give --prefix SECONDS with it"),
    (["--method", "cmaes", "--watch"], "--method cmaes takes no --watch"),
    (["--weight", "S1=2"], "--weight S1: no run of that scenario in the objective (its runs: S5, S5-uncertain, "
                           "S5-fast)"),
    (["--weight", "S5=-1"], "--weight expects SCENARIO=W with W a positive number, got 'S5=-1'"),
    (["--weight", "S5=nan"], "got 'S5=nan'"),
    (["--weight", "S5"], "got 'S5'"),
    (["--weight", "S5=2", "--aggregate", "max"], "not with --aggregate max"),
    (["--sigma0", "0.1"], "--sigma0 is CMA-ES's initial step in (0, 1]; got 0.1 with --method nlp"),
    (["--method", "cmaes", "--sigma0", "2"], "got 2 with --method cmaes"),
    (["--saturation-limit", "0.01"], "--saturation-limit bounds the time at a limit"),
    (["--method", "cmaes", "--saturation-limit", "1.5"], "saturation limit must be a fraction of time in [0, 1), "
                                                          "got 1.5"),
])
def test_tune_bad_input_one_line_nothing_written(capsys, tmp_path, args, needle):
    out = tmp_path / "never"
    code, text, err = run_cli(capsys, "tune", "--controller", "fotismc", "--vehicle", "crazyflie", "--horizon",
                              "0.2", "--no-compile", "--out", out, *args)
    assert code == 2
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_gains_file_of_another_controller_is_refused(capsys, tmp_path):
    f = tmp_path / "g.json"
    f.write_text(json.dumps({"controller": "fotismc", "gains": {"lam1_pos": 2.0}}))
    code, _, err = run_cli(capsys, "simulate", "--controller", "smc", "--gains", f, "--duration", "0.1")
    assert code == 2 and "holds gains of 'fotismc', not of 'smc'" in err


def test_run_weights_and_saturation_limit_reach_the_cost(capsys, tmp_path):
    """--weight S=W weighs S's runs in the objective's mean; --saturation-limit makes the saturation term a
    hinge: the tuned set's recorded cost is its runs' costs recomputed that way."""
    from afotis_casadi.sim import batch
    out = tmp_path / "cma"
    code, text, err = run_cli(capsys, "tune", "--controller", "fotismc", "--vehicle", "crazyflie", "--horizon",
                              "0.3", "--method", "cmaes", "--budget", "8", "--pop-size", "4", "--sigma0", "0.05",
                              "--weight", "S5-fast=3", "--saturation-limit", "0.004", "--no-compile", "--out", out,
                              "--json", "--quiet")
    assert code == 0, err
    res = json.loads(text)
    p = res["problem"]
    assert p["weights"] == [3.0 if s == "S5-fast" else 1.0 for s, _ in p["runs"]]
    assert p["saturation_limit"] == 0.004 and res["details"]["sigma0"] == 0.05
    jobs = [batch.Job.make("fotismc", s, seed, res["gains"], duration=0.3, effort=p["effort"], vehicle="crazyflie",
                           chatter=p["chatter"], saturation=p["saturation"], chatter_limit=p["chatter_limit"],
                           saturation_limit=0.004) for s, seed in p["runs"]]
    costs = np.array([batch.run_job(j).cost for j in jobs])
    w = np.array(p["weights"])
    assert res["cost"] == pytest.approx(float(w @ costs / w.sum()), rel=1e-12)


@pytest.mark.parametrize("args, msg", [
    (["--protocol", "deployed", "--vehicle", "crazyflie"], "drop --vehicle and --methods"),
    (["--protocol", "deployed", "--methods", "ga"], "drop --vehicle and --methods"),
    (["--budget", "100"], "with --protocol deployed"),
    (["--protocol", "deployed", "--budget", "0"], "a positive number of gain sets"),
])
def test_retune_protocol_errors_name_the_bad_value(args, msg, capsys, tmp_path):
    from afotis_casadi.cli import main
    assert main(["retune", "--out", str(tmp_path / "o"), *args]) == 2
    assert msg in capsys.readouterr().err


def test_tune_reports_a_result_on_its_bound(tmp_path, capsys):
    """`afotis tune` with a box that stops λ1 (the cost wants it larger) says so, and result.json has it."""
    from afotis_casadi.cli import main
    out = tmp_path / "t"
    assert main(["tune", "--controller", "fotismc", "--method", "nlp", "--objective", "paper", "--horizon", "1",
                 "--tune", "lam1_pos,ks_pos", "--bound", "lam1_pos=0.1:0.2", "--budget", "20", "--out", str(out),
                 "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "on its upper bound: lam1_pos = 0.2 (--bound); the cost falls beyond it" in text
    act = json.loads((out / "result.json").read_text())["details"]["active_bounds"]
    assert [(a["name"], a["side"], a["slope"]) for a in act] == [("lam1_pos", "upper", "outward")]
