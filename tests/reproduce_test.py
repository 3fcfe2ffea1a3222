"""`afotis reproduce --quick`: the report's numbers are what `afotis simulate --json` gives; verdict rules."""
import json
import re
from pathlib import Path

import pytest

from afotis_casadi.cli import main
from afotis_casadi.report import claims, markdown

#: a user's design flown beside the paper's four (issue 17)
DESIGN = f"{Path(__file__).resolve().parent.parent / 'examples' / 'designs' / 'integral_smc.py'}:make"


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    assert main(["reproduce", "--quick", "--out", str(out), "--workers", "2", "--quiet", "--controllers", DESIGN]) == 0
    return out


def _simulate(capsys, *args):
    capsys.readouterr()
    assert main(["simulate", "--json", "--quiet", "--jit", *args]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("scenario, controller, seed, extra", [
    ("S1", "afotismc", 0, ["--duration", "20"]),
    ("S2", "smc", 3, ["--duration", "20"]),
    ("S1", DESIGN, 0, ["--duration", "20"]),
    ("S2", DESIGN, 2, ["--duration", "20"]),
    ("S2", "fogsmc", 1, ["--duration", "20"]),
    ("S3-GE", "fotismc", 0, ["--duration", "15", "--ground-effect"]),
    ("S4", "afotismc:alpha=0.9", 0, ["--duration", "15", "--ground-effect", "--gain", "alpha_pos=0.9",
                                     "--gain", "alpha_att=0.9"]),
])
def test_report_numbers_equal_simulate_json(quick_report, capsys, scenario, controller, seed, extra):
    res = json.loads((quick_report / "results.json").read_text())
    run = next(r for r in res["runs"] if r["scenario"] == scenario and r["controller"] == controller
               and r["seed"] == seed)
    scen = {"S3-GE": "S3", "S4": "S3"}.get(scenario, scenario)
    sim = _simulate(capsys, "--scenario", scen, "--controller", controller.split(":")[0] if scenario == "S4" else controller, "--seed", str(seed), *extra)
    for k in sim["IAE"]:
        assert sim["IAE"][k] == pytest.approx(run["IAE"][k], rel=1e-12)
    for k in sim["ISI"]:
        assert sim["ISI"][k] == pytest.approx(run["ISI"][k], rel=1e-12)


def test_report_tables_show_the_campaign_numbers(quick_report, capsys):
    text = (quick_report / "report.md").read_text()
    res = json.loads((quick_report / "results.json").read_text())
    # the S1 table row of AFOTISMC, as printed, against an independent `simulate` run
    sim = _simulate(capsys, "--scenario", "S1", "--controller", "afotismc", "--duration", "20")
    s1 = text[text.index("## S1 —"):]  # (the protocol table above has rows per controller too)
    row = next(l for l in s1.splitlines() if l.startswith("| afotismc |"))
    cells = [c.strip() for c in row.strip("|").split("|")][1:]
    expected = [f"{sim['IAE'][c]:.4g}" for c in ("x", "y", "z", "phi", "theta", "psi")] + \
               [f"{sim['ISI'][u]:.4g}" for u in ("U1", "U2", "U3", "U4")]
    assert cells == expected
    # every figure the report links exists
    for link in re.findall(r"\]\((figures/[^)]+)\)", text):
        assert (quick_report / link).exists(), link
    assert len(res["S2"]["afotismc"]["samples"]["IAE"]["x"]) == 4
    assert f"| {DESIGN} |" in text and DESIGN in res["S1"]  # the design has its rows
    for cl in claims.CLAIMS:
        assert cl.id in text


def test_median_and_p95_are_those_of_the_samples(quick_report):
    import numpy as np
    res = json.loads((quick_report / "results.json").read_text())
    for v in res["S2"].values():
        xs = v["samples"]["IAE"]["psi"]
        assert v["median"]["IAE"]["psi"] == pytest.approx(float(np.median(xs)), rel=1e-12)
        assert v["p95"]["IAE"]["psi"] == pytest.approx(float(np.percentile(xs, 95)), rel=1e-12)


def test_report_results_json_and_code_give_the_same_verdicts(quick_report):
    """Every claim's verdict in report.md is the one in results.json, which is the rule applied afresh to the
    campaign's numbers in results.json."""
    from afotis_casadi.report import claims
    res = json.loads((quick_report / "results.json").read_text())
    text = (quick_report / "report.md").read_text()
    got = {(r["id"], r["scenario"]): r for r in res["conclusions"]["claims"]}
    s5 = [f"S5 {v}" for v in res["S5"]]
    assert len(got) == (2 + len(s5)) * len(claims.CLAIMS) and s5
    from afotis_casadi.report import failures
    failed = failures.campaign_failures(res, 12.0)
    assert json.loads(json.dumps(failed)) == res["conclusions"]["failures"]
    for scen in ("S1", "S2", *s5):
        for r in claims.judge(res, scen, failed):
            assert got[(r["id"], scen)]["verdict"] == r["verdict"]
            if r["margin_pp"] is None:
                assert got[(r["id"], scen)]["margin_pp"] is None
            else:
                assert got[(r["id"], scen)]["margin_pp"] == pytest.approx(r["margin_pp"], rel=1e-12)
            if scen != "S1":  # each interval's estimate is the measured change itself
                for (k, v), (k2, iv) in zip(r["measured"], got[(r["id"], scen)]["intervals"]):
                    assert k == k2 and (iv is None or (iv["estimate"] == pytest.approx(v, rel=1e-9)
                                                       and iv["low"] <= iv["estimate"] <= iv["high"]))
    for cl in claims.CLAIMS:
        row = next(l for l in text.splitlines() if l.startswith(f"| {cl.id} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[4].startswith(f"**{got[(cl.id, 'S1')]['verdict']}**"), cells
        assert cells[6].startswith(f"**{got[(cl.id, 'S2')]['verdict']}**"), cells
    sc = res["conclusions"]["scenario_claims"]
    chat, _ = claims.chattering_verdict(res)
    assert sc["chattering"]["word"] == chat.word
    assert f"**Eliminates chattering: {chat.word}**" in text
    # the quick run flies S5 on the paper's vehicle, where the S1 sets chatter: the claim cannot be reproduced
    assert res["S5"]["paper"]["afotismc"]["median"]["chattering_torques"] > 1.0
    assert chat.word == "does not hold" and "S5 paper" in chat.detail
    assert sc["khat"]["word"] == claims.khat_verdict(markdown.khat_places(res)).word


@pytest.mark.parametrize("vehicle, controller, seed", [("crazyflie", "fotismc", 1), ("hummingbird", "afotismc", 0),
                                                       ("paper", "smc", 1)])
def test_s5_section_numbers_equal_simulate_json(quick_report, capsys, vehicle, controller, seed):
    import numpy as np
    res = json.loads((quick_report / "results.json").read_text())
    entry = res["S5"][vehicle][controller]
    run = entry["runs"][str(seed)]
    sim = _simulate(capsys, "--scenario", "S5", "--vehicle", vehicle, "--controller", controller, "--seed", str(seed),
                    "--duration", "12")
    for k in sim["IAE"]:
        assert sim["IAE"][k] == pytest.approx(run["IAE"][k], rel=1e-12)
    for u in ("U2", "U3", "U4"):
        assert sim["chattering"]["index"][u] == pytest.approx(run["chattering"]["index"][u], rel=1e-12)
    ok = [r for r in entry["runs"].values() if not r["diverged"]]
    if ok:
        pos = [sum(r["IAE"][c] for c in ("x", "y", "z")) for r in ok]
        assert entry["median"]["IAE_position"] == pytest.approx(float(np.median(pos)), rel=1e-12)
    text = (quick_report / "report.md").read_text()
    assert "## S5 — real vehicles" in text
    assert any(l.startswith(f"| {vehicle} | {controller} |") for l in text.splitlines())


def test_figure_helpers_tell_the_truth(monkeypatch, tmp_path):
    """The inputs figure's legend carries derivations/09's index (metrics.chattering), the min/max envelope bounds the
    series it draws, and the S2 title says "no run diverged" when none did, and names the failed runs."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from afotis_casadi.control import controllers
    from afotis_casadi.model import references, scenarios
    from afotis_casadi.report import report_figures
    from afotis_casadi.sim import metrics, simulate
    r = simulate.Simulator(controllers.get("fogsmc"), references.r155()).run(
        duration=3.0, disturbances=scenarios.get("S1").with_seed(0))
    ch = metrics.chattering(r)
    labels = []
    monkeypatch.setattr(report_figures, "_save", lambda fig, path: labels.extend(
        t.get_text() for a in fig.axes if a.get_legend() for t in a.get_legend().get_texts()) or plt.close(fig))
    report_figures.inputs_figure({"fogsmc": r}, tmp_path / "inputs.png")
    assert labels == [f"fogsmc (CI {ch['index'][u]:.3g} /s)" for u in ("U1", "U2", "U3", "U4")]
    fig, ax = plt.subplots()
    report_figures._envelope(ax, r.t, np.asarray(r["U2"]), bins=100)
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert band.min() == pytest.approx(np.min(r["U2"][:len(r.t) // 100 * 100]))
    assert band.max() == pytest.approx(np.max(r["U2"][:len(r.t) // 100 * 100]))
    plt.close(fig)
    s2 = {c: {"samples": {"IAE": {k: [1.0, 2.0] for k in ("x", "y", "z", "psi")},
                          "ISI": {u: [1.0, 2.0] for u in ("U1", "U2", "U3", "U4")}}, "diverged": []}
          for c in ("smc", "afotismc")}
    titles = []
    monkeypatch.setattr(report_figures, "_save", lambda fig, path: titles.append(fig._suptitle.get_text()) or
                        plt.close(fig))
    report_figures.distribution_figure(s2, tmp_path / "a.png")
    s2["smc"]["diverged"] = [3, 7]
    report_figures.distribution_figure(s2, tmp_path / "b.png")
    assert "no run diverged" in titles[0] and "diverged runs left out: smc 2" in titles[1]
    s2["smc"]["diverged"] = []
    report_figures.distribution_figure(s2, tmp_path / "c.png", {"smc": 65, "afotismc": 0})
    assert "no run diverged; failed runs" in titles[2] and "smc 65" in titles[2] and "afotismc" not in titles[2]


def test_results_record_their_environment_quick_flag_and_one_wall(quick_report):
    """results.json says what ran (package, commit or "not a git checkout", libraries, compiler, command) and
    that the run was shortened; every verdict cell of the report says so too; one wall time in both."""
    import casadi
    import numpy as np
    res = json.loads((quick_report / "results.json").read_text())
    env = res["environment"]
    assert env["casadi"] == casadi.__version__ and env["numpy"] == np.__version__
    assert env["command"].startswith("afotis reproduce --quick") and env["compiler"] and env["python"]
    assert env["commit"] == "not a git checkout" or re.fullmatch(r"[0-9a-f]{40}(\+dirty)?", env["commit"])
    assert res["quick"] is True and res["conclusions"]["quick"] is True
    text = (quick_report / "report.md").read_text()
    for cl in claims.CLAIMS:
        row = next(l for l in text.splitlines() if l.startswith(f"| {cl.id} |"))
        assert row.count(markdown.SHORTENED) == 2
    assert f"Wall time: {res['wall_s']:.1f} s" in text
    assert "## Failed runs" in text and ("No run failed" in text) != bool(
        [e for by in res["conclusions"]["failures"].values() for e in by.values() if e["failed"]])


def test_protocol_and_ablation_runs_equal_simulate_json(quick_report, capsys):
    """Each protocol's S1 row is `simulate` with that protocol's gain set, and an ablation variant's S1 row is
    `simulate` with the deployed set and the variant's overrides; a variant's change against the whole law
    is the reduction of the numbers in results.json, with an interval around it."""
    from afotis_casadi.report import reproduce
    res = json.loads((quick_report / "results.json").read_text())
    for name, gs in reproduce.PROTOCOLS.items():
        sim = _simulate(capsys, "--scenario", "S1", "--controller", "fogsmc", "--gain-set", gs, "--duration", "20")
        assert res["protocols"][name]["S1"]["fogsmc"]["IAE"] == pytest.approx(sim["IAE"], rel=1e-12)
    label = "no disturbance feed-in"
    sim = _simulate(capsys, "--scenario", "S1", "--controller", "afotismc", "--gain-set", "deployed", "--duration",
                    "20", "--gain", "dc_pos=0", "--gain", "dc_att=0")
    assert res["ablation"][label]["S1"]["IAE"] == pytest.approx(sim["IAE"], rel=1e-12)
    full, var = res["ablation"]["AFOTISMC"]["S2"]["median"]["IAE"], res["ablation"][label]["S2"]["median"]["IAE"]
    iv = res["conclusions"]["ablation"][label]["changes_vs_full"]["S2 position"]
    want = claims.reduction(sum(var[c] for c in "xyz"), sum(full[c] for c in "xyz"))
    assert iv["estimate"] == pytest.approx(want, rel=1e-9) and iv["low"] <= iv["estimate"] <= iv["high"]
    text = (quick_report / "report.md").read_text()
    assert "## The claims under two protocols" in text and "## Ablation" in text and "## Protocol" in text
