"""Sample-index labels on hand-made trajectories, the shared-frame batch, and the split."""

import json

import numpy as np
import pytest
import torch

from hybridnav.data.batch import gather
from hybridnav.data.samples import SampleIndex, odometry_to_enu_rotation
from hybridnav.data.split import load_or_create_split, make_split
from hybridnav.data.synthetic import SYNTHETIC_GEOREF, drive, pose_image
from hybridnav.errors import HybridnavError
from hybridnav.types import CameraModel, Trajectory

CAM = CameraModel(16, 12, 10.0, 10.0, 8.0, 6.0)


def traj(name, pos, yaw, georef=SYNTHETIC_GEOREF, gnss=None, depth=False):
    n = len(pos)
    images = np.stack([pose_image(x, y, t, 16, 12) for (x, y), t in zip(pos, yaw)])
    # Each frame also carries its index in pixel (0, 0), so tests can tell frames apart exactly.
    images[:, 0, 0, 0] = np.arange(n) % 256
    images[:, 0, 0, 1] = sum(map(ord, name)) % 256
    return Trajectory(
        name,
        images,
        pos,
        yaw,
        SYNTHETIC_GEOREF.to_latlon(pos) if gnss is None else gnss,
        CAM,
        georef=georef,
        depth=np.full((n, 12, 16), 3.0, np.float32) if depth else None,
    )


def straight(n=40, heading=0.7, name="line"):
    return traj(name, *drive(n, 1.0, 0.0, start=(2.0, -1.0, heading)))


def test_straight_line_waypoints_in_robot_frame():
    si = SampleIndex([straight()], context_size=3, horizon=4, negative_prob=0.0)
    assert si.time.min() == 3 and si.time.max() == 40 - 4 - 1
    expected = np.stack([0.25 * np.arange(1, 5), np.zeros(4), np.ones(4), np.zeros(4)], axis=1)
    np.testing.assert_allclose(si.waypoints, np.broadcast_to(expected, si.waypoints.shape), atol=1e-6)


def test_turn_waypoints_follow_the_arc():
    omega = 0.8  # rad/s at 1 m/s: radius 1.25 m, turning left
    t = traj("turn", *drive(30, 1.0, omega))
    si = SampleIndex([t], context_size=2, horizon=3, negative_prob=0.0)
    r = 1.0 / omega
    for k in range(1, 4):
        th = omega * 0.25 * k
        np.testing.assert_allclose(
            si.waypoints[:, k - 1, :2], np.broadcast_to([r * np.sin(th), r * (1 - np.cos(th))], (len(si), 2)), atol=1e-6
        )
        np.testing.assert_allclose(si.waypoints[:, k - 1, 2], np.cos(th), atol=1e-6)
        np.testing.assert_allclose(si.waypoints[:, k - 1, 3], np.sin(th), atol=1e-6)
    assert np.all(si.waypoints[:, :, 1] > 0)  # left turn: positive y in the robot frame


def test_distance_labels_and_negatives():
    a, b = straight(50, name="a"), straight(30, heading=-2.0, name="b")
    si = SampleIndex([a, b], context_size=5, max_distance=20, min_distance=2, horizon=5, negative_prob=0.3, seed=3)
    pos = ~si.negative
    assert np.all(si.distance[pos] == (si.goal_time - si.time)[pos])
    assert si.distance[pos].min() >= 2 and si.distance[pos].max() <= 20
    assert np.all(si.goal_traj[pos] == si.traj_index[pos])
    lens = np.array([50, 30])
    assert np.all(si.goal_time[pos] <= lens[si.traj_index[pos]] - 1)  # goal within the trajectory
    assert si.negative.sum() > 5
    assert np.all(si.distance[si.negative] == 20)
    assert np.all(si.goal_traj[si.negative] != si.traj_index[si.negative])
    assert np.all(si.action_mask[si.negative] == 0)
    d = si.distance[pos]
    np.testing.assert_array_equal(si.action_mask[pos], ((d > 2) & (d < 10)).astype(np.float32))


def test_gnss_offset_from_fixes_in_robot_frame():
    a = straight(40, heading=np.pi / 2)  # driving north
    si = SampleIndex([a], negative_prob=0.0)
    # Goal d steps ahead: d·0.25 m straight ahead in the robot frame.
    np.testing.assert_allclose(si.gnss_offset[:, 0], 0.25 * si.distance, atol=1e-3)
    np.testing.assert_allclose(si.gnss_offset[:, 1], 0.0, atol=1e-3)


def test_gnss_offset_uses_noisy_fixes_not_positions():
    pos, yaw = drive(40, 1.0, 0.0)
    noisy = SYNTHETIC_GEOREF.to_latlon(pos + np.random.default_rng(0).normal(0, 1.0, pos.shape))
    si = SampleIndex([traj("n", pos, yaw, gnss=noisy)], negative_prob=0.0)
    assert np.abs(si.gnss_offset[:, 0] - 0.25 * si.distance).max() > 0.5


def test_odometry_rotation_recovered_without_georef():
    pos, yaw = drive(60, 1.0, 0.1)
    rot = 0.9  # the odometry frame is the ENU frame turned by -rot
    c, s = np.cos(-rot), np.sin(-rot)
    odo = pos @ np.array([[c, s], [-s, c]])
    t = traj("odo", odo, yaw - rot, georef=None, gnss=SYNTHETIC_GEOREF.to_latlon(pos))
    assert odometry_to_enu_rotation(t) == pytest.approx(rot, abs=1e-3)
    aligned = SampleIndex([traj("enu", pos, yaw)], negative_prob=0.0)
    rotated = SampleIndex([t], negative_prob=0.0)
    np.testing.assert_allclose(rotated.gnss_offset, aligned.gnss_offset, atol=1e-2)


def test_deterministic_under_seed():
    trajs = [straight(40, name="a"), straight(40, 2.0, name="b")]
    one, two = SampleIndex(trajs, seed=5, negative_prob=0.2), SampleIndex(trajs, seed=5, negative_prob=0.2)
    other = SampleIndex(trajs, seed=6, negative_prob=0.2)
    np.testing.assert_array_equal(one.goal_time, two.goal_time)
    np.testing.assert_array_equal(one.negative, two.negative)
    assert not np.array_equal(one.goal_time, other.goal_time)


def test_batch_layout_shares_frames_and_orders_context():
    a, b = straight(40, name="a"), straight(40, 2.0, name="b")
    si = SampleIndex([a, b], context_size=5, negative_prob=0.2, seed=1)
    idx = np.arange(8)
    batch = si.batch(idx)
    b_ = len(idx)
    assert batch["frames"].dtype == torch.float32 and batch["frames"].shape[1:] == (3, 12, 16)
    assert batch["frames"].min() >= 0 and batch["frames"].max() <= 1
    assert batch["context_idx"].shape == (b_, 5) and batch["context_idx"].dtype == torch.int64
    assert batch["waypoints"].shape == (b_, 5, 4) and batch["gnss_offset"].shape == (b_, 2)
    assert batch["negative"].dtype == torch.bool and batch["distance"].dtype == torch.float32
    # 8 consecutive samples of one trajectory share most frames: far fewer than 8·7 distinct.
    assert batch["frames"].shape[0] < b_ * 7
    frame_no = (batch["frames"][:, 0, 0, 0] * 255).round().long()
    ctx, cur, goal = gather(batch)
    for k, i in enumerate(idx):
        t = int(si.time[i])
        np.testing.assert_array_equal(frame_no[batch["context_idx"][k]].numpy(), np.arange(t - 5, t) % 256)
        assert int(frame_no[batch["current_idx"][k]]) == t
        assert int(frame_no[batch["goal_idx"][k]]) == si.goal_time[i] % 256
        assert torch.equal(cur[k], batch["frames"][batch["current_idx"][k]])
        assert torch.equal(ctx[k, -1], batch["frames"][batch["context_idx"][k, -1]])
    assert ctx.shape == (b_, 5, 3, 12, 16) and goal.shape == (b_, 3, 12, 16)
    assert "depth" not in batch


def test_depth_in_batch_nan_where_unknown():
    a, b = traj("d", *drive(30, 1.0, 0.0), depth=True), straight(30, 2.0, name="nodepth")
    si = SampleIndex([a, b], negative_prob=0.0)
    batch = si.batch(np.arange(len(si)))
    depth = batch["depth"]
    assert depth.shape == (batch["frames"].shape[0], 12, 16)
    from_a = batch["current_idx"][torch.from_numpy(si.traj_index == 0)]
    from_b = batch["current_idx"][torch.from_numpy(si.traj_index == 1)]
    assert torch.all(depth[from_a] == 3.0) and torch.all(torch.isnan(depth[from_b]))


def test_nan_gnss_rejected_not_labelled():
    pos, yaw = drive(30, 1.0, 0.0)
    gnss = SYNTHETIC_GEOREF.to_latlon(pos)
    gnss[4] = np.nan
    with pytest.raises(HybridnavError, match="gnss"):
        SampleIndex([traj("bad", pos, yaw, gnss=gnss)])


def test_split_reproducible_and_saved(tmp_path):
    names = [f"t{i:02d}" for i in range(20)]
    first = load_or_create_split(tmp_path, names, test_fraction=0.25, val_fraction=0.15, seed=4)
    assert len(first.test) == 5 and len(first.val) == 3
    assert sorted(first.train + first.val + first.test) == names  # each name on exactly one side
    assert make_split(names, 0.25, 0.15, 4) == first
    assert make_split(list(reversed(names)), 0.25, 0.15, 4) == first  # order of discovery does not matter
    assert make_split(names, 0.25, 0.15, 5) != first
    saved = json.loads((tmp_path / "split.json").read_text())
    assert saved["seed"] == 4 and saved["test"] == first.test and saved["val"] == first.val
    again = load_or_create_split(tmp_path, names + ["new"], test_fraction=0.5, seed=9)  # file wins
    assert again == first
    with pytest.raises(HybridnavError, match="split.json"):
        load_or_create_split(tmp_path, names[1:])


def test_split_keeps_each_generated_world_on_one_side():
    names = [f"world{w:06d}_traj{j:03d}" for w in range(10) for j in range(4)]
    split = make_split(names, 0.2, 0.15, 0)
    worlds = {side: {n.split("_")[0] for n in getattr(split, side)} for side in ("train", "val", "test")}
    assert len(worlds["test"]) == 2 and len(split.test) == 8
    assert len(worlds["val"]) == 2 and len(split.val) == 8  # round(1.5): the cpu plan's 2 validation worlds
    assert worlds["test"].isdisjoint(worlds["train"]) and worlds["val"].isdisjoint(worlds["train"] | worlds["test"])


def test_split_sides_with_few_recordings():
    assert [len(x) for x in (make_split(["a", "b"]).train, make_split(["a", "b"]).val)] == [1, 0]  # test first
    three = make_split(["a", "b", "c"])
    assert (len(three.train), len(three.val), len(three.test)) == (1, 1, 1)


def test_split_file_from_before_validation_keeps_its_test_side(tmp_path):
    names = [f"world{w:06d}_traj000" for w in range(10)]
    old = {"seed": 3, "test_fraction": 0.2, "train": names[2:], "test": names[:2]}
    (tmp_path / "split.json").write_text(json.dumps(old))
    split = load_or_create_split(tmp_path, names)
    assert split.test == names[:2]  # earlier Table I rows stay comparable
    assert split.val and set(split.val) <= set(names[2:]) and sorted(split.train + split.val) == names[2:]
    assert json.loads((tmp_path / "split.json").read_text())["val"] == split.val  # written back, once
    assert load_or_create_split(tmp_path, names) == split
