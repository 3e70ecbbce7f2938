"""SE(2) helpers shared by data labelling, selectors, trackers and evaluation."""

from __future__ import annotations

import numpy as np


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def world_to_robot(xy: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Express world points (..., 2) in the frame of a robot at pose (x, y, yaw)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = np.asarray(xy, dtype=np.float64) - pose[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def robot_to_world(xy: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Inverse of world_to_robot."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    p = np.asarray(xy, dtype=np.float64)
    return np.stack([pose[0] + c * p[..., 0] - s * p[..., 1], pose[1] + s * p[..., 0] + c * p[..., 1]], axis=-1)


def path_length(xy: np.ndarray) -> float:
    xy = np.asarray(xy, dtype=np.float64)
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=-1).sum()) if len(xy) > 1 else 0.0


def point_to_polyline(p: np.ndarray, line: np.ndarray) -> float:
    """Distance from a point to a polyline (inf for an empty one); how far a robot has strayed from its route."""
    if len(line) == 0:
        return float("inf")
    if len(line) == 1:
        return float(np.linalg.norm(p - line[0]))
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))


def rigid_transform_problem(matrix: np.ndarray, tolerance: float = 1e-3) -> str | None:
    """Why a 4x4 matrix is not a rigid transform (rotation plus translation), or None when it is.

    A camera pose that scales or shears (×2, all zeros, a typo in one entry) still multiplies through the BEV
    lift without complaint and puts every pixel somewhere wrong; `tolerance` allows the few printed decimals
    of a hand-written or exported pose."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (4, 4):
        return f"shape {m.shape}, not 4x4"
    if not np.isfinite(m).all():
        return "it holds a non-finite number"
    if np.abs(m[3] - (0.0, 0.0, 0.0, 1.0)).max() > tolerance:
        return f"its last row is {m[3].tolist()}, not [0, 0, 0, 1]"
    r = m[:3, :3]
    off = float(np.abs(r.T @ r - np.eye(3)).max())
    if off > tolerance:
        return f"its 3x3 rotation part is not orthonormal (RᵀR is off the identity by {off:.3g}: scaled or sheared)"
    if np.linalg.det(r) < 0:
        return "its 3x3 rotation part is a reflection (determinant -1)"
    return None
