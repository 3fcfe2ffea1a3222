"""Reading user files with one-line errors that name the file (TOML and JSON)."""
from __future__ import annotations

import json
import os
import stat
import tempfile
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
        for v in data.values():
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


#: written into every output folder, so a later run may replace the folder as a whole
MARKER = ".afotis-output"


def refuse_current_folder(out, what="--out") -> Path:
    """Refuse an output folder that is the current folder or holds it: an output folder is replaced as a whole,
    which would pull the folder the user works in from under their shell. Returns the path."""
    out = Path(out)
    try:
        here = Path.cwd().resolve()
    except OSError:
        return out
    if here == out.resolve() or out.resolve() in here.parents:
        raise ParameterError(f"{what} {str(out)!r} is the current folder or holds it: name a folder to write, "
                             f"e.g. {what} run1")
    return out


def check_output_folder(out, what="--out"):
    """Refuse an output path that is empty, an existing file, or a folder holding files afotis did not write
    (replacing it would delete them). Returns the path."""
    if out is None or not str(out).strip():
        raise ParameterError(f"{what} must name a folder, got {str(out)!r}")
    out = refuse_current_folder(out, what)
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ParameterError(f"{what} {str(out)!r} is not a folder path: {str(parent)!r} is a file "
                                     f"(Not a directory)")
            break
    if out.exists() and not out.is_dir():
        raise ParameterError(f"{what} {str(out)!r} exists and is not a folder")
    check_writable(out, what)
    if out.is_dir():
        try:
            entries = list(out.iterdir())
        except OSError as exc:
            raise ParameterError(f"{what} {str(out)!r} cannot be read: {exc.strerror}") from None
        if entries and not (out / MARKER).exists():
            raise ParameterError(f"{what} {str(out)!r} holds files afotis did not write; choose a new or empty "
                                 f"folder (a folder written by afotis is replaced as a whole)")
    return out


def check_writable(out, what="--out"):
    """Refuse an output folder whose nearest existing folder cannot take the private temporary sibling an
    atomic write makes there (a read-only or foreign folder), before any work is done: a trial folder is made
    and removed at once."""
    parent = next((p for p in Path(out).absolute().parents if p.exists()), None)
    if parent is None:
        return
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".afotis-check-", dir=parent))
    except OSError as exc:
        raise ParameterError(f"cannot write {what} {str(out)!r}: {exc.strerror or exc} (in {str(parent)!r})") from None


def check_output_file(path, what, extensions):
    """Refuse an output file path that is empty, has an extension not in ``extensions``, is a folder, or whose
    folder does not exist. Returns the path."""
    if path is None or not str(path).strip():
        raise ParameterError(f"{what} must name a file, got {str(path)!r}")
    path = Path(path)
    ext = path.suffix.lower().lstrip(".")
    if ext not in extensions:
        raise ParameterError(f"{what} {str(path)!r}: unsupported extension {path.suffix or '(none)'!r} "
                             f"(supported: {', '.join(sorted(extensions))})")
    if path.is_dir():
        raise ParameterError(f"{what} {str(path)!r} is a folder")
    parent = path.parent
    if not parent.is_dir():
        raise ParameterError(f"{what} {str(path)!r}: folder {str(parent)!r} does not exist")
    return path


def write_file_atomically(path, write, what="output"):
    """``write(tmp_path)`` into a private sibling, then rename it over ``path``: an error or Ctrl-C leaves no
    partial file."""
    import os
    import tempfile
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.partial-", suffix=path.suffix, dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise ParameterError(f"cannot write {what} {str(path)!r}: {exc.strerror or exc}") from None
    try:
        write(tmp)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # as a plain open() would have made it (mkstemp makes 0600)
        os.replace(tmp, path)
    except OSError as exc:
        raise ParameterError(f"cannot write {what} {str(path)!r}: {exc.strerror or exc}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


class atomic_folder:
    """``with atomic_folder(out) as tmp:`` write everything into ``tmp`` (a private sibling of ``out``); on
    success it replaces ``out`` as a whole, on an error or Ctrl-C it is removed and ``out`` is untouched.
    Two writers of the same ``out`` each leave a complete folder; the last one stays."""

    def __init__(self, out, what="--out"):
        self.out, self.what = check_output_folder(out, what), what

    def __enter__(self):
        import tempfile
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.partial-", dir=self.out.parent))
            (self.tmp / MARKER).write_text("written by afotis-casadi; the folder is replaced whole by the next run\n")
        except OSError as exc:
            raise ParameterError(f"cannot write {self.what} {str(self.out)!r}: {exc.strerror or exc}") from None
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        import shutil
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        for _ in range(10):
            old = self.tmp.with_name(self.tmp.name.replace(".partial-", ".old-"))
            try:
                self.out.rename(old)
            except FileNotFoundError:
                old = None
            try:
                self.tmp.rename(self.out)
            except OSError:  # another writer put its folder there in between: move it aside, try again
                if old is not None:
                    shutil.rmtree(old, ignore_errors=True)
                continue
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
            return False
        shutil.rmtree(self.tmp, ignore_errors=True)
        raise ParameterError(f"could not move the output into {str(self.out)!r} (other writers kept replacing it)")
