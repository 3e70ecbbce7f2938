"""GBPM: focal loss, U-Net overfitting a tiny map, seamless tiled inference, checkpoints, the oracle."""

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from hybridnav import registry
from hybridnav.checkpoint import save_checkpoint
from hybridnav.data.coverage_worlds import CoverageWorld, coverage_mask
from hybridnav.data.gbpm_tiles import GBPMTiles
from hybridnav.errors import HybridnavError
from hybridnav.models.gbpm import GBPM, GBPMGlobalModel, coverage_auroc, evaluate, focal_loss, tiled_predict
from hybridnav.models.oracle import GroundTruthGlobalModel
from hybridnav.types import GeoReference, PrivilegedInputs, RasterMap

GEO = GeoReference(37.9, -122.3)


def _smooth_image(h, w, seed=0):
    """Random but spatially smooth RGB in [0, 1], so neighbouring pixels are alike and seams would stand out."""
    rng = np.random.default_rng(seed)
    coarse = torch.from_numpy(rng.random((1, 3, h // 8 + 2, w // 8 + 2)).astype(np.float32))
    fine = F.interpolate(coarse, size=(h, w), mode="bicubic", align_corners=False).clamp(0, 1)
    return fine[0].permute(1, 2, 0).numpy().copy()


# ---------------------------------------------------------------------------------------------- focal loss


def test_focal_loss_matches_hand_computation():
    logits = torch.tensor([2.0, -1.0, 0.5, -3.0])
    targets = torch.tensor([1.0, 0.0, 0.0, 1.0])
    alpha, gamma = 0.25, 2.0
    expected = []
    for x, y in zip(logits.tolist(), targets.tolist()):
        p = 1 / (1 + math.exp(-x))
        p_t = p if y == 1 else 1 - p
        a_t = alpha if y == 1 else 1 - alpha
        expected.append(-a_t * (1 - p_t) ** gamma * math.log(p_t))
    got = focal_loss(logits, targets, alpha, gamma)
    assert got.item() == pytest.approx(sum(expected) / 4, rel=1e-6)


def test_focal_loss_gamma0_alpha_half_is_half_bce():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 1, 8, 8, generator=g) * 3
    targets = (torch.rand(2, 1, 8, 8, generator=g) > 0.7).float()
    bce = F.binary_cross_entropy_with_logits(logits, targets)
    assert focal_loss(logits, targets, alpha=0.5, gamma=0.0).item() == pytest.approx(0.5 * bce.item(), rel=1e-6)


def test_focal_loss_downweights_easy_pixels_and_is_stable_when_saturated():
    easy, hard = torch.tensor([4.0]), torch.tensor([-4.0])
    one = torch.ones(1)
    # γ = 2 shrinks the easy (well-classified) pixel's loss far more than the hard one's.
    ratio_easy = focal_loss(easy, one, 0.5, 2.0) / focal_loss(easy, one, 0.5, 0.0)
    ratio_hard = focal_loss(hard, one, 0.5, 2.0) / focal_loss(hard, one, 0.5, 0.0)
    assert ratio_easy < 1e-3 < 0.9 < ratio_hard
    x = torch.tensor([300.0, -300.0, 300.0, -300.0], requires_grad=True)
    y = torch.tensor([1.0, 0.0, 0.0, 1.0])
    loss = focal_loss(x, y, 0.25, 2.0)
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(x.grad).all()
    # The two confidently wrong pixels cost α_t·|x| each (log σ(−300) = −300).
    assert loss.item() == pytest.approx((0.75 * 300 + 0.25 * 300) / 4, rel=1e-4)


# ---------------------------------------------------------------------------------------------- the U-Net


def test_unet_shapes_config_and_bad_input():
    m = GBPM(base_width=4, depth=3)
    assert m(torch.rand(2, 3, 16, 24)).shape == (2, 1, 16, 24)
    rebuilt = GBPM(**m.config())
    assert rebuilt.state_dict().keys() == m.state_dict().keys()
    with pytest.raises(ValueError, match="multiple of 8"):
        m(torch.rand(1, 3, 20, 24))
    with pytest.raises(HybridnavError, match="alpha"):
        GBPM(alpha=1.5)


def _road_world(size=96, res=0.5):
    """A green field with a brown road; robots drove along the road only."""
    rng = np.random.default_rng(3)
    img = np.full((size, size, 3), (90, 140, 70), dtype=np.float64) + rng.normal(0, 8, (size, size, 3))
    grid = RasterMap(np.zeros((size, size)), res, 0.0, size * res)
    ys = np.linspace(2, size * res - 2, 40)
    path = np.stack([size * res * 0.3 + 0.25 * ys, ys], axis=1)  # a slanted straight road
    road = coverage_mask(grid, [path], half_width=1.5)
    img[road] = (150, 110, 70) + rng.normal(0, 8, (int(road.sum()), 3))
    overhead = grid.with_data(np.clip(img, 0, 255).astype(np.uint8))
    return CoverageWorld("road", overhead, coverage_mask(grid, [path], half_width=1.0))


@pytest.fixture(scope="module")
def trained():
    """A tiny GBPM trained to overfit the road map (about 2 s on one CPU core)."""
    torch.manual_seed(0)
    world = _road_world()
    data = GBPMTiles.from_worlds([world], tile=32, tiles_per_epoch=8, val_fraction=0.0, foreground_fraction=0.75)
    model = GBPM(base_width=8, depth=2, alpha=0.5)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for epoch in range(60):
        for batch in data.train_batches(epoch, 8, seed=0):
            loss, parts = model.loss(batch)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
    return model.eval(), world, losses, parts


def test_gbpm_overfits_a_tiny_map(trained):
    model, world, losses, parts = trained
    assert np.mean(losses[-3:]) < 0.2 * np.mean(losses[:3])
    prob = GBPMGlobalModel.from_module(model, tile=32, overlap=16, device="cpu").predict(world.overhead).data
    fg, bg = prob[world.mask].mean(), prob[~world.mask].mean()
    assert fg > 0.6 and bg < 0.15, (fg, bg)
    assert parts["fg_prob"] > parts["bg_prob"]


# ---------------------------------------------------------------------------------------------- tiled inference


def _whole_map(fn, img, margin):
    """Reference: the net over the whole (mirror-padded) map at once, no tiles."""
    padded = np.pad(img, ((margin, margin), (margin, margin), (0, 0)), mode="symmetric")
    with torch.no_grad():
        out = fn(torch.from_numpy(padded).permute(2, 0, 1)[None])[0, 0].numpy()
    return out[margin:-margin, margin:-margin]


def test_tiling_matches_untiled_for_a_translation_equivariant_net():
    """A conv stack whose receptive field (radius 3) fits in the window's zero band (overlap/4 = 4 px):
    tiling must then reproduce whole-image inference exactly, for a map size no tile divides."""
    torch.manual_seed(1)
    net = nn.Sequential(
        nn.Conv2d(3, 6, 3, padding=1),
        nn.Tanh(),
        nn.Conv2d(6, 6, 3, padding=1),
        nn.Tanh(),
        nn.Conv2d(6, 1, 3, padding=1),
    ).eval()
    img = _smooth_image(77, 131)
    with torch.no_grad():
        tiled = tiled_predict(net, img, tile=32, overlap=16)
    assert tiled.shape == (77, 131)
    assert np.abs(tiled - _whole_map(net, img, margin=8)).max() < 1e-5  # tiled_predict pads by overlap/2


def test_tiled_unet_shows_no_seams(trained):
    """The U-Net's receptive field is far wider than a tile border, so tiles do disagree a little;
    blending must spread that smoothly. The error against whole-map inference may not jump between
    neighbouring columns or rows, while naive tiling (overlap 0) must show a jump at its borders."""
    model, world, _, _ = trained
    img = world.overhead.data.astype(np.float32) / 255.0
    fn = lambda x: torch.sigmoid(model(x))  # noqa: E731
    whole = _whole_map(fn, img, margin=16)

    def jumps(prob):
        err = prob - whole
        return np.abs(np.diff(err, axis=1)).mean(axis=0), np.abs(np.diff(err, axis=0)).mean(axis=1)

    with torch.no_grad():
        blended = tiled_predict(fn, img, tile=32, overlap=16)
        hard = tiled_predict(fn, img, tile=32, overlap=0)
    cols, rows = jumps(hard)
    borders = np.array([31, 63])  # diff index c compares pixels c and c + 1
    assert cols[borders].max() > 0.03 and rows[borders].max() > 0.01  # the check can see a seam
    cols, rows = jumps(blended)
    assert cols.max() < 0.003 and rows.max() < 0.003
    assert np.abs(blended - whole).mean() < 0.002


def test_tiled_predict_any_size_constant_output():
    for h, w in [(1, 1), (5, 300), (31, 32), (64, 64)]:
        img = np.zeros((h, w, 3), dtype=np.float32)
        out = tiled_predict(lambda x: torch.full((x.shape[0], 1, *x.shape[2:]), 0.3), img, tile=32, overlap=16)
        assert out.shape == (h, w) and np.allclose(out, 0.3)


# ---------------------------------------------------------------------------------------------- global model


def test_global_model_keeps_grid_and_validates(tmp_path, bf16_units):
    torch.manual_seed(0)
    model = GBPM(base_width=4, depth=2)
    gm = GBPMGlobalModel.from_module(model, tile=32, overlap=8, device="cpu")
    rgb = (np.random.default_rng(0).random((40, 50, 3)) * 255).astype(np.uint8)
    overhead = RasterMap(rgb, 0.25, -10.0, 7.5, GEO)
    prob = gm.predict(overhead)
    assert prob.shape == (40, 50) and prob.data.dtype == np.float32
    assert (prob.resolution, prob.x_min, prob.y_max, prob.georef) == (0.25, -10.0, 7.5, GEO)
    assert 0.0 <= prob.data.min() and prob.data.max() <= 1.0
    assert gm.predict(overhead) is prob  # same world, same map: cached
    with pytest.raises(ValueError):
        prob.data[0, 0] = 0.5  # the cached map cannot be corrupted by a caller
    fast = GBPMGlobalModel.from_module(GBPM(**model.config()), tile=32, overlap=8, device="cpu", bf16=True)
    fast.model.load_state_dict(model.state_dict())
    assert np.abs(fast.predict(overhead).data - prob.data).max() < 0.02  # bf16 autocast: close to fp32
    with pytest.raises(HybridnavError, match="RGB"):
        gm.predict(RasterMap(np.zeros((40, 50, 4), np.uint8), 0.25, 0, 0))
    with pytest.raises(HybridnavError, match="finite"):
        gm.predict(RasterMap(np.full((40, 50, 3), np.nan, np.float32), 0.25, 0, 0))
    with pytest.raises(HybridnavError, match="'tile'"):
        GBPMGlobalModel.from_module(model, tile=30, overlap=8)
    with pytest.raises(HybridnavError, match="'overlap'"):
        GBPMGlobalModel.from_module(model, tile=32, overlap=20)


def test_checkpoint_round_trip_through_the_registry(tmp_path):
    torch.manual_seed(0)
    model = GBPM(base_width=4, depth=2)
    save_checkpoint(tmp_path / "gbpm", model, "gbpm", kind="network", trainer={"epoch": 1})
    gm = registry.create("global_model", "gbpm", checkpoint=str(tmp_path / "gbpm"), tile=32, overlap=8, device="cpu")
    rgb = (np.random.default_rng(1).random((24, 40, 3)) * 255).astype(np.uint8)
    overhead = RasterMap(rgb, 0.5, 0.0, 12.0)
    ref = GBPMGlobalModel.from_module(model, tile=32, overlap=8, device="cpu").predict(overhead)
    assert np.allclose(gm.predict(overhead).data, ref.data, atol=1e-6)
    with pytest.raises(HybridnavError, match="no checkpoint here"):
        GBPMGlobalModel(checkpoint=str(tmp_path / "missing"))
    with pytest.raises(HybridnavError, match="'checkpoint' is empty"):
        GBPMGlobalModel()


# ---------------------------------------------------------------------------------------------- oracle


def test_ground_truth_oracle_maps_cost_to_probability():
    cost = np.array([[0.0, 0.25, 1.0], [0.5, 1.0, 0.1]], dtype=np.float32)
    grid = RasterMap(cost, 1.0, 0.0, 2.0, GEO)
    oracle = registry.create("global_model", "ground-truth")
    assert isinstance(oracle, GroundTruthGlobalModel)
    overhead = grid.with_data(np.zeros((2, 3, 3), np.uint8))
    with pytest.raises(HybridnavError, match="before observe_privileged"):
        oracle.predict(overhead)
    oracle.observe_privileged(PrivilegedInputs(grid))
    prob = oracle.predict(overhead)
    assert np.allclose(prob.data, [[1.0, 0.75, 0.0], [0.5, 0.0, 0.9]])
    assert prob.georef == GEO and (prob.resolution, prob.x_min, prob.y_max) == (1.0, 0.0, 2.0)
    # A finer, shifted overhead grid gets the truth at its own pixel centres; off the world is 0.
    fine = RasterMap(np.zeros((4, 8, 3), np.uint8), 0.5, 0.0, 2.0)
    p = oracle.predict(fine).data
    assert p.shape == (4, 8)
    assert np.allclose(p[:2, :2], 1.0) and np.allclose(p[2:, 2:4], 0.0) and np.allclose(p[:, 6:], 0.0)
    with pytest.raises(HybridnavError, match="NaN"):
        oracle.observe_privileged(PrivilegedInputs(grid.with_data(np.full((2, 3), np.nan))))


def test_coverage_auroc_against_pairwise_counting():
    rng = np.random.default_rng(0)
    prob = (rng.integers(0, 100, 300) + 0.5) / 100  # many ties, each value inside its own bin
    mask = rng.random(300) < 0.3
    pos, neg = prob[mask], prob[~mask]
    pairwise = ((pos[:, None] > neg[None, :]) + 0.5 * (pos[:, None] == neg[None, :])).mean()
    assert coverage_auroc(prob, mask, bins=100) == pytest.approx(pairwise, abs=1e-9)
    assert coverage_auroc(mask.astype(float), mask) == 1.0
    assert np.isnan(coverage_auroc(prob, np.zeros(300, bool)))


def test_trainer_hook_scores_the_overfitted_model_high(trained):
    model, world, _, _ = trained
    data = GBPMTiles.from_worlds([world], tile=32, tiles_per_epoch=1, val_fraction=0.0)
    data.val_regions = data.train_regions  # score the training map itself: overfitting means ~1
    assert evaluate(model, data, torch.device("cpu"))["val_auroc"] > 0.95
