"""MJCF for one layout: ground plane with a class texture, obstacles, the robot and its cameras.

Geom groups decide who sees what: 0 ground, 1 obstacles, 2 canopies (hidden in the overhead
render when occlusion is switched off), 3 the robot body (hidden from every camera, so the
front image never shows the chassis and the overhead map never shows the robot).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from hybridnav.camera import FrontCameraSpec
from hybridnav.sim.camera import mjcf_attributes
from hybridnav.sim.terrain import Ground, Layout

GROUP_CANOPY = 2
GROUP_ROBOT = 3
ROBOT_HALF = (0.27, 0.22, 0.15)  # Jackal-sized box, centred 0.2 m above the ground
ROBOT_Z = 0.2
ROBOT_RADIUS = float(np.hypot(ROBOT_HALF[0], ROBOT_HALF[1]))
OVERHEAD_HEIGHT = 60.0  # above every canopy
EXTENT = 100.0  # fixed model extent, so near/far planes (relative to it) are known in metres
NEAR_M, FAR_M = 0.03, 400.0
ROUGH_FACETS = (16, 10)  # (slices, stacks) of the rough world's round geoms: MuJoCo's default is (28, 16)
MAX_TEXTURE = 2048
# MuJoCo draws a plane as quads of this size: 1 m made a 200 m world 40k quads per frame.
PLANE_GRID_M = 10.0
HAZE_RGB = "0.92 0.94 0.96"  # matches the horizon colour of the painted sky

# Base colours per ground class (RGB in [0, 1]); texels get multiplicative noise around them.
GROUND_RGB = np.array(
    [
        [0.33, 0.52, 0.22],  # grass
        [0.58, 0.46, 0.32],  # dirt path
        [0.62, 0.61, 0.57],  # gravel path
        [0.60, 0.62, 0.30],  # tall grass
        [0.32, 0.24, 0.16],  # mud
        [0.16, 0.17, 0.16],  # deep mud / standing water: dark and wet, tinted grey-blue like a sky reflection
    ]
)


@dataclass(frozen=True)
class SceneOptions:
    camera: FrontCameraSpec
    timestep: float
    shadows: bool
    offscreen_px: int  # square offscreen framebuffer, large enough for every render
    haze_m: tuple[float, float] | None  # distance fog (start, end) for the front view, None for none


def texture_size(layout: Layout) -> int:
    """Texels per side: the class raster's, capped because llvmpipe slows down sharply once the
    texture outgrows the CPU caches (a 4000² texture made a 128x96 frame ~10x slower than 2000²)."""
    return min(layout.ground.data.shape[0], MAX_TEXTURE)


def ground_texture(layout: Layout) -> np.ndarray:
    """(N, N, 3) uint8 ground image, row 0 = north edge, over the class raster's extent.

    Fine per-texel grain and a low-frequency brightness field make the ground read as
    natural surface rather than flat colour, while each class keeps a distinct hue.
    Computed in float32 one channel at a time: at 200 m this is 4 M texels per channel.
    """
    n = texture_size(layout)
    classes = cv2.resize(layout.ground.data, (n, n), interpolation=cv2.INTER_NEAREST)
    rng = np.random.default_rng([layout.seed, 0x6E0])
    grain = rng.standard_normal((n, n), dtype=np.float32)
    grain *= np.where(classes == Ground.TALL_GRASS, np.float32(0.14), np.float32(0.07))  # stalky tall grass
    grain += 1.0
    coarse = rng.normal(1.0, 0.08, (max(2, n // 80), max(2, n // 80))).astype(np.float32)
    grain *= cv2.resize(coarse, (n, n), interpolation=cv2.INTER_CUBIC)
    lut = (GROUND_RGB * 255.0).astype(np.float32)
    texture = np.empty((n, n, 3), dtype=np.uint8)
    for ch in range(3):
        texture[..., ch] = cv2.convertScaleAbs(lut[classes, ch] * grain)  # saturating cast to uint8
    return texture


def _rgb(rng: np.random.Generator, base: tuple[float, float, float], jitter: float) -> str:
    c = [min(1.0, b * s) for b, s in zip(base, rng.uniform(1 - jitter, 1 + jitter, 3))]
    return f"{c[0]:.3f} {c[1]:.3f} {c[2]:.3f} 1"


@dataclass(frozen=True)
class GroundShape:
    """How obstacles meet a non-flat ground (terrain="rough"); None in build_mjcf means the flat plane.

    `base(x, y, r)` is the lowest ground under a footprint of radius r and `centre(x, y)` the
    ground at the point: a trunk or wall reaches down to the former so it never floats on a slope,
    and everything is measured up from the latter. `bury` is how far below that trunks reach.
    """

    base: Callable[[float, float, float], float]
    centre: Callable[[float, float], float]
    bury: float = 0.4


def _flat_base(x: float, y: float, r: float) -> float:
    return 0.0


def _flat_centre(x: float, y: float) -> float:
    return 0.0


FLAT_GROUND = GroundShape(_flat_base, _flat_centre, 0.0)


def _obstacles(layout: Layout, ground: GroundShape = FLAT_GROUND) -> list[str]:
    """Obstacle geoms; with FLAT_GROUND every offset is exactly 0.0, so the flat MJCF is unchanged."""
    rng = np.random.default_rng([layout.seed, 0xC010])
    out: list[str] = []
    for i, t in enumerate(layout.trees):
        g, low = ground.centre(t.x, t.y), ground.base(t.x, t.y, t.trunk_radius) - ground.bury
        top = g + t.canopy_z
        out.append(
            f'<geom name="trunk_{i}" type="cylinder" size="{t.trunk_radius:.3f} {(top - low) / 2:.3f}" '
            f'pos="{t.x:.3f} {t.y:.3f} {(top + low) / 2:.3f}" rgba="{_rgb(rng, (0.36, 0.26, 0.17), 0.15)}"/>'
        )
        out.append(
            f'<geom name="canopy_{i}" type="ellipsoid" class="visual" group="{GROUP_CANOPY}" '
            f'size="{t.canopy_radius:.3f} {t.canopy_radius:.3f} {t.canopy_half_height:.3f}" '
            f'pos="{t.x:.3f} {t.y:.3f} {g + t.canopy_z:.3f}" rgba="{_rgb(rng, (0.16, 0.36, 0.13), 0.25)}"/>'
        )
    for i, b in enumerate(layout.bushes):
        # Centred at the robot's mid-height so its horizontal section there is exactly `radius`,
        # the footprint the cost grid and is_free use; the buried half is hidden by the ground.
        half_z = max(b.height - ROBOT_Z, 0.3)
        z = ground.centre(b.x, b.y) + ROBOT_Z
        out.append(
            f'<geom name="bush_{i}" type="ellipsoid" size="{b.radius:.3f} {b.radius:.3f} {half_z:.3f}" '
            f'pos="{b.x:.3f} {b.y:.3f} {z}" rgba="{_rgb(rng, (0.22, 0.42, 0.16), 0.25)}"/>'
        )
    for i, k in enumerate(layout.blocks):
        base = {"building": (0.72, 0.68, 0.60), "wall": (0.55, 0.53, 0.50), "boundary": (0.45, 0.42, 0.38)}[k.kind]
        g = ground.centre(k.x, k.y)
        low = ground.base(k.x, k.y, float(np.hypot(k.half_x, k.half_y))) - ground.bury
        top = g + k.height
        out.append(
            f'<geom name="{k.kind}_{i}" type="box" size="{k.half_x:.3f} {k.half_y:.3f} {(top - low) / 2:.3f}" '
            f'pos="{k.x:.3f} {k.y:.3f} {(top + low) / 2:.3f}" euler="0 0 {k.yaw:.6f}" '
            f'rgba="{_rgb(rng, base, 0.1)}"/>'
        )
        if k.kind == "building":  # a distinct roof, as an overhead image shows it
            roof = [(0.55, 0.25, 0.20), (0.35, 0.35, 0.38), (0.50, 0.45, 0.40)][int(rng.integers(3))]
            out.append(
                f'<geom name="roof_{i}" type="box" class="visual" size="{k.half_x + 0.3:.3f} '
                f'{k.half_y + 0.3:.3f} 0.1" pos="{k.x:.3f} {k.y:.3f} {top + 0.1:.3f}" '
                f'euler="0 0 {k.yaw:.6f}" rgba="{_rgb(rng, roof, 0.1)}"/>'
            )
    return out


@dataclass(frozen=True)
class RoughScene:
    """MJCF pieces that replace the flat ground plane: ground assets and geoms, extra visual geoms,
    the obstacles' ground and the robot's z/pitch/roll joints."""

    assets: str
    ground_geoms: str
    extra_geoms: str
    ground: GroundShape


def build_mjcf(layout: Layout, opts: SceneOptions, rough: RoughScene | None = None) -> str:
    """The whole model; `rough=None` gives the flat world exactly as it has always been built."""
    half = layout.half
    n_tex = texture_size(layout)
    # offsamples=0: with multisampling the depth read back is one sample's, 3/8 px off the pixel
    # centre that the RGB average and the CameraModel refer to (a ~1-4 % ground-depth error).
    shadow = 'shadowsize="4096" offsamples="0"' if opts.shadows else 'shadowsize="0" offsamples="0"'
    if rough is not None:
        # Reeds, bushes and canopies are ellipsoids, 3,000+ in a 120 m world and ~160 drawn per frame. At MuJoCo's
        # default 28 x 16 facets they were most of a frame's software-rasterised triangles; 16 x 10 drew a frame
        # in about half the time, within the tolerance of tests/test_render_tolerance.py (docs/speed.md).
        shadow += f' numslices="{ROUGH_FACETS[0]}" numstacks="{ROUGH_FACETS[1]}"'
    cast = "true" if opts.shadows else "false"
    body = "\n      ".join(_obstacles(layout) if rough is None else _obstacles(layout, rough.ground))
    plane = (
        f'<geom name="ground" type="plane" size="{half} {half} {PLANE_GRID_M}" material="ground" '
        'class="visual" group="0"/>'
    )
    ground, assets, tilt = plane, "", ""
    if rough is not None:
        ground = rough.ground_geoms + "\n    " + rough.extra_geoms
        assets = "\n    " + rough.assets
        # After yaw, so the chassis and its camera pitch and roll about the robot's own axes.
        tilt = (
            '\n      <joint name="slide_z" type="slide" axis="0 0 1"/>'
            '\n      <joint name="pitch" type="hinge" axis="0 1 0"/>'
            '\n      <joint name="roll" type="hinge" axis="1 0 0"/>'
        )
    rx, ry, rz = ROBOT_HALF
    fog = opts.haze_m or (FAR_M, FAR_M)
    return f"""<mujoco model="outdoor_{layout.seed}">
  <compiler angle="radian"/>
  <option timestep="{opts.timestep!r}" gravity="0 0 0" integrator="implicitfast"/>
  <statistic extent="{EXTENT}" center="0 0 0"/>
  <visual>
    <quality {shadow}/>
    <global offwidth="{opts.offscreen_px}" offheight="{opts.offscreen_px}"/>
    <map znear="{NEAR_M / EXTENT}" zfar="{FAR_M / EXTENT}" fogstart="{fog[0] / EXTENT}" fogend="{fog[1] / EXTENT}"/>
    <rgba fog="{HAZE_RGB} 1"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.2 0.2 0.2" specular="0 0 0"/>
  </visual>
  <asset>
    <texture name="ground" type="2d" builtin="flat" width="{n_tex}" height="{n_tex}" rgb1="0.3 0.5 0.2"/>
    <material name="ground" texture="ground" texrepeat="1 1" texuniform="false" specular="0" shininess="0"/>
    <material name="matte" specular="0" shininess="0" reflectance="0"/>{assets}
  </asset>
  <default>
    <geom material="matte" contype="1" conaffinity="2" group="1" friction="0.3 0.005 0.0001"/>
    <default class="visual"><geom contype="0" conaffinity="0"/></default>
  </default>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 100" dir="0.35 0.25 -1" diffuse="0.65 0.65 0.62"
           specular="0 0 0" castshadow="{cast}"/>
    {ground}
    {body}
    <body name="robot">
      <joint name="slide_x" type="slide" axis="1 0 0"/>
      <joint name="slide_y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>{tilt}
      <inertial pos="0 0 {ROBOT_Z}" mass="20" diaginertia="0.5 0.5 0.8"/>
      <geom name="robot" type="box" size="{rx} {ry} {rz}" pos="0 0 {ROBOT_Z}" contype="2" conaffinity="1"
            group="{GROUP_ROBOT}" rgba="0.2 0.2 0.2 1"/>
      <camera name="front" {mjcf_attributes(opts.camera)}/>
    </body>
    <camera name="overhead" pos="0 0 {OVERHEAD_HEIGHT}" xyaxes="1 0 0 0 1 0" projection="orthographic"
            fovy="10"/>
  </worldbody>
  <actuator>
    <velocity name="vx" joint="slide_x" kv="400"/>
    <velocity name="vy" joint="slide_y" kv="400"/>
    <velocity name="wz" joint="yaw" kv="16"/>
  </actuator>
</mujoco>"""
