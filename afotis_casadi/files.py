"""Reading user files with one-line errors that name the file (TOML and JSON)."""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

from .errors import ParameterError


def read_toml(path, what, error=ParameterError) -> dict:
    """Parse a TOML file; unreadable or malformed files raise ``error`` naming ``what`` and the path."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except OSError as exc:
        raise error(f"cannot read {what} file {str(path)!r}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"malformed TOML in {what} file {str(path)!r}: {exc}") from None


def read_json(path, what, error=ParameterError):
    """Parse a JSON file, with the same errors as :func:`read_toml`."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise error(f"cannot read {what} file {str(path)!r}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise error(f"malformed JSON in {what} file {str(path)!r}: {exc}") from None
