"""Import layering, checked on the source (ast): the core (``ngel``) never imports the harness
(``bench``); harness libraries never import the CLI layer (``bench.cli``, ``bench.commands``); no
import cycles among the project's modules. Every import counts: module level, inside functions,
and under ``if TYPE_CHECKING`` (a type-only import is still a dependency)."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("ngel", "bench")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _imports(path: Path, name: str, known: set[str]) -> set[str]:
    """Project modules imported by a module (``from a import b`` counts ``a.b`` when it is a module)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:  # `import a.b.c` of a non-module attribute -> its module
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    return {m: _imports(p, m, known) for m, p in mods.items()}


def _is_cli(m: str) -> bool:
    return m == "bench.cli" or m == "bench.commands" or m.startswith("bench.commands.")


def test_graph_sees_imports():  # the checks below are only as good as this parser
    g = _graph()
    assert "ngel.types" in g["ngel.mapping.submap"]
    assert "bench.runner" in g["bench.commands.run"]
    assert "ngel.tracking.worker" in g["bench.errors"]  # an import inside a function counts


def test_core_never_imports_harness():
    bad = sorted(f"{m} -> {d}" for m, deps in _graph().items() if m.startswith("ngel")
                 for d in deps if d.split(".")[0] == "bench")
    assert bad == []


def test_libraries_never_import_cli():
    bad = sorted(f"{m} -> {d}" for m, deps in _graph().items() if m.startswith("bench") and not _is_cli(m)
                 for d in deps if _is_cli(d))
    assert bad == []


def _cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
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

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    # a module taking a name from its own package's __init__ (which imports it) is not a cycle of concepts
    g = {m: {d for d in deps if not (m.startswith(d + ".") and d in _modules())} for m, deps in _graph().items()}
    assert _cycles(g) == []
