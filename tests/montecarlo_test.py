"""`afotis montecarlo` (issue 16): same numbers on every backend, a summary that is its CSV's, atomic output."""
import json
import math

import numpy as np
import pytest
from cli_test import run_cli

from afotis_casadi.control import controllers
from afotis_casadi.model import references, scenarios
from afotis_casadi.sim import batch, montecarlo, simulate

SEEDS = (3, 4, 5, 6)


def _same(a, b):
    """Rows equal entry by entry, NaN (a sliding variable that never reached its layer) equal to NaN."""
    return len(a) == len(b) and all(
        ra.keys() == rb.keys() and all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
                                       for x, y in ((ra[k], rb[k]) for k in ra))
        for ra, rb in zip(a, b))


@pytest.fixture(scope="module")
def serial_rows():
    return montecarlo.montecarlo_response("fotismc", "S2", SEEDS, duration=2.0)


def test_rows_are_the_metrics_of_a_direct_simulation(serial_rows):
    r = simulate.Simulator(controllers.get("fotismc"), references.r155()).run(
        duration=2.0, disturbances=scenarios.get("S2").with_seed(5))
    row = next(x for x in serial_rows if x["seed"] == 5)
    iae = np.sum(np.abs(r.errors), axis=0) * r.h
    assert row["IAE_position"] == pytest.approx(float(np.sum(iae[:3])), rel=1e-12)
    assert row["IAE_psi"] == pytest.approx(float(iae[5]), rel=1e-12)
    assert not row["diverged"]


def test_processes_and_dask_give_the_serial_numbers(serial_rows):
    with batch.Evaluator(workers=2) as ev:
        par = montecarlo.montecarlo_response("fotismc", "S2", SEEDS, duration=2.0, evaluator=ev)
    assert _same(par, serial_rows)
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster:
        with batch.Evaluator(dask=cluster.scheduler_address) as ev:
            dk = montecarlo.montecarlo_response("fotismc", "S2", SEEDS, duration=2.0, evaluator=ev)
    assert _same(dk, serial_rows)  # two threads in one worker: one simulator per thread


def test_cli_summary_is_a_recomputation_from_results_csv(tmp_path, capsys):
    out = tmp_path / "mc"
    code, text, err = run_cli(capsys, "montecarlo", "--controller", "fotismc", "--scenario", "S2", "--n-seeds", "4",
                              "--first-seed", "3", "--duration", "2", "--workers", "1", "--out", str(out), "--json")
    assert code == 0, err
    summary = json.loads(text)
    rows = montecarlo.read_csv(out / "results.csv")
    assert [r["seed"] for r in rows] == list(SEEDS)
    assert json.loads((out / "summary.json").read_text())["metrics"] == summary["metrics"]
    for c in montecarlo.COLUMNS:
        v = np.array([r[c] for r in rows if not r["diverged"]])
        v = v[np.isfinite(v)]
        s = summary["metrics"][c]
        if v.size:
            assert s["median"] == pytest.approx(np.median(v), rel=1e-12, abs=0)
            assert s["max"] == v.max() and s["n"] == v.size
            assert s["p5"] <= s["median"] <= s["p95"] <= s["max"]
        else:
            assert math.isnan(s["median"]) and s["n"] == 0
    assert (out / "histograms.png").stat().st_size > 0 and (out / "boxplots.png").stat().st_size > 0
    assert "ETA" not in text  # progress goes to stderr, the JSON to stdout


def test_a_diverging_seed_is_listed_not_fatal(tmp_path):
    rows = montecarlo.montecarlo_response("smc", "S2", (0, 1), duration=3.0, gains={"lam_att": 1e-3, "k_att": 1e-3})
    summary = montecarlo.summarise(rows)
    assert len(summary["diverged"]) == 2 and all("diverged" in d["message"] or "t =" in d["message"]
                                                 for d in summary["diverged"])
    assert summary["metrics"]["IAE_position"]["n"] == 0


def test_rerun_replaces_the_folder_whole(tmp_path, capsys):
    out = tmp_path / "mc"
    argv = ["montecarlo", "--controller", "smc", "--n-seeds", "2", "--duration", "1", "--workers", "1",
            "--no-plots", "--out", str(out), "--quiet"]
    assert run_cli(capsys, *argv)[0] == 0
    (out / "stale.png").write_text("old")  # e.g. the figures of an earlier run with plots
    code, _, err = run_cli(capsys, *argv)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == [".afotis-output", "results.csv", "summary.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc"]  # no temporary sibling left


@pytest.mark.parametrize("args, needle", [
    (["--n-seeds", "0"], "expected a positive integer, got '0'"),
    (["--n-seeds", "2", "--scenario", "S9"], "unknown scenario 'S9'"),
    (["--n-seeds", "2", "--controller", "nope"], "unknown controller 'nope'"),
    (["--n-seeds", "2", "--vehicle", "zeppelin"], "unknown vehicle 'zeppelin'"),
])
def test_bad_input_is_one_line(tmp_path, capsys, args, needle):
    argv = ["montecarlo", "--out", str(tmp_path / "o")] + (["--controller", "smc"] if "--controller" not in args else [])
    code, _, err = run_cli(capsys, *argv, *args)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()
