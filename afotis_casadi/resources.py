"""The C template files: ``codegen/templates`` of a source tree, or ``afotis_casadi/templates`` of a wheel.

All C the package writes lives there (as in acados_template): the embeddable controller's files, the float
math the controllers use instead of libm (``math/``) and the loops around the simulation and adjoint steps
(``loops/``).
"""
from __future__ import annotations

import functools
from pathlib import Path


@functools.lru_cache(maxsize=None)
def templates() -> Path:
    """The folder of the C templates (inside the installed package, else the source tree's)."""
    here = Path(__file__).resolve().parent
    for cand in (here / "templates", here.parent / "codegen" / "templates"):
        if (cand / "afotis_ctrl.h.in").is_file():
            return cand
    return here / "templates"


@functools.lru_cache(maxsize=None)
def template_text(name: str) -> str:
    """The text of template ``name`` (a path relative to :func:`templates`)."""
    return (templates() / name).read_text()
