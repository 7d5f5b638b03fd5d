"""The import graph of planning/, simworld/ and gcs/, by module and by folder; its picture.

    .venv/bin/python tools/import_graph.py              # folders, their imports, any loop
    .venv/bin/python tools/import_graph.py --svg docs/layout.svg

Every import statement counts, the lazy ones inside functions too (a late import hides a
dependency from the reader, not from the graph). A folder is a package directory; the top-level
modules of ``planning`` (errors, config, the plan contract, ...) and of ``gcs`` (the vehicle
link: link, session, upload, mission items, ...) are one node each, "foundation" and "link",
except the single-module stages named in :data:`OWN_NODE`.

The picture puts each folder one column right of the rightmost folder it imports, so an arrow
(A → B: B imports A) can only point right; it draws the transitive reduction (an arrow implied
by two others is left out). ``tests/test_layout.py`` checks the same graph: no loop between
modules, none between folders, and the rules of the layers.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("planning", "simworld", "gcs")
# Top-level modules drawn as a folder of their own: the stages that run the others.
OWN_NODE = {"planning.pipeline", "gcs.workflow"}


def modules(root: Path = ROOT, packages=PACKAGES) -> dict[str, tuple[Path, bool]]:
    """Dotted module name → (file, is a package ``__init__``) for every module of ``packages``."""
    out = {}
    for pkg in packages:
        for p in sorted((root / pkg).rglob("*.py")):
            parts = list(p.relative_to(root).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            out[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)
    return out


def _owner(name: str, mods) -> str | None:
    """The module of ours that ``name`` (a module, or a name inside one) lives in."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def _imported(m: str, path: Path, is_pkg: bool, mods) -> list[tuple[str, str]]:
    """(what the statement names as the module, the module of ours it reaches) for every
    import in module ``m``: ``from . import x`` reaches module ``x`` where there is one, a name
    imported from a module reaches that module."""
    here = m.split(".") if is_pkg else m.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = here[:len(here) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            for a in node.names:
                sub = f"{module}.{a.name}"
                out.append((module, sub if sub in mods else module))
    return out


def module_edges(root: Path = ROOT, packages=PACKAGES) -> dict[str, set[str]]:
    """Module → the modules of ours it imports (``from . import x`` imports module ``x``; a
    name imported from a package counts as an import of the package)."""
    mods = modules(root, packages)
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, (path, is_pkg) in mods.items():
        for _, t in _imported(m, path, is_pkg, mods):
            owner = _owner(t, mods)
            if owner and owner != m:
                edges[m].add(owner)
    return edges


def dangling(root: Path = ROOT, packages=PACKAGES) -> list[tuple[str, str]]:
    """(module, the module of ours it imports that does not exist): an import left behind by a
    move, which a lazy import inside a function hides until that function runs."""
    mods = modules(root, packages)
    return sorted({(m, named) for m, (path, is_pkg) in mods.items()
                   for named, _ in _imported(m, path, is_pkg, mods)
                   if named.split(".")[0] in packages and named not in mods})


def folder_of(module: str) -> str:
    """The node of ``module`` in the folder graph (module docstring)."""
    parts = module.split(".")
    if module in OWN_NODE or any(module.startswith(n + ".") for n in OWN_NODE):
        return "/".join(module.split(".")[:2])
    if parts[0] == "simworld":
        return "simworld"
    if len(parts) == 1 or (len(parts) == 2 and not _is_package(module)):
        return {"planning": "planning (foundation)", "gcs": "gcs (link)"}.get(parts[0], parts[0])
    return "/".join(parts[:2])


_PACKAGE_CACHE: dict[str, bool] = {}


def _is_package(module: str) -> bool:
    if module not in _PACKAGE_CACHE:
        _PACKAGE_CACHE[module] = (ROOT / Path(*module.split(".")) / "__init__.py").exists()
    return _PACKAGE_CACHE[module]


def folder_edges(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """Folder → the folders it imports, from the module edges."""
    out: dict[str, set[str]] = defaultdict(set)
    for m, targets in edges.items():
        a = folder_of(m)
        out[a]
        for t in targets:
            b = folder_of(t)
            if a != b:
                out[a].add(b)
    return dict(out)


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(edges) + 100))
    try:
        for v in sorted(edges):
            if v not in index:
                visit(v)
    finally:
        sys.setrecursionlimit(limit)
    return found


def columns(edges: dict[str, set[str]]) -> dict[str, int]:
    """Each node's column: 0 for a node that imports none of ours, else one right of the
    rightmost node it imports (the graph must have no loop)."""
    col: dict[str, int] = {}

    def of(v: str) -> int:
        if v not in col:
            col[v] = 1 + max((of(w) for w in edges.get(v, ())), default=-1)
        return col[v]

    for v in edges:
        of(v)
    return col


def reduction(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """The transitive reduction of an acyclic graph: v → w kept only where no other path
    leads from v to w."""
    reach: dict[str, set[str]] = {}

    def reachable(v: str) -> set[str]:
        if v not in reach:
            reach[v] = set()
            for w in edges.get(v, ()):
                reach[v] |= {w} | reachable(w)
        return reach[v]

    return {v: {w for w in ws if not any(w in reachable(u) for u in ws - {w})}
            for v, ws in edges.items()}


def draw(edges: dict[str, set[str]], out: Path) -> None:
    """The folder graph as an SVG: columns left → right (:func:`columns`), arrows from the
    imported folder to the importer, transitive reduction only."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    col = columns(edges)
    order = {"planning": 0, "simworld": 1, "gcs": 2}
    by_col: dict[int, list[str]] = defaultdict(list)
    for v in sorted(col, key=lambda v: (order.get(v.split("/")[0].split(" ")[0], 3), v)):
        by_col[col[v]].append(v)
    n_cols, n_rows = max(by_col) + 1, max(len(v) for v in by_col.values())
    dx, dy, w, h = 2.3, 0.9, 1.9, 0.5
    pos = {}
    for c, names in by_col.items():
        top = (n_rows - len(names)) * dy / 2
        for r, v in enumerate(names):
            pos[v] = (c * dx, -(top + r * dy))
    colours = {"planning": "#dbe9f6", "simworld": "#e6e6e6", "gcs": "#fde8cf"}
    fig, ax = plt.subplots(figsize=(1.0 + n_cols * dx * 0.95, 1.0 + n_rows * dy * 0.9))
    for v, (x, y) in pos.items():
        ax.add_patch(FancyBboxPatch((x - w / 2, y - h / 2), w, h, boxstyle="round,pad=0.02",
                                    fc=colours.get(v.split("/")[0].split(" ")[0], "white"),
                                    ec="#444444", lw=0.8))
        ax.text(x, y, v, ha="center", va="center", fontsize=8, family="DejaVu Sans")
    for v, ws in sorted(reduction(edges).items()):
        for t in sorted(ws):
            (x0, y0), (x1, y1) = pos[t], pos[v]
            ax.add_patch(FancyArrowPatch((x0 + w / 2, y0), (x1 - w / 2, y1),
                                         arrowstyle="-|>", mutation_scale=8, lw=0.6,
                                         color="#555555", connectionstyle="arc3,rad=0.08"))
    ax.set_xlim(-dx / 2, (n_cols - 0.5) * dx)
    ax.set_ylim(-(n_rows - 0.5) * dy, dy / 2 + 0.2)
    ax.set_title("folders and their imports (A → B: B imports A; implied arrows left out); "
                 "drawn by tools/import_graph.py", fontsize=8)
    ax.axis("off")
    fig.tight_layout()
    plt.rcParams["svg.hashsalt"] = "layout"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    fig.savefig(tmp, format="svg", metadata={"Date": None})
    tmp.replace(out)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--svg", type=Path, help="write the folder picture here")
    args = ap.parse_args(argv)
    edges = module_edges()
    folders = folder_edges(edges)
    col = columns(folders) if not cycles(folders) else {}
    for v in sorted(folders, key=lambda v: (col.get(v, 0), v)):
        print(f"{col.get(v, '?')!s:>2}  {v:<24} imports {', '.join(sorted(folders[v])) or '-'}")
    loops = cycles(edges) + cycles(folders)
    for c in loops:
        print("LOOP:", " ".join(c))
    missing = dangling()
    for m, t in missing:
        print(f"DANGLING: {m} imports {t}, which does not exist")
    print(f"{len(edges)} modules, {sum(map(len, edges.values()))} imports, "
          f"{len(folders)} folders, {len(loops)} loops, {len(missing)} dangling imports")
    if args.svg and not loops:
        draw(folders, args.svg)
        print(f"wrote {args.svg}")
    return 1 if loops or missing else 0


if __name__ == "__main__":
    sys.exit(main())
