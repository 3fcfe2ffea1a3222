"""Shared CLI pieces: the one-line-error parser, option groups, argument readers."""
from __future__ import annotations

import argparse
import inspect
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


def _vehicle_params(args):
    from ..model import vehicles
    if args.params is not None and not str(args.params).strip():
        raise ParameterError("--params must name a file, got ''")
    return vehicles.params(args.vehicle, args.params)


def _controller(args):
    from ..control import controllers
    from ..model import vehicles
    vehicles.params(args.vehicle)  # an unknown vehicle is named before anything else
    return controllers.get(args.controller, tuned=args.gain_set, vehicle=args.vehicle)


def parse_gains(items):
    """``{name: value}`` of ``--gain NAME=VALUE`` items (a one-line refusal of anything else)."""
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


def gain_overrides(args, controller):
    """The gains ``--gains FILE`` and then ``--gain NAME=VALUE`` set (checked against ``controller``)."""
    return {**(load_gains_file(args.gains, controller) if args.gains else {}), **parse_gains(args.gain)}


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


def add_command(sub, name, func):
    """The sub-parser of ``afotis NAME``, run by ``func``: its ``--help`` line is the first paragraph of
    ``func``'s docstring and its description the rest (the text the user reads is the command's own)."""
    parts = [" ".join(p.split()) for p in inspect.cleandoc(func.__doc__).split("\n\n")]
    p = sub.add_parser(name, help=parts[0], description=" ".join(parts[1:]) or None)
    p.set_defaults(func=func)
    return p
