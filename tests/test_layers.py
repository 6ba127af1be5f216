"""The house's layers: every import of a harness module points down (or within its layer), the
module graph has no cycle, and an import inside a function is only where the lists below say
why: four modules that keep ``import harness`` and the command line fast or a sandbox child
single-threaded until it is confined (``LAZY``), and libraries slow to import (``HEAVY``)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HARNESS = ROOT / "harness"

#: the layers from the bottom up: a module may import its own layer and those below
LAYERS = ("base", "reference", "fmi", "toolchain", "sim", "spec", "checks", "report", "studies", "plugin", "systems",
          "cli", "pytest_plugin", "top")

#: the modules that may import harness modules inside a function, and why
LAZY = {
    "harness": "the public names are imported on first use, so that `import harness` stays quick",
    "harness.cli": "each command imports the layer it calls, so that `--help` and a usage error are quick",
    "harness.studies.sandbox": "the child imports the bench only after it has confined itself (one thread)",
    "harness.report.exporters": "the formats' libraries load when a file is written: the command line lists them",
    "harness.pytest_plugin": "every pytest session loads the plugin: the Modelica tool chain only when it builds",
    "harness.toolchain.lawcache": "CasADi loads only to compile a law, not to run one the cache holds",
    "harness.studies.montecarlo": "the report's modules (jinja2) load where a study writes its report, not in "
                                  "every worker it starts",
}


#: libraries that other modules import inside the function that needs them: each is slow to
#: import (0.1 s to 1 s) and needed by one command, one check or one report only (jinja2, 25 ms,
#: is here because every worker of a study would pay it and none renders a page)
HEAVY = {"casadi", "control", "dask", "distributed", "fmpy", "jinja2", "matplotlib", "pandas", "psutil", "pymoca",
         "pyssp_standard", "scipy", "xmlschema"}


def _module(path: Path, root: Path = ROOT) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _layer(mod: str) -> str:
    parts = mod.split(".")
    if mod in ("harness", "harness.__main__"):
        return "top"
    if parts[1] in ("_version",):
        return "base"
    return parts[1]


def _imports(root: Path = ROOT) -> list[tuple[str, str, bool, int]]:
    """(importer, imported harness module, inside a function, line) for every harness import."""
    out = []
    for path in sorted((root / "harness").rglob("*.py")):
        mod = _module(path, root)
        tree = ast.parse(path.read_text(), str(path))
        inner = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                 for n in ast.walk(f)}
        typing_only = {id(n) for i in ast.walk(tree) if isinstance(i, ast.If) and "TYPE_CHECKING" in ast.unparse(i.test)
                       for n in ast.walk(i)}
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            names = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module == "harness" or node.module.startswith("harness."):
                    names = [f"{node.module}.{a.name}" for a in node.names]     # a module, or a name in one
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names if a.name.startswith("harness.")]
            for n in names:
                out.append((mod, n, id(node) in inner, node.lineno))
    return out


def _known(name: str, modules: set[str]) -> str:
    """The module an imported name belongs to (``harness.checks.Check`` -> ``harness.checks``)."""
    while name not in modules and "." in name:
        name = name.rsplit(".", 1)[0]
    return name


def _upward(root: Path) -> list[str]:
    modules = {_module(p, root) for p in (root / "harness").rglob("*.py")}
    rank = {name: i for i, name in enumerate(LAYERS)}
    up = []
    for src, dst, _, line in _imports(root):
        dst = _known(dst, modules)
        a, b = _layer(src), _layer(dst)
        if rank[b] > rank[a]:
            up.append(f"{src}:{line} imports {dst} ({a} -> {b})")
    return up


def test_no_relative_imports_and_every_import_points_down():
    up = _upward(ROOT)
    assert not up, "\n".join(up)
    for p in HARNESS.rglob("*.py"):
        tree = ast.parse(p.read_text())
        rel = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level]
        assert not rel, f"{p}: relative import at line {rel[0]}"


def test_imports_inside_functions_only_where_listed():
    found = sorted({(src, line) for src, _, inner, line in _imports() if inner and src not in LAZY})
    assert not found, "imports inside functions: " + ", ".join(f"{s}:{n}" for s, n in found)


def test_the_module_graph_has_no_cycle():
    modules = {_module(p) for p in HARNESS.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for src, dst, inner, _ in _imports():
        if not inner:
            d = _known(dst, modules)
            if d != src:
                graph[src].add(d)
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cyc = stack[stack.index(d):] + [d]
                pytest.fail("import cycle: " + " -> ".join(cyc))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_a_layer_that_imports_a_higher_one_is_found(tmp_path):
    """The checker itself: a base module importing the studies layer, and a name imported from a
    package, are reported; an import inside a function is seen as one."""
    (tmp_path / "harness" / "base").mkdir(parents=True)
    (tmp_path / "harness" / "studies").mkdir()
    for f in ("harness/__init__.py", "harness/base/__init__.py", "harness/studies/__init__.py",
              "harness/studies/verify.py"):
        (tmp_path / f).write_text("")
    (tmp_path / "harness" / "base" / "errors.py").write_text(
        "from harness.studies import verify\n\ndef f():\n    from harness.studies.verify import g\n")
    assert _upward(tmp_path) == ["harness.base.errors:1 imports harness.studies.verify (base -> studies)",
                                 "harness.base.errors:4 imports harness.studies.verify (base -> studies)"]
    assert [i[2] for i in _imports(tmp_path)] == [False, True]


def test_other_imports_inside_functions_are_of_slow_libraries_only():
    found = []
    for path in sorted(HARNESS.rglob("*.py")):
        mod = _module(path)
        if mod in LAZY:
            continue
        tree = ast.parse(path.read_text())
        for f in ast.walk(tree):
            if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for n in ast.walk(f):
                    if isinstance(n, (ast.Import, ast.ImportFrom)):
                        name = n.module if isinstance(n, ast.ImportFrom) else n.names[0].name
                        if (name or "").split(".")[0] not in HEAVY:
                            found.append(f"{mod}:{n.lineno} {name}")
    assert not found, "imports inside functions of quick modules: " + ", ".join(found)
