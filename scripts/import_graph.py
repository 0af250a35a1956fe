"""The imports between tdu's packages, read from the source with `ast`, checked and drawn.

    python scripts/import_graph.py            # print the package graph and any violation
    python scripts/import_graph.py --check    # exit 1 on a violation (tests/test_architecture.py)
    python scripts/import_graph.py --write docs/architecture.md   # refresh the diagram there

Every import counts, also one inside a function: a lazy import is still a dependency.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOP = ("core_model", "drawing", "recordings", "viewer")

# What each top-level package may import from the others (the rest of the tree imports freely).
ALLOWED = {
    "core_model": set(),
    "drawing": {"core_model"},
    "recordings": {"core_model", "drawing"},
    "viewer": {"core_model", "drawing", "recordings"},
}
# core_model's subpackages in layers: each may import only those before it, so runtime imports
# nothing and anything may use it; the root core_model/__init__.py re-exports public names.
LAYERS = ("runtime", "model", "data", "scoring", "training", "cli")
BEGIN, END = "<!-- import graph: begin -->", "<!-- import graph: end -->"


def module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules(root: Path) -> dict[str, Path]:
    found = {}
    for top in TOP:
        for path in sorted((root / top).rglob("*.py")):
            found[module_name(path, root)] = path
    return found


def imports_of(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The project modules `name` imports (a package's __init__ when a name is not a module)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            # `from pkg import sub` names a module when pkg/sub.py exists
            targets = [f"{stem}.{a.name}" if f"{stem}.{a.name}" in known else stem
                       for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] == "core_model" and len(parts) > 1 and parts[1] in LAYERS:
        return LAYERS.index(parts[1])
    return None


def package_of(module: str, known: dict[str, Path]) -> str:
    """The unit drawn in the diagram: core_model's subpackages, the other packages whole."""
    parts = module.split(".")
    if parts[0] == "core_model" and len(parts) > 1:
        sub = ".".join(parts[:2])
        if sub in known and known[sub].name == "__init__.py":
            return sub
    return parts[0]


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Each strongly connected component of more than one node (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def analyse(root: Path = ROOT) -> tuple[dict[str, set[str]], list[str]]:
    """The package graph, and every import that breaks a rule."""
    known = modules(root)
    graph = {name: imports_of(name, path, known) for name, path in known.items()}
    problems = []
    for name, targets in graph.items():
        for target in sorted(targets):
            a, b = name.split(".")[0], target.split(".")[0]
            if a != b and b not in ALLOWED[a]:
                problems.append(f"{name} imports {target}: {a} may not import {b}")
            low, high = _layer(name), _layer(target)
            if low is not None and high is not None and high > low:
                problems.append(f"{name} imports {target}: core_model.{LAYERS[low]} may not "
                                f"import core_model.{LAYERS[high]}")
    for component in cycles(graph):
        problems.append("import cycle between modules: " + ", ".join(component))
    packages: dict[str, set[str]] = {}
    for name, targets in graph.items():
        here = package_of(name, known)
        edges = packages.setdefault(here, set())
        edges.update(p for p in (package_of(t, known) for t in targets) if p != here)
    # the root core_model/__init__.py re-exports the public names: it is the package's face,
    # not a layer, so it is left out of the subpackage cycle check
    inner = {k: {t for t in v if t != "core_model"} for k, v in packages.items() if k != "core_model"}
    for component in cycles(inner):
        problems.append("import cycle between packages: " + ", ".join(component))
    return packages, problems


def mermaid(packages: dict[str, set[str]]) -> str:
    ids = {name: name.replace(".", "_") for name in packages}
    lines = ["```mermaid", "graph BT"]
    for name in sorted(packages):
        lines.append(f'    {ids[name]}["{name}"]')
    for name in sorted(packages):
        for target in sorted(packages[name]):
            lines.append(f"    {ids[name]} --> {ids[target]}")
    lines.append("```")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 on any violation")
    parser.add_argument("--write", type=Path, help="replace the diagram between the markers")
    args = parser.parse_args()
    packages, problems = analyse()
    diagram = mermaid(packages)
    if args.write:
        text = args.write.read_text()
        head, _, rest = text.partition(BEGIN)
        _, _, tail = rest.partition(END)
        if not rest:
            raise SystemExit(f"{args.write} has no {BEGIN} ... {END} markers")
        args.write.write_text(f"{head}{BEGIN}\n{diagram}\n{END}{tail}")
    elif not args.check:
        print(diagram)
    for problem in problems:
        print(problem, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
