"""Step rate through the Gymnasium environment against the harness's own episode loop, side by side.

Both drive the same world object through the same episodes with the same scripted commands (a slow weave,
drawn once from a fixed seed), rendering the camera at every step (the environment's observation holds it),
and end episodes by the same rules (EpisodeOutcome), starting the next episode when one ends. The harness side
is run_episode's per-step work without a navigation stack: world.step, the true trajectory row, the outcome
update. The environment side is env.step: the same plus building the observation dict, the GNSS goal estimate
and the reward. Runs alternate (harness, env, harness, env, …) so load on the shared CPU hits both alike, and the
ratio of their medians is printed, per wall-clock second and per CPU second of this process (less moved by other
work on a shared CPU).

    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/bench_gym.py --steps 600 --repeats 3 [--terrain flat]
"""

from __future__ import annotations

import argparse
import os
import time

from hybridnav.gl import choose_gl_backend

choose_gl_backend()

import numpy as np  # noqa: E402

import hybridnav.gym  # noqa: E402, F401
from hybridnav.eval.closed_loop.gym_env import NavigationEnv  # noqa: E402
from hybridnav.eval.closed_loop.outcome import EpisodeOutcome  # noqa: E402
from hybridnav.eval.closed_loop.scenarios import derive_seed, sample_episode  # noqa: E402
from hybridnav.types import Command  # noqa: E402


def script(steps: int, limits: np.ndarray) -> np.ndarray:
    """(steps, 2) commands: forward at 60 % of top speed, turning rate a smooth random weave."""
    rng = np.random.default_rng(0)
    omega = np.convolve(rng.normal(0.0, 1.0, steps + 20), np.ones(20) / 20, mode="valid")[:steps]
    return np.column_stack([np.full(steps, 0.6 * limits[0]), np.clip(omega, -1, 1) * 0.5 * limits[1]])


def harness_loop(env: NavigationEnv, commands: np.ndarray) -> tuple[float, float]:
    """Steps per wall second and per CPU second of the harness's per-step work, episodes 0, 1, … in turn."""
    world, scenario, episode = env.world, env.scenario, 0
    start, cpu = time.perf_counter(), time.process_time()
    done = True
    for v, omega in commands:
        if done:
            plan = sample_episode(scenario, world, env.space, episode)
            _, info = world.reset(
                seed=derive_seed("world", scenario.sampling_key(), episode),
                options={"start": tuple(float(x) for x in plan.start)},
            )
            outcome, rows, steps, episode = EpisodeOutcome(plan, scenario), [], 0, episode + 1
            limit = outcome.max_steps(float(world.dt))
        _, info = world.step(Command(float(v), float(omega)), render=True)
        pose = np.asarray(info["true_pose"], dtype=np.float64)
        rows.append((float(info["time"]), *pose))
        steps += 1
        done = outcome.update(pose, info) or steps >= limit
    return len(commands) / (time.perf_counter() - start), len(commands) / (time.process_time() - cpu)


def env_loop(env: NavigationEnv, commands: np.ndarray) -> tuple[float, float]:
    episode = 0
    start, cpu = time.perf_counter(), time.process_time()
    done = True
    for action in commands.astype(np.float32):
        if done:
            env.reset(seed=episode)
            episode += 1
        _, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    return len(commands) / (time.perf_counter() - start), len(commands) / (time.process_time() - cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600, help="world steps per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each, alternating")
    parser.add_argument("--terrain", choices=["rough", "flat"], default="rough")
    parser.add_argument("--size", type=float, default=60.0, help="world size in metres")
    args = parser.parse_args()
    env = NavigationEnv(terrain=args.terrain, difficulty="medium", world={"size_m": args.size})
    commands = script(args.steps, env.action_space.high.astype(np.float64))
    env_loop(env, commands[:50])  # warm up: GL context, first renders
    harness, gym = [], []
    for _ in range(args.repeats):
        harness.append(harness_loop(env, commands))
        gym.append(env_loop(env, commands))
    env.close()
    print(
        f"\n{args.steps} steps × {args.repeats} runs each, {args.terrain} world {args.size:g} m, "
        f"{env.world.camera.width}×{env.world.camera.height} camera rendered every step, {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    for k, clock in enumerate(("wall", "CPU")):
        h, g = float(np.median([r[k] for r in harness])), float(np.median([r[k] for r in gym]))
        runs = {label: ", ".join(f"{r[k]:.1f}" for r in rows) for label, rows in (("h", harness), ("g", gym))}
        print(f"per {clock} second: harness loop {h:6.1f} steps/s (runs {runs['h']})")
        print(f"per {clock} second: gymnasium    {g:6.1f} steps/s (runs {runs['g']})")
        print(f"per {clock} second: gymnasium / harness step rate {g / h:.3f}")


if __name__ == "__main__":
    main()
