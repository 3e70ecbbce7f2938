"""The goal seeker through Gymnasium on the episodes `goal_seeker.toml` scores: `python run_policy.py`."""

from __future__ import annotations

import gymnasium
from goal_seeker import goal_seeker

import hybridnav.gym  # noqa: F401  (registers hybridnav/RoughOutdoor-v0 and hybridnav/FlatOutdoor-v0)


def run(episodes: int = 4) -> list[dict]:
    env = gymnasium.make(
        "hybridnav/RoughOutdoor-v0", difficulty="easy", world={"size_m": 60}, scenario={"time_limit_s": 30}
    )
    outcomes = []
    for seed in range(episodes):  # seed k is the harness's episode k: the same start and goal
        obs, info = env.reset(seed=seed)
        terminated = truncated = False
        while not (terminated or truncated):
            obs, reward, terminated, truncated, info = env.step(goal_seeker(obs["goal"]))
        metrics = info["metrics"]
        outcomes.append({"seed": seed, **metrics})
        print(f"seed {seed}: {metrics['failure']:9s} SPL {metrics['spl']:.2f}, {metrics['episode_time_s']:.1f} s")
    env.close()
    return outcomes


if __name__ == "__main__":
    run()
