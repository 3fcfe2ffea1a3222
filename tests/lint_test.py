"""The package, its tests, benches and example designs pass the linter with the project's own settings
(``[tool.ruff]`` in pyproject.toml: pyflakes, pycodestyle at 120 columns, import order, bugbear)."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _ruff():
    exe = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if exe is None:
        pytest.skip("ruff is not installed (pip install -e '.[test]')")
    return exe


def test_the_code_passes_the_linter():
    p = subprocess.run([_ruff(), "check", "--no-cache", "--output-format", "concise", "afotis_casadi", "tests",
                        "bench", "examples"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-1000:]


def test_the_linter_would_catch_a_fault(tmp_path):
    """The check is live: an unused import and an undefined name in a file are found with the same settings."""
    bad = tmp_path / "bad.py"
    bad.write_text("import os\n\n\ndef f():\n    return undefined_name\n")
    p = subprocess.run([_ruff(), "check", "--no-cache", "--output-format", "concise", "--config",
                        str(ROOT / "pyproject.toml"), str(bad)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 1 and "F401" in p.stdout and "F821" in p.stdout
