"""The Gymnasium environment: it passes Gymnasium's own checker, and drives the harness's episodes.

The harness's own agent drives an episode through the worker entry point (run_task) while its commands are
recorded at the world; the same commands sent through the environment from reset(seed=the harness's seed) must
give the same true trajectory, the same outcome and the same drive metrics.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import hybridnav.gym  # noqa: E402, F401  (registers the environments)
from hybridnav.errors import HybridnavError  # noqa: E402
from hybridnav.eval.closed_loop.episode import downsample, run_task  # noqa: E402
from hybridnav.eval.closed_loop.experiment import parse_experiment  # noqa: E402
from hybridnav.eval.closed_loop.gym_env import NavigationEnv  # noqa: E402
from hybridnav.eval.closed_loop.metrics import FAILURES  # noqa: E402
from hybridnav.sim.world import MujocoOutdoorWorld  # noqa: E402

WORLD = {"size_m": 40}


def _make(terrain: str = "flat", **kwargs):
    env_id = "hybridnav/FlatOutdoor-v0" if terrain == "flat" else "hybridnav/RoughOutdoor-v0"
    return gymnasium.make(env_id, world=WORLD, **kwargs)


@pytest.mark.parametrize("terrain", ["flat", "rough"])
def test_check_env_passes(terrain: str):
    env = _make(terrain, privileged=True, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # advice only (unbounded Boxes, an unnormalised action space)
        check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=1)
    assert set(obs) == {"rgb", "depth", "odometry", "gnss", "goal", "privileged_cost_patch"}
    image = env.render()
    assert image.ndim == 3 and image.dtype == np.uint8 and image.shape[2] == 3
    env.close()


def test_privileged_patch_is_off_by_default_and_reads_the_true_cost():
    env = _make()
    obs, _ = env.reset(seed=2)
    assert "privileged_cost_patch" not in obs and "privileged_cost_patch" not in env.observation_space.spaces
    inner = _make(privileged=True).unwrapped
    obs, info = inner.reset(seed=2)
    grid = inner.world.cost_grid()
    patch = obs["privileged_cost_patch"]
    centre = patch[patch.shape[0] // 2 - 1 : patch.shape[0] // 2 + 1, patch.shape[1] // 2 - 1 : patch.shape[1] // 2 + 1]
    assert np.isclose(centre, grid.sample(info["true_pose"][None, :2])[0], atol=1e-6).any()
    ahead = info["true_pose"][:2] + 5.0 * np.array([math.cos(info["true_pose"][2]), math.sin(info["true_pose"][2])])
    row = patch.shape[0] // 2 - int(round(5.0 / grid.resolution))
    assert np.isclose(
        patch[row - 1 : row + 1, patch.shape[1] // 2 - 1 : patch.shape[1] // 2 + 1], grid.sample(ahead[None])[0]
    ).any()


def _experiment(terrain: str):
    doc = {
        "experiment": {"name": "gym-equivalence", "seeds": [3], "reference_planner": "grid-astar"},
        "world": {"name": "mujoco-outdoor", **WORLD, "terrain": terrain},
        "agents": [{"name": "dwa", "local_model": "dwa", "selector": "fusion", "tracker": "pure-pursuit"}],
        "scenarios": [{"name": "easy", "difficulty": "easy", "time_limit_s": 20.0, "stop_on_collision": True}],
    }
    return parse_experiment(doc, Path("gym-equivalence.toml"))


@pytest.mark.parametrize("terrain", ["flat", "rough"])
def test_same_seed_and_commands_give_the_harness_episode(terrain: str, monkeypatch: pytest.MonkeyPatch):
    commands = []
    step = MujocoOutdoorWorld.step

    def recording_step(self, command, render=True):
        commands.append(command)
        return step(self, command, render)

    monkeypatch.setattr(MujocoOutdoorWorld, "step", recording_step)
    (task,) = _experiment(terrain).tasks()
    result = run_task(task)
    monkeypatch.setattr(MujocoOutdoorWorld, "step", step)
    assert result["status"] == "ok", result.get("error")
    assert len(commands) > 20

    env = _make(terrain, difficulty="easy", scenario={"time_limit_s": 20.0}).unwrapped
    obs, info = env.reset(seed=task.seed)
    np.testing.assert_allclose(info["start"], result["start"], atol=1e-3)
    np.testing.assert_allclose(info["goals"], result["goals"], atol=1e-3)
    poses, ended = [np.r_[info["time"], info["true_pose"]]], None
    for n, command in enumerate(commands):
        obs, reward, terminated, truncated, info = env.step(np.array([command.v, command.omega]))
        poses.append(np.r_[info["time"], info["true_pose"]])
        if terminated or truncated:
            ended = n
            break
    assert ended == len(commands) - 1  # the episode ends at the step the harness's ended
    np.testing.assert_allclose(downsample(np.asarray(poses)), result["trajectory"], atol=1e-9)
    want = result["metrics"]
    assert info["failure"] == want["failure"] and info["success"] == want["success"]
    for key, value in info["metrics"].items():
        if not key.endswith(("_ms_mean", "_ms_median")):
            assert value == pytest.approx(want[key], nan_ok=True), key


def test_bad_arguments_are_one_line_errors():
    with pytest.raises(HybridnavError, match="rgb_array"):
        NavigationEnv(terrain="flat", world=WORLD, render_mode="depth_array")
    with pytest.raises(HybridnavError, match="difficulty"):
        _make(difficulty="extreme")
    env = _make()
    with pytest.raises(HybridnavError, match="reset"):
        env.unwrapped.step(np.zeros(2))
    with pytest.raises(HybridnavError, match="options"):
        env.reset(seed=0, options={"start": (0, 0, 0)})


EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "gymnasium"


def test_the_docs_example_runs_through_gymnasium_and_eval_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """docs/gymnasium.md: the scripted policy through the environment, then as a plugin scored by the harness."""
    from hybridnav.eval.closed_loop.store import ResultStore
    from hybridnav.eval.closed_loop.sweep import run_sweep

    monkeypatch.syspath_prepend(str(EXAMPLE))
    from run_policy import run

    outcomes = run(episodes=2)
    assert [o["seed"] for o in outcomes] == [0, 1] and all(o["failure"] in FAILURES for o in outcomes)
    summary = run_sweep(EXAMPLE / "goal_seeker.toml", tmp_path / "store", workers=0)
    assert summary["failed"] == 0, summary["failures"]
    rows = ResultStore(tmp_path / "store").rows()
    assert len(rows) == 4 and all(r.metrics["failure"] in FAILURES for r in rows)
