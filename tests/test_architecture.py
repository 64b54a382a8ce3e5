"""The layout's rules, checked on the code (docs/architecture.md): which package may import which, no
import cycle, function-level imports only for the optional heavy dependencies, and the map in
docs/architecture.md naming only packages and modules that exist."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

import rigcal

SRC = Path(rigcal.__file__).resolve().parent
ROOT = SRC.parent.parent
ARCHITECTURE = ROOT / "docs" / "architecture.md"

#: the algorithms and formats: none of them may import the outer layers
INNER = ("geometry", "camera", "dataset", "errors", "result", "solve", "calib", "handeye", "detect", "analysis", "io",
         "simulate", "data")
OUTER = ("cli", "report", "pipeline")
#: what the lowest floors may import of rigcal (DESIGN section 1)
FLOORS = {
    "geometry": {"errors"},
    "solve": {"errors", "solve"},
    "errors": set(),
    # the type checks of the public functions' arguments (issue 26): on the floor of errors
    "arguments": {"errors"},
    "camera": {"errors", "arguments", "geometry", "inverse_model", "camera"},
    "inverse_model": {"errors"},
    "dataset": {"errors", "arguments", "geometry"},
}
#: optional heavy dependencies: the only imports allowed inside functions (each with a one-line why)
# scipy: scipy.optimize alone costs a third of a second at start-up (issue 12: a small calibrate and
# --help must not pay for the hand-eye minimiser)
LAZY_OK = ("cv2", "dask", "distributed", "matplotlib", "scipy")


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(SRC.rglob("*.py"))}


MODULES = _modules()


def _resolve(node: ast.ImportFrom | ast.Import, module: str, is_package: bool) -> list[str]:
    """The rigcal modules an import statement loads (``from rigcal.x import y`` is ``rigcal.x.y``
    when that is a module, else ``rigcal.x``)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "rigcal"]
    base = node.module or ""
    if node.level:
        pkg = module.split(".") if is_package else module.split(".")[:-1]
        pkg = pkg[:len(pkg) - (node.level - 1)]
        base = ".".join(pkg + ([node.module] if node.module else []))
    if base.split(".")[0] != "rigcal":
        return []
    out = []
    for a in node.names:
        sub = f"{base}.{a.name}"
        out.append(sub if sub in MODULES else base)
    return out


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or \
        (isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(path: Path) -> tuple[list[tuple[ast.stmt, bool]], str]:
    """Every import of a file with whether it sits inside a function; TYPE_CHECKING blocks left out."""
    text = path.read_text()
    found: list[tuple[ast.stmt, bool]] = []

    def walk(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                found.append((child, in_function))
            walk(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    walk(ast.parse(text), False)
    return found, text


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        deps: set[str] = set()
        for node, _ in _imports(path)[0]:
            deps.update(_resolve(node, name, path.name == "__init__.py"))
        deps.discard(name)
        graph[name] = deps
    return graph


GRAPH = _graph()


def _top(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_the_walk_sees_the_whole_package():
    # a walk that silently found nothing would pass every rule below
    assert len(MODULES) > 60 and "rigcal.cli.app" in MODULES and "rigcal.calib.stage1" in MODULES
    assert "rigcal.calib.bundle" in GRAPH["rigcal.calib.stage1"]
    assert "rigcal.cli._common" in GRAPH["rigcal.cli.calibrate"]


def test_algorithms_and_formats_do_not_import_the_cli_report_or_pipeline():
    bad = sorted(f"{m} imports {d}" for m, deps in GRAPH.items() if _top(m) in INNER
                 for d in deps if _top(d) in OUTER)
    assert bad == []


def test_the_lowest_floors_import_only_what_is_below_them():
    bad = sorted(f"{m} imports {d}" for m, deps in GRAPH.items() if _top(m) in FLOORS
                 for d in deps if _top(d) not in FLOORS[_top(m)] | {"_version"})
    assert bad == []


def test_nothing_imports_the_cli():
    bad = sorted(f"{m} imports {d}" for m, deps in GRAPH.items() if _top(m) != "cli"
                 for d in deps if _top(d) == "cli")
    assert bad == []


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle_among_rigcal_modules():
    assert _cycles(GRAPH) == []


def _heavy_modules() -> set[str]:
    """The rigcal modules that load an optional heavy dependency when imported (directly or through
    another rigcal module's top-level imports)."""
    direct, top_deps = set(), {}
    for name, path in MODULES.items():
        nodes = [n for n, in_function in _imports(path)[0] if not in_function]
        roots = {a.name.split(".")[0] for n in nodes if isinstance(n, ast.Import) for a in n.names}
        roots |= {(n.module or "").split(".")[0] for n in nodes if isinstance(n, ast.ImportFrom) and not n.level}
        if roots & set(LAZY_OK):
            direct.add(name)
        top_deps[name] = {d for n in nodes for d in _resolve(n, name, path.name == "__init__.py")}
    heavy = set(direct)
    while True:
        more = {m for m, deps in top_deps.items() if m not in heavy and deps & heavy}
        if not more:
            return heavy
        heavy |= more


def test_function_level_imports_are_only_for_optional_heavy_dependencies_and_say_why():
    heavy = _heavy_modules()
    assert "rigcal.report.figures" in heavy          # matplotlib at its top
    bad = []
    for name, path in MODULES.items():
        nodes, text = _imports(path)
        lines = text.splitlines()
        for node, in_function in nodes:
            if not in_function:
                continue
            targets = _resolve(node, name, path.name == "__init__.py")
            if targets and name.startswith("rigcal.cli"):
                continue            # a command loads its implementation when it runs (cli/app.py: start-up)
            line = lines[node.lineno - 1]
            if targets:             # a rigcal module: only one that loads a heavy dependency, or (start-up,
                # issue 12) a sub-pipeline the common path never needs, said so in its comment
                ok = all(t in heavy for t in targets) or "start-up" in line
            else:
                roots = [a.name.split(".")[0] for a in node.names] if isinstance(node, ast.Import) else \
                    [(node.module or "").split(".")[0]]
                ok = all(r in LAZY_OK for r in roots)
            line = lines[node.lineno - 1]
            before = lines[node.lineno - 2].strip() if node.lineno > 1 else ""
            why = "#" in line or before.startswith("#")
            if not (ok and why):
                bad.append(f"{name}:{node.lineno}: {line.strip()}")
    assert bad == []


_NAME = re.compile(r"`((?:rigcal/)?[a-z_]+(?:/[a-z_0-9]+)*(?:/|\.py))`")


def _named_paths(text: str) -> set[str]:
    """The package and module paths the doc names in code font, relative to ``src/rigcal``.

    In a bullet that starts with a package (``- `pkg/`: `a.py`, `b.py` ...``) the modules that follow
    are that package's; elsewhere a name is relative to ``src/rigcal``.
    """
    out: set[str] = set()
    package = ""
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("- "):
            m = re.match(r"- `([a-z_]+/)`:", stripped)
            package = m.group(1) if m else ""
        elif not stripped:
            package = ""
        for name in _NAME.findall(line):
            name = name.removeprefix("rigcal/")
            out.add(name if (name.endswith("/") or "/" in name or not package) else package + name)
    return out


def test_architecture_doc_names_only_packages_and_modules_that_exist():
    paths = _named_paths(ARCHITECTURE.read_text())
    assert len(paths) >= 40, paths       # the map names every package and module
    in_repo = ("src/", "tests/", "docs/", "benchmarks/")
    missing = sorted(p for p in paths if not ((ROOT if p.startswith(in_repo) else SRC) / p.rstrip("/")).exists())
    assert missing == []


def test_doc_check_catches_a_name_that_does_not_exist():
    assert _named_paths("- `cli/`: `app.py`, `nope.py`\n\n`geometry.py` `measure/`") == \
        {"cli/", "cli/app.py", "cli/nope.py", "geometry.py", "measure/"}


def test_architecture_doc_maps_every_package():
    text = ARCHITECTURE.read_text()
    packages = sorted(p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists())
    assert [p for p in packages if f"`{p}/`" not in text] == []


@pytest.mark.parametrize("name", rigcal.__all__)
def test_every_facade_name_is_documented(name):
    obj = getattr(rigcal, name)
    assert name == "__version__" or (obj.__doc__ and len(obj.__doc__.strip()) > 20)
