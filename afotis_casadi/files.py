"""Reading user files with one-line errors that name the file (TOML and JSON)."""
from __future__ import annotations

import json
import os
import stat
import tomllib
from pathlib import Path

from .errors import ParameterError

_FORMATS = {"TOML": (tomllib.loads, tomllib.TOMLDecodeError), "JSON": (json.loads, json.JSONDecodeError)}


#: larger input files are refused (a parameter, gains or reference file is a few kB)
MAX_BYTES = 16 * 2 ** 20


def _read(path, what, error, fmt):
    loads, decode_error = _FORMATS[fmt]
    if not str(path).strip():
        raise error(f"the {what} file name is empty")
    path = Path(path)
    try:
        # open without blocking (a FIFO with no writer would hang) and accept regular files only
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        try:
            info = os.fstat(fd)
            if not stat.S_ISREG(info.st_mode):
                raise error(f"{what} file {str(path)!r} is not a regular file")
            if info.st_size > MAX_BYTES:
                raise error(f"{what} file {str(path)!r} is {info.st_size} bytes, more than the "
                            f"{MAX_BYTES // 2 ** 20} MiB accepted")
            with os.fdopen(fd, "rb", closefd=False) as f:
                raw = f.read(MAX_BYTES + 1)
        finally:
            os.close(fd)
    except OSError as exc:
        raise error(f"cannot read {what} file {str(path)!r}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} file {str(path)!r} is not UTF-8 text (byte {exc.start})") from None
    try:
        data = loads(text)
    except decode_error as exc:
        raise error(f"malformed {fmt} in {what} file {str(path)!r}: {exc}") from None
    except RecursionError:
        raise error(f"{what} file {str(path)!r} is nested too deeply") from None
    except (ValueError, OverflowError) as exc:
        raise error(f"{what} file {str(path)!r} holds a value out of range: {exc}") from None
    _check_numbers(data, path, what, error)
    return data


def _check_numbers(data, path, what, error, depth=0):
    """Integers too large for a float (``1e400`` written as digits) are refused here, not deep in CasADi."""
    if depth > 200:
        raise error(f"{what} file {str(path)!r} is nested too deeply")
    if isinstance(data, dict):
        for k, v in data.items():
            _check_numbers(v, path, what, error, depth + 1)
    elif isinstance(data, list):
        for v in data:
            _check_numbers(v, path, what, error, depth + 1)
    elif isinstance(data, int) and not isinstance(data, bool):
        try:
            float(data)
        except OverflowError:
            raise error(f"{what} file {str(path)!r} holds an integer too large for a float "
                        f"({str(data)[:20]}…)") from None


def read_toml(path, what, error=ParameterError) -> dict:
    """Parse a TOML file; unreadable or malformed files raise ``error`` naming ``what`` and the path."""
    return _read(path, what, error, "TOML")


def read_json(path, what, error=ParameterError):
    """Parse a JSON file, with the same errors as :func:`read_toml`."""
    return _read(path, what, error, "JSON")
