"""What every experiment's figures share: matplotlib on Agg, saving, labelling."""

from __future__ import annotations

import functools
import warnings
from pathlib import Path

__all__ = ["pyplot", "save_figure", "figure", "label_axes"]


def pyplot():
    """matplotlib's pyplot on the Agg backend, or None (with a warning) when not installed."""
    try:
        import matplotlib
    except ImportError:
        warnings.warn("matplotlib is not installed: no PNG plots are written "
                      "(pip install 'springfem[plot]')", stacklevel=2)
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure(draw):
    """Decorator of a plotting function ``draw(plt, *args, **kwargs) -> Figure``.

    The decorated function is ``plot(path, *args, **kwargs) -> list of Path``: it saves and
    closes the figure at ``path`` and returns ``[path]``, or returns ``[]`` (with the warning of
    :func:`pyplot`) when matplotlib is not installed.
    """
    @functools.wraps(draw)
    def plot(path, *args, **kwargs):
        plt = pyplot()
        if plt is None:
            return []
        return [save_figure(draw(plt, *args, **kwargs), path)]

    return plot


def label_axes(ax, xlabel, ylabel, title, *, title_size=None, legend_size=7):
    """Label a matplotlib axes, title it (``title_size``: font size, default matplotlib's) and
    draw its legend (``legend_size``: font size)."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title_size is None:
        ax.set_title(title)
    else:
        ax.set_title(title, fontsize=title_size)
    ax.legend(fontsize=legend_size)


def save_figure(fig, path):
    """Save and close a matplotlib figure; return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
