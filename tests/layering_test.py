"""The package's imports flow one way along the pipeline, read from the source with ``ast``."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "afotis_casadi"

#: the pipeline's layers, lowest first; a module may import its own layer and the ones below
LAYERS = [
    ("model", "errors names params vehicles plant actuators references disturbances loop scenarios files resources"),
    ("operators", "fractional frequency"),
    ("design", "gains channel surfaces reaching adaptation derive sensing render"),
    ("control", "controllers designs"),
    ("sim", "hoisting csource compiled simulate metrics batch montecarlo"),
    ("analysis", "inspection lyapunov tuning codegen sil preflight claims reproduce plots report_figures"),
    ("cli", "cli __main__ __init__"),
]
LAYER = {name: i for i, (_, names) in enumerate(LAYERS) for name in names.split()}
#: where a package import may sit inside a function: the modules `afotis --help` imports (so building the
#: parser loads no CasADi; designs ↔ controllers, a registry and the designs it loads, is one layer), and
#: batch, whose jobs and evaluator a campaign's client (Monte Carlo, its figures, a Dask client) uses
#: without the symbolic layer the workers build
LAZY_OK = {"cli", "designs", "params", "vehicles", "scenarios", "disturbances", "loop", "errors", "batch"}


def _imports():
    """(module's top name, target's top name, inside a function?, file:line) for every package import."""
    out = []
    for f in sorted(PACKAGE.rglob("*.py")):
        rel = f.relative_to(PACKAGE)
        pkg = ["afotis_casadi", *rel.parts[:-1]]
        tree = ast.parse(f.read_text())
        local = {id(n) for fn in ast.walk(tree) if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef))
                 for n in ast.walk(fn)}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = pkg[:len(pkg) - (node.level - 1)]
                targets = [base + node.module.split(".")] if node.module else [base + [a.name] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("afotis_casadi"):
                targets = [node.module.split(".")]
            else:
                continue
            for t in targets:
                if len(t) > 1 and t[1] != "__version__":
                    out.append((rel.parts[0].removesuffix(".py"), t[1], id(node) in local, f"{rel}:{node.lineno}"))
    return out


def test_every_module_has_a_layer():
    mods = {p.name.removesuffix(".py") for p in PACKAGE.iterdir() if p.suffix == ".py" or (p / "__init__.py").is_file()}
    assert mods - set(LAYER) == set()


def test_imports_flow_down_the_pipeline():
    upward = [f"{where}: {m} ({LAYERS[LAYER[m]][0]}) imports {t} ({LAYERS[LAYER[t]][0]})"
              for m, t, _, where in _imports() if LAYER[t] > LAYER[m]]
    assert upward == []


def test_package_imports_are_at_module_level_outside_the_cli_start():
    hidden = [f"{where}: {m} imports {t} inside a function" for m, t, local, where in _imports()
              if local and m not in LAZY_OK]
    assert hidden == []


def test_the_layering_test_sees_an_upward_and_a_hidden_import(tmp_path, monkeypatch):
    """The checks fail on a planted upward import and a planted function-local one."""
    fake = tmp_path / "afotis_casadi"
    fake.mkdir()
    (fake / "params.py").write_text("from .controllers import get\n")
    (fake / "simulate.py").write_text("def f():\n    from .plant import dynamics\n")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", fake)
    found = _imports()
    assert ("params", "controllers", False, "params.py:1") in found and LAYER["controllers"] > LAYER["params"]
    assert ("simulate", "plant", True, "simulate.py:2") in found
