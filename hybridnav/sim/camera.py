"""The front camera as MuJoCo renders it: MJCF attributes and the sky, from hybridnav.camera's spec.

Deriving both from the spec the models use keeps the rendered view exactly what the exposed
CameraModel says, which the BEV lift depends on. MuJoCo cameras look down their -z with y up.
"""

from __future__ import annotations

import numpy as np

from hybridnav.camera import FrontCameraSpec


def mjcf_attributes(spec: FrontCameraSpec) -> str:
    right, up, _ = spec.axes()
    xyaxes = " ".join(f"{v:.9f}" for v in (*right, *up))
    return f'pos="{spec.x_offset} 0 {spec.z_height}" xyaxes="{xyaxes}" fovy="{spec.fovy_deg:.9f}"'


def sky_rows(spec: FrontCameraSpec) -> np.ndarray:
    """(H, 3) uint8 sky colour per image row: pale at the horizon, bluer with elevation."""
    rows = (np.arange(spec.height) - (spec.height - 1) / 2.0) / spec.focal
    rays = spec.model().cam_to_robot[:3, :3] @ np.stack([np.zeros_like(rows), rows, np.ones_like(rows)])
    elevation = np.clip(rays[2] / np.linalg.norm(rays, axis=0) * 1.5, 0.0, 1.0)[:, None]
    horizon, zenith = np.array([235.0, 240.0, 245.0]), np.array([120.0, 160.0, 215.0])
    return (horizon + elevation * (zenith - horizon)).astype(np.uint8)
