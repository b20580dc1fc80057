"""The package's structure: layers that only look down, no import cycles, no private names across modules.

The layer map (:data:`vtcsuite.layers.LAYERS`) is the one place the structure is written down; the README's tour
describes it. Every import of every module is read from its source (function-local imports
included), so a back edge cannot hide inside a function.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

from vtcsuite.layers import FOLDERS as _FOLDERS
from vtcsuite.layers import LAYERS

FOLDERS = {pkg: REPO / folder for pkg, folder in _FOLDERS.items()}


def _modules():
    """Every module of the package: import name -> source path."""
    out = {}
    for pkg, folder in FOLDERS.items():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            name = ".".join([pkg, *parts]) if parts else pkg
            if pkg == "vtcsuite" and parts and parts[0] in ("analysis", "render", "scenes"):
                continue
            out[name] = path
    return out


MODULES = _modules()


def _group(name: str) -> str:
    best = max((p for p in LAYERS if name == p or name.startswith(p + ".")), key=len)
    return best


def _imports(name: str, path: Path):
    """``(target module, imported names, line)`` of every vtcsuite import in the module."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    base = name if is_pkg else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("vtcsuite"):
                    found.append((a.name, [], node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = base.split(".")
                up = parts[: len(parts) - (node.level - 1)]
                mod = ".".join(up + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("vtcsuite"):
                continue
            names = [a.name for a in node.names]
            # ``from pkg import module`` imports the module itself
            for n in names:
                if f"{mod}.{n}" in MODULES:
                    found.append((f"{mod}.{n}", [], node.lineno))
            found.append((mod, [n for n in names if f"{mod}.{n}" not in MODULES], node.lineno))
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def test_every_module_is_in_a_layer():
    for name in MODULES:
        assert _group(name) in LAYERS, name


def test_no_back_edges_and_no_sideways_edges():
    bad = []
    for name, edges in GRAPH.items():
        g = _group(name)
        for target, _, line in edges:
            if target == "vtcsuite" or target == name:
                continue
            t = _group(target)
            if t == g:
                continue
            if LAYERS[t] >= LAYERS[g]:
                bad.append(f"{MODULES[name].relative_to(REPO)}:{line}: {name} (layer {LAYERS[g]}) imports {target} "
                           f"(layer {LAYERS[t]})")
    assert not bad, "imports against the layer map:\n" + "\n".join(bad)


def test_no_import_cycles():
    adj = {n: sorted({t for t, _, _ in e if t in MODULES and t != n and t != "vtcsuite"}) for n, e in GRAPH.items()}
    # a package __init__ re-exporting its own modules is not a cycle with them
    for n in adj:
        adj[n] = [t for t in adj[n] if not (MODULES[n].name == "__init__.py" and t.startswith(n + "."))]
    state, stack, cycles = {}, [], []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for t in adj[n]:
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[n] = 2

    for n in sorted(adj):
        if n not in state:
            visit(n)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_no_private_names_imported_across_modules():
    bad = []
    for name, edges in GRAPH.items():
        for target, names, line in edges:
            for n in names:
                if n.startswith("_") and target != name:
                    bad.append(f"{MODULES[name].relative_to(REPO)}:{line}: from {target} import {n}")
    assert not bad, "private names used across modules:\n" + "\n".join(bad)


def test_every_module_imports_in_a_fresh_interpreter_without_heavy_optional_imports():
    """All modules import cleanly (no cycle at import time), and importing the whole package, the
    command line included, loads neither Mitsuba nor pyplot: they are deferred on purpose."""
    code = ("import importlib, sys\n"
            f"mods = {sorted(m for m in MODULES if m != 'vtcsuite.__main__')!r}\n"
            "for m in mods:\n    importlib.import_module(m)\n"
            "heavy = [m for m in ('mitsuba', 'drjit', 'matplotlib.pyplot') if m in sys.modules]\n"
            "print('HEAVY', heavy)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "HEAVY []" in r.stdout, r.stdout


@pytest.mark.parametrize("path", [p for p in MODULES.values() if "experiments" in p.parts or "analysis" in p.parts],
                         ids=lambda p: str(p.relative_to(REPO)))
def test_library_code_leaves_the_matplotlib_backend_alone(path):
    assert "matplotlib.use(" not in path.read_text(), f"{path} switches matplotlib's global backend"
