"""Users' own controllers: ``--controller FILE.py:FACTORY`` or ``package.module:FACTORY``.

``FACTORY()`` returns a :class:`~afotis_casadi.control.cascade.CascadeController` built from the public design
API (``derivations/10_your_own_controller.md``); its gains, domains, defaults and description come from it.
The controller's provenance records where it came from: the file (or module), the factory and the SHA-256
of the source. Loading is cached per (file, content), so commands that rebuild a controller many times (a
tuner's workers) import it once per process.

Every failure is a :class:`DesignError` naming the file — and the line where there is one (a syntax error,
the frame of the user's code that raised); the CLI's ``--traceback`` prints the user's traceback.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
import traceback
from pathlib import Path

from ..errors import ParameterError


class DesignError(ParameterError):
    """A user's design could not be loaded or is not a controller."""


def is_spec(name) -> bool:
    """Whether ``name`` names a user design (``FILE.py:FACTORY`` or ``module:FACTORY``), not a registered one."""
    return isinstance(name, str) and ":" in name


def _split(spec):
    where, sep, factory = spec.rpartition(":")
    if not sep or not where or not factory:
        raise DesignError(f"a design is named FILE.py:FACTORY or package.module:FACTORY, got {spec!r}")
    if not factory.isidentifier():
        raise DesignError(f"{where}: the factory must be a Python name, got {factory!r}")
    return where, factory


def normalise(spec: str) -> str:
    """``spec`` with a file path made absolute (so worker processes and records find the same file)."""
    where, factory = _split(spec)
    if where.endswith(".py"):
        return f"{Path(where).expanduser().resolve()}:{factory}"
    return spec


_CACHE: dict = {}


def _user_line(exc, path):
    """``path:line`` of the innermost frame of the user's file in ``exc``'s traceback (or ``path``)."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if path and Path(f.filename) == Path(path)]
    return f"{path}:{frames[-1].lineno}" if frames else str(path)


def _load_module(where):
    """Import a file or a module; returns ``(module, label, source bytes or None)``."""
    if where.endswith(".py"):
        path = Path(where).expanduser().resolve()
        if not path.is_file():
            raise DesignError(f"design file {where!r} not found")
        try:
            source = path.read_bytes()
        except OSError as exc:
            raise DesignError(f"design file {where!r} cannot be read: {exc.strerror or exc}") from exc
        digest = hashlib.sha256(source).hexdigest()
        key = (str(path), digest)
        if key in _CACHE:
            return _CACHE[key], str(path), source
        mod_name = f"afotis_design_{digest[:16]}"
        spec = importlib.util.spec_from_file_location(mod_name, path)
        module = importlib.util.module_from_spec(spec)
        try:
            code = compile(source, str(path), "exec")
        except SyntaxError as exc:
            raise DesignError(f"{path}:{exc.lineno}: syntax error: {exc.msg}") from exc
        except ValueError as exc:  # e.g. null bytes
            raise DesignError(f"design file {str(path)!r} is not Python source: {exc}") from exc
        sys.modules[mod_name] = module  # dataclasses and pickling look the module up
        try:
            exec(code, module.__dict__)
        except BaseException as exc:
            sys.modules.pop(mod_name, None)
            if isinstance(exc, KeyboardInterrupt):
                raise
            raise DesignError(f"{_user_line(exc, path)}: importing the design raised "
                              f"{type(exc).__name__}: {exc}") from exc
        _CACHE[key] = module
        return module, str(path), source
    try:
        module = importlib.import_module(where)
    except ModuleNotFoundError as exc:
        raise DesignError(f"design module {where!r} not found ({exc})") from exc
    except SyntaxError as exc:
        raise DesignError(f"{exc.filename}:{exc.lineno}: syntax error: {exc.msg}") from exc
    except Exception as exc:
        raise DesignError(f"importing design module {where!r} raised {type(exc).__name__}: {exc}") from exc
    path = getattr(module, "__file__", None)
    source = Path(path).read_bytes() if path and Path(path).is_file() else None
    return module, path or where, source


def load(spec: str):
    """The :class:`CascadeController` ``FACTORY()`` returns, with its provenance recorded.

    Raises
    ------
    DesignError
        missing file or module, syntax error, no such factory, the factory raises, or returns something
        other than a CascadeController (including a non-derivable surface, refused when its Design is built).
    """
    from .cascade import CascadeController
    where, factory = _split(spec)
    module, label, source = _load_module(where)
    fn = getattr(module, factory, None)
    if fn is None:
        public = sorted(n for n, v in vars(module).items() if callable(v) and not n.startswith("_")
                        and getattr(v, "__module__", None) == module.__name__)
        raise DesignError(f"{label} has no factory {factory!r}" + (f" (it defines: {', '.join(public)})"
                                                                   if public else ""))
    if not callable(fn):
        raise DesignError(f"{label}: {factory} is a {type(fn).__name__}, not a factory function")
    try:
        ctrl = fn()
    except BaseException as exc:
        if isinstance(exc, KeyboardInterrupt):
            raise
        path = label if str(label).endswith(".py") else None
        raise DesignError(f"{_user_line(exc, path)}: {factory}() raised {type(exc).__name__}: {exc}") from exc
    if not isinstance(ctrl, CascadeController):
        raise DesignError(f"{label}: {factory}() returned {type(ctrl).__name__}, expected a CascadeController")
    if not isinstance(ctrl.name, str) or not ctrl.name.strip():
        raise DesignError(f"{label}: {factory}() returned a controller without a name")
    try:
        ctrl.gains()
    except ParameterError as exc:
        raise DesignError(f"{label}: {factory}() returned a controller whose defaults are invalid: {exc}") from exc
    ctrl.provenance = {"source": f"user design {label}:{factory}", "design": normalise(spec), "file": label,
                       "factory": factory,
                       "sha256": hashlib.sha256(source).hexdigest() if source is not None else None}
    return ctrl


def record(controller) -> dict | None:
    """What an output records about a user's design (file or module, factory, SHA-256), else ``None``."""
    p = getattr(controller, "provenance", {}) or {}
    if "design" not in p:
        return None
    return {k: p[k] for k in ("design", "file", "factory", "sha256")}
