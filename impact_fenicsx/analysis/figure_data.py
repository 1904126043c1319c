"""What a matplotlib figure shows, as data: the tests check plotted lines against the numbers they are drawn
from instead of a PNG (used by the report and the sweep plots; no finite elements here)."""

from __future__ import annotations

from typing import Any

import numpy as np


def figure_data(fig) -> list[dict[str, Any]]:
    """What a figure shows, per visible panel: its title, axis labels and scales and each labelled line's
    (x, y) data as plotted (scaled to the axis unit)."""
    panels = []
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        lines = {}
        for line in ax.get_lines():
            label = line.get_label()
            if not label.startswith("_"):
                lines[label] = (np.asarray(line.get_xdata(), dtype=float), np.asarray(line.get_ydata(), dtype=float))
        panels.append({"title": ax.get_title(), "xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(),
                       "xscale": ax.get_xscale(),
                       "yscale": ax.get_yscale(), "lines": lines})
    return panels
