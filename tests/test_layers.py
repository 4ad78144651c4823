"""DESIGN.md's one-way imports, checked on the source: no module imports a layer above its
own, and no two modules import each other (directly or round a longer circle)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("manta", "sim_bridge", "services")
ALGORITHMS = (
    "manta.model",
    "manta.world",
    "manta.plan",
    "manta.monitor",
    "manta.control",
    "manta.msgs",
    "manta.msgs_convert",
    "manta.proto",
)
TOP = ("manta.cli", "manta.bench")
# what each layer may not import (DESIGN.md, "Layout: who owns what")
FORBIDDEN = {
    ALGORITHMS: ("sim_bridge", "services", *TOP),
    ("sim_bridge",): ("services", *TOP, "manta.plan", "manta.monitor", "manta.control"),
    ("services",): ("manta.cli", "sim_bridge"),
    ("manta.bench",): ("manta.cli",),
}


def _under(module: str, prefixes) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            if path.name.endswith("_pb2.py"):
                continue
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _imports(path: Path, known: dict) -> set[str]:
    """The project modules ``path`` imports (at any depth of the file), resolved to the
    longest known module name."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # ``from package import module`` imports the module, not the package's face
            subs = [f"{node.module}.{a.name}" for a in node.names]
            names = [n for n in subs if n in known]
            if len(names) < len(subs):
                names.append(node.module)
        for name in names:
            best = max(
                (k for k in known if name == k or name.startswith(k + ".")), key=len, default=None
            )
            if best is not None:
                found.add(best)
    return found


def _graph() -> dict[str, set[str]]:
    known = _modules()
    return {m: _imports(p, known) - {m} for m, p in known.items()}


def test_no_module_imports_a_layer_above_its_own():
    offending = []
    for module, imported in _graph().items():
        for layer, forbidden in FORBIDDEN.items():
            if _under(module, layer):
                offending += [
                    f"{module} imports {dst}" for dst in sorted(imported) if _under(dst, forbidden)
                ]
    assert not offending, "imports against DESIGN's layers:\n" + "\n".join(offending)


def test_no_modules_import_each_other_round_a_circle():
    graph = _graph()
    index, low, stack, on_stack, circles = {}, {}, [], set(), []
    counter = [0]

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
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
                circles.append(" <-> ".join(sorted(component)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not circles, "import circles:\n" + "\n".join(circles)
