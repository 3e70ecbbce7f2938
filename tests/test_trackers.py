"""Trackers in closed loop with an exact-ish unicycle simulation (10 Euler substeps per tick)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybridnav.control.mpc import MPCTracker
from hybridnav.control.paths import project
from hybridnav.control.pd import PDTracker
from hybridnav.control.pure_pursuit import PurePursuitTracker
from hybridnav.errors import HybridnavError
from hybridnav.interfaces import Tracker
from hybridnav.registry import create
from hybridnav.schema import check_params

LINE = np.column_stack([np.linspace(0.0, 40.0, 81), np.zeros(81)])
_T = np.linspace(-math.pi / 2, math.pi, 120)
ARC = np.column_stack([3.0 * np.cos(_T), 3.0 + 3.0 * np.sin(_T)])  # radius 3 m, 270°, starts at origin heading east


def drive(tracker: Tracker, path: np.ndarray, pose, steps: int, dt: float = 0.1, velocity=(0.0, 0.0)):
    """Run the loop; returns commands (T, 2), cross-track errors (T,) and the final pose."""
    pose = np.asarray(pose, dtype=np.float64)
    vel = np.asarray(velocity, dtype=np.float64)
    cmds, errs = [], []
    for _ in range(steps):
        c = tracker.command(pose, vel, path)
        cmds.append((c.v, c.omega))
        for _ in range(10):
            pose = pose + dt / 10 * np.array([c.v * math.cos(pose[2]), c.v * math.sin(pose[2]), c.omega])
        vel = np.array([c.v, c.omega])
        errs.append(project(path, pose)[1])
    return np.array(cmds), np.array(errs), pose


def assert_bounds(cmds: np.ndarray, tr: MPCTracker, start=(0.0, 0.0)) -> None:
    s = tr.spec
    tol = 1e-9
    assert (cmds[:, 0] >= s.v_min - tol).all() and (cmds[:, 0] <= s.v_max + tol).all()
    assert (np.abs(cmds[:, 1]) <= s.omega_max + tol).all()
    steps = np.abs(np.diff(np.vstack([start, cmds]), axis=0))
    assert (steps[:, 0] <= s.dv_max + tol).all() and (steps[:, 1] <= s.domega_max + tol).all()


@pytest.fixture(scope="module")
def mpc() -> MPCTracker:
    return MPCTracker()


def test_mpc_tracks_a_straight_line(mpc):
    mpc.reset()
    cmds, errs, pose = drive(mpc, LINE, (0.0, 0.6, 0.3), steps=100)
    assert errs[40:].max() < 0.03
    assert pose[0] > 7.0  # it made progress at about the reference speed
    assert abs(np.mean(cmds[60:, 0]) - 1.0) < 0.1
    assert_bounds(cmds, mpc)
    assert mpc.last_status == "solved"


def test_mpc_tracks_a_circle_arc(mpc):
    mpc.reset()
    cmds, errs, pose = drive(mpc, ARC, (0.0, 0.0, 0.0), steps=100)
    assert errs.max() < 0.05
    assert abs(np.mean(cmds[30:, 1]) - 1.0 / 3.0) < 0.05  # ω = v/R on the arc
    assert_bounds(cmds, mpc)


def test_mpc_respects_tight_bounds_while_tracking_a_zigzag():
    tr = MPCTracker(v_max=0.8, omega_max=0.6, accel_max=0.5, angular_accel_max=1.0, v_ref=0.8)
    zigzag = np.array([[0, 0], [2, 2], [4, -2], [6, 2], [8, -2], [10, 2.0]])
    cmds, _, _ = drive(tr, zigzag, (0.0, 0.0, 0.0), steps=150)
    assert_bounds(cmds, tr)
    assert np.abs(cmds[:, 1]).max() > 0.5  # the bounds were active, not trivially satisfied


def test_mpc_survives_a_velocity_outside_its_bounds(mpc):
    mpc.reset()
    cmds, errs, _ = drive(mpc, LINE, (0.0, 0.0, 0.0), steps=60, velocity=(3.0, -4.0))
    # Right after reset the rate bounds are measured from the measurement clipped into the box.
    assert_bounds(cmds, mpc, start=(mpc.spec.v_max, -mpc.spec.omega_max))
    assert errs[-10:].max() < 0.1


@pytest.mark.parametrize("pose", [(5.0, 0.0, math.pi), (3.0, -8.0, -math.pi / 2)])
def test_mpc_survives_facing_backwards_or_far_off_the_path(mpc, pose):
    mpc.reset()
    cmds, errs, final = drive(mpc, LINE, pose, steps=200)
    assert_bounds(cmds, mpc)
    assert errs[-20:].max() < 0.1
    assert abs(math.remainder(final[2], 2 * math.pi)) < 0.1  # ended up heading along the line


def test_mpc_stops_at_the_end_of_the_path(mpc):
    mpc.reset()
    short = np.array([[0.0, 0.0], [3.0, 0.0]])
    cmds, _, pose = drive(mpc, short, (0.0, 0.0, 0.0), steps=80)
    assert abs(pose[0] - 3.0) < 0.2 and abs(cmds[-1, 0]) < 0.05


def test_pure_pursuit_follows_a_line_and_slows_on_curves():
    pp = PurePursuitTracker()
    cmds, errs, pose = drive(pp, LINE, (0.0, 0.5, 0.0), steps=150)
    assert errs[-50:].max() < 0.05 and pose[0] > 10.0
    tight = np.column_stack([1.0 * np.cos(_T), 1.0 + 1.0 * np.sin(_T)])
    cmds_tight, errs_tight, _ = drive(pp, tight, (0.0, 0.0, 0.0), steps=40)
    assert cmds_tight[10:, 0].max() < 0.8 < cmds[-1, 0]  # √(a_lat·R) = 0.71 m/s on a 1 m radius
    assert errs_tight.max() < 0.3
    assert pp.command(np.zeros(3), np.zeros(2), np.array([[np.nan, 0.0]])).v == 0.0


def test_pd_follows_a_line_and_matches_gnm_formula():
    pd = PDTracker(dt=0.25, v_max=1.0, omega_max=1.0)
    # GNM's law on the candidate's waypoint index 2, 0-based as navigate.py's --waypoint: the path starts at the
    # robot, so that is vertex 3 (robot frame = world frame here).
    path = np.array([[0.0, 0.0], [0.05, 0.0], [0.1, 0.01], [0.2, 0.05], [0.3, 0.1]])
    c = pd.command(np.zeros(3), np.zeros(2), path)
    assert c.v == pytest.approx(0.2 / 0.25) and c.omega == pytest.approx(math.atan(0.05 / 0.2) / 0.25)
    clipped = pd.command(np.zeros(3), np.zeros(2), 10 * path)
    assert clipped.v == 1.0 and clipped.omega == pytest.approx(math.atan(0.25) / 0.25)
    # The default limits are the training driver's (1.2 m/s, 1.2 rad/s), not the robot's 1.5 m/s.
    fast = PDTracker().command(np.zeros(3), np.zeros(2), 10 * path)
    assert fast.v == pytest.approx(1.2) and fast.omega == pytest.approx(1.0, abs=0.2)
    # Closed loop on a line of waypoints 0.25 m apart (the target is 3 vertices past the nearest).
    cmds, errs, pose = drive(
        PDTracker(dt=0.25), np.column_stack([np.arange(0, 40, 0.25), np.zeros(160)]), (0.0, 0.3, 0.2), steps=120
    )
    assert errs[-40:].max() < 0.05 and pose[0] > 5.0
    assert pd.command(np.zeros(3), np.zeros(2), np.zeros((0, 2))).v == 0.0


def test_trackers_are_registered_and_bad_parameters_fail_clearly():
    for name in ("mpc", "pure-pursuit", "pd"):
        tr = create("tracker", name)
        c = tr.command(np.zeros(3), np.zeros(2), LINE)
        assert math.isfinite(c.v) and math.isfinite(c.omega)
    check_params(MPCTracker, {"horizon": 20, "solver": "fatrop", "v_max": 1}, "exp.toml[tracker]")
    with pytest.raises(HybridnavError, match="'horizon' must be int"):
        check_params(MPCTracker, {"horizon": "20"}, "exp.toml[tracker]")
    with pytest.raises(HybridnavError, match="'horizon'"):
        MPCTracker(horizon=1)
    with pytest.raises(HybridnavError, match="'solver'"):
        MPCTracker(solver="acados")


def test_mpc_keeps_its_bounds_when_the_path_jumps_every_decision(mpc):
    # The agent swaps the candidate path at 4 Hz; the rate bounds must hold across swaps too.
    mpc.reset()
    pose, vel, cmds = np.zeros(3), np.zeros(2), []
    for tick in range(60):
        side = 1.0 if (tick // 3) % 2 == 0 else -1.0
        path = pose[:2] + np.array([[0.5, 0.3 * side], [1.0, 0.8 * side], [1.5, 1.5 * side]])
        c = mpc.command(pose, vel, path)
        assert mpc.last_status == "solved"
        cmds.append((c.v, c.omega))
        vel = np.array([c.v, c.omega])
        pose = pose + 0.1 * np.array([c.v * math.cos(pose[2]), c.v * math.sin(pose[2]), c.omega])
    assert_bounds(np.array(cmds), mpc)


def test_pd_and_pure_pursuit_turn_on_the_spot_towards_a_target_behind():
    behind = np.array([[-1.0, 0.5], [-2.0, 1.0], [-3.0, 1.5], [-4.0, 2.0], [-5.0, 2.5]])
    pd = PDTracker(dt=0.25, omega_max=1.0).command(np.zeros(3), np.zeros(2), behind)
    pp = PurePursuitTracker(omega_max=1.0).command(np.zeros(3), np.zeros(2), behind)
    assert pd.v == 0.0 and pd.omega == 1.0  # left, towards +y
    assert pp.v == 0.0 and pp.omega == 1.0
    done = PDTracker().command(np.array([5.0, 0.0, 0.0]), np.zeros(2), np.array([[0.0, 0.0], [4.0, 0.0]]))
    assert done.v == 0.0 and done.omega == 0.0  # past the end of the path: stop
