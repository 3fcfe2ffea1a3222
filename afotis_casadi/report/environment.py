"""What a campaign ran on, recorded beside its numbers: the package and its commit, the libraries, the C
compiler and its flags, the machine and the command line."""
from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path

from .. import __version__
from ..sim import compiled, toolchain

#: the libraries whose versions decide the numbers or the figures
LIBRARIES = ("casadi", "numpy", "scipy", "matplotlib", "control", "pymoo", "cma")


def git_commit(folder=None) -> str:
    """The commit of the checkout the package runs from (``+dirty`` with uncommitted changes), or ``"not a git
    checkout"`` (an installed wheel, or no git)."""
    where = Path(folder) if folder else Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        if head.returncode != 0:
            return "not a git checkout"
        dirty = subprocess.run(["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "not a git checkout"
    return head.stdout.strip() + ("+dirty" if dirty else "")


def _version(name):
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def record(argv=None) -> dict:
    """The environment of this process: ``{"afotis_casadi", "commit", "python", <library>: version, "compiler",
    "compiler_flags", "machine", "command"}``; ``argv`` is the command line's arguments after ``afotis``."""
    cc = toolchain.compiler()
    flags = (*compiled.FLAGS, *toolchain.target_flags(cc)) if cc else ()
    return {"afotis_casadi": __version__, "commit": git_commit(), "python": platform.python_version(),
            **{lib: _version(lib) for lib in LIBRARIES},
            "compiler": toolchain.identity(cc, ()).split(" | ")[1] if cc else "none (CasADi's VM)",
            "compiler_flags": " ".join(flags), "machine": f"{platform.machine()} {platform.processor()}".strip(),
            "command": "afotis " + " ".join(argv) if argv is not None else None}
