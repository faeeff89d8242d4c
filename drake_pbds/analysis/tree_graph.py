"""A PBDS tree as a hand-written SVG (the paper's Fig. 2b / Fig. 3b).

The tree grows to the right: every node is a box with its name and task
manifold, every edge carries the class of its task map, and every leaf task
is a dot labelled with its name, its class and its own map and leaf
manifold. Pure Python, no graphviz.
"""

from __future__ import annotations

from html import escape
from pathlib import Path

from drake_pbds.core import PbdsTree

COL = 270      # px between depths
ROW = 58       # px between leaf slots
FONT = 13      # px
CHAR = 0.58    # average character width, in font sizes
MARGIN = 24


def _text_width(s: str, size: float = FONT) -> float:
    return len(s) * size * CHAR


def _manifold(m) -> str:
    return repr(m)


def _layout(tree: PbdsTree):
    """Positions of nodes and task leaves: [(kind, obj, depth, slot, parent_id)]."""
    items = []
    slot = [0]

    def place(node, depth, parent):
        me = len(items)
        items.append(["node", node, depth, None, parent])
        ys = []
        for task in node.tasks:
            items.append(["task", task, depth + 1, float(slot[0]), me])
            ys.append(float(slot[0]))
            slot[0] += 1
        for child in node.children:
            ys.append(place(child, depth + 1, me))
        if not ys:
            ys = [float(slot[0])]
            slot[0] += 1
        items[me][3] = 0.5 * (min(ys) + max(ys))
        return items[me][3]

    place(tree.root, 0, None)
    return items, slot[0]


def _node_lines(node) -> tuple[str, str]:
    return node.name, _manifold(node.manifold)


def _box_width(node) -> float:
    name, manifold = _node_lines(node)
    return max(_text_width(name), _text_width(manifold, FONT - 2)) + 16


def _edge_svg(x0, y0, x1, y1, label: str | None) -> list[str]:
    """A curve from (x0, y0) to (x1, y1), the map's class above its middle."""
    xm = 0.5 * (x0 + x1)
    out = [f'<path d="M{x0:.1f},{y0:.1f} C{xm:.1f},{y0:.1f} {xm:.1f},{y1:.1f} '
           f'{x1:.1f},{y1:.1f}" fill="none" stroke="#555" stroke-width="1.4"/>']
    if label is not None:
        out.append(f'<text x="{xm:.1f}" y="{0.5 * (y0 + y1) - 6:.1f}" text-anchor="middle" '
                   f'font-size="{FONT - 2}" font-style="italic" fill="#1f4e9c">'
                   f'{escape(label)}</text>')
    return out


def _node_svg(node, x, y, w, tracked: str | None) -> list[str]:
    """A node's box: its name and manifold, a thick border if tracked."""
    h = 38
    fill = "#dbe8ff" if node.parent is None else "#fff2cc"
    border = 3.0 if node.name == tracked else 1.3
    out = [f'<rect x="{x - w / 2:.1f}" y="{y - h / 2:.1f}" width="{w:.1f}" '
           f'height="{h}" rx="6" fill="{fill}" stroke="#333" '
           f'stroke-width="{border}"/>']
    if node.name == tracked:
        out.append(f'<text x="{x:.1f}" y="{y - h / 2 - 7:.1f}" text-anchor="middle" '
                   f'font-size="{FONT - 2}" fill="#1f4e9c">tracked by the QP</text>')
    name, manifold = _node_lines(node)
    out.append(f'<text x="{x:.1f}" y="{y - 3:.1f}" text-anchor="middle" '
               f'font-weight="bold">{escape(name)}</text>')
    out.append(f'<text x="{x:.1f}" y="{y + 13:.1f}" text-anchor="middle" '
               f'font-size="{FONT - 2}">{escape(manifold)}</text>')
    return out


def _task_svg(task, x, y) -> list[str]:
    """A leaf task's dot and its two lines."""
    first, second = _task_label(task)
    return [f'<circle cx="{x:.1f}" cy="{y:.1f}" r="5" fill="#c0392b"/>',
            f'<text x="{x + 12:.1f}" y="{y - 2:.1f}">{escape(first)}</text>',
            f'<text x="{x + 12:.1f}" y="{y + 13:.1f}" font-size="{FONT - 2}" '
            f'fill="#555">{escape(second)}</text>']


def _size(items, slots: int) -> tuple[int, int]:
    depth = max(it[2] for it in items)
    label_w = max(_text_width(_task_label(it[1])[0]) if it[0] == "task" else 0 for it in items)
    label_w = max(label_w, max((_text_width(_task_label(it[1])[1], FONT - 2)
                                for it in items if it[0] == "task"), default=0))
    width = int(MARGIN * 2 + depth * COL + 140 + label_w)
    height = int(MARGIN + 30 + max(slots, 1) * ROW + MARGIN)
    return width, height


def tree_svg(tree: PbdsTree, title: str = "PBDS tree", tracked: str | None = None) -> str:
    """The SVG text of ``tree``; node ``tracked`` (the one the QP tracks) is
    drawn with a thick border."""
    items, slots = _layout(tree)
    width, height = _size(items, slots)
    top = MARGIN + 30

    def xy(it):
        return MARGIN + 70 + it[2] * COL, top + it[3] * ROW + ROW / 2

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'viewBox="0 0 {width} {height}" font-family="DejaVu Sans, Arial, sans-serif" '
           f'font-size="{FONT}">',
           f'<rect width="{width}" height="{height}" fill="white"/>',
           f'<text x="{MARGIN}" y="{MARGIN + 8}" font-size="{FONT + 3}" '
           f'font-weight="bold">{escape(title)}</text>']
    boxes = {i: _box_width(it[1]) for i, it in enumerate(items) if it[0] == "node"}
    for i, it in enumerate(items):  # edges first (under the boxes)
        if it[4] is not None:
            x0, y0 = xy(items[it[4]])
            x1, y1 = xy(it)
            is_node = it[0] == "node"
            out += _edge_svg(x0 + boxes[it[4]] / 2, y0, x1 - boxes[i] / 2 if is_node else x1, y1,
                             type(it[1].map).__name__ if is_node else None)
    for i, it in enumerate(items):
        x, y = xy(it)
        out += _node_svg(it[1], x, y, boxes[i], tracked) if it[0] == "node" \
            else _task_svg(it[1], x, y)
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _codomain(task_map) -> str:
    """A map's codomain; a map whose size follows the state (the whole-body
    pairs within reach) has none."""
    codomain = getattr(task_map, "codomain", None)
    return "R^P (P varies)" if codomain is None else _manifold(codomain)


def _task_label(task) -> tuple[str, str]:
    m = task.map
    return (f"{task.name} ({type(task).__name__})",
            f"map {type(m).__name__} -> {_codomain(m)}")


def write_tree_svg(tree: PbdsTree, path, title: str = "PBDS tree",
                   tracked: str | None = None) -> Path:
    path = Path(path)
    path.write_text(tree_svg(tree, title, tracked))
    return path
