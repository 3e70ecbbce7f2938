"""GBPM training data: coverage-mask rasterisation, tile sampling, augmentation, splits, data-dir loading."""

import json

import numpy as np
import pytest

from hybridnav.data.coverage_worlds import OVERHEAD_DIR, CoverageWorld, coverage_mask, load_coverage_worlds
from hybridnav.data.gbpm_tiles import GBPMTiles, _augment
from hybridnav.data.generate import MANIFEST
from hybridnav.data.map_routes import route_file, write_routes
from hybridnav.data.raster_io import write_raster_png
from hybridnav.data.recon import write_recon
from hybridnav.data.synthetic import synthetic_record
from hybridnav.errors import HybridnavError
from hybridnav.types import GeoReference, RasterMap


def _grid(h, w, res, x_min=0.0, y_max=None):
    return RasterMap(np.zeros((h, w)), res, x_min, h * res if y_max is None else y_max)


def _centre(grid, r, c):
    return grid.pixel_to_world(np.array([r, c]))


# ---------------------------------------------------------------------------------------------- coverage mask


def test_straight_segment_marks_a_band_with_round_caps():
    """Half-width 3 cells: 7 rows along the segment, plus caps of 5, 5 and 1 cells at each end."""
    g = _grid(40, 60, 0.1)
    a, b = _centre(g, 20, 10), _centre(g, 20, 40)
    mask = coverage_mask(g, [np.stack([a, b])], half_width=0.3)
    expected = np.zeros_like(mask)
    expected[17:24, 10:41] = True
    for k, half_rows in ((1, 2), (2, 2), (3, 0)):  # cells with k² + dr² ≤ 9
        expected[20 - half_rows : 21 + half_rows, 10 - k] = True
        expected[20 - half_rows : 21 + half_rows, 40 + k] = True
    assert mask.sum() == 7 * 31 + 2 * (5 + 5 + 1)
    assert np.array_equal(mask, expected)


def test_segments_are_rasterised_between_sparse_points_and_stay_connected_when_coarse():
    g = _grid(50, 50, 1.0)
    pts = np.array([[2.5, 2.5], [47.5, 30.5]])  # 2 points far apart, robot narrower than a cell
    mask = coverage_mask(g, [pts], half_width=0.2, max_segment=100.0)
    line = np.linspace(pts[0], pts[1], 400)
    rc = np.floor(g.world_to_pixel(line)).astype(int)
    assert mask[rc[:, 0], rc[:, 1]].all()  # every cell the centre line crosses
    # 8-connected: every marked cell column has marked cells, without gaps, from start to end.
    cols = np.flatnonzero(mask.any(axis=0))
    assert np.array_equal(cols, np.arange(cols.min(), cols.max() + 1))
    assert mask.sum() < 3 * 46  # a thin line, not a blob


def test_nan_rows_and_jumps_are_not_bridged():
    g = _grid(20, 100, 0.5)
    y = _centre(g, 10, 0)[1]
    pts = np.array([[5.0, y], [6.0, y], [np.nan, np.nan], [20.0, y], [45.0, y]])
    mask = coverage_mask(g, [pts], half_width=0.5, max_segment=5.0)
    row = mask[10]
    assert row[int(5.5 / 0.5)] and row[int(20.0 / 0.5)] and row[int(45.0 / 0.5)]  # every point is marked
    assert not row[int(13.0 / 0.5)]  # across the NaN gap
    assert not row[int(32.0 / 0.5)]  # across the 25 m jump
    assert coverage_mask(g, [], 0.3).sum() == 0
    off = coverage_mask(g, [np.array([[-100.0, -100.0], [-90.0, -100.0]])], 0.3)  # off the map: nothing, no error
    assert off.sum() == 0


# ---------------------------------------------------------------------------------------------- tiles


def _column_world(name="w", h=64, w=96, seed=0):
    """Image red channel = 'driven' label, green channel encodes the column (to see where tiles come from)."""
    rng = np.random.default_rng(seed)
    mask = rng.random((h, w)) < 0.1
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = np.where(mask, 255, 0)
    img[..., 1] = np.arange(w)[None, :]
    img[..., 2] = rng.integers(0, 255, (h, w))
    return CoverageWorld(name, RasterMap(img, 0.5, 0.0, h * 0.5), mask)


def test_train_batches_are_deterministic_per_epoch_and_seed():
    data = GBPMTiles.from_worlds([_column_world()], tile=16, tiles_per_epoch=10)
    a = list(data.train_batches(3, 4, seed=7))
    b = list(data.train_batches(3, 4, seed=7))
    c = list(data.train_batches(4, 4, seed=7))
    assert len(a) == data.num_train_batches(4) == 3
    assert a[0]["image"].shape == (4, 3, 16, 16) and a[-1]["mask"].shape == (2, 1, 16, 16)
    assert all((x["image"] == y["image"]).all() and (x["mask"] == y["mask"]).all() for x, y in zip(a, b))
    assert not all((x["image"] == y["image"]).all() for x, y in zip(a, c))
    assert 0.0 <= float(a[0]["image"].min()) and float(a[0]["image"].max()) <= 1.0
    assert set(np.unique(a[0]["mask"].numpy())) <= {0.0, 1.0}


def test_augmentation_moves_image_and_mask_together():
    img = np.arange(5 * 7 * 3).reshape(5, 7, 3)
    mask = np.zeros((5, 7), bool)
    mask[0, 1] = True
    seen = set()
    for k in range(4):
        for flip in (False, True):
            im2, m2 = _augment(img, mask, k, flip)
            r, c = np.argwhere(m2)[0]
            assert np.array_equal(im2[r, c], img[0, 1])  # the labelled pixel kept its label
            seen.add(im2.tobytes())
    assert len(seen) == 8  # all eight symmetries are distinct
    data = GBPMTiles.from_worlds([_column_world()], tile=16, tiles_per_epoch=32)
    for batch in data.train_batches(0, 32, seed=1):
        red = batch["image"][:, 0:1] > 0.5
        assert (red == (batch["mask"] > 0.5)).all()


def test_single_world_holds_out_its_eastern_strip():
    data = GBPMTiles.from_worlds([_column_world(w=100)], tile=16, tiles_per_epoch=64, val_fraction=0.2, augment=False)
    cut = 80
    for batch in data.train_batches(0, 64, seed=0):
        cols = np.round(batch["image"][:, 1].numpy() * 255)
        assert cols.max() < cut  # no training pixel from the held-out strip
    test = list(data.val_batches(8))
    cols = np.concatenate([np.round(b["image"][:, 1].numpy() * 255).ravel() for b in test])
    assert cols.min() >= cut and set(range(cut, 100)) <= set(cols.astype(int).tolist())  # the strip is covered


def test_several_worlds_hold_out_whole_worlds_and_bias_towards_driven_cells():
    worlds = [_column_world(f"w{i}", seed=i) for i in range(4)]
    data = GBPMTiles.from_worlds(worlds, tile=16, tiles_per_epoch=40, val_fraction=0.25, foreground_fraction=1.0)
    assert [worlds[r.world].name for r in data.val_regions] == ["w3"]
    assert len(data.val_tiles()) == 4 * 6
    for batch in data.train_batches(0, 40, seed=0):
        assert (batch["mask"].flatten(1).sum(1) > 0).all()  # every tile shows driven ground
    narrow = GBPMTiles.from_worlds([_column_world(w=100)], tile=32, val_fraction=0.2)  # strip widened to a tile
    assert [(g.c0, g.c1) for g in narrow.train_regions + narrow.val_regions] == [(0, 68), (68, 100)]
    with pytest.raises(HybridnavError, match="smaller than the tile"):
        GBPMTiles.from_worlds([_column_world(w=60)], tile=32, val_fraction=0.2)


# ---------------------------------------------------------------------------------------------- data dir


def _generated_dir(tmp_path, seeds=(1000, 1001)):
    """A data dir in `hybridnav data generate`'s layout with user-supplied overhead maps (no render)."""
    worlds = []
    for seed in seeds:
        ys = np.linspace(-8, 8, 30)
        pos = np.stack([np.full_like(ys, 2.0 if seed % 2 else -2.0), ys], axis=1)
        rec = synthetic_record(pos, np.full(len(ys), np.pi / 2), width=32, height=24)
        rec.world_seed, rec.true_pose = seed, np.column_stack([pos, np.full(len(ys), np.pi / 2)])
        write_recon(tmp_path / f"world{seed:06d}_traj000.hdf5", rec)
        img = np.full((40, 40, 3), 100, np.uint8)
        write_raster_png(
            tmp_path / OVERHEAD_DIR / f"world{seed:06d}.png",
            RasterMap(img, 0.5, -10.0, 10.0, GeoReference(37.9, -122.3)),
            {},
        )
        worlds.append({"seed": seed, "files": [f"world{seed:06d}_traj000.hdf5"]})
    (tmp_path / MANIFEST).write_text(
        json.dumps(
            {
                "format": "hybridnav-generated/1",
                "world": "mujoco-outdoor",
                "world_params": {},
                "worlds": worlds,
                "complete": True,
            }
        )
    )
    return tmp_path


def test_load_coverage_worlds_from_a_generated_directory(tmp_path):
    """The split the local models use decides GBPM's worlds too: its test world is never loaded."""
    root = _generated_dir(tmp_path)
    worlds = load_coverage_worlds(root, half_width=0.3)
    split = json.loads((root / "split.json").read_text())
    (test_name,) = split["test"]
    kept = {"world001000": -2.0, "world001001": 2.0}
    kept.pop(test_name.split("_")[0])
    assert [w.name.rsplit("/", 1)[1] for w in worlds] == list(kept)
    for w, x in zip(worlds, kept.values()):
        assert w.overhead.georef == GeoReference(37.9, -122.3) and w.mask.shape == (40, 40) and w.side == "train"
        cols = np.flatnonzero(w.mask.any(axis=0))
        assert np.allclose(w.overhead.pixel_to_world(np.array([0, cols.mean()]))[0], x, atol=0.3)
    data = GBPMTiles(root, tile=16, tiles_per_epoch=4, val_fraction=0.5)  # one world: its own strip validates
    assert len(data.train_regions) == 1 and len(data.val_regions) == 1


def test_map_routes_add_coverage_and_route_only_worlds_train(tmp_path):
    """Routes of a recorded world widen its label; a world with routes and no recording joins training; the
    split's validation world validates."""
    root = _generated_dir(tmp_path)
    split = {"train": [], "val": ["world001000_traj000"], "test": [], "seed": 0, "test_fraction": 0.0}
    split["train"] = ["world001001_traj000"]
    (root / "split.json").write_text(json.dumps({**split, "val_fraction": 0.5}))
    before = {w.name[-6:]: w.mask.sum() for w in load_coverage_worlds(root)}
    route = np.stack([np.full(30, -5.0), np.linspace(-8.0, 8.0, 30)], axis=1)
    meta = {"world_seed": 1001}
    write_routes(route_file(root, 1001), [route], meta)
    write_routes(route_file(root, 1002), [route], {"world_seed": 1002})
    img = np.full((40, 40, 3), 90, np.uint8)
    grid = RasterMap(img, 0.5, -10.0, 10.0, GeoReference(37.9, -122.3))
    write_raster_png(root / OVERHEAD_DIR / "world001002.png", grid, {})
    worlds = {w.name[-6:]: w for w in load_coverage_worlds(root)}
    assert worlds["001001"].mask.sum() > before["001001"] and worlds["001000"].mask.sum() == before["001000"]
    assert {k: w.side for k, w in worlds.items()} == {"001000": "val", "001001": "train", "001002": "train"}
    data = GBPMTiles(root, tile=16, tiles_per_epoch=4)
    assert [r.world for r in data.val_regions] == [0] and [r.world for r in data.train_regions] == [1, 2]
    route_file(root, 1002).write_bytes(b"garbage")
    with pytest.raises(HybridnavError, match=r"world001002.npz: not a readable map-routes file.*hybridnav data routes"):
        load_coverage_worlds(root)


def test_load_coverage_worlds_bad_inputs(tmp_path, caplog):
    with pytest.raises(HybridnavError, match="manifest.json: missing"):
        load_coverage_worlds(tmp_path)
    root = _generated_dir(tmp_path)
    (root / "world999999_traj000.hdf5").write_bytes(b"not hdf5 at all")
    worlds = load_coverage_worlds(root)  # the bad file is skipped with a warning (and the test world left out)
    assert len(worlds) == 1 and "not a readable HDF5 file" in caplog.text
    name = worlds[0].name.rsplit("/", 1)[1]
    (root / OVERHEAD_DIR / f"{name}.json").write_text('{"resolution": "fine"}')
    with pytest.raises(HybridnavError, match=rf"{name}.json\[resolution\]"):
        load_coverage_worlds(root)


def test_render_overhead_from_world_seed_and_check_it_against_the_trajectories(tmp_path):
    """Real generator + real world (20 m, 20 frames): the overhead is rendered once, cached, and refused
    when the recorded positions run over obstacles (a wrong world seed)."""
    from hybridnav.cli.main import main

    assert (
        main(
            [
                "data",
                "generate",
                "--out",
                str(tmp_path),
                "--worlds",
                "1",
                "--steps",
                "20",
                "--seed",
                "5",
                "--world-param",
                "size_m=20",
            ]
        )
        == 0
    )
    (world,) = load_coverage_worlds(tmp_path)
    assert world.overhead.data.shape == (80, 80, 3) and world.overhead.data.std() > 5  # rendered, not blank
    assert world.mask.sum() > 10
    meta = json.loads((tmp_path / OVERHEAD_DIR / "world005000.json").read_text())
    assert meta["world_seed"] == 5000 and meta["lethal_fraction"] == 0.0
    assert GBPMTiles(tmp_path, tile=16, tiles_per_epoch=2).num_train_batches(2) == 1
    # A trajectory recorded off the world's ground cannot come from this world.
    far = np.full((20, 2), 50.0)
    rec = synthetic_record(far, np.zeros(20), width=32, height=24)
    rec.world_seed = 5000
    write_recon(tmp_path / "world005000_traj001.hdf5", rec)
    (tmp_path / OVERHEAD_DIR / "world005000.png").unlink()
    with pytest.raises(HybridnavError, match="lie on obstacles"):
        load_coverage_worlds(tmp_path)


def test_a_robots_own_gnss_tracks_label_its_own_overhead_image(tmp_path):
    """The real-data path: recordings with GNSS and no world seed, over a georeferenced image of the site."""
    from hybridnav.cli.main import main
    from hybridnav.data.coverage_worlds import load_gnss_coverage
    from hybridnav.data.synthetic import SYNTHETIC_GEOREF

    # The robot's odometry frame is not the map's: GNSS alone places the track (20 m east of the odometry).
    xy = np.stack([np.linspace(-6.0, 6.0, 40), np.full(40, 2.0)], axis=1)
    rec = synthetic_record(xy, np.zeros(40), width=32, height=24)
    rec.latlong = SYNTHETIC_GEOREF.to_latlon(xy + [20.0, 0.0])
    write_recon(tmp_path / "data" / "site_a.hdf5", rec)
    overhead = RasterMap(np.full((160, 160, 3), 120, np.uint8), 0.25, 0.0, 20.0, SYNTHETIC_GEOREF)  # x 0–40, y −20–20
    write_raster_png(tmp_path / "site.png", overhead, {})
    (world,) = load_gnss_coverage(tmp_path / "data", overhead)
    cols = np.flatnonzero(world.mask.any(axis=0))
    rows = np.flatnonzero(world.mask.any(axis=1))
    assert overhead.pixel_to_world(np.array([rows.mean(), cols.mean()])) == pytest.approx([20.0, 2.0], abs=0.3)
    off_site = RasterMap(overhead.data, 0.25, 500.0, 20.0, SYNTHETIC_GEOREF)
    with pytest.raises(HybridnavError, match="no GNSS fix of its recordings lies on the --overhead image"):
        load_gnss_coverage(tmp_path / "data", off_site)
    out = tmp_path / "gbpm"
    argv = ["train", "gbpm", "--data", str(tmp_path / "data"), "--overhead", str(tmp_path / "site.png")]
    assert main([*argv, "--out", str(out), "--profile", "tiny", "--epochs", "1"]) == 0
    assert json.loads((out / "map_worlds.json").read_text()) == {"train": [], "val": [], "map_routes": []}
    assert main(["train", "lbpm", "--data", str(tmp_path / "data"), "--overhead", "x.png", "--out", str(out)]) == 2
