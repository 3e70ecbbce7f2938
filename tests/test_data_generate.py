"""`hybridnav data generate` end to end on a tiny world: readable, resumable, deterministic, inspectable."""

import json

import numpy as np
import pytest

from hybridnav.cli.main import main
from hybridnav.data.generated import GeneratedDataset
from hybridnav.data.recon import read_recon
from hybridnav.data.samples import SampleIndex

ARGS = ["--worlds", "1", "--steps", "30", "--seed", "3", "--trajectories-per-world", "2", "--world-param", "size_m=30"]


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen")
    assert main(["data", "generate", "--out", str(out), *ARGS]) == 0
    return out


def test_generate_then_read_and_index(generated):
    manifest = json.loads((generated / "manifest.json").read_text())
    assert manifest["complete"] and manifest["steps"] == 30
    (world,) = manifest["worlds"]
    assert world["seed"] == 3000 and len(world["files"]) == 2 and world["dt"] == pytest.approx(0.25)
    assert {"lat0", "lon0"} <= set(world["georef"]) and world["camera"]["width"] == 128
    trajs = list(GeneratedDataset(str(generated)).trajectories())
    assert len(trajs) == 2
    for t in trajs:
        assert t.images.shape == (30, 96, 128, 3) and t.depth.shape == (30, 96, 128)
        assert t.dt == pytest.approx(0.25) and t.georef is not None
        assert np.all(np.isfinite(t.gnss))
        steps = np.linalg.norm(np.diff(t.positions, axis=0), axis=1)
        assert steps.sum() > 3.0  # the explorer actually drives
        assert steps.max() < 1.5 * 0.25 + 1e-6  # never faster than the top speed
        assert t.images.std() > 5  # rendered, not blank
    batch = SampleIndex(trajs).batch(np.arange(4))
    assert batch["frames"].shape[1:] == (3, 96, 128) and "depth" in batch


def test_generate_never_collides(generated):
    for f in sorted(generated.glob("*.hdf5")):
        assert not read_recon(f).collision.any()


def test_resume_regenerates_only_missing_and_identically(generated, tmp_path):
    files = sorted(generated.glob("*.hdf5"))
    before = read_recon(files[1])
    keep_mtime = files[0].stat().st_mtime_ns
    files[1].unlink()
    assert main(["data", "generate", "--out", str(generated), *ARGS]) == 0
    assert files[0].stat().st_mtime_ns == keep_mtime  # finished work untouched
    after = read_recon(files[1])
    np.testing.assert_array_equal(after.position, before.position)
    np.testing.assert_array_equal(after.latlong, before.latlong)
    assert after.jpeg == before.jpeg
    assert not list(generated.glob("*.partial"))


def test_the_same_command_writes_the_same_files_in_a_fresh_process(generated, tmp_path):
    """Byte for byte, in another process: the relief was once carved from OpenCV's exact distance transform,
    whose float32 results moved by an ulp from call to call, so worlds, and every recording in them, differed."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    argv = [sys.executable, "-m", "hybridnav.cli.main", "data", "generate", "--out", str(tmp_path / "again"), *ARGS]
    subprocess.run(argv, check=True, capture_output=True, timeout=120, env=env)
    files = sorted(p.name for p in generated.glob("*.hdf5"))
    assert files == sorted(p.name for p in (tmp_path / "again").glob("*.hdf5"))
    for name in files:
        assert (generated / name).read_bytes() == (tmp_path / "again" / name).read_bytes(), name


def test_two_workers_write_the_same_files_and_manifest_as_one(tmp_path):
    """Worlds recorded in worker processes, finishing in any order, give the bytes one process writes."""
    args = ["--worlds", "2", "--steps", "12", "--seed", "4", "--world-param", "size_m=30"]
    for workers in ("1", "2"):
        assert main(["data", "generate", "--out", str(tmp_path / workers), *args, "--workers", workers]) == 0
    files = sorted(p.name for p in (tmp_path / "1").glob("*.hdf5"))
    assert files == sorted(p.name for p in (tmp_path / "2").glob("*.hdf5")) and len(files) == 2
    for name in [*files, "manifest.json"]:
        assert (tmp_path / "1" / name).read_bytes() == (tmp_path / "2" / name).read_bytes(), name


def test_the_exact_distance_transform_is_exact_and_repeats():
    from hybridnav.distance import exact_distance

    rng = np.random.default_rng(5)
    image = (rng.random((41, 57)) > 0.03).astype(np.uint8)
    rows, cols = np.nonzero(image == 0)
    rr, cc = np.mgrid[0:41, 0:57]
    brute = np.sqrt(((rr[..., None] - rows) ** 2 + (cc[..., None] - cols) ** 2).min(axis=-1))
    first = exact_distance(image)
    np.testing.assert_array_equal(first, brute)
    assert all(exact_distance(image.copy()).tobytes() == first.tobytes() for _ in range(20))
    assert np.isinf(exact_distance(np.ones((4, 5), np.uint8))).all()  # nothing to measure to


def test_resume_with_other_arguments_refused(generated, capsys):
    assert main(["data", "generate", "--out", str(generated), *ARGS[:2], "--steps", "31", *ARGS[4:]]) == 2
    err = capsys.readouterr().err.strip()
    assert "manifest.json" in err and "steps" in err and "\n" not in err


def test_inspect_summary(generated, capsys):
    assert main(["data", "inspect", str(generated)]) == 0
    out = capsys.readouterr().out
    assert "trajectories 2 usable" in out and "frames       60 usable of 60" in out
    assert "gnss         60/60 valid" in out and "problems     0" in out


def test_inspect_lists_problems_one_per_line(tmp_path, capsys):
    from hybridnav.data.recon import write_recon
    from hybridnav.data.synthetic import drive, synthetic_record

    rec = synthetic_record(*drive(20, 1.0, 0.0), width=32, height=24)
    rec.latlong[5] = np.nan
    write_recon(tmp_path / "a.hdf5", rec)
    (tmp_path / "b.hdf5").write_bytes(b"junk")
    assert main(["data", "inspect", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    problems = [line for line in out.splitlines() if line.startswith("  - ")]
    assert len(problems) == 3
    assert any("b.hdf5" in p for p in problems) and any("a.hdf5" in p and "gps/latlong" in p for p in problems)
    # the bad fix cuts the file; the 5-frame piece before it is too short for a sample
    assert any("5 frames, a sample needs 11" in p for p in problems)
    assert "gnss         19/20 valid" in out


def test_inspect_empty_directory_is_one_line_error(tmp_path, capsys):
    assert main(["data", "inspect", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert str(tmp_path) in err and "\n" not in err


def _grid(data, res=0.25):
    from hybridnav.types import RasterMap

    return RasterMap(np.asarray(data, np.float32), res, -data.shape[1] * res / 2, data.shape[0] * res / 2)


def test_planner_avoids_walls_and_prefers_cheap_ground():
    from hybridnav.data.explore import ExploreConfig, PlanningGrid

    cost = np.zeros((160, 160), np.float32)  # 40 m × 40 m, x and y in [-20, 20)
    cost[100:, :] = 0.6  # rough ground below y = -5 m
    cost[:, 76:84] = 1.0  # a wall along x ≈ 0 ...
    cost[40:48, 76:84] = 0.0  # ... with a gap in the north (y = 8..10 m)
    cost[120:128, 76:84] = 0.6  # ... and a nearer one in the rough south (y = -12..-10 m)
    grid = PlanningGrid(_grid(cost), ExploreConfig())
    path = grid.plan(np.array([-10.0, -2.0]), np.array([10.0, -2.0]))
    assert path is not None and np.allclose(path[-1], [10.0, -2.0])
    assert _grid(cost).sample(path).max() < 1.0  # never through the wall
    assert path[:, 1].max() > 8.0  # the long way round by the easy northern gap ...
    assert path[:, 1].min() > -5.5  # ... not the shorter one over rough ground
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() < 0.5 * 1.5  # connected at the planning resolution
    assert grid.plan(np.array([-10.0, -2.0]), np.array([0.0, -2.0])) is None  # goal inside the wall


def test_goals_biased_to_cheap_ground():
    from hybridnav.data.explore import Explorer
    from hybridnav.types import CameraModel, GeoReference

    cost = np.zeros((400, 400), np.float32)  # 100 m square
    cost[:, :200] = 0.6  # the western half is rough

    class Flat:
        dt, camera, georef = 0.125, CameraModel(8, 8, 4, 4, 4, 4), GeoReference(0.0, 0.0)

        def cost_grid(self):
            return _grid(cost)

        def is_free(self, xy):
            return True

    explorer = Explorer(Flat())
    rng = np.random.default_rng(0)
    goals = np.array([explorer._pick_goal(np.array([0.0, 0.0, 0.0]), rng) for _ in range(200)])
    assert (goals[:, 0] > 0).mean() > 0.9  # most goals on the easy eastern half


def test_rough_recordings_carry_height_attitude_and_avoid_deep_mud(generated):
    """The default rough world: the ground's height in jackal/position's z, the chassis attitude in
    imu/roll and imu/pitch, and an explorer that plans over the true cost drives around deep mud."""
    import h5py

    from hybridnav.sim.rough import HAZARD_DEEP_MUD
    from hybridnav.sim.world import MujocoOutdoorWorld

    files = sorted(generated.glob("*.hdf5"))
    world = MujocoOutdoorWorld(world_seed=int(read_recon(files[0]).world_seed), size_m=30.0)
    try:
        for path in files:
            rec = read_recon(path)
            assert np.ptp(rec.position[:, 2]) > 0.0  # the robot followed the relief
            assert rec.roll is not None and rec.pitch is not None and np.abs(rec.pitch).max() > 0.0
            with h5py.File(path) as f:
                assert "collision/stuck" in f and not f["collision/stuck"][()].any()
            on = world.hazard_grid().sample(rec.true_pose[:, :2])
            assert not (on == HAZARD_DEEP_MUD).any()
    finally:
        world.close()
