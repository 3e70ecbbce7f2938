"""Whether a learned global map carries information: the guard against shipping a constant again.

A GBPM can train without error, be "chosen" on its validation metric and still put out one value everywhere
(the shipped GBPM of 2026-12-23: p = 0.316 ± 0.019 on every cell). Its spread over the validation worlds,
logged every epoch (hybridnav.models.gbpm.evaluate), says so without any truth, so the check works on a
user's own data too.
"""

from __future__ import annotations

import math
from pathlib import Path

from hybridnav.checkpoint import kept_epoch_record, trainer_info

# Below this standard deviation of p over the validation worlds a map is near-constant: it cannot rank one
# cell above another for a planner. The GBPM shipped on 2026-12-23 had 0.019 (a constant with noise, AUROC
# against the truth 0.34-0.43); GBPMs trained on dense coverage have 0.09-0.12 (docs/gbpm.md).
MIN_SPREAD = 0.03


def near_constant(spread: float | None) -> bool:
    """Whether a map's spread (std of p) says it carries no information; unknown (None, NaN) counts as yes."""
    return spread is None or not math.isfinite(spread) or spread < MIN_SPREAD


def constant_map_problem(checkpoint: str | Path) -> str | None:
    """One line when a GBPM checkpoint's kept epoch is a near-constant map (or says nothing of its spread), else
    None: the warning of training, `eval validate` and `pretrained check`, and the refusal of `pretrained export`."""
    spread = kept_epoch_record(trainer_info(checkpoint)).get("val_spread")
    if not near_constant(spread):
        return None
    what = "records no val_spread (trained before it was logged)" if spread is None else f"has val_spread {spread:.3f}"
    return (
        f"{checkpoint}: GBPM's kept epoch {what}, below {MIN_SPREAD}: a near-constant map that cannot rank one cell "
        "above another; retrain it on dense map routes (`hybridnav data routes`, docs/gbpm.md)"
    )
