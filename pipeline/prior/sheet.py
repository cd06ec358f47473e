"""A contact sheet of the template library: each template's ball occupancy at its defaults, seen from
the iso and the top view, as the planner would place it (matplotlib voxels, headless)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def occupancy(name: str) -> np.ndarray:
    """(5, 5, 5) bool ball occupancy of template ``name`` at its default parameters."""
    from .shapes import TEMPLATES
    from .templates import draw

    t = TEMPLATES[name]
    return draw(t, t.defaults)[1]


def draw_sheet(names: list[str], out: str | Path, columns: int = 8, cell_inches: float = 1.6) -> Path:
    """Write a PNG with, per template, its iso view above its top view; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = -(-len(names) // columns)
    fig = plt.figure(figsize=(columns * cell_inches, rows * 2 * cell_inches))
    for n, name in enumerate(names):
        occ = occupancy(name)
        r, c = divmod(n, columns)
        for view, (elev, azim) in enumerate(((28, -60), (90, -90))):
            ax = fig.add_subplot(rows * 2, columns, (2 * r + view) * columns + c + 1, projection="3d")
            ax.voxels(occ, facecolors="#c8a27a", edgecolors="#6b4f36", linewidth=0.3)
            ax.view_init(elev=elev, azim=azim)
            ax.set_xlim(0, 5), ax.set_ylim(0, 5), ax.set_zlim(0, 5)
            ax.set_box_aspect((1, 1, 1))
            ax.set_axis_off()
            if view == 0:
                ax.set_title(name, fontsize=8, pad=0)
    fig.subplots_adjust(left=0, right=1, top=0.98, bottom=0, wspace=0, hspace=0.05)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out
