"""Import rules of the package layout (README, "Architecture"), read from the source with ``ast``.

* ``workers/`` never imports ``mission/`` (the Dask workers know nothing of queues or HTTP);
* each ``mission`` package imports only the packages the README allows it;
* there is no import cycle anywhere, counting imports inside functions too.

An import of ``a.b`` is an edge to module ``a.b`` (not to its parents); ``from a import b`` is
an edge to ``a.b`` when that is a module, else to ``a`` (its ``__init__``).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: package → the project packages it may import (besides itself). Order of the README table.
ALLOWED = {
    "workers": set(),
    "mission.catalogs": {"workers"},
    "mission.cluster": set(),
    "mission.maps": {"workers"},
    "mission.campaign": {"mission.catalogs", "mission.maps", "workers"},
    "mission.infer": {"workers"},
    "mission.paper": {"mission.catalogs", "workers"},
    "mission.study": {"mission.campaign", "mission.catalogs", "mission.maps", "workers"},
    "mission.schemas": {"mission.campaign", "mission.study"},
    "mission.service": {"mission.campaign", "mission.study", "mission.catalogs", "mission.cluster", "workers"},
    "mission.cli": {"mission", "workers"},
    "mission": {"mission", "workers"},  # mission/__init__.py
}


def module_files(root: Path) -> dict[str, Path]:
    out = {}
    for top in ("mission", "workers"):
        for p in (root / top).rglob("*.py"):
            parts = list(p.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def import_graph(root: Path) -> dict[str, set[str]]:
    """Module → the project modules it imports (anywhere in its body)."""
    mods = module_files(root)
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    module = ".".join(base + ([node.module] if node.module else []))
                else:
                    module = node.module or ""
                targets = [f"{module}.{a.name}" if f"{module}.{a.name}" in mods else module for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in mods:  # `import a.b.c` of a non-module name: its nearest module
                    t = t.rpartition(".")[0]
                if t and t != name:
                    graph[name].add(t)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, on, stack, out = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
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


def package_of(module: str) -> str:
    """The most specific key of :data:`ALLOWED` that owns ``module``."""
    best = ""
    for key in ALLOWED:
        if (module == key or module.startswith(key + ".")) and len(key) > len(best):
            best = key
    return best


def violations(graph) -> list[str]:
    bad = []
    for src, targets in graph.items():
        own = package_of(src)
        for t in targets:
            other = package_of(t)
            if other == own:
                continue
            allowed = ALLOWED[own]
            if not any(t == a or t.startswith(a + ".") for a in allowed):
                bad.append(f"{src} imports {t} ({own} may import only: {', '.join(sorted(allowed)) or 'nothing'})")
    return sorted(bad)


def test_every_module_has_a_rule():
    orphans = [m for m in module_files(ROOT) if not package_of(m)]
    assert not orphans, f"modules with no row in ALLOWED (add one, and to the README): {orphans}"


def test_no_import_cycles():
    found = cycles(import_graph(ROOT))
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_packages_import_only_what_they_may():
    bad = violations(import_graph(ROOT))
    assert not bad, "\n".join(bad)


def test_workers_never_import_mission():
    graph = import_graph(ROOT)
    bad = [(s, t) for s, ts in graph.items() if s.startswith("workers") for t in ts if t.startswith("mission")]
    assert not bad


@pytest.fixture
def toy(tmp_path):
    def make(files: dict[str, str]) -> Path:
        for rel, text in files.items():
            p = tmp_path / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text)
        for pkg in ("mission", "workers", "mission/campaign"):
            (tmp_path / pkg).mkdir(parents=True, exist_ok=True)
            (tmp_path / pkg / "__init__.py").touch()
        return tmp_path
    return make


def test_the_checks_catch_a_lazy_cycle_and_a_backward_import(toy):
    """The rules must be able to fail: a cycle through a function-level import, and workers → mission."""
    root = toy({"mission/campaign/a.py": "from .b import x\n",
                "mission/campaign/b.py": "def f():\n    from mission.campaign import a\n",
                "workers/w.py": "def g():\n    from mission.campaign.a import y\n"})
    graph = import_graph(root)
    assert cycles(graph) == [["mission.campaign.a", "mission.campaign.b"]]
    assert violations(graph) == ["workers.w imports mission.campaign.a (workers may import only: nothing)"]
