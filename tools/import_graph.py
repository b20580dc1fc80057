"""The package's import picture: module -> module edges grouped by layer, cycles, back edges, sizes.

Usage::

    .venv/bin/python tools/import_graph.py                      # writes reports/architecture/
    .venv/bin/python tools/import_graph.py --root /tmp/before --out /tmp/before-arch

writes ``imports.md`` (a Mermaid ``graph TD`` with one subgraph per layer, a table of layers,
modules and lines, and the cycles and edges against the layer map) and ``imports.png`` (modules as
boxes in rows by layer, highest on top, arrows from importer to imported), and prints the findings.

Standalone on purpose: it reads the sources (``ast``) and imports nothing of the package but its
layer map (``vtcsuite/layers.py``, loaded from the file: the one map ``tests/test_layers.py``
enforces), so it also reads an older checkout (``--root``) whose modules do not import today.
Every import is read, function-local ones included (dashed in the picture: deferred on purpose
for Mitsuba and matplotlib, or hiding an edge). matplotlib is imported inside the drawing function
and used through ``matplotlib.figure.Figure`` only (the global backend is left alone).
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from pathlib import Path


def _load_layer_map():
    """The layer map of this checkout's ``vtcsuite/layers.py``, loaded from its file (pure data), so that
    an older checkout given with ``--root`` is judged by today's map without importing the package."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_vtcsuite_layers", Path(__file__).resolve().parents[1]
                                                  / "vtcsuite" / "layers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.LAYERS, mod.LAYER_NAMES, mod.FOLDERS


LAYERS, LAYER_NAMES, FOLDERS = _load_layer_map()


def find_modules(root: Path) -> dict:
    """Every module of the package under ``root``: import name -> source path."""
    out = {}
    for pkg, folder in FOLDERS.items():
        for path in sorted((root / folder).rglob("*.py")):
            rel = path.relative_to(root / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            if pkg == "vtcsuite" and parts and parts[0] in ("analysis", "render", "scenes"):
                continue
            out[".".join([pkg, *parts]) if parts else pkg] = path
    return out


def group_of(name: str):
    """The layer-map prefix a module belongs to, or None (unmapped)."""
    if name == "vtcsuite":
        return "vtcsuite"
    hits = [p for p in LAYERS if p != "vtcsuite" and (name == p or name.startswith(p + "."))]
    return max(hits, key=len) if hits else None


def _local_import_nodes(tree) -> set:
    """ids of the import nodes inside a function body (deferred imports)."""
    local = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    local.add(id(node))
    return local


def read_imports(name: str, path: Path, modules: dict) -> list:
    """``(target module, imported names, line, local)`` of every vtcsuite import of the module."""
    tree = ast.parse(path.read_text(), str(path))
    local = _local_import_nodes(tree)
    base = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        loc = id(node) in local
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("vtcsuite"):
                    found.append((a.name, [], node.lineno, loc))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = base.split(".")
                mod = ".".join(parts[: len(parts) - (node.level - 1)] + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("vtcsuite"):
                continue
            names = [a.name for a in node.names]
            for n in names:  # ``from pkg import module`` imports the module itself
                if f"{mod}.{n}" in modules:
                    found.append((f"{mod}.{n}", [], node.lineno, loc))
            rest = [n for n in names if f"{mod}.{n}" not in modules]
            if rest or not names:
                found.append((mod, rest, node.lineno, loc))
    return found


def _resolve(target: str, modules: dict):
    """The module an import names (``vtcsuite.render.job`` or, for a name below a module, that module)."""
    while target and target not in modules:
        target = target.rpartition(".")[0]
    return target or None


def build_graph(root: Path) -> dict:
    """Modules, edges and findings of the package under ``root``."""
    modules = find_modules(root)
    edges = {}  # (src, dst) -> {"local": bool (all imports of the pair local), "lines": [...]}
    private = []
    for name, path in modules.items():
        for target, names, line, loc in read_imports(name, path, modules):
            dst = _resolve(target, modules)
            if dst is None or dst == name:
                continue
            e = edges.setdefault((name, dst), {"local": True, "lines": []})
            e["local"] &= loc
            e["lines"].append(line)
            private += [f"{path.relative_to(root)}:{line}: from {target} import {n}" for n in names if n.startswith("_") and not n.endswith("__")]
    # a package __init__ re-exporting its own modules is not a cycle with them
    adj = defaultdict(set)
    for s, d in edges:
        if d != "vtcsuite" and not (modules[s].name == "__init__.py" and d.startswith(s + ".")):
            adj[s].add(d)
    back, sideways, unmapped = [], [], sorted(n for n in modules if group_of(n) is None)
    for (s, d), e in sorted(edges.items()):
        gs, gd = group_of(s), group_of(d)
        if gs is None or gd is None or gs == gd or d == "vtcsuite":
            continue
        if LAYERS[gd] > LAYERS[gs]:
            back.append((s, d, e))
        elif LAYERS[gd] == LAYERS[gs]:
            sideways.append((s, d, e))
    lines = {}
    for name, path in modules.items():
        text = path.read_text().splitlines()
        code = sum(1 for ln in text if ln.strip() and not ln.strip().startswith("#"))
        lines[name] = (len(text), code)
    return {"root": root, "modules": modules, "edges": edges, "cycles": strongly_connected(adj, sorted(modules)),
            "back": back, "sideways": sideways, "unmapped": unmapped, "private": private, "lines": lines}


def strongly_connected(adj, nodes) -> list:
    """Import cycles: the strongly connected components with more than one module (Tarjan)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(adj.get(v, ())):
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

    sys.setrecursionlimit(max(1000, 10 * len(nodes)))
    for v in nodes:
        if v not in index:
            visit(v)
    return out


def layer_of(name):
    g = group_of(name)
    return None if g is None else LAYERS[g]


def short(name: str) -> str:
    """Display name: the import name without ``vtcsuite.``."""
    return "vtcsuite (root)" if name == "vtcsuite" else name.removeprefix("vtcsuite.")


def box_label(name: str, path: Path) -> str:
    """Box label: the module's own name (its group is the row and the outline colour)."""
    if name == "vtcsuite":
        return "vtcsuite/__init__"
    if path.name == "__init__.py":
        return name.rpartition(".")[2] + "/__init__"
    return name.rpartition(".")[2]


def folder_lines(g) -> dict:
    """Folder (relative to the root) -> (files, lines, code lines)."""
    out = defaultdict(lambda: [0, 0, 0])
    for name, path in g["modules"].items():
        rel = path.relative_to(g["root"])
        key = str(rel.parent)
        out[key][0] += 1
        out[key][1] += g["lines"][name][0]
        out[key][2] += g["lines"][name][1]
    return {k: tuple(v) for k, v in sorted(out.items())}


def findings_text(g) -> list:
    """The findings as Markdown list items."""
    items = [f"- import cycles: {len(g['cycles'])}" + "".join(f"\n  - {' <-> '.join(map(short, c))}" for c in g["cycles"])]
    for title, rows in (("back edges (lower layer imports a higher one)", g["back"]),
                        ("sideways edges (between groups of the same layer)", g["sideways"])):
        items.append(f"- {title}: {len(rows)}" + "".join(
            f"\n  - `{short(s)}` (layer {layer_of(s)}) -> `{short(d)}` (layer {layer_of(d)}), line "
            f"{', '.join(map(str, e['lines']))}{' (function-local)' if e['local'] else ''}" for s, d, e in rows))
    if g["unmapped"]:
        items.append(f"- modules outside the layer map: {', '.join(f'`{short(n)}`' for n in g['unmapped'])}")
    items.append(f"- private names imported across modules: {len(g['private'])}"
                 + "".join(f"\n  - `{p}`" for p in g["private"]))
    n_local = sum(1 for e in g["edges"].values() if e["local"])
    items.append(f"- module -> module edges: {len(g['edges'])}, of them {n_local} only through function-local imports")
    return items


def write_markdown(g, path: Path, png_name: str):
    by_layer = defaultdict(list)
    for name in g["modules"]:
        by_layer[layer_of(name)].append(name)
    nid = {n: "m_" + n.replace(".", "_") for n in g["modules"]}
    out = ["# The package's imports", "",
           ("Made by `tools/import_graph.py` from the sources (every import, function-local ones dashed). "
            "Layers from `tests/test_layers.py`: a module imports only lower layers or its own group; "
            "arrows point from the importer to the imported module, so every arrow points down."), "",
           f"![imports]({png_name})", "", "```mermaid", "graph TD"]
    for layer in sorted(by_layer, key=lambda x: (x is None, -(x or 0))):
        title = f"layer {layer}: {LAYER_NAMES.get(layer, '')}" if layer is not None else "outside the layer map"
        out.append(f'  subgraph L{layer if layer is not None else "x"}["{title}"]')
        out += [f'    {nid[n]}["{short(n)}"]' for n in sorted(by_layer[layer])]
        out.append("  end")
    for (s, d), e in sorted(g["edges"].items()):
        out.append(f"  {nid[s]} {'-.->' if e['local'] else '-->'} {nid[d]}")
    out += ["```", "", "| layer | what | folder | modules | lines | code lines |", "|---:|---|---|---|---:|---:|"]
    for layer in sorted(by_layer, key=lambda x: (x is None, x or 0)):
        by_folder = defaultdict(list)  # a layer of two groups (renderers, analysis) gets a row each
        for m in by_layer[layer]:
            by_folder[str(g["modules"][m].parent.relative_to(g["root"]))].append(m)
        for folder, mods in sorted(by_folder.items()):
            mods = sorted(mods)
            total = sum(g["lines"][m][0] for m in mods)
            code = sum(g["lines"][m][1] for m in mods)
            out.append(f"| {layer if layer is not None else '-'} | {LAYER_NAMES.get(layer, 'unmapped')} | "
                       f"`{folder}/` | {', '.join(f'`{short(m)}`' for m in mods)} | {total} | {code} |")
    all_l = sum(v[0] for v in g["lines"].values())
    all_c = sum(v[1] for v in g["lines"].values())
    out += [f"| | all | | {len(g['modules'])} modules | {all_l} | {all_c} |", "",
            "Code lines: lines that are neither blank nor only a comment (docstrings count).", "",
            "## Findings", "", *findings_text(g), ""]
    path.write_text("\n".join(out))


def draw_png(g, path: Path):
    """Modules as boxes in rows by layer (highest on top), arrows from importer to imported."""
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    rows = defaultdict(list)
    for name in g["modules"]:
        rows[layer_of(name)].append(name)
    order = sorted(rows, key=lambda x: (x is None, x or 0))
    # within a row: by group (render left of analysis), then by name
    for k in rows:
        rows[k].sort(key=lambda n: (group_of(n) or "", n.count(".") > 1, n))
    box_w, box_h, gap_x, gap_y = 1.8, 0.46, 0.3, 1.6
    width = max(len(v) for v in rows.values()) * (box_w + gap_x)
    pos = {}
    for i, layer in enumerate(order):
        names = rows[layer]
        y = i * gap_y
        row_w = len(names) * (box_w + gap_x) - gap_x
        x0 = (width - row_w) / 2
        for j, n in enumerate(names):
            pos[n] = (x0 + j * (box_w + gap_x) + box_w / 2, y)
    fig = Figure(figsize=(2.0 + width * 0.8, 1.2 + len(order) * gap_y * 0.8), dpi=110)
    ax = fig.add_axes([0.0, 0.0, 1.0, 0.95])
    ax.set_xlim(-1.9, width + 0.1)
    ax.set_ylim(-0.6, (len(order) - 1) * gap_y + 0.6)
    ax.axis("off")
    colours = {0: "#dde8f5", 1: "#dff2df", 2: "#fff1c9", 3: "#fde0d0", 4: "#ecdff5", 5: "#e3e3e3",
               6: "#d9f0f2", 7: "#f5f5f5", None: "#ffffff"}
    group_edge = {"vtcsuite.render": "#b35806", "vtcsuite.analysis": "#542788"}
    for i, layer in enumerate(order):
        ax.axhspan(i * gap_y - 0.5, i * gap_y + 0.5, color=colours.get(layer, "#fff"), alpha=0.35, lw=0, zorder=0)
        ax.text(-1.85, i * gap_y, f"layer {layer}\n{LAYER_NAMES.get(layer, 'unmapped')}" if layer is not None
                else "unmapped", va="center", ha="left", fontsize=10, color="#222")
    back = {(s, d) for s, d, _ in g["back"]}
    side = {(s, d) for s, d, _ in g["sideways"]}
    cyc = {n for c in g["cycles"] for n in c}
    # spread the arrows of a box along its edge, ordered by where they go, so that they stay apart
    out_x, in_x = defaultdict(list), defaultdict(list)
    for s, d in g["edges"]:
        out_x[s].append((pos[d][0], d))
        in_x[d].append((pos[s][0], s))

    def spread(lst, key):
        lst = sorted(lst)
        k = [n for _, n in lst].index(key)
        return 0.0 if len(lst) == 1 else (k / (len(lst) - 1) - 0.5) * 0.8 * box_w

    for (s, d), e in sorted(g["edges"].items()):
        (x1, y1), (x2, y2) = pos[s], pos[d]
        dx1, dx2 = spread(out_x[s], d), spread(in_x[d], s)
        bad = (s, d) in back or (s, d) in side or (s in cyc and d in cyc)
        if y1 == y2:  # same row: an arc above the boxes
            start, end, style = (x1 + dx1, y1 + box_h / 2), (x2 + dx2, y2 + box_h / 2), \
                f"arc3,rad={-0.3 if x2 > x1 else 0.3}"
        else:
            up = y2 > y1
            start = (x1 + dx1, y1 + (box_h / 2 if up else -box_h / 2))
            end = (x2 + dx2, y2 + (-box_h / 2 if up else box_h / 2))
            style = "arc3,rad=0.0"
        ax.add_patch(FancyArrowPatch(start, end, connectionstyle=style, arrowstyle="-|>", mutation_scale=10,
                                     lw=2.2 if bad else 0.9, color="#d7191c" if bad else "#3b5b8c",
                                     alpha=0.95 if bad else 0.5, linestyle="--" if e["local"] else "-",
                                     zorder=3 if bad else 1, shrinkA=0, shrinkB=0))
    for n, (x, y) in pos.items():
        ax.add_patch(FancyBboxPatch((x - box_w / 2, y - box_h / 2), box_w, box_h, boxstyle="round,pad=0.02",
                                    fc="white", ec=group_edge.get(group_of(n), "#333"),
                                    lw=2.2 if n in cyc else 1.2, zorder=4))
        label = box_label(n, g["modules"][n])
        ax.text(x, y + 0.06, label, ha="center", va="center", fontsize=10 if len(label) < 18 else 8.5, zorder=5)
        ax.text(x, y - 0.13, f"{g['lines'][n][0]} lines", ha="center", va="center", fontsize=7.5, color="#555",
                zorder=5)
    n_bad = len(g["back"]) + len(g["sideways"])
    fig.suptitle(f"vtcsuite imports: {len(g['modules'])} modules, {len(g['edges'])} edges, "
                 f"{len(g['cycles'])} cycles, {n_bad} edges against the layer map (red); "
                 "dashed: function-local import; box outline: render (brown), analysis (purple)",
                 fontsize=12, y=0.99)
    fig.savefig(path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    repo = Path(__file__).resolve().parents[1]
    p.add_argument("--root", type=Path, default=repo, help="repository root to read (default: this checkout)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: ROOT/reports/architecture)")
    p.add_argument("--no-png", action="store_true", help="write only imports.md")
    args = p.parse_args(argv)
    root = args.root.resolve()
    if not (root / "vtcsuite").is_dir():
        p.error(f"--root {str(root)!r}: no vtcsuite/ folder there")
    out = args.out or root / "reports" / "architecture"
    out.mkdir(parents=True, exist_ok=True)
    g = build_graph(root)
    write_markdown(g, out / "imports.md", "imports.png")
    if not args.no_png:
        draw_png(g, out / "imports.png")
    print("\n".join(findings_text(g)))
    print("lines per folder (files, lines, code lines):")
    for k, v in folder_lines(g).items():
        print(f"  {k}: {v}")
    print(f"wrote {out / 'imports.md'}" + ("" if args.no_png else f" and {out / 'imports.png'}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
