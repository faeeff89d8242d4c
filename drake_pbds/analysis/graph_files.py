"""What ``drake-pbds graph`` writes about a built closed loop: the Drake
diagram as graphviz source (``Diagram.GetGraphvizString``) and, when
graphviz's ``dot`` is on PATH, rendered as SVG; and the PBDS tree as SVG
(:mod:`drake_pbds.analysis.tree_graph`, no graphviz)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from drake_pbds.analysis.tree_graph import write_tree_svg

GRAPH_FILES = {"dot": "diagram.dot", "svg": "diagram.svg", "tree": "pbds_tree.svg"}
DOT_TIMEOUT_S = 120


def render_svg(dot_file: Path, svg_file: Path, shown: Path) -> str:
    """Render ``dot_file`` into ``svg_file`` with graphviz's dot; "" when it
    did, else a note saying why not (``shown``: the folder the files end up
    in, for the note)."""
    final_dot = shown / dot_file.name
    dot = shutil.which("dot")
    if dot is None:
        return (f"graphviz 'dot' is not on PATH: wrote the diagram as {final_dot} instead of "
                f"an SVG (render it with: dot -Tsvg {final_dot} -o {shown / svg_file.name})")
    try:
        run = subprocess.run([dot, "-Tsvg", str(dot_file), "-o", str(svg_file)],
                             capture_output=True, text=True, timeout=DOT_TIMEOUT_S)
        failed = run.returncode != 0 or not svg_file.is_file()
        why = (run.stderr.strip().splitlines() or [f"exit status {run.returncode}"])[-1]
    except (OSError, subprocess.TimeoutExpired) as err:
        failed, why = True, str(err)
    if not failed:
        return ""
    svg_file.unlink(missing_ok=True)
    return f"graphviz 'dot' ({dot}) failed: {why}: wrote the diagram as {final_dot} instead of an SVG"


def write_graphs(folder: Path, sim, title: str, shown: Path) -> str:
    """diagram.dot, diagram.svg (if dot can render it) and pbds_tree.svg
    of the built scenario ``sim`` into ``folder``; returns the note of
    :func:`render_svg`."""
    dot_file = folder / GRAPH_FILES["dot"]
    dot_file.write_text(sim.diagram.GetGraphvizString())
    write_tree_svg(sim.pbds.tree, folder / GRAPH_FILES["tree"], title, tracked=sim.pbds.tracked)
    return render_svg(dot_file, folder / GRAPH_FILES["svg"], shown)
