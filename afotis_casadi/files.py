"""Reading user files with one-line errors that name the file (TOML and JSON)."""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

from .errors import ParameterError

_FORMATS = {"TOML": (tomllib.loads, tomllib.TOMLDecodeError), "JSON": (json.loads, json.JSONDecodeError)}


def _read(path, what, error, fmt):
    loads, decode_error = _FORMATS[fmt]
    path = Path(path)
    try:
        return loads(path.read_text())
    except OSError as exc:
        raise error(f"cannot read {what} file {str(path)!r}: {exc.strerror}") from None
    except decode_error as exc:
        raise error(f"malformed {fmt} in {what} file {str(path)!r}: {exc}") from None


def read_toml(path, what, error=ParameterError) -> dict:
    """Parse a TOML file; unreadable or malformed files raise ``error`` naming ``what`` and the path."""
    return _read(path, what, error, "TOML")


def read_json(path, what, error=ParameterError):
    """Parse a JSON file, with the same errors as :func:`read_toml`."""
    return _read(path, what, error, "JSON")
