"""From a wheel (issue 14): the installed package carries its C templates; `afotis codegen` works from it."""
import os
import shutil
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_codegen_builds_from_an_installed_wheel(tmp_path):
    if shutil.which("make") is None or shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("needs make and a C compiler")
    whl = tmp_path / "whl"
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                        str(whl), str(ROOT)], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    wheel = next(whl.glob("afotis_casadi-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    purelib = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  capture_output=True, text=True, check=True).stdout.strip())
    p = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(purelib),
                        str(wheel)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    # the dependencies (casadi, numpy, …) from this environment, as a plain path: its .pth files — among
    # them the editable install's finder — are not processed, so `afotis_casadi` is the wheel's
    deps = [d for d in site.getsitepackages() + [sysconfig.get_paths()["purelib"]] if Path(d).is_dir()]
    (purelib / "deps.pth").write_text("\n".join(deps) + "\n")
    work = tmp_path / "work"
    work.mkdir()
    where = subprocess.run([str(py), "-c", "import afotis_casadi; print(afotis_casadi.__file__)"],
                           capture_output=True, text=True, cwd=work, check=True).stdout.strip()
    assert Path(where).resolve().is_relative_to(purelib.resolve()), where
    p = subprocess.run([str(py), "-m", "afotis_casadi", "codegen", "--controller", "afotismc", "--out", "c",
                        "--build"], capture_output=True, text=True, cwd=work, timeout=600)
    assert p.returncode == 0, p.stderr
    assert (work / "c" / "afotis_demo").is_file() and (work / "c" / "libafotis_ctrl.a").is_file()
    p = subprocess.run([str(py), "-m", "afotis_casadi", "codegen", "--controller", "smc", "--target", "crazyflie",
                        "--out", "cf"], capture_output=True, text=True, cwd=work, timeout=600)
    assert p.returncode == 0, p.stderr
    assert (work / "cf" / "src" / "afotis_cf_controller.c").is_file() and (work / "cf" / "app-config").is_file()
    # the compiled simulation loop's C comes from the wheel's templates too
    p = subprocess.run([str(py), "-m", "afotis_casadi", "simulate", "--scenario", "S1", "--duration", "1",
                        "--no-plots", "--quiet", "--out", "s"], capture_output=True, text=True, cwd=work, timeout=600,
                       env={**os.environ, "AFOTIS_CACHE_DIR": str(tmp_path / "cache")})
    assert p.returncode == 0, p.stderr
    assert list((tmp_path / "cache").glob("*rollout*.so")) and (work / "s" / "metrics.json").is_file()
    assert sorted(x.name for x in work.iterdir()) == ["c", "cf", "s"]
