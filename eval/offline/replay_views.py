"""What a replayed frame looks like: candidates through the recording's camera, top-down, and on a GBPM map.

One module draws both outputs, so the .rrd file and the PNG contact sheet show the same geometry: the rerun
writer logs the projected pixel strips, the contact sheet draws them with OpenCV.

Entities of the .rrd (one tree per replayed trajectory, `<trajectory>/…`, on the `frame` and
`recording_time` timelines; docs/data.md lists them with pictures):
- `camera/image`: the recorded frame; `camera/recorded`: the recorded future path projected into it;
  `camera/<model>/candidates` and `camera/<model>/chosen`: each model's candidates and the one its selector chose;
- `topdown/recorded`, `topdown/<model>/candidates`, `topdown/<model>/chosen`: the same in the robot frame seen
  from above, forward up and left to the left, in metres;
- `gbpm/map` (static), `gbpm/recorded`, `gbpm/<model>/candidates`, `gbpm/<model>/chosen`: with an overhead map
  and a GBPM, its probability map in pixels with the paths placed by the frame's GNSS fix and heading;
- scalars `metrics/<model>/ade_m`, `metrics/<model>/fde_m`, `metrics/<model>/best_ade_m` (against the recorded
  future) and `metrics/<model>/distance_steps` (the chosen candidate's temporal-distance prediction), with
  `metrics/goal_steps`, the goal's true distance in steps;
- `info` (static): the models, their checkpoints and the selector.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from hybridnav.bev.grid import project_to_pixels
from hybridnav.geometry import robot_to_world
from hybridnav.types import CameraModel, RasterMap

RECORDED_COLOUR = (255, 255, 255)
MODEL_COLOURS = ((230, 60, 60), (60, 160, 255), (255, 190, 0), (190, 80, 230), (0, 200, 140), (255, 120, 200))
MIN_DEPTH_M = 0.2  # points closer to the camera than this are not drawn (behind it, or at its lens)
TOPDOWN_M = 4.0  # the top-down panel spans ±TOPDOWN_M metres around the robot


def colour(index: int) -> tuple[int, int, int]:
    return MODEL_COLOURS[index % len(MODEL_COLOURS)]


def with_origin(path: np.ndarray) -> np.ndarray:
    """(H, ≥2) robot-frame waypoints → (H+1, 2) starting at the robot, as the stack's chosen path does."""
    return np.vstack([np.zeros((1, 2)), np.asarray(path, dtype=np.float64)[:, :2]])


def image_strip(camera: CameraModel, path: np.ndarray) -> np.ndarray:
    """A robot-frame ground path as (N, 2) image pixels (u, v), cut where it passes behind the camera."""
    xy = with_origin(path)
    uv, z = project_to_pixels(camera, np.column_stack([xy, np.zeros(len(xy))]))
    keep = np.isfinite(uv).all(axis=1) & (z > MIN_DEPTH_M)
    if not keep.any():
        return np.zeros((0, 2))
    first = int(np.argmax(keep))  # the robot itself stands below and behind the lens: start at the first visible
    rest = keep[first:]
    return uv[first : first + (len(rest) if rest.all() else int(np.argmin(rest)))]


def topdown_strip(path: np.ndarray) -> np.ndarray:
    """Robot-frame path → 2D view coordinates (right, down) in metres: forward up, left to the left."""
    xy = with_origin(path)
    return np.column_stack([-xy[:, 1], -xy[:, 0]])


def map_strip(prob: RasterMap, pose_on_map: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Robot-frame path → (N, 2) pixel (col, row) on a map, the robot at `pose_on_map` (x, y, yaw there)."""
    rc = prob.world_to_pixel(robot_to_world(with_origin(path), pose_on_map))
    return rc[:, ::-1]


@dataclass
class FrameView:
    """One replayed frame, every model's paths in the robot frame: what both outputs draw."""

    image: np.ndarray  # (H, W, 3) uint8 at the display size
    camera: CameraModel  # the recording's camera at the display size
    recorded: np.ndarray  # (F, 2) recorded future positions in the robot frame
    candidates: dict[str, np.ndarray]  # model → (K, H, 2)
    chosen: dict[str, int]
    title: str


def draw_frame(view: FrameView, models: list[str]) -> np.ndarray:
    """The camera frame with every model's candidates and the recorded path, and the top-down panel beside it."""
    cam = view.image.copy()
    h = cam.shape[0]
    top = np.full((h, h, 3), 40, np.uint8)
    scale = h / (2 * TOPDOWN_M)

    def lines(canvas: np.ndarray, strip: np.ndarray, rgb: tuple[int, int, int], width: int) -> None:
        if len(strip) >= 2:
            cv2.polylines(canvas, [np.round(strip).astype(np.int32)], False, rgb, width, cv2.LINE_AA)

    def panel(path: np.ndarray) -> np.ndarray:
        return np.asarray(topdown_strip(path) * scale + h / 2, dtype=np.float64)

    cv2.circle(top, (h // 2, h // 2), max(2, h // 60), (200, 200, 200), -1)
    for i, model in enumerate(models):
        for path in view.candidates[model]:
            lines(cam, image_strip(view.camera, path), colour(i), 1)
            lines(top, panel(path), colour(i), 1)
    for i, model in enumerate(models):  # the chosen ones above every model's candidates
        path = view.candidates[model][view.chosen[model]]
        lines(cam, image_strip(view.camera, path), colour(i), 3)
        lines(top, panel(path), colour(i), 3)
    lines(cam, image_strip(view.camera, view.recorded), RECORDED_COLOUR, 2)
    lines(top, panel(view.recorded), RECORDED_COLOUR, 2)
    tile = np.concatenate([cam, top], axis=1)
    cv2.putText(tile, view.title, (3, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def write_contact_sheet(path: Path, views: list[FrameView], models: list[str], columns: int = 3) -> None:
    """A PNG of a few frames for readers without a viewer, with a legend row naming each model's colour."""
    tiles = [draw_frame(v, models) for v in views]
    blank = np.zeros_like(tiles[0])
    tiles += [blank] * (-len(tiles) % columns)
    rows = [np.concatenate(tiles[i : i + columns], axis=1) for i in range(0, len(tiles), columns)]
    sheet = np.concatenate(rows, axis=0)
    legend = np.full((18, sheet.shape[1], 3), 20, np.uint8)
    x = 4
    for i, name in enumerate([*models, "recorded future"]):
        rgb = colour(i) if i < len(models) else RECORDED_COLOUR
        cv2.line(legend, (x, 9), (x + 16, 9), rgb, 2)
        cv2.putText(legend, name, (x + 20, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        x += 30 + 8 * len(name)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate([sheet, legend], axis=0), cv2.COLOR_RGB2BGR))


class ReplayLog:
    """The .rrd writer: one RecordingStream saved to a file, entities as the module docstring lists them."""

    def __init__(self, path: Path, info: str) -> None:
        import rerun as rr

        self.rr = rr
        path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream("hybridnav-replay")
        self.rec.save(str(path))
        self.rec.log("info", rr.TextDocument(info, media_type="text/markdown"), static=True)

    def gbpm_map(self, root: str, prob: RasterMap) -> None:
        data = np.clip(np.nan_to_num(np.asarray(prob.data, dtype=np.float32)), 0.0, 1.0)
        self.rec.log(f"{root}/gbpm/map", self.rr.Image((data * 255).astype(np.uint8)), static=True)

    def frame(
        self,
        root: str,
        index: int,
        time_s: float,
        view: FrameView,
        models: list[str],
        scalars: dict[str, float],
        selector: str,
        on_map: tuple[RasterMap, np.ndarray] | None = None,
    ) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time("frame", sequence=index)
        rec.set_time("recording_time", duration=time_s)
        rec.log(f"{root}/camera/image", rr.Image(view.image))
        strips: dict[str, Any] = {
            "camera": lambda p: image_strip(view.camera, p),
            "topdown": topdown_strip,
        }
        if on_map is not None:
            strips["gbpm"] = lambda p: map_strip(on_map[0], on_map[1], p)
        for space, strip in strips.items():
            rec.log(
                f"{root}/{space}/recorded",
                rr.LineStrips2D([strip(view.recorded)], colors=[RECORDED_COLOUR], radii=rr.Radius.ui_points(2.0)),
            )
            for i, model in enumerate(models):
                paths = view.candidates[model]
                rec.log(
                    f"{root}/{space}/{model}/candidates",
                    rr.LineStrips2D([strip(p) for p in paths], colors=[colour(i)], radii=rr.Radius.ui_points(1.0)),
                )
                chosen = [strip(paths[view.chosen[model]])]
                rec.log(
                    f"{root}/{space}/{model}/chosen",
                    rr.LineStrips2D(
                        chosen,
                        colors=[colour(i)],
                        radii=rr.Radius.ui_points(2.5),
                        labels=[f"{model}, chosen by {selector}"],
                    ),
                )
        for name, value in scalars.items():
            rec.log(f"{root}/metrics/{name}", rr.Scalars(float(value)))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
