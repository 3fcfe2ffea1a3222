"""Shared CLI pieces: the one-line-error parser, option groups, argument readers."""
from __future__ import annotations

import argparse
import math
import sys

from ..errors import ParameterError


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump), exit code 2."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _positive_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _int_at_least(low, what):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < low:
            raise argparse.ArgumentTypeError(f"expected a {what} integer, got {text!r}")
        return v
    return parse


_nonneg_int = _int_at_least(0, "non-negative")
_positive_int = _int_at_least(1, "positive")


def _controller_option(p, default=None):
    what = "controller name (see `afotis list`) or your design FILE.py:FACTORY / package.module:FACTORY"
    if default is None:
        p.add_argument("--controller", required=True, help=what)
    else:
        p.add_argument("--controller", default=default, help=f"{what} (default {default})")


def _vehicle_options(p):
    from ..vehicles import names
    p.add_argument("--vehicle", default="paper",
                   help=f"vehicle preset: {', '.join(names())} (default paper; docs/vehicles.md)")
    p.add_argument("--params", help="TOML file of plant parameters applied on top of the vehicle preset "
                                    "(the plant's symbols, rotor fields, [limits] table; docs/files.md)")


def _vehicle_params(args):
    from .. import vehicles
    if args.params is not None and not str(args.params).strip():
        raise ParameterError("--params must name a file, got ''")
    return vehicles.params(args.vehicle, args.params)


#: ``--gain-set`` values: the shipped variants (:data:`afotis_casadi.controllers.TUNED_VARIANTS`) and the
#: hand-set defaults
GAIN_SETS = ("ga", "nlp", "iae", "hand")
GAIN_SET_HELP = ("ga: the shipped default set (the GA's, or the NLP's where it won; its provenance says); nlp: "
                 "the paper vehicle's S1 NLP set; iae: the paper vehicle's sets for the paper's objective "
                 "(S1 Σ IAE + 0.01 effort, no chattering term); hand: the hand-set defaults")


def _gain_options(p):
    p.add_argument("--gain-set", choices=GAIN_SETS, default="ga",
                   help=f"base gains — {GAIN_SET_HELP}; --gains/--gain override individual values")
    p.add_argument("--gains", help="JSON file of gains ({name: value} or {\"gains\": {...}})")
    p.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE", help="override a gain")


def _controller(args):
    from .. import controllers, vehicles
    vehicles.params(args.vehicle)  # an unknown vehicle is named before anything else
    return controllers.get(args.controller, tuned=args.gain_set, vehicle=args.vehicle)


def _parse_gains(items):
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ParameterError(f"--gain expects NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ParameterError(f"--gain {name}: expected a number, got {value!r}") from None
    return out


def load_gains_file(path, controller=None):
    """Gains from JSON: a mapping name → value, or a mapping with a "gains" entry of that form (as written
    by ``afotis tune``, whose "controller" entry must then match ``controller``: a CascadeController — its
    name or, for a user's design, its FILE.py:FACTORY — or a name)."""
    from ..files import read_json
    data = read_json(path, "gains")
    if isinstance(data, dict) and isinstance(data.get("gains"), dict):
        owner = data.get("controller")
        accepted = {controller} if isinstance(controller, str) else \
            {controller.name, controller.provenance.get("design")} if controller is not None else set()
        if controller is not None and owner is not None and owner not in accepted:
            label = controller if isinstance(controller, str) else controller.name
            raise ParameterError(f"gains file {str(path)!r} holds gains of {owner!r}, not of {label!r}")
        data = data["gains"]
    if not isinstance(data, dict):
        raise ParameterError(f"gains file {str(path)!r} must hold a JSON object of gains")
    return data


def _batch_options(p, workers):
    """``--workers``, ``--dask`` and ``--quiet``, shared by the commands that run many simulations."""
    p.add_argument("--workers", type=int, default=workers, help=f"local worker processes (default {workers})")
    p.add_argument("--dask", metavar="ADDR", help="Dask scheduler address tcp://HOST:PORT (replaces --workers)")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def _say(args):
    """A progress printer to stderr, or ``None`` with ``--quiet``."""
    if args.quiet:
        return None
    return lambda text: (sys.stderr.write(text + "\n"), sys.stderr.flush())


def _parse_bounds(items):
    out = {}
    for item in items:
        name, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        if not sep or not sep2:
            raise ParameterError(f"--bound expects NAME=LO:HI, got {item!r}")
        try:
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise ParameterError(f"--bound {name}: expected two numbers LO:HI, got {rng!r}") from None
    return out


def _csv_list(text, what, convert=str):
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ParameterError(f"{what} must not be empty")
    try:
        return [convert(t) for t in items]
    except ValueError:
        raise ParameterError(f"{what}: cannot read {text!r}") from None
