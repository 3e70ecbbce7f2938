"""Action figures: each local model's waypoints, as it proposes them, against the recorded future. Table I's
actions table (hybridnav.eval.offline.actions) and the trainer's per-epoch validation (local_validation.py) share them.

Table I scores only the temporal-distance head, so a policy that predicts the average straight path whatever
the goal scores well there and fails in the closed loop (the shipped GNM, ViNT, ViKiNG and LBPM all did, with
sideways correlation ≈ 0: docs/pretrained.md). This scores the actions, on the same test recordings, through
the model's own `propose`, the path the navigation stack runs:

- samples: anchors on the test recordings with a goal image GOAL_MIN–GOAL_MAX frames ahead on the same
  recording (inside every model's action supervision), at most MAX_SAMPLES, the same for every model;
- ADE and FDE: mean and final displacement (m) of the first ACTION_HORIZON waypoints (1.25 s at 4 Hz) from the
  recorded ones, in the robot frame at the anchor;
- cosine: the cosine similarity of the predicted and recorded final displacement (visualnav logs the same per
  evaluation, `action_waypts_cos_sim`);
- sideways r: Pearson correlation of the predicted and recorded final sideways position, across samples; a
  model that ignores the goal and the view scores 0 whatever its ADE;
- for models that propose several candidates (LBPM's posterior samples, NoMaD's diffusion samples) the first
  candidate ("single") and the best of K by ADE ("best of K", an oracle choice: what the samples cover).

Two references every model is compared with, from the recorded past only: straight ahead at the current
speed, and the constant curvature of the last step (speed and turn rate held). A model whose single-sample ADE
does not beat the better reference is flagged in the table.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from hybridnav.data.samples import SampleIndex
from hybridnav.geometry import wrap_angle
from hybridnav.interfaces import LocalPlanner
from hybridnav.progress import progress
from hybridnav.seeding import seed_everything
from hybridnav.types import DecisionInput, Trajectory

ACTION_HORIZON = 5
GOAL_MIN, GOAL_MAX = 5, 9  # frames ahead; the samples' action supervision is 2 < d < 10 (GNM's, ViNT's)
MAX_SAMPLES = 400
CANDIDATES = 8
REFERENCES = ("straight ahead at the current speed", "constant curvature of the last step")


def action_samples(test: Sequence[Trajectory], context_size: int, seed: int) -> tuple[SampleIndex, np.ndarray]:
    """The scored samples: an index over the test recordings (no negatives) and its rows, every model the same."""
    index = SampleIndex(
        test,
        context_size=max(context_size, 1),
        min_distance=GOAL_MIN,
        max_distance=GOAL_MAX,
        horizon=ACTION_HORIZON,
        negative_prob=0.0,
        seed=seed,
    )
    rows = np.arange(len(index))
    if len(rows) > MAX_SAMPLES:
        rows = np.sort(np.random.default_rng(seed).choice(rows, MAX_SAMPLES, replace=False))
    return index, rows


def reference_paths(index: SampleIndex, rows: np.ndarray) -> dict[str, np.ndarray]:
    """(N, H, 2) robot-frame paths of the two references, from each anchor's last recorded step."""
    dt_steps = np.arange(1, ACTION_HORIZON + 1, dtype=np.float64)
    straight, arc = [], []
    for row in rows:
        traj, t = index.trajectories[index.traj_index[row]], int(index.time[row])
        step = float(np.linalg.norm(traj.positions[t] - traj.positions[t - 1]))  # metres per frame
        turn = float(wrap_angle(traj.yaw[t] - traj.yaw[t - 1]))  # radians per frame
        straight.append(np.stack([step * dt_steps, np.zeros(ACTION_HORIZON)], axis=1))
        if abs(turn) < 1e-6:
            arc.append(straight[-1])
            continue
        radius = step / turn
        heading = turn * dt_steps
        arc.append(np.stack([radius * np.sin(heading), radius * (1.0 - np.cos(heading))], axis=1))
    return {REFERENCES[0]: np.asarray(straight), REFERENCES[1]: np.asarray(arc)}


def _frame(image: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float().div_(255.0)


def proposed_paths(model: LocalPlanner, index: SampleIndex, rows: np.ndarray, seed: int, desc: str) -> np.ndarray:
    """(N, K, H, 2) the first ACTION_HORIZON waypoints of each candidate the model proposes toward the sample's
    goal image, with the model's own context; NaN where a model proposes fewer than K."""
    context = int(getattr(model, "context_size", 0))
    out = np.full((len(rows), CANDIDATES, ACTION_HORIZON, 2), np.nan)
    seed_everything(seed)
    for n, row in enumerate(progress(list(rows), desc=desc, unit="sample")):
        traj, t = index.trajectories[index.traj_index[row]], int(index.time[row])
        goal = index.trajectories[index.goal_traj[row]].images[index.goal_time[row]]
        decision = DecisionInput(
            current=_frame(traj.images[t]),
            context=torch.stack([_frame(traj.images[t - k]) for k in range(context, 0, -1)]) if context else None,
            goal=_frame(goal),
        )
        waypoints = np.asarray(model.propose(decision, CANDIDATES).waypoints, dtype=np.float64)
        if waypoints.shape[1] < ACTION_HORIZON:
            return np.full_like(out, np.nan)  # a horizon shorter than the scored one: not comparable
        out[n, : len(waypoints)] = waypoints[:CANDIDATES, :ACTION_HORIZON, :2]
    return out


def _pearson(pred: np.ndarray, label: np.ndarray) -> float:
    """Correlation across samples: 0 for a constant prediction (it carries no sideways information), NaN when
    the recorded futures do not vary (nothing to correlate with)."""
    if len(pred) < 3 or label.std() < 1e-9:
        return math.nan
    if pred.std() < 1e-9:
        return 0.0
    return float(np.corrcoef(pred, label)[0, 1])


def path_scores(pred: np.ndarray, label: np.ndarray) -> dict[str, float]:
    """ADE, FDE, cosine and sideways r of (N, H, 2) paths against (N, H, 2) recorded ones."""
    err = np.linalg.norm(pred - label, axis=-1)
    a, b = pred[:, -1], label[:, -1]
    norms = np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1)
    cos = np.where(norms > 1e-9, (a * b).sum(-1) / np.maximum(norms, 1e-9), 0.0)
    return {
        "ade": float(err.mean()),
        "fde": float(err[:, -1].mean()),
        "cos": float(cos.mean()),
        "sideways_r": _pearson(a[:, 1], b[:, 1]),
    }


def action_figures(paths: np.ndarray, label: np.ndarray) -> dict[str, Any]:
    """Single-candidate and best-of-K figures for one model's (N, K, H, 2) proposals."""
    k = int(np.isfinite(paths[0, :, 0, 0]).sum()) if len(paths) else 0
    if k == 0:
        return {"candidates": 0}
    out: dict[str, Any] = {"candidates": k, "single": path_scores(paths[:, 0], label)}
    if k > 1:
        ade = np.nanmean(np.linalg.norm(paths[:, :k] - label[:, None], axis=-1), axis=-1)  # (N, K)
        best = paths[np.arange(len(paths)), np.argmin(ade, axis=1)]
        out["best_of_k"] = path_scores(best, label)
    return out


def reference_figures(index: SampleIndex, rows: np.ndarray) -> dict[str, dict[str, float]]:
    label = index.waypoints[rows, :, :2].astype(np.float64)
    return {name: path_scores(path, label) for name, path in reference_paths(index, rows).items()}


def score_actions(model: LocalPlanner, index: SampleIndex, rows: np.ndarray, seed: int, name: str) -> dict[str, Any]:
    label = index.waypoints[rows, :, :2].astype(np.float64)
    figures = action_figures(proposed_paths(model, index, rows, seed, f"{name} actions"), label)
    return {**figures, "n_samples": int(len(rows))}


def beats_references(figures: dict[str, Any], references: dict[str, dict[str, float]]) -> bool:
    """Whether a model's single-candidate ADE is below every reference's."""
    single = figures.get("single")
    return single is not None and all(single["ade"] < r["ade"] for r in references.values())
