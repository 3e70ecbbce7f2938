"""`constant` global model: the same probability on every cell, the ablation with no map information.

What the fusion and the global planners do with a map that says nothing: LBPM+GBPM on a constant map isolates
the effect of the fusion's weights from that of the map (the GBPM shipped on 2026-12-23 was such a map, p =
0.316 everywhere, and its rows measured the weights alone; docs/gbpm.md). It is also the reference row of
`hybridnav eval map`.
"""

from __future__ import annotations

import numpy as np

from hybridnav.interfaces import GlobalModel
from hybridnav.schema import Fraction, checked
from hybridnav.types import RasterMap


@checked
class ConstantGlobalModel(GlobalModel):
    """p = `value` on every cell of the overhead map's grid."""

    def __init__(self, value: Fraction = 0.5) -> None:
        self.value = float(value)

    def predict(self, overhead: RasterMap) -> RasterMap:
        return overhead.with_data(np.full(overhead.shape, self.value, dtype=np.float32))
