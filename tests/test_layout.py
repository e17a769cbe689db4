"""The shape of rplan: layers whose imports point down, no cycle, imports at the top of modules."""

import ast
import graphlib
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
RPLAN = REPO / "rplan"
#: Lower layers never import higher ones (rplan/__init__ is the root: it imports no layer).
LAYERS = {"lattice": 0, "store": 1, "plan": 2, "physics": 3, "export": 4}


def _module(path: Path) -> str:
    return ".".join(path.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")


def _imports(path: Path) -> tuple[set[str], list[int]]:
    """rplan modules imported by ``path`` (resolved), and the lines of imports inside functions."""
    tree = ast.parse(path.read_text())
    deps, nested = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("rplan"):
            for a in node.names:
                full = f"{node.module}.{a.name}"
                deps.add(full if (RPLAN.parent / Path(*full.split("."))).with_suffix(".py").exists()
                         or (RPLAN.parent / Path(*full.split("."))).is_dir() else node.module)
        elif isinstance(node, ast.Import):
            deps.update(a.name for a in node.names if a.name.startswith("rplan"))
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            nested += [n.lineno for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom))]
    return deps, nested


MODULES = {_module(p): p for p in sorted(RPLAN.rglob("*.py"))}


def _layer(mod: str) -> int | None:
    parts = mod.split(".")
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_imports_point_down_and_sit_at_the_top(mod):
    deps, nested = _imports(MODULES[mod])
    assert not nested, f"{mod}: imports inside functions at lines {nested}"
    mine = _layer(mod)
    for d in deps:
        theirs = _layer(d)
        if mine is None:  # the root package imports no layer
            assert theirs is None, f"rplan/__init__ imports {d}"
        elif theirs is not None:
            assert theirs <= mine, f"{mod} (layer {mine}) imports {d} (layer {theirs})"


def test_no_import_cycle():
    graph = {m: {d for d in _imports(p)[0] if d in MODULES and d != m} for m, p in MODULES.items()}
    # a package's __init__ is imported with any of its modules: not an edge of a cycle by itself
    ts = graphlib.TopologicalSorter({m: {d for d in ds if not MODULES[d].name == "__init__.py"} for m, ds in graph.items()})
    ts.prepare()  # raises CycleError naming the cycle


def test_importing_the_lattice_loads_no_higher_layer():
    code = ("import sys, rplan.lattice, rplan.lattice.search, rplan.lattice.nearest, rplan.lattice.transitions;"
            "print(sorted(m for m in sys.modules if m.startswith(('rplan.plan', 'rplan.physics', 'rplan.store',"
            " 'rplan.export', 'pipeline', 'prefect'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_rplan_never_imports_prefect_pipeline_or_dashboards():
    for mod, p in MODULES.items():
        for node in ast.walk(ast.parse(p.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(n.split(".")[0] in ("prefect", "pipeline", "dashboards") for n in names), mod
