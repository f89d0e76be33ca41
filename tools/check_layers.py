#!/usr/bin/env python3
"""Check a package's layering: import circles, oversized modules, names used twice across layers.

Run as ``python tools/check_layers.py [PACKAGE_DIR]`` (default ``fopidlab``). Standard library only (ast),
so it runs before anything is installed and never imports the package it checks (an import could hide a circle
behind an already-imported module, or run code).

What counts as an import (every one is an edge of the graph, with its file, line and kind):

- ``import a.b`` and ``from a import b`` anywhere in the file: at module level (``module``), inside a function
  or lambda (``function``: a lazy import still closes a circle, it only delays it), or under
  ``if TYPE_CHECKING:`` (``type-checking``, left out of the graph unless ``--include-type-checking``: it is
  never executed);
- ``from a import b`` is an edge to ``a.b`` when ``a.b`` is a module of the package, to ``a`` otherwise;
  relative imports are resolved against the importing module's package;
- importing ``a.b.c`` runs ``a/__init__`` and ``a/b/__init__`` first: an edge to each of those packages too,
  except the importer's own ancestors (``--no-parent-packages`` leaves them out). A package ``__init__``
  that imports upward therefore closes a circle with every module that imports one of its submodules;
- ``importlib.import_module(...)`` / ``import_module(...)`` / ``__import__(...)`` (``dynamic``) whose argument
  is a literal string, a module-level string constant (of this module, or imported from another module of the
  package), a local variable assigned once from one of those, or an f-string ``f"{PREFIX}.{name}"`` whose
  prefix resolves: the latter is an edge to every direct submodule of ``PREFIX`` (the plug-in pattern,
  which imports whichever of them a config names). A dynamic import whose target cannot be resolved is
  reported as ``unresolved``.

Checks (``--fail-on`` picks which make the exit status 1; all are reported):

- ``cycles``: every strongly connected component of the graph with more than one module, with one circle
  through it and the edges inside it (each a candidate to cut);
- ``layers``: circles between the top-level layers (``fopidlab.models``, ``fopidlab.sim``, ... each module of
  a subpackage counted as its subpackage, a top-level module as itself): ``models -> sim -> models`` is
  a circle of layers even when no module circle closes (report only by default);
- ``size``: every module over ``--max-lines`` physical lines (default 800);
- ``names``: a module or package basename used in two different subpackages (``analysis/analyze.py`` and
  ``studies/analyze.py``; the package ``tuning/`` and the module ``studies/tuning.py``), except ``__init__``,
  ``__main__`` and ``--allow-name`` ones;
- ``private``: ``from m import _name`` of a private name from another module (report only by default);
- ``unresolved``: a dynamic import the checker could not resolve (report only by default).

``--without A:B`` leaves module A's imports of module B out of the graph: try a planned cut before making it.
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from collections import defaultdict, deque
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

CHECKS = ("cycles", "layers", "size", "names", "private", "unresolved")
DEFAULT_FAIL_ON = ("cycles", "size", "names")
IGNORED_NAMES = frozenset({"__init__", "__main__"})
_IMPORT_FUNCS = frozenset({"import_module", "__import__"})


@dataclass(frozen=True)
class Edge:
    """One import of module ``target`` by module ``source`` at ``path:line``."""

    source: str
    target: str
    path: str
    line: int
    kind: str  # module | function | type-checking | dynamic


@dataclass
class Report:
    """What the checks found; ``failed`` lists the checks of ``--fail-on`` that found something."""

    modules: int = 0
    edges: int = 0
    cycles: list[dict[str, object]] = field(default_factory=list)
    layers: list[dict[str, object]] = field(default_factory=list)
    size: list[dict[str, object]] = field(default_factory=list)
    names: list[dict[str, object]] = field(default_factory=list)
    private: list[dict[str, object]] = field(default_factory=list)
    unresolved: list[dict[str, object]] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)


def discover(package_dir: Path) -> dict[str, Path]:
    """Every module of the package under ``package_dir``: dotted name -> file (``pkg.sub`` for its __init__).

    A folder without ``__init__.py`` below the root is still walked (a namespace package)."""
    package_dir = package_dir.resolve()
    root = package_dir.name
    modules: dict[str, Path] = {}
    for path in sorted(package_dir.rglob("*.py")):
        rel = path.relative_to(package_dir)
        if any(part == "__pycache__" or part.startswith(".") for part in rel.parts):
            continue
        parts = [root, *rel.with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    # namespace folders: give every intermediate package a name, even without an __init__.py
    for name in list(modules):
        parts = name.split(".")
        for i in range(1, len(parts)):
            prefix = ".".join(parts[:i])
            if prefix not in modules:
                candidate = package_dir.parent.joinpath(*parts[:i])
                if candidate.is_dir():
                    modules.setdefault(prefix, candidate)
    return modules


def _is_package(modules: dict[str, Path], name: str) -> bool:
    path = modules.get(name)
    return path is not None and (path.is_dir() or path.name == "__init__.py")


def _base_package(modules: dict[str, Path], module: str) -> str:
    """The package a relative import of ``module`` is resolved against."""
    return module if _is_package(modules, module) else module.rpartition(".")[0]


def _resolve_relative(modules: dict[str, Path], module: str, level: int, name: str | None) -> str | None:
    if level == 0:
        return name
    base = _base_package(modules, module).split(".")
    if level - 1 > len(base) - 1:
        return None
    base = base[: len(base) - (level - 1)]
    return ".".join([*base, name] if name else base)


def _owner(modules: dict[str, Path], dotted: str) -> str | None:
    """The longest module of the package that ``dotted`` names or lies inside (None: outside the package)."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        candidate = ".".join(parts[:i])
        if candidate in modules:
            return candidate
    return None


def _is_type_checking(test: ast.expr) -> bool:
    if isinstance(test, ast.Name):
        return test.id == "TYPE_CHECKING"
    return isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"


def _string_constants(tree: ast.Module) -> dict[str, str]:
    """Module-level ``NAME = "literal"`` (or annotated) assignments."""
    out: dict[str, str] = {}
    for node in tree.body:
        value: ast.expr | None = None
        targets: list[ast.expr] = []
        if isinstance(node, ast.Assign):
            value, targets = node.value, list(node.targets)
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            value, targets = node.value, [node.target]
        if isinstance(value, ast.Constant) and isinstance(value.value, str):
            for target in targets:
                if isinstance(target, ast.Name):
                    out[target.id] = value.value
    return out


class _Visitor(ast.NodeVisitor):
    """Collects the imports of one module, and whether each sits in a function or a TYPE_CHECKING block."""

    def __init__(self, checker: LayerGraph, module: str, path: Path) -> None:
        self.checker = checker
        self.module = module
        self.path = path
        self.where = checker.display(path)  # resolved once: Path.resolve per import is slow
        self.function_depth = 0
        self.type_checking_depth = 0
        self.imported_names: dict[str, tuple[str, str]] = {}  # local name -> (module, attribute)
        self.scopes: list[
            dict[str, ast.expr]
        ] = []  # per enclosing function: local name -> its one assigned value

    def _kind(self) -> str:
        if self.type_checking_depth:
            return "type-checking"
        return "function" if self.function_depth else "module"

    def _add(self, target: str | None, line: int, kind: str | None = None) -> None:
        if target is None:
            return
        owner = _owner(self.checker.modules, target)
        if owner is None or owner == self.module:
            return
        where, kind = self.where, kind or self._kind()
        self.checker.add_edge(Edge(self.module, owner, where, line, kind))
        if self.checker.parent_packages:
            # importing a.b.c runs a/__init__ and a/b/__init__ first: an edge to each package on the way,
            # except our own ancestors (already being imported when this module runs)
            parts = owner.split(".")
            mine = self.module.split(".")
            for i in range(1, len(parts)):
                package = ".".join(parts[:i])
                if package != self.module and mine[:i] != parts[:i]:
                    self.checker.add_edge(Edge(self.module, package, where, line, kind))

    def _function(self, node: ast.AST) -> None:
        self.function_depth += 1
        assigned: dict[str, list[ast.expr]] = defaultdict(list)
        for child in ast.walk(node):
            if isinstance(child, ast.Assign):
                for target in child.targets:
                    if isinstance(target, ast.Name):
                        assigned[target.id].append(child.value)
            elif isinstance(child, ast.AnnAssign) and isinstance(child.target, ast.Name) and child.value:
                assigned[child.target.id].append(child.value)
        # a name assigned once in the function can be resolved through its value; one assigned twice cannot
        self.scopes.append({name: values[0] for name, values in assigned.items() if len(values) == 1})
        self.generic_visit(node)
        self.scopes.pop()
        self.function_depth -= 1

    visit_FunctionDef = _function
    visit_AsyncFunctionDef = _function
    visit_Lambda = _function

    def visit_If(self, node: ast.If) -> None:
        if _is_type_checking(node.test):
            self.type_checking_depth += 1
            for child in node.body:
                self.visit(child)
            self.type_checking_depth -= 1
            for child in node.orelse:
                self.visit(child)
            return
        self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, node.lineno)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        base = _resolve_relative(self.checker.modules, self.module, node.level, node.module)
        if base is None:
            return
        for alias in node.names:
            sub = f"{base}.{alias.name}"
            if alias.name != "*" and sub in self.checker.modules:
                self._add(sub, node.lineno)
            else:
                self._add(base, node.lineno)
                if (
                    alias.name.startswith("_")
                    and not alias.name.startswith("__")
                    and _owner(self.checker.modules, base) is not None
                ):
                    self.checker.private.append(
                        {
                            "module": self.module,
                            "imports": f"{base}.{alias.name}",
                            "where": f"{self.where}:{node.lineno}",
                        }
                    )
            self.imported_names[alias.asname or alias.name] = (base, alias.name)
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        name = (
            func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
        )
        if name in _IMPORT_FUNCS and node.args:
            self._dynamic(node)
        self.generic_visit(node)

    def _dynamic(self, node: ast.Call) -> None:
        arg = node.args[0]
        package = node.args[1] if len(node.args) > 1 else None
        for keyword in node.keywords:
            if keyword.arg == "package":
                package = keyword.value
        kind = "type-checking" if self.type_checking_depth else "dynamic"
        targets = self._resolve_dynamic(arg)
        if targets is None:
            self.checker.unresolved.append(
                {
                    "module": self.module,
                    "where": f"{self.where}:{node.lineno}",
                    "code": ast.unparse(node),
                }
            )
            return
        for target in targets:
            if not target.startswith("."):
                self._add(target, node.lineno, kind)
                continue
            # relative: import_module(".x", package=P) resolves against the package P (``__package__``: ours)
            anchor: str | None = None
            if isinstance(package, ast.Name) and package.id == "__package__":
                anchor = _base_package(self.checker.modules, self.module)
            elif package is not None:
                anchor = self._constant(package)
            if anchor is None:
                self.checker.unresolved.append(
                    {
                        "module": self.module,
                        "where": f"{self.where}:{node.lineno}",
                        "code": ast.unparse(node),
                    }
                )
                continue
            level = len(target) - len(target.lstrip("."))
            parts = anchor.split(".")
            if level - 1 >= len(parts):
                continue
            rest = target.lstrip(".")
            self._add(
                ".".join(parts[: len(parts) - (level - 1)] + ([rest] if rest else [])), node.lineno, kind
            )

    def _constant(self, expr: ast.expr) -> str | None:
        """The string ``expr`` evaluates to, when it is a literal or a known module-level constant."""
        if isinstance(expr, ast.Constant) and isinstance(expr.value, str):
            return expr.value
        if isinstance(expr, ast.Name):
            own = self.checker.constants.get(self.module, {})
            if expr.id in own:
                return own[expr.id]
            if expr.id in self.imported_names:
                source, attribute = self.imported_names[expr.id]
                return self.checker.constants.get(source, {}).get(attribute)
        if isinstance(expr, ast.BinOp) and isinstance(expr.op, ast.Add):
            left, right = self._constant(expr.left), self._constant(expr.right)
            if left is not None and right is not None:
                return left + right
        return None

    def _resolve_dynamic(self, arg: ast.expr, depth: int = 0) -> list[str] | None:
        if isinstance(arg, ast.Name) and depth < 8:
            for scope in reversed(self.scopes):
                if arg.id in scope:
                    return self._resolve_dynamic(scope[arg.id], depth + 1)
        value = self._constant(arg)
        if value is not None:
            return [value]
        if isinstance(arg, ast.JoinedStr):
            prefix = ""
            values = list(arg.values)
            while values:
                part = values[0]
                if isinstance(part, ast.Constant) and isinstance(part.value, str):
                    prefix += part.value
                elif (
                    isinstance(part, ast.FormattedValue)
                    and part.format_spec is None
                    and ((known := self._constant(part.value)) is not None)
                ):
                    prefix += known
                else:
                    break
                values.pop(0)
            if not values:
                return [prefix]
            if prefix.endswith(".") and len(values) == 1 and isinstance(values[0], ast.FormattedValue):
                package = prefix[:-1]
                return [m for m in self.checker.modules if m.rpartition(".")[0] == package] or None
        return None


class ImportGraph:
    """Modules and the imports between them, and the circles in that graph."""

    def __init__(
        self,
        modules: Iterable[str],
        edges: Iterable[Edge] = (),
        include_type_checking: bool = False,
        without: Iterable[tuple[str, str]] = (),
    ) -> None:
        self.nodes: list[str] = sorted(set(modules))
        self.include_type_checking = include_type_checking
        self.without: set[tuple[str, str]] = set(without)
        self.edges: list[Edge] = []
        self._seen: set[Edge] = set()
        for edge in edges:
            self.add_edge(edge)

    def add_edge(self, edge: Edge) -> None:
        if edge not in self._seen:  # ``from m import a, b`` is one edge, not two
            self._seen.add(edge)
            self.edges.append(edge)

    def graph(self) -> dict[str, set[str]]:
        """Module -> the modules it imports (type-checking imports only when asked for)."""
        out: dict[str, set[str]] = {name: set() for name in self.nodes}
        for edge in self.edges:
            if self._counts(edge):
                out[edge.source].add(edge.target)
        return out

    def _counts(self, edge: Edge) -> bool:
        """Whether ``edge`` counts: not a TYPE_CHECKING one (unless asked), not cut by ``without``."""
        if edge.kind == "type-checking" and not self.include_type_checking:
            return False
        return (edge.source, edge.target) not in self.without

    def components(self) -> list[list[str]]:
        """The strongly connected components with more than one module (Tarjan, iterative), sorted."""
        graph = self.graph()
        index: dict[str, int] = {}
        low: dict[str, int] = {}
        on_stack: set[str] = set()
        stack: list[str] = []
        result: list[list[str]] = []
        counter = 0
        for start in sorted(graph):
            if start in index:
                continue
            work: list[tuple[str, Iterable[str]]] = [(start, iter(sorted(graph[start])))]
            index[start] = low[start] = counter
            counter += 1
            stack.append(start)
            on_stack.add(start)
            while work:
                node, children = work[-1]
                advanced = False
                for child in children:
                    if child not in index:
                        index[child] = low[child] = counter
                        counter += 1
                        stack.append(child)
                        on_stack.add(child)
                        work.append((child, iter(sorted(graph[child]))))
                        advanced = True
                        break
                    if child in on_stack:
                        low[node] = min(low[node], index[child])
                if advanced:
                    continue
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        result.append(sorted(component))
        return sorted(result)

    def shortest_path(self, start: str, goal: str, within: set[str]) -> list[str] | None:
        """The shortest import chain start -> ... -> goal through modules of ``within`` (BFS)."""
        graph = self.graph()
        previous: dict[str, str | None] = {start: None}
        queue = deque([start])
        while queue:
            node = queue.popleft()
            for child in sorted(graph[node]):
                if child not in within or child in previous:
                    continue
                previous[child] = node
                if child == goal:
                    path = [child]
                    cursor: str | None = node
                    while cursor is not None:
                        path.append(cursor)
                        cursor = previous[cursor]
                    return path[::-1]
                queue.append(child)
        return None

    def cycle_findings(self) -> list[dict[str, object]]:
        out: list[dict[str, object]] = []
        for component in self.components():
            members = set(component)
            first = component[0]
            circle: list[str] | None = None
            for child in sorted(self.graph()[first]):
                if child in members:
                    back = self.shortest_path(child, first, members) if child != first else [first]
                    if back is not None and (circle is None or len(back) + 1 < len(circle)):
                        circle = [first, *back]
            closing: list[dict[str, object]] = []
            for edge in sorted(self.edges, key=lambda e: (e.source, e.target, e.line)):
                if edge.source in members and edge.target in members and self._counts(edge):
                    # the circle this import closes: it, then the shortest way back to its importer
                    back = self.shortest_path(edge.target, edge.source, members) or []
                    closing.append({**asdict(edge), "closes": [edge.source, *back]})
            out.append({"modules": component, "circle": circle, "edges": closing})
        return out


class LayerGraph(ImportGraph):
    """The import graph of one package (parsed, never imported) and the findings of the checks on it."""

    def __init__(
        self,
        package_dir: Path,
        include_type_checking: bool = False,
        without: Iterable[tuple[str, str]] = (),
        parent_packages: bool = True,
    ) -> None:
        self.package_dir = Path(package_dir)
        self.parent_packages = parent_packages
        self.modules = discover(self.package_dir)
        super().__init__(self.modules, (), include_type_checking, without)
        self.private: list[dict[str, object]] = []
        self.unresolved: list[dict[str, object]] = []
        self.lines: dict[str, int] = {}
        trees: dict[str, ast.Module] = {}
        for name, path in self.modules.items():
            if path.is_dir():
                continue
            text = path.read_text(encoding="utf-8")
            self.lines[name] = len(text.splitlines())
            trees[name] = ast.parse(text, filename=str(path))
        self.constants = {name: _string_constants(tree) for name, tree in trees.items()}
        self._propagate_constants(trees)
        for name, tree in trees.items():
            _Visitor(self, name, self.modules[name]).visit(tree)

    def _propagate_constants(self, trees: dict[str, ast.Module]) -> None:
        """A string constant re-exported by ``from m import NAME`` at module level is a constant of the
        re-exporting module too (a facade's ``STUDY_PACKAGE``), through chains of re-exports."""
        for _ in range(8):
            changed = False
            for name, tree in trees.items():
                for node in tree.body:
                    if not isinstance(node, ast.ImportFrom):
                        continue
                    source = _resolve_relative(self.modules, name, node.level, node.module)
                    known = self.constants.get(source or "", {})
                    for alias in node.names:
                        local = alias.asname or alias.name
                        if alias.name in known and local not in self.constants[name]:
                            self.constants[name][local] = known[alias.name]
                            changed = True
            if not changed:
                return

    def display(self, path: Path) -> str:
        """``path`` relative to the working folder when it lies inside it (shorter reports)."""
        try:
            return str(path.resolve().relative_to(Path.cwd().resolve()))
        except ValueError:
            return str(path)

    def layer_of(self, module: str) -> str:
        """The top-level layer ``module`` belongs to: ``root.sub`` for anything under ``root/sub/``."""
        parts = module.split(".")
        return ".".join(parts[:2])

    def layer_findings(self) -> list[dict[str, object]]:
        """Circles in the graph of layers (an edge per import between two different layers)."""
        layer_edges: dict[tuple[str, str], Edge] = {}
        for edge in self.edges:
            if not self._counts(edge):
                continue
            a, b = self.layer_of(edge.source), self.layer_of(edge.target)
            if a != b and a != self.package_dir.name and b != self.package_dir.name:
                layer_edges.setdefault(
                    (a, b), Edge(a, b, edge.path, edge.line, f"{edge.source}->{edge.target}")
                )
        layered = ImportGraph({self.layer_of(m) for m in self.modules}, layer_edges.values(), True)
        out: list[dict[str, object]] = []
        for finding in layered.cycle_findings():
            edges = finding["edges"]
            assert isinstance(edges, list)
            imports = [f"{e['kind']} ({e['path']}:{e['line']})" for e in edges]
            out.append({"layers": finding["modules"], "circle": finding["circle"], "imports": imports})
        return out

    def size_findings(self, max_lines: int) -> list[dict[str, object]]:
        return [
            {"module": name, "lines": lines, "path": self.display(self.modules[name])}
            for name, lines in sorted(self.lines.items(), key=lambda item: -item[1])
            if lines > max_lines
        ]

    def name_findings(self, allowed: Iterable[str] = ()) -> list[dict[str, object]]:
        """Basenames (modules and packages, not the root) that occur under more than one parent package."""
        allowed = set(allowed) | IGNORED_NAMES
        by_name: dict[str, list[str]] = defaultdict(list)
        for name in self.modules:
            parent, _, base = name.rpartition(".")
            if parent and base not in allowed:
                by_name[base].append(name)
        out: list[dict[str, object]] = []
        for base, names in sorted(by_name.items()):
            parents = {n.rpartition(".")[0] for n in names}
            if len(parents) > 1:
                out.append({"name": base, "modules": sorted(names)})
        return out


def check(
    package_dir: Path,
    max_lines: int = 800,
    fail_on: Sequence[str] = DEFAULT_FAIL_ON,
    allowed_names: Iterable[str] = (),
    include_type_checking: bool = False,
    without: Iterable[tuple[str, str]] = (),
    parent_packages: bool = True,
) -> Report:
    """Run every check on ``package_dir``; ``Report.failed`` holds the ``fail_on`` checks with findings.

    ``without``: (importer, imported) module pairs whose imports are left out of the graph, to try a planned
    cut before making it."""
    graph = LayerGraph(package_dir, include_type_checking, without, parent_packages)
    report = Report(modules=sum(1 for p in graph.modules.values() if not p.is_dir()), edges=len(graph.edges))
    report.cycles = graph.cycle_findings()
    report.layers = graph.layer_findings()
    report.size = graph.size_findings(max_lines)
    report.names = graph.name_findings(allowed_names)
    report.private = graph.private
    report.unresolved = graph.unresolved
    report.failed = [name for name in fail_on if getattr(report, name)]
    return report


def format_report(report: Report, max_lines: int, verbose: bool = False) -> str:
    """The report as lines for a terminal."""
    lines = [f"{report.modules} modules, {report.edges} import edges"]
    lines.append(f"cycles: {len(report.cycles)} strongly connected component(s)")
    for i, finding in enumerate(report.cycles, 1):
        modules = finding["modules"]
        assert isinstance(modules, list)
        circle = finding["circle"]
        lines.append(f"  [{i}] {len(modules)} modules: {', '.join(modules)}")
        if isinstance(circle, list):
            lines.append(f"      circle: {' -> '.join(circle)}")
        edges = finding["edges"]
        assert isinstance(edges, list)
        pairs: dict[tuple[str, str], list[dict[str, object]]] = defaultdict(list)
        for edge in edges:
            pairs[(str(edge["source"]), str(edge["target"]))].append(edge)
        lines.append(f"      {len(pairs)} import(s) inside (importer -> imported: kind@line, ...):")
        for (source, target), group in sorted(pairs.items()):
            where = ", ".join(f"{e['kind']}@{e['line']}" for e in group)
            lines.append(f"        {source} -> {target}  [{group[0]['path']}: {where}]")
            if verbose:
                closes = group[0]["closes"]
                assert isinstance(closes, list)
                lines.append(f"            closes: {' -> '.join(closes)}")
    lines.append(f"layers: {len(report.layers)} circle(s) between top-level layers (root package left out)")
    for finding in report.layers:
        layers = finding["layers"]
        circle = finding["circle"]
        imports = finding["imports"]
        assert isinstance(layers, list) and isinstance(imports, list)
        lines.append(
            f"  {', '.join(layers)}"
            + (f"; circle: {' -> '.join(circle)}" if isinstance(circle, list) else "")
        )
        for item in imports:
            lines.append(f"    first import: {item}")
    lines.append(f"size: {len(report.size)} module(s) over {max_lines} lines")
    for item in report.size:
        lines.append(f"  {item['module']}: {item['lines']} lines")
    lines.append(f"names: {len(report.names)} basename(s) used in more than one package")
    for item in report.names:
        modules = item["modules"]
        assert isinstance(modules, list)
        lines.append(f"  {item['name']}: {', '.join(modules)}")
    lines.append(f"private: {len(report.private)} import(s) of another module's private name")
    for item in report.private:
        lines.append(f"  {item['module']} imports {item['imports']}  ({item['where']})")
    lines.append(f"unresolved: {len(report.unresolved)} dynamic import(s) not resolved")
    for item in report.unresolved:
        lines.append(f"  {item['where']}: {item['code']}")
    lines.append("FAILED: " + ", ".join(report.failed) if report.failed else "OK")
    return "\n".join(lines)


def _checks(text: str) -> list[str]:
    names = [part.strip() for part in text.split(",") if part.strip()]
    unknown = [name for name in names if name not in CHECKS]
    if unknown:
        raise argparse.ArgumentTypeError(
            f"unknown check(s) {', '.join(unknown)}; choose from {', '.join(CHECKS)}"
        )
    return names


def _pair(text: str) -> tuple[str, str]:
    source, sep, target = text.partition(":")
    if not sep or not source or not target:
        raise argparse.ArgumentTypeError(f"expected IMPORTER:IMPORTED, got {text!r}")
    return source.strip(), target.strip()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument(
        "package", nargs="?", default="fopidlab", help="the package folder (default: fopidlab)"
    )
    parser.add_argument("--max-lines", type=int, default=800, help="the most lines a module may have (800)")
    parser.add_argument(
        "--fail-on",
        type=_checks,
        default=list(DEFAULT_FAIL_ON),
        help=f"comma-separated checks that fail the run, of {', '.join(CHECKS)} "
        f"(default {','.join(DEFAULT_FAIL_ON)}; '' reports only)",
    )
    parser.add_argument(
        "--allow-name", action="append", default=[], help="a basename that may repeat (repeatable)"
    )
    parser.add_argument(
        "--include-type-checking",
        action="store_true",
        help="count imports under `if TYPE_CHECKING:` as edges too",
    )
    parser.add_argument(
        "--without",
        type=_pair,
        action="append",
        default=[],
        metavar="A:B",
        help="leave module A's imports of module B out of the graph (try a planned cut; repeatable)",
    )
    parser.add_argument(
        "--no-parent-packages",
        action="store_true",
        help="count `import a.b.c` as an edge to a.b.c only, not also to the packages a.b it runs first",
    )
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("-v", "--verbose", action="store_true", help="print the circle each edge closes")
    args = parser.parse_args(argv)
    package = Path(args.package)
    if not package.is_dir():
        print(f"check_layers: {package}: not a folder", file=sys.stderr)
        return 2
    try:
        report = check(
            package,
            args.max_lines,
            args.fail_on,
            args.allow_name,
            args.include_type_checking,
            args.without,
            not args.no_parent_packages,
        )
    except SyntaxError as exc:
        print(f"check_layers: {exc.filename}:{exc.lineno}: {exc.msg}", file=sys.stderr)
        return 2
    print(
        json.dumps(asdict(report), indent=2)
        if args.json
        else format_report(report, args.max_lines, args.verbose)
    )
    return 1 if report.failed else 0


if __name__ == "__main__":
    sys.exit(main())
