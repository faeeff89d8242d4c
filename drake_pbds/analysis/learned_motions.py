"""Figures and tables of learned motions: the LASA grid (one panel per
shape: the learned field's streamlines, the training demonstrations and
the test demonstrations, and the reproductions from the test starts), the
benchmark's table (JSON and Markdown), and the board drawing's plot (the
demonstrations against the robot's path on the page)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from drake_pbds.analysis.plots import _save
from drake_pbds.learning.evaluation import TEST, TRAIN, reproductions, summary

COLUMNS = (("shape", "shape", "{}"), ("components", "K", "{}"),
           ("velocity_rmse", "velocity RMSE (mm/s)", "{:.2f}"), ("e_dot", "e_dot", "{:.3f}"),
           ("dtw", "DTW (mm)", "{:.0f}"), ("training_time_s", "training (s)", "{:.2f}"),
           ("converged_fraction", "random starts converged", "{:.0%}"))


def markdown_table(rows: list, command: str) -> str:
    """The benchmark as a Markdown table, with its means and the command."""
    head = "| " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [f"`{command}` (LASA, train demonstrations 1-4, test 5-7)", "", head,
             "| " + " | ".join("---" for _ in COLUMNS) + " |"]
    for r in rows:
        lines.append("| " + " | ".join(fmt.format(r[key]) for key, _, fmt in COLUMNS) + " |")
    s = summary(rows)
    means = ["**mean**"] + [("{:.1f}" if key == "components" else fmt).format(s[f"mean_{key}"])
                            for key, _, fmt in COLUMNS[1:]]
    lines.append("| " + " | ".join(means) + " |")
    lines += ["", f"{s['certified']}/{s['shapes']} models certified; all 100 random starts "
              f"converged on {s['all_starts_converged']}/{s['shapes']} shapes."]
    return "\n".join(lines) + "\n"


def write_report(folder: Path, rows: list, fitted: dict, command: str) -> list[Path]:
    """lasa_benchmark.json, lasa_benchmark.md and lasa_grid.png in ``folder``."""
    folder = Path(folder)
    (folder / "lasa_benchmark.json").write_text(json.dumps(
        {"command": command, "protocol": {"train": [i + 1 for i in TRAIN],
                                          "test": [i + 1 for i in TEST]},
         "shapes": rows, "summary": summary(rows)}, indent=1) + "\n")
    (folder / "lasa_benchmark.md").write_text(markdown_table(rows, command))
    return [folder / "lasa_benchmark.json", folder / "lasa_benchmark.md",
            lasa_grid(fitted, folder / "lasa_grid.png")]


def _panel(ax, model, demos, title: str) -> None:
    x = np.concatenate([d.positions for d in demos.demos])
    lo, hi = x.min(axis=0), x.max(axis=0)
    pad = 0.1 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 40), np.linspace(lo[1], hi[1], 40))
    f = model.velocity(np.column_stack([gx.ravel(), gy.ravel()]))
    ax.streamplot(gx, gy, f[:, 0].reshape(gx.shape), f[:, 1].reshape(gx.shape),
                  color="0.7", density=0.8, linewidth=0.6, arrowsize=0.6)
    for i in TRAIN:
        ax.plot(*demos.demos[i].positions.T, color="tab:blue", lw=1.0)
    test = demos.subset(TEST)
    for d, path in zip(test.demos, reproductions(model, test)):
        ax.plot(*d.positions.T, color="tab:green", lw=1.0, ls="--")
        ax.plot(*path[:len(d.positions)].T, color="tab:red", lw=0.9)
        ax.plot(*d.positions[0], "o", color="tab:green", ms=3)
    ax.plot(*model.attractor, "k*", ms=6)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_title(title, fontsize=7)
    ax.set_xticks([])
    ax.set_yticks([])


def lasa_grid(fitted: dict, path) -> Path:
    """One panel per shape: streamlines of the learned field (grey), the
    training demonstrations (blue), the test demonstrations (green, dashed,
    their starts dotted) and the field's paths from those starts (red)."""
    n = len(fitted)
    cols = min(6, n)
    rows = int(np.ceil(n / cols))
    fig = Figure(figsize=(2.0 * cols, 2.0 * rows + 0.4))
    for i, (shape, (model, demos)) in enumerate(fitted.items()):
        ax = fig.add_subplot(rows, cols, i + 1)
        _panel(ax, model, demos, f"{shape} (K={model.ds.components})")
    fig.suptitle("LASA, learned LPV-DS: streamlines (grey), training demonstrations (blue),\n"
                 "test demonstrations (green, dashed), reproductions from their starts (red)",
                 fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 1.0 - 0.5 / (2.0 * rows + 0.4)))
    return _save(fig, path)


def board_plot(demos_world: list, path_xy: np.ndarray, rollout_xy: np.ndarray, ball,
               path) -> Path:
    """The board drawing, in the page's coordinates (m): the demonstrations
    (scaled onto the page), the learned field's own path and the robot's
    tool path, and the ball's cut by the page."""
    fig = Figure(figsize=(5.0, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    for i, d in enumerate(demos_world):
        ax.plot(*d.T, color="0.6", lw=0.8, label="demonstrations" if i == 0 else None)
    ax.plot(*rollout_xy.T, color="tab:blue", lw=1.4, label="learned DS (no ball)")
    ax.plot(*path_xy.T, color="tab:orange", ls="--", lw=1.8, label="tool path")
    if ball is not None:
        center, radius = ball
        t = np.linspace(0, 2 * np.pi, 100)
        ax.fill(center[0] + radius * np.cos(t), center[1] + radius * np.sin(t), color="tab:red",
                alpha=0.3, label="ball on the page")
    ax.plot(0, 0, "k*", ms=8)
    ax.set_aspect("equal")
    ax.set_xlabel("page x (m)")
    ax.set_ylabel("page y (m)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)
