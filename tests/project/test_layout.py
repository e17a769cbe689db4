"""The shape of the project: layers whose imports point down, no cycle, imports at the top of modules,
one home per name, one module per file name."""

import ast
import graphlib
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from conftest import LONGEST_FILES, REPO

from rplan.plan.io import FILTERS_FILE, PLAN_FILE
from rplan.plan.plan_params import METHODS
from rplan.store import catalog
from rplan.store.artefact import MANIFEST
from rplan.store.cspace_stats import CSPACE_SUMMARY
from rplan.store.formats import EXPORT_FORMATS

RPLAN = REPO / "rplan"
#: Every package of the project; bench/ and tests/ are code too: they import names from their homes as well.
PACKAGES = ("rplan", "pipeline", "dashboards", "bench", "tests")
#: The project's packages as layers: rplan imports neither of the others, dashboards imports rplan only.
PACKAGE_LAYERS = {"rplan": 0, "dashboards": 1, "pipeline": 2}
#: File names any number of packages may have.
SHARED_FILE_NAMES = {"__init__.py", "__main__.py", "conftest.py"}
#: How a function-level import in pipeline/ says why it is not at the top (on its line or the line above).
DEFERRED = "# deferred:"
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


# --- the whole project: pipeline/ and dashboards/ beside rplan ---------------------------------------


def _project_modules() -> dict[str, Path]:
    return {_module(p): p for pkg in PACKAGES for p in sorted((REPO / pkg).rglob("*.py"))}


PROJECT = _project_modules()


def _is_package(mod: str) -> bool:
    return PROJECT[mod].name == "__init__.py"


def _source(mod: str, node: ast.ImportFrom) -> str:
    """The absolute module an ``ImportFrom`` in ``mod`` names (relative imports resolved)."""
    if not node.level:
        sibling = f"bench.{node.module}"  # a bench script's import of a script beside it (bench/ on its path)
        return sibling if mod.startswith("bench.") and sibling in PROJECT else node.module or ""
    base = mod.split(".") if _is_package(mod) else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _defined(tree: ast.Module) -> set[str]:
    """Names a module binds at its top level other than by importing them (defs, classes, assignments)."""
    names, todo = set(), list(tree.body)
    while todo:
        n = todo.pop()
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(n.name)
        elif isinstance(n, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            for t in n.targets if isinstance(n, ast.Assign) else [n.target]:
                names.update(x.id for x in ast.walk(t) if isinstance(x, ast.Name))
        elif isinstance(n, (ast.If, ast.Try, ast.With)):
            todo += [*n.body, *getattr(n, "orelse", []), *getattr(n, "finalbody", []),
                     *(b for h in getattr(n, "handlers", []) for b in h.body)]
    return names


TREES = {m: ast.parse(p.read_text()) for m, p in PROJECT.items()}
DEFINED = {m: _defined(t) for m, t in TREES.items()}


def _uses(mod: str) -> list[tuple[int, str, str]]:
    """(line, module, name) of every name ``mod`` takes from a project module: ``from M import name`` and
    ``M.name`` on a module imported at the top (unless the alias is rebound somewhere in the file)."""
    tree, out, aliases = TREES[mod], [], {}
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and (src := _source(mod, n)).split(".")[0] in PACKAGES:
            for a in n.names:
                if f"{src}.{a.name}" in PROJECT:
                    aliases[a.asname or a.name] = f"{src}.{a.name}"
                else:
                    out.append((n.lineno, src, a.name))
        elif isinstance(n, ast.Import):
            aliases.update({a.asname: a.name for a in n.names if a.asname and a.name in PROJECT})
    rebound = {x.id for x in ast.walk(tree) if isinstance(x, ast.Name) and isinstance(x.ctx, ast.Store)} | \
        {x.arg for x in ast.walk(tree) if isinstance(x, ast.arg)}
    out += [(x.lineno, aliases[x.value.id], x.attr) for x in ast.walk(tree)
            if isinstance(x, ast.Attribute) and isinstance(x.value, ast.Name) and x.value.id in aliases
            and x.value.id not in rebound and f"{aliases[x.value.id]}.{x.attr}" not in PROJECT]
    return out


@pytest.mark.parametrize("mod", sorted(PROJECT))
def test_every_name_is_imported_from_the_module_that_defines_it(mod):
    """No relays: a module exports only the names it defines (a package's __init__ may gather its API)."""
    relayed = [f"line {line}: {name} through {src}" for line, src, name in _uses(mod)
               if src in PROJECT and not _is_package(src) and name not in DEFINED[src]]
    assert not relayed, f"{mod} imports names through modules that do not define them: {relayed}"


def _package_deps(mod: str) -> set[str]:
    """Absolute module names ``mod`` imports (anywhere in the file)."""
    deps = set()
    for n in ast.walk(TREES[mod]):
        if isinstance(n, ast.ImportFrom):
            src = _source(mod, n)
            deps.update(f"{src}.{a.name}" if f"{src}.{a.name}" in PROJECT else src for a in n.names)
        elif isinstance(n, ast.Import):
            deps.update(a.name for a in n.names)
    return deps


@pytest.mark.parametrize("mod", sorted(m for m in PROJECT if m.split(".")[0] in PACKAGE_LAYERS))
def test_packages_import_down_only(mod):
    """rplan imports neither dashboards nor pipeline; dashboards may import rplan, never pipeline."""
    mine = PACKAGE_LAYERS[mod.split(".")[0]]
    up = sorted(d for d in _package_deps(mod) if PACKAGE_LAYERS.get(d.split(".")[0], -1) > mine)
    assert not up, f"{mod} imports a higher package: {up}"


def test_no_import_cycle_in_the_project():
    graph = {m: {d for d in _package_deps(m) if d in PROJECT and d != m and not _is_package(d)}
             for m in PROJECT if m.split(".")[0] in PACKAGE_LAYERS}
    graphlib.TopologicalSorter(graph).prepare()  # raises CycleError naming the cycle


def _nested_imports(mod: str) -> list[ast.stmt]:
    return sorted({n for f in ast.walk(TREES[mod]) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                   for n in ast.walk(f) if isinstance(n, (ast.Import, ast.ImportFrom))}, key=lambda n: n.lineno)


@pytest.mark.parametrize("mod", sorted(m for m in PROJECT if m.startswith("dashboards")))
def test_dashboards_import_at_the_top(mod):
    nested = [n.lineno for n in _nested_imports(mod)]
    assert not nested, f"{mod}: imports inside functions at lines {nested}"


@pytest.mark.parametrize("mod", sorted(m for m in PROJECT if m.startswith("pipeline")))
def test_pipeline_defers_an_import_only_saying_why(mod):
    """An import inside a function must buy something a user feels (the CLI's start-up, Prefect seeing the
    environment the CLI set up); a ``# deferred:`` comment on its line or the line above says what."""
    lines = PROJECT[mod].read_text().splitlines()
    silent = [n.lineno for n in _nested_imports(mod)
              if DEFERRED not in lines[n.lineno - 1] and DEFERRED not in lines[n.lineno - 2]]
    assert not silent, f"{mod}: imports inside functions without a '{DEFERRED}' reason at lines {silent}"


def test_no_two_modules_share_a_file_name():
    names = Counter(p.name for p in PROJECT.values() if p.name not in SHARED_FILE_NAMES)
    twice = {n: sorted(str(p.relative_to(REPO)) for p in PROJECT.values() if p.name == n)
             for n, c in names.items() if c > 1}
    assert not twice, f"file names used by more than one module: {twice}"


#: The names of the files inside artefacts; their one spelling is a constant of rplan (rplan.store, rplan.plan.io).
ARTEFACT_FILES = (MANIFEST, PLAN_FILE, FILTERS_FILE, CSPACE_SUMMARY, catalog.SUMMARY, catalog.METRICS, catalog.SUITES,
                  catalog.ASTAR_AUDIT, catalog.COMPARISON)


def _docstrings(tree: ast.Module) -> set[ast.AST]:
    return {n.body[0].value for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and n.body
            and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}


@pytest.mark.parametrize("mod", sorted(m for m in PROJECT if m.startswith(("pipeline", "dashboards"))))
def test_artefact_file_names_come_from_rplan(mod):
    """Writers and readers name an artefact's files by rplan's constants (rplan.store.catalog and the
    rplan.store / rplan.plan.io ones it points to), never by a literal of their own."""
    pattern = re.compile(r"(?<![\w.-])(" + "|".join(map(re.escape, ARTEFACT_FILES)) + r")(?![\w.-])")
    docs = _docstrings(TREES[mod])
    found = [f"line {n.lineno}: {n.value!r}" for n in ast.walk(TREES[mod])
             if isinstance(n, ast.Constant) and isinstance(n.value, str) and n not in docs and pattern.search(n.value)]
    assert not found, f"{mod} spells artefact file names itself: {found}"


# --- habits the code keeps (issue 26): private names, one list per registry, no unused argument --------

#: Underscore names of other libraries that are their public API (namedtuple's methods, os._exit).
FOREIGN_PUBLIC = {"_exit", "_replace", "_asdict", "_fields", "_make", "_field_defaults"}
#: Other libraries' private names the code reads for want of a public one: (module, name) -> why.
FOREIGN_PRIVATE = {
    ("pipeline.cli", "_actions"): "argparse: a parser's actions, to walk the subcommands (no public accessor)",
    ("pipeline.cli", "_SubParsersAction"): "argparse: the subcommands action's type (no public name)",
    ("pipeline.cli", "_run_exitfuncs"): "atexit: the exit handlers, run before os._exit skips the interpreter's end",
    ("rplan.physics.stepper", "_space"): "pymunk: the Space's cffi handle, stepped directly by the fast stepper",
}


def _own_names(tree: ast.Module) -> set[str]:
    """Every name a module binds itself: defs and classes at any depth, assigned names and attributes
    (``self._x = ...``), a class's fields."""
    own = set()
    for n in ast.walk(tree):
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            own.add(n.name)
        elif isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
            own.add(n.id)
        elif isinstance(n, ast.Attribute) and isinstance(n.ctx, ast.Store):
            own.add(n.attr)
    return own


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _foreign_private(mod: str) -> list[str]:
    tree, own = TREES[mod], _own_names(TREES[mod])
    found = [f"line {line}: {src}.{name}" for line, src, name in _uses(mod) if _private(name) and src in PROJECT]
    found += [f"line {n.lineno}: {ast.unparse(n)}" for n in ast.walk(tree)
              if isinstance(n, ast.Attribute) and _private(n.attr) and n.attr not in own
              and n.attr not in FOREIGN_PUBLIC and (mod, n.attr) not in FOREIGN_PRIVATE
              and not (isinstance(n.value, ast.Name) and n.value.id in ("self", "cls"))]
    return sorted(set(found))


@pytest.mark.parametrize("mod", sorted(m for m in PROJECT if not m.startswith("tests")))
def test_no_module_uses_another_modules_private_names(mod):
    """A ``_name`` is its module's (or its class's) own: no other module imports it or reads it off an
    object; ``self._x`` / ``cls._x`` and a module's own names are fine, dunder names are not private."""
    found = _foreign_private(mod)
    assert not found, f"{mod} uses private names of other modules: {found}"


#: Each registry's one list (its rows' names).
REGISTERED = {"clustering methods (rplan.plan.plan_params.CLUSTERING_METHODS)": set(METHODS),
              "export formats (rplan.store.formats.FORMATS)": set(EXPORT_FORMATS)}


def _literal_copies(mod: str) -> list[str]:
    """Tuple, list, set and dict literals (and ``Literal[...]``) of ``mod`` naming two or more members of
    one registry's list."""
    found = []
    for n in ast.walk(TREES[mod]):
        elts = n.elts if isinstance(n, (ast.Tuple, ast.List, ast.Set)) else n.keys if isinstance(n, ast.Dict) else []
        names = {e.value for e in elts if isinstance(e, ast.Constant) and isinstance(e.value, str)}
        for what, members in REGISTERED.items():
            if len(names & members) >= 2:
                found.append(f"line {n.lineno}: {sorted(names & members)} ({what})")
    return found


@pytest.mark.parametrize("mod", sorted(m for m in PROJECT if m.split(".")[0] in ("rplan", "pipeline", "dashboards",
                                                                                 "bench")))
def test_one_definition_of_each_method_and_format_list(mod):
    """The clustering methods and the export formats are each one registry: everyone imports its list,
    nobody writes a second one (a new method or format is then one row, not a hunt through copies)."""
    found = _literal_copies(mod)
    assert not found, f"{mod} spells a registry's list again: {found}"


#: Parameters pipeline/ keeps unread, each with its reason: (module, function, parameter) -> why.
UNUSED_ALLOWED = {
    ("pipeline.local", "validate_episodes", "address"): "pipeline.engines.Engine's method: the Dask scheduler's "
                                                        "address, which only the Prefect engine uses",
}


def _unread_parameters(mod: str) -> list[tuple[str, str, int]]:
    """(function, parameter, line) of every parameter a function of ``mod`` never reads; skipped: self/cls,
    ``_`` names, *args/**kwargs, and bodies that only document, pass or raise (protocol methods, refusals)."""
    out = []
    for f in ast.walk(TREES[mod]):
        if not isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        body = [s for s in f.body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))]
        if all(isinstance(s, (ast.Pass, ast.Raise)) for s in body):
            continue
        read = {n.id for s in f.body for n in ast.walk(s) if isinstance(n, ast.Name)}
        a = f.args
        for p in [*a.posonlyargs, *a.args, *a.kwonlyargs]:
            if p.arg not in ("self", "cls") and not p.arg.startswith("_") and p.arg not in read:
                out.append((f.name, p.arg, f.lineno))
    return out


@pytest.mark.parametrize("mod", sorted(m for m in PROJECT if m.startswith("pipeline")))
def test_no_unused_argument_in_pipeline(mod):
    """A parameter nobody reads is plumbing for nothing: delete it (an override that must keep its
    signature is listed in :data:`UNUSED_ALLOWED` with its reason)."""
    found = [f"line {line}: {fn}({p})" for fn, p, line in _unread_parameters(mod)
             if (mod, fn, p) not in UNUSED_ALLOWED]
    assert not found, f"{mod}: parameters never read: {found}"


def test_the_allowances_are_still_needed():
    """Each allowance above names a parameter still unread, or a private name still read: none outlives its cause."""
    unread = {(m, fn, p) for m in PROJECT if m.startswith("pipeline") for fn, p, _ in _unread_parameters(m)}
    assert set(UNUSED_ALLOWED) <= unread, set(UNUSED_ALLOWED) - unread
    for mod, name in FOREIGN_PRIVATE:
        assert any(isinstance(n, ast.Attribute) and n.attr == name for n in ast.walk(TREES[mod])), (mod, name)


def test_the_layout_page_names_files_that_exist():
    """docs/layout.md's "Where a new piece goes" names a file (or folder) for each kind of addition;
    each one exists."""
    text = (REPO / "docs" / "layout.md").read_text()
    section = text.split("Where a new piece goes", 1)[1].split("\n\n", 2)[1]
    kinds = [line for line in section.splitlines() if line.startswith("- ")]
    assert [k.split(":")[0] for k in kinds] == ["- a new ablation rung", "- a new clustering variant",
                                                "- a new export format", "- a new growth rule"]
    named = [p for k in kinds for p in re.findall(r"`((?:rplan|pipeline|bench)/[\w/.]*)`", k)]
    assert len(named) >= len(kinds)
    missing = [p for p in named if not (REPO / p).exists()]
    assert not missing, f"docs/layout.md names files that do not exist: {missing}"


def test_the_longest_files_conftest_puts_first_exist():
    """tests/conftest.py orders the suite by LONGEST_FILES: a renamed file would lose its place unseen."""
    assert [f for f in LONGEST_FILES if not (REPO / f).is_file()] == []
