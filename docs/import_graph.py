"""Draw the import graph of sctqp's layers to docs/figures/imports.png.

Nodes are the subpackages of ``sctqp`` (``sctqp.control.constraints`` counts as ``control``) and its top-level
modules (``errors``, ``skill``, ...); an arrow A -> B labelled n means n import statements in A's modules name
a module of B. Every import in the code counts: module level, inside functions (the lazy ones) and under
``TYPE_CHECKING``. The graph is read from the source by grimp (no module is executed). Nodes are drawn in
rows by layer, the lowest (``errors``) at the bottom; an arrow from a lower layer up to a higher one is drawn
red (it breaks the layering). Arrows within a layer (``learning`` -> ``demos``) are allowed.

Run it from the repository's root:

    python docs/import_graph.py [--out docs/figures/imports.png] [--dot FILE]

It needs grimp and the graphviz Python package (both in the ``dev`` extra) and Graphviz's ``dot`` binary
(``apt-get install graphviz``). ``--dot`` also writes the Graphviz source. A node that is not in ``LAYERS``
is drawn in a row of its own at the top and named on stderr: add it to ``LAYERS``.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "sctqp"

#: The layers, lowest first; each entry is (layer label, nodes). A node may import from its own and lower
#: layers only. ``sctqp`` (the package's ``__init__``: the deprecation shims) sits with ``errors``.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("errors", ("errors", "sctqp")),
    ("core", ("demos", "learning", "cylinder", "robot")),
    ("control", ("control",)),
    ("skills and templates", ("skills", "templates")),
    ("tasks", ("tasks",)),
    ("simulation", ("sim",)),
    ("trials", ("trials",)),
    ("study", ("study",)),
    ("front ends", ("teleop", "viz", "cli")),
)


def node_of(module: str) -> str:
    """The layer node of a dotted module name: ``sctqp.control.qp`` -> ``control``; ``sctqp`` -> ``sctqp``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def layer_edges() -> Counter[tuple[str, str]]:
    """Import statements between distinct layer nodes, {(importer node, imported node): count}."""
    import grimp

    sys.path.insert(0, str(ROOT))  # this checkout's package, not an installed one
    graph = grimp.build_graph(PACKAGE, cache_dir=None)
    counts: Counter[tuple[str, str]] = Counter()
    for importer in graph.modules:
        for imported in graph.find_modules_directly_imported_by(importer):
            source, target = node_of(importer), node_of(imported)
            if source != target and PACKAGE not in (source, target):
                details = graph.get_import_details(importer=importer, imported=imported)
                counts[source, target] += len(details)
    return counts


def _rank(node: str) -> int:
    for index, (_, nodes) in enumerate(LAYERS):
        if node in nodes:
            return index
    return len(LAYERS)


def render(counts: Counter[tuple[str, str]], out: Path, dot_source: Path | None = None) -> Path:
    """Write the PNG (and optionally the Graphviz source) of the layer graph; returns the PNG's path."""
    import graphviz

    nodes = sorted({node for edge in counts for node in edge}, key=lambda n: (_rank(n), n))
    unplaced = [node for node in nodes if _rank(node) == len(LAYERS)]
    if unplaced:
        print(f"not in LAYERS (drawn on top): {', '.join(unplaced)}", file=sys.stderr)
    graph = graphviz.Digraph("imports", format="png")
    graph.attr(rankdir="BT", ranksep="1.6", nodesep="0.12", dpi="80", fontname="Helvetica", newrank="true")
    graph.attr("node", shape="box", style="rounded,filled", fillcolor="#eef3fb", fontname="Helvetica")
    graph.attr("node", fontsize="16")
    graph.attr("edge", fontname="Helvetica Bold", fontsize="13", arrowsize="0.7")
    labels = [label for label, _ in LAYERS] + ["not placed"]
    for index, label in enumerate(labels):
        members = [node for node in nodes if _rank(node) == index]
        if not members:
            continue
        with graph.subgraph(name=f"layer_{index}") as row:
            row.attr(rank="same")
            row.node(f"layer_{index}", f"{index}. {label}", shape="plaintext", style="", fontcolor="#7a869a")
            for node in members:
                row.node(node, node + ("/" if (ROOT / PACKAGE / node).is_dir() else ".py"))
    # invisible chain of the layer labels keeps the rows in order even where no import links two layers
    present = [index for index in range(len(labels)) if any(_rank(node) == index for node in nodes)]
    for lower, upper in itertools.pairwise(present):
        graph.edge(f"layer_{lower}", f"layer_{upper}", style="invis")
    for (source, target), count in sorted(counts.items()):
        upward = _rank(target) > _rank(source)
        colour = "#c0392b" if upward else ("#b8c0cc" if target == "errors" else "#3d5a80")
        downward = _rank(target) < _rank(source)
        # a label is laid out as part of the arrow; within a row that crowds the row, so it floats (xlabel)
        text = {"label" if _rank(target) != _rank(source) else "xlabel": str(count)}
        graph.edge(source, target, color=colour, fontcolor=colour, constraint=str(downward), **text)
    out.parent.mkdir(parents=True, exist_ok=True)
    written = Path(graph.render(outfile=str(out), cleanup=True))  # cleanup removes its own <out>.gv
    if dot_source is not None:
        dot_source.write_text(graph.source, encoding="utf-8")
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures" / "imports.png")
    parser.add_argument("--dot", type=Path, default=None, help="also write the Graphviz source here")
    args = parser.parse_args(argv)
    counts = layer_edges()
    path = render(counts, args.out, args.dot)
    print(f"{path}: {len(counts)} arrows, {sum(counts.values())} import statements between layers")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
