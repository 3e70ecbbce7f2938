"""GBPM learns the map from where robots drove, scored against the truth of a world it never saw.

Small rough worlds (40 m), dense camera-free routes as the only label, a narrow U-Net trained for a few
hundred steps; the map is then scored by hybridnav.eval.offline.map_quality against the unseen world's true
traversability. The same score on a constant map is 0.5, so a GBPM that learned nothing fails here.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybridnav.data.coverage_worlds import CoverageWorld, coverage_mask
from hybridnav.data.gbpm_tiles import GBPMTiles
from hybridnav.data.map_routes import RouteConfig, drive_routes
from hybridnav.eval.offline.map_quality import auroc_between
from hybridnav.eval.offline.truth_classes import TRAVERSABLE_CLASSES, world_terrain_classes
from hybridnav.models.gbpm import GBPM, GBPMGlobalModel
from hybridnav.sim.world import MujocoOutdoorWorld

SIZE_M = 40.0
# Measured with this training on 2026-12-24: 0.81 on world 99 (0.86 and 0.89 on worlds 97 and 98, also unseen);
# a constant scores 0.5. The margin is for other hosts' float kernels, not for a map that learned less.
MIN_AUROC = 0.75


def _world(seed: int) -> MujocoOutdoorWorld:
    return MujocoOutdoorWorld(world_seed=seed, size_m=SIZE_M, terrain="rough")


def _labelled(seed: int) -> CoverageWorld:
    world = _world(seed)
    routes = drive_routes(
        world.cost_grid(), RouteConfig(routes=120, goal_min=5.0, goal_max=20.0), np.random.default_rng(seed)
    )
    overhead = world.overhead_map()
    world.close()
    return CoverageWorld(f"world{seed}", overhead, coverage_mask(overhead, routes, 0.3))


def _truth_auroc(prob: np.ndarray, world: MujocoOutdoorWorld) -> float:
    traversable = np.isin(world_terrain_classes(world).data, TRAVERSABLE_CLASSES)
    return auroc_between(prob[traversable], prob[~traversable])


@pytest.fixture(scope="module")
def trained() -> GBPM:
    torch.manual_seed(0)
    tiles = GBPMTiles.from_worlds([_labelled(s) for s in (11, 12, 13)], tile=64, tiles_per_epoch=256, val_fraction=0.0)
    model = GBPM(base_width=8, depth=3)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    for epoch in range(12):
        for batch in tiles.train_batches(epoch, 16, seed=0):
            loss, _ = model.loss(batch)
            opt.zero_grad()
            loss.backward()
            opt.step()
    return model.eval()


def test_gbpm_trained_on_routes_ranks_an_unseen_world_like_its_truth(trained):
    world = _world(99)
    prob = GBPMGlobalModel.from_module(trained, tile=64, overlap=16).predict(world.overhead_map()).data
    assert _truth_auroc(prob, world) >= MIN_AUROC
    assert prob.std() > 0.03  # not near-constant (hybridnav.map_checks.MIN_SPREAD)


def test_the_same_score_fails_a_constant_map():
    world = _world(99)
    assert _truth_auroc(np.full(world.cost_grid().shape, 0.316), world) < MIN_AUROC
