"""The import rules of the tree: layers that only point down, and no import cycles.

Layers, lowest first (docs/architecture.md):

- ground: ``rt_core`` and its subpackages except ``rt_core.controller``; imports only the ground;
- processes: ``rt_core.controller``, ``planner``, ``simhost``, ``perception_stub``; each imports
  the ground and itself, never another process nor ``deploy``;
- top: ``deploy``; imports anything.

Every import counts, at module level or inside a function, and ``importlib.import_module`` of a
constant name; only imports under ``if TYPE_CHECKING:`` do not (they never run). A cycle is a set
of modules that import each other, directly or through others.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

PACKAGES = ("rt_core", "planner", "simhost", "perception_stub", "deploy")
PROCESSES = ("rt_core.controller", "planner", "simhost", "perception_stub")


@dataclass(frozen=True)
class Import:
    importer: str
    imported: str
    file: Path
    line: int


def component(module: str) -> str:
    """``ground``, ``deploy`` or the process a module belongs to."""
    for p in PROCESSES:
        if module == p or module.startswith(p + "."):
            return p
    if module == "deploy" or module.startswith("deploy."):
        return "deploy"
    return "ground"


def modules(root: Path) -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = f.relative_to(root).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = f
    return out


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def _imported_names(module: str, file: Path, tree: ast.AST) -> list[tuple[str, int]]:
    names: list[tuple[str, int]] = []
    is_pkg = file.name == "__init__.py"

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for n in node.orelse:
                visit(n)
            return
        if isinstance(node, ast.Import):
            names.extend((a.name, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base[: len(base) - node.level + (1 if is_pkg else 0)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names.extend((f"{mod}.{a.name}", node.lineno) for a in node.names)
        elif (
            isinstance(node, ast.Call)
            and (getattr(node.func, "attr", None) or getattr(node.func, "id", None))
            == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            names.append((node.args[0].value, node.lineno))
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return names


def imports(root: Path) -> list[Import]:
    """Every import of one of the project's modules by another, resolved to the module."""
    mods = modules(root)
    out = []
    for name, f in mods.items():
        for target, line in _imported_names(name, f, ast.parse(f.read_text(), str(f))):
            parts = target.split(".")
            while parts and ".".join(parts) not in mods:
                parts.pop()  # "pkg.mod.Name" -> "pkg.mod"
            if parts and ".".join(parts) != name:
                out.append(Import(name, ".".join(parts), f, line))
    return out


def layer_violations(root: Path) -> list[str]:
    """Imports that point up or sideways, one line each naming file, line and rule."""
    bad = []
    for imp in imports(root):
        src, dst = component(imp.importer), component(imp.imported)
        if src == "deploy" or src == dst or dst == "ground":
            continue
        where = f"{imp.file.relative_to(root)}:{imp.line}"
        rule = (
            "the ground imports no process"
            if src == "ground"
            else "processes never import each other"
        )
        if dst == "deploy":
            rule = "nothing below deploy imports it"
        bad.append(f"{where}: {imp.importer} ({src}) imports {imp.imported} ({dst}): {rule}")
    return bad


def cycles(root: Path) -> list[list[str]]:
    """Strongly connected sets of more than one module (Tarjan), each sorted."""
    graph: dict[str, set[str]] = {m: set() for m in modules(root)}
    for imp in imports(root):
        graph[imp.importer].add(imp.imported)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            scc = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                scc.append(w)
                if w == v:
                    break
            if len(scc) > 1:
                found.append(sorted(scc))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return found
