"""`hybridnav replay`: what each local model would do on a recording, frame by frame, without a robot.

Every frame of a recording (generated, RECON, visualnav, or an imported bag: the dataset readers of
hybridnav.data, the format detected) becomes one decision, built as the navigation stack builds it in closed loop
(hybridnav.nav.stack): the current frame and the model's context frames decoded at its input size, spaced
`context_spacing_s` apart, and a LocalScene with the recording's camera, depth when recorded, the odometry pose,
the velocity from it, and the goal in the robot frame. The goal is where the recording went: the recorded
position `goal_steps` frames ahead, and, with `goal_image`, that frame as the goal image (image-goal
navigation, which GNM needs). Each model proposes its candidates through its own `propose`, in the stack's
DecisionRuntime; the named selector chooses one from a SelectionContext with the recorded pose and goal, and the
GBPM probability map when one is given.

Per frame: the displacement error of the chosen candidate (ADE and FDE over the horizon the recording covers)
and of the best of K against the recorded future, and the chosen candidate's temporal-distance prediction
beside the goal's true distance in steps. Written: replay.rrd (entities in hybridnav.eval.offline.replay_views),
contact_sheet.png and replay.json (per-model means and the checkpoints' provenance).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from hybridnav.checkpoint import load_model
from hybridnav.data.formats import detect_format
from hybridnav.device import resolve_device
from hybridnav.errors import HybridnavError
from hybridnav.eval.offline.replay_views import FrameView, ReplayLog, write_contact_sheet
from hybridnav.eval.offline.temporal_distance import checked_local_models
from hybridnav.eval.provenance import provenance_line
from hybridnav.geometry import world_to_robot, wrap_angle
from hybridnav.interfaces import GlobalModel, LocalPlanner
from hybridnav.nav.config import StackConfig
from hybridnav.nav.frames import image_tensor
from hybridnav.nav.runtime import DecisionRuntime
from hybridnav.registry import create
from hybridnav.seeding import seed_everything
from hybridnav.train.local_data import read_trajectories
from hybridnav.types import RECORD_DT, Candidates, DecisionInput, LocalScene, RasterMap, SelectionContext, Trajectory

DISPLAY_SIZE = (256, 192)  # frames are read at this size for the views; each model gets its own input size
FUTURE_FRAMES = 16  # recorded future drawn beside the candidates


@dataclass(frozen=True)
class ReplaySettings:
    """How frames become decisions, and what is drawn."""

    selector: str = "heuristic"
    goal_steps: int = 8  # the goal: the recorded position (and frame) this many frames ahead
    goal_image: bool = True
    num_candidates: int = 8
    every: int = 1  # replay every N-th frame
    max_frames: int = 0  # stop after this many frames in all (0: every frame)
    sheet_frames: int = 6
    device: str = "cpu"
    seed: int = 0


def check_inputs(recordings: Sequence[str | Path], out_dir: str | Path) -> list[Path]:
    """Every recording readable as a dataset, and --out apart from all of them, before any model is loaded."""
    if not recordings:
        raise HybridnavError("replay: give at least one RECORDING (a dataset folder or a RECON .hdf5 file)")
    out = Path(out_dir).resolve()
    paths = []
    for rec in recordings:
        path = Path(rec)
        detect_format(path)  # a missing or unknown recording is refused here, in one line
        folder = path.resolve() if path.is_dir() else path.resolve().parent
        if out == folder or folder in out.parents:
            raise HybridnavError(
                f"--out {out_dir}: is or lies inside the recording folder {rec}; write the replay elsewhere"
            )
        paths.append(path)
    return paths


def _velocity(traj: Trajectory, t: int) -> np.ndarray:
    """(v, ω) from the recorded poses, as a robot's odometry reports it."""
    if t == 0:
        return np.zeros(2)
    step = traj.positions[t] - traj.positions[t - 1]
    heading = np.array([math.cos(traj.yaw[t]), math.sin(traj.yaw[t])])
    velocity = np.array([float(step @ heading), float(wrap_angle(traj.yaw[t] - traj.yaw[t - 1]))])
    velocity /= float(traj.dt)
    return velocity


class ModelReplay:
    """One loaded local model and the decisions it takes on recorded frames."""

    def __init__(self, label: str, planner: LocalPlanner, settings: ReplaySettings) -> None:
        self.label, self.planner, self.settings = label, planner, settings
        config = StackConfig(num_candidates=settings.num_candidates)
        self.runtime = DecisionRuntime(config, planner)
        self.size = planner.image_size
        self.context = int(planner.context_size)
        self.spacing_s = config.context_spacing_s

    def decision(self, traj: Trajectory, t: int, goal_t: int) -> DecisionInput:
        pose = np.array([*traj.positions[t], traj.yaw[t]])
        scene = LocalScene(
            traj.camera,
            world_to_robot(traj.positions[goal_t], pose),
            None if traj.depth is None else traj.depth[t],
            t * traj.dt,
            pose,
            _velocity(traj, t),
        )
        if self.size is None:
            return DecisionInput(scene=scene)
        spacing = max(1, round(self.spacing_s / traj.dt))
        ids = [max(0, t - k * spacing) for k in range(self.context, 0, -1)]  # the first frame stands in before it
        context = torch.stack([image_tensor(traj.images[i], self.size) for i in ids]) if ids else None
        goal = image_tensor(traj.images[goal_t], self.size) if self.settings.goal_image else None
        return DecisionInput(
            image_tensor(traj.images[t], self.size),
            context,
            goal,
            [(traj.name, i) for i in [*ids, t]],
            (traj.name, "goal", goal_t) if goal is not None else None,
            scene,
        )

    def propose(self, decision: DecisionInput) -> Candidates:
        with self.runtime.running():
            return self.planner.propose(decision, self.settings.num_candidates)


def path_errors(candidates: np.ndarray, chosen: int, recorded: np.ndarray) -> dict[str, float]:
    """ADE and FDE (m) of the chosen candidate and the best ADE of all, over the horizon both cover."""
    n = min(candidates.shape[1], len(recorded))
    if n == 0:
        return {"ade_m": math.nan, "fde_m": math.nan, "best_ade_m": math.nan}
    err = np.linalg.norm(candidates[:, :n, :2] - recorded[None, :n], axis=-1)
    return {"ade_m": float(err[chosen].mean()), "fde_m": float(err[chosen, -1]), "best_ade_m": float(err.mean(1).min())}


def _frames(trajectories: list[Trajectory], settings: ReplaySettings) -> list[tuple[int, int]]:
    """(trajectory, frame) pairs to replay: every `every`-th frame with at least one recorded step after it."""
    out = [(j, t) for j, traj in enumerate(trajectories) for t in range(0, len(traj) - 1, max(1, settings.every))]
    return out[: settings.max_frames] if settings.max_frames > 0 else out


def _root(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name) or "recording"


def replay(
    recordings: Sequence[str | Path],
    models: dict[str, list[Path]],
    out_dir: str | Path,
    settings: ReplaySettings | None = None,
    overhead: RasterMap | None = None,
    gbpm: GlobalModel | None = None,
) -> dict[str, Any]:
    """Replay every model over every recording; writes replay.rrd, contact_sheet.png and replay.json into
    out_dir and returns the summary. Inputs are all checked before the first frame is read."""
    settings = settings or ReplaySettings()
    paths = check_inputs(recordings, out_dir)
    if (overhead is None) != (gbpm is None):
        raise HybridnavError(
            "replay: an overhead map and a GBPM go together; pass both --overhead and --gbpm, or neither"
        )
    if overhead is not None and overhead.georef is None:
        raise HybridnavError(
            "--overhead: the map has no georeference (its JSON sidecar's georef), so frames cannot be placed on it "
            "by their GNSS fixes; write georef into the sidecar"
        )
    selector = create("selector", settings.selector)
    labels, provs = checked_local_models(models, "replay")
    device = resolve_device(settings.device)
    replays = []
    for row, (_, path) in labels.items():
        model = load_model(path, device)  # in eval mode; checked_local_models: a learned local model
        planner = cast(LocalPlanner, model)
        replays.append(ModelReplay(row, planner, settings))
    names = [r.label for r in replays]
    prob = gbpm.predict(overhead) if gbpm is not None and overhead is not None else None

    def read(size: tuple[int, int]) -> list[Trajectory]:
        return [t for p in paths for t in read_trajectories(p, None, *size)]

    trajectories = read(DISPLAY_SIZE)
    # Each model reads the frames decoded at its own input size, as `eval offline` does, not the views' frames
    # resized again; a planner without images plans from the views' depth and camera.
    by_size = {DISPLAY_SIZE: trajectories}
    for r in replays:
        if r.size is not None and r.size not in by_size:
            by_size[r.size] = read(r.size)
    frames = _frames(trajectories, settings)
    if not frames:
        raise HybridnavError("replay: the recordings hold no trajectory of two frames or more; record longer ones")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    info = "\n".join([f"selector: {settings.selector}", *(f"- {r}: {provenance_line(provs[r])}" for r in names)])
    log = ReplayLog(out / "replay.rrd", info)
    if prob is not None:
        for root in {_root(t.name) for t in trajectories}:
            log.gbpm_map(root, prob)
    sheet_at = set(np.linspace(0, len(frames) - 1, min(settings.sheet_frames, len(frames))).round().astype(int))
    sheet: list[FrameView] = []
    sums: dict[str, list[dict[str, float]]] = {n: [] for n in names}
    seed_everything(settings.seed)
    start = time.perf_counter()
    for index, (j, t) in enumerate(frames):
        traj = trajectories[j]
        goal_t = min(t + settings.goal_steps, len(traj) - 1)
        pose = np.array([*traj.positions[t], traj.yaw[t]])
        horizon = slice(t + 1, min(t + 1 + FUTURE_FRAMES, len(traj)))
        recorded = world_to_robot(traj.positions[horizon], pose)
        context = SelectionContext(pose, traj.positions[goal_t].copy(), prob, None)
        view = FrameView(traj.images[t], traj.camera, recorded, {}, {}, f"{traj.name} frame {t}")
        scalars = {"goal_steps": float(goal_t - t)}
        spacing = max(1, round(RECORD_DT / traj.dt))  # waypoints are RECORD_DT apart, as the models learnt them
        for r in replays:
            candidates = r.propose(r.decision(by_size[r.size or DISPLAY_SIZE][j], t, goal_t))
            chosen = int(selector.select(candidates, context))
            if not 0 <= chosen < len(candidates):
                raise HybridnavError(
                    f"selector {settings.selector} returned index {chosen} for {len(candidates)} candidates"
                )
            paths_k = np.asarray(candidates.waypoints, dtype=np.float64)[..., :2]
            view.candidates[r.label], view.chosen[r.label] = paths_k, chosen
            figures = path_errors(paths_k, chosen, recorded[spacing - 1 :: spacing])
            figures["distance_steps"] = float(np.asarray(candidates.distance, dtype=np.float64)[chosen])
            sums[r.label].append(figures)
            scalars.update({f"{r.label}/{k}": v for k, v in figures.items()})
        on_map = None
        if prob is not None and prob.georef is not None:
            on_map = (prob, np.array([*prob.georef.to_enu(traj.gnss[t]), traj.yaw[t]]))
        log.frame(_root(traj.name), index, t * traj.dt, view, names, scalars, settings.selector, on_map)
        if index in sheet_at:
            sheet.append(view)
    seconds = time.perf_counter() - start
    log.close()
    write_contact_sheet(out / "contact_sheet.png", sheet, names)
    summary = {
        "frames": len(frames),
        "seconds": seconds,
        "recordings": [str(p) for p in paths],
        "trajectories": [t.name for t in trajectories],
        "selector": settings.selector,
        "goal_steps": settings.goal_steps,
        "goal_image": settings.goal_image,
        "models": {
            n: {
                **{k: float(np.nanmean([f[k] for f in sums[n]])) for k in ("ade_m", "fde_m", "best_ade_m")},
                "distance_steps_mean": float(np.mean([f["distance_steps"] for f in sums[n]])),
                "provenance": provs[n].to_dict(),
            }
            for n in names
        },
    }
    (out / "replay.json").write_text(json.dumps(summary, indent=2, default=str), encoding="utf-8")
    return summary


def replay_command(
    recordings: Sequence[str | Path],
    models: Sequence[str],
    out_dir: str | Path,
    settings: ReplaySettings,
    overhead: str | Path | None = None,
    gbpm: str | Path | None = None,
) -> dict[str, Any]:
    """`hybridnav replay`: replay() on NAME=CKPT specs, with the GBPM view from an overhead image and a GBPM
    checkpoint when both are given, printing what each model did; returns the summary."""
    from hybridnav.data.raster_io import load_overhead
    from hybridnav.eval.offline.temporal_distance import parse_models
    from hybridnav.models.gbpm import GBPMGlobalModel
    from hybridnav.outputs import check_output_dir

    check_output_dir(out_dir)
    image = None if overhead is None else load_overhead(Path(overhead), None, None, None)
    model = None if gbpm is None else GBPMGlobalModel(checkpoint=gbpm, device=settings.device)
    summary = replay(recordings, parse_models(models), out_dir, settings, image, model)
    out = Path(out_dir)
    print(f"{summary['frames']} frames replayed in {summary['seconds']:.1f} s (selector {summary['selector']})")
    for label, row in summary["models"].items():
        print(
            f"  {label}: ADE {row['ade_m']:.2f} m, FDE {row['fde_m']:.2f} m, best of K ADE {row['best_ade_m']:.2f} m "
            "against the recorded future"
        )
    print(
        f"wrote {out / 'replay.rrd'} (open with `rerun {out / 'replay.rrd'}`), {out / 'contact_sheet.png'}, "
        f"{out / 'replay.json'}"
    )
    return summary
