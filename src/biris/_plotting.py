"""PNG figures without pyplot: no global backend change in the user's process.

Every figure of the library is made with ``new_figure`` and written with ``save_png``,
which writes to a temporary file and renames it, so an interrupted run never leaves a
half-written image behind.
"""

from __future__ import annotations

from pathlib import Path


def new_figure(nrows: int = 1, ncols: int = 1, figsize=(6.0, 4.0), **kwargs):
    """A matplotlib Figure on its own Agg canvas and its axes as a 2-D array."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, **kwargs)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def save_png(fig, path, dpi: int = 110) -> Path:
    """Write ``fig`` as a PNG at ``path`` (its folder is created), atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.savefig(tmp, format="png", dpi=dpi)
    tmp.replace(path)
    return path
