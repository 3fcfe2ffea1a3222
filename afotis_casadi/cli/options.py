"""The command-line options the commands share, each declared once, with one meaning per name.

``--vehicle`` is one preset and ``--vehicles`` a list; ``--seeds`` lists seeds and ``--n-seeds`` counts
them; ``--no-compile`` runs CasADi's VM. Old spellings stay as hidden aliases that work and say so in one
line on stderr (:class:`Deprecated`).
"""
from __future__ import annotations

import argparse
import sys

#: ``--gain-set`` values: the shipped variants (:data:`afotis_casadi.control.controllers.TUNED_VARIANTS`) and the
#: hand-set defaults
GAIN_SETS = ("ga", "nlp", "iae", "deployed", "hand")
GAIN_SET_HELP = ("ga: the shipped default set (the GA's, or the NLP's where it won; its provenance says); nlp: "
                 "the paper vehicle's S1 NLP set; iae: the paper vehicle's sets for the paper's objective "
                 "(S1 Σ IAE + 0.01 effort, no chattering term: the paper's protocol); deployed: the paper "
                 "vehicle's sets with every add-on tuned alike for every law (the deployed protocol); hand: the "
                 "hand-set defaults")


class Deprecated(argparse.Action):
    """An old spelling of an option: does what ``new`` does and says so, once per use, on stderr."""

    def __init__(self, option_strings, dest, new, value=None, **kw):
        self.new, self.value = new, value
        kw.setdefault("help", argparse.SUPPRESS)
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        sys.stderr.write(f"afotis: warning: {option_string} is deprecated: {self.new}\n")
        setattr(namespace, self.dest, self.value if self.nargs == 0 else values)


def controller_option(p, default=None):
    """``--controller``: a registered name or a user's design (required unless ``default``)."""
    what = "controller name (see `afotis list`) or your design FILE.py:FACTORY / package.module:FACTORY"
    if default is None:
        p.add_argument("--controller", required=True, help=what)
    else:
        p.add_argument("--controller", default=default, help=f"{what} (default {default})")


def vehicle_option(p, params=True):
    """``--vehicle``: one preset (default paper); with ``params``, ``--params`` on top of it."""
    from ..model.vehicles import names
    p.add_argument("--vehicle", default="paper",
                   help=f"vehicle preset: {', '.join(names())} (default paper; docs/vehicles.md)")
    if params:
        p.add_argument("--params", help="TOML file of plant parameters applied on top of the vehicle preset "
                                        "(the plant's symbols, rotor fields, [limits] table; docs/files.md)")


def vehicles_option(p, help_text):
    """``--vehicles``: a comma-separated list of presets (``--vehicle`` an old spelling)."""
    from ..model.vehicles import names
    p.add_argument("--vehicles", help=f"{help_text} (presets: {', '.join(names())})")
    p.add_argument("--vehicle", dest="vehicles", action=Deprecated, new="use --vehicles (a list)")


class _Later:
    """A help-string value computed only when help is printed (argparse formats ``%(name)s`` from the
    action's attributes then), so building the parser imports nothing it does not need."""

    def __init__(self, make):
        self.make = make

    def __str__(self):
        return self.make()


def _scenario_names():
    from ..model.scenarios import SCENARIOS
    return ", ".join(SCENARIOS)


def scenario_option(p, default=None, several=False, help_text=None):
    """``--scenario`` with the registry's names in its help (``several``: a comma-separated list)."""
    text = help_text or ("scenario, or a comma-separated list" if several else "scenario")
    action = p.add_argument("--scenario", default=default, help=f"{text}: %(known)s" +
                            (f" (default {default})" if default else "") + "; docs/simulate.md")
    action.known = _Later(_scenario_names)


def gain_set_option(p, lead="base gains"):
    """``--gain-set``: the shipped set to start from (default ga)."""
    p.add_argument("--gain-set", choices=GAIN_SETS, default="ga", help=f"{lead} (default ga) — {GAIN_SET_HELP}")


def gain_options(p):
    """``--gain-set`` with the per-value overrides ``--gains FILE`` and ``--gain NAME=VALUE``."""
    gain_set_option(p, lead="base gains; --gains/--gain override individual values")
    p.add_argument("--gains", help="JSON file of gains ({name: value} or {\"gains\": {...}})")
    p.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE", help="override a gain")


def quiet_option(p):
    """``--quiet``: no progress output on stderr."""
    p.add_argument("--quiet", action="store_true", help="no progress output")


def compile_option(p):
    """``--no-compile``: CasADi's VM instead of the compiled loop (``--no-jit`` and ``--jit`` old spellings)."""
    p.add_argument("--no-compile", action="store_true",
                   help="run the closed loop in CasADi's VM instead of compiling it with the C compiler (the "
                        "default; compiled loops are cached and bit-identical to the VM)")
    p.add_argument("--no-jit", dest="no_compile", action=Deprecated, nargs=0, value=True, new="use --no-compile")
    p.add_argument("--jit", dest="jit_ignored", action=Deprecated, nargs=0, value=True,
                   new="the compiled loop is the default (--no-compile for the VM)")


def moments_option(p, default="euler", help_default="the model's Euler-axis torques, the default"):
    """``--moments``: what U2..U4 are, the model's Euler-axis torques or the body moments a rigid airframe
    needs (what a generated controller for a real vehicle commands)."""
    p.add_argument("--moments", choices=["euler", "body"], default=default,
                   help=f"what U2..U4 are: {help_default}, or the body moments a rigid airframe needs (what "
                        f"`afotis codegen` generates for the real vehicles; docs/codegen.md)")


def seed_count_option(p, help_text="number of seeds"):
    """``--n-seeds N`` (``--seeds N`` its old spelling here; elsewhere ``--seeds`` lists seeds). Not an
    argparse ``required`` option, so the old spelling can stand for it: a command that needs it checks."""
    from .common import _positive_int
    p.add_argument("--n-seeds", type=_positive_int, metavar="N", help=help_text)
    p.add_argument("--seeds", dest="n_seeds", type=_positive_int, action=Deprecated,
                   new="use --n-seeds N (--seeds lists seeds, in `afotis tune`)")


def batch_options(p, workers):
    """``--workers``, ``--dask`` and ``--quiet``, shared by the commands that run many simulations."""
    p.add_argument("--workers", type=int, default=workers, help=f"local worker processes (default {workers})")
    p.add_argument("--dask", metavar="ADDR", help="Dask scheduler address tcp://HOST:PORT (replaces --workers)")
    quiet_option(p)
