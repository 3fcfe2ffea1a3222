"""The paper vehicle's S1-only FOTISMC and AFOTISMC sets of 2026-12-17, kept as test inputs.

They were the shipped sets until the one set for S1 and S5 replaced them (derivations/08). Tests of what a
stiff S1 set does under S5 (the tilt-cap limit cycle, the noise paths) and of reports whose figures need a
set without the observer use them; the files are those sets verbatim (``data/paper_s1``).
"""
import json
from pathlib import Path

from afotis_casadi.control import controllers

DATA = Path(__file__).parent / "data" / "paper_s1"


def s1_gains(name):
    """The S1 set of ``name`` (fotismc, afotismc)."""
    return json.loads((DATA / f"{name}.json").read_text())["gains"]


def s1_controller(name):
    """The paper vehicle's ``name`` with the S1 set as its defaults (gains the set does not name, added since,
    at their hand-set defaults: off)."""
    c = controllers.get(name, tuned=False)
    c.defaults.update(s1_gains(name))
    c.provenance = {**c.provenance, "source": "the S1 set of 2026-12-17 (tests/data/paper_s1)"}
    return c


def s1_file(name):
    """The S1 set's gains file (for ``--gains``)."""
    return DATA / f"{name}.json"
