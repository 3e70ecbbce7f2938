"""preserved_rng: a block that reseeds leaves the caller's random streams where they were."""

from __future__ import annotations

import random

import numpy as np
import torch

from hybridnav.seeding import preserved_rng, seed_everything


def _draws() -> tuple[float, float, float]:
    return random.random(), float(np.random.rand()), float(torch.rand(1))


def test_a_reseeding_block_inside_preserved_rng_does_not_move_the_streams() -> None:
    seed_everything(7)
    _draws()
    expected = _draws()
    seed_everything(7)
    _draws()
    with preserved_rng():
        seed_everything(0)
        _draws()
    assert _draws() == expected
