"""The Python examples of the docs run as written and do what their text says."""
import re
from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
DOCS = Path(__file__).resolve().parent.parent / "docs"


def _blocks(page):
    return re.findall(r"```python\n(.*?)```", (DOCS / page).read_text(), re.S)


def _run(page, i, **given):
    ns = dict(given)
    exec(compile(_blocks(page)[i], f"{page}[{i}]", "exec"), ns)
    return ns


def test_python_page_flies_s1_and_reads_signals_by_name():
    ns = _run("python.md", 0)
    res = ns["res"]
    assert res.t[-1] == pytest.approx(155.0 - res.h) and np.all(np.isfinite(res["s_z"]))
    assert res["U1"].shape == res.t.shape
    m = ns["m"]
    assert m.iae_position == pytest.approx(sum(m.IAE[c] for c in "xyz")) and m.to_dict().keys() == set(m)


def test_python_page_derives_the_sat_law_it_prints():
    import casadi as ca
    sym = _run("python.md", 1)["sym"]
    names = {v.name() for v in ca.symvar(ca.vec(sym.law.u))}
    assert {"lam", "k", "eps", "edot_0", "qdd_d_0", "f_0", "g_0"} <= names  # (q̈d − f − λė − k sat(s/ε))/g
    law, ctx, *_ = sym
    assert law is sym.law and ctx is sym.ctx


def test_controllers_page_declares_a_flyable_design():
    make = _run("controllers.md", 0)["make"]
    c = make()
    assert {"kappa_pos", "kappa_att", "lam_pos"} <= set(c.gain_names)


def test_derive_page_applies_the_operators_to_a_signal():
    signal = np.sin(np.arange(2000) * 1e-3)
    ns = _run("derive.md", 0, signal=signal)
    assert ns["y"].shape == signal.shape and ns["op"].function().n_out() == 2


@pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="needs gcc")
def test_python_page_sets_runtime_gains_and_reads_the_log(tmp_path, monkeypatch):
    """The runtime-gains example: the compiled controller and its twin take the same gain, then the same step
    gives the same command bit for bit, and the log's k̂ is the memory's."""
    monkeypatch.chdir(tmp_path)
    x = np.array([0.1, 0.2, 0.9, 0.05, -0.03, 0.2, 0.1, 0.0, 0.2, 0.1, 0.1, 0.1])
    ref = np.array([0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    ns = _run("python.md", 2, x=x, ref=ref)
    c, twin = ns["c"], ns["twin"]
    assert (ns["status"], ns["bad"]) == (0, None) and c.gains["lam1_pos"] == twin.gains["lam1_pos"] == 2.5
    U_twin, st_twin = twin.step(x, ref)
    assert ns["st"] == st_twin == 0 and np.array_equal(ns["U"], U_twin)
    assert c.log == twin.log and c.log["khat_x"] in c.memory
