"""Generated controllers with runtime gains and a log: the C with a gain changed mid-flight equals its CasADi
twin bit for bit (double), a set is checked against each gain's domain exactly as the Python check is, the
derived values equal the baked law's, and bad requests are refused naming the value."""
import json
import shutil

import numpy as np
import pytest

from afotis_casadi import codegen
from afotis_casadi.cli import main
from afotis_casadi.control import controllers
from afotis_casadi.errors import ParameterError
from afotis_casadi.model import vehicles

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                                reason="needs gcc and make")
CF = vehicles.params("crazyflie")
#: the default runtime gains and a fractional order and exponent (their change reshapes the operators)
TUNABLE = codegen.default_tunable(controllers.get("afotismc")) + ("alpha_att", "gamma_pos")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("rg") / "c"
    codegen.generate(controllers.get("afotismc", vehicle="crazyflie"), out, h=0.002, params=CF, moments="body",
                     tunable=TUNABLE, log=True)
    codegen.build(out, "shared", cflags="-std=c99 -O2 -Wall -Wextra -Werror -pedantic")
    return out


def _states(n, seed=0):
    rng = np.random.default_rng(seed)
    x = np.array([0.1, 0.2, 0.9, 0.05, -0.03, 0.2, 0.1, 0.0, 0.2, 0.1, 0.1, 0.1])
    return x + 0.05 * rng.standard_normal((n, 12)), np.tile([0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0], (n, 1))


def test_gain_change_mid_flight_is_bit_identical_to_the_twin(folder):
    c = controllers.get("afotismc", vehicle="crazyflie")
    cc = codegen.CompiledController(folder)
    tw = codegen.CasadiController(c, params=CF, h=0.002, moments="body", tunable=TUNABLE, log=True)
    assert cc.tunable == tw.tunable == TUNABLE
    assert cc.gains == pytest.approx(tw.gains, rel=0, abs=0)
    X, R = _states(300)
    new = {"lam1_pos": 2.5, "ks_att": 3.0, "alpha_att": 0.3, "gamma_pos": 0.5}
    mem_before = None
    for k in range(300):
        if k == 150:
            mem_before = cc.memory
            assert cc.set_gains(new) == (0, None)
            tw.set_gains(new)
            assert np.array_equal(cc.memory, mem_before)  # a gain change keeps the law's memory
        (a, sa), (b, sb) = cc.step(X[k], R[k]), tw.step(X[k], R[k])
        assert sa == sb == 0 and np.array_equal(a, b) and np.array_equal(cc.memory, tw.memory)
        assert [cc.log[n] for n in tw.log_names] == [tw.log[n] for n in tw.log_names]
    assert cc.gains["lam1_pos"] == 2.5
    # the logged k̂ is the memory's k̂ after the step
    off = dict(zip([n for n, _ in tw.fns.layout], np.cumsum([0] + [s for _, s in tw.fns.layout])))
    assert cc.log["khat_x"] == cc.memory[off["khat_pos"]] and cc.log["khat_psi"] == cc.memory[off["khat_att"] + 2]


def test_runtime_gains_fly_the_baked_law(folder):
    """theta at the generated gains gives the baked law's commands to rounding (the baked law folds the gains'
    arithmetic at generation)."""
    c = controllers.get("afotismc", vehicle="crazyflie")
    tw = codegen.CasadiController(c, params=CF, h=0.002, moments="body", tunable=TUNABLE)
    baked = codegen.CasadiController(c, params=CF, h=0.002, moments="body")
    X, R = _states(200, seed=1)
    for k in range(200):
        (a, _), (b, _) = tw.step(X[k], R[k]), baked.step(X[k], R[k])
        assert np.max(np.abs(a - b)) <= 1e-12 * (1 + np.max(np.abs(b)))


def test_domains_are_checked_in_c_as_in_python(folder):
    """Each gain at its domain's edges and just inside: the C refuses what the Python check refuses, names the
    first bad gain, and changes nothing then."""
    c = controllers.get("afotismc", vehicle="crazyflie")
    cc = codegen.CompiledController(folder)
    tw = codegen.CasadiController(c, params=CF, h=0.002, moments="body", tunable=TUNABLE)
    before = cc.gains
    for ctl in (cc, tw):  # a name that is not a runtime gain is refused by name, by both
        with pytest.raises(ParameterError, match="'alpha_pos' is not a runtime gain"):
            ctl.set_gains({"alpha_pos": 0.5})
    for i, d in enumerate(tw.fns.domains):
        upper = d.upper if np.isfinite(d.upper) else 1e300
        for v in (d.lower, d.lower - 1.0, np.nextafter(d.lower, np.inf), upper, np.nextafter(upper, -np.inf),
                  float("nan"), float("inf")):
            try:
                tw.set_gains({d.name: v})
                ok = True
            except ParameterError as e:
                ok = False
                assert d.name in str(e)
            st, which = cc.set_gains({d.name: v})
            assert (st == 0) == ok, (d.name, v)
            if not ok:
                assert st == 4 and which == i and cc.gains == before
            cc.set_gains(before)
            tw.set_gains(before)


def test_metadata_and_header_state_the_runtime_gains(folder):
    meta = json.loads((folder / "controller.json").read_text())
    c = controllers.get("afotismc", vehicle="crazyflie")
    shipped = c.gains()
    assert [g["name"] for g in meta["runtime_gains"]] == list(TUNABLE)
    assert all(g["value"] == shipped[g["name"]] for g in meta["runtime_gains"])
    header = (folder / "afotis_ctrl.h").read_text()
    assert f"#define AFOTIS_N_GAINS {len(meta['runtime_gains'])}" in header
    assert f"#define AFOTIS_N_LOG {len(meta['log'])}" in header
    assert meta["log"][:6] == ["s_x", "s_y", "s_z", "s_phi", "s_theta", "s_psi"]


@pytest.mark.parametrize("tunable, needle", [
    ("lam1_pos,nope", "has no gain 'nope'"),
    ("fc_pos", "fc_pos is a switch"),
    ("ks_pos,ks_pos", "names a gain twice"),
])
def test_bad_tunable_is_refused_before_anything_is_written(tmp_path, capsys, tunable, needle):
    code = main(["codegen", "--controller", "afotismc", "--tunable", tunable, "--no-preflight",
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_default_runtime_gains_leave_orders_and_exponents_baked():
    """The default set is what tuning adjusts, but for the switches and the orders and exponents (domain within
    (0, 1]), which reshape the operators."""
    for name in ("smc", "fogsmc", "fotismc", "afotismc"):
        c = controllers.get(name)
        specs = dict(c.gain_specs())
        d = codegen.default_tunable(c)
        assert d and all(specs[n].tunable and not specs[n].switch and specs[n].upper > 1 for n in d)
        assert set(d) | {n for n, s in specs.items() if s.upper <= 1 or s.switch or not s.tunable} == set(specs)


def test_a_law_without_runtime_gains_keeps_its_api(tmp_path):
    out = codegen.generate(controllers.get("smc"), tmp_path / "c")
    header = (out / "afotis_ctrl.h").read_text()
    assert "set_gains" not in header and "N_LOG" not in header
    assert json.loads((out / "controller.json").read_text())["runtime_gains"] == []
