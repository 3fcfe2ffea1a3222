"""Command-line interface: ``afotis <command> …`` (see ``afotis --help``).

One module per group of commands: :mod:`.flight` (simulate, list, fracop, derive), :mod:`.deploy`
(codegen, lyapunov), :mod:`.campaigns` (tune, reproduce, retune); :mod:`.common` holds the shared pieces.
"""
from __future__ import annotations

import sys

from .. import __version__
from ..errors import AfotisError
from .campaigns import _add_montecarlo, _add_reproduce, _add_retune, _add_tune
from .common import _Parser
from .deploy import _add_codegen, _add_lyapunov
from .flight import _add_derive, _add_fracop, _add_simulate, cmd_list


def build_parser():
    parser = _Parser(prog="afotis", description="Fractional-order sliding-mode control of quadrotors on CasADi.")
    parser.add_argument("--version", action="version", version=f"afotis {__version__} (afotis-casadi)")
    parser.add_argument("--traceback", action="store_true",
                        help="on an error, also print the traceback (of your design's code, for a design error)")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    _add_simulate(sub)
    _add_fracop(sub)
    _add_derive(sub)
    _add_codegen(sub)
    _add_lyapunov(sub)
    _add_tune(sub)
    _add_reproduce(sub)
    _add_retune(sub)
    _add_montecarlo(sub)
    p = sub.add_parser("list", help="list controllers and scenarios")
    p.set_defaults(func=cmd_list)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = [str(a) for a in (sys.argv[1:] if argv is None else argv)]
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except AfotisError as exc:
        if args.traceback:
            import traceback
            cause = exc.__cause__ if exc.__cause__ is not None else exc
            traceback.print_exception(type(cause), cause, cause.__traceback__, file=sys.stderr)
        sys.stderr.write(f"afotis: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("afotis: interrupted\n")
        return 130
    except BrokenPipeError:
        # the reader went away (`afotis list | head`): stop quietly, as other command-line tools do
        import os
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except OSError:
            pass
        return 141
    except OSError as exc:
        # writing outputs: a full disk, a read-only or missing folder, a path through a file, …
        if args.traceback:
            import traceback
            traceback.print_exc()
        where = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
        sys.stderr.write(f"afotis: error: cannot write{where}: {exc.strerror or exc}\n")
        return 2
    except MemoryError:
        sys.stderr.write("afotis: error: out of memory (a shorter --duration or a larger --h needs less)\n")
        return 2
    except SystemError as exc:
        # Ctrl-C inside CasADi's C++ code surfaces as "returned a result with an exception set"
        if isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
            sys.stderr.write("afotis: interrupted\n")
            return 130
        return _internal_error(exc, args)
    except Exception as exc:  # a bug: one line, the traceback on request
        return _internal_error(exc, args)


def _internal_error(exc, args):
    if args.traceback:
        import traceback
        traceback.print_exc()
    sys.stderr.write(f"afotis: internal error: {type(exc).__name__}: {exc} (rerun with --traceback and report it)\n")
    return 3
