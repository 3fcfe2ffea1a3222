"""The package's imports flow one way along the pipeline, read from the source with ``ast``."""
import ast
import graphlib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "afotis_casadi"

#: the pipeline's layers, lowest first: the sub-packages (and the few base modules every layer uses); a module
#: may import its own layer and the ones below
LAYERS = ["errors files resources __version__", "model", "operators", "design", "control", "sim", "analysis",
          "tuning", "codegen", "report", "cli __main__ __init__"]
LAYER = {name: i for i, names in enumerate(LAYERS) for name in names.split()}
#: where a package import may sit inside a function: the modules `afotis --help` imports (so building the
#: parser loads no CasADi; the registry and the users' designs it loads are one layer), and batch, whose jobs
#: and evaluator a campaign's client (Monte Carlo, its figures, a Dask client) uses without the symbolic
#: layer the workers build
LAZY_OK = {"cli", "control/designs", "model/params", "model/vehicles", "model/scenarios", "model/disturbances",
           "model/loop", "errors", "sim/batch"}


def _module_key(rel):
    """``model/params`` for ``model/params.py``, ``cli`` for anything in ``cli/``, ``tuning`` for its package."""
    parts = [*rel.parts[:-1], rel.name.removesuffix(".py")]
    if parts[0] == "cli":
        return "cli"
    return "/".join(p for p in parts if p != "__init__") or "__init__"


def _imports():
    """(module key, its layer's name, target parts, inside a function?, file:line) for every package import."""
    out = []
    for f in sorted(PACKAGE.rglob("*.py")):
        rel = f.relative_to(PACKAGE)
        pkg = ["afotis_casadi", *rel.parts[:-1]]
        tree = ast.parse(f.read_text())
        local = {id(n) for fn in ast.walk(tree) if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef))
                 for n in ast.walk(fn)}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("afotis_casadi")):
                base = pkg[:len(pkg) - (node.level - 1)] if node.level else []
                mod = base + (node.module.split(".") if node.module else [])
                # `from .x import y`: y itself when it is a module (x a package), else x
                targets = [mod + [a.name] if _is_module(mod[1:] + [a.name]) else mod for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name.split(".") for a in node.names if a.name.startswith("afotis_casadi")]
            else:
                continue
            for t in targets:
                if len(t) > 1:
                    out.append((_module_key(rel), rel.parts[0].removesuffix(".py"), t[1:], id(node) in local,
                                f"{rel}:{node.lineno}"))
    return out


def _is_module(t):
    path = PACKAGE.joinpath(*t)
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _target_key(t):
    """The module key a target (parts below ``afotis_casadi``) names: a module file or a package's ``__init__``."""
    path = PACKAGE.joinpath(*t)
    while t and not (path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()):
        t, path = t[:-1], path.parent  # `from .x import name`: the module is x
    return _module_key(Path(*t).with_suffix(".py")) if path.with_suffix(".py").is_file() else "/".join(t)


def test_every_module_has_a_layer():
    tops = {p.name.removesuffix(".py") for p in PACKAGE.iterdir() if p.suffix == ".py" or (p / "__init__.py").is_file()}
    assert tops - set(LAYER) == set()


def test_imports_flow_down_the_pipeline():
    upward = [f"{where}: {layer} imports {'.'.join(t)} ({LAYERS[LAYER[t[0]]].split()[0]})"
              for _, layer, t, _, where in _imports() if LAYER[t[0]] > LAYER[layer]]
    assert upward == []


def test_package_imports_are_at_module_level_outside_the_cli_start():
    hidden = [f"{where}: {m} imports {'.'.join(t)} inside a function" for m, _, t, local, where in _imports()
              if local and m not in LAZY_OK]
    assert hidden == []


def test_the_module_level_imports_have_no_cycle():
    """Within a layer too: the modules a module imports at load time never import it back."""
    graph = {}
    for m, _, t, local, _ in _imports():
        target = _target_key(t)
        if not local and target != m:
            graph.setdefault(m, set()).add(target)
    graphlib.TopologicalSorter(graph).prepare()  # raises CycleError naming the cycle


def test_the_layering_test_sees_an_upward_and_a_hidden_import(tmp_path, monkeypatch):
    """The checks fail on a planted upward import, a planted function-local one and a planted cycle."""
    fake = tmp_path / "afotis_casadi"
    (fake / "model").mkdir(parents=True)
    (fake / "sim").mkdir()
    (fake / "model" / "params.py").write_text("from ..control.controllers import get\n")
    (fake / "sim" / "simulate.py").write_text("from . import metrics\ndef f():\n    from ..model import plant\n")
    (fake / "sim" / "metrics.py").write_text("from .simulate import Simulator\n")
    (fake / "model" / "plant.py").write_text("")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", fake)
    found = _imports()
    assert ("model/params", "model", ["control", "controllers"], False, "model/params.py:1") in found
    assert LAYER["control"] > LAYER["model"]
    assert ("sim/simulate", "sim", ["model", "plant"], True, "sim/simulate.py:3") in found
    try:
        test_the_module_level_imports_have_no_cycle()
    except graphlib.CycleError as exc:
        assert "sim/metrics" in str(exc) and "sim/simulate" in str(exc)
    else:
        raise AssertionError("the planted cycle sim/simulate <-> sim/metrics was not seen")
