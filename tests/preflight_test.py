"""The software-in-the-loop flight and codegen's preflight (issue 27, item 3)."""
import json

import casadi as ca
import numpy as np
import pytest

from afotis_casadi import codegen
from afotis_casadi.cli import main
from afotis_casadi.codegen import preflight, sil
from afotis_casadi.control import controllers
from afotis_casadi.model import plant, references, scenarios, vehicles
from afotis_casadi.sim import simulate

CF = vehicles.params("crazyflie")


def test_the_loop_around_an_external_controller_is_the_simulators_loop():
    """The twin of the generated code flown through sil's loop (Python: hold, delay line, noise) gives the
    simulator's S5 run (the same loop inside one CasADi graph) to rounding."""
    sc = scenarios.get("S5")
    c = controllers.get("afotismc", vehicle="crazyflie")
    ref = references.builtin(sc.reference)
    r = simulate.Simulator(c, ref, h=1e-3, params=CF, loop=sc.loop, ground=sc.ground_effect).run(
        duration=3.0, disturbances=sc.with_seed(4))
    twin = codegen.CasadiController(c, params=CF, h=sc.loop.control_period)
    fl = sil.closed_loop(twin, ref, sc.with_seed(4), duration=3.0, h=1e-3, params=CF, loop=sc.loop,
                         ground=sc.ground_effect)
    assert fl.period == 0.002 and fl.ticks[1] == 2
    assert np.abs(fl.inputs - r.U).max() < 1e-9 * np.abs(r.U).max()
    r_d = ref.evaluate(fl.t)[0]
    assert np.abs(fl.states[:, 0:3] - r_d[:, 0:3] - r.errors[:, 0:3]).max() < 1e-9  # e = x − x_d


def test_euler_torques_invert_body_moments():
    x, U, p = ca.SX.sym("x", 12), ca.SX.sym("U", 4), ca.SX.sym("p", plant.N_PARAM)
    f = ca.Function("f", [x, U, p], [plant.euler_torques(x, plant.body_moments(x, U, p), p)])
    rng = np.random.default_rng(3)
    for _ in range(20):
        xs, us = rng.normal(size=12) * 0.6, rng.normal(size=4) * 0.01
        got = np.array(f(xs, us, CF.vector())).ravel()
        assert np.allclose(got, us, rtol=1e-12, atol=1e-15)


def test_body_moments_through_the_rigid_body_fly_as_the_euler_model_without_rotor_lag():
    """Without rotor dynamics, a controller outputting body moments on the rigid-body model flies exactly
    the Euler-torque controller on derivations/01's model (the map and its inverse cancel). The rotor range is
    left out too: the allocation acts on the moments it is sent, so where it cuts, Euler torques and body
    moments are cut differently."""
    import dataclasses
    p = dataclasses.replace(CF, tau_m=None, omega_max=None)
    c = controllers.get("fotismc", vehicle="crazyflie")
    ref = references.builtin("AGILE")
    g = {"antiwindup": 0.0}  # (a hold is a jump: the map's round trip, a rounding, would move where it starts)
    a = sil.closed_loop(codegen.CasadiController(c, gains=g, params=p), ref, duration=3.0, params=p)
    b = sil.closed_loop(codegen.CasadiController(c, gains=g, params=p, moments="body"), ref, duration=3.0, params=p,
                        moments="body")
    assert np.abs(a.states - b.states).max() < 1e-9 and np.abs(a.states[:, 0] - a.states[0, 0]).max() > 0.1


def test_a_limit_cycling_design_is_refused_by_its_hover():
    """Weak attitude surfaces (λ1 = 5 instead of 39) wobble in hover under S5's sensor noise: ±0.5 rad with a
    chattering index far below the 2 /s bound, so only the hover check names it (without the complementary
    filter of the angles: with it this design falls over, which S5 names too)."""
    c = controllers.get("fotismc", vehicle="crazyflie")
    twin = codegen.CasadiController(c, gains={"lam1_att": 5.0, "fe_pos": 0.0, "fe_att": 0.0}, params=CF, h=0.002,
                                    moments="body")
    res = preflight.fly(twin, c, CF, 0.002, "body")
    hover = next(r for r in res.runs if r["case"] == "hover")
    assert hover["chattering"] < preflight.BOUNDS["chattering"]
    assert hover["tilt_std"] > 5 * preflight.BOUNDS["hover_tilt_std"]
    assert not res.passed and any(f.startswith("hover: the tilt wanders") for f in res.failures)
    shipped = preflight.fly(codegen.CasadiController(c, params=CF, h=0.002, moments="body"), c, CF, 0.002, "body")
    assert shipped.passed, shipped.failures
    assert next(r for r in shipped.runs if r["case"] == "hover")["tilt_std"] < preflight.BOUNDS["hover_tilt_std"]


def test_codegen_refuses_the_hand_set_on_the_crazyflie_and_passes_the_shipped_one(tmp_path, capsys):
    bad = tmp_path / "bad"
    assert main(["codegen", "--controller", "afotismc", "--target", "crazyflie", "--gain-set", "hand",
                 "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "preflight failed on S5: S5 seed 0: " in err[0] and "--no-preflight" in err[0]
    assert not bad.exists() and list(tmp_path.iterdir()) == []
    # the generated C commands body moments: the refusal names the tuning of that loop
    assert "`afotis tune --controller afotismc --vehicle crazyflie --moments body` tunes the loop" in err[0]

    good = tmp_path / "good"
    assert main(["codegen", "--controller", "afotismc", "--target", "crazyflie", "--out", str(good)]) == 0
    rec = json.loads((good / "controller.json").read_text())["preflight"]
    assert rec["passed"] and rec["scenario"] == "S5" and {r["seed"] for r in rec["runs"] if r["case"] == "S5"} == {0, 1, 2}
    assert [r["case"] for r in rec["runs"]][3:] == ["hover", "stop", "velocity", "yaw180"]
    for r in rec["runs"]:
        assert r["diverged"] is None and r["chattering"] <= 2.0 and r["khat_at_cap"] == 0.0
        assert r["sink"] <= 0.3
    ci = max(r["chattering"] for r in rec["runs"])
    assert f"{ci:.3g} /s" in (good / "README.md").read_text()
    assert "passed" in (good / "src" / "afotis_ctrl.h").read_text().split("preflight", 1)[1].split("\n")[0]


def test_no_preflight_is_stated_where_the_code_is(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["codegen", "--controller", "afotismc", "--target", "crazyflie", "--gain-set", "hand",
                 "--no-preflight", "--out", str(out)]) == 0
    assert json.loads((out / "controller.json").read_text())["preflight"] == {"flown": False, "why": "--no-preflight"}
    assert "NOT FLOWN" in (out / "README.md").read_text()
    assert "NOT FLOWN: generated with --no-preflight" in (out / "src" / "afotis_ctrl.h").read_text()
    assert "preflight: NOT FLOWN" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["smc", "fogsmc"])
def test_the_paper_sign_laws_are_refused_for_their_chattering(name):
    """The paper's conventional SMC and FOGSMC sets switch at the control rate on S1: refused, as chattering."""
    c = controllers.get(name)
    res = preflight.fly(codegen.CasadiController(c), c, vehicles.params("paper"), 1e-3, "euler")
    s1 = next(r for r in res.runs if r["case"] == "S1")
    assert s1["chattering"] > 10 and res.failures[0].startswith("S1 seed 0: U")
    assert "afotis tune" not in preflight.refusal(res) and "--no-preflight" in preflight.refusal(res)
