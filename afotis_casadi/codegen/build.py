"""``make`` in a generated folder."""
from __future__ import annotations

import shutil
import subprocess

from ..errors import CodegenError


def build(folder, target="all", cc="gcc", cflags=None) -> None:
    """Run ``make target`` in a generated folder; raise :class:`CodegenError` with the compiler output."""
    if shutil.which("make") is None or shutil.which(cc) is None:
        raise CodegenError(f"building needs make and {cc} on PATH")
    cmd = ["make", "-C", str(folder), target, f"CC={cc}"]
    if cflags is not None:
        cmd.append(f"CFLAGS={cflags}")
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise CodegenError(f"make {target} failed in {folder}:\n{p.stdout[-4000:]}{p.stderr[-4000:]}")
