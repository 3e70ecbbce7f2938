"""Topics at their own rates onto one frame grid at rate_hz.

Each frame takes the camera image nearest its grid time (within image_tolerance_s) and is stamped
with that image's own time, so the pose, interpolated in the odometry at that stamp, is where the
robot was when the image was taken. GNSS, IMU and commands take their nearest message within
their tolerance. A frame that lacks any of them is marked bad with the reason, and the cut policy
(cuts.py) splits the recording there rather than bridge it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hybridnav.data.bags.read import BagContents, Stream
from hybridnav.data.bags.topics import TopicsFile
from hybridnav.errors import HybridnavError


@dataclass
class Frames:
    """F resampled frames; `image` indexes the camera's messages in bag order (-1: none near)."""

    t: np.ndarray
    image: np.ndarray
    columns: dict[str, np.ndarray]  # position (F, 3), yaw, v, omega, latlong (F, 2), roll, pitch, cmd_v, cmd_omega
    bad: dict[str, np.ndarray] = field(default_factory=dict)  # reason → (F,) bool

    def __len__(self) -> int:
        return int(self.t.size)


def nearest(ts: np.ndarray, t: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Index into sorted ts of the nearest element to each t, and whether it is within tolerance."""
    j = np.clip(np.searchsorted(ts, t), 1, max(ts.size - 1, 1))
    lo = np.minimum(j - 1, ts.size - 1)
    hi = np.minimum(j, ts.size - 1)
    idx = np.where(np.abs(ts[hi] - t) < np.abs(ts[lo] - t), hi, lo)
    return idx, np.abs(ts[idx] - t) <= tolerance


def interpolate(ts: np.ndarray, values: np.ndarray, t: np.ndarray, max_gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of values (N, ...) at t, and where the bracketing samples are max_gap or closer."""
    if ts.size == 1:
        ok = ts[0] == t
        return np.repeat(values[:1], t.size, axis=0), ok
    hi = np.clip(np.searchsorted(ts, t), 1, ts.size - 1)
    lo = hi - 1
    span = ts[hi] - ts[lo]
    w = np.where(span > 0, (t - ts[lo]) / np.where(span > 0, span, 1.0), 0.0)
    w = w.reshape(-1, *([1] * (values.ndim - 1)))
    ok = (t >= ts[lo]) & (t <= ts[hi]) & (span <= max_gap)
    return values[lo] * (1 - w) + values[hi] * w, ok


def _grid(contents: BagContents, rate_hz: float) -> np.ndarray:
    odom = contents.streams["odometry"].t
    t0, t1 = max(contents.camera_t.min(), odom[0]), min(contents.camera_t.max(), odom[-1])
    if t1 <= t0:
        raise HybridnavError(
            f"the camera ({contents.camera_t.min():.1f}–{contents.camera_t.max():.1f} s) and odometry "
            f"({odom[0]:.1f}–{odom[-1]:.1f} s) do not overlap in time; check the stamps or the topics"
        )
    return t0 + np.arange(int(np.floor((t1 - t0) * rate_hz + 1e-9)) + 1) / rate_hz


def _nearest_columns(stream: Stream, t: np.ndarray, tolerance: float) -> tuple[dict[str, np.ndarray], np.ndarray]:
    idx, ok = nearest(stream.t, t, tolerance)
    return {k: v[idx] for k, v in stream.columns.items()}, ok


def resample(contents: BagContents, topics: TopicsFile) -> Frames:
    """The frames of one bag, with what is missing at each (see the module docstring)."""
    grid = _grid(contents, topics.rate_hz)
    order = np.argsort(contents.camera_t, kind="stable")
    sorted_t = contents.camera_t[order]
    idx, has_image = nearest(sorted_t, grid, topics.image_tolerance_s)
    t = np.where(has_image, sorted_t[idx], grid)
    bad = {f"no camera image within {topics.image_tolerance_s:g} s (dropped frames)": ~has_image}

    odom = contents.streams["odometry"]
    pose = np.stack([odom.columns[k] for k in ("x", "y", "z", "v", "omega")], axis=1)
    pose = np.concatenate([pose, np.unwrap(odom.columns["yaw"])[:, None]], axis=1)
    pose_t, pose_ok = interpolate(odom.t, pose, t, topics.pose_gap_s)
    bad[f"odometry gap over {topics.pose_gap_s:g} s"] = ~pose_ok
    columns = {
        "position": pose_t[:, :3],
        "v": pose_t[:, 3],
        "omega": pose_t[:, 4],
        "yaw": np.angle(np.exp(1j * pose_t[:, 5])),
    }

    fix, near = _nearest_columns(contents.streams["gnss"], t, topics.gnss_tolerance_s)
    columns["latlong"] = np.stack([fix["lat"], fix["lon"]], axis=1)
    bad[f"no GNSS fix within {topics.gnss_tolerance_s:g} s"] = ~near
    bad["GNSS status: no fix"] = near & (fix["status"] < 0)  # NavSatStatus.STATUS_NO_FIX
    bad[f"GNSS standard deviation over {topics.gnss_max_std_m:g} m"] = near & (fix["std"] > topics.gnss_max_std_m)

    for key, names in (("imu", ("roll", "pitch")), ("cmd_vel", ("v", "omega"))):
        if key in contents.streams:
            values, near = _nearest_columns(contents.streams[key], t, topics.tolerance_s)
            columns.update({(f"cmd_{n}" if key == "cmd_vel" else n): values[n] for n in names})
            bad[f"no {key} message within {topics.tolerance_s:g} s"] = ~near
    return Frames(t=t, image=np.where(has_image, order[idx], -1), columns=columns, bad=bad)
