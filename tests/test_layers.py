"""The package map, checked on the source: imports point down the layers only, no module imports itself
back through others (imports inside functions included), and only the HTTP layer uses the web framework.

    service.engine                       nothing of ours
    service.settings                     nothing of ours
    service.policies, service.store      service.engine
    service.planning                     service.engine, service.policies
    service.render                       service.engine
    service.packing                      the four above
    service.api                          all of service but the app factory and the entry point
    service.app, service.__main__        the top
    training                             service.engine, service.policies, service.planning, service.render
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OURS = ("service", "training")

ALLOWED = {
    "service": (),  # the empty package file
    "service.engine": (),
    "service.settings": (),
    "service.policies": ("service.engine",),
    "service.store": ("service.engine",),
    "service.planning": ("service.engine", "service.policies"),
    "service.render": ("service.engine",),
    "service.packing": ("service.engine", "service.policies", "service.planning", "service.store"),
    "service.api": ("service.engine", "service.policies", "service.planning", "service.store", "service.packing",
                    "service.settings", "service.render"),
    "service.app": ("service.api", "service.engine", "service.packing", "service.planning", "service.policies",
                    "service.settings", "service.store"),
    "service.__main__": ("service.app", "service.settings"),
    "training": ("service.engine", "service.policies", "service.planning", "service.render"),
}
WEB = ("fastapi", "starlette")
WEB_ALLOWED = ("service.api", "service.app")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for package in OURS for p in sorted((ROOT / package).rglob("*.py"))}


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Every module `name` imports, at any depth of its code; `from pkg import mod` counts as pkg.mod."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                out.add(sub if sub in known else target)
    return out


def graph() -> dict[str, set[str]]:
    found = modules()
    known = set(found)
    return {name: imports(name, path, known) for name, path in found.items()}


def layer(name: str) -> str:
    for prefix in sorted(ALLOWED, key=len, reverse=True):
        if name == prefix or name.startswith(prefix + "."):
            return prefix
    raise AssertionError(f"{name} is in no layer of the map")


def test_imports_point_down_the_layers() -> None:
    wrong = []
    for name, targets in graph().items():
        own = layer(name)
        for target in targets:
            if target.split(".")[0] not in OURS:
                continue
            other = layer(target)
            if other != own and other not in ALLOWED[own]:
                wrong.append(f"{name} imports {target}")
    assert not wrong, wrong


def test_no_import_cycles() -> None:
    g = graph()
    edges = {name: {t for t in targets if t in g} for name, targets in g.items()}
    cycles = []
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done

    def visit(name: str, path: list[str]) -> None:
        state[name] = 1
        for target in sorted(edges[name]):
            if state.get(target) == 1:
                cycles.append(" -> ".join([*path[path.index(target):], target]))
            elif target not in state:
                visit(target, [*path, target])
        state[name] = 2

    for name in sorted(edges):
        if name not in state:
            visit(name, [name])
    assert not cycles, cycles


def test_only_the_http_layer_imports_the_web_framework() -> None:
    users = sorted(
        name for name, targets in graph().items()
        if any(t.split(".")[0] in WEB for t in targets) and layer(name) not in WEB_ALLOWED
    )
    assert users == []


def test_the_checks_see_the_imports() -> None:
    # a check that finds nothing proves nothing: the graph holds edges it must
    g = graph()
    assert "service.engine.kernels" in g["service.engine.shipment"]
    assert "fastapi" in g["service.api.deps"]
    assert "service.packing" in g["service.api.deps"]
    assert "service.policies.features" in g["training.env"]
    assert "service.engine" in g["service.render.svg"]
