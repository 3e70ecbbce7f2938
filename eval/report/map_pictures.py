"""One PNG per scored world: the overhead image, the true traversability and every model's map, side by side,
so a map that is constant, inverted or blind to one hazard is seen at a glance."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.costmap import cost_to_probability
from hybridnav.types import RasterMap


def write_map_picture(path: Path, world: Any, maps: dict[str, RasterMap]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("overhead image", world.overhead_map().data, None)]
    panels.append(("truth: 1 − cost", cost_to_probability(world.cost_grid().data, "cost grid"), "viridis"))
    panels += [(label, np.asarray(m.data), "viridis") for label, m in maps.items()]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.4))
    for ax, (title, image, cmap) in zip(np.atleast_1d(axes), panels):
        ax.imshow(image, cmap=cmap, vmin=None if cmap is None else 0.0, vmax=None if cmap is None else 1.0)
        ax.set_title(title, fontsize=8)
        ax.set_axis_off()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
