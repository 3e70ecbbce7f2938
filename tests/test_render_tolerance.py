"""The rough front camera stays within a stated tolerance of the frames it drew before its render was cut.

The rough world draws its reeds, bushes and canopies with fewer facets than MuJoCo's default (docs/speed.md,
"Data generation on the rough terrain"). This test keeps what the camera shows within that tolerance of frames
rendered at `fc8fb5a` with the default tessellation (depth kept as float16), so that the next speed-up cannot
change the training images unnoticed. If the world itself is changed on purpose, rewrite the reference:
`python tests/test_render_tolerance.py --write`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REFERENCE = Path(__file__).parent / "data" / "rough_front_frames.npz"
WORLD = {"world_seed": 5, "size_m": 60.0, "terrain": "rough"}
POSES = range(8)  # reset seeds: random free starts and headings

# The tolerance (docs/speed.md): at most half of what the recorder's own JPEG encoding (quality 90) does to these
# frames, 2.14 grey levels on average and 2.7 % of pixels off by more than 16 levels in a channel; and at most
# 1 % of pixels whose depth moved by more than 5 % or between hit and sky (recordings keep depth as float16).
RGB_MEAN_LEVELS = 1.0
RGB_FAR_SHARE = 0.013
DEPTH_FAR_SHARE = 0.01


def front_frames() -> tuple[np.ndarray, np.ndarray]:
    """(N, H, W, 3) uint8 RGB and (N, H, W) float32 depth from the reset pose of each of POSES."""
    from hybridnav.registry import create

    world = create("world", "mujoco-outdoor", **WORLD)
    try:
        observations = [world.reset(seed=s)[0] for s in POSES]
    finally:
        world.close()
    return np.stack([o.rgb for o in observations]), np.stack([o.depth for o in observations])


def differences(rgb: np.ndarray, depth: np.ndarray, ref_rgb: np.ndarray, ref_depth: np.ndarray) -> dict[str, float]:
    colour = np.abs(rgb.astype(np.int16) - ref_rgb.astype(np.int16))
    hit, ref_hit = np.isfinite(depth), np.isfinite(ref_depth)
    both = hit & ref_hit
    moved = np.zeros(depth.shape, dtype=bool)
    moved[both] = np.abs(depth[both] - ref_depth[both]) > 0.05 * ref_depth[both]
    return {
        "rgb_mean_levels": float(colour.mean()),
        "rgb_far_share": float((colour.max(axis=-1) > 16).mean()),
        "depth_far_share": float((moved | (hit != ref_hit)).mean()),
    }


def test_the_rough_front_camera_stays_within_tolerance_of_the_reference_frames() -> None:
    reference = np.load(REFERENCE)
    rgb, depth = front_frames()
    assert rgb.shape == reference["rgb"].shape and depth.shape == reference["depth"].shape
    d = differences(rgb, depth, reference["rgb"], reference["depth"].astype(np.float32))
    assert d["rgb_mean_levels"] <= RGB_MEAN_LEVELS, d
    assert d["rgb_far_share"] <= RGB_FAR_SHARE, d
    assert d["depth_far_share"] <= DEPTH_FAR_SHARE, d
    assert rgb.std() > 10 and np.isfinite(depth).mean() > 0.3  # a scene was drawn, not a blank frame


def test_the_tolerance_catches_a_real_change() -> None:
    """The comparison is not blind: shifting the frames by one pixel breaks every bound."""
    reference = np.load(REFERENCE)
    rgb, depth = reference["rgb"], reference["depth"].astype(np.float32)
    d = differences(np.roll(rgb, 1, axis=2), np.roll(depth, 1, axis=2), rgb, depth)
    assert d["rgb_mean_levels"] > RGB_MEAN_LEVELS and d["rgb_far_share"] > RGB_FAR_SHARE
    assert d["depth_far_share"] > DEPTH_FAR_SHARE


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    frames_rgb, frames_depth = front_frames()
    np.savez_compressed(REFERENCE, rgb=frames_rgb, depth=frames_depth.astype(np.float16))
    print(f"wrote {REFERENCE}: {len(frames_rgb)} frames")
