"""`hybridnav data inspect`: what a dataset holds and what is wrong with it, before training on it."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridnav.data.formats import detect_format, open_dataset
from hybridnav.data.recon import ReconDataset, read_recon
from hybridnav.data.samples import SampleIndex, frames_needed
from hybridnav.data.segments import valid_latlon
from hybridnav.data.split import SPLIT_FILE, read_split, split_group
from hybridnav.errors import HybridnavError
from hybridnav.geometry import rigid_transform_problem


@dataclass
class Summary:
    path: str
    format: str
    trajectories: int = 0
    frames: int = 0
    duration_s: float = 0.0
    image_size: tuple[int, int] = (0, 0)
    source_frames: int = 0
    gnss_valid: int | None = None
    collisions: int | None = None
    with_depth: int = 0
    samples: int = 0
    split: str = ""
    problems: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        gnss = (
            "n/a (format has none)"
            if self.gnss_valid is None
            else f"{self.gnss_valid}/{self.source_frames} valid "
            f"({100 * self.gnss_valid / max(1, self.source_frames):.1f}%)"
        )
        out = [
            f"dataset      {self.path} ({self.format})",
            f"trajectories {self.trajectories} usable, {self.with_depth} with depth",
            f"frames       {self.frames} usable of {self.source_frames} stored",
            f"duration     {self.duration_s:.1f} s ({self.duration_s / 60:.1f} min)",
            f"image size   {self.image_size[0]}x{self.image_size[1]} (model input, resized on load)",
            f"gnss         {gnss}",
            f"collisions   {'n/a' if self.collisions is None else self.collisions} frames",
            f"samples      {self.samples} (context 5, distance 0..20, horizon 5)",
            f"split        {self.split}",
            f"problems     {len(self.problems)}",
        ]
        return out + [f"  - {p}" for p in self.problems]


class _Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def _split_line(path: str | Path) -> str:
    """What split.json says, by side (recordings, and generated worlds where the names carry them)."""
    folder = Path(path) if Path(path).is_dir() else Path(path).parent
    split = read_split(folder)
    if split is None:
        return (
            "none yet: `hybridnav train` writes split.json; it needs recordings from three worlds or more "
            "(train, validation, test)"
        )
    sides = []
    for name, members in (("train", split.train), ("val", split.val), ("test", split.test)):
        worlds = {split_group(m) for m in members}
        sides.append(f"{len(members)} {name}" + (f" ({len(worlds)} worlds)" if len(worlds) != len(members) else ""))
    return f"{' / '.join(sides)} recordings ({folder / SPLIT_FILE})"


def summarize(path: str | Path, image_width: int = 128, image_height: int = 96) -> Summary:
    """Load everything as training would, collecting each warning as a listed problem."""
    fmt = detect_format(path)
    s = Summary(str(path), fmt)
    collect = _Collect()
    logger = logging.getLogger("hybridnav.data")
    logger.addHandler(collect)
    propagate, logger.propagate = logger.propagate, False  # list problems once, not also on stderr
    try:
        dataset = open_dataset(path, image_width, image_height)
        trajs = []
        try:
            trajs = list(dataset.trajectories())
        except HybridnavError as exc:
            s.problems.append(str(exc))
        if isinstance(dataset, ReconDataset):
            s.gnss_valid, s.collisions = 0, 0
            for file in dataset.files:
                try:
                    rec = read_recon(file)
                except HybridnavError:
                    continue  # already listed by the loader
                s.source_frames += len(rec)
                s.gnss_valid += int(valid_latlon(rec.latlong).sum())
                s.collisions += 0 if rec.collision is None else int(np.sum(rec.collision))
                pose = None if rec.camera is None else rigid_transform_problem(rec.camera.cam_to_robot)
                if pose:
                    s.problems.append(
                        f"{file}: its camera's cam_to_robot is not a rigid transform ({pose}); the BEV lift would put "
                        "every pixel in the wrong place: import it again with the camera's true pose"
                    )
        else:
            s.source_frames = sum(len(t) for t in trajs)
        s.trajectories = len(trajs)
        s.frames = sum(len(t) for t in trajs)
        s.duration_s = float(sum(len(t) * t.dt for t in trajs))
        s.with_depth = sum(t.depth is not None for t in trajs)
        s.image_size = (image_width, image_height)
        if trajs:
            index = SampleIndex(trajs)
            s.samples = len(index)
            need = frames_needed(index.context_size, index.horizon)
            s.problems += [
                f"{t.name}: {len(t)} frames, a sample needs {need} (context {index.context_size}, current, "
                f"horizon {index.horizon}); it gives no samples and training skips it"
                for t in trajs
                if len(t) < need
            ]
        if s.samples == 0:
            s.problems.append("no training samples: record longer trajectories")
        s.split = _split_line(path)
    finally:
        logger.removeHandler(collect)
        logger.propagate = propagate
    s.problems = collect.messages + s.problems
    return s
